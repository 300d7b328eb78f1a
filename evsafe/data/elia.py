"""Loader for Elia (Belgian TSO) solar-PV generation data.

Two layouts are accepted:

* the current Open Data portal export (dataset ods032): ``;``-separated, UTF-8 with a
  byte-order mark, newest row first, columns ``Datetime`` (ISO-8601 with offset),
  ``Measured & Upscaled`` (MW) and ``Monitored capacity`` (MWp), among others;
* the older elia.be national download: columns ``DateTime``, ``Measured & upscaled [MW]``
  and ``Monitored Capacity [MWp]`` (``,`` or ``;`` separated). Timestamps without an
  offset are read as Europe/Brussels wall-clock time (ambiguous fall-back hour inferred
  from the row order).

Column names are matched case-insensitively after dropping a trailing unit in brackets.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data._io import read_text

#: Timezone of Elia's data (Belgium).
ELIA_TZ = "Europe/Brussels"

_COLUMNS = {"datetime": "datetime", "measured & upscaled": "measured_mw", "monitored capacity": "capacity_mwp"}


def _canonical(name: str) -> str:
    return re.sub(r"\s*\[[^\]]*\]\s*$", "", name.strip()).lower()


def _parse_times(text: pd.Series, path: Path) -> pd.Series:
    has_offset = text.str.contains(r"(?:[+-]\d\d:?\d\d|Z)$", regex=True)
    if has_offset.all():
        parsed = pd.to_datetime(text, utc=True, errors="coerce", format="ISO8601")
        bad = np.flatnonzero(parsed.isna().to_numpy())
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{path}: line {i + 2}: Datetime {text.iloc[i]!r} is not an ISO-8601 time")
        return parsed.dt.tz_convert(ELIA_TZ)
    if has_offset.any():
        i = int(np.flatnonzero(~has_offset.to_numpy())[0])
        raise ValueError(f"{path}: line {i + 2}: Datetime {text.iloc[i]!r} lacks the UTC offset other rows have")
    naive = None
    for fmt in ("ISO8601", "%d/%m/%Y %H:%M", "%d/%m/%Y %H:%M:%S"):
        attempt = pd.to_datetime(text, format=fmt, errors="coerce")
        if not attempt.isna().any():
            naive = attempt
            break
    if naive is None:
        attempt = pd.to_datetime(text, format="ISO8601", errors="coerce")
        i = int(np.flatnonzero(attempt.isna().to_numpy())[0])
        raise ValueError(
            f"{path}: line {i + 2}: Datetime {text.iloc[i]!r} is not a time "
            f"(expected ISO-8601 or DD/MM/YYYY HH:MM)"
        )
    order = np.argsort(naive.to_numpy(), kind="stable")
    local = pd.DatetimeIndex(naive.iloc[order]).tz_localize(ELIA_TZ, ambiguous="infer", nonexistent="raise")
    out = pd.Series(local, index=naive.index[order])
    return out.reindex(naive.index)


def load_elia_solar(path: str | Path) -> pd.Series:
    """Load Elia solar generation as per-unit of the monitored capacity.

    Args:
        path: Elia CSV in either layout described in the module docstring.

    Returns:
        ``solar_pu``: measured-and-upscaled generation divided by the monitored capacity
        (MW / MWp, dimensionless, typically 0 ... 0.8), indexed by the interval start
        (tz-aware, Europe/Brussels), sorted oldest first. ``series.attrs["interval_h"]`` is
        the median interval, hours.

    Raises:
        ValueError: naming the file (and CSV line) when the file is absent, empty, lacks a
            required column, has an unparsable time or number, a blank value, a
            non-positive capacity, or a repeated time.
    """
    path, text = read_text(path, what="Elia solar CSV", encoding="utf-8-sig")
    header = text.splitlines()[0]
    sep = ";" if header.count(";") > header.count(",") else ","
    try:
        raw = pd.read_csv(io.StringIO(text), sep=sep, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise ValueError(f"{path}: not a readable CSV ({err})") from err
    by_canon = {_canonical(c): c for c in raw.columns}
    missing = [name for name in ("datetime", "measured & upscaled", "monitored capacity") if name not in by_canon]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {missing} (expected 'Datetime', 'Measured & Upscaled', "
            f"'Monitored capacity', optionally with units in brackets); found {list(raw.columns)}"
        )
    if raw.empty:
        raise ValueError(f"{path}: no data rows under the header")
    times = _parse_times(raw[by_canon["datetime"]].str.strip(), path)
    values = {}
    for canon, key in (("measured & upscaled", "measured_mw"), ("monitored capacity", "capacity_mwp")):
        col = by_canon[canon]
        num = pd.to_numeric(raw[col].str.strip(), errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(num))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{path}: line {i + 2}: {col!r} value {raw[col].iloc[i]!r} is not a finite number")
        values[key] = num
    bad = np.flatnonzero(values["capacity_mwp"] <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}: line {i + 2}: monitored capacity must be > 0 MWp, got {values['capacity_mwp'][i]}")
    bad = np.flatnonzero(values["measured_mw"] < 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{path}: line {i + 2}: measured generation must be >= 0 MW, got {values['measured_mw'][i]}")
    index = pd.DatetimeIndex(times, name="interval_start")
    dup = np.flatnonzero(index.duplicated())
    if dup.size:
        i = int(dup[0])
        raise ValueError(f"{path}: line {i + 2}: time {raw[by_canon['datetime']].iloc[i]!r} is repeated")
    series = pd.Series(values["measured_mw"] / values["capacity_mwp"], index=index, name="solar_pu").sort_index()
    if len(series) >= 2:
        series.attrs["interval_h"] = float(np.median(np.diff(series.index.asi8)) / 3.6e12)
    else:
        series.attrs["interval_h"] = 0.25
    series.attrs["source"] = str(path)
    return series
