"""Charging-station layout: which bus each station sits on, its chargers and its PV.

The layout is data shared by the scenario builder (which assigns EV sessions to
chargers and scales PV) and by the grid environment (which places the station's
net power on its bus).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class StationSpec:
    """One charging station.

    Attributes:
        bus: pandapower bus index (0-indexed; bus 0 is the substation in case33bw).
        n_chargers: number of bidirectional chargers (one EV each).
        charge_kw: maximum charging power per charger, kW (paper: 22 kW).
        discharge_kw: maximum discharging (V2G) power per charger, kW.
        pv_kwp: installed PV peak power at the station, kWp (paper: 13 kWp).
    """

    bus: int
    n_chargers: int = 5
    charge_kw: float = 22.0
    discharge_kw: float = 22.0
    pv_kwp: float = 13.0

    def __post_init__(self) -> None:
        if not isinstance(self.bus, int) or self.bus < 0:
            raise ValueError(f"StationSpec.bus must be a non-negative bus index, got {self.bus!r}")
        if not isinstance(self.n_chargers, int) or self.n_chargers < 1:
            raise ValueError(f"StationSpec.n_chargers must be a positive integer, got {self.n_chargers!r}")
        for name in ("charge_kw", "discharge_kw", "pv_kwp"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"StationSpec.{name} must be finite and >= 0, got {value!r}")


#: The paper's layout (section V): stations at buses 8, 12, 22, 30 of the IEEE 33-bus
#: network, five 22 kW bidirectional chargers and 13 kWp of PV each.
PAPER_STATIONS: tuple[StationSpec, ...] = tuple(StationSpec(bus=b) for b in (8, 12, 22, 30))
