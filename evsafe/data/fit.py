"""Fit the embedded default's parameter files to real data.

    python -m evsafe.data.fit acn  [--acn FILE] [--start 2020-01-01] [--end 2020-02-29] [--out FILE]
    python -m evsafe.data.fit aemo [--aemo FILE] [--out FILE]

``acn`` writes ``evsafe/data/params/acn_sessions.json`` (read by :class:`evsafe.data.SessionModel`)
from a Caltech ACN-Data sessions file: per day type (weekday / weekend) the sessions per EVSE-day and
their day-to-day over-dispersion, the arrival-hour histogram, and per 6-hour arrival period the
bivariate log-normal of (stay hours, demand kWh). Demand is ``kwh_requested`` where given, else
``kwh_delivered``. The default span, 2020-01-01 ... 2020-02-29, is the part of the 2020 Caltech
sample before sessions collapse in mid-March 2020.

``aemo`` writes ``evsafe/data/params/aemo_prices.json`` (read by
:class:`evsafe.data.WholesalePriceModel`) from an AEMO price-and-demand CSV: per hour of day (NEM
time, interval start) the quantiles of the hourly mean RRP (AUD/MWh) at
:data:`~evsafe.data.price_model.QUANTILE_LEVELS`, the hourly mean and standard deviation, the
share of negative hours, and the lag-1 autocorrelation of the normal scores.

The default inputs are the samples under ``../shared/data`` next to a source checkout; every
parameter file is validated by the class that reads it before it is written.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.special import ndtri

from evsafe.data.acn import load_acn_sessions
from evsafe.data.aemo import load_aemo_prices
from evsafe.data.battery import BatteryConfig
from evsafe.data.price_model import QUANTILE_LEVELS, WholesalePriceModel
from evsafe.data.session_model import MIN_PERIOD_SESSIONS, PERIOD_EDGES_H, SessionModel

PARAMS = Path(__file__).resolve().parent / "params"
#: ``../shared/data`` beside a source checkout (the repository root is two levels above this package)
SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
DEFAULT_ACN = SHARED_DATA / "acn" / "caltech_acndata_sessions_2020.json"
DEFAULT_AEMO = SHARED_DATA / "aemo" / "PRICE_AND_DEMAND_202401_VIC1.csv"


def _lognormal_stats(stay_h: np.ndarray, kwh: np.ndarray) -> dict:
    """Sample size, mean and std of log stay (h) and log demand (kWh), and their correlation."""
    ls, lk = np.log(stay_h), np.log(kwh)
    return {
        "n": int(ls.size),
        "log_stay_h_mean": float(ls.mean()),
        "log_stay_h_std": float(ls.std(ddof=1)),
        "log_kwh_mean": float(lk.mean()),
        "log_kwh_std": float(lk.std(ddof=1)),
        "corr": float(np.corrcoef(ls, lk)[0, 1]),
    }


def fit_sessions(frame: pd.DataFrame, start: dt.date, end: dt.date) -> tuple[dict, pd.DataFrame]:
    """The :class:`SessionModel` fields fitted to the sessions of ``frame`` (as
    :func:`evsafe.data.acn.load_acn_sessions` returns it) arriving on local days ``start ... end``,
    and the selected sessions (with ``day``, ``arrival_h``, ``stay_h`` and ``demand_kwh`` added)."""
    local_day = frame["arrival"].dt.date
    sel = frame[(local_day >= start) & (local_day <= end)].copy()
    if sel.empty:
        raise ValueError(f"no ACN sessions arrive between {start} and {end} (--start / --end)")
    n_evse = int(sel["station_id"].nunique())
    sel["day"] = sel["arrival"].dt.date
    sel["arrival_h"] = sel["arrival"].dt.hour + sel["arrival"].dt.minute / 60 + sel["arrival"].dt.second / 3600
    sel["stay_h"] = (sel["departure"] - sel["arrival"]).dt.total_seconds() / 3600
    sel["demand_kwh"] = sel["kwh_requested"].where(sel["kwh_requested"].notna(), sel["kwh_delivered"])
    days = pd.date_range(start, end, freq="D").date
    counts = sel.groupby("day").size().reindex(days, fill_value=0)
    day_types = {}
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
            else:  # too few sessions in the period: the day type's pooled fit, with the period's count
                stats = {**pooled, "n": int(len(s)), "pooled": True}
            periods.append({"start_h": a, "end_h": b, **stats})
        day_types[name] = {
            "n_days": len(type_days),
            "n_sessions": int(len(sub)),
            "sessions_per_evse_day": m / n_evse,
            "site_daily_sessions_mean": m,
            "site_daily_sessions_var": v,
            "daily_intensity_gamma_shape": (m * m / (v - m)) if v > m else None,
            "arrival_hour_pmf": (hist / hist.sum()).tolist(),
            "periods": periods,
        }
    return {"n_sessions": int(len(sel)), "n_evse": n_evse, "day_types": day_types}, sel


def hourly_matrix(rrp: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Hourly mean price per complete NEM day: shape ``(n_days, 24)``, AUD/MWh, and the days (ISO)."""
    hourly = rrp.resample("1h").mean()
    per_day = {}
    for day, s in hourly.groupby(hourly.index.date):
        if len(s) == 24 and s.notna().all():
            per_day[day] = s.to_numpy()
    if not per_day:
        raise ValueError("the AEMO file holds no complete day of 24 hourly prices")
    days = sorted(per_day)
    return np.stack([per_day[d] for d in days]), [d.isoformat() for d in days]


def _sha256_16(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _fit_acn(args: argparse.Namespace) -> None:
    frame = load_acn_sessions(args.acn)
    result, sel = fit_sessions(frame, args.start, args.end)
    doc = {
        "model": "evsafe.data.session_model.SessionModel",
        "source": "Caltech ACN-Data (Lee, Li, Low, e-Energy 2019), site caltech, https://ev.caltech.edu/dataset",
        "source_file": args.acn.name,
        "source_sha256_16": _sha256_16(args.acn),
        "span_local": {"start": args.start.isoformat(), "end": args.end.isoformat()},
        "timezone": str(frame["arrival"].dt.tz),
        "fitted_on": dt.date.today().isoformat(),
        "script": "python -m evsafe.data.fit acn",
        "energy_definition": "kwh_requested (last userInputs entry) where given, else kwh_delivered; uncapped",
        "period_edges_h": list(PERIOD_EDGES_H),
        **result,
    }
    SessionModel.from_dict(doc, source="fit result")  # validate before writing
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")

    battery = BatteryConfig()
    window = battery.e_max_kwh - battery.e_min_kwh
    print(f"wrote {args.out}")
    print(f"span {args.start} .. {args.end}: {result['n_sessions']} sessions on {result['n_evse']} EVSEs")
    for name, d in result["day_types"].items():
        print(f"  {name}: {d['n_days']} days, {d['n_sessions']} sessions, {d['site_daily_sessions_mean']:.2f} "
              f"+- {np.sqrt(d['site_daily_sessions_var']):.2f} per day, {d['sessions_per_evse_day']:.3f} per EVSE-day, "
              f"gamma shape {d['daily_intensity_gamma_shape']}")
    demand = sel["demand_kwh"]
    print(f"  demand kWh: median {demand.median():.2f}, mean {demand.mean():.2f}, "
          f"share with kwh_requested {sel['kwh_requested'].notna().mean():.3f}, "
          f"share above the {window:.0f} kWh battery window {(demand > window).mean():.4f}")
    print(f"  stay h: median {sel['stay_h'].median():.2f}, share past local midnight "
          f"{(sel['departure'].dt.date != sel['arrival'].dt.date).mean():.4f}")


def _fit_aemo(args: argparse.Namespace) -> None:
    rrp = load_aemo_prices(args.aemo)
    x, days = hourly_matrix(rrp)
    q = np.quantile(x, QUANTILE_LEVELS, axis=0).T  # (24, L)
    # normal scores: rank within the hour of day -> Phi^-1(rank / (n + 1))
    n = x.shape[0]
    ranks = x.argsort(axis=0).argsort(axis=0) + 1
    z = ndtri(ranks / (n + 1)).reshape(-1)  # chronological order: day-major, hour-minor
    rho = float(np.corrcoef(z[:-1], z[1:])[0, 1])
    doc = {
        "model": "evsafe.data.price_model.WholesalePriceModel",
        "source": f"AEMO aggregated price and demand data, region {rrp.attrs.get('region')}, RRP (AUD/MWh, ex-GST)",
        "source_file": args.aemo.name,
        "source_sha256_16": _sha256_16(args.aemo),
        "span_nem_time": {"start": days[0], "end": days[-1], "n_days": n},
        "interval_h": rrp.attrs["interval_h"],
        "fitted_on": dt.date.today().isoformat(),
        "script": "python -m evsafe.data.fit aemo",
        "quantile_levels": list(QUANTILE_LEVELS),
        "hourly_quantiles_aud_per_mwh": q.round(4).tolist(),
        "hourly_mean_aud_per_mwh": x.mean(axis=0).round(4).tolist(),
        "hourly_std_aud_per_mwh": x.std(axis=0, ddof=1).round(4).tolist(),
        "hourly_negative_share": (x < 0).mean(axis=0).round(4).tolist(),
        "rho": rho,
    }
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    WholesalePriceModel.from_json(args.out)  # validate what was written (the error names the file)
    print(f"wrote {args.out}: {n} days {days[0]} .. {days[-1]}, rho {rho:.3f}")
    print("hour  median  mean  std  neg-share")
    for h in range(24):
        print(f"{h:4d} {q[h, 4]:7.2f} {x[:, h].mean():7.2f} {x[:, h].std(ddof=1):7.2f} {(x[:, h] < 0).mean():.2f}")


def _existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is not a file")
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m evsafe.data.fit", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="source", required=True)
    acn = sub.add_parser("acn", help="fit the EV-session generator to a Caltech ACN-Data sessions file")
    acn.add_argument("--acn", type=_existing_file, default=str(DEFAULT_ACN), help="ACN-Data sessions JSON")
    acn.add_argument("--start", type=dt.date.fromisoformat, default=dt.date(2020, 1, 1), help="first local day")
    acn.add_argument("--end", type=dt.date.fromisoformat, default=dt.date(2020, 2, 29), help="last local day")
    acn.add_argument("--out", type=Path, default=PARAMS / "acn_sessions.json", help="parameter file to write")
    acn.set_defaults(run=_fit_acn)
    aemo = sub.add_parser("aemo", help="fit the wholesale-price day profile to an AEMO price-and-demand CSV")
    aemo.add_argument("--aemo", type=_existing_file, default=str(DEFAULT_AEMO), help="AEMO price-and-demand CSV")
    aemo.add_argument("--out", type=Path, default=PARAMS / "aemo_prices.json", help="parameter file to write")
    aemo.set_defaults(run=_fit_aemo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.run(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
