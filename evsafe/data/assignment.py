"""Putting one day's EV sessions on the stations' chargers.

Times are discretised to the scenario grid by rounding to the nearest step edge:
``arrival_step = round(arrival_h / dt_h)`` (at most ``n_steps - 1``) and
``departure_step = round((arrival_h + stay_h) / dt_h)``, at least ``arrival_step + 1`` and
at most ``n_steps`` (a stay running past midnight ends at the end of the day). EVs are
served first come, first served: an EV takes the lowest-numbered charger of its station
that is free at its arrival step (free from the departure step of the previous EV); if
all are busy it is recorded in ``turned_away`` (``charger = -1``).

Energy: the demand is capped by what the charger can put into the battery during the
(discretised) stay, ``charge_kw * eta_ch * stay_steps * dt_h``, and by the battery window
``E^max - E^min``; the uncapped demand is kept in ``e_requested_kwh``. The arrival energy is
drawn uniformly from ``[E^min, E^max - capped demand]`` and ``e_target = e_arrival +
capped demand``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from evsafe.data.battery import BatteryConfig
from evsafe.data.scenario import EVSessions
from evsafe.grid.stations import StationSpec


def assign_sessions(
    arrival_h: np.ndarray,
    stay_h: np.ndarray,
    demand_kwh: np.ndarray,
    station: np.ndarray,
    stations: Sequence[StationSpec],
    dt_h: float,
    battery: BatteryConfig,
    rng: np.random.Generator,
) -> tuple[EVSessions, EVSessions]:
    """Assign sessions to chargers.

    Args:
        arrival_h: arrival, hours after local midnight, shape ``(n,)``, in [0, 24).
        stay_h: connection duration, hours, shape ``(n,)``, > 0.
        demand_kwh: uncapped energy demand, kWh, shape ``(n,)``, >= 0.
        station: station index of each session, shape ``(n,)``.
        stations: station layout.
        dt_h: step, hours.
        battery: battery parameters of every EV.
        rng: random generator (arrival energies).

    Returns:
        ``(sessions, turned_away)``, each sorted by (station, arrival step).
    """
    arrival_h = np.asarray(arrival_h, dtype=np.float64)
    stay_h = np.asarray(stay_h, dtype=np.float64)
    demand_kwh = np.asarray(demand_kwh, dtype=np.float64)
    station = np.asarray(station, dtype=np.int64)
    n = arrival_h.shape[0]
    for name, a in (("stay_h", stay_h), ("demand_kwh", demand_kwh), ("station", station)):
        if a.shape != (n,):
            raise ValueError(f"assign_sessions: {name} has shape {a.shape}, expected ({n},)")
    if n and (np.any(~np.isfinite(arrival_h)) or arrival_h.min() < 0 or arrival_h.max() >= 24):
        raise ValueError("assign_sessions: arrival_h must lie in [0, 24) hours")
    if n and (np.any(~np.isfinite(stay_h)) or stay_h.min() <= 0):
        raise ValueError("assign_sessions: stay_h must be finite and > 0 hours")
    if n and (np.any(~np.isfinite(demand_kwh)) or demand_kwh.min() < 0):
        raise ValueError("assign_sessions: demand_kwh must be finite and >= 0 kWh")
    if n and (station.min() < 0 or station.max() >= len(stations)):
        raise ValueError(f"assign_sessions: station index must lie in [0, {len(stations)})")
    n_steps = int(round(24.0 / dt_h))
    arr = np.minimum(np.floor(arrival_h / dt_h + 0.5).astype(np.int64), n_steps - 1)
    dep = np.floor((arrival_h + stay_h) / dt_h + 0.5).astype(np.int64)
    dep = np.clip(dep, arr + 1, n_steps)

    charge_kw = np.array([stations[s].charge_kw for s in station])
    deliverable = charge_kw * battery.eta_ch * (dep - arr) * dt_h
    window = battery.e_max_kwh - battery.e_min_kwh
    demand_capped = np.minimum(np.minimum(demand_kwh, deliverable), window)
    e_arrival = battery.e_min_kwh + rng.random(n) * (window - demand_capped)
    e_target = np.minimum(e_arrival + demand_capped, battery.e_max_kwh)

    charger = np.full(n, -1, dtype=np.int64)
    order = np.lexsort((np.arange(n), arr, station))
    free_at = {s: np.zeros(spec.n_chargers, dtype=np.int64) for s, spec in enumerate(stations)}
    for i in order:
        free = np.flatnonzero(free_at[station[i]] <= arr[i])
        if free.size:
            charger[i] = free[0]
            free_at[station[i]][free[0]] = dep[i]

    def take(mask: np.ndarray) -> EVSessions:
        idx = order[mask[order]]
        k = idx.size
        return EVSessions(
            station=station[idx], charger=charger[idx], arrival_step=arr[idx], departure_step=dep[idx],
            e_arrival_kwh=e_arrival[idx], e_target_kwh=e_target[idx],
            capacity_kwh=np.full(k, battery.capacity_kwh), e_min_kwh=np.full(k, battery.e_min_kwh),
            e_max_kwh=np.full(k, battery.e_max_kwh), eta_ch=np.full(k, battery.eta_ch),
            eta_dis=np.full(k, battery.eta_dis), e_requested_kwh=demand_kwh[idx],
        )

    return take(charger >= 0), take(charger < 0)
