"""Model-predictive control: every step, re-solve the oracle's LP on what is known at that step.

At step ``t`` :class:`MPCPolicy` builds a *receding day* (:func:`receding_scenario`): a
:class:`~evsafe.data.Scenario` of the steps ``t .. t + n - 1`` (``n``: to the end of the day, or
``horizon_steps``) whose

* buy price is the day's at step ``t`` (observed) and, after it, what is known in advance
  (``Scenario.buy_ahead_aud_per_kwh``: the TOU tariff itself, published for every step; for a
  spot pass-through tariff its forecast), unless the forecaster gives a buy price;
* sell price, PV per station and base-load multiplier are a :class:`Forecaster`'s, except at step
  ``t`` itself, where the sell price and PV are the day's (the env's observation of step ``t``
  shows both); the base-load multiplier is forecast at every step, ``t`` included (no observation
  shows it);
* EVs are the ones connected at step ``t``, each with its current battery energy
  (``env.energy_kwh``) as arrival energy and its declared departure step and target energy;
  EVs that arrive after ``t`` are not known and not in it.

It solves that day's LP (eq. 13 subject to eqs. 1-5, 7-8, 10; the oracle's LP, binaries and slack
included: by default in one HiGHS model per day edited between solves,
:class:`~evsafe.baselines.receding_lp.RecedingDayLP`, else with
:func:`~evsafe.baselines.oracle_lp.solve_oracle_day`), applies only the first step's
charger powers (the paper's power actions, as the oracle) and trading action (``+1`` where
buy >= sell at step ``t``, else ``-1``), and plans again at the next step.

Voltage limits (``voltage_model="ac"``, the default): the limits of eq. (10) are planned on
LinDistFlow plus the AC offset of :mod:`evsafe.baselines.oracle_lp`, taken from an exact AC replay
(under the *forecast* base load) of a reference trajectory: the previous step's plan for the
steps it covers and every charger idle for the others; then at most ``ac_iterations_per_step``
LP solves of the AC iteration (:func:`~evsafe.baselines.oracle_lp.solve_oracle_day_ac`,
``refine=False``: it stops at the first plan whose AC replay under the forecast has no unplanned
violation, usually the first).
Where there is no previous plan (the first step of the day, or after a step with no EV) the AC
iteration runs for up to ``max_iterations`` solves instead. ``voltage_model="lindistflow"`` plans
on the paper's LinDistFlow limits; ``voltage_limits=False`` ignores voltages.

Under ``base_load: network`` (each load on its own SimBench profile, docs/networks.md) the
forecast multiplier scales the train days' mean *per-bus* base load at each step (forecast over
train-mean multiplier): the default forecaster plans with the train-mean load of every bus, and
:class:`PerfectForecaster` knows the day's feeder level but not each bus's own shape.

The MPC is not guaranteed to be safe under AC: the base load it plans with is a forecast, and
EVs arriving later change the loading. ``margin_pu`` tightens its limits.

Forecasters (:class:`Forecaster`: ``forecaster(env, start, n) -> Forecast``):

* :class:`TrainMeanForecaster` (default): the mean over the scenario set's *train* days of each
  quantity at each step of the day (sell price AUD/kWh; PV kW per station; base-load
  multiplier), computed once per scenario set and kept on the forecaster instance (so on the
  policy, never global). When the env was given a plain list of days, train = test = that list
  and the mean includes the evaluated day itself.
* :class:`PerfectForecaster`: the day's true future. For tests and diagnostics only (with it
  and every EV known from step 0, the MPC is the oracle); it is not a controller.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from evsafe.baselines.oracle import ACModelCache, check_planning_args, power_actions
from evsafe.baselines.oracle_lp import (
    AC_MAX_ITERATIONS,
    LP_BACKENDS,
    OracleSchedule,
    lindistflow_voltages,
    oracle_problem_from_env,
    problem_injections,
    replay_voltages,
    solve_oracle_day,
    solve_oracle_day_ac,
)
from evsafe.baselines.receding_lp import RecedingDayLP
from evsafe.baselines.requirements import require_power_actions
from evsafe.data.base_load import base_load_kw
from evsafe.data.scenario import EVSessions, Scenario
from evsafe.envs import physics

#: Default extra limit margin of the MPC's AC-corrected limits, p.u. (see docs/baselines.md).
MPC_MARGIN_PU = 0.0
#: The MPC's tie-break between equally priced plans, AUD per kWh drawn and per step of delay
#: (``OracleProblem.early_charging_aud_per_kwh_step``): of two plans that cost the same it takes the
#: one that charges earlier, which leaves room for EVs it does not know yet (docs/baselines.md).
MPC_EARLY_CHARGING_AUD_PER_KWH_STEP = 1e-6
#: When :class:`MPCPolicy` plans again (``replan=``): ``"every_step"`` (the receding horizon of the
#: textbook: a new plan at every step with an EV connected) or ``"arrival"`` (a new plan when an EV
#: arrives, when no plan covers the step, and when the previous step's planned powers could not
#: be applied as planned; in between the plan's powers are applied).
REPLAN_RULES: tuple[str, ...] = ("every_step", "arrival")
#: LP back ends of :class:`MPCPolicy`: ``"warm"`` (one model per day, edited and re-solved from the
#: previous basis) and those of :data:`~evsafe.baselines.oracle_lp.LP_BACKENDS` (a fresh LP per solve).
MPC_LP_BACKENDS: tuple[str, ...] = ("warm", *LP_BACKENDS)
#: Energy by which an EV may differ from the plan before ``replan="arrival"`` plans again, kWh.
PLAN_DEVIATION_TOL_KWH = 1e-6


class Forecast(NamedTuple):
    """Forecasts for ``n`` consecutive steps of the day.

    Attributes:
        sell_aud_per_kwh: wholesale sell price, AUD/kWh, shape ``(n,)``.
        pv_kw: PV generation per station, kW, shape ``(n, n_stations)``.
        base_load_multiplier: base-load multiplier (dimensionless), shape ``(n,)``.
        buy_aud_per_kwh: buy price, AUD/kWh, shape ``(n,)``, or ``None``: the buy price known in
            advance (``Scenario.buy_ahead_aud_per_kwh``).
    """

    sell_aud_per_kwh: np.ndarray
    pv_kw: np.ndarray
    base_load_multiplier: np.ndarray
    buy_aud_per_kwh: np.ndarray | None = None


@runtime_checkable
class Forecaster(Protocol):
    """``forecaster(env, start, n)``: the :class:`Forecast` of steps ``start .. start + n - 1`` of
    the day ``env`` (the unwrapped :class:`~evsafe.envs.EVChargingGridEnv`) has loaded.

    A forecaster may read the env's configuration, its scenario set (e.g. the train days) and the
    step index; reading ``env.scenario`` beyond step ``start - 1`` is foresight
    (:class:`PerfectForecaster`).
    """

    def __call__(self, env: Any, start: int, n: int) -> Forecast:
        ...


class TrainMeanForecaster:
    """Mean over ``env.scenarios.days("train")`` of each quantity at each step of the day.

    Sell price (AUD/kWh), PV per station (kW) and base-load multiplier, averaged over the train
    days step by step (time of day), computed once per scenario set and cached on this instance.

    Raises (on call):
        ValueError: the train split is empty, or its days differ from the evaluated day in step
            count or station count (named).
    """

    def __init__(self) -> None:
        self._source: Any = None
        self._n_steps = -1
        self._profile: Forecast | None = None

    def profile(self, env: Any) -> Forecast:
        """The whole-day mean profile for ``env``'s scenario set, ``(n_steps,)`` / ``(n_steps, n_stations)``."""
        scenarios, n_steps = env.scenarios, env.scenario.n_steps
        if self._profile is None or self._source is not scenarios or self._n_steps != n_steps:
            days = tuple(scenarios.days("train"))
            if not days:
                raise ValueError("TrainMeanForecaster: the scenario set has no train days")
            for day in days:
                if day.n_steps != n_steps or day.n_stations != env.scenario.n_stations:
                    raise ValueError(
                        f"TrainMeanForecaster: train day {day.name!r} has {day.n_steps} steps and {day.n_stations} "
                        f"stations, the evaluated day {env.scenario.name!r} has {n_steps} and {env.scenario.n_stations}"
                    )
            self._profile = Forecast(
                sell_aud_per_kwh=np.mean([d.sell_aud_per_kwh for d in days], axis=0),
                pv_kw=np.mean([d.pv_kw for d in days], axis=0),
                base_load_multiplier=np.mean([d.base_load_multiplier for d in days], axis=0),
            )
            self._source, self._n_steps = scenarios, n_steps
        return self._profile

    def __call__(self, env: Any, start: int, n: int) -> Forecast:
        prof = self.profile(env)
        sl = slice(start, start + n)
        return Forecast(prof.sell_aud_per_kwh[sl].copy(), prof.pv_kw[sl].copy(), prof.base_load_multiplier[sl].copy())


class PersistenceForecaster:
    """A base forecast corrected by the latest measured deviation, which fades with a half-life.

    For the base-load multiplier the latest measurement is the previous step's (``t - 1``: the
    feeder's metered load of a step that has happened; the observation shows its effect in the
    voltages); for the sell price and PV it is the current step's (``t``: the observation shows
    both). With ``d`` the measured value minus the base forecast at that step, the forecast ``k``
    steps after the measurement is ``base + d 0.5^(k dt / half_life_h)`` (PV kept >= 0).
    Before the first step (``t = 0``) the base-load multiplier is not corrected. A buy-price
    forecast of the base (if it gives one) is passed on uncorrected.

    Args:
        base: the forecast to correct (default :class:`TrainMeanForecaster`).
        half_life_h: hours after which half of the measured deviation is left (> 0; ``inf``: it
            persists for the rest of the day).
    """

    def __init__(self, base: Forecaster | None = None, half_life_h: float = 2.0) -> None:
        if isinstance(half_life_h, bool) or not isinstance(half_life_h, (int, float)) or not half_life_h > 0:
            raise ValueError(f"PersistenceForecaster: half_life_h must be a number > 0 hours, got {half_life_h!r}")
        self.base: Forecaster = base if base is not None else TrainMeanForecaster()
        self.half_life_h = float(half_life_h)

    def __call__(self, env: Any, start: int, n: int) -> Forecast:
        sc, dt = env.scenario, env.scenario.dt_h
        fc = self.base(env, start, n)
        k = np.arange(n)
        fade = 0.5 ** (k * dt / self.half_life_h)
        sell = fc.sell_aud_per_kwh + (sc.sell_aud_per_kwh[start] - fc.sell_aud_per_kwh[0]) * fade
        pv = np.maximum(fc.pv_kw + (sc.pv_kw[start] - fc.pv_kw[0])[None, :] * fade[:, None], 0.0)
        mult = np.array(fc.base_load_multiplier, dtype=float)
        if start > 0:
            prev = self.base(env, start - 1, 1).base_load_multiplier[0]
            dev = sc.base_load_multiplier[start - 1] - prev
            mult = np.maximum(mult + dev * 0.5 ** ((k + 1) * dt / self.half_life_h), 0.0)
        return Forecast(sell, pv, mult, fc.buy_aud_per_kwh)


class PerfectForecaster:
    """The day's true sell and buy prices, PV and base load (perfect foresight). Test / diagnostic use only."""

    def __call__(self, env: Any, start: int, n: int) -> Forecast:
        sc = env.scenario
        sl = slice(start, start + n)
        return Forecast(sc.sell_aud_per_kwh[sl].copy(), sc.pv_kw[sl].copy(), sc.base_load_multiplier[sl].copy(),
                        sc.buy_aud_per_kwh[sl].copy())


def receding_scenario(env: Any, t: int, n: int, forecast: Forecast) -> Scenario:
    """The LP's day at step ``t``: steps ``t .. t + n - 1`` as steps ``0 .. n - 1`` (see the module docstring).

    Reads, of the day ``env`` has loaded, only: the buy price of step ``t`` and what is known in
    advance of the later ones (``Scenario.buy_ahead_aud_per_kwh``; the forecaster's buy price
    where it gives one), the sell price and PV of step ``t`` (observed), and the EVs connected at step ``t`` (their
    current energy ``env.energy_kwh``, declared departure, target and battery limits). An EV that
    leaves after the horizon (``d > t + n``) leaves at its end in the receding day, with the target
    lowered by what full-power charging can still add after it:
    ``max(E^dem - (d - t - n) P^ch eta^ch dt, E^min)``.

    Args:
        env: the unwrapped env after ``reset`` (step ``t`` not yet played).
        t: the current step.
        n: steps in the receding day (``1 <= n <= n_steps - t``).
        forecast: the forecaster's values for steps ``t .. t + n - 1``.
    """
    sc, sch, layout = env.scenario, env.schedule, env.layout
    dt = sc.dt_h
    sell = np.array(forecast.sell_aud_per_kwh, dtype=float)
    pv = np.array(forecast.pv_kw, dtype=float)
    sell[0] = sc.sell_aud_per_kwh[t]  # observed at step t (the observation shows it)
    pv[0] = sc.pv_kw[t]
    ahead = sc.buy_ahead_aud_per_kwh[t:t + n] if forecast.buy_aud_per_kwh is None else forecast.buy_aud_per_kwh
    buy = np.array(ahead, dtype=float)  # the published TOU tariff, or a spot tariff's forecast
    buy[0] = sc.buy_aud_per_kwh[t]  # observed at step t
    chargers = np.flatnonzero(sch.session[t] >= 0)
    station = layout.station[chargers]
    departure_rel = sch.departure_step[t, chargers].astype(np.int64) - t
    leaves_inside = departure_rel <= n
    e_min, e_max = sch.e_min_kwh[t, chargers], sch.e_max_kwh[t, chargers]
    e_now = np.clip(np.asarray(env.energy_kwh, dtype=float)[chargers], e_min, e_max)
    target = sch.e_target_kwh[t, chargers]
    reachable_after = (departure_rel - n) * layout.charge_kw[chargers] * sch.eta_ch[t, chargers] * dt
    target = np.where(leaves_inside, target, np.maximum(target - reachable_after, e_min))
    sessions = EVSessions(
        station=station, charger=chargers - layout.offsets[station], arrival_step=np.zeros(len(chargers)),
        departure_step=np.minimum(departure_rel, n), e_arrival_kwh=e_now, e_target_kwh=target,
        capacity_kwh=sch.capacity_kwh[t, chargers], e_min_kwh=e_min, e_max_kwh=e_max,
        eta_ch=sch.eta_ch[t, chargers], eta_dis=sch.eta_dis[t, chargers],
    )
    return Scenario(f"{sc.name}[t={t}]", dt, buy, sell, 0.5 * (buy + sell), pv,
                    np.array(forecast.base_load_multiplier, dtype=float), sessions, EVSessions.empty(), sc.weekday)


class MPCPolicy:
    """Receding-horizon control with the oracle's LP (see the module docstring and :func:`mpc`).

    Attributes:
        solve_times_s: wall time of each step's planning (forecast, receding day, AC replays and
            LP solves), seconds, one entry per step at which an EV was connected, over every day
            played (steps with no EV need no LP: the action is idle, nothing is recorded).
        iterations: LP solves of each recorded step.
        plan: the last step's plan, an :class:`~evsafe.baselines.oracle_lp.OracleSchedule` of its
            receding day (its step 0 is the step it was made at), or ``None``.
    """

    def __init__(self, horizon_steps: int | None = None, forecaster: Forecaster | None = None,
                 voltage_limits: bool = True, voltage_model: str = "ac", margin_pu: float = MPC_MARGIN_PU,
                 ac_iterations_per_step: int = 3, max_iterations: int = AC_MAX_ITERATIONS,
                 replan: str = "every_step", lp_backend: str = "warm",
                 early_charging_aud_per_kwh_step: float = MPC_EARLY_CHARGING_AUD_PER_KWH_STEP):
        check_planning_args(voltage_model, max_iterations, margin_pu, "mpc")
        if replan not in REPLAN_RULES:
            raise ValueError(f"mpc: replan must be one of {REPLAN_RULES}, got {replan!r}")
        if lp_backend not in MPC_LP_BACKENDS:
            raise ValueError(f"mpc: lp_backend must be one of {MPC_LP_BACKENDS}, got {lp_backend!r}")
        if horizon_steps is not None and (isinstance(horizon_steps, bool) or not isinstance(horizon_steps, (int, np.integer))
                                          or horizon_steps < 1):
            raise ValueError(f"mpc: horizon_steps must be None (to the end of the day) or an int >= 1, got {horizon_steps!r}")
        if isinstance(ac_iterations_per_step, bool) or not isinstance(ac_iterations_per_step, (int, np.integer)) \
                or ac_iterations_per_step < 1:
            raise ValueError(f"mpc: ac_iterations_per_step must be an int >= 1, got {ac_iterations_per_step!r}")
        if forecaster is not None and not callable(forecaster):
            raise ValueError(f"mpc: forecaster must be callable as forecaster(env, start, n), got {forecaster!r}")
        eps = early_charging_aud_per_kwh_step
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not (np.isfinite(eps) and 0.0 <= eps < 1e-2):
            raise ValueError(f"mpc: early_charging_aud_per_kwh_step must be a number in [0, 0.01) AUD, got {eps!r}")
        self.horizon_steps = None if horizon_steps is None else int(horizon_steps)
        self.forecaster: Forecaster = forecaster if forecaster is not None else TrainMeanForecaster()
        self.voltage_limits = bool(voltage_limits)
        self.voltage_model = voltage_model
        self.margin_pu = float(margin_pu)
        self.ac_iterations_per_step = int(ac_iterations_per_step)
        self.max_iterations = int(max_iterations)
        self.replan = replan
        self.lp_backend = lp_backend
        self.early_charging_aud_per_kwh_step = float(early_charging_aud_per_kwh_step)
        self.solve_times_s: list[float] = []
        self.iterations: list[int] = []
        self.plan: OracleSchedule | None = None
        self._ac = ACModelCache()
        self._problem_env: Any = None
        self._problem = None
        self._bus_mean_source: Any = None
        self._bus_mean: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def mean_solve_time_s(self) -> float:
        """Mean of :attr:`solve_times_s`, seconds (NaN before any solve)."""
        return float(np.mean(self.solve_times_s)) if self.solve_times_s else float("nan")

    @property
    def max_solve_time_s(self) -> float:
        """Max of :attr:`solve_times_s`, seconds (NaN before any solve)."""
        return float(np.max(self.solve_times_s)) if self.solve_times_s else float("nan")

    def begin_day(self, env: Any) -> None:
        require_power_actions(env, "mpc")
        self._env = env
        if self._problem_env is not env:
            self._problem = oracle_problem_from_env(env, voltage_limits=self.voltage_limits)._replace(
                early_charging_aud_per_kwh_step=self.early_charging_aud_per_kwh_step)
            self._problem_env = env
        self._receding = (RecedingDayLP(env, self._problem)
                          if self.lp_backend == "warm" and self.horizon_steps is None else None)
        self.plan = None
        self._plan_start = -1
        self._plan_ev_kw: np.ndarray | None = None  # (steps, n_stations): the last plan's station EV power, kW
        self._expected_kwh: np.ndarray | None = None  # each charger's energy the plan expects now, kWh

    def act(self, obs: np.ndarray) -> np.ndarray:
        env = self._env
        t = int(env.t)
        n = env.n_steps - t if self.horizon_steps is None else min(self.horizon_steps, env.n_steps - t)
        trade = np.array([env.scenario.buy_aud_per_kwh[t] >= env.scenario.sell_aud_per_kwh[t]])
        if not np.any(env.schedule.session[t] >= 0):  # nothing to control: idle, no plan to carry on
            self.plan, self._plan_ev_kw, self._expected_kwh = None, None, None
            return power_actions(np.zeros((1, env.n_chargers)), trade, env)[0]
        if self.replan == "arrival" and self._plan_covers(env, t):
            p_kw = self.plan.p_kw[t - self._plan_start]
            self._expect(env, t, p_kw)
            return power_actions(p_kw[None, :], trade, env)[0]
        start = time.perf_counter()
        forecast = self._forecast(env, t, n)
        day = receding_scenario(env, t, n, forecast)
        schedule = self._solve(env, day, t)
        self.solve_times_s.append(time.perf_counter() - start)
        self.iterations.append(int(schedule.iterations))
        self.plan = schedule
        self._plan_start = t
        self._plan_ev_kw = schedule.p_kw @ env.layout.station_sum_matrix().T
        self._expect(env, t, schedule.p_kw[0])
        return power_actions(schedule.p_kw[:1], trade, env)[0]

    def _plan_covers(self, env: Any, t: int) -> bool:
        """Whether the last plan still holds at step ``t`` under ``replan="arrival"``: it covers the
        step, no EV arrives at it, and every EV holds the energy the plan expected (its powers of
        step ``t - 1`` were applied as planned)."""
        if self.plan is None or t - self._plan_start >= self.plan.p_kw.shape[0]:
            return False
        if np.any(env.schedule.arriving[t]) or self._expected_kwh is None:
            return False
        stayed = env.schedule.connected[t] > 0
        return bool(np.all(np.abs(np.asarray(env.energy_kwh)[stayed] - self._expected_kwh[stayed])
                           <= PLAN_DEVIATION_TOL_KWH))

    def _expect(self, env: Any, t: int, p_kw: np.ndarray) -> None:
        """Record each charger's energy after step ``t`` if ``p_kw`` is applied (eq. 4), kWh."""
        sch = env.schedule
        delta = physics.battery_energy_change_kwh(p_kw, sch.eta_ch[t], sch.eta_dis[t], env.scenario.dt_h)
        self._expected_kwh = np.asarray(env.energy_kwh, dtype=float) + delta * sch.connected[t]

    def _forecast(self, env: Any, t: int, n: int) -> Forecast:
        fc = self.forecaster(env, t, n)
        shapes = {"sell_aud_per_kwh": (n,), "pv_kw": (n, env.n_stations), "base_load_multiplier": (n,),
                  "buy_aud_per_kwh": (n,)}
        for name, shape in shapes.items():
            if name == "buy_aud_per_kwh" and fc.buy_aud_per_kwh is None:  # the buy price known in advance
                continue
            value = np.asarray(getattr(fc, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"mpc: forecaster {type(self.forecaster).__name__} returned {name} of shape "
                                 f"{value.shape} (finite: {bool(np.all(np.isfinite(value)))}) for steps {t}..{t + n - 1}, "
                                 f"expected finite values of shape {shape}")
        return fc

    def _bus_base_forecast(self, env: Any, day: Scenario, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Under ``base_load: network``: each bus's forecast base load of the receding day (kW, kvar,
        ``(n, n_bus)``): the train days' mean per-bus base load at each step, scaled by the forecast
        multiplier over the train days' mean multiplier (so the default forecaster gives the mean)."""

        if self._bus_mean_source is not env.scenarios:
            days = tuple(env.scenarios.days("train"))
            tables = [base_load_kw(env.network, d, "network") for d in days]
            self._bus_mean = (np.mean([p for p, _ in tables], axis=0), np.mean([q for _, q in tables], axis=0),
                              np.mean([d.base_load_multiplier for d in days], axis=0))
            self._bus_mean_source = env.scenarios
        mean_p, mean_q, mean_m = self._bus_mean
        sl = slice(t, t + day.n_steps)
        ratio = np.divide(day.base_load_multiplier, mean_m[sl], out=np.ones(day.n_steps), where=mean_m[sl] > 0)
        return mean_p[sl] * ratio[:, None], mean_q[sl] * ratio[:, None]

    def _solve(self, env: Any, day: Scenario, t: int) -> OracleSchedule:
        pb = self._problem
        if pb.base_load is not None:  # base_load: network; the receding day is no SimBench day
            tables = self._bus_base_forecast(env, day, t)
            pb = pb._replace(base_load=lambda _day: tables)
        lp = self._warm_lp(env, day, t, pb)
        backend = "highs" if self.lp_backend == "warm" else self.lp_backend
        if not (self.voltage_limits and self.voltage_model == "ac"):
            if lp is not None:
                return lp(None, pb.limit_margin_pu)
            return solve_oracle_day(day, pb, exclusivity="first_step", backend=backend)
        ac = self._ac.get(env)
        inj = problem_injections(day, pb)  # the forecast base load, not the day's
        n = day.n_steps
        ref_ev_kw = np.zeros((n, env.n_stations))  # reference: every charger idle ...
        fresh = self._plan_ev_kw is None
        if not fresh:  # ... except where the previous plan covers the step
            k = t - self._plan_start
            m = min(self._plan_ev_kw.shape[0] - k, n)
            if m > 0:
                ref_ev_kw[:m] = self._plan_ev_kw[k:k + m]
            else:
                fresh = True
        ref_net = ref_ev_kw - day.pv_kw
        offset = replay_voltages(ref_net, inj, ac) - lindistflow_voltages(day, pb, ref_net)
        iterations = self.max_iterations if fresh else self.ac_iterations_per_step
        return solve_oracle_day_ac(day, pb, ac, injections=inj, max_iterations=iterations, margin_pu=self.margin_pu,
                                   refine=False, initial_offset_pu=offset, exclusivity="first_step",
                                   backend=backend, lp=lp)

    def _warm_lp(self, env: Any, day: Scenario, t: int, pb: Any):
        """The day's warm model brought to step ``t`` (steps before it retired, EVs that arrived
        added, every connected EV at its current energy), as ``lp(offset, margin)``; ``None``
        without one."""
        lp = self._receding
        if lp is None:
            return None
        lp.retire_before(t)
        sch = env.schedule
        for c in np.flatnonzero(sch.session[t] >= 0):
            sid = int(sch.session[t, c])
            e_min, e_max = float(sch.e_min_kwh[t, c]), float(sch.e_max_kwh[t, c])
            e_now = min(max(float(env.energy_kwh[c]), e_min), e_max)
            if sid not in lp.sessions:
                lp.add_session(sid, int(c), t, int(sch.departure_step[t, c]) - 1, e_now, float(sch.e_target_kwh[t, c]),
                               e_min, e_max, float(sch.capacity_kwh[t, c]), float(sch.eta_ch[t, c]),
                               float(sch.eta_dis[t, c]))
            else:
                lp.set_energy(sid, t, e_now)
        return lambda offset, margin: lp.solve(t, day, offset, margin, problem=pb)


def mpc(horizon_steps: int | None = None, forecaster: Forecaster | None = None, voltage_limits: bool = True,
        voltage_model: str = "ac", margin_pu: float = MPC_MARGIN_PU, ac_iterations_per_step: int = 3,
        max_iterations: int = AC_MAX_ITERATIONS, replan: str = "every_step", lp_backend: str = "warm",
        early_charging_aud_per_kwh_step: float = MPC_EARLY_CHARGING_AUD_PER_KWH_STEP) -> MPCPolicy:
    """A model-predictive controller that re-solves the oracle's LP every step on what is known then.

    Args:
        horizon_steps: steps planned ahead, the current one included; ``None`` (default): to the
            end of the day.
        forecaster: sell price, PV and base-load forecasts (:class:`Forecaster`); default
            :class:`TrainMeanForecaster` (train-day means per time of day).
        voltage_limits: keep the voltage limits of eq. (10); ``False`` ignores voltages.
        voltage_model: ``"ac"`` (default): AC-corrected LinDistFlow limits (offsets from an AC
            replay of the previous step's plan under the forecast base load); ``"lindistflow"``:
            the paper's LinDistFlow limits.
        margin_pu: the AC-corrected limits are tightened by this much, p.u.
        ac_iterations_per_step: most LP solves per step of the AC iteration after the first step
            (>= 1); a step stops at its first plan whose AC replay (under the forecast) has no
            unplanned violation, usually the first.
        max_iterations: LP solves of the AC iteration where no previous plan exists (first step).
        replan: when to plan again, one of :data:`REPLAN_RULES` (``"every_step"``, default, or
            ``"arrival"``: at arrivals and wherever the last plan no longer holds).
        lp_backend: the LP back end, one of :data:`MPC_LP_BACKENDS`: ``"warm"`` (default: one HiGHS
            model per day edited between solves, :class:`~evsafe.baselines.receding_lp.RecedingDayLP`;
            with ``horizon_steps`` set, ``"highs"`` is used), ``"highs"`` (a fresh HiGHS model per
            solve) or ``"cvxpy"`` (the reference formulation).
        early_charging_aud_per_kwh_step: tie-break between equally priced plans, AUD per kWh and
            step of delay (default :data:`MPC_EARLY_CHARGING_AUD_PER_KWH_STEP`; 0: none).

    Raises:
        ValueError: a bad argument (named).
    """
    return MPCPolicy(horizon_steps=horizon_steps, forecaster=forecaster, voltage_limits=voltage_limits,
                     voltage_model=voltage_model, margin_pu=margin_pu, ac_iterations_per_step=ac_iterations_per_step,
                     max_iterations=max_iterations, replan=replan, lp_backend=lp_backend,
                     early_charging_aud_per_kwh_step=early_charging_aud_per_kwh_step)


__all__ = ["MPC_EARLY_CHARGING_AUD_PER_KWH_STEP", "MPC_LP_BACKENDS", "MPC_MARGIN_PU", "PLAN_DEVIATION_TOL_KWH", "REPLAN_RULES", "Forecast", "Forecaster", "MPCPolicy", "PerfectForecaster", "TrainMeanForecaster",
           "mpc", "receding_scenario"]
