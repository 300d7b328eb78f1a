"""Scenario data: real-data loaders, embedded defaults and the day-by-day scenario contract."""

from evsafe.data.scenario import EVSessions, Scenario

__all__ = ["EVSessions", "Scenario"]
