"""Does training under exact AC give safer policies than training under LinDistFlow?

Trains one algorithm (default SACL) with the built-in settings at the same budget under each
training voltage model (``env.voltage_model``: ``lindistflow`` and ``ac``) for ``--seeds``
seeds on the default preset (``--preset`` picks another), evaluates every run on the test days under exact AC (the judge;
LinDistFlow columns beside) and prints mean ± std over seeds per training model. SACL's
budget ``cost_limit_fraction`` is resolved under each run's own training model, so each learner
is asked to be safe in the model it sees.

Runs are resumable and reusable: a finished run folder is not trained again, so the ``ac``
folders can be links to the runs of a finished ``evsafe reproduce`` sweep with the same
settings (``runs/ac/sacl_seed<k>`` -> ``<reproduce out>/runs/sacl_seed<k>_beta0.5``).

Usage::

    python experiments/compare_training_model.py [--algo sacl] [--seeds 5] [--workers 2] [--preset P]
        [--config FILE] [--out results/training_model]

``--config`` (an evsafe experiment YAML; default: the built-in ``ExperimentConfig()``) is the base
settings of every run (its budget, days and hyperparameters); a small one makes a smoke run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from evsafe.data.presets import PRESET_NAMES
from evsafe.reproduce import RunSpec, available_cores, run_with_retry
from evsafe.sweep import map_runs
from evsafe.training.config import ALGOS, ExperimentConfig, load_config, with_overrides

MODELS = ("lindistflow", "ac")
COLUMNS = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow", "vva_lindistflow")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=ALGOS, default="sacl")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per training model (0 ... N-1)")
    parser.add_argument("--workers", type=int, default=available_cores(),
                        help="parallel runs (default: the available cores)")
    parser.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS),
                        help="training models to train now (the table shows every model with runs in --out)")
    parser.add_argument("--preset", choices=PRESET_NAMES, default=None,
                        help="scenario preset (default: the built-in data.preset)")
    parser.add_argument("--config", type=Path, default=None,
                        help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    parser.add_argument("--out", default="results/training_model",
                        help="folder for runs/, runs.csv, summary.csv and table.md")
    args = parser.parse_args(argv)
    out = Path(args.out)
    base = ExperimentConfig() if args.config is None else load_config(args.config)
    specs = []
    for model in args.models:
        for seed in range(args.seeds):
            config = with_overrides(base, algo=args.algo, seed=seed, voltage_model=model, preset=args.preset,
                                    source=f"{args.algo} seed {seed} trained under {model}")
            run_dir = (out / "runs" / model / f"{args.algo}_seed{seed}").resolve()
            specs.append(RunSpec(args.algo, seed, float(config.env.beta), config.to_dict(), str(run_dir)))
    rows = map_runs(run_with_retry, specs, backend="local", workers=args.workers, progress=False)
    runs = pd.DataFrame(rows)
    runs["training_model"] = [m for m in args.models for _ in range(args.seeds)]
    runs.to_csv(out / "runs.csv", index=False)
    ok = runs[runs["status"] == "ok"]
    summary = ok.groupby("training_model")[list(COLUMNS)].agg(["mean", "std"])
    summary.to_csv(out / "summary.csv")
    lines = ["| trained under | cost (AUD) | UD (kWh) | VVN (AC) | VVA (AC, p.u.) | VVN (LinDistFlow) | seeds |",
             "|---|---|---|---|---|---|---|"]
    for model in args.models:
        sub = ok[ok["training_model"] == model]
        cells = [f"{sub[c].mean():.1f} ± {sub[c].std(ddof=1):.1f}" if c != "vva_pu" else
                 f"{sub[c].mean():.3f} ± {sub[c].std(ddof=1):.3f}" for c in ("cost_aud", "unfinished_kwh", "vvn", "vva_pu",
                                                                              "vvn_lindistflow")]
        lines.append(f"| {model} | " + " | ".join(cells) + f" | {len(sub)} |")
    failed = runs[runs["status"] != "ok"]
    table = "\n".join(lines) + (f"\n\n{len(failed)} failed runs: see runs.csv" if len(failed) else "")
    (out / "table.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
