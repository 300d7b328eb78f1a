"""Every learner of a Table I sweep behind the safety filter in its voltage-first mode.

    python experiments/eval_voltage_first.py RESULTS_DIR [--workers 2]

For each run folder ``RESULTS_DIR/runs/<algo>_seed<k>_beta0.5[_filter]`` the run's selected model
(``model.zip``) is judged on the 15 test days under exact AC behind the voltage safety filter with
``protect_demand: false`` (voltage before demand: the filter may cut a charger below the least
power that still meets its EV's target; docs/safety.md), the run's other filter settings
unchanged. Writes ``RESULTS_DIR/voltage_first.csv`` (one row per run: cost AUD, unmet kWh, AC
VVN, AC VVA p.u., filtered steps), each run's tables to ``<run>/evaluation/ac_filter_voltage_first/``,
and prints mean ± sample std per (algo, trained behind the filter). The default mode (demand first) is in the sweep's own ``runs.csv``.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any


def evaluate_voltage_first(run_dir: str) -> dict[str, Any]:
    from evsafe.training.config import load_config
    from evsafe.training.evaluate import evaluate_run

    run = Path(run_dir)
    config = load_config(run / "config.yaml")
    flt = config.safety_filter.replace(protect_demand=False)
    result, _ = evaluate_run(run, voltage_model="ac", safety_filter=flt,
                             out_dir=run / "evaluation" / "ac_filter_voltage_first")
    tot = result.totals
    return {"run": run.name, "algo": config.algo, "seed": config.seed,
            "trained_behind_filter": config.safety_filter.enabled,
            "cost_aud": round(float(tot["cost_aud"]), 2), "unfinished_kwh": round(float(tot["unfinished_kwh"]), 2),
            "vvn": int(tot["vvn"]), "vva_pu": round(float(tot["vva_pu"]), 5),
            "filter_steps": int(tot.get("filter_steps", 0))}


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from evsafe.sweep import map_runs

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", help="a results folder of evsafe reproduce (with runs/); a smoke run takes one "
                                   "of a reproduce --quick on a small config")
    p.add_argument("--workers", type=int, default=2, help="parallel evaluations (processes)")
    args = p.parse_args(argv)
    root = Path(args.results)
    runs = sorted(str(d) for d in (root / "runs").glob("*_beta0.5*") if (d / "model.zip").exists())
    if not runs:
        raise SystemExit(f"{root / 'runs'}: no run folders with model.zip at beta 0.5")
    rows = map_runs(evaluate_voltage_first, runs, workers=args.workers)
    with open(root / "voltage_first.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    groups: dict[tuple[str, bool], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["algo"], row["trained_behind_filter"]), []).append(row)
    for (algo, trained), group in sorted(groups.items()):
        def ms(key: str, group=group) -> str:
            v = np.array([r[key] for r in group], dtype=float)
            return f"{v.mean():.1f} ± {v.std(ddof=1) if len(v) > 1 else 0.0:.1f}"
        print(f"{algo}{' (filtered training)' if trained else ''}+filter voltage-first, {len(group)} seeds: "
              f"cost {ms('cost_aud')} AUD, unmet {ms('unfinished_kwh')} kWh, AC VVN {ms('vvn')}, "
              f"VVA {ms('vva_pu')} p.u.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
