"""Charging-station layout: which bus each station sits on, its chargers and its PV.

The layout is data shared by the scenario builder (which assigns EV sessions to
chargers and scales PV) and by the grid environment (which places the station's
net power on its bus). :class:`ChargerLayout` is the same layout per charger, the one
place where the per-charger arrays are built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Session profiles a station can have (:attr:`StationSpec.session_profile`): ``"workplace"``
#: (the ACN-fitted daytime sessions of the Caltech garage) or ``"residential"`` (the same
#: drivers plugging in at home after work, :func:`evsafe.data.session_model.residential_sessions`).
SESSION_PROFILES: tuple[str, ...] = ("workplace", "residential")


@dataclass(frozen=True)
class StationSpec:
    """One charging station.

    Attributes:
        bus: pandapower bus index (0-indexed; bus 0 is the substation in case33bw).
        n_chargers: number of bidirectional chargers (one EV each).
        charge_kw: maximum charging power per charger, kW, > 0 (paper: 22 kW).
        discharge_kw: maximum discharging (V2G) power per charger, kW.
        pv_kwp: installed PV peak power at the station, kWp (paper: 13 kWp).
        session_profile: who plugs in: ``"workplace"`` (the paper's, ACN-fitted daytime
            sessions) or ``"residential"`` (evening home charging, see :data:`SESSION_PROFILES`).
    """

    bus: int
    n_chargers: int = 5
    charge_kw: float = 22.0
    discharge_kw: float = 22.0
    pv_kwp: float = 13.0
    session_profile: str = "workplace"

    def __post_init__(self) -> None:
        if not isinstance(self.bus, int) or self.bus < 0:
            raise ValueError(f"StationSpec.bus must be a non-negative bus index, got {self.bus!r}")
        if not isinstance(self.n_chargers, int) or self.n_chargers < 1:
            raise ValueError(f"StationSpec.n_chargers must be a positive integer, got {self.n_chargers!r}")
        for name in ("charge_kw", "discharge_kw", "pv_kwp"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"StationSpec.{name} must be finite and >= 0, got {value!r}")
        if self.charge_kw == 0:  # a charger that cannot charge: the deadline mapping and laxity divide by P^ch
            raise ValueError("StationSpec.charge_kw must be > 0 (a charger that cannot charge has no "
                             f"deadline or laxity), got {self.charge_kw!r}")
        if self.session_profile not in SESSION_PROFILES:
            raise ValueError(f"StationSpec.session_profile must be one of {SESSION_PROFILES}, "
                             f"got {self.session_profile!r}")


#: The paper's layout (section V): stations at buses 8, 12, 22, 30 of the IEEE 33-bus
#: network, five 22 kW bidirectional chargers and 13 kWp of PV each.
PAPER_STATIONS: tuple[StationSpec, ...] = tuple(StationSpec(bus=b) for b in (8, 12, 22, 30))


@dataclass(frozen=True, eq=False)
class ChargerLayout:
    """The stations' layout per charger, built once by :meth:`from_stations`.

    Chargers are numbered station-major: charger ``k`` of station ``s`` is global charger
    ``offsets[s] + k``, with ``offsets[s] = sum(n_chargers of stations < s)``. Every array is
    read-only.

    Attributes:
        n_stations: number of stations ``n_st``.
        n_chargers: number of chargers ``n_ch = sum n_chargers`` over the stations.
        station: station index of each charger, int64, shape ``(n_ch,)``.
        offsets: first global charger index of each station, int64, shape ``(n_st,)``.
        charge_kw: maximum charging power ``P^ch`` of each charger, kW, float64, shape ``(n_ch,)``.
        discharge_kw: maximum discharging (V2G) power ``P^disch`` of each charger, kW, float64,
            shape ``(n_ch,)``.
        bus: bus index of each charger (its station's bus), int64, shape ``(n_ch,)``.
        station_bus: bus index of each station, int64, shape ``(n_st,)``.
    """

    n_stations: int
    n_chargers: int
    station: np.ndarray
    offsets: np.ndarray
    charge_kw: np.ndarray
    discharge_kw: np.ndarray
    bus: np.ndarray
    station_bus: np.ndarray

    @classmethod
    def from_stations(cls, stations: Sequence[StationSpec]) -> ChargerLayout:
        """The per-charger layout of ``stations`` (in their order)."""
        stations = tuple(stations)
        counts = np.array([s.n_chargers for s in stations], dtype=np.int64)
        station = np.repeat(np.arange(len(stations), dtype=np.int64), counts)
        offsets = np.cumsum(counts) - counts  # exclusive prefix sum
        station_bus = np.array([s.bus for s in stations], dtype=np.int64)
        arrays = {
            "station": station,
            "offsets": offsets,
            "charge_kw": np.repeat(np.array([s.charge_kw for s in stations], dtype=np.float64), counts),
            "discharge_kw": np.repeat(np.array([s.discharge_kw for s in stations], dtype=np.float64), counts),
            "bus": station_bus[station],
            "station_bus": station_bus,
        }
        for array in arrays.values():
            array.setflags(write=False)
        return cls(n_stations=len(stations), n_chargers=int(counts.sum()), **arrays)

    def station_sum_matrix(self) -> np.ndarray:
        """0/1 matrix ``(n_st, n_ch)`` with ``M @ charger_kw`` = each station's total charger power."""
        m = np.zeros((self.n_stations, self.n_chargers))
        m[self.station, np.arange(self.n_chargers)] = 1.0
        return m

    def bus_placement_matrix(self, n_bus: int) -> np.ndarray:
        """0/1 matrix ``(n_bus, n_st)`` with ``M @ station_kw`` = each bus's injection from the stations."""
        m = np.zeros((n_bus, self.n_stations))
        m[self.station_bus, np.arange(self.n_stations)] = 1.0
        return m
