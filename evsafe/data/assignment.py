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

import dataclasses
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
    arr, dep, e_arrival, e_target = _steps_and_energies(arrival_h, stay_h, demand_kwh, station, stations, dt_h,
                                                         battery, rng)
    charger = np.full(n, -1, dtype=np.int64)
    order = np.lexsort((np.arange(n), arr, station))
    free_at = {s: np.zeros(spec.n_chargers, dtype=np.int64) for s, spec in enumerate(stations)}
    for i in order:
        free = np.flatnonzero(free_at[station[i]] <= arr[i])
        if free.size:
            charger[i] = free[0]
            free_at[station[i]][free[0]] = dep[i]
    sessions = _sessions(station, charger, arr, dep, e_arrival, e_target, demand_kwh, battery)
    return _rows(sessions, order[charger[order] >= 0]), _rows(sessions, order[charger[order] < 0])


def add_sessions(
    sessions: EVSessions,
    arrival_h: np.ndarray,
    stay_h: np.ndarray,
    demand_kwh: np.ndarray,
    station: np.ndarray,
    stations: Sequence[StationSpec],
    dt_h: float,
    battery: BatteryConfig,
    rng: np.random.Generator,
) -> tuple[EVSessions, EVSessions]:
    """Put more EVs on chargers that ``sessions`` (a day's assigned EVs) leave free.

    The new EVs (arguments as in :func:`assign_sessions`) are discretised and given energies the
    same way; in arrival order each takes the lowest-numbered charger of its station that no
    EV, old or new, occupies during its stay, or is turned away. Returns ``(sessions with the
    placed EVs, sorted by (station, arrival step), new EVs turned away)``; the old EVs keep
    their chargers.
    """
    arrival_h, stay_h, demand_kwh = (np.asarray(a, dtype=np.float64) for a in (arrival_h, stay_h, demand_kwh))
    station = np.asarray(station, dtype=np.int64)
    arr, dep, e_arrival, e_target = _steps_and_energies(arrival_h, stay_h, demand_kwh, station, stations, dt_h,
                                                         battery, rng)
    busy = {(s, c): [] for s, spec in enumerate(stations) for c in range(spec.n_chargers)}
    for s, c, a, d in zip(sessions.station, sessions.charger, sessions.arrival_step, sessions.departure_step,
                          strict=True):
        busy[int(s), int(c)].append((int(a), int(d)))
    charger = np.full(arr.size, -1, dtype=np.int64)
    for i in np.lexsort((np.arange(arr.size), arr, station)):
        for c in range(stations[station[i]].n_chargers):
            stays = busy[int(station[i]), c]
            if all(d <= arr[i] or a >= dep[i] for a, d in stays):  # free during [arr, dep)
                charger[i] = c
                stays.append((int(arr[i]), int(dep[i])))
                break
    new = _sessions(station, charger, arr, dep, e_arrival, e_target, demand_kwh, battery)
    placed = charger >= 0
    merged = concat_sessions(sessions, _rows(new, np.flatnonzero(placed)))
    order = np.lexsort((np.arange(merged.station.size), merged.arrival_step, merged.station))
    return _rows(merged, order), _rows(new, np.flatnonzero(~placed))


def _steps_and_energies(arrival_h, stay_h, demand_kwh, station, stations, dt_h, battery, rng):
    """Arrival and departure steps and arrival and target energies (kWh) of sessions (module docstring)."""
    n_steps = int(round(24.0 / dt_h))
    arr = np.minimum(np.floor(arrival_h / dt_h + 0.5).astype(np.int64), n_steps - 1)
    dep = np.floor((arrival_h + stay_h) / dt_h + 0.5).astype(np.int64)
    dep = np.clip(dep, arr + 1, n_steps)

    charge_kw = np.array([stations[s].charge_kw for s in station])
    deliverable = charge_kw * battery.eta_ch * (dep - arr) * dt_h
    window = battery.e_max_kwh - battery.e_min_kwh
    demand_capped = np.minimum(np.minimum(demand_kwh, deliverable), window)
    e_arrival = battery.e_min_kwh + rng.random(arr.size) * (window - demand_capped)
    e_target = np.minimum(e_arrival + demand_capped, battery.e_max_kwh)
    return arr, dep, e_arrival, e_target


def _sessions(station, charger, arr, dep, e_arrival, e_target, demand_kwh, battery: BatteryConfig) -> EVSessions:
    k = station.size
    return EVSessions(
        station=station, charger=charger, arrival_step=arr, departure_step=dep,
        e_arrival_kwh=e_arrival, e_target_kwh=e_target,
        capacity_kwh=np.full(k, battery.capacity_kwh), e_min_kwh=np.full(k, battery.e_min_kwh),
        e_max_kwh=np.full(k, battery.e_max_kwh), eta_ch=np.full(k, battery.eta_ch),
        eta_dis=np.full(k, battery.eta_dis), e_requested_kwh=demand_kwh,
    )


def concat_sessions(*parts: EVSessions) -> EVSessions:
    """The sessions of ``parts`` one after the other (each field concatenated, order kept)."""
    return EVSessions(**{f.name: np.concatenate([np.asarray(getattr(p, f.name)) for p in parts])
                         for f in dataclasses.fields(EVSessions)})


def _rows(sessions: EVSessions, idx: np.ndarray) -> EVSessions:
    """The sessions at positions ``idx``, in that order."""
    return EVSessions(**{f.name: np.asarray(getattr(sessions, f.name))[idx] for f in dataclasses.fields(EVSessions)})
