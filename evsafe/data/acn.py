"""Loader for Caltech ACN-Data EV charging sessions (Lee, Li, Low, e-Energy 2019).

ACN-Data web-interface / API downloads are JSON documents ``{"_meta": {...}, "_items": [...]}``
with one item per charging session. Times are RFC-1123 strings in GMT
(``"Wed, 01 Jan 2020 18:10:34 GMT"``); each item names its site's IANA ``timezone``.
``userInputs`` is ``null`` for unclaimed sessions, otherwise a list of the driver's
(possibly repeated) requests; the last one is the request in force.
"""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data._io import read_text

#: Columns of the frame returned by :func:`load_acn_sessions`, in order.
ACN_COLUMNS: tuple[str, ...] = (
    "session_id",
    "station_id",
    "site_id",
    "arrival",
    "departure",
    "done_charging",
    "kwh_delivered",
    "kwh_requested",
)

_REQUIRED_ITEM_KEYS = ("sessionID", "stationID", "connectionTime", "disconnectTime", "kWhDelivered", "timezone")
_RFC1123 = "%a, %d %b %Y %H:%M:%S GMT"


def _parse_gmt(value: object, path: Path, index: int, key: str) -> datetime:
    if not isinstance(value, str):
        raise ValueError(f"{path}: _items[{index}].{key} must be an RFC-1123 GMT string, got {value!r}")
    try:
        return datetime.strptime(value, _RFC1123).replace(tzinfo=timezone.utc)
    except ValueError as err:
        raise ValueError(
            f"{path}: _items[{index}].{key} = {value!r} is not an RFC-1123 GMT time "
            f"like 'Wed, 01 Jan 2020 18:10:34 GMT'"
        ) from err


def _number(value: object, path: Path, index: int, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: _items[{index}].{key} must be a finite number, got {value!r}")
    return float(value)


def load_acn_sessions(path: str | Path) -> pd.DataFrame:
    """Load an ACN-Data sessions JSON download.

    Args:
        path: ``{"_meta": ..., "_items": [...]}`` JSON file.

    Returns:
        One row per session, sorted by arrival, columns :data:`ACN_COLUMNS`:
        ``session_id``, ``station_id``, ``site_id`` (str); ``arrival``, ``departure``
        (connection / disconnection, timezone-aware in the site's timezone);
        ``done_charging`` (same, ``NaT`` where the file has ``null``); ``kwh_delivered``
        (energy metered by the charger, kWh); ``kwh_requested`` (the driver's last request
        in ``userInputs``, kWh; ``NaN`` where the session has no ``userInputs``).

    Raises:
        ValueError: naming the file (and the item and field) when the file is absent, empty,
            not JSON, not of the ``{"_items": [...]}`` shape, has no sessions, lacks a field,
            has an unparsable time, a non-numeric energy, a departure not after arrival,
            or mixes timezones.
    """
    path, text = read_text(path, what="ACN-Data sessions JSON")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("_items"), list):
        raise ValueError(
            f"{path}: wrong JSON shape, expected an ACN-Data download "
            f'{{"_meta": {{...}}, "_items": [...]}}, got {type(doc).__name__}'
            + (f" with keys {sorted(doc)[:5]}" if isinstance(doc, dict) else "")
        )
    items = doc["_items"]
    if not items:
        raise ValueError(f"{path}: '_items' is empty (no charging sessions)")

    rows = []
    tz_names: set[str] = set()
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ValueError(f"{path}: _items[{i}] must be an object, got {type(item).__name__}")
        missing = [k for k in _REQUIRED_ITEM_KEYS if k not in item]
        if missing:
            raise ValueError(f"{path}: _items[{i}] lacks field(s) {missing}")
        arrival = _parse_gmt(item["connectionTime"], path, i, "connectionTime")
        departure = _parse_gmt(item["disconnectTime"], path, i, "disconnectTime")
        if departure <= arrival:
            raise ValueError(
                f"{path}: _items[{i}] (sessionID {item['sessionID']!r}) disconnectTime "
                f"{item['disconnectTime']!r} is not after connectionTime {item['connectionTime']!r}"
            )
        done = item.get("doneChargingTime")
        done_t = None if done is None else _parse_gmt(done, path, i, "doneChargingTime")
        delivered = _number(item["kWhDelivered"], path, i, "kWhDelivered")
        if delivered < 0:
            raise ValueError(f"{path}: _items[{i}] (sessionID {item['sessionID']!r}) kWhDelivered must be >= 0 kWh, "
                             f"got {delivered}")
        requested = math.nan
        inputs = item.get("userInputs")
        if inputs is not None:
            if not isinstance(inputs, list):
                raise ValueError(f"{path}: _items[{i}].userInputs must be null or a list, got {inputs!r}")
            if inputs:
                last = inputs[-1]
                if not isinstance(last, dict) or "kWhRequested" not in last:
                    raise ValueError(f"{path}: _items[{i}].userInputs[-1] lacks field 'kWhRequested'")
                requested = _number(last["kWhRequested"], path, i, "userInputs[-1].kWhRequested")
                if requested < 0:
                    raise ValueError(f"{path}: _items[{i}] (sessionID {item['sessionID']!r}) userInputs[-1].kWhRequested "
                                     f"must be >= 0 kWh, got {requested}")
        tz = item["timezone"]
        if not isinstance(tz, str):
            raise ValueError(f"{path}: _items[{i}].timezone must be an IANA name, got {tz!r}")
        tz_names.add(tz)
        rows.append(
            (str(item["sessionID"]), str(item["stationID"]), str(item.get("siteID", "")),
             arrival, departure, done_t, delivered, requested)
        )
    if len(tz_names) != 1:
        raise ValueError(f"{path}: sessions mix timezones {sorted(tz_names)}; load one site per file")
    (tz_name,) = tz_names
    frame = pd.DataFrame(rows, columns=list(ACN_COLUMNS))
    try:
        for col in ("arrival", "departure", "done_charging"):
            frame[col] = pd.to_datetime(frame[col], utc=True).dt.tz_convert(tz_name)
    except Exception as err:  # unknown timezone name
        raise ValueError(f"{path}: timezone {tz_name!r} is not a known IANA timezone ({err})") from err
    frame["kwh_delivered"] = frame["kwh_delivered"].astype(np.float64)
    frame["kwh_requested"] = frame["kwh_requested"].astype(np.float64)
    return frame.sort_values("arrival", kind="stable").reset_index(drop=True)
