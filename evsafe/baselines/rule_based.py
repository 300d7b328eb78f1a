"""A transparent rule-based charging heuristic (no learning, no forecast).

Per charger with an EV, every step, in this order:

1. **Must charge.** The power the EV needs now so that charging at full power in every
   remaining step still meets its target: ``p_must = max(0, need - (L - 1) P^ch eta^ch dt) / (eta^ch dt)``
   with ``need = E^dem - E`` (kWh) and ``L`` the steps left before it leaves.
2. **Cheap or free energy.** Full power outside the price peak (off-peak and shoulder hours),
   and at least the EV's share of its station's PV (shared among the station's EVs that still
   need energy) at any time. Under a published tariff (TOU) the peak is every step at the
   day's maximum rate (unless the tariff is flat); under a spot tariff, every step whose
   forecast (``Scenario.buy_forecast_aud_per_kwh``) lies in the upper half of its range and is
   not its minimum.
3. **V2G at the peak.** At a peak step, an EV that can still
   meet its demand after discharging a full step (``need + P^disch dt / eta^disch <=
   (L - 1) P^ch eta^ch dt``) discharges, but only to cover its station's own import (the other
   EVs' charging not covered by PV: never exporting at the wholesale price) and only when the
   round trip pays: ``kappa^buy_t > min(kappa^buy known in advance before it leaves) / (eta^ch eta^disch)`` plus
   the degradation of the energy cycled (eq. 6, both directions).
4. **Voltage back-off.** When the station bus voltage of the previous step is below
   ``V_lower + margin_pu`` the charging power is cut to ``p_must`` (no optional charging);
   below ``V_lower`` an EV that can spare energy discharges instead.

Trading: every station offers its whole surplus / deficit (fraction 1) when retail >= wholesale,
else nothing (then trading only loses money).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evsafe.baselines.requirements import require_power_actions
from evsafe.envs.physics import greedy_trade_action


class RuleBasedPolicy:
    """The heuristic of the module docstring.

    Args:
        margin_pu: voltage head-room above ``V_lower`` below which optional charging stops, p.u.
    """

    def __init__(self, margin_pu: float = 0.01):
        if not np.isfinite(margin_pu) or margin_pu < 0:
            raise ValueError(f"rule_based: margin_pu must be >= 0, got {margin_pu!r}")
        self.margin_pu = margin_pu

    def begin_day(self, env: Any) -> None:
        require_power_actions(env, "rule_based")
        self._env = env
        layout = env.layout
        self._station, self._bus = layout.station, layout.bus
        self._charge_kw, self._discharge_kw = layout.charge_kw, layout.discharge_kw
        buy = env.scenario.buy_ahead_aud_per_kwh  # the tariff, or a spot tariff's forecast
        if env.scenario.buy_forecast_aud_per_kwh is None:  # a published tariff: its maximum rate
            self._peak = np.isclose(buy, buy.max()) & ~np.isclose(buy, buy.min())
        else:  # a forecast: its upper half
            self._peak = (buy >= 0.5 * (buy.max() + buy.min())) & ~np.isclose(buy, buy.min())
        # cheapest retail price known in advance from each step to the end of the day (V2G round trip)
        self._min_buy_after = np.minimum.accumulate(buy[::-1])[::-1]
        cfg = env.config
        self._kappa, self._cycles = cfg.kappa_batt, cfg.cycle_life

    def act(self, obs: np.ndarray) -> np.ndarray:
        env = self._env
        t, sch, dt = env.t, env.schedule, env.scenario.dt_h
        conn = sch.connected[t] > 0
        e = env.energy_kwh
        need = np.maximum(sch.e_target_kwh[t] - e, 0.0) * conn
        steps_left = np.maximum(sch.departure_step[t] - t, 1)
        p_max, d_max = self._charge_kw, self._discharge_kw
        eta_ch, eta_dis = sch.eta_ch[t], sch.eta_dis[t]
        later_kwh = (steps_left - 1) * p_max * eta_ch * dt  # what full-power charging can add after this step

        p_must = np.minimum(np.maximum(need - later_kwh, 0.0) / (eta_ch * dt), p_max)  # rule 1
        # rule 2: PV share of each EV that needs energy, and off-peak full power
        wants = conn & (need > 0)
        n_wanting = np.bincount(self._station[wants], minlength=len(env.stations))
        pv = env.scenario.pv_kw[t]
        pv_share = np.where(wants, pv[self._station] / np.maximum(n_wanting[self._station], 1), 0.0)
        p = np.maximum(p_must, np.minimum(pv_share, p_max))
        if not self._peak[t]:
            p = np.where(wants, p_max, p)
        # rule 3: V2G at the price peak while the demand can still be met, covering only the
        # station's own import, when the round trip beats recharging later plus degradation
        spare = conn & (need + d_max * dt / eta_dis <= later_kwh)
        if self._peak[t] and spare.any():
            buy = env.scenario.buy_aud_per_kwh
            later = self._min_buy_after[min(t + 1, len(buy) - 1)]
            degr_per_kwh = 0.5 * self._kappa / (sch.capacity_kwh[t] * self._cycles)  # eq. (6) per kWh cycled
            gain = buy[t] - later / (eta_ch * eta_dis) - 2.0 * degr_per_kwh * eta_ch
            v2g = spare & (gain > 0)
            n_st = len(env.stations)
            deficit = np.maximum(np.bincount(self._station, weights=np.maximum(p, 0.0) * ~v2g, minlength=n_st) - pv, 0.0)
            n_v2g = np.bincount(self._station[v2g], minlength=n_st)
            share = deficit[self._station] / np.maximum(n_v2g[self._station], 1)
            p = np.where(v2g, -np.minimum(share, d_max), p)
        # rule 4: voltage back-off at the station bus (previous step's power flow)
        v_bus = env.voltages_pu[self._bus]
        low = v_bus < env.config.v_lower + self.margin_pu
        p = np.where(low & (p > p_must), p_must, p)
        p = np.where((v_bus < env.config.v_lower) & spare, -d_max, p)

        a_ch = np.where(p >= 0, p / np.where(p_max > 0, p_max, 1.0), p / np.where(d_max > 0, d_max, 1.0)) * conn
        trade = greedy_trade_action(env.scenario.buy_aud_per_kwh[t], env.scenario.sell_aud_per_kwh[t])
        return np.concatenate([np.clip(a_ch, -1.0, 1.0), np.full(len(env.stations), trade)])


def rule_based(margin_pu: float = 0.01) -> RuleBasedPolicy:
    """The rule-based reference policy (see :class:`RuleBasedPolicy`)."""
    return RuleBasedPolicy(margin_pu=margin_pu)
