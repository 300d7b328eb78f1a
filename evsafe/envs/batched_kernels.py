"""Compiled (numba) kernels of :class:`evsafe.envs.BatchedEVChargingGrid`.

The batched env's element-wise work over ``K x n_chargers`` (the action mappings, eqs. 1-6), over
``K x n_stations`` (trading, grid exchange, eq. 13) and over ``K x n_bus`` (eqs. 14-16, the
observation) as loops compiled with numba, reading the per-day tables of each sub-env in
place from the per-day stacks (``(n_days, n_steps + 1, n_ch)`` for the schedule and the
observation, ``(n_days, n_steps, ...)`` for prices, PV and base load; ``slot[k]`` is sub-env ``k``'s day,
``t[k]`` its step) instead of gathering them into temporaries first.

**The same floating-point operations as numpy.** The per-element formulas are those of
``evsafe.envs.physics`` itself (its ``@formula`` scalar functions, inlined here; the single env
applies the same functions through ufuncs compiled from them), ``max`` / ``min`` are
:func:`~evsafe.envs.physics.maximum` / :func:`~evsafe.envs.physics.minimum` (numpy's NaN and tie
rules, so even the signs of zeros are numpy's), and every sum over chargers,
stations or buses is :func:`pairwise_sum`, numpy's own summation order for ``ndarray.sum`` (8
interleaved accumulators, halving above 128 terms); numba compiles without ``fastmath``, so
nothing is re-associated or fused. The products that go through BLAS
(stations <- chargers, buses <- stations, LinDistFlow's ``M [p; q]``) stay numpy matrix products,
as in the numpy-only batched env these kernels replaced. Against a single env
(``tests/test_batched_env.py``) the per-charger quantities are bit-identical and the station sums
and voltages agree to rounding (the test allows 1e-12; their BLAS products have other shapes);
``tests/test_training_vec_env.py`` checks that training through either gives the same models
(docs/networks.md has the measurements).

**Only the chargers that can change anything are computed.** Per day and step the stacks hold
the chargers with an EV (``connected_n`` / ``connected_idx``) and those with an EV now or one
arriving at the next step (``active_n`` / ``active_idx``), built once per day by
:func:`active_chargers`. A charger outside them holds ``+-0.0`` kWh and every output of its step
and every computed observation entry is ``+0.0`` in numpy too, so the kernels zero-fill those
(or keep the static row's ``+0.0``) and loop over the listed chargers only (:func:`charger_step`
states when: the deadline mappings with no action entry outside ``[-1, 1]``; the power mode
and clipped actions run every charger). ``tests/test_batched_env.py`` checks this against the
same kernels run over every charger, bit for bit.

Compiled on first use and cached on disk (``cache=True``; numba's ``__pycache__`` next to this
file, or its user-wide cache where that is not writable): the first process to step a batched
env compiles the kernels, later ones load the cache (docs/benchmarks.md has the times).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numba as nb
import numpy as np

from evsafe.envs import physics
from evsafe.envs.physics import (
    bid_kw,
    charge_limit_kw,
    clip,
    deadline_mapped_kw,
    deadline_slack_kwh,
    discharge_limit_kw,
    energy_change_kwh,
    excess_action_kw,
    export_kw,
    fast_power_kw,
    greedy_trade,
    import_kw,
    laxity_fraction,
    must_power_kw,
    offer_kw,
    requested_power_kw,
    shortfall_kwh,
    traded_kw,
    v2g_power_kw,
    violation_pu,
)
from evsafe.envs.physics import maximum as _maximum

#: action modes as kernel codes (``EVChargingGridConfig.action_mode``)
ACTION_MODE_CODES = {"power": 0, "deadline": 1, "deadline_g2v": 2}


@nb.njit(cache=True, inline="always")
def _block_sum(a: np.ndarray, start: int, n: int) -> float:
    """numpy's pairwise summation of ``a[start:start + n]`` for ``n <= 128`` (one leaf)."""
    if n < 8:
        res = -0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        j = start + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@nb.njit(cache=True, inline="always")
def _halves(n: int) -> int:
    """numpy's split point of a pairwise sum of ``n > 128`` terms (half, down to a multiple of 8)."""
    half = n // 2
    return half - half % 8


# numpy's halving, unrolled: _sum_split<k> is exact for any run that <= k halvings bring to
# <= 128 terms. A halving leaves at most ceil(n / 2) + 7 terms (1,024 -> 519 -> 267 -> 141 -> 78),
# so _sum_split4 is exact for every n <= 1,024.
@nb.njit(cache=True)
def _sum_split1(a: np.ndarray, start: int, n: int) -> float:
    if n <= 128:
        return _block_sum(a, start, n)
    h = _halves(n)
    return _block_sum(a, start, h) + _block_sum(a, start + h, n - h)


@nb.njit(cache=True)
def _sum_split2(a: np.ndarray, start: int, n: int) -> float:
    if n <= 128:
        return _block_sum(a, start, n)
    h = _halves(n)
    return _sum_split1(a, start, h) + _sum_split1(a, start + h, n - h)


@nb.njit(cache=True)
def _sum_split3(a: np.ndarray, start: int, n: int) -> float:
    if n <= 128:
        return _block_sum(a, start, n)
    h = _halves(n)
    return _sum_split2(a, start, h) + _sum_split2(a, start + h, n - h)


@nb.njit(cache=True)
def _sum_split4(a: np.ndarray, start: int, n: int) -> float:
    if n <= 128:
        return _block_sum(a, start, n)
    h = _halves(n)
    return _sum_split3(a, start, h) + _sum_split3(a, start + h, n - h)


@nb.njit(cache=True)
def pairwise_sum(a: np.ndarray, start: int, n: int) -> float:
    """``a[start:start + n].sum()`` in numpy's order, so the result is the same to the last bit:
    numpy's ``pairwise_sum`` for a contiguous float64 run (a plain loop below 8 terms, 8
    interleaved accumulators up to 128, else ``sum(first half) + sum(second half)`` with the
    split at a multiple of 8, the result added to the identity ``+0.0``). The halving is walked with an explicit stack, not recursion
    (numba's on-disk cache does not reload self-recursive functions reliably); up to 1,024
    terms by nested halvings that allocate nothing."""
    # numpy adds the run to its identity, +0.0
    if n <= 128:  # one leaf, and one halving (n <= 241) below: the common sizes, without a call
        return 0.0 + _block_sum(a, start, n)
    h = _halves(n)
    if n - h <= 128:
        return 0.0 + (_block_sum(a, start, h) + _block_sum(a, start + h, n - h))
    if n <= 1024:
        return 0.0 + _sum_split4(a, start, n)
    depth = 64  # each level at least halves n: enough for any int64 length
    node_start = np.empty(depth, dtype=np.int64)
    node_n = np.empty(depth, dtype=np.int64)
    node_state = np.zeros(depth, dtype=np.int64)  # 0: new, 1: left half done, 2: both halves done
    values = np.empty(depth + 1)
    top, n_values = 0, 0
    node_start[0], node_n[0] = start, n
    while top >= 0:
        s, m = node_start[top], node_n[top]
        if m <= 128:
            values[n_values] = _block_sum(a, s, m)
            n_values += 1
            top -= 1
            continue
        half = _halves(m)
        if node_state[top] == 0:  # descend into the first half
            node_state[top] = 1
            top += 1
            node_start[top], node_n[top], node_state[top] = s, half, 0
        elif node_state[top] == 1:  # then the second
            node_state[top] = 2
            top += 1
            node_start[top], node_n[top], node_state[top] = s + half, m - half, 0
        else:  # both done: first + second
            values[n_values - 2] = values[n_values - 2] + values[n_values - 1]
            n_values -= 1
            top -= 1
    return 0.0 + values[0]


def active_chargers(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(n, idx)`` of a ``(n_steps + 1, n_ch)`` bool table: ``n[t]`` is the number of chargers
    with ``mask[t]`` set (int64, ``(n_steps + 1,)``) and ``idx[t, :n[t]]`` those chargers in
    increasing order (int32, ``(n_steps + 1, n_ch)``; the rest of a row is padding)."""
    mask = np.asarray(mask, dtype=bool)
    idx = np.argsort(~mask, axis=1, kind="stable").astype(np.int32)
    return mask.sum(axis=1).astype(np.int64), idx


@nb.njit(cache=True)
def charger_step(a_ch, action_col, mode, over, slot, t, e, connected, e_min, e_max, eta_ch_t, eta_dis_t, e_target,
                 capacity, departing, departure_step, arriving, e_arrival, active_n, active_idx, charge_kw,
                 discharge_kw, dt_h, kappa_half, cycle_life, p_out, clipped_out, delta_out, e_next_out, ev_energy_out,
                 row_out):
    """The chargers' half of a step for every sub-env (``EVChargingGridEnv.charger_request`` and
    eqs. 4, 6, 12 of its ``step``).

    Args:
        a_ch: charger actions, ``(K, n_charger_actions)``; charger ``c`` reads column ``action_col[c]``.
        mode: :data:`ACTION_MODE_CODES` of the config's ``action_mode``.
        over: ``(K,)`` bool, the sub-env's action has an entry outside ``[-1, 1]``.
        slot, t: ``(K,)`` int64, each sub-env's day (row of the stacks) and step.
        e: energy per charger now, kWh, ``(K, n_ch)``.
        connected ... e_arrival: the schedule stacks, ``(n_days, n_steps + 1, n_ch)``.
        active_n, active_idx: per day and step, how many chargers have an EV now or one arriving
            at the next step, and which (``(n_days, n_steps + 1)``, ``(n_days, n_steps + 1, n_ch)``,
            the first ``active_n`` entries of a row; :func:`active_chargers`).
        charge_kw, discharge_kw: ``P^ch`` / ``P^disch`` per charger, kW, ``(n_ch,)``.
        dt_h: step length, h; kappa_half: ``kappa^batt * 0.5``, AUD; cycle_life: ``L^cyc``.
        p_out, clipped_out, delta_out, e_next_out, ev_energy_out: ``(K, n_ch)`` outputs: applied
            power (kW), clipped power (kW), energy change (kWh, eq. 4), the energy at the start of
            step ``t + 1`` (departures leave, that step's arrivals plug in) and the energy after
            the step times ``connected`` (kWh).
        row_out: ``(K, 4)`` output: degradation cost (AUD, eq. 6 x kappa), unmet energy of the EVs
            that leave (kWh, eq. 12 / sigma), total clipped power and the deadline mapping's
            shift (kW).

    **Only the active chargers are computed where the rest is known to be zero.** A charger
    with no EV now and none arriving at ``t + 1`` holds ``+-0.0`` kWh (a reset gives ``0.0``, a
    departure ``E x 0``), so eqs. (1)-(6) and (12) give it ``+0.0`` for every output, bit for
    bit, as long as its clipped power is ``+0.0`` too: true in the deadline mappings when no
    action entry of the sub-env lies outside ``[-1, 1]`` (``over[k]`` false), not in the power
    mode (an idle charger's clipped power is ``|a| P``). There the outputs are zero-filled and
    only the ``active_n`` chargers run the step; otherwise every charger does. The sums run over
    all ``n_ch`` entries either way (numpy's order, the zeros included).
    """
    n_envs, n_ch = e.shape
    ageing = np.empty(n_ch)
    unmet = np.empty(n_ch)
    shift = np.empty(n_ch)
    every = np.arange(n_ch).astype(np.int32)
    for k in range(n_envs):
        d, s = slot[k], t[k]
        if mode != 0 and not over[k]:
            chargers, n_active = active_idx[d, s], active_n[d, s]
            p_out[k, :] = 0.0
            clipped_out[k, :] = 0.0
            delta_out[k, :] = 0.0
            e_next_out[k, :] = 0.0
            ev_energy_out[k, :] = 0.0
            ageing[:] = 0.0
            unmet[:] = 0.0
            shift[:] = 0.0
        else:
            chargers, n_active = every, n_ch
        # this step's rows of the day's tables (1-D views)
        conn_r, emin_r, emax_r = connected[d, s], e_min[d, s], e_max[d, s]
        etac_r, etad_r, target_r = eta_ch_t[d, s], eta_dis_t[d, s], e_target[d, s]
        cap_r, dep_r, depstep_r = capacity[d, s], departing[d, s], departure_step[d, s]
        arr_next_r, e_arr_next_r = arriving[d, s + 1], e_arrival[d, s + 1]
        e_r, a_r = e[k], a_ch[k]
        for i in range(n_active):
            c = chargers[i]
            a = a_r[action_col[c]]
            ek, target = e_r[c], target_r[c]
            # eqs. (1)-(3): signed action -> requested power
            p_req = requested_power_kw(a, charge_kw[c], discharge_kw[c])
            shift[c] = 0.0
            if conn_r[c] == 0.0:  # no EV: eq. (5) with A = 0 leaves exactly 0 kW
                p = 0.0
                clipped = abs(p_req) if mode == 0 else excess_action_kw(a, charge_kw[c], discharge_kw[c])
                delta = 0.0
            else:
                conn, eta_ch, eta_dis = conn_r[c], etac_r[c], etad_r[c]
                # eqs. (1), (2), (5): the feasible interval, and the projection onto it
                upper = charge_limit_kw(ek, emax_r[c], eta_ch, conn, charge_kw[c], dt_h)
                lower = discharge_limit_kw(ek, emin_r[c], eta_dis, conn, discharge_kw[c], dt_h)
                p = clip(p_req, lower, upper)
                clipped = abs(p_req - p)
                if mode != 0:  # the deadline mappings (physics.deadline_power_kw)
                    p_power_mode = p
                    a_dl = clip(a, -1.0, 1.0)
                    if mode == 2:
                        a_dl = 0.5 * (a_dl + 1.0)
                    slack = deadline_slack_kwh(ek, target, _maximum(depstep_r[c] - s, 1.0), charge_kw[c], eta_ch, dt_h)
                    p_must = must_power_kw(slack, eta_ch, lower, upper, dt_h)
                    p_v2g = v2g_power_kw(slack, eta_ch, eta_dis, lower, p_must, dt_h)
                    p_fast = fast_power_kw(ek, target, eta_ch, p_must, upper, dt_h)
                    p = deadline_mapped_kw(a_dl, p_v2g, p_must, p_fast)
                    shift[c] = abs(p - p_power_mode)
                    clipped = excess_action_kw(a, charge_kw[c], discharge_kw[c])
                # eq. (4)
                delta = energy_change_kwh(p, eta_ch, eta_dis, dt_h)
            e_new = ek + delta
            p_out[k, c] = p
            clipped_out[k, c] = clipped
            delta_out[k, c] = delta
            if arr_next_r[c]:
                e_next_out[k, c] = e_arr_next_r[c]
            else:
                e_next_out[k, c] = e_new * (1.0 - (1.0 if dep_r[c] else 0.0))
            ev_energy_out[k, c] = e_new * conn_r[c]
            ageing[c] = abs(delta) / cap_r[c]
            unmet[c] = shortfall_kwh(target, e_new, 1.0 if dep_r[c] else 0.0)
        row_out[k, 0] = kappa_half * pairwise_sum(ageing, 0, n_ch) / cycle_life  # eq. (6) x kappa
        row_out[k, 1] = pairwise_sum(unmet, 0, n_ch)  # eq. (12) / sigma
        row_out[k, 2] = pairwise_sum(clipped_out[k], 0, n_ch)
        row_out[k, 3] = pairwise_sum(shift, 0, n_ch)


@nb.njit(cache=True)
def station_step(ev_kw, pv_kw, actions, trade_col, greedy, over, buy, sell, trade_price, dt_h,
                 net_out, trade_out, import_out, export_out, station_cost_out, row_out):
    """Trading, grid exchange and costs of every sub-env's stations (``physics.match_trades_kw``,
    ``grid_exchange_kw``, ``energy_cost_aud`` (eq. 13), ``station_costs_aud``).

    Args:
        ev_kw, pv_kw: EV and PV power per station, kW, ``(K, n_st)``.
        actions, trade_col: the step's actions ``(K, n_actions)``; station ``s`` trades with column
            ``trade_col + s`` (clipped here where ``over[k]``), unless ``greedy``: then with the
            greedy rule's ``+1`` where ``buy >= sell``, else ``-1`` (``physics.greedy_trade_action``).
        over: ``(K,)`` bool, the sub-env's action had an entry outside ``[-1, 1]``.
        buy, sell, trade_price: this step's prices, AUD/kWh, ``(K,)``.
        net_out ... station_cost_out: ``(K, n_st)`` outputs (kW; the last AUD).
        row_out: ``(K, 3)`` output: energy cost (AUD, eq. 13), matched volume (kW) and the
            trading fractions removed by clipping.
    """
    n_envs, n_st = ev_kw.shape
    fraction = np.empty(n_st)
    offer = np.empty(n_st)
    bid = np.empty(n_st)
    work = np.empty(n_st)
    for k in range(n_envs):
        for s in range(n_st):
            net_out[k, s] = ev_kw[k, s] - pv_kw[k, s]
            if greedy:
                a_tr = greedy_trade(buy[k], sell[k])
            else:
                a_tr = actions[k, trade_col + s]
            fraction[s] = 0.5 * (a_tr + 1.0)
        trade_action_clipped = 0.0
        if over[k]:
            for s in range(n_st):
                clipped_fraction = clip(fraction[s], 0.0, 1.0)
                work[s] = abs(fraction[s] - clipped_fraction)
                fraction[s] = clipped_fraction
            trade_action_clipped = pairwise_sum(work, 0, n_st)
        for s in range(n_st):
            offer[s] = offer_kw(net_out[k, s], fraction[s])
            bid[s] = bid_kw(net_out[k, s], fraction[s])
        total_offer, total_bid = pairwise_sum(offer, 0, n_st), pairwise_sum(bid, 0, n_st)
        matched = min(total_offer, total_bid)  # Python's min, as physics.match_trades_kw
        for s in range(n_st):
            if matched > 0.0:
                trade = traded_kw(bid[s], offer[s], matched, total_bid, total_offer)
            else:
                trade = 0.0
            imp, exp = import_kw(net_out[k, s], trade), export_kw(net_out[k, s], trade)
            trade_out[k, s], import_out[k, s], export_out[k, s] = trade, imp, exp
            work[s] = imp * buy[k] - exp * sell[k]
            station_cost_out[k, s] = (work[s] + trade * trade_price[k]) * dt_h
        row_out[k, 0] = pairwise_sum(work, 0, n_st) * dt_h
        row_out[k, 1] = matched if matched > 0.0 else 0.0
        row_out[k, 2] = trade_action_clipped


@nb.njit(cache=True)
def check_actions(a, over_out):
    """``over_out[k]``: row ``k`` of the actions ``(K, n_actions)`` has an entry outside
    ``[-1, 1]``; returns whether every entry is finite."""
    finite = True
    for k in range(a.shape[0]):
        over = False
        for j in range(a.shape[1]):
            x = a[k, j]
            if not np.isfinite(x):
                finite = False
            elif abs(x) > 1.0:
                over = True
        over_out[k] = over
    return finite


@nb.njit(cache=True)
def gather_step(slot, t, buy, sell, trade, pv, departing, buy_out, sell_out, trade_out, pv_out, departing_out):
    """Each sub-env's row ``[slot[k], t[k]]`` of the price, PV and departure stacks (AUD/kWh,
    kW per station, bool per charger) into the ``(K, ...)`` outputs."""
    for k in range(slot.shape[0]):
        d, s = slot[k], t[k]
        buy_out[k], sell_out[k], trade_out[k] = buy[d, s], sell[d, s], trade[d, s]
        for j in range(pv_out.shape[1]):  # plain loops rather than numba's slice assignment (speed)
            pv_out[k, j] = pv[d, s, j]
        for j in range(departing_out.shape[1]):
            departing_out[k, j] = departing[d, s, j]


@nb.njit(cache=True)
def gather_base_load(slot, t, base_p, base_q, pq_out):
    """``pq_out[k] = [base_p[slot[k], t[k]], base_q[slot[k], t[k]]]`` (kW, kvar), ``(K, 2 n_bus)``:
    the step's base load of every sub-env, laid out for LinDistFlow's ``[p q] M^T``."""
    n_bus = base_p.shape[2]
    for k in range(slot.shape[0]):
        pq_out[k, :n_bus] = base_p[slot[k], t[k]]
        pq_out[k, n_bus:] = base_q[slot[k], t[k]]


@nb.njit(cache=True)
def voltage_cost(v, v_lower, v_upper, beta, vvn_out, row_out):
    """Eqs. (14)-(16) for every sub-env: ``vvn_out[k]`` (int64), ``row_out[k] = (VVA p.u., cost)``."""
    n_envs, n_bus = v.shape
    excess = np.empty(n_bus)
    for k in range(n_envs):
        above = below = 0
        for b in range(n_bus):
            above += v[k, b] > v_upper
            below += v[k, b] < v_lower
            excess[b] = violation_pu(v[k, b], v_lower, v_upper)
        vvn = above + below
        vva = pairwise_sum(excess, 0, n_bus)
        vvn_out[k] = vvn
        row_out[k, 0] = vva
        row_out[k, 1] = beta * vvn + (1.0 - beta) * vva


@nb.njit(cache=True)
def observations(rows, slot, t, e, v, static_obs, e_target, inv_capacity, steps_left, inv_full_step_kwh,
                 connected_n, connected_idx, er_start, v_start, v_mid, v_half_inv, extended, ext_start, inv_n_steps,
                 obs_out):
    """``EVChargingGridEnv._observation`` of sub-envs ``rows`` into ``obs_out[rows]`` (float32):
    the day's static entries at step ``t[k]`` with ``E^r / E^cap`` (every 3rd entry from
    ``er_start``), the scaled voltages (from ``v_start``) and, for the extended observation,
    laxity and headroom (every 3rd entry from ``ext_start`` / ``ext_start + 1``).

    Those charger entries are computed for the chargers with an EV only (``connected_n`` /
    ``connected_idx``, as :func:`active_chargers`). The static row holds ``+0.0`` in them for
    the others, which is what numpy computes for a charger without an EV: its energy is
    ``+-0.0`` kWh (see :func:`charger_step`), its target, ``1 / E^cap``, steps left and
    ``1 / (P^ch eta dt)`` entries are ``+0.0``, and every product and clip of those gives ``+0.0``."""
    n_bus, n_obs = v.shape[1], obs_out.shape[1]
    for i in range(rows.shape[0]):
        k = rows[i]
        d, s = slot[k], t[k]
        out, e_r, v_r = obs_out[k], e[k], v[k]
        target_r, inv_cap_r = e_target[d, s], inv_capacity[d, s]
        static_r = static_obs[d, s]
        for j in range(n_obs):  # a plain loop rather than numba's slice assignment (speed)
            out[j] = static_r[j]
        chargers, n_connected = connected_idx[d, s], connected_n[d, s]
        if extended:
            steps_left_r, inv_full_r = steps_left[d, s], inv_full_step_kwh[d, s]
            for j in range(n_connected):
                c = chargers[j]
                gap = target_r[c] - e_r[c]
                out[er_start + 3 * c] = _maximum(gap, 0.0) * inv_cap_r[c]
                out[ext_start + 3 * c] = laxity_fraction(steps_left_r[c], gap, inv_full_r[c], inv_n_steps)
                out[ext_start + 3 * c + 1] = _maximum(-gap, 0.0) * inv_cap_r[c]
        else:
            for j in range(n_connected):
                c = chargers[j]
                out[er_start + 3 * c] = _maximum(target_r[c] - e_r[c], 0.0) * inv_cap_r[c]
        for b in range(n_bus):
            out[v_start + b] = (v_r[b] - v_mid) * v_half_inv


def _flush_caches_compiled_against_other_physics() -> None:
    """Empty this module's on-disk numba caches when ``evsafe.envs.physics`` changed since they
    were written. numba invalidates a cache when the kernel's own file changes, not when a
    function it inlines from another module does, so an edited formula would otherwise keep its
    old compiled copy in the kernels while the single env's ufuncs (cached against physics.py
    itself) take the new one. A stamp file next to the caches holds the SHA-256 of physics.py's
    source that they were compiled against."""
    source = Path(physics.__file__).read_bytes()
    stamp = hashlib.sha256(source).hexdigest()
    kernels = [obj for obj in globals().values() if isinstance(obj, nb.core.registry.CPUDispatcher)
               and obj._cache is not None and obj._cache._enabled]
    if not kernels:
        return
    stamp_file = Path(kernels[0]._cache.cache_path) / "batched_kernels.physics-sha256"
    try:
        if stamp_file.exists() and stamp_file.read_text().strip() == stamp:
            return
        for kernel in kernels:
            kernel._cache.flush()
        stamp_file.write_text(stamp + "\n")
    except OSError:  # an unwritable cache directory: numba does not cache there either
        pass


_flush_caches_compiled_against_other_physics()
