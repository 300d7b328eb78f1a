"""Distribution-network models: the case33bw network, station layout and voltage models."""

from evsafe.grid.stations import PAPER_STATIONS, StationSpec

__all__ = ["PAPER_STATIONS", "StationSpec"]
