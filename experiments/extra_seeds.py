"""More seeds for Table I's learner rows, and how sure the SACL-against-SAC comparison is.

The sweep's own run code (``evsafe.reproduce.run_one``: the built-in settings of
experiments/table1.yaml, model selection on the validation days, the 15 test days judged under
exact AC, and again behind the safety filter) for seeds beyond the sweep's five, in a process pool:

    python experiments/extra_seeds.py OUT --sweep docs/results/table1_stressed --algos sacl,sac --seeds 5-9 --preset stressed
    python experiments/extra_seeds.py OUT --algos sacl --seeds 0-4 --cost-limit-fraction 0.1   # another SACL budget

Writes ``OUT/runs/<algo>_seed<k>_beta0.5/`` and one ``OUT/row_<run>.csv`` per run (the columns
of the sweep's ``runs.csv``; unfinished runs resume), then ``OUT/runs_all_seeds.csv``: these rows
with the sweep's rows at the base beta (``--sweep``: a folder written by ``evsafe reproduce``).
Prints each algorithm's mean ± sample std over all its seeds and, for every pair of algorithms,
the difference of the means with Welch's two-sided t-test p-value (scipy): a p-value above 0.05 says
the difference is inside the seed-to-seed spread. ``--cost-limit-fraction`` trains SACL with
another ``algos.sacl.cost_limit_fraction`` (built-in: 0.05 since 2026-12-15, 0.1 before); don't
join such rows with a sweep run at the built-in budget. About 6 min per run on one core.
``--config`` (an evsafe experiment YAML; default: the built-in ``ExperimentConfig()``) is the base
settings of the runs: pass the sweep's own ``--config`` when joining ``--sweep`` rows; a small
config makes a smoke run.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import pandas as pd
from scipy import stats

from evsafe.data.presets import PRESET_NAMES
from evsafe.reproduce import run_one, sweep_specs
from evsafe.sweep import map_runs
from evsafe.training.config import ALGOS, ExperimentConfig, load_config, with_overrides

METRICS = ("cost_aud", "vvn", "vva_pu", "unfinished_kwh", "cost_aud_filtered", "vvn_filtered", "final_lambda")


def _seeds(text: str) -> list[int]:
    if "-" in text:
        first, last = (int(v) for v in text.split("-"))
        return list(range(first, last + 1))
    return [int(s) for s in text.split(",")]


def _run(spec) -> dict:
    row = run_one(spec)
    with open(Path(spec.run_dir).parent.parent / f"row_{spec.name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(row))
        writer.writeheader()
        writer.writerow(row)
    return row


def compare(rows: pd.DataFrame) -> str:
    """Mean ± sample std per algorithm, and Welch's t-test for every pair, as text."""
    lines = []
    groups = {algo: frame for algo, frame in rows.groupby("algo", sort=False)}
    for algo, frame in groups.items():
        cells = ", ".join(f"{m} {frame[m].mean():.3f} ± {frame[m].std(ddof=1):.3f}" for m in METRICS
                          if m in frame and frame[m].notna().any())
        lines.append(f"{algo} ({len(frame)} seeds): {cells}")
    names = list(groups)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for m in ("cost_aud", "vvn", "vva_pu"):
                x, y = groups[a][m], groups[b][m]
                test = stats.ttest_ind(x, y, equal_var=False)
                lines.append(f"{a} - {b} {m}: {x.mean() - y.mean():+.3f} (Welch p = {test.pvalue:.3f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="folder for runs/, row_<run>.csv and runs_all_seeds.csv")
    parser.add_argument("--sweep", type=Path, default=None, help="an evsafe reproduce folder whose runs.csv joins")
    parser.add_argument("--algos", default="sacl,sac", help="comma-separated algorithms")
    parser.add_argument("--seeds", default="5-9", help="'5-9' or '5,6,7'")
    parser.add_argument("--workers", type=int, default=2, help="parallel runs (processes)")
    parser.add_argument("--config", type=Path, default=None,
                        help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    parser.add_argument("--preset", choices=PRESET_NAMES, default=None,
                        help="scenario preset (default: the built-in data.preset; the 10-seed table of the README is --preset stressed)")
    parser.add_argument("--cost-limit-fraction", type=float, default=None,
                        help="SACL's algos.sacl.cost_limit_fraction (default: the built-in one)")
    args = parser.parse_args(argv)
    algos, seeds = args.algos.split(","), _seeds(args.seeds)
    unknown = [a for a in algos if a not in ALGOS]
    if unknown:
        raise SystemExit(f"--algos: unknown {unknown}; choose from {ALGOS}")
    base = ExperimentConfig() if args.config is None else load_config(args.config)
    base = with_overrides(base, preset=args.preset, source="extra_seeds")  # preset None keeps the base's
    if args.cost_limit_fraction is not None:
        base = with_overrides(base, algo_params={"sacl": {"cost_limit_fraction": args.cost_limit_fraction}})
    specs = [s for s in sweep_specs(base, max(seeds) + 1, False, args.out, 0, evaluate_filtered=True)
             if s.algo in algos and s.seed in seeds]
    rows = pd.DataFrame(map_runs(_run, specs, workers=args.workers))
    if args.sweep is not None:
        swept = pd.read_csv(args.sweep / "runs.csv")
        swept = swept[(swept["algo"].isin(algos)) & (~swept["safety_filter"].astype(bool))
                      & (swept["beta"] == float(base.env.beta)) & (swept["status"] == "ok")]
        rows = pd.concat([swept, rows], ignore_index=True)
    rows = rows.sort_values(["algo", "seed"], key=lambda c: c.map(algos.index) if c.name == "algo" else c)
    rows.to_csv(args.out / "runs_all_seeds.csv", index=False)
    print(compare(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
