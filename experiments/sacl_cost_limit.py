"""SACL of Table I at another budget: the sweep's own run code (``evsafe.reproduce.run_one``:
train with model selection on the validation days, judge on the 15 test days under exact AC,
and again behind the safety filter) with ``algos.sacl.cost_limit_fraction`` changed.

    python experiments/sacl_cost_limit.py OUT --fraction 0.05 --seeds 0,1,2,3,4

Writes ``OUT/runs/sacl_seed<k>_beta0.5/`` and one ``OUT/row_<run>.csv`` per run (the columns of
the sweep's ``runs.csv``), then ``OUT/sacl_cost_limit_fraction_<f>.csv`` with all rows, and
prints mean ± sample std. Resumes unfinished runs. About 6 min per run on one core.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import pandas as pd

from evsafe.reproduce import run_one, sweep_specs
from evsafe.training.config import ExperimentConfig, with_overrides


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--fraction", type=float, default=0.05, help="cost_limit_fraction (built-in: 0.05 since 2026-12-15; 0.1 before)")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    base = with_overrides(ExperimentConfig(), algo_params={"sacl": {"cost_limit_fraction": args.fraction}})
    specs = [s for s in sweep_specs(base, max(seeds) + 1, False, args.out, 0, evaluate_filtered=True)
             if s.algo == "sacl" and s.seed in seeds]
    for spec in specs:
        row = run_one(spec)
        with open(args.out / f"row_{spec.name}.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            writer.writeheader()
            writer.writerow(row)
        print(f"{spec.name}: {row['cost_aud']:.1f} AUD, AC VVN {row['vvn']:.0f}, lambda {row['final_lambda']:.3f}", flush=True)
    rows = pd.concat([pd.read_csv(args.out / f"row_{spec.name}.csv") for spec in specs])
    rows.to_csv(args.out / f"sacl_cost_limit_fraction_{args.fraction:g}.csv", index=False)
    for col in ("cost_aud", "vvn", "vva_pu", "cost_aud_filtered", "vvn_filtered", "final_lambda"):
        std = rows[col].std(ddof=1) if len(rows) > 1 else 0.0
        print(f"{col}: {rows[col].mean():.3f} ± {std:.3f}")


if __name__ == "__main__":
    main()
