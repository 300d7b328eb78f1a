"""Resampling, tariffs, session generator statistics, charger assignment and ScenarioSet."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from evsafe.data import (
    DEFAULT_PEAK_LOAD_MULTIPLIER,
    BatteryConfig,
    ScenarioSet,
    SessionModel,
    TOUTariff,
    WholesalePriceModel,
    assign_sessions,
    base_load_multiplier,
    pv_kw,
    resample_power_kw,
    resample_price,
)
from evsafe.data.presets import DEFAULT_PRESET, PRESETS
from evsafe.data.session_model import RawSessions, residential_sessions
from evsafe.data.tariffs import SpotPassThroughTariff
from evsafe.grid import PAPER_STATIONS, StationSpec

# ----------------------------------------------------------------------------- resampling


@pytest.mark.parametrize("src, dst", [(0.25, 1.0), (0.25, 0.5), (5 / 60, 0.25), (0.25, 5 / 60), (0.5, 0.75)])
def test_resampling_preserves_energy(src, dst):
    rng = np.random.default_rng(3)
    n = int(round(24 / src))
    p_kw = rng.uniform(0, 50, size=(n, 3))
    out = resample_power_kw(p_kw, src, dst)
    assert out.shape == (int(round(24 / dst)), 3)
    np.testing.assert_allclose(out.sum(axis=0) * dst, p_kw.sum(axis=0) * src, rtol=1e-12)


def test_resampling_hand_cases():
    np.testing.assert_allclose(resample_price([1.0, 2.0, 3.0, 6.0], 0.25, 1.0), [3.0])  # mean price
    np.testing.assert_allclose(resample_power_kw([4.0, 8.0], 1.0, 0.5), [4.0, 4.0, 8.0, 8.0])
    # 0.5 h source onto 0.75 h: second target step = 0.25 h of 2 + 0.5 h of 5 -> (0.5 + 2.5) / 0.75 = 4.
    np.testing.assert_allclose(resample_power_kw([1.0, 2.0, 5.0], 0.5, 0.75), [4 / 3, 4.0])
    with pytest.raises(ValueError, match="whole number"):
        resample_power_kw(np.ones(96), 0.25, 0.7)


# ----------------------------------------------------------------------------- tariffs / profiles


def test_tou_tariff_windows_and_trade_midpoint():
    t = TOUTariff()
    buy = t.buy_aud_per_kwh(1.0)
    assert buy[3] == pytest.approx(0.1995) and buy[23] == pytest.approx(0.1995)  # off-peak
    assert buy[8] == pytest.approx(0.3403) and buy[18] == pytest.approx(0.3403)  # peak 7-9, 17-20
    assert buy[12] == pytest.approx(0.2362) and buy[21] == pytest.approx(0.2362)  # shoulder 9-17, 20-22
    half = TOUTariff(peak_windows_h=((7.5, 9.0),)).buy_aud_per_kwh(1.0)
    assert half[7] == pytest.approx(0.5 * (0.1995 + 0.3403))  # window edge inside the step
    with pytest.raises(ValueError, match="overlaps"):
        TOUTariff(peak_windows_h=((8.0, 10.0),))
    s = ScenarioSet.default(seed=0, n_days=3, test_fraction=0.34).train[0]
    np.testing.assert_allclose(s.trade_aud_per_kwh, 0.5 * (s.buy_aud_per_kwh + s.sell_aud_per_kwh))


def test_base_load_and_pv_profiles():
    m = base_load_multiplier(10, 0.25, 0.6)
    assert m.shape == (96,) and m.max() == pytest.approx(0.6) and m.min() > 0
    annual = base_load_multiplier(10, 0.25, 0.6, normalisation="annual")
    assert annual.max() <= 0.6 + 1e-12
    hourly = base_load_multiplier(10, 1.0, 0.6)
    assert hourly.mean() == pytest.approx(m.mean())  # energy preserved by resampling
    pv = pv_kw(180, 0.25, np.array([13.0, 26.0]))
    assert pv.shape == (96, 2) and pv[:20].max() == 0.0 and pv[:, 0].max() > 3.0  # night 0, summer noon kW
    np.testing.assert_allclose(pv[:, 1], 2 * pv[:, 0])
    with pytest.raises(ValueError, match="normalisation"):
        base_load_multiplier(10, 0.25, 0.6, normalisation="weekly")


# ----------------------------------------------------------------------------- session generator


def test_generated_sessions_match_fitted_parameters():
    model = SessionModel.default()
    assert model.meta["span_local"] == {"start": "2020-01-01", "end": "2020-02-29"}
    assert {"source", "fitted_on", "script"} <= set(model.meta)
    rng = np.random.default_rng(11)
    p = model.params(1)  # a Tuesday
    n = 40_000
    raw = model.sample_n(rng, 1, n)
    pmf = np.asarray(p.arrival_hour_pmf)
    freq = np.bincount(raw.arrival_h.astype(int), minlength=24) / n
    assert np.all(np.abs(freq - pmf) <= 4.5 * np.sqrt(pmf * (1 - pmf) / n) + 1e-12)
    period = p.period_of(raw.arrival_h)
    for j, pp in enumerate(p.periods):
        sel = period == j
        k = sel.sum()
        if k < 200:
            continue
        ls, lk = np.log(raw.stay_h[sel]), np.log(raw.demand_kwh[sel])
        assert abs(ls.mean() - pp.log_stay_h_mean) < 4.5 * pp.log_stay_h_std / np.sqrt(k)
        assert abs(lk.mean() - pp.log_kwh_mean) < 4.5 * pp.log_kwh_std / np.sqrt(k)
        assert abs(ls.std() / pp.log_stay_h_std - 1) < 4.5 / np.sqrt(2 * k)
        assert abs(np.corrcoef(ls, lk)[0, 1] - pp.corr) < 4.5 * (1 - pp.corr**2) / np.sqrt(k)
    # Sessions per station-day: mean rate * chargers, over-dispersed by the day factor.
    days = 4000
    counts = np.array([len(model.sample(rng, 1, 5, model.sample_intensity(rng, 1)).arrival_h) for _ in range(days)])
    mean = p.sessions_per_evse_day * 5
    var = mean + mean**2 / p.daily_intensity_gamma_shape
    assert abs(counts.mean() - mean) < 4.5 * np.sqrt(var / days)
    assert abs(counts.var() / var - 1) < 0.15


def test_default_scenario_session_counts_match_model():
    ss = ScenarioSet.default(seed=5, n_days=200, preset="paper")  # 20 workplace chargers
    model = SessionModel.default()
    days = ss.train + ss.test
    total = np.array([len(d.sessions) + len(d.turned_away) for d in days])
    weekday = np.array([d.weekday < 5 for d in days])
    for mask, p in ((weekday, model.weekday), (~weekday, model.weekend)):
        mean = p.sessions_per_evse_day * 20
        k = p.daily_intensity_gamma_shape
        var = mean + (mean**2 / k if k else 0.0)
        assert abs(total[mask].mean() - mean) < 4.5 * np.sqrt(var / mask.sum())


def test_price_model_reproduces_hourly_quantiles():
    pm = WholesalePriceModel.default()
    assert pm.meta["span_nem_time"]["n_days"] == 31
    rng = np.random.default_rng(2)
    x = np.stack([pm.sample_day(rng) for _ in range(4000)])
    median = np.median(x, axis=0)
    q25, q75 = pm.hourly_quantiles_aud_per_mwh[:, 3], pm.hourly_quantiles_aud_per_mwh[:, 5]
    # The sample median lies within the fitted inter-quartile range, close to the fitted median.
    assert np.all(median >= q25) and np.all(median <= q75)
    np.testing.assert_allclose(median, pm.hourly_quantiles_aud_per_mwh[:, 4], atol=0.1 * (q75 - q25).max())
    assert (x[:, 10] < 0).mean() > 0.5  # midday negative prices, as fitted (74 % of Jan 2024 days)


# ----------------------------------------------------------------------------- assignment


def test_assignment_turns_away_when_all_chargers_busy_and_caps_demand():
    stations = (StationSpec(bus=8), StationSpec(bus=12))
    battery = BatteryConfig()
    arrival = np.array([8.0] * 6 + [12.1, 9.0])
    stay = np.array([4.0] * 6 + [1.0, 2.0])
    demand = np.array([10.0] * 6 + [100.0, 5.0])
    station = np.array([0] * 7 + [1])
    ev, away = assign_sessions(arrival, stay, demand, station, stations, 0.25, battery, np.random.default_rng(0))
    assert len(ev) == 7 and len(away) == 1
    assert away.charger.tolist() == [-1] and away.station.tolist() == [0] and away.arrival_step.tolist() == [32]
    late = np.flatnonzero(ev.arrival_step == 48)[0]  # 12:06 rounds to step 48, after the 12:00 departures
    assert ev.charger[late] == 0 and ev.departure_step[late] == 52
    # 1 h stay at 22 kW, eta 0.95 -> at most 20.9 kWh into the battery; the request is kept.
    assert ev.e_target_kwh[late] - ev.e_arrival_kwh[late] == pytest.approx(22 * 0.95 * 1.0)
    assert ev.e_requested_kwh[late] == 100.0
    assert np.all(ev.e_arrival_kwh >= battery.e_min_kwh) and np.all(ev.e_target_kwh <= battery.e_max_kwh + 1e-9)


# ----------------------------------------------------------------------------- ScenarioSet


def test_default_builds_without_network_or_files(monkeypatch):
    def no_network(*args, **kwargs):
        raise AssertionError("ScenarioSet.default must not open a network connection")

    monkeypatch.setattr(socket, "socket", no_network)
    ss = ScenarioSet.default(seed=0)
    assert len(ss.train) == 60 and len(ss.test) == 15 and ss.dt_h == 0.25
    assert ss.stations == PRESETS["stressed_spot"].stations and "preset 'stressed_spot'" in ss.source
    # the default buys at the spot pass-through tariff: each step's wholesale price plus 0.12 AUD/kWh
    day = ss.train[0]
    np.testing.assert_allclose(day.buy_aud_per_kwh, day.sell_aud_per_kwh + 0.12, rtol=0, atol=1e-12)
    for s in ss.train[:5]:
        assert s.n_steps == 96 and s.n_stations == 4
        assert s.base_load_multiplier.max() == pytest.approx(DEFAULT_PEAK_LOAD_MULTIPLIER)
        assert np.all(s.sessions.charger >= 0) and np.all(s.sessions.charger < 40)
    paper = ScenarioSet.default(seed=0, preset="paper")
    assert paper.stations == PAPER_STATIONS
    assert all(np.all(s.sessions.charger < 5) for s in paper.train[:5])


def test_presets_are_the_documented_layouts():
    paper, stressed = PRESETS["paper"], PRESETS["stressed"]
    # the paper's section V: buses 8, 12, 22, 30; 5 x 22 kW V2G chargers and 13 kWp PV each; workplace
    assert [s.bus for s in paper.stations] == [8, 12, 22, 30]
    assert all((s.n_chargers, s.charge_kw, s.discharge_kw, s.pv_kwp, s.session_profile) == (5, 22.0, 22.0, 13.0, "workplace")
               for s in paper.stations)
    assert [(s.bus, s.session_profile) for s in stressed.stations] == [
        (16, "workplace"), (17, "residential"), (31, "workplace"), (32, "residential")]
    assert all((s.n_chargers, s.charge_kw, s.pv_kwp) == (40, 22.0, 104.0) for s in stressed.stations)
    # stressed_spot: the stressed layout and base load under a spot pass-through tariff; the others buy at TOU
    spot = PRESETS["stressed_spot"]
    assert spot.stations == stressed.stations and spot.peak_load_multiplier == stressed.peak_load_multiplier
    assert spot.tariff == SpotPassThroughTariff(adder_aud_per_kwh=0.12)
    assert paper.tariff == stressed.tariff == TOUTariff()
    assert DEFAULT_PRESET == "stressed_spot" and paper.peak_load_multiplier == stressed.peak_load_multiplier == 0.59
    with pytest.raises(ValueError, match="preset must be one of"):
        ScenarioSet.default(preset="nope")
    # an explicit layout replaces the preset's
    own = (StationSpec(bus=5, n_chargers=2),)
    assert ScenarioSet.default(seed=0, n_days=4, stations=own).stations == own


def test_residential_sessions_are_the_workplace_drivers_at_home():
    work = RawSessions(arrival_h=np.array([8.0, 9.5, 14.0, 20.0]), stay_h=np.array([9.0, 4.0, 9.6, 1.0]),
                       demand_kwh=np.array([10.0, 5.0, 7.0, 3.0]))
    home = residential_sessions(work, commute_h=0.5)
    # home at 17.5 h and 14.0 h, plugged in until midnight; 14.0 + 9.6 + 0.5 = 24.1 h is past midnight: dropped
    np.testing.assert_allclose(home.arrival_h, [17.5, 14.0, 21.5])
    np.testing.assert_allclose(home.stay_h, [6.5, 10.0, 2.5])
    np.testing.assert_allclose(home.demand_kwh, [10.0, 5.0, 3.0])
    with pytest.raises(ValueError, match="commute_h"):
        residential_sessions(work, commute_h=-1.0)
    # in the default scenarios the residential stations' EVs all stay until the end of the day
    ss = ScenarioSet.default(seed=0, n_days=6)
    for day in ss.train:
        res = np.isin(day.sessions.station, [1, 3])
        assert res.any() and np.all(day.sessions.departure_step[res] == day.n_steps)
        assert np.median(day.sessions.arrival_step[~res]) < np.median(day.sessions.arrival_step[res])


def test_split_reproducible_and_disjoint():
    a, b = ScenarioSet.default(seed=3, n_days=40), ScenarioSet.default(seed=3, n_days=40)
    names = lambda ss, split: [s.name for s in ss.days(split)]  # noqa: E731
    assert names(a, "train") == names(b, "train") and names(a, "test") == names(b, "test")
    np.testing.assert_array_equal(a.train[0].sell_aud_per_kwh, b.train[0].sell_aud_per_kwh)
    np.testing.assert_array_equal(a.train[0].sessions.e_arrival_kwh, b.train[0].sessions.e_arrival_kwh)
    assert not set(names(a, "train")) & set(names(a, "test"))
    assert len(names(a, "test")) == 8
    c = ScenarioSet.default(seed=4, n_days=40)
    assert names(c, "train") != names(a, "train")
    with pytest.raises(ValueError, match="split"):
        a.days("validation")


def test_default_other_time_step():
    ss = ScenarioSet.default(seed=0, n_days=4, dt_h=1.0, test_fraction=0.25)
    s = ss.train[0]
    assert s.n_steps == 24 and s.pv_kw.shape == (24, 4)
    with pytest.raises(ValueError, match="whole number"):
        ScenarioSet.default(dt_h=0.7)


def test_from_files_real_samples(shared_data):
    ss = ScenarioSet.from_files(
        sessions=shared_data / "acn/caltech_acndata_sessions_2020.json",
        prices=shared_data / "aemo/PRICE_AND_DEMAND_202401_VIC1.csv",
        solar=shared_data / "elia/ods032_Antwerp_2025-08-31_2025-12-31.csv",
        seed=1, start="2020-01-01", end="2020-02-29", preset="paper",
    )
    days = ss.train + ss.test
    assert len(days) == 60 and len(ss.test) == 12
    by_name = {s.name: s for s in days}
    first = by_name["2020-01-01"]
    # No calendar overlap: 2020-01-01 takes the first complete AEMO day (2024-01-01); its first
    # 15-min step is the mean of the first three 5-min prices (51.80, 64.27, 52.67 AUD/MWh).
    assert first.sell_aud_per_kwh[0] == pytest.approx((51.80 + 64.27 + 52.67) / 3 / 1000)
    assert "2025-10-26" in ss.source  # Elia DST day excluded and reported
    n = sum(len(s.sessions) + len(s.turned_away) for s in days)
    assert 0.3 * 1668 < n < 0.5 * 1668  # kept with probability 20 / 50 = 0.4
    assert all(s.pv_kw.max() <= 13.0 for s in days)


def test_from_files_needs_a_source():
    with pytest.raises(ValueError, match="at least one"):
        ScenarioSet.from_files()
