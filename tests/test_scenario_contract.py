import numpy as np
import pytest

from evsafe.data import EVSessions, Scenario
from evsafe.grid import PAPER_STATIONS, StationSpec


def _sessions(**over):
    base = dict(
        station=[0], charger=[1], arrival_step=[32], departure_step=[68],
        e_arrival_kwh=[10.0], e_target_kwh=[30.0], capacity_kwh=[60.0],
        e_min_kwh=[6.0], e_max_kwh=[54.0], eta_ch=[0.95], eta_dis=[0.95],
    )
    base.update(over)
    return EVSessions(**base)


def test_scenario_arrays_are_read_only_and_shapes_checked():
    n = 96
    s = Scenario("d", 0.25, np.full(n, 0.3), np.full(n, 0.1), np.full(n, 0.2),
                 np.zeros((n, 4)), np.ones(n), _sessions(), EVSessions.empty())
    assert s.n_steps == 96 and s.n_stations == 4
    with pytest.raises(ValueError):
        s.buy_aud_per_kwh[0] = 1.0
    with pytest.raises(ValueError, match="pv_kw"):
        Scenario("d", 0.25, np.full(n, 0.3), np.full(n, 0.1), np.full(n, 0.2),
                 np.zeros((n - 1, 4)), np.ones(n), _sessions(), EVSessions.empty())


def test_sessions_reject_bad_values():
    with pytest.raises(ValueError, match="departure_step"):
        _sessions(departure_step=[32])
    with pytest.raises(ValueError, match="eta_ch"):
        _sessions(eta_ch=[1.2])
    with pytest.raises(ValueError, match="e_arrival_kwh"):
        _sessions(e_arrival_kwh=[float("nan")])


def test_station_spec_validation():
    assert [s.bus for s in PAPER_STATIONS] == [8, 12, 22, 30]
    with pytest.raises(ValueError, match="charge_kw"):
        StationSpec(bus=3, charge_kw=-1.0)
