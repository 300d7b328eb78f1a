"""Per-step physics and accounting of the charging stations, as small pure functions.

Each function is one equation (or one documented rule) of section II of the paper and works
on numpy arrays over chargers or stations; :class:`evsafe.envs.ev_charging_grid.EVChargingGridEnv`
calls them top to bottom in ``step``. Sign conventions: charger power ``p_kw`` is positive
when charging the EV (grid-to-vehicle) and negative when discharging (vehicle-to-grid); a
station's net power ``net_kw = sum of its charger powers - its PV`` is positive when it
consumes (deficit) and negative when it exports (surplus). Energies in kWh, powers in kW,
time in hours, money in AUD.
"""

from __future__ import annotations

import numpy as np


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
    return action * np.where(action >= 0.0, charge_kw, discharge_kw)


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
    upper = np.minimum(charge_kw, (e_max_kwh - e_kwh) / (eta_ch * dt_h))
    lower = np.minimum(discharge_kw, (e_kwh - e_min_kwh) * eta_dis / dt_h)
    upper = np.maximum(upper, 0.0) * connected
    lower = -np.maximum(lower, 0.0) * connected
    return lower, upper


def project_power_kw(
    requested_kw: np.ndarray, lower_kw: np.ndarray, upper_kw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest feasible charger power (Euclidean projection onto the box) and how much was removed.

    Returns:
        ``(p_kw, clipped_kw)``: feasible power per charger and ``|requested - feasible|``, kW.
    """
    p = np.minimum(np.maximum(requested_kw, lower_kw), upper_kw)
    return p, np.abs(requested_kw - p)


def battery_energy_change_kwh(
    p_kw: np.ndarray, eta_ch: np.ndarray, eta_dis: np.ndarray, dt_h: float
) -> np.ndarray:
    """``E_{i,t} - E_{i,t-1} = p^ch eta^ch dt - p^disch dt / eta^disch`` (eq. 4), kWh per charger."""
    return np.where(p_kw >= 0.0, p_kw * eta_ch, p_kw / eta_dis) * dt_h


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
    return float((np.maximum(e_target_kwh - e_kwh, 0.0) * departing).sum())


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
    offer = trade_fraction * np.maximum(-net_kw, 0.0)
    bid = trade_fraction * np.maximum(net_kw, 0.0)
    total_offer = float(offer.sum())
    total_bid = float(bid.sum())
    matched = min(total_offer, total_bid)
    if matched <= 0.0:
        return np.zeros_like(net_kw), 0.0
    return bid * (matched / total_bid) - offer * (matched / total_offer), matched


def greedy_trade_action(buy_aud_per_kwh, sell_aud_per_kwh):
    """The trading action of the greedy rule: ``+1`` (``f = 1``, offer / bid everything) where
    ``buy >= sell``, else ``-1`` (``f = 0``). Matching a surplus with a deficit saves
    ``buy - sell`` per kWh, so trading everything is optimal exactly when that is >= 0. Scalars
    give a float, arrays an array of the same shape."""
    action = np.where(np.asarray(buy_aud_per_kwh) >= sell_aud_per_kwh, 1.0, -1.0)
    return float(action) if action.ndim == 0 else action


def grid_exchange_kw(net_kw: np.ndarray, trade_kw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What each station buys from / sells to the grid after trading (station energy balance).

    Balance per station: ``EV power - PV = net_kw = trade_kw + import_kw - export_kw`` with
    ``import_kw, export_kw >= 0`` and never both.

    Returns:
        ``(import_kw, export_kw)`` per station, kW.
    """
    residual = net_kw - trade_kw
    return np.maximum(residual, 0.0), np.maximum(-residual, 0.0)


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
    return float((np.maximum(v_pu - v_upper, 0.0) + np.maximum(v_lower - v_pu, 0.0)).sum())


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
    p = np.where(action >= 0.0, p_must + action * (p_fast - p_must), p_must + action * (p_must - p_v2g))
    return p, p_must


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
    later_kwh = (steps_left - 1) * charge_kw * eta_ch * dt_h
    slack_kwh = later_kwh + e_kwh - e_target_kwh  # > 0: energy that may be given away (V2G)
    p_must = np.clip(-slack_kwh / (eta_ch * dt_h), 0.0, None)
    p_v2g = np.where(slack_kwh > 0, -slack_kwh * eta_dis / dt_h, p_must)
    p_fast = np.maximum(e_target_kwh - e_kwh, 0.0) / (eta_ch * dt_h)
    p_must = np.minimum(np.maximum(p_must, lower_kw), upper_kw)
    p_v2g = np.minimum(np.maximum(p_v2g, lower_kw), p_must)
    p_fast = np.minimum(np.maximum(p_fast, p_must), upper_kw)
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
