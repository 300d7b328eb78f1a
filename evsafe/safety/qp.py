"""The safety filter's quadratic program, solved directly in numpy (no modelling layer per step).

One step, chargers ``i = 0 .. n-1`` on stations ``s = 0 .. m-1``, constraint rows ``k = 0 .. K-1``::

    minimise    1/2 sum_i w_i (p_i - r_i)^2                    r: requested power, kW; w > 0 (default 1)
    subject to  lo_i <= p_i <= hi_i                              kW
                lower_k <= sum_s S[k, s] N_s <= upper_k          p.u., for every row k
    where       N_s = sum_{i on s} p_i                            station s's charger power, kW

The rows are the predicted bus voltages of :class:`~evsafe.safety.filter.VoltageSafetyFilter`
(one row per bus: ``S`` its sensitivity to the stations' power in p.u. per kW, the bounds its
voltage limits minus the part that does not depend on the chargers). Only the station totals
enter the rows, so given the station "prices" ``lambda = -S^T y`` (``y``: the rows' signed
multipliers, ``> 0`` where a lower bound binds, ``< 0`` where an upper bound does) every charger's
power is ``clip(r_i - lambda_s / w_i, lo_i, hi_i)``.

Method (:func:`solve_filter_qp`):

1. **Pass-through.** A request that meets every row is returned unchanged, bit for bit.
2. **Least violation.** A bound that no power in the box reaches (e.g. the base load alone pulls a
   bus below its lower limit) is relaxed to the closest value the box allows (the box extreme of a
   linear function: a closed form). On a radial network every sensitivity is ``<= 0`` (consuming
   more lowers every voltage), so every lower bound is closest at one point (every charger at
   ``lo``) and every upper bound at another (every charger at ``hi``): the relaxed rows are met
   together, each bus's predicted violation is as small as the box allows, and the QP returns the
   powers nearest to the request among those. Only where the relaxed rows still cannot be met
   together (one bus below its lower limit and another above its upper limit at once, which no
   preset has) the total violation is minimised instead by a small linear program (scipy's HiGHS)
   and the rows are relaxed to its solution.
3. **Dual active set** (Goldfarb-Idnani style, on the rows). Start from the request with no row
   active; add the most violated row (in p.u.); solve the equality-constrained problem of the
   active rows exactly by Newton's method on their multipliers (a concave, piecewise quadratic,
   once differentiable dual; on a piece the Newton step is exact, so it ends in a few steps; a
   station whose chargers are all at a bound gets the curvature of all of them free and an Armijo
   line search, extended by doubling through linear stretches, does the rest); drop a row whose
   multiplier would change sign (partial step, as in Goldfarb-Idnani); a row linearly dependent on
   the active ones replaces the one whose multiplier reaches zero first. At most ``m`` rows are
   active at once (dependent voltage rows, e.g. the buses of one branch, never enter together).
   It ends when no row is violated by more than ``tol_pu``; the KKT conditions then hold to that
   tolerance. Typically 1 to 3 rows are added (one per branch that is too low).
4. **Safety net.** Should it stop before that (``max_iter``, or an equality system the box cannot
   meet), the point is moved toward the least-violating point just far enough to meet every
   (relaxed) row: still within the limits, slightly farther from the request (``converged=False``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Rows are met (and the KKT conditions checked) to this tolerance, p.u.
QP_TOL_PU = 1e-12
#: Most active-set changes of :func:`solve_filter_qp` before the safety net.
QP_MAX_ITER = 40
#: Newton steps per equality-constrained solve.
_NEWTON_STEPS = 60


class FilterQPResult(NamedTuple):
    """What :func:`solve_filter_qp` found.

    Attributes:
        p_kw: applied power per charger, kW, shape ``(n,)``; within ``[lo, hi]``.
        changed: ``False`` when the request met every row and is returned unchanged.
        relaxed: some bound could not be met anywhere in the box and was relaxed to its closest
            achievable value (the least-violating action), bool.
        lower_pu, upper_pu: the bounds actually enforced (the given ones, or relaxed), p.u., ``(K,)``.
        multipliers: signed multiplier of each row (``> 0``: its lower bound binds, ``< 0``: its
            upper bound binds, 0: inactive), in units of ``w`` kW^2 per p.u., ``(K,)``.
        iterations: rows added or dropped by the active-set method.
        converged: the KKT conditions were met to the tolerance (``False``: the safety net acted).
    """

    p_kw: np.ndarray
    changed: bool
    relaxed: bool
    lower_pu: np.ndarray
    upper_pu: np.ndarray
    multipliers: np.ndarray
    iterations: int
    converged: bool


def solve_filter_qp(request_kw: np.ndarray, lo_kw: np.ndarray, hi_kw: np.ndarray, station: np.ndarray,
                    n_stations: int, s_pu_per_kw: np.ndarray, lower_pu: np.ndarray, upper_pu: np.ndarray,
                    weights: np.ndarray | None = None, tol_pu: float = QP_TOL_PU,
                    max_iter: int = QP_MAX_ITER, validate: bool = True) -> FilterQPResult:
    """The charger powers nearest to ``request_kw`` (weighted least squares) in the box that keep
    every row within its bounds (the module docstring has the problem and the method).

    Args:
        request_kw: requested power per charger ``r``, kW, shape ``(n,)``, within ``[lo, hi]``.
        lo_kw, hi_kw: box per charger, kW, shape ``(n,)``, ``lo <= hi``.
        station: station index of each charger, int, shape ``(n,)``, in ``[0, n_stations)``.
        n_stations: number of stations ``m``.
        s_pu_per_kw: row coefficients ``S``, p.u. per kW of station power, shape ``(K, m)``.
        lower_pu, upper_pu: row bounds, p.u., shape ``(K,)`` (``-inf`` / ``+inf`` allowed).
        weights: ``w_i > 0`` per charger (default 1: plain least squares in kW).
        tol_pu: tolerance on the rows and the KKT conditions, p.u.
        max_iter: most active-set changes.
        validate: check shapes, finiteness and ``lo <= request <= hi`` first (callers that build
            valid input, like the filter, skip it).

    Raises:
        ValueError: shapes that do not match, a request outside the box, non-finite input.
    """
    r = np.asarray(request_kw, dtype=np.float64)
    lo = np.asarray(lo_kw, dtype=np.float64)
    hi = np.asarray(hi_kw, dtype=np.float64)
    st = np.asarray(station, dtype=np.int64)
    s = np.asarray(s_pu_per_kw, dtype=np.float64)
    a = np.asarray(lower_pu, dtype=np.float64)
    b = np.asarray(upper_pu, dtype=np.float64)
    n, m = r.shape[0], int(n_stations)
    if validate:
        if lo.shape != (n,) or hi.shape != (n,) or st.shape != (n,) or s.ndim != 2 or s.shape[1] != m \
                or a.shape != (s.shape[0],) or b.shape != (s.shape[0],):
            raise ValueError(f"solve_filter_qp: shapes do not match: request {r.shape}, lo {lo.shape}, hi {hi.shape}, "
                             f"station {st.shape}, S {s.shape} (needs (K, {m})), lower {a.shape}, upper {b.shape}")
        for name, arr in (("request_kw", r), ("lo_kw", lo), ("hi_kw", hi), ("s_pu_per_kw", s)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"solve_filter_qp: {name} has non-finite entries at "
                                 f"{np.argwhere(~np.isfinite(arr)).ravel()[:8].tolist()}")
        if np.any(np.isnan(a)) or np.any(np.isnan(b)) or np.any(a > b):
            raise ValueError("solve_filter_qp: need lower_pu <= upper_pu (no NaN) for every row")
        if np.any(lo > hi) or np.any(r < lo) or np.any(r > hi):
            bad = np.flatnonzero((lo > hi) | (r < lo) | (r > hi))[:8].tolist()
            raise ValueError(f"solve_filter_qp: need lo <= request <= hi for every charger; violated at {bad}")
        w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError("solve_filter_qp: weights must be finite and > 0, one per charger")
        if st.size and (st.min() < 0 or st.max() >= m):
            raise ValueError(f"solve_filter_qp: station indices must lie in [0, {m})")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)

    n_req = np.bincount(st, weights=r, minlength=m)
    value = s @ n_req
    if s.shape[0] == 0 or (np.all(value >= a - tol_pu) and np.all(value <= b + tol_pu)):
        return FilterQPResult(r.copy(), False, False, a.copy(), b.copy(), np.zeros(s.shape[0]), 0, True)

    n_lo = np.bincount(st, weights=lo, minlength=m)
    n_hi = np.bincount(st, weights=hi, minlength=m)
    row_min = np.minimum(s * n_lo, s * n_hi).sum(axis=1)  # range of each row over the box
    row_max = np.maximum(s * n_lo, s * n_hi).sum(axis=1)
    a_eff = np.minimum(a, row_max)  # a lower bound beyond reach: relaxed to the closest value
    b_eff = np.maximum(b, row_min)
    tight_lo = a > row_max + tol_pu  # lower bound beyond reach: met only at S N = row_max
    tight_hi = b < row_min - tol_pu
    relaxed = bool(tight_lo.any() or tight_hi.any())
    p_safe = None
    lo_q, hi_q = lo, hi
    if relaxed:
        p_safe = _corner_point(s, a_eff, b_eff, lo, hi, st, n_lo, n_hi, value, tol_pu)
        if p_safe is None:  # the relaxed rows cannot be met together: minimise the total violation
            a_eff, b_eff, p_safe = _min_total_violation(s, a, b, lo, hi, st, n_lo, n_hi)
        else:
            # a relaxed bound is met only at the box end of every station in its row: pin those stations
            to_lo = np.any(s[tight_lo] < 0.0, axis=0) | np.any(s[tight_hi] > 0.0, axis=0)
            to_hi = np.any(s[tight_lo] > 0.0, axis=0) | np.any(s[tight_hi] < 0.0, axis=0)
            if not np.any(to_lo & to_hi):
                lo_q = np.where(to_hi[st], hi, lo)
                hi_q = np.where(to_lo[st], lo, hi)
    solver, live = _run_active_set(r, lo_q, hi_q, w, st, m, s, a_eff, b_eff, tol_pu, max_iter)
    converged = solver.converged
    if not converged and p_safe is None:
        p_safe = _corner_point(s, a_eff, b_eff, lo, hi, st, n_lo, n_hi, value, tol_pu)
        if p_safe is None:  # rows that no point of the box meets together: least total violation
            a_eff, b_eff, p_safe = _min_total_violation(s, a, b, lo, hi, st, n_lo, n_hi)
            relaxed = bool(np.any(a_eff < a - tol_pu) or np.any(b_eff > b + tol_pu))
            solver, live = _run_active_set(r, lo, hi, w, st, m, s, a_eff, b_eff, tol_pu, max_iter)
            converged = solver.converged
    p = solver.p
    if not converged:
        p = _blend_to_feasible(p, p_safe, st, m, s[live], a_eff[live], b_eff[live])
    y = np.zeros(s.shape[0])
    y[live[solver.active]] = solver.y
    return FilterQPResult(p, True, relaxed, a_eff, b_eff, y, solver.changes, converged)


def _run_active_set(r, lo, hi, w, st, m, s, a, b, tol_pu, max_iter):
    """The active-set method on the rows that can bind somewhere in the box ``[lo, hi]``."""
    n_lo = np.bincount(st, weights=lo, minlength=m)
    n_hi = np.bincount(st, weights=hi, minlength=m)
    row_min = np.minimum(s * n_lo, s * n_hi).sum(axis=1)
    row_max = np.maximum(s * n_lo, s * n_hi).sum(axis=1)
    live = np.flatnonzero((row_min < a - tol_pu) | (row_max > b + tol_pu))
    solver = _ActiveSet(np.minimum(np.maximum(r, lo), hi), lo, hi, w, st, m, s[live], a[live], b[live], tol_pu)
    solver.converged = solver.run(max_iter)
    return solver, live


class _ActiveSet:
    """The dual active-set method of the module docstring (step 3) on rows ``a <= S N <= b``."""

    def __init__(self, r, lo, hi, w, st, m, s, a, b, tol_pu):
        self.r, self.lo, self.hi, self.w, self.st, self.m = r, lo, hi, w, st, m
        self.s, self.a, self.b, self.tol = s, a, b, tol_pu
        self.inv_w = 1.0 / w
        movable = hi > lo
        self.movable = movable
        self.d_all = np.bincount(st, weights=np.where(movable, self.inv_w, 0.0), minlength=m)
        self.active: list[int] = []
        self.side = np.zeros(0)  # +1: lower bound active, -1: upper bound active
        self.y = np.zeros(0)
        self.changes = 0
        self._evaluate(np.zeros(m))

    def _evaluate(self, lam: np.ndarray) -> None:
        self.lam = lam
        self.z = self.r - lam[self.st] * self.inv_w
        self.p = np.minimum(np.maximum(self.z, self.lo), self.hi)
        self.n = np.bincount(self.st, weights=self.p, minlength=self.m)

    def run(self, max_iter: int) -> bool:
        s, a, b, tol = self.s, self.a, self.b, self.tol
        for _ in range(max_iter):
            value = s @ self.n
            low, high = a - value, value - b
            viol = np.maximum(low, high)
            if self.active:
                viol[self.active] = -np.inf
            j = int(np.argmax(viol)) if viol.size else 0
            if not viol.size or viol[j] <= tol:
                return True
            side_j = 1.0 if low[j] > high[j] else -1.0
            if not self._add(j, side_j):
                return False
        return False

    def _add(self, j: int, side_j: float) -> bool:
        """Make row ``j`` active on ``side_j`` and re-solve. A row linearly dependent on the active
        ones first takes over from them as in Goldfarb-Idnani: raising its multiplier by ``t`` (its
        sign) and moving the active ones by ``-t beta`` keeps every price, until the first active
        multiplier reaches zero and that row leaves."""
        s = self.s
        y_j = 0.0
        while self.active:
            sa = s[self.active]
            beta, *_ = np.linalg.lstsq(sa.T, s[j], rcond=None)
            if np.linalg.norm(sa.T @ beta - s[j]) > 1e-9 * np.linalg.norm(s[j]):
                break  # independent of the active rows
            rate = side_j * beta * self.side  # > 0: that multiplier shrinks toward zero
            ratio = np.where(rate > 1e-15, np.abs(self.y) / np.where(rate > 1e-15, rate, 1.0), np.inf)
            k = int(np.argmin(ratio))
            if not np.isfinite(ratio[k]):
                return False  # no active row gives way: the rows contradict each other
            self.y = self.y - ratio[k] * side_j * beta
            y_j += ratio[k] * side_j
            self._drop(k)
        self.active.append(j)
        self.side = np.append(self.side, side_j)
        self.y = np.append(self.y, y_j)
        self.changes += 1
        return self._solve_equality()

    def _drop(self, k: int) -> None:
        del self.active[k]
        self.side = np.delete(self.side, k)
        self.y = np.delete(self.y, k)
        self.changes += 1

    def _interior(self) -> np.ndarray:
        return (self.z > self.lo) & (self.z < self.hi)

    def _at_bound(self) -> np.ndarray:
        return (self.z == self.lo) | (self.z == self.hi)

    def _step(self, sa: np.ndarray, resid: np.ndarray, free: np.ndarray) -> np.ndarray:
        """Newton step ``-(S_A D S_A^T)^+ resid``, ``D_s`` the sum of ``1 / w`` over the chargers
        of station ``s`` in ``free`` (least squares where that is singular: a station whose
        chargers are all clipped has no curvature; the line search extends such steps)."""
        d = np.bincount(self.st, weights=np.where(free, self.inv_w, 0.0), minlength=self.m)
        hess = (sa * d) @ sa.T
        if np.linalg.cond(hess) < 1e12:
            return -np.linalg.solve(hess, resid)
        # singular: scale the null directions with the curvature of every charger free
        hess_all = (sa * self.d_all) @ sa.T
        return -np.linalg.lstsq(hess + 1e-6 * hess_all, resid, rcond=None)[0]

    def _targets(self) -> np.ndarray:
        return np.where(self.side > 0, self.a[self.active], self.b[self.active])

    def _solve_equality(self) -> bool:
        """Newton on the active rows' multipliers until they hold with equality, dropping any
        multiplier that would change sign (partial step). Returns ``False`` if it cannot."""
        while self.active:
            y_start = self.y.copy()
            if not (self._exact_one_row() if len(self.active) == 1 else self._newton()):
                return False
            wrong = self.y * self.side < 0.0
            if not wrong.any():
                return True
            # partial step: stop where the first multiplier reaches zero, drop it, go on
            delta = self.y - y_start
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(wrong, -y_start / delta, np.inf)
            k = int(np.argmin(t))
            self.y = y_start + max(float(t[k]), 0.0) * delta
            self._drop(k)
            self._evaluate(-(self.s[self.active].T @ self.y) if self.active else np.zeros(self.m))
        return True

    def _q(self, sa: np.ndarray, target: np.ndarray, y: np.ndarray) -> float:
        lam = -(sa.T @ y)
        self._evaluate(lam)
        dp = self.p - self.r
        return 0.5 * float(np.dot(self.w * dp, dp)) + float(lam @ self.n) + float(target @ y)

    def _exact_one_row(self) -> bool:
        """One active row ``j``: the powers ``clip(r_i + c_i y, lo_i, hi_i)``, ``c_i = S[j, s_i] / w_i``,
        make the row's value ``v(y)`` nondecreasing and piecewise linear in its multiplier ``y``;
        its root ``v(y) = target`` is found exactly from the sorted breakpoints."""
        j = self.active[0]
        target = float(self._targets()[0])
        sig = self.s[j][self.st]  # the row's coefficient of each charger, p.u./kW
        c = sig * self.inv_w
        use = self.movable & (c != 0.0)
        if not use.any():
            return False
        r, lo, hi, cu, su = self.r[use], self.lo[use], self.hi[use], c[use], sig[use]
        ya, yb = (hi - r) / cu, (lo - r) / cu  # y where the charger leaves hi / reaches lo (c < 0)
        ya, yb = np.minimum(ya, yb), np.maximum(ya, yb)
        slope_i = su * cu  # >= 0: the row's rise per unit of y while the charger is inside its box
        fixed = float(np.dot(sig[~use], self.r[~use]))  # chargers the row does not move (r is in their box)
        start = fixed + float(np.dot(su, np.where(cu < 0.0, hi, lo)))  # v at y -> -inf
        points = np.concatenate([ya, yb])
        order = np.argsort(points, kind="stable")
        bp = points[order]
        dslope = np.concatenate([slope_i, -slope_i])[order]
        slope_after = np.cumsum(dslope)
        v_bp = start + np.concatenate([[0.0], np.cumsum(slope_after[:-1] * np.diff(bp))])
        if target <= v_bp[0]:
            y = bp[0] if target >= v_bp[0] - self.tol else None
        elif target >= v_bp[-1]:
            y = bp[-1] if target <= v_bp[-1] + self.tol else None
        else:
            k = int(np.searchsorted(v_bp, target, side="right")) - 1
            y = bp[k] + ((target - v_bp[k]) / slope_after[k] if slope_after[k] > 0.0 else 0.0)
        if y is None:
            return False  # the box cannot meet the row with equality
        self.y = np.array([y])
        self._evaluate(-(self.s[self.active].T @ self.y))
        return True

    def _newton(self) -> bool:
        sa = self.s[self.active]
        target = self._targets()
        y = self.y
        q = self._q(sa, target, y)
        tol = self.tol
        for _ in range(_NEWTON_STEPS):
            resid = sa @ self.n - target  # the active rows' distance from their bound
            if np.max(np.abs(resid)) <= tol:
                self.y = y
                return True
            # curvature: chargers inside their box, plus those at a bound that the price change
            # pushes inside (side from a first step without them); a station with none gets the
            # curvature of all its chargers
            step = self._step(sa, resid, self._interior() | (self._at_bound() & self.movable))
            dlam = -(sa.T @ step)  # > 0: the station's price rises, its powers fall
            down = dlam[self.st] > 0.0
            z = self.z
            at_bound = (((z == self.hi) & down) | ((z == self.lo) & ~down)) & self.movable
            step = self._step(sa, resid, self._interior() | at_bound)
            slope = float(-resid @ step)  # directional derivative of q (gradient = -resid)
            alpha, accepted = 1.0, False
            for _ in range(60):
                y_new = y + alpha * step
                q_new = self._q(sa, target, y_new)
                if q_new >= q + 1e-4 * alpha * slope - 1e-15 * max(1.0, abs(q)):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                self._q(sa, target, y)
                self.y = y
                return False
            if alpha == 1.0:  # a linear stretch (every charger of a station at a bound): extend
                for _ in range(60):
                    y_try = y + 2.0 * alpha * step
                    q_try = self._q(sa, target, y_try)
                    if q_try <= q_new + 1e-4 * alpha * slope:
                        self._q(sa, target, y_new)
                        break
                    alpha, y_new, q_new = 2.0 * alpha, y_try, q_try
            y, q = y_new, q_new
        self.y = y
        return bool(np.max(np.abs(sa @ self.n - target)) <= tol)


def _corner_point(s, a, b, lo, hi, st, n_lo, n_hi, value, tol_pu):
    """Charger powers at a station-wise corner of the box that keep every (relaxed) row within its
    bounds, or ``None``. Tried: every charger at ``lo`` (least consumption: every lower voltage
    bound as close as the box allows), every charger at ``hi``, and each station at the end its
    violated rows prefer."""
    push = np.maximum(a - value, 0.0) @ s - np.maximum(value - b, 0.0) @ s  # > 0: the rows want N lower
    m = n_lo.shape[0]
    for at_lo in (np.ones(m, dtype=bool), np.zeros(m, dtype=bool), push <= 0.0):
        val = s @ np.where(at_lo, n_lo, n_hi)
        if np.all(val >= a - tol_pu) and np.all(val <= b + tol_pu):
            return np.where(at_lo[st], lo, hi)
    return None


def _min_total_violation(s, a, b, lo, hi, st, n_lo, n_hi):
    """Bounds relaxed to the station totals ``N*`` in the box that minimise the total violation
    ``sum_k (a_k - S_k N)^+ + (S_k N - b_k)^+`` (a linear program, scipy's HiGHS):
    ``(lower_relaxed, upper_relaxed, p_at_N*)``, p.u. and kW."""
    from scipy.optimize import linprog  # heavy: only for the rare infeasible step

    k, m = s.shape
    fin_a, fin_b = np.isfinite(a), np.isfinite(b)
    a_ub = np.vstack([np.hstack([-s[fin_a], -np.eye(k)[fin_a]]), np.hstack([s[fin_b], -np.eye(k)[fin_b]])])
    b_ub = np.concatenate([-a[fin_a], b[fin_b]])
    bounds = [(float(x), float(y)) for x, y in zip(n_lo, n_hi, strict=True)] + [(0.0, None)] * k
    res = linprog(np.concatenate([np.zeros(m), np.ones(k)]), A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    n_star = np.clip(res.x[:m], n_lo, n_hi) if res.status == 0 else n_lo.copy()
    span = n_hi - n_lo
    theta = np.divide(n_star - n_lo, span, out=np.zeros(m), where=span > 0)
    p = lo + theta[st] * (hi - lo)
    val = s @ np.bincount(st, weights=p, minlength=m)
    return np.minimum(a, val), np.maximum(b, val), p


def _blend_to_feasible(p, p_safe, st, m, s, a, b):
    """The point ``p + t (p_safe - p)`` with the least ``t in [0, 1]`` that keeps every row within
    its bounds (``p_safe`` does; the rows are linear in ``t``)."""
    v_p = s @ np.bincount(st, weights=p, minlength=m)
    v_s = s @ np.bincount(st, weights=p_safe, minlength=m)
    dv = v_s - v_p
    t = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        low = v_p < a
        high = v_p > b
        if np.any(low & (dv <= 0)) or np.any(high & (dv >= 0)):
            return p_safe.copy()
        if low.any():
            t = max(t, float(np.max((a[low] - v_p[low]) / dv[low])))
        if high.any():
            t = max(t, float(np.max((b[high] - v_p[high]) / dv[high])))
    t = min(1.0, t * (1.0 + 1e-9) + 1e-12)
    return p + t * (p_safe - p)


__all__ = ["QP_MAX_ITER", "QP_TOL_PU", "FilterQPResult", "solve_filter_qp"]
