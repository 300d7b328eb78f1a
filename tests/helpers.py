"""Helpers shared by the test modules (hand-built days)."""

from __future__ import annotations

from evsafe.data import EVSessions


def hand_sessions(rows, capacity_kwh: float = 60.0, e_min_kwh: float = 6.0, e_max_kwh: float = 54.0,
                  eta: float = 0.95) -> EVSessions:
    """EVs from rows ``(station, charger, arrival_step, departure_step, e_arrival_kwh, e_target_kwh)``,
    all with the same battery (kWh) and efficiency."""
    st, ch, a, d, e0, e1 = (list(c) for c in zip(*rows, strict=True))
    n = len(rows)
    return EVSessions(station=st, charger=ch, arrival_step=a, departure_step=d, e_arrival_kwh=e0, e_target_kwh=e1,
                      capacity_kwh=[capacity_kwh] * n, e_min_kwh=[e_min_kwh] * n, e_max_kwh=[e_max_kwh] * n,
                      eta_ch=[eta] * n, eta_dis=[eta] * n)
