"""Loaders: real samples in ../shared/data and small fixtures written here (good and malformed)."""

from __future__ import annotations

import json
from datetime import timedelta

import numpy as np
import pandas as pd
import pytest

from evsafe.data import load_acn_sessions, load_aemo_prices, load_elia_solar

ACN = "acn/caltech_acndata_sessions_2020.json"
AEMO = "aemo/PRICE_AND_DEMAND_202401_VIC1.csv"
ELIA = "elia/ods032_Antwerp_2025-08-31_2025-12-31.csv"


# ----------------------------------------------------------------------------- real samples
def test_acn_real_sample(shared_data):
    df = load_acn_sessions(shared_data / ACN)
    assert len(df) == 2475
    assert list(df.columns[:8]) == ["session_id", "station_id", "site_id", "arrival", "departure",
                                    "done_charging", "kwh_delivered", "kwh_requested"]
    assert str(df["arrival"].dt.tz) == "America/Los_Angeles"
    assert df["kwh_requested"].isna().sum() == 439  # sessions with userInputs null
    assert df["done_charging"].isna().sum() == 443
    assert df["station_id"].nunique() == 50
    first = df.iloc[0]
    assert first["session_id"] == "2_39_127_19_2020-01-01 18:10:34.057445"
    assert first["arrival"] == pd.Timestamp("2020-01-01 10:10:34", tz="America/Los_Angeles")
    assert first["departure"] == pd.Timestamp("2020-01-01 21:05:40", tz="UTC")
    assert first["kwh_delivered"] == pytest.approx(2.328)
    assert first["kwh_requested"] == pytest.approx(7.83)
    assert df["arrival"].iloc[-1] == pd.Timestamp("2021-01-01 16:47:15", tz="UTC")
    assert (df["departure"] > df["arrival"]).all() and df["arrival"].is_monotonic_increasing


def test_aemo_real_sample(shared_data):
    s = load_aemo_prices(shared_data / AEMO)
    assert len(s) == 8928 and s.attrs["interval_h"] == pytest.approx(5 / 60) and s.attrs["region"] == "VIC1"
    # SETTLEMENTDATE 2024/01/01 00:05 is the END of the first interval: index is its start.
    assert s.index[0] == pd.Timestamp("2024-01-01 00:00", tz="Etc/GMT-10")
    assert s.index[-1] == pd.Timestamp("2024-01-31 23:55", tz="Etc/GMT-10")
    assert s.index.tz.utcoffset(None) == timedelta(hours=10)
    assert s.iloc[0] == pytest.approx(51.80) and s.iloc[-1] == pytest.approx(62.76)
    assert s.min() == pytest.approx(-761.66) and s.max() == pytest.approx(316.63)
    assert (s < 0).sum() > 0  # negative prices kept


def test_elia_real_sample(shared_data):
    s = load_elia_solar(shared_data / ELIA)
    assert len(s) == 11712 and s.index.is_monotonic_increasing  # file is newest first
    assert s.index[0] == pd.Timestamp("2025-08-31T18:00:00+02:00")
    assert s.index[-1] == pd.Timestamp("2025-12-31T16:45:00+01:00")
    assert str(s.index.tz) == "Europe/Brussels"
    assert s.iloc[0] == pytest.approx(275.036 / 1901.18)
    assert s.iloc[-1] == 0.0
    assert s.max() == pytest.approx(0.68161, abs=1e-5)
    assert s.idxmax() == pd.Timestamp("2025-09-07T13:30:00+02:00")
    assert s.attrs["interval_h"] == 0.25


# ----------------------------------------------------------------------------- ACN fixtures
def _acn_item(**over):
    item = {
        "_id": "x", "clusterID": "0039", "connectionTime": "Mon, 06 Jan 2020 16:00:00 GMT",
        "disconnectTime": "Mon, 06 Jan 2020 23:30:00 GMT", "doneChargingTime": None, "kWhDelivered": 9.5,
        "sessionID": "s1", "siteID": "0002", "spaceID": "CA-1", "stationID": "st-1",
        "timezone": "America/Los_Angeles", "userID": None, "userInputs": None,
    }
    item.update(over)
    return item


def _write_json(tmp_path, doc, name="acn.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return p


def test_acn_fixture_null_fields_and_last_request(tmp_path):
    req = [{"kWhRequested": 10.0, "userID": 1}, {"kWhRequested": 24.5, "userID": 1}]
    p = _write_json(tmp_path, {"_meta": {}, "_items": [
        _acn_item(sessionID="b", connectionTime="Mon, 06 Jan 2020 18:00:00 GMT", userInputs=req,
                  doneChargingTime="Mon, 06 Jan 2020 20:00:00 GMT"),
        _acn_item(sessionID="a"),
    ]})
    df = load_acn_sessions(p)
    assert list(df["session_id"]) == ["a", "b"]  # sorted by arrival
    assert np.isnan(df["kwh_requested"].iloc[0]) and df["kwh_requested"].iloc[1] == 24.5
    assert pd.isna(df["done_charging"].iloc[0])
    assert df["arrival"].iloc[0] == pd.Timestamp("2020-01-06 08:00", tz="America/Los_Angeles")


@pytest.mark.parametrize(
    "content, match",
    [
        ("", "empty"),
        ("[1, 2]", "wrong JSON shape"),
        ('{"_meta": {}, "items": []}', "wrong JSON shape"),
        ('{"_meta": {}, "_items": []}', "no charging sessions"),
        ('{"_items": [', "not valid JSON"),
    ],
)
def test_acn_malformed_files(tmp_path, content, match):
    p = _write_json(tmp_path, content, name="bad_acn.json")
    with pytest.raises(ValueError, match=match) as err:
        load_acn_sessions(p)
    assert "bad_acn.json" in str(err.value)


def test_acn_missing_field_and_bad_date(tmp_path):
    item = _acn_item()
    del item["connectionTime"]
    p = _write_json(tmp_path, {"_items": [_acn_item(), item]}, name="missing.json")
    with pytest.raises(ValueError, match=r"missing\.json.*_items\[1\].*connectionTime"):
        load_acn_sessions(p)
    p = _write_json(tmp_path, {"_items": [_acn_item(disconnectTime="2020-01-06 23:30")]}, name="date.json")
    with pytest.raises(ValueError, match=r"date\.json.*disconnectTime"):
        load_acn_sessions(p)
    p = _write_json(tmp_path, {"_items": [_acn_item(kWhDelivered="lots")]}, name="kwh.json")
    with pytest.raises(ValueError, match=r"kwh\.json.*kWhDelivered"):
        load_acn_sessions(p)
    p = _write_json(tmp_path, {"_items": [_acn_item(disconnectTime="Mon, 06 Jan 2020 15:00:00 GMT")]}, name="o.json")
    with pytest.raises(ValueError, match=r"o\.json.*not after"):
        load_acn_sessions(p)
    with pytest.raises(ValueError, match="does not exist"):
        load_acn_sessions(tmp_path / "absent.json")
    req = [{"kWhRequested": -4.0, "userID": 1}]
    p = _write_json(tmp_path, {"_items": [_acn_item(), _acn_item(sessionID="neg", userInputs=req)]}, name="neg.json")
    with pytest.raises(ValueError, match=r"neg\.json: _items\[1\] \(sessionID 'neg'\) userInputs\[-1\]\.kWhRequested must be >= 0 kWh"):
        load_acn_sessions(p)


# ----------------------------------------------------------------------------- AEMO fixtures
HEADER = "REGION,SETTLEMENTDATE,TOTALDEMAND,RRP,PERIODTYPE\n"


def test_aemo_fixture_30min(tmp_path):
    p = tmp_path / "PRICE_AND_DEMAND_201801_NSW1.csv"
    p.write_text(HEADER + "NSW1,2018/01/01 00:30:00,7000,80.5,TRADE\nNSW1,2018/01/01 01:00:00,6900,-20.25,TRADE\n")
    s = load_aemo_prices(p)
    assert s.attrs["interval_h"] == 0.5
    assert list(s.index) == [pd.Timestamp("2018-01-01 00:00", tz="Etc/GMT-10"),
                             pd.Timestamp("2018-01-01 00:30", tz="Etc/GMT-10")]
    assert list(s) == [80.5, -20.25]


@pytest.mark.parametrize(
    "content, match",
    [
        ("", "empty"),
        ("REGION,SETTLEMENTDATE,TOTALDEMAND,PERIODTYPE\nVIC1,2024/01/01 00:05:00,1,TRADE\n", r"missing column.*RRP"),
        (HEADER + "VIC1,2024/01/01 00:05:00,1,5.0,TRADE\nVIC1,01-01-2024 00:10,1,5.0,TRADE\n", r"line 3.*SETTLEMENTDATE"),
        (HEADER + "VIC1,2024/01/01 00:05:00,1,abc,TRADE\n", r"line 2.*RRP"),
        (HEADER, "no data rows"),
        (HEADER + "VIC1,2024/01/01 00:05:00,1,5,TRADE\nVIC1,2024/01/01 00:10:00,1,5,TRADE\n"
         "VIC1,2024/01/01 00:20:00,1,5,TRADE\n", r"line 4.*regular"),
        (HEADER + "VIC1,2024/01/01 00:05:00,1,5,TRADE\nNSW1,2024/01/01 00:10:00,1,5,TRADE\n", "mixes NEM regions"),
    ],
)
def test_aemo_malformed(tmp_path, content, match):
    p = tmp_path / "bad_aemo.csv"
    p.write_text(content)
    with pytest.raises(ValueError, match=match) as err:
        load_aemo_prices(p)
    assert "bad_aemo.csv" in str(err.value)


# ----------------------------------------------------------------------------- Elia fixtures
def test_elia_fixture_old_national_headers(tmp_path):
    p = tmp_path / "SolarForecast_Belgium_2021.csv"
    p.write_text("DateTime,Measured & upscaled [MW],Most recent forecast [MW],Monitored Capacity [MWp]\n"
                 "01/06/2021 12:00,3000.0,2900,6000\n01/06/2021 12:15,3300.0,3000,6000\n")
    s = load_elia_solar(p)
    assert list(s) == [0.5, 0.55]
    assert s.index[0] == pd.Timestamp("2021-06-01 12:00", tz="Europe/Brussels")


def test_elia_fixture_current_export_newest_first(tmp_path):
    p = tmp_path / "ods032.csv"
    p.write_bytes("\ufeffDatetime;Resolution code;Measured & Upscaled;Monitored capacity\n"
                  "2025-10-01T12:15:00+02:00;PT15M;100;1000\n2025-10-01T12:00:00+02:00;PT15M;50;1000\n".encode())
    s = load_elia_solar(p)
    assert list(s) == [0.05, 0.1] and s.index.is_monotonic_increasing


@pytest.mark.parametrize(
    "content, match",
    [
        ("", "empty"),
        ("Datetime;Measured & Upscaled\n2025-10-01T12:00:00+02:00;5\n", r"missing column.*monitored capacity"),
        ("Datetime;Measured & Upscaled;Monitored capacity\nyesterday noon;5;10\n", r"line 2.*Datetime"),
        ("Datetime;Measured & Upscaled;Monitored capacity\n2025-10-01T12:00:00+02:00;;10\n", r"line 2.*Measured"),
        ("Datetime;Measured & Upscaled;Monitored capacity\n2025-10-01T12:00:00+02:00;5;0\n", r"line 2.*capacity"),
        ("Datetime;Measured & Upscaled;Monitored capacity\n", "no data rows"),
    ],
)
def test_elia_malformed(tmp_path, content, match):
    p = tmp_path / "bad_elia.csv"
    p.write_text(content)
    with pytest.raises(ValueError, match=match) as err:
        load_elia_solar(p)
    assert "bad_elia.csv" in str(err.value)
