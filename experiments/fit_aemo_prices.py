"""Fit the embedded wholesale-price day profile to an AEMO price-and-demand CSV.

Writes ``evsafe/data/params/aemo_prices.json`` (read by ``evsafe.data.WholesalePriceModel``):
per hour of day (NEM time, interval start) the quantiles of the hourly mean RRP
(AUD/MWh) at ``QUANTILE_LEVELS``, the hourly mean and standard deviation (for the
record), the share of negative hours, and the lag-1 autocorrelation of normal scores.

Usage::

    python experiments/fit_aemo_prices.py [--aemo ../shared/data/aemo/PRICE_AND_DEMAND_202401_VIC1.csv]
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
from pathlib import Path

import numpy as np
from scipy.special import ndtri

from evsafe.data.aemo import load_aemo_prices
from evsafe.data.price_model import QUANTILE_LEVELS, WholesalePriceModel

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_AEMO = ROOT.parent / "shared" / "data" / "aemo" / "PRICE_AND_DEMAND_202401_VIC1.csv"
OUT = ROOT / "evsafe" / "data" / "params" / "aemo_prices.json"


def hourly_matrix(rrp) -> tuple[np.ndarray, list[str]]:
    """Hourly mean price per complete NEM day: shape (n_days, 24), AUD/MWh."""
    hourly = rrp.resample("1h").mean()
    per_day = {}
    for day, s in hourly.groupby(hourly.index.date):
        if len(s) == 24 and s.notna().all():
            per_day[day] = s.to_numpy()
    days = sorted(per_day)
    return np.stack([per_day[d] for d in days]), [d.isoformat() for d in days]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aemo", type=Path, default=DEFAULT_AEMO)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    rrp = load_aemo_prices(args.aemo)
    x, days = hourly_matrix(rrp)
    q = np.quantile(x, QUANTILE_LEVELS, axis=0).T  # (24, L)
    # Normal scores: rank within the hour of day -> Phi^-1(rank / (n + 1)).
    n = x.shape[0]
    ranks = x.argsort(axis=0).argsort(axis=0) + 1
    z = ndtri(ranks / (n + 1)).reshape(-1)  # chronological order: day-major, hour-minor
    rho = float(np.corrcoef(z[:-1], z[1:])[0, 1])
    doc = {
        "model": "evsafe.data.price_model.WholesalePriceModel",
        "source": f"AEMO aggregated price and demand data, region {rrp.attrs.get('region')}, RRP (AUD/MWh, ex-GST)",
        "source_file": args.aemo.name,
        "source_sha256_16": hashlib.sha256(args.aemo.read_bytes()).hexdigest()[:16],
        "span_nem_time": {"start": days[0], "end": days[-1], "n_days": n},
        "interval_h": rrp.attrs["interval_h"],
        "fitted_on": dt.date.today().isoformat(),
        "script": "experiments/fit_aemo_prices.py",
        "quantile_levels": list(QUANTILE_LEVELS),
        "hourly_quantiles_aud_per_mwh": q.round(4).tolist(),
        "hourly_mean_aud_per_mwh": x.mean(axis=0).round(4).tolist(),
        "hourly_std_aud_per_mwh": x.std(axis=0, ddof=1).round(4).tolist(),
        "hourly_negative_share": (x < 0).mean(axis=0).round(4).tolist(),
        "rho": rho,
    }
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    WholesalePriceModel.from_json(args.out)  # validate what was written
    print(f"wrote {args.out}: {n} days {days[0]} .. {days[-1]}, rho {rho:.3f}")
    print("hour  median  mean  std  neg-share")
    for h in range(24):
        print(f"{h:4d} {q[h, 4]:7.2f} {x[:, h].mean():7.2f} {x[:, h].std(ddof=1):7.2f} {(x[:, h] < 0).mean():.2f}")


if __name__ == "__main__":
    main()
