"""Fit the embedded EV-session generator to a Caltech ACN-Data download.

Writes ``evsafe/data/params/acn_sessions.json`` (read by ``evsafe.data.SessionModel``):
per day type (weekday / weekend) the sessions per EVSE-day and their day-to-day
over-dispersion, the arrival-hour histogram, and per 6-hour arrival period the bivariate
log-normal of (stay hours, demand kWh). Demand = ``kwh_requested`` where given, else
``kwh_delivered``. The default span, 2020-01-01 ... 2020-02-29, is the pre-COVID part of
the 2020 Caltech sample (sessions collapse from mid-March 2020).

Usage::

    python experiments/fit_acn_sessions.py \
        [--acn ../shared/data/acn/caltech_acndata_sessions_2020.json] [--start 2020-01-01] [--end 2020-02-29]
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data.acn import load_acn_sessions
from evsafe.data.battery import BatteryConfig
from evsafe.data.session_model import MIN_PERIOD_SESSIONS, PERIOD_EDGES_H, SessionModel

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ACN = ROOT.parent / "shared" / "data" / "acn" / "caltech_acndata_sessions_2020.json"
OUT = ROOT / "evsafe" / "data" / "params" / "acn_sessions.json"


def _lognormal_stats(stay_h: np.ndarray, kwh: np.ndarray) -> dict:
    ls, lk = np.log(stay_h), np.log(kwh)
    return {
        "n": int(ls.size),
        "log_stay_h_mean": float(ls.mean()),
        "log_stay_h_std": float(ls.std(ddof=1)),
        "log_kwh_mean": float(lk.mean()),
        "log_kwh_std": float(lk.std(ddof=1)),
        "corr": float(np.corrcoef(ls, lk)[0, 1]),
    }


def fit(frame: pd.DataFrame, start: dt.date, end: dt.date) -> dict:
    local_day = frame["arrival"].dt.date
    sel = frame[(local_day >= start) & (local_day <= end)].copy()
    if sel.empty:
        raise ValueError(f"no ACN sessions between {start} and {end}")
    n_evse = int(sel["station_id"].nunique())
    sel["day"] = sel["arrival"].dt.date
    sel["arrival_h"] = sel["arrival"].dt.hour + sel["arrival"].dt.minute / 60 + sel["arrival"].dt.second / 3600
    sel["stay_h"] = (sel["departure"] - sel["arrival"]).dt.total_seconds() / 3600
    sel["demand_kwh"] = sel["kwh_requested"].where(sel["kwh_requested"].notna(), sel["kwh_delivered"])
    days = pd.date_range(start, end, freq="D").date
    counts = sel.groupby("day").size().reindex(days, fill_value=0)
    out = {}
    for name, weekend in (("weekday", False), ("weekend", True)):
        type_days = [d for d in days if (d.weekday() >= 5) == weekend]
        c = counts.loc[type_days].to_numpy(dtype=float)
        m, v = float(c.mean()), float(c.var(ddof=1))
        sub = sel[[(d.weekday() >= 5) == weekend for d in sel["day"]]]
        hist = np.bincount(sub["arrival_h"].astype(int).clip(0, 23), minlength=24).astype(float)
        pooled = _lognormal_stats(sub["stay_h"].to_numpy(), sub["demand_kwh"].to_numpy())
        periods = []
        for a, b in zip(PERIOD_EDGES_H[:-1], PERIOD_EDGES_H[1:], strict=True):
            s = sub[(sub["arrival_h"] >= a) & (sub["arrival_h"] < b)]
            if len(s) >= MIN_PERIOD_SESSIONS:
                stats = {**_lognormal_stats(s["stay_h"].to_numpy(), s["demand_kwh"].to_numpy()), "pooled": False}
            else:
                stats = {**pooled, "n": int(len(s)), "pooled": True}
            periods.append({"start_h": a, "end_h": b, **stats})
        out[name] = {
            "n_days": len(type_days),
            "n_sessions": int(len(sub)),
            "sessions_per_evse_day": m / n_evse,
            "site_daily_sessions_mean": m,
            "site_daily_sessions_var": v,
            "daily_intensity_gamma_shape": (m * m / (v - m)) if v > m else None,
            "arrival_hour_pmf": (hist / hist.sum()).tolist(),
            "periods": periods,
        }
    return {"n_sessions": int(len(sel)), "n_evse": n_evse, "day_types": out, "_sel": sel}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--acn", type=Path, default=DEFAULT_ACN)
    ap.add_argument("--start", type=dt.date.fromisoformat, default=dt.date(2020, 1, 1))
    ap.add_argument("--end", type=dt.date.fromisoformat, default=dt.date(2020, 2, 29))
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    frame = load_acn_sessions(args.acn)
    result = fit(frame, args.start, args.end)
    sel = result.pop("_sel")
    doc = {
        "model": "evsafe.data.session_model.SessionModel",
        "source": "Caltech ACN-Data (Lee, Li, Low, e-Energy 2019), site caltech, https://ev.caltech.edu/dataset",
        "source_file": args.acn.name,
        "source_sha256_16": hashlib.sha256(args.acn.read_bytes()).hexdigest()[:16],
        "span_local": {"start": args.start.isoformat(), "end": args.end.isoformat()},
        "timezone": str(frame["arrival"].dt.tz),
        "fitted_on": dt.date.today().isoformat(),
        "script": "experiments/fit_acn_sessions.py",
        "energy_definition": "kwh_requested (last userInputs entry) where given, else kwh_delivered; uncapped",
        "period_edges_h": list(PERIOD_EDGES_H),
        **result,
    }
    SessionModel.from_dict(doc, source="fit result")  # validate before writing
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")

    cap = BatteryConfig()
    window = cap.e_max_kwh - cap.e_min_kwh
    print(f"wrote {args.out}")
    print(f"span {args.start} .. {args.end}: {result['n_sessions']} sessions on {result['n_evse']} EVSEs")
    for name, d in result["day_types"].items():
        print(f"  {name}: {d['n_days']} days, {d['n_sessions']} sessions, {d['site_daily_sessions_mean']:.2f} "
              f"+- {np.sqrt(d['site_daily_sessions_var']):.2f} per day, {d['sessions_per_evse_day']:.3f} per EVSE-day, "
              f"gamma shape {d['daily_intensity_gamma_shape']}")
    demand = sel["kwh_requested"].where(sel["kwh_requested"].notna(), sel["kwh_delivered"])
    print(f"  demand kWh: median {demand.median():.2f}, mean {demand.mean():.2f}, "
          f"share with kwh_requested {sel['kwh_requested'].notna().mean():.3f}, "
          f"share above the {window:.0f} kWh battery window {(demand > window).mean():.4f}")
    stay = (sel["departure"] - sel["arrival"]).dt.total_seconds() / 3600
    print(f"  stay h: median {stay.median():.2f}, share past local midnight "
          f"{(sel['departure'].dt.date != sel['arrival'].dt.date).mean():.4f}")


if __name__ == "__main__":
    main()
