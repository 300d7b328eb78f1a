"""Per-step physics and accounting of the charging stations, as small pure functions.

Each function is one equation (or one documented rule) of section II of the paper and works
on numpy arrays over chargers or stations; :class:`evsafe.envs.ev_charging_grid.EVChargingGridEnv`
calls them top to bottom in ``step``. Sign conventions: charger power ``p_kw`` is positive
when charging the EV (grid-to-vehicle) and negative when discharging (vehicle-to-grid); a
station's net power ``net_kw = sum of its charger powers - its PV`` is positive when it
consumes (deficit) and negative when it exports (surplus). Energies in kWh, powers in kW,
time in hours, money in AUD.

**One physics for both envs.** The per-element formulas (the requested power, the feasible
interval, the deadline anchors and mapping, eq. 4's energy change, a bus's violation amount,
the trading split, the grid exchange, the laxity observation) are written once, below, as
scalar functions compiled by numba (``@formula``). The numba kernels of the batched env
(``evsafe.envs.batched_kernels``) call them inline; the array functions of this module apply
them element-wise through float64 numpy ufuncs compiled from the same source
(:class:`elementwise`, built on first use), so the single env and the kernels perform the same floating-point
operations by construction. :func:`maximum` / :func:`minimum` are ``np.maximum`` /
``np.minimum`` exactly (NaN from either side, ``b`` on a tie: the sign of a zero is numpy's).
Numba compiles without ``fastmath``: nothing is re-associated or fused.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np


def formula(fn: Callable) -> Callable:
    """A scalar formula: compiled by numba for the kernels (inlined there, cached on disk)."""
    return nb.njit(cache=True, inline="always")(fn)


class elementwise:  # noqa: N801 - used like a function that makes a ufunc
    """The float64 numpy ufunc of a :func:`formula` with ``n_args`` arguments (broadcasting, any
    shapes; other dtypes are cast to float64), built on its first call: loading a ufunc from
    numba's cache takes about 60 ms, so the module's ufuncs are not built at import (a process
    that never steps a single env, e.g. one that trains on the batched env, never builds them).
    Compiled from a copy of the formula's Python function under the name ``<name>_ufunc``, so its
    on-disk cache never collides with the kernels' compilation of the formula itself."""

    __slots__ = ("_n_args", "_scalar", "_ufunc")

    def __init__(self, scalar: Callable, n_args: int) -> None:
        self._scalar, self._n_args = scalar, n_args
        self._ufunc: np.ufunc | None = None

    def __call__(self, *args: Any) -> Any:
        ufunc = self._ufunc
        if ufunc is None:
            fn = self._scalar.py_func
            copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_ufunc", fn.__defaults__,
                                      fn.__closure__)
            copy.__qualname__ = fn.__qualname__ + "_ufunc"
            ufunc = self._ufunc = nb.vectorize([nb.float64(*([nb.float64] * self._n_args))], cache=True)(copy).ufunc
        return ufunc(*args)


@formula
def maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)`` exactly: NaN from either side, and ``b`` on a tie (so the sign of a
    zero is numpy's: ``np.maximum(-0.0, 0.0)`` is ``+0.0``; Python's ``max`` would give ``-0.0``)."""
    return a if (a > b or a != a) else b


@formula
def minimum(a: float, b: float) -> float:
    """``np.minimum(a, b)`` exactly (see :func:`maximum`)."""
    return a if (a < b or a != a) else b


@formula
def requested_power_kw(a: float, charge_kw: float, discharge_kw: float) -> float:
    """Eqs. (1)-(3): ``a P^ch`` for ``a >= 0``, ``a P^disch`` below, kW."""
    return a * (charge_kw if a >= 0.0 else discharge_kw)


@formula
def excess_action_kw(a: float, charge_kw: float, discharge_kw: float) -> float:
    """The power an action outside ``[-1, 1]`` asks beyond the box, ``max(|a| - 1, 0)`` times
    ``P^ch`` (``a >= 0``) or ``P^disch``, kW: what the deadline mappings report as clipped."""
    return maximum(abs(a) - 1.0, 0.0) * (charge_kw if a >= 0 else discharge_kw)


@formula
def charge_limit_kw(e_kwh: float, e_max_kwh: float, eta_ch: float, connected: float, charge_kw: float,
                    dt_h: float) -> float:
    """Upper end of the feasible interval: ``max(min(P^ch, (E^max - E) / (eta^ch dt)), 0) A``, kW."""
    return maximum(minimum(charge_kw, (e_max_kwh - e_kwh) / (eta_ch * dt_h)), 0.0) * connected


@formula
def discharge_limit_kw(e_kwh: float, e_min_kwh: float, eta_dis: float, connected: float, discharge_kw: float,
                       dt_h: float) -> float:
    """Lower end of the feasible interval: ``-max(min(P^disch, (E - E^min) eta^disch / dt), 0) A``, kW."""
    return -maximum(minimum(discharge_kw, (e_kwh - e_min_kwh) * eta_dis / dt_h), 0.0) * connected


@formula
def clip(x: float, lower: float, upper: float) -> float:
    """``min(max(x, lower), upper)`` with numpy's rules (the projection onto an interval)."""
    return minimum(maximum(x, lower), upper)


@formula
def deadline_slack_kwh(e_kwh: float, e_target_kwh: float, steps_left: float, charge_kw: float, eta_ch: float,
                       dt_h: float) -> float:
    """Energy that may be given away and still leave the target reachable by charging at full
    power in the ``L - 1`` later steps: ``(L - 1) P^ch eta^ch dt + E - E^dem``, kWh."""
    return (steps_left - 1.0) * charge_kw * eta_ch * dt_h + e_kwh - e_target_kwh


@formula
def least_charge_kw(slack_kwh: float, eta_ch: float, dt_h: float) -> float:
    """The least charging that keeps the target reachable, ``max(-slack / (eta^ch dt), 0)``, kW
    (before the feasible interval)."""
    return maximum(-slack_kwh / (eta_ch * dt_h), 0.0)


@formula
def must_power_kw(slack_kwh: float, eta_ch: float, lower_kw: float, upper_kw: float, dt_h: float) -> float:
    """``p_must``: :func:`least_charge_kw` inside the feasible interval, kW."""
    return clip(least_charge_kw(slack_kwh, eta_ch, dt_h), lower_kw, upper_kw)


@formula
def v2g_power_kw(slack_kwh: float, eta_ch: float, eta_dis: float, lower_kw: float, must_kw: float,
                 dt_h: float) -> float:
    """``p_v2g``: the most V2G that keeps the target reachable, ``-slack eta^disch / dt`` (without
    slack: :func:`least_charge_kw`), within ``[lower_kw, p_must]``, kW."""
    return clip(-slack_kwh * eta_dis / dt_h if slack_kwh > 0 else least_charge_kw(slack_kwh, eta_ch, dt_h),
                lower_kw, must_kw)


@formula
def fast_power_kw(e_kwh: float, e_target_kwh: float, eta_ch: float, must_kw: float, upper_kw: float,
                  dt_h: float) -> float:
    """``p_fast``: the power that reaches the target soonest, ``(E^dem - E)^+ / (eta^ch dt)``,
    within ``[p_must, upper_kw]``, kW."""
    return clip(maximum(e_target_kwh - e_kwh, 0.0) / (eta_ch * dt_h), must_kw, upper_kw)


@formula
def deadline_mapped_kw(a: float, v2g_kw: float, must_kw: float, fast_kw: float) -> float:
    """The ``deadline`` mapping given its anchors: linear from ``p_v2g`` (``a = -1``) through
    ``p_must`` (``0``) to ``p_fast`` (``+1``), kW (``a`` already in ``[-1, 1]``)."""
    return must_kw + a * (fast_kw - must_kw) if a >= 0.0 else must_kw + a * (must_kw - v2g_kw)


@formula
def energy_change_kwh(p_kw: float, eta_ch: float, eta_dis: float, dt_h: float) -> float:
    """Eq. (4): ``p eta^ch dt`` when charging, ``p dt / eta^disch`` when discharging, kWh."""
    return (p_kw * eta_ch if p_kw >= 0.0 else p_kw / eta_dis) * dt_h


@formula
def shortfall_kwh(e_target_kwh: float, e_kwh: float, departing: float) -> float:
    """One charger's term of eq. (12) / sigma: ``(E^dem - E)^+`` if its EV leaves now, else 0, kWh."""
    return maximum(e_target_kwh - e_kwh, 0.0) * departing


@formula
def violation_pu(v_pu: float, v_lower: float, v_upper: float) -> float:
    """One bus's term of eq. (15): ``max(0, v - V_upper) + max(0, V_lower - v)``, p.u."""
    return maximum(v_pu - v_upper, 0.0) + maximum(v_lower - v_pu, 0.0)


@formula
def greedy_trade(buy_aud_per_kwh: float, sell_aud_per_kwh: float) -> float:
    """The greedy trading rule's action: ``+1`` where ``buy >= sell``, else ``-1``."""
    return 1.0 if buy_aud_per_kwh >= sell_aud_per_kwh else -1.0


@formula
def offer_kw(net_kw: float, fraction: float) -> float:
    """A station's offer: ``f`` times its surplus ``max(-net, 0)``, kW."""
    return fraction * maximum(-net_kw, 0.0)


@formula
def bid_kw(net_kw: float, fraction: float) -> float:
    """A station's bid: ``f`` times its deficit ``max(net, 0)``, kW."""
    return fraction * maximum(net_kw, 0.0)


@formula
def traded_kw(bid: float, offer: float, matched_kw: float, total_bid_kw: float, total_offer_kw: float) -> float:
    """A station's matched trade, ``bid M / total bid - offer M / total offered`` (``M > 0``), kW."""
    return bid * (matched_kw / total_bid_kw) - offer * (matched_kw / total_offer_kw)


@formula
def import_kw(net_kw: float, trade_kw: float) -> float:
    """Grid import after trading, ``max(net - trade, 0)``, kW."""
    return maximum(net_kw - trade_kw, 0.0)


@formula
def export_kw(net_kw: float, trade_kw: float) -> float:
    """Grid export after trading, ``max(-(net - trade), 0)``, kW."""
    return maximum(-(net_kw - trade_kw), 0.0)


@formula
def laxity_fraction(steps_left: float, gap_kwh: float, inv_full_step_kwh: float, inv_n_steps: float) -> float:
    """The extended observation's laxity: steps left minus the steps of full-power charging
    still needed, ``(L - (E^dem - E)^+ / (P^ch eta^ch dt)) / n_steps``, clipped to ``[-1, 1]``."""
    return clip((steps_left - maximum(gap_kwh, 0.0) * inv_full_step_kwh) * inv_n_steps, -1.0, 1.0)


_requested_power_kw = elementwise(requested_power_kw, 3)
_excess_action_kw = elementwise(excess_action_kw, 3)
_charge_limit_kw = elementwise(charge_limit_kw, 6)
_discharge_limit_kw = elementwise(discharge_limit_kw, 6)
_clip = elementwise(clip, 3)
_deadline_slack_kwh = elementwise(deadline_slack_kwh, 6)
_must_power_kw = elementwise(must_power_kw, 5)
_v2g_power_kw = elementwise(v2g_power_kw, 6)
_fast_power_kw = elementwise(fast_power_kw, 6)
_deadline_mapped_kw = elementwise(deadline_mapped_kw, 4)
_energy_change_kwh = elementwise(energy_change_kwh, 4)
_shortfall_kwh = elementwise(shortfall_kwh, 3)
_violation_pu = elementwise(violation_pu, 3)
_greedy_trade = elementwise(greedy_trade, 2)
_offer_kw = elementwise(offer_kw, 2)
_bid_kw = elementwise(bid_kw, 2)
_traded_kw = elementwise(traded_kw, 5)
_import_kw = elementwise(import_kw, 2)
_export_kw = elementwise(export_kw, 2)
_laxity_fraction = elementwise(laxity_fraction, 4)


def action_to_power_kw(action: np.ndarray, charge_kw: np.ndarray, discharge_kw: np.ndarray) -> np.ndarray:
    """Requested charger power from the charger actions (eqs. 1-3: exclusivity by construction).

    A single signed action per charger means an EV can never charge and discharge at once
    (the binary ``z_{i,t}`` of eqs. 1-3 is the sign of the action):
    ``a >= 0 -> p = a * P^ch`` (charging), ``a < 0 -> p = a * P^disch`` (discharging).

    Args:
        action: charger actions, nominally in ``[-1, 1]``, shape ``(n_ch,)``.
        charge_kw: ``P^ch`` per charger, kW, shape ``(n_ch,)``.
        discharge_kw: ``P^disch`` per charger, kW, shape ``(n_ch,)``.

    Returns:
        requested power per charger, kW (+ charge / - discharge), shape ``(n_ch,)``.
    """
    return _requested_power_kw(action, charge_kw, discharge_kw)


def excess_action_power_kw(action: np.ndarray, charge_kw: np.ndarray, discharge_kw: np.ndarray) -> np.ndarray:
    """:func:`excess_action_kw` per charger, kW, ``(n_ch,)``: what actions outside ``[-1, 1]`` ask
    beyond the box (the deadline mappings report it as clipped power)."""
    return _excess_action_kw(action, charge_kw, discharge_kw)


def power_to_action(p_kw: np.ndarray, charge_kw: np.ndarray, discharge_kw: np.ndarray) -> np.ndarray:
    """The charger actions that :func:`action_to_power_kw` maps to ``p_kw``: ``p / P^ch`` when
    charging, ``p / P^disch`` when discharging (a charger with a zero rating gets ``p``), any shape
    that broadcasts against the ratings (kW / kW)."""
    return np.where(p_kw >= 0, p_kw / np.where(charge_kw > 0, charge_kw, 1.0),
                    p_kw / np.where(discharge_kw > 0, discharge_kw, 1.0))


def feasible_power_bounds_kw(
    e_kwh: np.ndarray,
    e_min_kwh: np.ndarray,
    e_max_kwh: np.ndarray,
    eta_ch: np.ndarray,
    eta_dis: np.ndarray,
    connected: np.ndarray,
    charge_kw: np.ndarray,
    discharge_kw: np.ndarray,
    dt_h: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The interval of charger powers that keeps eqs. (1)-(5) satisfied for one step.

    Upper bound: ``min(P^ch, (E^max - E) / (eta^ch dt))`` (eq. 1 and eq. 5 through eq. 4);
    lower bound: ``-min(P^disch, (E - E^min) eta^disch / dt)`` (eq. 2 and eq. 5). A charger with
    no EV (``A_{i,t} = 0``) can only draw 0 kW (eq. 5 with ``A = 0``).

    Returns:
        ``(lower_kw, upper_kw)``, each shape ``(n_ch,)``, with ``lower_kw <= 0 <= upper_kw``.
    """
    return (_discharge_limit_kw(e_kwh, e_min_kwh, eta_dis, connected, discharge_kw, dt_h),
            _charge_limit_kw(e_kwh, e_max_kwh, eta_ch, connected, charge_kw, dt_h))


def project_power_kw(
    requested_kw: np.ndarray, lower_kw: np.ndarray, upper_kw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest feasible charger power (Euclidean projection onto the box) and how much was removed.

    Returns:
        ``(p_kw, clipped_kw)``: feasible power per charger and ``|requested - feasible|``, kW.
    """
    p = _clip(requested_kw, lower_kw, upper_kw)
    return p, np.abs(requested_kw - p)


def battery_energy_change_kwh(
    p_kw: np.ndarray, eta_ch: np.ndarray, eta_dis: np.ndarray, dt_h: float
) -> np.ndarray:
    """``E_{i,t} - E_{i,t-1} = p^ch eta^ch dt - p^disch dt / eta^disch`` (eq. 4), kWh per charger."""
    return _energy_change_kwh(p_kw, eta_ch, eta_dis, dt_h)


def degradation_cost_aud(
    delta_e_kwh: np.ndarray, capacity_kwh: np.ndarray, kappa_batt_aud: float, cycle_life: float
) -> float:
    """Battery cycle-ageing cost of one step (eq. 6 times ``kappa^batt``, summed over chargers).

    ``AGE_{i,t} = 0.5 |p^ch eta^ch dt - p^disch dt / eta^disch| / (E^cap L^cyc)`` and the cost is
    ``sum_i AGE_{i,t} kappa^batt`` (eq. 13, first term). ``delta_e_kwh`` is eq. 4's energy change.
    """
    return float(kappa_batt_aud * 0.5 * (np.abs(delta_e_kwh) / capacity_kwh).sum() / cycle_life)


def unmet_demand_kwh(e_target_kwh: np.ndarray, e_kwh: np.ndarray, departing: np.ndarray) -> float:
    """Shortfall ``sum_i (E^dem_i - E_{i,dep_i})^+`` of the EVs that leave now (eq. 12 / sigma), kWh."""
    return float(_shortfall_kwh(e_target_kwh, e_kwh, departing).sum())


def match_trades_kw(net_kw: np.ndarray, trade_fraction: np.ndarray) -> tuple[np.ndarray, float]:
    """Inter-station energy trading: the matching rule.

    Every station offers the fraction ``f_s in [0, 1]`` of its surplus (``net_kw < 0``) for
    sale, or bids for ``f_s`` of its deficit (``net_kw > 0``). The matched volume is
    ``M = min(total offered, total bid)``; the short side is filled completely and the long side
    pro rata to its offers/bids (every seller sells ``offer_s M / total offered``, every buyer
    buys ``bid_s M / total bid``). Trades settle at the midpoint price (see
    :func:`station_costs_aud`); they are financial transfers between stations and do not change
    any bus injection (each station's net power stays on its own bus).

    Args:
        net_kw: net power per station, kW (+ deficit / - surplus), shape ``(n_st,)``.
        trade_fraction: ``f_s`` per station, in ``[0, 1]``, shape ``(n_st,)``.

    Returns:
        ``(trade_kw, matched_kw)``: power bought from other stations per station
        (+ bought / - sold, sums to 0), and the matched volume ``M`` in kW.
    """
    offer = _offer_kw(net_kw, trade_fraction)
    bid = _bid_kw(net_kw, trade_fraction)
    total_offer = float(offer.sum())
    total_bid = float(bid.sum())
    matched = min(total_offer, total_bid)
    if matched <= 0.0:
        return np.zeros_like(net_kw), 0.0
    return _traded_kw(bid, offer, matched, total_bid, total_offer), matched


def greedy_trade_action(buy_aud_per_kwh, sell_aud_per_kwh):
    """The trading action of the greedy rule: ``+1`` (``f = 1``, offer / bid everything) where
    ``buy >= sell``, else ``-1`` (``f = 0``). Matching a surplus with a deficit saves
    ``buy - sell`` per kWh, so trading everything is optimal exactly when that is >= 0. Scalars
    give a float, arrays an array of the same shape."""
    action = _greedy_trade(buy_aud_per_kwh, sell_aud_per_kwh)
    return float(action) if np.ndim(action) == 0 else action


def grid_exchange_kw(net_kw: np.ndarray, trade_kw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What each station buys from / sells to the grid after trading (station energy balance).

    Balance per station: ``EV power - PV = net_kw = trade_kw + import_kw - export_kw`` with
    ``import_kw, export_kw >= 0`` and never both.

    Returns:
        ``(import_kw, export_kw)`` per station, kW.
    """
    return _import_kw(net_kw, trade_kw), _export_kw(net_kw, trade_kw)


def energy_cost_aud(
    import_kw: np.ndarray, export_kw: np.ndarray, buy_aud_per_kwh: float, sell_aud_per_kwh: float, dt_h: float
) -> float:
    """Energy term of eq. (13) for one step:
    ``sum_n (p^G2V_n kappa^buy - (p^V2G_n + p^PVG_n) kappa^sell) dt`` with ``p^G2V`` the grid
    import and ``p^V2G + p^PVG`` the grid export of each station. Inter-station trade payments
    cancel in this system cost (paper, after eq. 13)."""
    return float((import_kw * buy_aud_per_kwh - export_kw * sell_aud_per_kwh).sum() * dt_h)


def station_costs_aud(
    import_kw: np.ndarray,
    export_kw: np.ndarray,
    trade_kw: np.ndarray,
    buy_aud_per_kwh: float,
    sell_aud_per_kwh: float,
    trade_aud_per_kwh: float,
    dt_h: float,
) -> np.ndarray:
    """Each station's own energy bill for one step, AUD, shape ``(n_st,)``: grid import at the
    buy price, minus grid export at the sell price, plus trades at the trading price. Sums to
    :func:`energy_cost_aud` because ``sum(trade_kw) == 0``."""
    return (import_kw * buy_aud_per_kwh - export_kw * sell_aud_per_kwh + trade_kw * trade_aud_per_kwh) * dt_h


def voltage_violation_number(v_pu: np.ndarray, v_lower: float, v_upper: float) -> int:
    """VVN, eq. (14): number of buses with ``v > V_upper`` plus number with ``v < V_lower``
    (the paper's ``1(|v| > V_lower)`` is a typo for ``1(|v| < V_lower)``)."""
    return int(np.count_nonzero(v_pu > v_upper) + np.count_nonzero(v_pu < v_lower))


def voltage_violation_amount(v_pu: np.ndarray, v_lower: float, v_upper: float) -> float:
    """VVA, eq. (15): ``sum_n max(0, v_n - V_upper) + max(0, V_lower - v_n)``, p.u."""
    return float(_violation_pu(v_pu, v_lower, v_upper).sum())


def safety_cost(vvn: float, vva: float, beta: float) -> float:
    """Auxiliary CMDP cost, eq. (16): ``c_t = beta c_{t,n} + (1 - beta) c_{t,a}``."""
    return beta * vvn + (1.0 - beta) * vva


def deadline_power_kw(
    action: np.ndarray,
    e_kwh: np.ndarray,
    e_target_kwh: np.ndarray,
    steps_left: np.ndarray,
    lower_kw: np.ndarray,
    upper_kw: np.ndarray,
    charge_kw: np.ndarray,
    eta_ch: np.ndarray,
    eta_dis: np.ndarray,
    dt_h: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``deadline`` action mapping: charger power that always leaves the target reachable.

    With ``need = (E^dem - E)^+`` and ``later = (L - 1) P^ch eta^ch dt`` the energy that full
    power can still add after this step (``L`` steps left before the EV leaves), three anchor
    powers are defined per charger, all inside the feasible interval ``[lower_kw, upper_kw]``
    of eqs. (1), (2), (5):

    * ``a = -1``: the most V2G that keeps the target reachable by charging at full power
      afterwards, ``-(later + E - E^dem) eta^disch / dt`` (or, when ``need > later``, the least
      charging that still reaches it: ``(need - later) / (eta^ch dt)``);
    * ``a = 0``: that least charging power without any V2G, ``max(0, need - later) / (eta^ch dt)``
      (``p_must``);
    * ``a = +1``: the power that reaches the target as fast as possible, ``need / (eta^ch dt)``
      capped at full power (never charging above the target).

    The power is linear in ``a`` between the anchors (``[-1, 0]`` and ``[0, 1]``). Charging at
    ``p_must`` in every remaining step reaches the target whenever charging at full power from
    now on would, so under this mapping no action sequence leaves demand unmet that the
    physics could have met. Charging above the target (to store PV for a later V2G discharge)
    is not reachable in this mode; :func:`deadline_store_power_kw` (``action_mode="deadline_store"``)
    and ``action_mode="power"`` allow it.

    Args:
        action: charger actions in ``[-1, 1]``, shape ``(n_ch,)`` (clipped by the caller).
        e_kwh, e_target_kwh: energy now and target, kWh, shape ``(n_ch,)`` (0 where empty).
        steps_left: ``L = d - t >= 1``, steps until departure, shape ``(n_ch,)``.
        lower_kw, upper_kw: feasible interval of :func:`feasible_power_bounds_kw`, kW.
        charge_kw: ``P^ch`` per charger, kW.
        eta_ch, eta_dis: efficiencies of the connected EV.
        dt_h: step length, hours.

    Returns:
        ``(p_kw, p_must_kw)``: applied power per charger (within ``[lower_kw, upper_kw]``) and the
        least charging power ``p_must`` (the ``a = 0`` anchor), kW.
    """
    p_v2g, p_must, p_fast = deadline_anchors_kw(e_kwh, e_target_kwh, steps_left, lower_kw, upper_kw, charge_kw,
                                                eta_ch, eta_dis, dt_h)
    return _deadline_mapped_kw(action, p_v2g, p_must, p_fast), p_must


def deadline_anchors_kw(
    e_kwh: np.ndarray,
    e_target_kwh: np.ndarray,
    steps_left: np.ndarray,
    lower_kw: np.ndarray,
    upper_kw: np.ndarray,
    charge_kw: np.ndarray,
    eta_ch: np.ndarray,
    eta_dis: np.ndarray,
    dt_h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three anchor powers of :func:`deadline_power_kw`, kW, each ``(n_ch,)``: ``(p_v2g,
    p_must, p_fast)`` (its ``a = -1``, ``0`` and ``+1``), ``lower_kw <= p_v2g <= p_must <= p_fast
    <= upper_kw``. Arguments as :func:`deadline_power_kw`."""
    slack_kwh = _deadline_slack_kwh(e_kwh, e_target_kwh, steps_left, charge_kw, eta_ch, dt_h)
    p_must = _must_power_kw(slack_kwh, eta_ch, lower_kw, upper_kw, dt_h)
    p_v2g = _v2g_power_kw(slack_kwh, eta_ch, eta_dis, lower_kw, p_must, dt_h)
    p_fast = _fast_power_kw(e_kwh, e_target_kwh, eta_ch, p_must, upper_kw, dt_h)
    return p_v2g, p_must, p_fast


def deadline_store_power_kw(
    action: np.ndarray,
    e_kwh: np.ndarray,
    e_target_kwh: np.ndarray,
    steps_left: np.ndarray,
    lower_kw: np.ndarray,
    upper_kw: np.ndarray,
    charge_kw: np.ndarray,
    eta_ch: np.ndarray,
    eta_dis: np.ndarray,
    dt_h: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``deadline_store`` action mapping: :func:`deadline_power_kw`'s anchors, plus storage
    above the target.

    Four anchors per charger, the power linear in ``a`` between them:

    * ``a = -1``: the most V2G that keeps the target reachable (``deadline``'s ``-1``);
    * ``a = -0.5``: ``p_must``, the least charging that still reaches it (``deadline``'s ``0``);
    * ``a = 0``: the fastest charging to the target (``deadline``'s ``+1``), so an untrained
      policy (mean action 0) plays the best constant of ``deadline_g2v`` on the presets;
    * ``a = +1``: full power up to ``E^max`` (``upper_kw``): energy above the target, stored
      while it is cheap, which ``a < 0`` at a later step can give back by V2G (an EV above its
      target has that much more slack, so ``-1`` may discharge it).

    Like :func:`deadline_power_kw`, no action sequence leaves reachable demand unmet. Energy an
    EV still holds above its target when it leaves is bought and not paid back: storing is
    worth it only when the energy is given back later, to the grid or to other EVs of the fleet.

    Args and returns: as :func:`deadline_power_kw` (``action`` in ``[-1, 1]``, clipped by the caller).
    """
    v2g, p_must, fast = deadline_anchors_kw(e_kwh, e_target_kwh, steps_left, lower_kw, upper_kw, charge_kw,
                                            eta_ch, eta_dis, dt_h)
    # deadline's a = +1 and a = -1 powers as deadline_power_kw computes them (the same floats)
    p_fast, p_v2g = p_must + (fast - p_must), p_must - (p_must - v2g)
    return store_power_kw(action, p_v2g, p_must, p_fast, upper_kw), p_must


def store_power_kw(action: np.ndarray, p_v2g: np.ndarray, p_must: np.ndarray, p_fast: np.ndarray,
                   p_full: np.ndarray) -> np.ndarray:
    """The power at ``action`` among four anchors, kW: ``-1`` at ``p_v2g`` (most V2G that keeps the
    target reachable), ``-0.5`` at ``p_must``, ``0`` at ``p_fast`` (fastest to the target), ``+1`` at
    ``p_full`` (full power up to ``E^max``), linear between them (``action`` clipped to [-1, 1]):
    the ``deadline_store`` mapping of :func:`deadline_store_power_kw` given its anchors."""
    a = np.clip(action, -1.0, 1.0)
    return np.where(a >= 0.0, p_fast + a * (p_full - p_fast),
                    np.where(a >= -0.5, p_fast + (-2.0 * a) * (p_must - p_fast),
                             p_must + (-2.0 * a - 1.0) * (p_v2g - p_must)))


def store_coordinate(p_kw: np.ndarray, p_v2g: np.ndarray, p_must: np.ndarray, p_fast: np.ndarray,
                     p_full: np.ndarray) -> np.ndarray:
    """Where each power lies among its charger's anchors, in ``[-1, 1]``: :func:`store_power_kw`
    inverted (a power outside ``[p_v2g, p_full]`` maps to the nearer end, an empty piece to its
    anchor)."""
    p = np.minimum(np.maximum(p_kw, p_v2g), p_full)
    up = np.divide(p - p_fast, p_full - p_fast, out=np.zeros_like(p), where=p_full > p_fast)
    mid = -0.5 * np.divide(p_fast - p, p_fast - p_must, out=np.zeros_like(p), where=p_fast > p_must)
    low = -0.5 - 0.5 * np.divide(p_must - p, p_must - p_v2g, out=np.zeros_like(p), where=p_must > p_v2g)
    return np.where(p >= p_fast, up, np.where(p >= p_must, mid, low))


def laxity(steps_left: np.ndarray, gap_kwh: np.ndarray, inv_full_step_kwh: np.ndarray,
           inv_n_steps: float) -> np.ndarray:
    """The extended observation's laxity per charger (:func:`laxity_fraction` element-wise):
    ``steps_left`` (``(n_ch,)``), ``gap_kwh = E^dem - E`` (kWh), ``inv_full_step_kwh = A / (P^ch
    eta^ch dt)`` (1/kWh, 0 without an EV) and ``1 / n_steps``; values in ``[-1, 1]``."""
    return _laxity_fraction(steps_left, gap_kwh, inv_full_step_kwh, inv_n_steps)
