"""Faults a controller meets in operation and never met in training, as changes of the test days
or of what the policy observes (``evsafe stress`` plays every policy under each of them).

* :class:`VoltageMeasurementFault`: the bus voltages in the observation are measured with Gaussian
  noise (p.u.) and / or a delay of whole steps; the grid itself is unchanged.
* :func:`scale_base_load`: every bus's base load (P and Q) scaled by a factor on every step.
* :func:`price_spike`: buy and sell price scaled by a factor over an hour window; the
  inter-station trading price stays their midpoint, and what a controller knows in advance
  (``buy_forecast_aud_per_kwh``) is not told.
* :func:`derate_station`: one station's chargers charge and discharge at a fraction of their power.
* :func:`more_arrivals`: more EVs arrive, drawn from the day's own sessions (same station, stay
  and demand; arrival shifted by up to half an hour) and put on chargers the day's EVs leave
  free (:func:`evsafe.data.assignment.add_sessions`); those that find none are turned away.

Each scenario change applies to the **test days only** and returns a new
:class:`~evsafe.data.ScenarioSet`: the train days, from which forecasters learn, stay as they were.
A network reconfiguration is :func:`evsafe.grid.network.reconfigured_network`.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from evsafe.data import BatteryConfig, Scenario, ScenarioSet
from evsafe.data.assignment import add_sessions, concat_sessions


class VoltageMeasurementFault(gym.ObservationWrapper):
    """The observation's bus voltages as a faulty measurement: those of ``delay_steps`` steps
    earlier (the first observation of a day is repeated until there are that many), plus
    Gaussian noise of ``noise_pu`` p.u. (seeded by ``seed`` and by ``reset(seed=...)``). Every
    other observation entry, the grid, the reward and ``info`` are the env's own.

    Args:
        env: an :class:`~evsafe.envs.EVChargingGridEnv`, possibly wrapped (its ``obs_slices``
            name the voltage entries, encoded ``(v - v_mid) / v_half``).
        noise_pu: standard deviation of the measurement noise, p.u., >= 0.
        delay_steps: whole steps of delay (one step is ``dt_h`` hours), >= 0.
        seed: seed of the noise.
    """

    def __init__(self, env: gym.Env, noise_pu: float = 0.0, delay_steps: int = 0, seed: int = 0) -> None:
        super().__init__(env)
        if not np.isfinite(noise_pu) or noise_pu < 0:
            raise ValueError(f"VoltageMeasurementFault: noise_pu must be finite and >= 0 p.u., got {noise_pu!r}")
        if not isinstance(delay_steps, (int, np.integer)) or delay_steps < 0:
            raise ValueError(f"VoltageMeasurementFault: delay_steps must be an int >= 0, got {delay_steps!r}")
        base = env.unwrapped
        self._slice = base.obs_slices["voltages"]
        v_half_inv = 2.0 / (base.config.v_upper - base.config.v_lower)  # the encoding's p.u. -> observation units
        self._noise_obs = float(noise_pu) * v_half_inv
        self.noise_pu, self.delay_steps = float(noise_pu), int(delay_steps)
        self._rng = np.random.default_rng(seed)
        self._history: collections.deque[np.ndarray] = collections.deque(maxlen=self.delay_steps + 1)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._history.clear()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        observation = np.array(observation, copy=True)
        self._history.append(observation[self._slice].copy())
        seen = self._history[0]  # delay_steps steps ago (or the day's first while the history fills)
        if self._noise_obs > 0:
            seen = seen + self._rng.normal(0.0, self._noise_obs, size=seen.shape)
        observation[self._slice] = seen
        return observation.astype(self.observation_space.dtype, copy=False)


def _on_test_days(scenarios: ScenarioSet, change: Callable[[Scenario, int], Scenario]) -> ScenarioSet:
    """``scenarios`` with ``change(day, position)`` applied to each test day."""
    test = tuple(change(day, k) for k, day in enumerate(scenarios.test))
    return dataclasses.replace(scenarios, test=test, source=f"{scenarios.source}; test days changed")


def scale_base_load(scenarios: ScenarioSet, factor: float) -> ScenarioSet:
    """Test days with every bus's base load (P and Q) ``factor`` times the scenario's (> 0)."""
    if not np.isfinite(factor) or factor <= 0:
        raise ValueError(f"scale_base_load: factor must be finite and > 0, got {factor!r}")
    return _on_test_days(scenarios, lambda day, _k: dataclasses.replace(
        day, base_load_multiplier=np.asarray(day.base_load_multiplier) * factor))


def price_spike(scenarios: ScenarioSet, factor: float, start_h: float, end_h: float) -> ScenarioSet:
    """Test days with buy and sell price ``factor`` times the scenario's (AUD/kWh) on the steps
    that start in ``[start_h, end_h)`` (hours after midnight); the trading price is again their
    midpoint there. The buy forecast is left as it was: the spike is not announced."""
    if not np.isfinite(factor) or factor <= 0:
        raise ValueError(f"price_spike: factor must be finite and > 0, got {factor!r}")
    if not 0 <= start_h < end_h <= 24:
        raise ValueError(f"price_spike: need 0 <= start_h < end_h <= 24 hours, got {start_h!r}, {end_h!r}")

    def spike(day: Scenario, _k: int) -> Scenario:
        hours = np.arange(day.n_steps) * day.dt_h
        window = (hours >= start_h) & (hours < end_h)
        buy = np.where(window, np.asarray(day.buy_aud_per_kwh) * factor, day.buy_aud_per_kwh)
        sell = np.where(window, np.asarray(day.sell_aud_per_kwh) * factor, day.sell_aud_per_kwh)
        trade = np.where(window, 0.5 * (buy + sell), day.trade_aud_per_kwh)
        return dataclasses.replace(day, buy_aud_per_kwh=buy, sell_aud_per_kwh=sell, trade_aud_per_kwh=trade)

    return _on_test_days(scenarios, spike)


def derate_station(scenarios: ScenarioSet, station: int, factor: float) -> ScenarioSet:
    """The set with station ``station``'s chargers at ``factor`` (in (0, 1]) of their charging
    and discharging power, kW. The layout is the set's, so this holds on train and test days
    alike; a policy trained on the full power meets it only here."""
    if not 0 <= station < len(scenarios.stations):
        raise ValueError(f"derate_station: station must lie in [0, {len(scenarios.stations)}), got {station!r}")
    if not np.isfinite(factor) or not 0 < factor <= 1:
        raise ValueError(f"derate_station: factor must lie in (0, 1], got {factor!r}")
    stations = list(scenarios.stations)
    spec = stations[station]
    stations[station] = dataclasses.replace(spec, charge_kw=spec.charge_kw * factor,
                                            discharge_kw=spec.discharge_kw * factor)
    return dataclasses.replace(scenarios, stations=tuple(stations),
                               source=f"{scenarios.source}; station {station} at {factor:g} of its power")


def more_arrivals(scenarios: ScenarioSet, extra_fraction: float, seed: int = 0,
                  battery: BatteryConfig | None = None) -> ScenarioSet:
    """Test days with ``round(extra_fraction x arrivals)`` more EVs (``arrivals``: the day's EVs,
    turned-away ones included), each a copy of one of the day's EVs drawn with replacement
    (station, stay in steps, requested energy kWh) arriving up to half an hour earlier or later,
    with a fresh arrival energy; ``battery``: their battery (default :class:`BatteryConfig`).
    The new EVs that find no free charger are added to ``turned_away``."""
    if not np.isfinite(extra_fraction) or extra_fraction < 0:
        raise ValueError(f"more_arrivals: extra_fraction must be finite and >= 0, got {extra_fraction!r}")
    battery = battery or BatteryConfig()
    rng = np.random.default_rng(seed)

    def add(day: Scenario, _k: int) -> Scenario:
        pool = [day.sessions, day.turned_away]
        station = np.concatenate([p.station for p in pool])
        n_extra = int(round(extra_fraction * station.size))
        if n_extra == 0:
            return day
        arrival = np.concatenate([p.arrival_step for p in pool])
        stay = np.concatenate([p.departure_step - p.arrival_step for p in pool])
        demand = np.concatenate([p.e_requested_kwh for p in pool])
        pick = rng.integers(0, station.size, size=n_extra)
        arrival_h = np.clip(arrival[pick] * day.dt_h + rng.uniform(-0.5, 0.5, size=n_extra), 0.0, 24.0 - 1e-9)
        sessions, away = add_sessions(day.sessions, arrival_h, stay[pick] * day.dt_h, demand[pick], station[pick],
                                      scenarios.stations, day.dt_h, battery, rng)
        return dataclasses.replace(day, sessions=sessions, turned_away=concat_sessions(day.turned_away, away))

    return _on_test_days(scenarios, add)
