"""The perfect-foresight oracle as a policy: solve the day's LP, then replay it through the env.

``oracle()`` plans on AC-corrected LinDistFlow voltages (:func:`~evsafe.baselines.oracle_lp.solve_oracle_day_ac`),
so its schedule is safe under exact AC wherever the day allows; ``oracle(voltage_model="lindistflow")``
is the paper's model (the LP with the LinDistFlow limits of eqs. 10-11, unchanged);
``oracle(voltage_limits=False)`` ignores voltages (the cost floor of every policy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evsafe.baselines.oracle_lp import (
    AC_MARGIN_PU,
    AC_MAX_ITERATIONS,
    OracleSchedule,
    oracle_problem_from_env,
    solve_oracle_day,
    solve_oracle_day_ac,
    with_ac_report,
)
from evsafe.baselines.requirements import require_power_actions
from evsafe.envs import physics
from evsafe.grid.voltage import LightSimAC, PowerFlowDivergedError

#: Voltage models the oracle (and the MPC) can plan its limits on.
PLANNING_VOLTAGE_MODELS: tuple[str, ...] = ("ac", "lindistflow")


def check_planning_args(voltage_model: str, max_iterations: int, margin_pu: float, policy: str) -> None:
    """Validate the voltage-planning arguments shared by :func:`oracle` and :func:`~evsafe.baselines.mpc`.

    Raises:
        ValueError: naming the bad argument and its value.
    """
    if voltage_model not in PLANNING_VOLTAGE_MODELS:
        raise ValueError(f"{policy}: voltage_model must be one of {PLANNING_VOLTAGE_MODELS}, got {voltage_model!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ValueError(f"{policy}: max_iterations must be an int >= 1, got {max_iterations!r}")
    if isinstance(margin_pu, bool) or not isinstance(margin_pu, (int, float)) or not np.isfinite(margin_pu) \
            or not 0.0 <= margin_pu < 0.05:
        raise ValueError(f"{policy}: margin_pu must be a number in [0, 0.05) p.u., got {margin_pu!r}")


def power_actions(p_kw: np.ndarray, trade: np.ndarray, env: Any) -> np.ndarray:
    """Charger powers and trading flags as the paper's ``"power"`` actions, ``(n_steps, n_chargers + n_stations)``.

    Charger action ``p / P^ch`` when charging and ``p / P^disch`` when discharging (kW / kW), trading
    action ``+1`` (trade everything) where ``trade`` is ``True`` (retail >= wholesale), else ``-1``.

    Args:
        p_kw: signed charger powers, kW, ``(n_steps, n_chargers)``.
        trade: trading flags, ``(n_steps,)``.
        env: the unwrapped env (its ``layout`` and ``n_stations``).
    """
    p = np.atleast_2d(p_kw)
    charge_kw, discharge_kw = env.layout.charge_kw, env.layout.discharge_kw
    a_ch = physics.power_to_action(p, charge_kw, discharge_kw)
    a_tr = np.where(np.atleast_1d(trade), 1.0, -1.0)[:, None] * np.ones((1, env.n_stations))
    return np.clip(np.hstack([a_ch, a_tr]), -1.0, 1.0)


class ACModelCache:
    """One exact AC model (:class:`~evsafe.grid.voltage.LightSimAC`) per env network, built on first use.

    Held by a policy instance (no global state); the model's tolerance is the env's ``ac_tol_pu``.
    """

    def __init__(self) -> None:
        self._network: Any = None
        self._model: Any = None

    def get(self, env: Any):
        """The AC model of ``env``'s network (rebuilt when the network object changes)."""
        if self._model is None or self._network is not env.network:
            self._model = LightSimAC(env.network, tol_pu=env.config.ac_tol_pu)
            self._network = env.network
        return self._model


class OraclePolicy:
    """Plays the optimal schedule of the day, knowing all of it (see :func:`oracle`).

    ``act`` returns the schedule's charger powers as the paper's power actions
    (:func:`power_actions`). Replaying through the env makes its metrics come from the same
    code as every other policy's. ``schedules`` keeps each solved day
    (:class:`~evsafe.baselines.oracle_lp.OracleSchedule`: objective, slack, binaries, AC
    iterations, AC / LinDistFlow VVN of the schedule and the AC VVN of the idle day).
    """

    def __init__(self, voltage_limits: bool = True, voltage_model: str = "ac",
                 max_iterations: int = AC_MAX_ITERATIONS, margin_pu: float = AC_MARGIN_PU,
                 refine: bool = True, ac_report: bool = True):
        check_planning_args(voltage_model, max_iterations, margin_pu, "oracle")
        self.voltage_limits = bool(voltage_limits)
        self.voltage_model = voltage_model
        self.max_iterations = int(max_iterations)
        self.margin_pu = float(margin_pu)
        self.refine = bool(refine)
        self.ac_report = bool(ac_report)
        self.schedules: list[OracleSchedule] = []
        self._ac = ACModelCache()

    def begin_day(self, env: Any) -> None:
        require_power_actions(env, "oracle")
        self._env = env
        problem = oracle_problem_from_env(env, voltage_limits=self.voltage_limits)
        if self.voltage_limits and self.voltage_model == "ac":
            schedule = solve_oracle_day_ac(env.scenario, problem, self._ac.get(env), injections=env.bus_injections,
                                           max_iterations=self.max_iterations, margin_pu=self.margin_pu,
                                           refine=self.refine)
        else:
            schedule = solve_oracle_day(env.scenario, problem)
            if self.ac_report:
                schedule = self._with_report(schedule, env, problem)
        self.schedules.append(schedule)
        self._actions = power_actions(schedule.p_kw, schedule.trade, env)

    def _with_report(self, schedule: OracleSchedule, env: Any, problem) -> OracleSchedule:
        try:
            return with_ac_report(schedule, env.scenario, problem, self._ac.get(env), injections=env.bus_injections)
        except PowerFlowDivergedError:
            return schedule  # the report is context only: AC fields stay None where AC has no solution

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._actions[self._env.t]


def oracle(voltage_limits: bool = True, voltage_model: str = "ac", max_iterations: int = AC_MAX_ITERATIONS,
           margin_pu: float = AC_MARGIN_PU, refine: bool = True, ac_report: bool = True) -> OraclePolicy:
    """The perfect-foresight optimum of each day (eq. 13 subject to eqs. 1-5, 7-8 and 10).

    Args:
        voltage_limits: keep the voltage limits of eq. (10); ``False`` ignores voltages and gives
            the cost floor of every policy (no AC iteration; ``voltage_model`` is not used).
        voltage_model: what the limits are planned on. ``"ac"`` (default): LinDistFlow corrected
            by a per-bus, per-step offset ``v_ac - v_lin`` and iterated until the schedule's exact
            AC replay has no violation the day does not force
            (:func:`~evsafe.baselines.oracle_lp.solve_oracle_day_ac`, docs/baselines.md).
            ``"lindistflow"``: the paper's model, the LinDistFlow limits alone (safe under
            LinDistFlow, not under AC).
        max_iterations: most LP solves of the AC iteration (>= 1; ``"ac"`` only).
        margin_pu: the AC-corrected limits are tightened by this much, p.u. (``"ac"`` only).
        refine: after the first iterate that is safe under AC, go on iterating for a cheaper safe
            one (``"ac"`` only; ``False`` stops at the first safe iterate).
        ac_report: with ``"lindistflow"`` or without limits, still replay each schedule under
            AC to fill its AC fields (``ac_vvn``, ``ac_vvn_idle``, ...); the schedule is unchanged.

    Raises:
        ValueError: an unknown ``voltage_model`` or a bad ``max_iterations`` / ``margin_pu``.
    """
    return OraclePolicy(voltage_limits=voltage_limits, voltage_model=voltage_model, max_iterations=max_iterations,
                        margin_pu=margin_pu, refine=refine, ac_report=ac_report)
