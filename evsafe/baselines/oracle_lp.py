"""Perfect-foresight optimal schedule of one day: the paper's problem as a linear program.

Minimises eq. (13) — energy cost, battery degradation (eq. 6) and the unmet-demand penalty
(eq. 12) — subject to eqs. (1)-(5) (charger limits, battery dynamics and energy bounds,
only connected EVs draw power) and, optionally, the voltage limits (eq. 10) on the
LinDistFlow voltages (eqs. 7-8 and 11), knowing the whole day in advance (prices, PV, base
load, every EV's arrival, departure and demand). Solved with HiGHS: the LP's sparse matrix built
directly (``backend="highs"``, the default) or stated in cvxpy (``backend="cvxpy"``, the reference).

Formulation (``k`` runs over the connected (step, charger) pairs; powers kW, energies kWh):

* ``0 <= p^ch_k <= P^ch``, ``0 <= p^dis_k <= P^disch`` (eqs. 1-2, binary ``z`` relaxed, see below);
* ``E_k = E^arr + dt sum_{k' <= k, same session} (eta^ch p^ch_k' - p^dis_k' / eta^disch)`` and
  ``E^min <= E_k <= E^max`` (eqs. 4-5);
* station net power ``N_{t,s} = sum_k (p^ch_k - p^dis_k) - PV_{t,s}``;
* energy cost per step: with full inter-station trading every station's surplus meets the
  others' deficit, so the system buys ``max(sum_s N_{t,s}, 0)`` and sells ``max(-sum_s N_{t,s}, 0)``:
  ``cost_t = max(kappa^buy_t N_t, kappa^sell_t N_t) dt`` (convex when ``kappa^buy >= kappa^sell``);
  at steps where the wholesale price exceeds the retail price trading only loses money,
  stations trade nothing and each station's bill ``min(kappa^buy N, kappa^sell N)`` is concave,
  so a binary per (step, station) picks its import/export side (a small MILP, HiGHS);
* degradation ``kappa^batt 0.5 |dE_k| / (E^cap L^cyc)`` through an epigraph variable (eq. 6);
* unmet demand ``sigma (E^dem - E_dep)^+`` through an epigraph variable (eq. 12);
* voltages ``v_t = v_base_t + S_p[:, station buses] N_t (+ offset_t)`` within ``[V_lower, V_upper]``
  (eq. 10; LinDistFlow, eq. 11, is linear, so this is exact for that model). When the limits
  cannot be met on a day (base load alone violates them) each bus-step gets a slack ``s >= 0``
  penalised at ``slack_penalty_aud_per_pu`` and the total slack is reported.

AC correction (:func:`solve_oracle_day_ac`): LinDistFlow neglects losses and sits above the
exact AC voltages by up to a few thousandths of a p.u., so a schedule that meets the LinDistFlow
limits can violate under AC. An optional per-step, per-bus ``offset`` (argument
``voltage_offset_pu`` of :func:`solve_oracle_day`, shape ``(n_steps, n_bus)``, default zero: the
paper's model exactly) is added to the LinDistFlow voltages in eq. (10); the AC iteration sets it
to ``v_ac - v_lin`` of the previous schedule, replayed under exact AC, and solves again until the
replay has no violation that the LP did not plan through its slack (docs/baselines.md).

Exclusivity (eqs. 1-3): with ``eta^ch eta^disch < 1`` charging and discharging one EV at the
same time only burns energy, so the relaxation is exact unless burning energy pays (negative
wholesale prices with an export surplus). The solution is checked; wherever it does both,
a binary ``z`` is added for those pairs and the problem is solved again (repeated until no
pair does both), so the returned schedule never charges and discharges one EV at once. When
``max_rounds`` rounds of that are not enough (many interchangeable EVs: the relaxation moves the
burning to another EV of the same step each round), every connected charger of each step where
it happened gets a binary, for up to ``max_rounds`` more rounds.

Solves print nothing: HiGHS runs with ``output_flag=False`` (under cvxpy also ``verbose=False``), and
the banner HiGHS's C++ code writes to the process's stdout when a process builds its first
``highspy.Highs`` ("Running HiGHS ... Copyright ...", before any option can turn it off) is
sent to the null device (see :func:`_native_stdout_silenced`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import NamedTuple

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from evsafe.data.base_load import base_load_kw
from evsafe.data.scenario import Scenario
from evsafe.envs.physics import voltage_violation_amount, voltage_violation_number
from evsafe.envs.schedule import build_charger_schedule
from evsafe.grid.stations import ChargerLayout, StationSpec
from evsafe.grid.voltage import LinDistFlow, PowerFlowDivergedError

#: Power below which a charge or discharge is considered zero when checking exclusivity, kW.
EXCLUSIVITY_TOL_KW = 1e-6


class OracleProblem(NamedTuple):
    """Everything the LP needs besides the scenario (units in the names)."""

    stations: tuple[StationSpec, ...]
    sensitivity_pu_per_kw: np.ndarray  # (n_bus, n_bus): dv/dp of LinDistFlow
    sensitivity_pu_per_kvar: np.ndarray  # (n_bus, n_bus)
    v0_pu: float | np.ndarray  # slack voltage, or per bus the no-load voltage (transformer taps), p.u.
    base_p_kw: np.ndarray  # (n_bus,) nominal base load
    base_q_kvar: np.ndarray  # (n_bus,)
    v_lower_pu: float
    v_upper_pu: float
    sigma_aud_per_kwh: float
    kappa_batt_aud: float
    cycle_life: float
    voltage_limits: bool = True
    slack_penalty_aud_per_pu: float = 1e4
    limit_margin_pu: float = 1e-7  # the LP keeps this far inside the limits, so the env's strict
    # comparisons never count a solver-tolerance touch of V_lower as a violation
    # per-bus base load of a day, (p_kw, q_kvar) each (n_steps, n_bus) (the env's base_load
    # "network"); None: base_p_kw / base_q_kvar x the scenario's base_load_multiplier ("mix")
    base_load: Callable[[Scenario], tuple[np.ndarray, np.ndarray]] | None = None
    # tie-break of equally priced schedules: a cost of this much per kWh drawn and per step of
    # delay (step k of the day costs k x this per kWh), so of two plans that cost the same the LP
    # takes the one that charges earlier (the MPC's; 0, the oracle's: the paper's objective exactly).
    # Not part of objective_aud.
    early_charging_aud_per_kwh_step: float = 0.0


class OracleSchedule(NamedTuple):
    """The optimal day.

    Attributes:
        p_kw: signed charger power per step, kW (+ charge / - discharge), shape ``(n_steps, n_chargers)``.
        trade: whether stations trade at each step (``True`` where retail >= wholesale), shape ``(n_steps,)``.
        objective_aud: optimal eq. (13) cost of the day (without the voltage-slack penalty), AUD.
        voltage_slack_pu: total voltage-limit slack used (0 when the limits were feasible), p.u.
        v_pu: the voltages the LP planned with, ``v_lin + offset_pu``, p.u., shape ``(n_steps, n_bus)``
            (the LinDistFlow voltages of the schedule when the offset is zero).
        binaries: number of exclusivity and import/export binaries the solve needed.
        status: cvxpy status string of the final solve.
        offset_pu: voltage offset the final LP used (eq. 10 sees ``v_lin + offset``), p.u.,
            ``(n_steps, n_bus)``; zeros for the paper's LinDistFlow limits; for the AC iteration
            ``v_ac - v_lin`` of the previous iterate minus its backoff.
        v_lindistflow_pu: LinDistFlow voltages of the schedule (eq. 11), p.u., ``(n_steps, n_bus)``.
        vvn_lindistflow: bus-steps of ``v_lindistflow_pu`` outside ``[V_lower, V_upper]`` (eq. 14, strict).
        voltage_model: the voltages the limits were planned on: ``"lindistflow"`` (the paper's),
            ``"ac"`` (AC-corrected LinDistFlow, :func:`solve_oracle_day_ac`) or ``"none"``
            (``voltage_limits=False``).
        iterations: LP solves of the AC iteration that produced this schedule (1 without it).
        ac_vvn: VVN (eq. 14) of the schedule replayed under exact AC, bus-steps; ``None`` if not replayed.
        ac_vva_pu: VVA (eq. 15) of that replay, p.u.; ``None`` if not replayed.
        ac_vvn_idle: AC VVN of the same day with every charger idle (base load and PV alone), for context.
        ac_vvn_excess: AC-violating bus-steps the idle day does not force (:func:`excess_violations`):
            the schedule causes them or makes the idle day's violation worse; 0 means the schedule
            is nowhere less safe under AC than leaving every charger idle.
        ac_vvn_unplanned: AC-violating bus-steps that the LP planned inside the band
            (:func:`unplanned_violations`); 0 is the AC iteration's stopping rule.
        v_ac_pu: AC voltages of the schedule, p.u., ``(n_steps, n_bus)``; ``None`` if not replayed.
        iteration_log: one ``(ac_vvn_unplanned, ac_vvn_excess, ac_vvn, objective_aud)`` per LP
            solve of the AC iteration, in order (empty without it).
    """

    p_kw: np.ndarray
    trade: np.ndarray
    objective_aud: float
    voltage_slack_pu: float
    v_pu: np.ndarray
    binaries: int
    status: str
    offset_pu: np.ndarray | None = None
    v_lindistflow_pu: np.ndarray | None = None
    vvn_lindistflow: int = 0
    voltage_model: str = "lindistflow"
    iterations: int = 1
    ac_vvn: int | None = None
    ac_vva_pu: float | None = None
    ac_vvn_idle: int | None = None
    ac_vvn_excess: int | None = None
    ac_vvn_unplanned: int | None = None
    v_ac_pu: np.ndarray | None = None
    iteration_log: tuple[tuple[int, int, int, float], ...] = ()


class OracleError(RuntimeError):
    """The LP could not be solved (solver failure or an infeasible day without slack)."""


#: Where :func:`solve_oracle_day` enforces exclusivity (eqs. 1-3: no EV charges and discharges at
#: once). ``"all"`` (the oracle's): at every step, binaries added round by round for the
#: (step, charger) pairs where the relaxation does both. ``"first_step"`` (the MPC's): only at
#: step 0, the one step an MPC applies; later steps keep the relaxation (they may plan to burn a
#: forecast PV surplus at a negative price, a slightly optimistic future), which avoids the
#: whack-a-mole of binaries over many interchangeable EVs on long negative-price spells of a
#: forecast (docs/baselines.md has the measured cost of the alternative).
EXCLUSIVITY_RULES: tuple[str, ...] = ("all", "first_step")


def solve_oracle_day(scenario: Scenario, problem: OracleProblem, max_rounds: int = 10,
                     voltage_offset_pu: np.ndarray | None = None, exclusivity: str = "all",
                     backend: str = "highs") -> OracleSchedule:
    """Solve one day (see the module docstring).

    Args:
        scenario: the day (perfect foresight: every price, PV, base load and EV of it).
        problem: network, limits and cost coefficients.
        max_rounds: rounds of exclusivity binaries per (step, charger) pair that did both, and
            then as many rounds binding every connected charger of such a step, before giving up.
        exclusivity: at which steps a schedule may not charge and discharge one EV at once,
            see :data:`EXCLUSIVITY_RULES` (``"first_step"``: the later steps of ``p_kw`` are the
            net power ``p^ch - p^dis`` of the relaxation).
        voltage_offset_pu: per-step, per-bus correction added to the LinDistFlow voltages in the
            limits of eq. (10): the LP constrains ``v_lin[t, b] + offset[t, b]``, p.u., shape
            ``(n_steps, n_bus)``. ``None`` (default) is zero everywhere: the paper's LinDistFlow
            limits, exactly as before the offset existed. :func:`solve_oracle_day_ac` sets it
            to ``v_ac - v_lin`` of the previous iterate.
        backend: ``"highs"`` (default): the LP's matrix built directly and solved by HiGHS;
            ``"cvxpy"``: the same problem stated in cvxpy (the reference), see :data:`LP_BACKENDS`.

    Returns:
        The schedule; its AC fields (``ac_vvn`` ...) are ``None`` (no AC replay is done here).

    Raises:
        OracleError: solver failure, or exclusivity not reached in ``max_rounds``.
        ValueError: ``voltage_offset_pu`` has the wrong shape or non-finite entries, or an
            unknown ``exclusivity``.
    """
    if exclusivity not in EXCLUSIVITY_RULES:
        raise ValueError(f"solve_oracle_day: exclusivity must be one of {EXCLUSIVITY_RULES}, got {exclusivity!r}")
    if backend not in LP_BACKENDS:
        raise ValueError(f"solve_oracle_day: backend must be one of {LP_BACKENDS}, got {backend!r}")
    solve = _solve_highs if backend == "highs" else _solve_cvxpy
    offset = _check_offset(voltage_offset_pu, scenario, problem)
    exclusive: np.ndarray | None = None
    pair_step: np.ndarray | None = None  # step of each connected (step, charger) pair, from _solve
    for round_ in range(2 * max_rounds):  # binaries for the (step, charger) pairs that did both
        if round_ >= max_rounds:
            # Still not exclusive: with many interchangeable EVs (burning a surplus at a negative
            # price) the relaxation moves the simultaneous charge and discharge to another EV of
            # the same step every round. Bind every connected charger of each such step.
            exclusive = exclusive | np.isin(pair_step, np.unique(pair_step[exclusive]))
        result, both, pair_step = solve(scenario, problem, exclusive, offset)
        if exclusivity == "first_step":
            both &= pair_step == 0
        if not both.any():
            return result
        exclusive = both if exclusive is None else (exclusive | both)
    raise OracleError(
        f"oracle: scenario {scenario.name!r} still charges and discharges one EV at once after "
        f"{max_rounds} rounds of exclusivity binaries per (step, charger) and {max_rounds} per step"
    )


def _check_offset(offset: np.ndarray | None, scenario: Scenario, pb: OracleProblem) -> np.ndarray | None:
    if offset is None:
        return None
    arr = np.asarray(offset, dtype=np.float64)
    shape = (scenario.n_steps, pb.sensitivity_pu_per_kw.shape[0])
    if arr.shape != shape:
        raise ValueError(f"voltage_offset_pu must have shape (n_steps, n_bus) = {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"voltage_offset_pu must be finite, got {float(arr[tuple(bad)])!r} at (step, bus) = {tuple(int(i) for i in bad)}")
    return arr


def _lindistflow_base_pu(scenario: Scenario, pb: OracleProblem) -> np.ndarray:
    """LinDistFlow voltages with every station at 0 kW (base load only), p.u., ``(n_steps, n_bus)`` (eq. 11)."""
    if pb.base_load is not None:
        base_p, base_q = pb.base_load(scenario)
        return pb.v0_pu + base_p @ pb.sensitivity_pu_per_kw.T + base_q @ pb.sensitivity_pu_per_kvar.T
    mult = scenario.base_load_multiplier
    return (pb.v0_pu + np.outer(mult, pb.sensitivity_pu_per_kw @ pb.base_p_kw)
            + np.outer(mult, pb.sensitivity_pu_per_kvar @ pb.base_q_kvar))


def _solve_cvxpy(scenario: Scenario, pb: OracleProblem, exclusive: np.ndarray | None, offset: np.ndarray | None):
    """The day's LP stated in cvxpy (the reference of :func:`_solve_highs`); returns ``(schedule, both, pair_step)``."""
    stations = tuple(pb.stations)
    sched = build_charger_schedule(scenario, stations)
    n_steps, dt = scenario.n_steps, scenario.dt_h
    layout = ChargerLayout.from_stations(stations)
    n_st, n_ch = layout.n_stations, layout.n_chargers
    station_of_charger, charge_kw, discharge_kw = layout.station, layout.charge_kw, layout.discharge_kw

    # Connected (step, charger) pairs, ordered by charger then step, so each session is contiguous.
    conn = sched.session[:n_steps] >= 0
    ch_idx, t_idx = np.nonzero(conn.T)
    n_pairs = len(t_idx)
    session = sched.session[t_idx, ch_idx]
    eta_ch = sched.eta_ch[t_idx, ch_idx]
    eta_dis = sched.eta_dis[t_idx, ch_idx]

    p_ch = cp.Variable(n_pairs, nonneg=True)
    p_dis = cp.Variable(n_pairs, nonneg=True)
    cons = [p_ch <= charge_kw[ch_idx], p_dis <= discharge_kw[ch_idx]]  # eqs. (1)-(2)
    if exclusive is not None and exclusive.any():  # eq. (3) where the relaxation is not exact
        sel = np.flatnonzero(exclusive)
        z = cp.Variable(len(sel), boolean=True)
        cons += [p_ch[sel] <= cp.multiply(1 - z, charge_kw[ch_idx][sel]),
                 p_dis[sel] <= cp.multiply(z, discharge_kw[ch_idx][sel])]
    n_binaries = 0 if exclusive is None else int(exclusive.sum())

    # eq. (4): energy after each connected step = arrival energy + cumulative sum within the session.
    delta_e = cp.multiply(eta_ch * dt, p_ch) - cp.multiply(dt / eta_dis, p_dis)
    same = session[:, None] == session[None, :]
    lower_tri = np.tril(np.ones((n_pairs, n_pairs), dtype=bool)) if n_pairs else np.zeros((0, 0), bool)
    cumsum = sp.csr_matrix(same & lower_tri) if n_pairs else sp.csr_matrix((0, 0))
    e_arr = scenario.sessions.e_arrival_kwh[session]
    energy = e_arr + cumsum @ delta_e if n_pairs else None
    if n_pairs:
        cons += [energy >= scenario.sessions.e_min_kwh[session],
                 energy <= scenario.sessions.e_max_kwh[session]]  # eq. (5)

    # Station net power N[t, s] (kW), eq. (7)'s injections at the station buses.
    agg = sp.csr_matrix((np.ones(n_pairs), (t_idx * n_st + station_of_charger[ch_idx], np.arange(n_pairs))),
                        shape=(n_steps * n_st, n_pairs))
    ev_kw = agg @ (p_ch - p_dis) if n_pairs else np.zeros(n_steps * n_st)
    net = cp.reshape(ev_kw, (n_steps, n_st), order="C") - scenario.pv_kw
    total = cp.sum(net, axis=1)

    buy, sell = scenario.buy_aud_per_kwh, scenario.sell_aud_per_kwh
    trade = buy >= sell
    tr = np.flatnonzero(trade)
    energy_cost = cp.Variable(n_steps)
    if tr.size:
        cons += [energy_cost[tr] >= cp.multiply(buy[tr], total[tr]) * dt,
                 energy_cost[tr] >= cp.multiply(sell[tr], total[tr]) * dt]
    no_trade = np.flatnonzero(~trade)
    if no_trade.size:
        # min(buy N, sell N) per station (concave): binary y picks import (1) or export (0).
        big_m = float(sum(s.n_chargers * s.charge_kw for s in stations) + scenario.pv_kw.max() + 1.0)
        y = cp.Variable((no_trade.size, n_st), boolean=True)
        imp = cp.Variable((no_trade.size, n_st), nonneg=True)
        exp = cp.Variable((no_trade.size, n_st), nonneg=True)
        cons += [net[no_trade, :] == imp - exp, imp <= big_m * y, exp <= big_m * (1 - y),
                 energy_cost[no_trade] == (cp.multiply(buy[no_trade], cp.sum(imp, axis=1))
                                           - cp.multiply(sell[no_trade], cp.sum(exp, axis=1))) * dt]
        n_binaries += no_trade.size * n_st

    # eq. (6): cycle ageing of each pair, AUD.
    age_weight = pb.kappa_batt_aud * 0.5 / (sched.capacity_kwh[t_idx, ch_idx] * pb.cycle_life)
    degradation = cp.sum(cp.multiply(age_weight, cp.abs(delta_e))) if n_pairs else 0.0

    # eq. (12): shortfall of every session at its departure (last connected pair of the session).
    sess = scenario.sessions
    n_ev = len(sess)
    if n_pairs:
        last = np.r_[session[1:] != session[:-1], True]
        e_dep = cp.Variable(n_ev)
        order = session[last]
        cons += [e_dep[order] == energy[np.flatnonzero(last)]]
        shortfall = cp.pos(sess.e_target_kwh - e_dep)
        unmet_cost = pb.sigma_aud_per_kwh * cp.sum(shortfall)
    else:
        unmet_cost = 0.0

    objective = cp.sum(energy_cost) + degradation + unmet_cost

    # eqs. (7), (8), (11): LinDistFlow voltages at every bus and step; eq. (10): their limits below.
    buses = layout.station_bus
    v_lin_base = _lindistflow_base_pu(scenario, pb)  # (n_steps, n_bus)
    v_base = v_lin_base
    if offset is not None:  # the AC correction: the limits see v_lin + offset (None: exactly the paper's model)
        v_base = v_lin_base + offset
    s_st = pb.sensitivity_pu_per_kw[:, buses]  # (n_bus, n_st)
    v = v_base + net @ s_st.T
    slack_total = 0.0
    penalty = 0.0
    if pb.voltage_limits:
        slack = cp.Variable(v_base.shape, nonneg=True)
        cons += [v >= pb.v_lower_pu + pb.limit_margin_pu - slack, v <= pb.v_upper_pu - pb.limit_margin_pu + slack]
        penalty = pb.slack_penalty_aud_per_pu * cp.sum(slack)

    if pb.early_charging_aud_per_kwh_step and n_pairs:
        penalty = penalty + cp.sum(cp.multiply(pb.early_charging_aud_per_kwh_step * t_idx * dt, p_ch))
    prob = cp.Problem(cp.Minimize(objective + penalty), cons)
    try:
        with _native_stdout_silenced():
            prob.solve(solver=cp.HIGHS, verbose=False, output_flag=False)
    except cp.error.SolverError as err:
        raise OracleError(f"oracle: HiGHS failed on scenario {scenario.name!r}: {err}") from None
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or p_ch.value is None and n_pairs:
        raise OracleError(f"oracle: scenario {scenario.name!r} solved with status {prob.status!r}")
    if pb.voltage_limits:
        slack_total = float(np.sum(slack.value))

    p_kw = np.zeros((n_steps, n_ch))
    both = np.zeros(n_pairs, dtype=bool)
    if n_pairs:
        pc, pd = np.maximum(p_ch.value, 0.0), np.maximum(p_dis.value, 0.0)
        both = (pc > EXCLUSIVITY_TOL_KW) & (pd > EXCLUSIVITY_TOL_KW)
        p_kw[t_idx, ch_idx] = pc - pd
    station_dv = np.asarray(net.value) @ s_st.T
    v_val = v_base + station_dv
    v_lin = v_val if offset is None else v_lin_base + station_dv
    result = OracleSchedule(p_kw=p_kw, trade=trade, objective_aud=float(objective.value),
                            voltage_slack_pu=slack_total, v_pu=v_val, binaries=n_binaries,
                            status=str(prob.status),
                            offset_pu=np.zeros_like(v_val) if offset is None else offset.copy(),
                            v_lindistflow_pu=v_lin,
                            vvn_lindistflow=voltage_violation_number(v_lin, pb.v_lower_pu, pb.v_upper_pu),
                            voltage_model="lindistflow" if pb.voltage_limits else "none")
    return result, both, t_idx


#: LP back ends of :func:`solve_oracle_day`: ``"highs"`` (default) builds the LP's sparse matrix
#: directly and hands it to HiGHS (``highspy``); ``"cvxpy"`` states the same problem in cvxpy, the
#: readable reference the direct build is tested against (tests/test_oracle_lp_backends.py) and
#: benchmarked against (``benchmarks/bench_mpc.py``).
LP_BACKENDS: tuple[str, ...] = ("highs", "cvxpy")


class _Columns:
    """Column blocks of the direct LP: ``add(n, lower, upper, cost)`` returns the block's first index."""

    def __init__(self) -> None:
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.cost: list[np.ndarray] = []
        self.integer: list[np.ndarray] = []
        self.n = 0

    def add(self, n: int, lower: float | np.ndarray, upper: float | np.ndarray, cost: float | np.ndarray = 0.0,
            integer: bool = False) -> int:
        start = self.n
        self.lower.append(np.broadcast_to(np.asarray(lower, float), (n,)))
        self.upper.append(np.broadcast_to(np.asarray(upper, float), (n,)))
        self.cost.append(np.broadcast_to(np.asarray(cost, float), (n,)))
        self.integer.append(np.full(n, integer))
        self.n += n
        return start


class _Rows:
    """Rows of the direct LP in triplet form: ``add(n, lower, upper)`` returns the first row index;
    ``coef(rows, cols, values)`` adds coefficients (broadcast)."""

    def __init__(self) -> None:
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.r: list[np.ndarray] = []
        self.c: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.n = 0

    def add(self, n: int, lower: float | np.ndarray, upper: float | np.ndarray) -> int:
        start = self.n
        self.lower.append(np.broadcast_to(np.asarray(lower, float), (n,)))
        self.upper.append(np.broadcast_to(np.asarray(upper, float), (n,)))
        self.n += n
        return start

    def coef(self, rows, cols, values) -> None:
        rows, cols, values = np.broadcast_arrays(np.asarray(rows), np.asarray(cols), np.asarray(values, float))
        self.r.append(rows.ravel())
        self.c.append(cols.ravel())
        self.v.append(values.ravel())


def _solve_highs(scenario: Scenario, pb: OracleProblem, exclusive: np.ndarray | None, offset: np.ndarray | None):
    """:func:`_solve_cvxpy`'s problem, built as one sparse matrix and solved by HiGHS directly.

    The same variables and constraints (eqs. 1-8, 10-13), with two changes that leave the optimum
    unchanged: each pair's energy is a state variable with one dynamics row (eq. 4) instead of a
    cumulative sum, station net power is a variable with one balance row per (step, station),
    and a voltage-limit row (eq. 10) is kept only where some power inside the chargers' ratings
    can reach the limit (the others can never bind and would get zero slack). Returns what
    :func:`_solve_cvxpy` returns.
    """
    import highspy  # heavy (the HiGHS C++ bindings): imported where an LP is solved

    stations = tuple(pb.stations)
    sched = build_charger_schedule(scenario, stations)
    n_steps, dt = scenario.n_steps, scenario.dt_h
    layout = ChargerLayout.from_stations(stations)
    n_st, n_ch = layout.n_stations, layout.n_chargers
    charge_kw, discharge_kw = layout.charge_kw, layout.discharge_kw

    # connected (step, charger) pairs, ordered by charger then step, so each session is contiguous
    conn = sched.session[:n_steps] >= 0
    ch_idx, t_idx = np.nonzero(conn.T)
    n_pairs = len(t_idx)
    session = sched.session[t_idx, ch_idx]
    eta_ch, eta_dis = sched.eta_ch[t_idx, ch_idx], sched.eta_dis[t_idx, ch_idx]
    st_of_pair = layout.station[ch_idx]
    first = np.r_[True, session[1:] != session[:-1]] if n_pairs else np.zeros(0, bool)
    last = np.r_[session[1:] != session[:-1], True] if n_pairs else np.zeros(0, bool)
    sess = scenario.sessions
    pairs = np.arange(n_pairs)
    cols, rows = _Columns(), _Rows()

    # eqs. (1)-(2): charger limits as bounds; eq. (5): energy bounds on the state variable
    c_ch = cols.add(n_pairs, 0.0, charge_kw[ch_idx], pb.early_charging_aud_per_kwh_step * t_idx * dt)
    c_dis = cols.add(n_pairs, 0.0, discharge_kw[ch_idx])
    c_e = cols.add(n_pairs, sess.e_min_kwh[session], sess.e_max_kwh[session])
    # eq. (4): E_k - E_{k-1} - eta^ch dt p^ch_k + dt / eta^dis p^dis_k = E^arr (first pair) or 0
    r = rows.add(n_pairs, np.where(first, sess.e_arrival_kwh[session], 0.0),
                 np.where(first, sess.e_arrival_kwh[session], 0.0))
    rows.coef(r + pairs, c_e + pairs, 1.0)
    rows.coef(r + pairs[~first], c_e + pairs[~first] - 1, -1.0)
    rows.coef(r + pairs, c_ch + pairs, -eta_ch * dt)
    rows.coef(r + pairs, c_dis + pairs, dt / eta_dis)
    # eq. (6): degradation epigraph d_k >= w |dE_k| (two rows), cost 1 each
    age_weight = pb.kappa_batt_aud * 0.5 / (sched.capacity_kwh[t_idx, ch_idx] * pb.cycle_life)
    c_deg = cols.add(n_pairs, 0.0, np.inf, 1.0)
    for sign in (1.0, -1.0):
        r = rows.add(n_pairs, 0.0, np.inf)
        rows.coef(r + pairs, c_deg + pairs, 1.0)
        rows.coef(r + pairs, c_ch + pairs, -sign * age_weight * eta_ch * dt)
        rows.coef(r + pairs, c_dis + pairs, sign * age_weight * dt / eta_dis)
    # station net power N[t, s] = sum of its pairs (p^ch - p^dis) - PV, one balance row each
    n_net = n_steps * n_st
    c_net = cols.add(n_net, -np.inf, np.inf)
    r_net = rows.add(n_net, -scenario.pv_kw.ravel(), -scenario.pv_kw.ravel())
    rows.coef(r_net + np.arange(n_net), c_net + np.arange(n_net), 1.0)
    at = t_idx * n_st + st_of_pair
    rows.coef(r_net + at, c_ch + pairs, -1.0)
    rows.coef(r_net + at, c_dis + pairs, 1.0)
    # energy cost, eq. (13): trading steps max(buy N, sell N) dt of the system total
    buy, sell = scenario.buy_aud_per_kwh, scenario.sell_aud_per_kwh
    trade = buy >= sell
    tr, no_trade = np.flatnonzero(trade), np.flatnonzero(~trade)
    st_ar = np.arange(n_st)
    c_cost = cols.add(tr.size, -np.inf, np.inf, 1.0)
    for price in (buy, sell):
        r = rows.add(tr.size, 0.0, np.inf)
        rows.coef(r + np.arange(tr.size), c_cost + np.arange(tr.size), 1.0)
        rows.coef((r + np.arange(tr.size))[:, None], c_net + tr[:, None] * n_st + st_ar[None, :],
                  -(price[tr] * dt)[:, None])
    n_binaries = 0
    if no_trade.size:  # min(buy N, sell N) per station (concave): binary y picks import (1) or export (0)
        big_m = float(sum(s.n_chargers * s.charge_kw for s in stations) + scenario.pv_kw.max() + 1.0)
        m = no_trade.size * n_st
        k = np.arange(m)
        t_of = np.repeat(no_trade, n_st)
        c_imp = cols.add(m, 0.0, np.inf, buy[t_of] * dt)
        c_exp = cols.add(m, 0.0, np.inf, -sell[t_of] * dt)
        c_y = cols.add(m, 0.0, 1.0, 0.0, integer=True)
        r = rows.add(m, 0.0, 0.0)  # N - imp + exp = 0
        rows.coef(r + k, c_net + t_of * n_st + np.tile(st_ar, no_trade.size), 1.0)
        rows.coef(r + k, c_imp + k, -1.0)
        rows.coef(r + k, c_exp + k, 1.0)
        r = rows.add(m, -np.inf, 0.0)  # imp <= M y
        rows.coef(r + k, c_imp + k, 1.0)
        rows.coef(r + k, c_y + k, -big_m)
        r = rows.add(m, -np.inf, big_m)  # exp <= M (1 - y)
        rows.coef(r + k, c_exp + k, 1.0)
        rows.coef(r + k, c_y + k, big_m)
        n_binaries += m
    # eq. (12): shortfall u_e >= E^dem - E_dep at the session's last pair, cost sigma
    last_pairs = np.flatnonzero(last)
    n_ev_used = last_pairs.size
    c_u = cols.add(n_ev_used, 0.0, np.inf, pb.sigma_aud_per_kwh)
    r = rows.add(n_ev_used, sess.e_target_kwh[session[last_pairs]], np.inf)
    rows.coef(r + np.arange(n_ev_used), c_u + np.arange(n_ev_used), 1.0)
    rows.coef(r + np.arange(n_ev_used), c_e + last_pairs, 1.0)
    # eq. (3) where the relaxation is not exact: z picks discharge (1) or charge (0)
    if exclusive is not None and exclusive.any():
        sel = np.flatnonzero(exclusive)
        c_z = cols.add(sel.size, 0.0, 1.0, 0.0, integer=True)
        ks = np.arange(sel.size)
        r = rows.add(sel.size, -np.inf, charge_kw[ch_idx][sel])  # p^ch + P^ch z <= P^ch
        rows.coef(r + ks, c_ch + sel, 1.0)
        rows.coef(r + ks, c_z + ks, charge_kw[ch_idx][sel])
        r = rows.add(sel.size, -np.inf, 0.0)  # p^dis - P^dis z <= 0
        rows.coef(r + ks, c_dis + sel, 1.0)
        rows.coef(r + ks, c_z + ks, -discharge_kw[ch_idx][sel])
        n_binaries += sel.size

    # eqs. (7), (8), (10), (11): voltage limits on v_base (+ offset) + S N, kept where they can bind
    buses = layout.station_bus
    v_lin_base = _lindistflow_base_pu(scenario, pb)
    v_base = v_lin_base if offset is None else v_lin_base + offset
    s_st = pb.sensitivity_pu_per_kw[:, buses]  # (n_bus, n_st)
    slack_cols: list[tuple[int, int]] = []
    if pb.voltage_limits:
        cap_ch = np.zeros((n_steps, n_st))
        cap_dis = np.zeros((n_steps, n_st))
        np.add.at(cap_ch, (t_idx, st_of_pair), charge_kw[ch_idx])
        np.add.at(cap_dis, (t_idx, st_of_pair), discharge_kw[ch_idx])
        n_hi, n_lo = cap_ch - scenario.pv_kw, -cap_dis - scenario.pv_kw  # (n_steps, n_st) range of N
        s_pos, s_neg = np.maximum(s_st, 0.0), np.minimum(s_st, 0.0)
        v_min = v_base + n_lo @ s_pos.T + n_hi @ s_neg.T  # lowest reachable LinDistFlow voltage
        v_max = v_base + n_hi @ s_pos.T + n_lo @ s_neg.T
        lo = pb.v_lower_pu + pb.limit_margin_pu
        hi = pb.v_upper_pu - pb.limit_margin_pu
        for side, keep in ((1.0, v_min < lo + 1e-9), (-1.0, v_max > hi - 1e-9)):
            tk, bk = np.nonzero(keep)
            nk = tk.size
            if not nk:
                continue
            c_sl = cols.add(nk, 0.0, np.inf, pb.slack_penalty_aud_per_pu)
            kk = np.arange(nk)
            if side > 0:  # S N + s >= lo - v_base
                r = rows.add(nk, lo - v_base[tk, bk], np.inf)
            else:  # S N - s <= hi - v_base
                r = rows.add(nk, -np.inf, hi - v_base[tk, bk])
            rows.coef((r + kk)[:, None], c_net + tk[:, None] * n_st + st_ar[None, :], s_st[bk])
            rows.coef(r + kk, c_sl + kk, side)
            slack_cols.append((c_sl, nk))

    a = sp.csc_matrix((np.concatenate(rows.v), (np.concatenate(rows.r), np.concatenate(rows.c))),
                      shape=(rows.n, cols.n))
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = cols.n, rows.n
    lp.col_cost_ = np.concatenate(cols.cost)
    lp.col_lower_, lp.col_upper_ = np.concatenate(cols.lower), np.concatenate(cols.upper)
    lp.row_lower_, lp.row_upper_ = np.concatenate(rows.lower), np.concatenate(rows.upper)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = a.indptr, a.indices, a.data
    integer = np.concatenate(cols.integer)
    if integer.any():
        lp.integrality_ = [highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous for i in integer]
    with _native_stdout_silenced():
        solver = highspy.Highs()
        solver.setOptionValue("output_flag", False)
        solver.passModel(lp)
        run_status = solver.run()
    if run_status == highspy.HighsStatus.kError:
        raise OracleError(f"oracle: HiGHS failed on scenario {scenario.name!r} (run status kError)")
    status = solver.getModelStatus()
    if status != highspy.HighsModelStatus.kOptimal:
        raise OracleError(f"oracle: scenario {scenario.name!r} solved with HiGHS status "
                          f"{solver.modelStatusToString(status)!r}")
    x = np.asarray(solver.getSolution().col_value)

    p_kw = np.zeros((n_steps, n_ch))
    both = np.zeros(n_pairs, dtype=bool)
    pc = np.maximum(x[c_ch:c_ch + n_pairs], 0.0)
    pd = np.maximum(x[c_dis:c_dis + n_pairs], 0.0)
    if n_pairs:
        both = (pc > EXCLUSIVITY_TOL_KW) & (pd > EXCLUSIVITY_TOL_KW)
        p_kw[t_idx, ch_idx] = pc - pd
    ev_kw = np.zeros((n_steps, n_st))
    np.add.at(ev_kw, (t_idx, st_of_pair), pc - pd)
    net = ev_kw - scenario.pv_kw
    # the objective of eq. (13) at the solution (without the slack penalty), as _solve_cvxpy reports it
    delta_e = eta_ch * dt * pc - dt / eta_dis * pd
    energy = x[c_e:c_e + n_pairs]
    total = net.sum(axis=1)
    energy_cost = np.maximum(buy * total, sell * total)[tr].sum() * dt
    if no_trade.size:
        energy_cost += float(x[c_imp:c_imp + m] @ (buy[t_of] * dt) - x[c_exp:c_exp + m] @ (sell[t_of] * dt))
    unmet = pb.sigma_aud_per_kwh * np.maximum(sess.e_target_kwh[session[last_pairs]] - energy[last_pairs], 0.0).sum()
    objective = float(energy_cost + np.sum(age_weight * np.abs(delta_e)) + unmet)
    slack_total = float(sum(x[c:c + n].sum() for c, n in slack_cols)) if pb.voltage_limits else 0.0
    station_dv = net @ s_st.T
    v_val = v_base + station_dv
    v_lin = v_val if offset is None else v_lin_base + station_dv
    result = OracleSchedule(p_kw=p_kw, trade=trade, objective_aud=objective,
                            voltage_slack_pu=slack_total, v_pu=v_val, binaries=n_binaries, status="optimal",
                            offset_pu=np.zeros_like(v_val) if offset is None else offset.copy(),
                            v_lindistflow_pu=v_lin,
                            vvn_lindistflow=voltage_violation_number(v_lin, pb.v_lower_pu, pb.v_upper_pu),
                            voltage_model="lindistflow" if pb.voltage_limits else "none")
    return result, both, t_idx


# --- the AC correction (exact AC replay of a schedule, offsets, iteration) ---------------------

#: Default extra LP limit margin of the AC iteration, p.u. (the LP always keeps
#: ``OracleProblem.limit_margin_pu`` = 1e-7). The iteration checks the schedule's AC replay
#: itself, so the oracle needs no margin (docs/baselines.md has what a margin costs). The MPC,
#: which plans on forecasts, sets its own.
AC_MARGIN_PU = 0.0
#: Default most LP solves of the AC iteration (the first one is the LinDistFlow plan); the
#: solves days have needed are in docs/baselines.md.
AC_MAX_ITERATIONS = 12
#: The refining AC iteration counts a safe iterate as cheaper only below the best by this much, AUD.
REFINE_TOL_AUD = 1e-3
#: Extra backoff of the AC iteration at a bus-step that left the band unplanned, p.u., on top of
#: how far it went out.
BACKOFF_STEP_PU = 1e-5
#: A schedule's AC voltage counts as "no worse than idle" within this tolerance, p.u.
IDLE_TOL_PU = 1e-6

#: ``(station_net_kw (n_stations,), step) -> (p_kw (n_bus,), q_kvar (n_bus,))``: per-bus net
#: consumption, the signature of :meth:`evsafe.envs.EVChargingGridEnv.bus_injections`.
Injections = Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray]]


def problem_injections(scenario: Scenario, problem: OracleProblem) -> Injections:
    """The env's injection model (:meth:`~evsafe.envs.EVChargingGridEnv.bus_injections`) rebuilt
    from ``problem`` for ``scenario``'s base-load multiplier: ``p = base_p_kw * mult[t]`` plus each
    station's net power (kW) on its bus at unity power factor, ``q = base_q_kvar * mult[t]``
    (with ``problem.base_load``: that day's per-bus tables instead of ``base_* x mult``).

    Used where no env holds the day (the MPC's forecast days); equal to the env's (tested).
    """
    layout = ChargerLayout.from_stations(problem.stations)
    place = layout.bus_placement_matrix(problem.base_p_kw.shape[0])
    if problem.base_load is not None:
        table_p, table_q = problem.base_load(scenario)

        def from_tables(station_net_kw: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
            return table_p[t] + place @ station_net_kw, table_q[t]

        return from_tables
    base_p, base_q = np.asarray(problem.base_p_kw, float), np.asarray(problem.base_q_kvar, float)
    mult = scenario.base_load_multiplier

    def injections(station_net_kw: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        return base_p * mult[t] + place @ station_net_kw, base_q * mult[t]

    return injections


def station_net_kw(p_kw: np.ndarray, scenario: Scenario, stations: Sequence[StationSpec]) -> np.ndarray:
    """Station net power of a charger schedule: its chargers' kW minus its PV (kW), ``(n_steps, n_stations)``.

    Args:
        p_kw: signed charger power, kW, ``(n_steps, n_chargers)``.
        scenario: the day (its ``pv_kw``, kW, ``(n_steps, n_stations)``).
        stations: the station layout (charger order station-major).
    """
    layout = ChargerLayout.from_stations(stations)
    return np.asarray(p_kw, float) @ layout.station_sum_matrix().T - scenario.pv_kw


def replay_voltages(net_kw: np.ndarray, injections: Injections, model) -> np.ndarray:
    """Voltages of a voltage model (e.g. :class:`~evsafe.grid.voltage.LightSimAC`) for each step's
    station net power ``net_kw`` (kW, ``(n_steps, n_stations)``), p.u., ``(n_steps, n_bus)``.

    The model is ``reset()`` first (flat start) and warm-started from step to step, as in the env.

    Raises:
        PowerFlowDivergedError: the model did not converge at some step (the message names it).
    """

    model.reset()
    out = np.empty((net_kw.shape[0], model.n_bus))
    for t in range(net_kw.shape[0]):
        try:
            out[t] = model.voltages(*injections(net_kw[t], t))
        except PowerFlowDivergedError as err:
            raise PowerFlowDivergedError(f"step {t}: {err}") from None
    return out


def excess_violations(v_pu: np.ndarray, v_idle_pu: np.ndarray, v_lower_pu: float, v_upper_pu: float,
                      tol_pu: float = IDLE_TOL_PU) -> np.ndarray:
    """The bus-steps at which a schedule violates and the day does not force it to, bool, ``(n_steps, n_bus)``.

    A bus-step ``(t, b)`` violates when ``v < V_lower`` or ``v > V_upper`` (eq. 14, the env's
    strict comparisons). The violation is *forced by the day* (allowed) when the same day with
    every charger idle (``v_idle``: base load and PV alone) violates the same limit there and the
    schedule is no further out: ``v_idle < V_lower`` and ``v >= v_idle - tol`` (low side), or
    ``v_idle > V_upper`` and ``v <= v_idle + tol`` (high side). Every other violation is excess:
    the schedule causes it, or makes a violation of the day worse than idle by more than ``tol``.

    Args:
        v_pu: the schedule's voltages, p.u., ``(n_steps, n_bus)``.
        v_idle_pu: the idle day's voltages under the same model, p.u., ``(n_steps, n_bus)``.
        v_lower_pu, v_upper_pu: the limits of eq. (10), p.u.
        tol_pu: tolerance of "no further out than idle", p.u.
    """
    low, high = v_pu < v_lower_pu, v_pu > v_upper_pu
    forced_low = (v_idle_pu < v_lower_pu) & (v_pu >= v_idle_pu - tol_pu)
    forced_high = (v_idle_pu > v_upper_pu) & (v_pu <= v_idle_pu + tol_pu)
    return (low & ~forced_low) | (high & ~forced_high)


def lindistflow_voltages(scenario: Scenario, problem: OracleProblem, net_kw: np.ndarray) -> np.ndarray:
    """LinDistFlow voltages (eq. 11) of each step's station net power ``net_kw`` (kW,
    ``(n_steps, n_stations)``) on ``scenario``'s base load, p.u., ``(n_steps, n_bus)``: the voltages
    the LP computes (``OracleSchedule.v_lindistflow_pu`` for its own schedule)."""
    buses = ChargerLayout.from_stations(problem.stations).station_bus
    return _lindistflow_base_pu(scenario, problem) + np.asarray(net_kw, float) @ problem.sensitivity_pu_per_kw[:, buses].T


def idle_voltages(scenario: Scenario, injections: Injections, model) -> np.ndarray:
    """Voltages of ``scenario`` with every charger idle (station net power ``-PV``), p.u., ``(n_steps, n_bus)``."""
    return replay_voltages(-np.asarray(scenario.pv_kw, float), injections, model)


def with_ac_report(schedule: OracleSchedule, scenario: Scenario, problem: OracleProblem, ac_model,
                   injections: Injections | None = None, v_idle_pu: np.ndarray | None = None) -> OracleSchedule:
    """``schedule`` with its AC fields filled: the schedule and the idle day replayed under ``ac_model``.

    Args:
        schedule: a solved day of ``scenario``.
        scenario, problem: what it was solved for.
        ac_model: an exact AC voltage model (:class:`~evsafe.grid.voltage.LightSimAC`).
        injections: the injection model (default :func:`problem_injections`).
        v_idle_pu: the idle day's AC voltages if already known, p.u., ``(n_steps, n_bus)``.
    """
    inj = injections if injections is not None else problem_injections(scenario, problem)
    v_idle = v_idle_pu if v_idle_pu is not None else idle_voltages(scenario, inj, ac_model)
    v_ac = replay_voltages(station_net_kw(schedule.p_kw, scenario, problem.stations), inj, ac_model)
    lo, hi = problem.v_lower_pu, problem.v_upper_pu
    return schedule._replace(
        ac_vvn=voltage_violation_number(v_ac, lo, hi), ac_vva_pu=voltage_violation_amount(v_ac, lo, hi), ac_vvn_idle=voltage_violation_number(v_idle, lo, hi),
        ac_vvn_excess=int(np.count_nonzero(excess_violations(v_ac, v_idle, lo, hi))),
        ac_vvn_unplanned=int(np.count_nonzero(unplanned_violations(v_ac, schedule.v_pu, lo, hi))), v_ac_pu=v_ac,
    )


def unplanned_violations(v_pu: np.ndarray, v_plan_pu: np.ndarray, v_lower_pu: float, v_upper_pu: float) -> np.ndarray:
    """The bus-steps at which ``v`` violates (eq. 14, strict) but the plan ``v_plan`` did not, bool, ``(n_steps, n_bus)``.

    For an LP schedule, ``v_plan`` are the voltages the LP planned with (``OracleSchedule.v_pu``):
    a planned violation is one the LP accepted through its penalised slack because no schedule
    avoids it at a lower cost (the least-violating schedule); an unplanned one is an error of the
    voltage model the LP used, which the AC iteration removes.
    """
    viol = (v_pu < v_lower_pu) | (v_pu > v_upper_pu)
    planned = (v_plan_pu < v_lower_pu) | (v_plan_pu > v_upper_pu)
    return viol & ~planned


def solve_oracle_day_ac(scenario: Scenario, problem: OracleProblem, ac_model, injections: Injections | None = None,
                        max_iterations: int = AC_MAX_ITERATIONS, margin_pu: float = AC_MARGIN_PU,
                        refine: bool = True, initial_offset_pu: np.ndarray | None = None,
                        max_rounds: int = 10, exclusivity: str = "all", backend: str = "highs",
                        lp: Callable[[np.ndarray | None, float], OracleSchedule] | None = None) -> OracleSchedule:
    """The oracle day planned on AC-corrected LinDistFlow voltages, iterated against exact AC.

    Iteration ``k = 1, 2, ...`` (at most ``max_iterations`` LP solves):

    1. solve the LP (:func:`solve_oracle_day`) with the limits of eq. (10) on ``v_lin + offset``,
       tightened by ``margin_pu`` on both sides (``offset`` = 0 at ``k = 1``, i.e. the paper's
       LinDistFlow plan, or ``initial_offset_pu``);
    2. replay the schedule under exact AC (``ac_model`` with the env's injection model). The
       iterate is *safe* when the replay has no unplanned violation (:func:`unplanned_violations`):
       every AC-violating bus-step is one the LP planned as a violation through its penalised
       slack, i.e. one that its least-violating schedule cannot avoid;
    3. set ``offset = v_ac - v_lin`` of this schedule (the AC voltages minus the LinDistFlow
       voltages of the same injections), minus a backoff, and solve again. The backoff is zero
       until an AC-corrected iterate (``k >= 2``, or ``k = 1`` with ``initial_offset_pu``) has an
       unplanned violation; then it grows at those bus-steps by how far AC went outside the band
       plus :data:`BACKOFF_STEP_PU`, doubled for each earlier surprise at the same bus-step, on
       that side, and never shrinks. (The LP is degenerate on
       days with many EVs: equally cheap schedules move load between steps and stations, to
       where the offset of the previous schedule is stale; the backoff makes the iteration
       converge there: on the 15 test days of the stressed preset every day ends safe.)

    The offsets of the AC-corrected iterates are kept as an envelope: per bus-step the most
    conservative ``v_ac - v_lin`` seen so far (the lowest where AC is in the lower half of the
    band, the highest in the upper half), so load that the (often degenerate) LP moves to a step
    whose gap was taken at a lighter schedule meets the heavier gap when it comes back.

    Stopping rule: at the first safe iterate when ``refine`` is ``False``. With ``refine``
    (default) the iteration goes on, because the first safe iterate plans with the losses of the
    previous, heavier schedule and so keeps a few 1e-4 p.u. of unused headroom; it keeps the
    cheapest safe iterate. Once a safe iterate exists it stops when two solves in a row did not
    improve on the best one (a safe one beats an unsafe one; unsafe ones rank by fewer unplanned
    bus-steps, then less unplanned VVA; safe ones by an objective lower by more than 1e-3 AUD);
    before that every unsafe iterate tightens the limits and it goes on. It also stops at a fixed
    point (the offset no longer changes) and after ``max_iterations`` solves.

    At an offset equal to ``v_ac - v_lin`` of its own schedule the LP's voltages are the AC
    voltages: a fixed point is the LP of eq. (13) with its slack penalty solved on AC voltages
    (linearised there). The best iterate is returned with its AC fields filled (``ac_vvn``,
    ``ac_vvn_idle``, ``ac_vvn_excess`` against the idle day, :func:`excess_violations`),
    ``iterations`` = the LP solves made and ``iteration_log`` one row per solve.

    Args:
        scenario, problem: the day and the problem (``problem.voltage_limits`` must be ``True``).
        ac_model: exact AC voltage model (:class:`~evsafe.grid.voltage.LightSimAC` on the env's network).
        injections: injection model (default :func:`problem_injections`; the oracle policy passes
            the env's ``bus_injections``).
        max_iterations: most LP solves (>= 1).
        margin_pu: the LP keeps ``v_lin + offset`` within ``[V_lower + margin, V_upper - margin]``
            where it can, p.u. (>= 0; at least ``problem.limit_margin_pu`` is kept).
        refine: go on after the first safe iterate for a cheaper safe one (see above).
        initial_offset_pu: offset of the first solve, p.u., ``(n_steps, n_bus)`` (default zeros).
        max_rounds, exclusivity, backend: exclusivity rounds, rule and LP back end of each LP solve
            (:func:`solve_oracle_day`).
        lp: ``lp(offset_pu, limit_margin_pu) -> OracleSchedule`` solves the LP instead of
            :func:`solve_oracle_day` (the MPC's warm-started model,
            :class:`~evsafe.baselines.receding_lp.RecedingDayLP`); the other LP arguments are then unused.

    Raises:
        ValueError: a bad argument (named).
        OracleError: a solve failed, or the AC power flow diverged on a schedule.
    """
    if not problem.voltage_limits:
        raise ValueError("solve_oracle_day_ac: problem.voltage_limits is False; there are no limits to correct")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ValueError(f"solve_oracle_day_ac: max_iterations must be an int >= 1, got {max_iterations!r}")
    if not (np.isfinite(margin_pu) and 0.0 <= margin_pu < 0.5 * (problem.v_upper_pu - problem.v_lower_pu)):
        raise ValueError(f"solve_oracle_day_ac: margin_pu must lie in [0, (V_upper - V_lower) / 2), got {margin_pu!r}")

    pb = problem._replace(limit_margin_pu=max(float(margin_pu), problem.limit_margin_pu))
    inj = injections if injections is not None else problem_injections(scenario, problem)
    lo, hi = problem.v_lower_pu, problem.v_upper_pu
    try:
        v_idle = idle_voltages(scenario, inj, ac_model)
    except PowerFlowDivergedError as err:
        raise OracleError(f"oracle: AC power flow of scenario {scenario.name!r} with every charger idle "
                          f"diverged ({err}); plan with voltage_model='lindistflow'") from None
    idle_vvn = voltage_violation_number(v_idle, lo, hi)
    offset = _check_offset(initial_offset_pu, scenario, problem)
    backoff = np.zeros((scenario.n_steps, problem.sensitivity_pu_per_kw.shape[0]))  # signed: + tightens V_lower
    surprised = np.zeros(backoff.shape, dtype=np.int64)  # unplanned violations so far, per bus-step
    envelope: np.ndarray | None = None  # most conservative AC gap of the AC-corrected iterates
    best: OracleSchedule | None = None
    best_key: tuple[int, float, float] | None = None
    log: list[tuple[int, int, int, float]] = []
    stalled = 0
    for k in range(1, int(max_iterations) + 1):
        if lp is not None:
            sched = lp(_check_offset(offset, scenario, problem), pb.limit_margin_pu)
        else:
            sched = solve_oracle_day(scenario, pb, max_rounds=max_rounds, voltage_offset_pu=offset,
                                     exclusivity=exclusivity, backend=backend)
        try:
            v_ac = replay_voltages(station_net_kw(sched.p_kw, scenario, problem.stations), inj, ac_model)
        except PowerFlowDivergedError as err:
            raise OracleError(f"oracle: AC replay of scenario {scenario.name!r} diverged at iteration {k} ({err})") from None
        unplanned = unplanned_violations(v_ac, sched.v_pu, lo, hi)
        n_unplanned = int(np.count_nonzero(unplanned))
        n_excess = int(np.count_nonzero(excess_violations(v_ac, v_idle, lo, hi)))
        log.append((n_unplanned, n_excess, voltage_violation_number(v_ac, lo, hi), sched.objective_aud))
        # rank: safe before unsafe; unsafe by unplanned count then unplanned VVA; safe by objective
        key = (n_unplanned, voltage_violation_amount(np.where(unplanned, v_ac, 0.5 * (lo + hi)), lo, hi),
               sched.objective_aud if n_unplanned == 0 else 0.0)
        if best_key is None or key[:2] < best_key[:2] or (
                key[:2] == best_key[:2] and key[2] < best_key[2] - REFINE_TOL_AUD):
            best, best_key, stalled = sched._replace(
                voltage_model="ac", ac_vvn=voltage_violation_number(v_ac, lo, hi), ac_vva_pu=voltage_violation_amount(v_ac, lo, hi), ac_vvn_idle=idle_vvn,
                ac_vvn_excess=n_excess, ac_vvn_unplanned=n_unplanned, v_ac_pu=v_ac,
            ), key, 0
        else:
            stalled += 1
        if (n_unplanned == 0 and not refine) or (stalled >= 2 and best_key[0] == 0):
            break  # (while no iterate is safe, every unsafe one tightens the limits: go on)
        if offset is not None:
            # the AC-corrected plan left the band unplanned (its schedule moved away from the one
            # its offset was taken at): back off there by how far AC went out plus
            # BACKOFF_STEP_PU, times 2^(earlier surprises there), on the side it went out (a
            # bus-step is never near both limits); the backoff only grows. (The first,
            # uncorrected plan's errors are the offset's.)
            surprised += unplanned
            grow = 2.0 ** np.maximum(surprised - 1, 0)  # doubles each time a bus-step surprises again
            backoff += np.where(unplanned & (v_ac < lo), (lo - v_ac + BACKOFF_STEP_PU) * grow, 0.0)
            backoff -= np.where(unplanned & (v_ac > hi), (v_ac - hi + BACKOFF_STEP_PU) * grow, 0.0)
        gap = v_ac - sched.v_lindistflow_pu  # the AC offset at this schedule
        if offset is not None:
            # keep, per bus-step, the most conservative gap of the AC-corrected iterates (the
            # lowest where AC is in the lower half of the band, the highest in the upper half), so
            # load the LP moves to a step whose gap was taken at a lighter schedule meets the
            # heavier gap when it comes back
            low_half = v_ac < 0.5 * (lo + hi)
            envelope = gap if envelope is None else np.where(low_half, np.minimum(envelope, gap),
                                                             np.maximum(envelope, gap))
            gap = envelope
        new_offset = gap - backoff
        if offset is not None and np.max(np.abs(new_offset - offset)) <= 1e-12:
            break  # a fixed point: the next LP would be this one
        offset = new_offset
    assert best is not None
    return best._replace(iterations=len(log), iteration_log=tuple(log))


@contextlib.contextmanager
def _native_stdout_silenced() -> Iterator[None]:
    """Point file descriptor 1 at the null device while the block runs.

    ``verbose=False`` / ``output_flag=False`` cannot stop HiGHS's banner: the C++ constructor
    of ``highspy.Highs`` prints it to the process's stdout (not ``sys.stdout``) before cvxpy
    sets any option. Python-level output written before the block is flushed first, so it
    keeps its place; Python code inside the block that prints to ``sys.stdout`` is not
    affected until its buffer is flushed (nothing in the solve prints on purpose). Without a
    usable descriptor 1 (e.g. ``pythonw``) the block runs as is.
    """
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
        finally:
            os.close(devnull)
        yield
    finally:
        _flush_c_stdout()  # what the solver left in the C library's buffer goes to the null device too
        os.dup2(saved, 1)
        os.close(saved)


def _flush_c_stdout() -> None:
    with contextlib.suppress(AttributeError, OSError, TypeError):
        ctypes.CDLL(None).fflush(None)


def oracle_problem_from_env(env, voltage_limits: bool = True) -> OracleProblem:
    """The :class:`OracleProblem` of an :class:`~evsafe.envs.EVChargingGridEnv` (its config and network,
    and its per-load base load when its ``base_load`` is ``"network"``)."""


    base = env.unwrapped
    cfg = base.config
    lin = LinDistFlow(base.network)
    return OracleProblem(
        stations=tuple(base.stations), sensitivity_pu_per_kw=lin.sensitivity_pu_per_kw,
        sensitivity_pu_per_kvar=lin.sensitivity_pu_per_kvar, v0_pu=lin.v_noload_pu,
        base_p_kw=np.asarray(base.network.base_p_kw), base_q_kvar=np.asarray(base.network.base_q_kvar),
        v_lower_pu=cfg.v_lower, v_upper_pu=cfg.v_upper, sigma_aud_per_kwh=cfg.sigma,
        kappa_batt_aud=cfg.kappa_batt, cycle_life=cfg.cycle_life, voltage_limits=voltage_limits,
        base_load=(functools.partial(base_load_kw, base.network, base_load="network")
                   if getattr(base, "base_load", "mix") == "network" else None),
    )


__all__: Sequence[str] = ["AC_MARGIN_PU", "AC_MAX_ITERATIONS", "BACKOFF_STEP_PU", "EXCLUSIVITY_RULES", "IDLE_TOL_PU", "LP_BACKENDS", "REFINE_TOL_AUD", "Injections", "OracleError", "lindistflow_voltages",
                          "OracleProblem", "OracleSchedule", "excess_violations", "idle_voltages",
                          "oracle_problem_from_env", "problem_injections", "replay_voltages", "solve_oracle_day",
                          "solve_oracle_day_ac", "station_net_kw", "unplanned_violations", "with_ac_report"]
