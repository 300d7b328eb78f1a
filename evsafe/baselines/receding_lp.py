"""The MPC's day LP kept in one HiGHS model and edited from step to step.

:func:`~evsafe.baselines.oracle_lp.solve_oracle_day` builds the receding day's LP afresh at every
step. :class:`RecedingDayLP` states the same problem once per day over the day's absolute steps
and changes it in place before each solve, so HiGHS re-solves from the previous basis (tens to
hundreds of simplex iterations where a fresh model of the receding day needs thousands):

* an EV enters the model when it arrives (its pairs for the steps until its departure: eqs. 1-2 as
  bounds, the energy state of eq. 4 with eq. 5's bounds, the degradation epigraph of eq. 6 and the
  shortfall of eq. 12);
* at step ``t`` the steps before it retire (their columns are fixed at 0 and their rows freed),
  and each connected EV's energy state at ``t`` is set to its measured energy;
* the prices, PV and voltages of the receding day (observed at ``t``, forecast after it) are
  written into the row bounds and coefficients; a step whose sell price exceeds the buy price
  switches to the per-station import / export binaries of the reference formulation;
* a voltage-limit row (eq. 10) exists only where some power within the ratings of the EVs known
  so far can reach the limit (the others can never bind), and is added when that changes.

The optimum equals the fresh LP's (tests/test_oracle_lp_backends.py); the schedule may differ
where the LP is degenerate. Formulation as in :mod:`evsafe.baselines.oracle_lp`.
"""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np

from evsafe.baselines.oracle_lp import (
    EXCLUSIVITY_TOL_KW,
    OracleError,
    OracleProblem,
    OracleSchedule,
    _lindistflow_base_pu,
    _native_stdout_silenced,
)
from evsafe.data.scenario import Scenario
from evsafe.envs.physics import voltage_violation_number
from evsafe.grid.stations import ChargerLayout

_INF = highspy.kHighsInf
_CONT, _INT = np.uint8(0), np.uint8(1)


class _Session:
    """An EV in the model: its charger, station, steps and column / row indices (one per pair)."""

    __slots__ = ("charger", "station", "first", "last", "p_ch", "p_dis", "energy", "deg", "dyn", "unmet_col",
                 "unmet_row", "eta_ch", "eta_dis", "weight", "target")

    def __init__(self, **kw: Any) -> None:
        for k, v in kw.items():
            setattr(self, k, v)


class RecedingDayLP:
    """The MPC's LP of one day, built once and edited between solves (see the module docstring).

    Args:
        env: the unwrapped env after ``reset`` (its layout, schedule and step count).
        problem: the LP's network, limits and cost coefficients (``oracle_problem_from_env``).
    """

    def __init__(self, env: Any, problem: OracleProblem) -> None:
        self.env, self.pb = env, problem
        self.layout = ChargerLayout.from_stations(problem.stations)
        self.n_steps, self.dt = int(env.n_steps), float(env.scenario.dt_h)
        self.n_st = self.layout.n_stations
        self.s_st = problem.sensitivity_pu_per_kw[:, self.layout.station_bus]  # (n_bus, n_st)
        self.n_bus = self.s_st.shape[0]
        with _native_stdout_silenced():
            self.h = highspy.Highs()
        self.h.setOptionValue("output_flag", False)
        self.n_cols = self.n_rows = 0
        self._retire_cols: list[list[int]] = [[] for _ in range(self.n_steps)]
        self._retire_rows: list[list[int]] = [[] for _ in range(self.n_steps)]
        self._retired = 0
        self._integer: set[int] = set()
        n, s = self.n_steps, self.n_st
        self.big_m = float(self.layout.charge_kw.sum() + max(float(env.scenario.pv_kw.max()), 0.0) * 10.0 + 1.0)
        # per step and station: net power N, total T, cost; the trading form's two cost rows
        self.c_net = self._cols(n * s, -_INF, _INF).reshape(n, s)
        self.c_total = self._cols(n, -_INF, _INF)
        self.c_cost = self._cols(n, -_INF, _INF, cost=1.0)
        self.r_net = self._rows(np.zeros(n * s), np.zeros(n * s),
                                [(np.arange(n * s), self.c_net.ravel(), 1.0)]).reshape(n, s)
        self.r_total = self._rows(np.zeros(n), np.zeros(n), [(np.arange(n), self.c_total, 1.0)]
                                  + [(np.arange(n), self.c_net[:, k], -1.0) for k in range(s)])
        self.r_buy = self._rows(np.zeros(n), np.full(n, _INF), [(np.arange(n), self.c_cost, 1.0),
                                                                (np.arange(n), self.c_total, 0.0)])
        self.r_sell = self._rows(np.zeros(n), np.full(n, _INF), [(np.arange(n), self.c_cost, 1.0),
                                                                 (np.arange(n), self.c_total, 0.0)])
        # the no-trade form (retail below wholesale): import / export per station and a binary side
        self.c_imp = self._cols(n * s, 0.0, 0.0).reshape(n, s)
        self.c_exp = self._cols(n * s, 0.0, 0.0).reshape(n, s)
        self.c_side = self._cols(n * s, 0.0, 0.0).reshape(n, s)
        k = np.arange(n * s)
        self.r_side = self._rows(np.full(n * s, -_INF), np.full(n * s, _INF),
                                 [(k, self.c_net.ravel(), 1.0), (k, self.c_imp.ravel(), -1.0),
                                  (k, self.c_exp.ravel(), 1.0)]).reshape(n, s)
        self.r_imp = self._rows(np.full(n * s, -_INF), np.full(n * s, _INF),
                                [(k, self.c_imp.ravel(), 1.0), (k, self.c_side.ravel(), -self.big_m)]).reshape(n, s)
        self.r_exp = self._rows(np.full(n * s, -_INF), np.full(n * s, _INF),
                                [(k, self.c_exp.ravel(), 1.0), (k, self.c_side.ravel(), self.big_m)]).reshape(n, s)
        self.r_bill = self._rows(np.full(n, -_INF), np.full(n, _INF),
                                 [(np.arange(n), self.c_cost, 1.0)]
                                 + [(np.arange(n), self.c_imp[:, j], 0.0) for j in range(s)]
                                 + [(np.arange(n), self.c_exp[:, j], 0.0) for j in range(s)])
        self.trade = np.ones(n, dtype=bool)
        for t in range(n):
            self._retire_cols[t] += [*self.c_net[t], self.c_total[t], self.c_cost[t], *self.c_imp[t], *self.c_exp[t],
                                     *self.c_side[t]]
            self._retire_rows[t] += [*self.r_net[t], self.r_total[t], self.r_buy[t], self.r_sell[t], *self.r_side[t],
                                     *self.r_imp[t], *self.r_exp[t], self.r_bill[t]]
        self.sessions: dict[int, _Session] = {}
        self._cap_ch = np.zeros((n, s))  # charging rating of the connected known EVs, kW
        self._cap_dis = np.zeros((n, s))
        self._v_rows: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}  # side -> (t, b, row, slack)
        self._v_kept = {+1: np.zeros((n, self.n_bus), bool), -1: np.zeros((n, self.n_bus), bool)}
        self._exclusive: list[tuple[int, int, int, int]] = []  # (step, pair column p_ch, z column, row)
        #: solves that did not end optimal from the previous basis and were repeated from scratch
        self.cold_restarts = 0

    # --- building blocks ---------------------------------------------------------------------------
    def _cols(self, n: int, lower: Any, upper: Any, cost: Any = 0.0, entries=None) -> np.ndarray:
        """Add ``n`` columns (entries in existing rows: ``[(col_local, row, value), ...]``)."""
        lower, upper, cost = (np.broadcast_to(np.asarray(x, float), (n,)).copy() for x in (lower, upper, cost))
        if entries:
            c = np.concatenate([np.broadcast_to(np.asarray(e[0]), np.broadcast(e[0], e[1], e[2]).shape).ravel()
                                for e in entries])
            r = np.concatenate([np.broadcast_to(np.asarray(e[1]), np.broadcast(e[0], e[1], e[2]).shape).ravel()
                                for e in entries])
            v = np.concatenate([np.broadcast_to(np.asarray(e[2], float), np.broadcast(e[0], e[1], e[2]).shape).ravel()
                                for e in entries])
            order = np.argsort(c, kind="stable")
            c, r, v = c[order], r[order], v[order]
            starts = np.searchsorted(c, np.arange(n)).astype(np.int32)
        else:
            r, v, starts = np.zeros(0, np.int32), np.zeros(0), np.zeros(n, np.int32)
        self.h.addCols(n, cost, lower, upper, len(v), starts, r.astype(np.int32), v)
        idx = np.arange(self.n_cols, self.n_cols + n)
        self.n_cols += n
        return idx

    def _rows(self, lower: np.ndarray, upper: np.ndarray, entries) -> np.ndarray:
        """Add rows with entries ``[(row_local, col, value), ...]`` over existing columns."""
        n = len(lower)
        shapes = [np.broadcast(e[0], e[1], e[2]).shape for e in entries]
        r = np.concatenate([np.broadcast_to(np.asarray(e[0]), sh).ravel() for e, sh in zip(entries, shapes, strict=True)])
        c = np.concatenate([np.broadcast_to(np.asarray(e[1]), sh).ravel() for e, sh in zip(entries, shapes, strict=True)])
        v = np.concatenate([np.broadcast_to(np.asarray(e[2], float), sh).ravel() for e, sh in zip(entries, shapes, strict=True)])
        order = np.argsort(r, kind="stable")
        r, c, v = r[order], c[order], v[order]
        starts = np.searchsorted(r, np.arange(n)).astype(np.int32)
        self.h.addRows(n, np.asarray(lower, float), np.asarray(upper, float), len(v), starts, c.astype(np.int32), v)
        idx = np.arange(self.n_rows, self.n_rows + n)
        self.n_rows += n
        return idx

    def _fix_cols(self, cols, lower, upper) -> None:
        cols = np.asarray(cols, dtype=np.int32)
        if cols.size:
            self.h.changeColsBounds(cols.size, cols, np.broadcast_to(np.asarray(lower, float), cols.shape).copy(),
                                    np.broadcast_to(np.asarray(upper, float), cols.shape).copy())

    def _row_bounds(self, rows, lower, upper) -> None:
        rows = np.asarray(rows, dtype=np.int32)
        if rows.size:
            self.h.changeRowsBounds(rows.size, rows, np.broadcast_to(np.asarray(lower, float), rows.shape).copy(),
                                    np.broadcast_to(np.asarray(upper, float), rows.shape).copy())

    def _integrality(self, cols, integer: bool) -> None:
        cols = np.asarray(cols, dtype=np.int32)
        if cols.size:
            self.h.changeColsIntegrality(cols.size, cols, np.full(cols.size, _INT if integer else _CONT))
            (self._integer.update if integer else self._integer.difference_update)(cols.tolist())

    # --- what changes from step to step --------------------------------------------------------------
    def add_session(self, sid: int, charger: int, first: int, last: int, e_start_kwh: float, target_kwh: float,
                    e_min_kwh: float, e_max_kwh: float, capacity_kwh: float, eta_ch: float, eta_dis: float) -> None:
        """An EV on ``charger`` for steps ``first .. last`` (inclusive), with energy ``e_start_kwh`` at the
        start of ``first`` (kWh) and its target, bounds, capacity and efficiencies."""
        steps = np.arange(first, last + 1)
        m = steps.size
        st = int(self.layout.station[charger])
        p_max, d_max = float(self.layout.charge_kw[charger]), float(self.layout.discharge_kw[charger])
        dt = self.dt
        net_rows = self.r_net[steps, st]
        p_ch = self._cols(m, 0.0, p_max, self.pb.early_charging_aud_per_kwh_step * steps * dt,
                          entries=[(np.arange(m), net_rows, -1.0)])  # eq. (1), the tie-break as its cost
        p_dis = self._cols(m, 0.0, d_max, entries=[(np.arange(m), net_rows, 1.0)])  # eq. (2)
        energy = self._cols(m, e_min_kwh, e_max_kwh)  # eq. (5)
        weight = self.pb.kappa_batt_aud * 0.5 / (capacity_kwh * self.pb.cycle_life)
        deg = self._cols(m, 0.0, _INF, cost=1.0)
        unmet = self._cols(1, 0.0, _INF, cost=self.pb.sigma_aud_per_kwh)
        k = np.arange(m)
        rhs = np.zeros(m)
        rhs[0] = e_start_kwh
        # eq. (4): E_k - E_{k-1} - eta^ch dt p^ch_k + dt / eta^dis p^dis_k = E_start (first pair) or 0
        dyn = self._rows(rhs, rhs, [(k, energy, 1.0), (k[1:], energy[:-1], -1.0), (k, p_ch, -eta_ch * dt),
                                    (k, p_dis, dt / eta_dis)])
        # eq. (6): d_k >= w |dE_k|
        deg_up = self._rows(np.zeros(m), np.full(m, _INF), [(k, deg, 1.0), (k, p_ch, -weight * eta_ch * dt),
                                                            (k, p_dis, weight * dt / eta_dis)])
        deg_dn = self._rows(np.zeros(m), np.full(m, _INF), [(k, deg, 1.0), (k, p_ch, weight * eta_ch * dt),
                                                            (k, p_dis, -weight * dt / eta_dis)])
        # eq. (12): u + E_last >= E^dem
        unmet_row = self._rows(np.array([target_kwh]), np.array([_INF]), [(0, unmet[0], 1.0), (0, energy[-1], 1.0)])
        for j, t in enumerate(steps):
            self._retire_cols[t] += [p_ch[j], p_dis[j], energy[j], deg[j]]
            self._retire_rows[t] += [dyn[j], deg_up[j], deg_dn[j]]
        self._retire_cols[last].append(unmet[0])
        self._retire_rows[last].append(unmet_row[0])
        self._cap_ch[steps, st] += p_max
        self._cap_dis[steps, st] += d_max
        self.sessions[sid] = _Session(charger=charger, station=st, first=first, last=last, p_ch=p_ch, p_dis=p_dis,
                                      energy=energy, deg=deg, dyn=dyn, unmet_col=unmet[0], unmet_row=unmet_row[0],
                                      eta_ch=eta_ch, eta_dis=eta_dis, weight=weight, target=target_kwh)

    def retire_before(self, t: int) -> None:
        """Fix every column of the steps before ``t`` at 0 and free their rows."""
        for k in range(self._retired, t):
            cols = self._retire_cols[k]
            self._fix_cols(cols, 0.0, 0.0)
            self._integrality([c for c in cols if c in self._integer], False)
            self._row_bounds(self._retire_rows[k], -_INF, _INF)
        self._retired = max(self._retired, t)

    def set_energy(self, sid: int, t: int, e_kwh: float) -> None:
        """EV ``sid`` holds ``e_kwh`` at the start of step ``t``: its state row of ``t`` no longer
        follows the step before."""
        s = self.sessions[sid]
        j = t - s.first
        if j > 0:
            self.h.changeCoeff(int(s.dyn[j]), int(s.energy[j - 1]), 0.0)
        self._row_bounds([s.dyn[j]], e_kwh, e_kwh)

    def set_day(self, t: int, day: Scenario, v_base_pu: np.ndarray, margin_pu: float) -> None:
        """Prices, PV and voltage limits of the receding day ``day`` (its step ``k`` is step ``t + k``);
        ``v_base_pu``: the LinDistFlow voltages with every station at 0 kW plus the AC offset,
        ``(n, n_bus)``; the limits are kept ``margin_pu`` inside the band."""
        n, dt = day.n_steps, self.dt
        steps = np.arange(t, t + n)
        self._row_bounds(self.r_net[steps].ravel(), -day.pv_kw.ravel(), -day.pv_kw.ravel())
        trade = day.buy_aud_per_kwh >= day.sell_aud_per_kwh
        for k, step in enumerate(steps):
            if trade[k]:
                self.h.changeCoeff(int(self.r_buy[step]), int(self.c_total[step]), -float(day.buy_aud_per_kwh[k]) * dt)
                self.h.changeCoeff(int(self.r_sell[step]), int(self.c_total[step]), -float(day.sell_aud_per_kwh[k]) * dt)
            else:
                for j in range(self.n_st):
                    self.h.changeCoeff(int(self.r_bill[step]), int(self.c_imp[step, j]), -float(day.buy_aud_per_kwh[k]) * dt)
                    self.h.changeCoeff(int(self.r_bill[step]), int(self.c_exp[step, j]), float(day.sell_aud_per_kwh[k]) * dt)
            if trade[k] != self.trade[step]:
                self._set_trade(step, bool(trade[k]))
        if self.pb.voltage_limits:
            self._set_voltage_limits(steps, v_base_pu, np.asarray(day.pv_kw, float), margin_pu)

    def _set_trade(self, step: int, trade: bool) -> None:
        side = [*self.c_imp[step], *self.c_exp[step]]
        if trade:
            self._row_bounds([self.r_buy[step], self.r_sell[step]], 0.0, _INF)
            self._row_bounds([*self.r_side[step], *self.r_imp[step], *self.r_exp[step], self.r_bill[step]], -_INF, _INF)
            self._fix_cols([*side, *self.c_side[step]], 0.0, 0.0)
            self._integrality(self.c_side[step], False)
        else:
            self._row_bounds([self.r_buy[step], self.r_sell[step]], -_INF, _INF)
            self._row_bounds([*self.r_side[step], self.r_bill[step]], 0.0, 0.0)
            self._row_bounds(self.r_imp[step], -_INF, 0.0)
            self._row_bounds(self.r_exp[step], -_INF, self.big_m)
            self._fix_cols(side, 0.0, _INF)
            self._fix_cols(self.c_side[step], 0.0, 1.0)
            self._integrality(self.c_side[step], True)
        self.trade[step] = trade

    def _set_voltage_limits(self, steps: np.ndarray, v_base: np.ndarray, pv_kw: np.ndarray, margin_pu: float) -> None:
        lo = self.pb.v_lower_pu + max(margin_pu, self.pb.limit_margin_pu)
        hi = self.pb.v_upper_pu - max(margin_pu, self.pb.limit_margin_pu)
        n_lo, n_hi = -self._cap_dis[steps] - pv_kw, self._cap_ch[steps] - pv_kw  # the range of N, kW
        s_pos, s_neg = np.maximum(self.s_st, 0.0), np.minimum(self.s_st, 0.0)
        v_min = v_base + n_lo @ s_pos.T + n_hi @ s_neg.T  # the lowest LinDistFlow voltage any power reaches
        v_max = v_base + n_hi @ s_pos.T + n_lo @ s_neg.T
        for side, need in ((+1, v_min < lo + 1e-9), (-1, v_max > hi - 1e-9)):
            new = need & ~self._v_kept[side][steps]
            if new.any():
                self._add_voltage_rows(side, steps, new)
            rows = self._v_rows.get(side)
            if rows is None:
                continue
            tk, bk, r, _ = rows
            live = tk >= steps[0]
            k = tk[live] - steps[0]
            if side > 0:  # S N + s >= lo - v_base
                self._row_bounds(r[live], lo - v_base[k, bk[live]], _INF)
            else:  # S N - s <= hi - v_base
                self._row_bounds(r[live], -_INF, hi - v_base[k, bk[live]])

    def _add_voltage_rows(self, side: int, steps: np.ndarray, new: np.ndarray) -> None:
        kk, bk = np.nonzero(new)
        tk = steps[kk]
        m = tk.size
        slack = self._cols(m, 0.0, _INF, cost=self.pb.slack_penalty_aud_per_pu)
        j = np.arange(m)
        entries = [(j, slack, float(side))] + [(j, self.c_net[tk, s], self.s_st[bk, s]) for s in range(self.n_st)]
        r = self._rows(np.full(m, -_INF), np.full(m, _INF), entries)
        for q in range(m):
            self._retire_cols[tk[q]].append(int(slack[q]))
            self._retire_rows[tk[q]].append(int(r[q]))
        self._v_kept[side][tk, bk] = True
        old = self._v_rows.get(side)
        rows = (tk, bk, r, slack)
        if old is not None:
            rows = tuple(np.concatenate([a, b]) for a, b in zip(old, rows, strict=True))
        self._v_rows[side] = rows

    # --- solving ---------------------------------------------------------------------------------------
    def solve(self, t: int, day: Scenario, offset_pu: np.ndarray | None, margin_pu: float,
              problem: OracleProblem | None = None, max_rounds: int = 10) -> OracleSchedule:
        """Solve the receding day from step ``t`` (after :meth:`add_session` / :meth:`set_energy` for
        step ``t``), with the limits of eq. (10) on ``v_lin + offset_pu`` and exclusivity (eq. 3) at
        step ``t`` (binaries where the relaxation charges and discharges one EV at once, as
        ``exclusivity="first_step"``). ``problem``: the problem whose base load gives the station-free
        voltages (default: the one the model was built with; the MPC passes its per-bus forecast).
        Returns the schedule of the receding day (its step 0 is ``t``)."""
        v_lin_base = _lindistflow_base_pu(day, problem if problem is not None else self.pb)
        v_base = v_lin_base if offset_pu is None else v_lin_base + offset_pu
        self.set_day(t, day, v_base, margin_pu)
        now = [(sid, s) for sid, s in self.sessions.items() if s.first <= t <= s.last]
        for round_ in range(2 * max_rounds):
            x = self._run(day)
            both = [(sid, s) for sid, s in now
                    if x[s.p_ch[t - s.first]] > EXCLUSIVITY_TOL_KW and x[s.p_dis[t - s.first]] > EXCLUSIVITY_TOL_KW]
            if not both:
                break
            if round_ + 1 >= max_rounds:  # bind every connected charger of the step
                both = now
            self._bind_exclusive(t, [s for _, s in both])
        else:
            raise OracleError(f"mpc: step {t} of {day.name!r} still charges and discharges one EV at once after "
                              f"{2 * max_rounds} rounds of exclusivity binaries")
        return self._schedule(t, day, x, v_lin_base, v_base, offset_pu)

    def _bind_exclusive(self, t: int, sessions: list[_Session]) -> None:
        for s in sessions:
            j = t - s.first
            if any(e[1] == s.p_ch[j] for e in self._exclusive):
                continue
            p_max, d_max = float(self.layout.charge_kw[s.charger]), float(self.layout.discharge_kw[s.charger])
            z = self._cols(1, 0.0, 1.0)
            self._integrality(z, True)
            r = self._rows(np.array([-_INF, -_INF]), np.array([p_max, 0.0]),
                           [(0, s.p_ch[j], 1.0), (0, z[0], p_max), (1, s.p_dis[j], 1.0), (1, z[0], -d_max)])
            self._retire_cols[t].append(int(z[0]))
            self._retire_rows[t] += [int(r[0]), int(r[1])]
            self._exclusive.append((t, int(s.p_ch[j]), int(z[0]), int(r[0])))

    def _run(self, day: Scenario) -> np.ndarray:
        if self.h.run() == highspy.HighsStatus.kError:
            raise OracleError(f"mpc: HiGHS failed on the receding LP of {day.name!r} (run status kError)")
        status = self.h.getModelStatus()
        if status != highspy.HighsModelStatus.kOptimal:  # a warm start gone wrong: once more from scratch
            self.cold_restarts += 1
            self.h.clearSolver()
            self.h.run()
            status = self.h.getModelStatus()
        if status != highspy.HighsModelStatus.kOptimal:
            raise OracleError(f"mpc: the receding LP of {day.name!r} solved with HiGHS status "
                              f"{self.h.modelStatusToString(status)!r}")
        return np.asarray(self.h.getSolution().col_value)

    def _schedule(self, t: int, day: Scenario, x: np.ndarray, v_lin_base: np.ndarray, v_base: np.ndarray,
                  offset_pu: np.ndarray | None) -> OracleSchedule:
        n, dt = day.n_steps, self.dt
        p_kw = np.zeros((n, self.layout.n_chargers))
        degradation = unmet = 0.0
        for s in self.sessions.values():
            if s.last < t:
                continue
            j = np.arange(max(t, s.first) - s.first, s.last - s.first + 1)
            pc, pd = np.maximum(x[s.p_ch[j]], 0.0), np.maximum(x[s.p_dis[j]], 0.0)
            p_kw[s.first + j - t, s.charger] = pc - pd
            degradation += float(np.sum(s.weight * np.abs(s.eta_ch * dt * pc - dt / s.eta_dis * pd)))
            unmet += self.pb.sigma_aud_per_kwh * max(s.target - float(x[s.energy[-1]]), 0.0)
        net = p_kw @ self.layout.station_sum_matrix().T - day.pv_kw
        total = net.sum(axis=1)
        buy, sell = day.buy_aud_per_kwh, day.sell_aud_per_kwh
        trade = buy >= sell
        steps = np.arange(t, t + n)
        energy_cost = float(np.sum(np.maximum(buy * total, sell * total)[trade]) * dt)
        for k in np.flatnonzero(~trade):
            energy_cost += float(np.sum(buy[k] * x[self.c_imp[steps[k]]] - sell[k] * x[self.c_exp[steps[k]]]) * dt)
        slack = 0.0
        for tk, _, _, cols in self._v_rows.values():
            slack += float(x[cols[tk >= t]].sum())
        dv = net @ self.s_st.T
        v_val, v_lin = v_base + dv, v_lin_base + dv
        n_bin = len(self._integer)
        return OracleSchedule(p_kw=p_kw, trade=trade, objective_aud=energy_cost + degradation + unmet,
                              voltage_slack_pu=slack, v_pu=v_val, binaries=n_bin, status="optimal",
                              offset_pu=np.zeros_like(v_val) if offset_pu is None else np.array(offset_pu),
                              v_lindistflow_pu=v_lin, vvn_lindistflow=voltage_violation_number(v_lin, self.pb.v_lower_pu, self.pb.v_upper_pu),
                              voltage_model="lindistflow" if self.pb.voltage_limits else "none")


__all__ = ["RecedingDayLP"]
