"""Distribution-network models: the case33bw network, station layout and voltage models.

The network and voltage-model names are imported lazily (on first attribute access) so that
``from evsafe.grid import StationSpec`` stays light and does not import pandapower.
"""

from __future__ import annotations

import importlib

from evsafe.grid.stations import PAPER_STATIONS, ChargerLayout, StationSpec

_LAZY = {
    "RadialNetwork": "evsafe.grid.network",
    "case33bw": "evsafe.grid.network",
    "NETWORK_NAMES": "evsafe.grid.network",
    "load_network": "evsafe.grid.network",
    "check_network_name": "evsafe.grid.network",
    "radial_net": "evsafe.grid.network",
    "VOLTAGE_MODELS": "evsafe.grid.voltage",
    "LightSimAC": "evsafe.grid.voltage",
    "LinDistFlow": "evsafe.grid.voltage",
    "PandapowerAC": "evsafe.grid.voltage",
    "PowerFlowDivergedError": "evsafe.grid.voltage",
    "VoltageModel": "evsafe.grid.voltage",
    "make_voltage_model": "evsafe.grid.voltage",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'evsafe.grid' has no attribute {name!r}")


__all__ = ["PAPER_STATIONS", "ChargerLayout", "StationSpec", *_LAZY]
