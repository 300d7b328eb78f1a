"""``ResidualAction``: the agent corrects a base policy's charger powers, one entry per station.

The wrapped env must take the paper's power actions (``action_mode="power"``,
``action_granularity="charger"``, ``trading="agent"``), the ones every reference policy of
:mod:`evsafe.baselines` computes. Each step the base policy gives its action ``a^b`` (charger
powers and trading actions); the agent's action ``c`` in ``[-1, 1]^{n_stations}`` moves every
charger ``i`` of station ``s`` from the base's power ``b_i`` towards the ends of its
*deadline-feasible interval* ``[lo_i, hi_i]``:

* ``lo_i``: the least charging that still lets the EV reach its target by charging at full
  power afterwards (``p_must``, the ``a = 0`` anchor of :func:`evsafe.envs.physics.deadline_power_kw`),
  or the base's own power where the base discharges below it (V2G down to the most that keeps the
  target reachable is allowed to the base, not added by a correction: a correction that sells
  now forces a recharge later, a trap a learner falls into long before it sees the recharge);
* ``hi_i``: full power up to ``E^max`` (the upper end of eqs. 1, 2, 5): charging above the
  target, energy that can be given back later;
* ``p_i = b_i + c_s (hi_i - b_i)`` for ``c_s >= 0`` and ``p_i = b_i + c_s (b_i - lo_i)`` for
  ``c_s < 0``, where ``b_i`` is the base's power projected onto the deadline-feasible powers
  ``[p_v2g_i, hi_i]`` (see below) and ``c_s`` is the agent's entry times ``scale`` (``0 < scale <= 1``).

So no correction can leave reachable demand unmet: every power is inside the interval that
keeps the target reachable, whatever the base does (a base power outside ``[p_v2g, hi_i]``, the
most V2G that keeps the target reachable to full power, is projected onto it, and the kW moved is
reported in ``info["residual_base_projected_kw"]``). At ``c = 0`` a station's chargers
play the base's own action entries unchanged, so a policy whose actions are zero is its base,
to the bit, wherever the base is deadline-feasible. Trading actions are the base's.

Where the base acts (``base_mode``):

* ``"shadow"`` (default): the base plays the day in a copy of the env (the same scenario set and
  configuration) with its own actions. The copy sees the same exogenous data (prices, PV, base
  load, EV arrivals) up to step ``t`` as the real system, so this is causal and deployable (a
  digital twin running the base); its actions do not depend on the agent, so they are computed
  once per day and kept in a :class:`BaseActionCache` that several wrappers may share. While the
  wrapped env's EVs hold exactly the shadow's energies, the base action is the shadow's action,
  bit for bit; once a correction moved them, each charger keeps the shadow's *place* in its
  deadline interval (:func:`evsafe.envs.physics.store_coordinate`: e.g. "fastest to the target", "half way between
  the least power that still reaches it and that"), applied to its real energy, so an EV the agent
  charged earlier is not charged above its target by a base that does not know it.
* ``"live"``: the base acts on the wrapped env itself, from the state the corrections left (an
  MPC then re-plans from the real energies at every step). Each step costs a base decision.

Observation: the wrapped env's, followed by the base's power per station as a fraction of the
station's charging rating (block ``"base_action"`` in :attr:`ResidualAction.obs_slices`,
``n_stations`` entries in ``[-1, 1]``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from evsafe import atomic
from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import EVChargingGridEnv

#: Where the base policy acts (:class:`ResidualAction`'s ``base_mode``).
BASE_MODES: tuple[str, ...] = ("shadow", "live")


class BasePolicy(Protocol):
    """A day policy in the paper's power actions: ``begin_day(env)`` then ``act(obs)`` per step
    (the :class:`evsafe.evaluation.DayPolicy` protocol; every reference policy follows it)."""

    def begin_day(self, env: Any) -> None:
        ...

    def act(self, obs: np.ndarray) -> np.ndarray:
        ...


class BaseActionCache:
    """The shadow base's actions of each day, ``(n_steps, n_actions)`` per day, keyed by a digest of
    everything they depend on (the base's tag, the env configuration, the station layout and the
    network's branches and loads, the scenario set's train days, which forecasters read, and the
    day's data). Several :class:`ResidualAction` wrappers
    (the copies of a vectorised env, the evaluation envs) may share one, so each day is played by
    the base once; with ``directory`` the actions are also kept there as ``<key>.npy`` files
    (written to a temporary name, then renamed), so the runs of a sweep share them.
    """

    def __init__(self, directory: str | Path | None = None) -> None:
        self._days: dict[str, np.ndarray] = {}
        self.directory = None if directory is None else Path(directory)

    def __len__(self) -> int:
        return len(self._days)

    def get(self, key: str) -> np.ndarray | None:
        if key not in self._days and self.directory is not None:
            path = self.directory / f"{key}.npy"
            if path.exists():
                self._store(key, np.load(path))
        return self._days.get(key)

    def put(self, key: str, actions: np.ndarray) -> None:
        self._store(key, actions)
        if self.directory is not None:
            actions = self._days[key]
            atomic.write_with(self.directory / f"{key}.npy", lambda tmp: np.save(tmp, actions))

    def _store(self, key: str, actions: np.ndarray) -> None:
        actions = np.array(actions, dtype=np.float64)
        actions.setflags(write=False)
        self._days[key] = actions


class ResidualAction(gym.Wrapper):
    """Residual control over a base policy (see the module docstring).

    Args:
        env: an env in the paper's power actions (``action_mode="power"``, ``action_granularity=
            "charger"``, ``trading="agent"``), possibly wrapped (e.g. by the safety filter).
        base: the base policy (``begin_day`` / ``act``), e.g. ``evsafe.baselines.mpc()``.
        base_mode: ``"shadow"`` (default) or ``"live"``, see :data:`BASE_MODES`.
        cache: a :class:`BaseActionCache` to share shadow actions between wrappers (default: a
            private one).
        make_shadow_env: ``() -> env``: the env the shadow base plays in (default: a fresh
            :class:`~evsafe.envs.EVChargingGridEnv` with the wrapped env's configuration and
            scenario set, with a voltage model of the same kind).
        base_tag: what identifies the base in the cache's keys (default: its class name and
            attributes); two bases with one tag must play the same actions.
        scale: the agent's action ``a`` is the correction ``c = scale a`` (``0 < scale <= 1``): a
            smaller scale keeps the agent, and its exploration, nearer the base.

    Raises:
        ValueError: the wrapped env does not take power actions, or a bad ``base_mode``.
    """

    def __init__(self, env: gym.Env, base: BasePolicy, base_mode: str = "shadow",
                 cache: BaseActionCache | None = None, make_shadow_env: Any = None, base_tag: str | None = None,
                 scale: float = 1.0) -> None:
        super().__init__(env)
        inner = env.unwrapped
        cfg = inner.config
        if cfg.action_mode != "power" or cfg.action_granularity != "charger" or cfg.trading != "agent":
            raise ValueError(
                "ResidualAction: the wrapped env must take the paper's power actions (action_mode='power', "
                "action_granularity='charger', trading='agent'), got "
                f"action_mode={cfg.action_mode!r}, action_granularity={cfg.action_granularity!r}, trading={cfg.trading!r}")
        if base_mode not in BASE_MODES:
            raise ValueError(f"ResidualAction: base_mode must be one of {BASE_MODES}, got {base_mode!r}")
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < scale <= 1.0:
            raise ValueError(f"ResidualAction: scale must be a number in (0, 1], got {scale!r}")
        self.scale = float(scale)
        if not (callable(getattr(base, "begin_day", None)) and callable(getattr(base, "act", None))):
            raise ValueError(f"ResidualAction: base must have begin_day(env) and act(obs), got {type(base).__name__}")
        self.base, self.base_mode = base, base_mode
        self.base_tag = base_tag if base_tag is not None else _describe(base)
        self.cache = cache if cache is not None else BaseActionCache()
        self._make_shadow_env = make_shadow_env
        self._shadow: Any = None
        n_st = inner.n_stations
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_st,), dtype=np.float32)
        inner_space = env.observation_space
        self.observation_space = spaces.Box(
            np.concatenate([inner_space.low, -np.ones(n_st, np.float32)]).astype(np.float32),
            np.concatenate([inner_space.high, np.ones(n_st, np.float32)]).astype(np.float32), dtype=np.float32)
        n_obs = int(inner_space.shape[0])
        #: the wrapped env's observation blocks plus ``"base_action"`` (slices of the flat observation)
        self.obs_slices: dict[str, slice] = {**inner.obs_slices, "base_action": slice(n_obs, n_obs + n_st)}
        self.charger_station = inner.charger_station
        self._station_rating_kw = np.bincount(inner.layout.station, weights=inner.layout.charge_kw, minlength=n_st)
        self._day_actions: np.ndarray | None = None
        self._base_action: np.ndarray | None = None

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        inner = self.env.unwrapped
        if self.base_mode == "shadow":
            self._day_actions = self._shadow_actions(inner.scenarios, inner.split, inner.day_index)
        else:
            self.base.begin_day(inner)
            self._day_actions = None
        return self._observe(obs), info

    def _shadow_actions(self, scenarios: Any, split: str, day: int) -> np.ndarray:
        """The base's day in the shadow env (cached): per step its action, each charger's place
        in its deadline interval (:func:`evsafe.envs.physics.store_coordinate`) and each charger's energy before the
        step, side by side, ``(n_steps, n_actions + 2 n_chargers)``."""
        scenario = scenarios.days(split)[day]
        inner = self.env.unwrapped
        h = hashlib.sha1(f"shadow-v3|{self.base_tag}|{inner.config!r}|{split}|{int(day)}".encode())
        h.update(repr(tuple(scenarios.stations) if getattr(scenarios, "stations", None) else None).encode())
        network = inner.network  # the grid the base plans on (a reconfigured one has other branches)
        for array in (network.parent, network.r_pu, network.x_pu, network.base_p_kw, network.base_q_kvar):
            h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        for train_day in scenarios.days("train"):  # what a forecaster may read
            h.update(train_day.name.encode())
        h.update(_scenario_digest(scenario).encode())
        key = h.hexdigest()
        cached = self.cache.get(key)
        if cached is not None:
            return cached
        shadow = self._shadow_env(scenarios)
        obs, _ = shadow.reset(options={"split": split, "day": day})
        inner = shadow.unwrapped
        self.base.begin_day(inner)
        rows = []
        done = False
        while not done:
            action = np.asarray(self.base.act(obs), dtype=np.float64)
            request = inner.charger_request(action)
            coordinate = physics.store_coordinate(request.p_kw, *self._anchors(inner, request))
            rows.append(np.concatenate([action, coordinate, inner.energy_kwh]))
            obs, _, terminated, truncated, _ = shadow.step(action)
            done = terminated or truncated
        out = np.stack(rows)
        self.cache.put(key, out)
        return self.cache.get(key)

    @staticmethod
    def _anchors(inner: Any, request: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(p_v2g, p_must, p_fast, p_full)`` of every charger at the env's current step, kW."""
        sch, t = inner.schedule, inner.t
        p_v2g, p_must, p_fast = physics.deadline_anchors_kw(
            inner.energy_kwh, sch.e_target_kwh[t], np.maximum(sch.departure_step[t] - t, 1), request.lower_kw,
            request.upper_kw, inner.layout.charge_kw, sch.eta_ch[t], sch.eta_dis[t], inner.dt_h)
        return p_v2g, p_must, p_fast, request.upper_kw

    def _shadow_env(self, scenarios: Any) -> Any:
        if self._shadow is None or self._shadow.unwrapped.scenarios is not scenarios:
            if self._make_shadow_env is not None:
                self._shadow = self._make_shadow_env()
            else:
                inner = self.env.unwrapped
                self._shadow = EVChargingGridEnv(config=inner.config, scenarios=scenarios, network=inner.network)
        return self._shadow

    def _current_base_action(self) -> np.ndarray:
        inner = self.env.unwrapped
        if self._day_actions is None:  # live
            return np.asarray(self.base.act(self._last_obs), dtype=np.float64)
        n_act, n_ch = self.env.action_space.shape[0], inner.n_chargers
        row = self._day_actions[inner.t]
        action, coordinate, energy = row[:n_act], row[n_act:n_act + n_ch], row[n_act + n_ch:]
        if np.array_equal(energy, inner.energy_kwh):  # the shadow's own state: its action, bit for bit
            return action
        # the state left the shadow's: the same place in each charger's deadline interval
        anchors = self._anchors(inner, inner.charger_request(action))
        p_kw = physics.store_power_kw(coordinate, *anchors)
        out = action.copy()
        out[:n_ch] = physics.power_to_action(p_kw, inner.layout.charge_kw, inner.layout.discharge_kw)
        return out

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        self._last_obs = obs
        inner = self.env.unwrapped
        if inner.t >= inner.n_steps:  # the day is over: no next base action
            self._base_action = None
            station_kw = np.zeros(inner.n_stations)
        else:
            self._base_action = self._current_base_action()
            request = inner.charger_request(self._base_action)
            station_kw = np.bincount(inner.layout.station, weights=request.p_kw, minlength=inner.n_stations)
        frac = np.divide(station_kw, self._station_rating_kw, out=np.zeros_like(station_kw),
                         where=self._station_rating_kw > 0)
        return np.concatenate([obs, np.clip(frac, -1.0, 1.0).astype(np.float32)]).astype(np.float32)

    # ------------------------------------------------------------------------------------------
    def residual_powers(self, correction: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        """The wrapped env's action for station corrections ``correction`` (``(n_stations,)``)
        at the current step, and the diagnostics of :meth:`step`'s ``info``.

        Raises:
            ValueError: wrong shape or non-finite entries (named).
            RuntimeError: called before ``reset`` or after the day ended.
        """
        inner = self.env.unwrapped
        if self._base_action is None:
            raise RuntimeError("ResidualAction.step called before reset or after the day ended")
        c = np.asarray(correction, dtype=np.float64).reshape(-1)
        if c.shape != (inner.n_stations,):
            raise ValueError(f"ResidualAction: the action must have {inner.n_stations} entries (one per station), "
                             f"got shape {np.shape(correction)}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"ResidualAction: the action contains non-finite values at indices "
                             f"{np.flatnonzero(~np.isfinite(c)).tolist()}")
        clipped = float(np.abs(c - np.clip(c, -1.0, 1.0)).sum())
        c = self.scale * np.clip(c, -1.0, 1.0)
        base_action = self._base_action
        request = inner.charger_request(base_action)  # the base's powers, projected as the env would
        p_v2g, p_must, _, _ = self._anchors(inner, request)
        base_kw = np.minimum(np.maximum(request.p_kw, p_v2g), request.upper_kw)  # deadline-feasible
        projected_kw = float(np.abs(base_kw - request.p_kw).sum())
        lo, hi = np.minimum(p_must, base_kw), request.upper_kw  # no V2G beyond the base's own
        c_ch = c[inner.layout.station]
        p_kw = np.where(c_ch >= 0.0, base_kw + c_ch * (hi - base_kw), base_kw + c_ch * (base_kw - lo))
        a_ch = physics.power_to_action(p_kw, inner.layout.charge_kw, inner.layout.discharge_kw)
        n_ch = inner.n_chargers
        keep = (c_ch == 0.0) & (base_kw == request.p_kw)  # the base's own entry, bit for bit
        action = base_action.copy()
        action[:n_ch] = np.where(keep, base_action[:n_ch], a_ch)
        diag = {"residual_action_clipped": clipped, "residual_base_projected_kw": projected_kw,
                "residual_shift_kw": float(np.abs(p_kw - base_kw).sum())}
        return action, diag

    def step(self, action: np.ndarray):
        inner_action, diag = self.residual_powers(action)
        obs, reward, terminated, truncated, info = self.env.step(inner_action)
        info.update(diag)
        info["base_action"] = self._base_action
        return self._observe(obs), reward, terminated, truncated, info

    def close(self) -> None:
        if self._shadow is not None:
            self._shadow.close()
        super().close()


def _describe(base: Any) -> str:
    """A base's class name and its plain attributes (numbers, strings, booleans), sorted."""
    plain = {k: v for k, v in sorted(vars(base).items()) if isinstance(v, (bool, int, float, str, type(None)))}
    return f"{type(base).__name__}{plain}"


def _scenario_digest(scenario: Any) -> str:
    """A digest of a day's exogenous data (prices, the buy price known ahead, PV, base load) and EVs
    (so a cache never mixes two days of one name)."""
    h = hashlib.sha1(scenario.name.encode())
    for name in ("buy_aud_per_kwh", "sell_aud_per_kwh", "trade_aud_per_kwh", "pv_kw", "base_load_multiplier",
                 "buy_ahead_aud_per_kwh"):
        h.update(np.ascontiguousarray(getattr(scenario, name), dtype=np.float64).tobytes())
    s = scenario.sessions
    for name in ("station", "charger", "arrival_step", "departure_step", "e_arrival_kwh", "e_target_kwh"):
        h.update(np.ascontiguousarray(getattr(s, name), dtype=np.float64).tobytes())
    return h.hexdigest()


__all__ = ["BASE_MODES", "BaseActionCache", "BasePolicy", "ResidualAction"]
