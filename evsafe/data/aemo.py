"""Loader for AEMO NEM "Aggregated price and demand data" monthly files.

``PRICE_AND_DEMAND_YYYYMM_REGION.csv`` has the columns
``REGION,SETTLEMENTDATE,TOTALDEMAND,RRP,PERIODTYPE``. ``SETTLEMENTDATE`` is the END of
the dispatch interval (5 min since 2021-10-01, 30 min before) in NEM time, which is
AEST = UTC+10 all year (no daylight saving). ``RRP`` is the regional reference price in
AUD/MWh (ex-GST); negative prices and cap-level spikes are real and are kept.
"""

from __future__ import annotations

import io
from datetime import timedelta, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data._io import read_text

#: NEM time: UTC+10 fixed offset (AEMO does not observe daylight saving).
NEM_TZ = timezone(timedelta(hours=10), name="NEM")

_DATE_FORMAT = "%Y/%m/%d %H:%M:%S"
_REQUIRED = ("SETTLEMENTDATE", "RRP")


def load_aemo_prices(path: str | Path) -> pd.Series:
    """Load the regional reference price of one AEMO price-and-demand CSV.

    Args:
        path: an AEMO ``PRICE_AND_DEMAND_YYYYMM_REGION.csv`` (5-min or 30-min intervals).

    Returns:
        ``rrp_aud_per_mwh``: price in AUD/MWh, indexed by the interval START (tz-aware,
        NEM time UTC+10), sorted. ``series.attrs["interval_h"]`` is the interval length in
        hours and ``series.attrs["region"]`` the NEM region (e.g. ``"VIC1"``) when given.

    Raises:
        ValueError: naming the file (and CSV line) when the file is absent, empty, lacks
            ``SETTLEMENTDATE``/``RRP``, has an unparsable date or price, mixes regions,
            repeats a time, or has irregular intervals.
    """
    path, text = read_text(path, what="AEMO price-and-demand CSV", encoding="utf-8-sig")
    try:
        raw = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise ValueError(f"{path}: not a readable CSV ({err})") from err
    raw.columns = [c.strip() for c in raw.columns]
    missing = [c for c in _REQUIRED if c not in raw.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; found {list(raw.columns)}")
    if raw.empty:
        raise ValueError(f"{path}: no data rows under the header")
    # CSV line number of data row i is i + 2 (line 1 is the header).
    end = pd.to_datetime(raw["SETTLEMENTDATE"].str.strip(), format=_DATE_FORMAT, errors="coerce")
    bad = np.flatnonzero(end.isna().to_numpy())
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{path}: line {i + 2}: SETTLEMENTDATE {raw['SETTLEMENTDATE'].iloc[i]!r} is not "
            f"'YYYY/MM/DD HH:MM:SS'"
        )
    price = pd.to_numeric(raw["RRP"].str.strip(), errors="coerce")
    bad = np.flatnonzero(~np.isfinite(price.to_numpy(dtype=float)))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}: line {i + 2}: RRP {raw['RRP'].iloc[i]!r} is not a finite number (AUD/MWh)")
    region = None
    if "REGION" in raw.columns:
        regions = sorted(set(raw["REGION"].str.strip()))
        if len(regions) != 1:
            raise ValueError(f"{path}: file mixes NEM regions {regions}; load one region per file")
        region = regions[0]

    order = np.argsort(end.to_numpy(), kind="stable")
    end_sorted = end.iloc[order]
    step = end_sorted.diff().iloc[1:]
    if (step <= pd.Timedelta(0)).any():
        i = int(order[1:][np.flatnonzero((step <= pd.Timedelta(0)).to_numpy())[0]])
        raise ValueError(f"{path}: line {i + 2}: SETTLEMENTDATE {raw['SETTLEMENTDATE'].iloc[i]!r} is repeated")
    if len(end_sorted) >= 2:
        interval = step.mode().iloc[0]
        irregular = np.flatnonzero((step != interval).to_numpy())
        if irregular.size:
            i = int(order[1:][irregular[0]])
            raise ValueError(
                f"{path}: line {i + 2}: SETTLEMENTDATE {raw['SETTLEMENTDATE'].iloc[i]!r} breaks the "
                f"regular {interval} interval (gap or mixed 5/30-min data)"
            )
    else:
        # One row: AEMO files are 5-min since 2021-10-01 (the 5-minute settlement rule).
        first = end_sorted.iloc[0]
        interval = pd.Timedelta(minutes=5 if first > pd.Timestamp("2021-10-01") else 30)
    start = (end_sorted - interval).dt.tz_localize(NEM_TZ)
    series = pd.Series(
        price.iloc[order].to_numpy(dtype=np.float64),
        index=pd.DatetimeIndex(start, name="interval_start"),
        name="rrp_aud_per_mwh",
    )
    series.attrs["interval_h"] = interval / pd.Timedelta(hours=1)
    series.attrs["region"] = region
    series.attrs["source"] = str(path)
    return series
