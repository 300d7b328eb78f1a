"""Table I on 1-MV-semiurb--0-sw (experiments/table1_semiurb.yaml): the oracle's solve time per
day, and the table assembled from the run folders of the CLI commands.

    python experiments/table1_semiurb.py time-oracle [--config experiments/table1_semiurb.yaml]
    python experiments/table1_semiurb.py table --runs /work/semiurb_runs [--out docs/results/table1_semiurb]

``time-oracle``: on each test day, wall time of one LP solve (``solve_oracle_day``: the LinDistFlow
LP with its exclusivity binaries, cvxpy + HiGHS) and of the AC-safe oracle as ``evsafe baseline
oracle`` plans it (``solve_oracle_day_ac``: LP solves iterated against exact AC until no unplanned
violation is left), with its number of LP solves; writes ``oracle_times.csv`` beside the table.

``table``: one row per reference policy folder (``evsafe baseline NAME --out RUNS/NAME``:
``summary.csv``) and per learner run (``evsafe train ... --out RUNS/ALGO`` then ``evsafe evaluate
RUNS/ALGO``), totals over the 15 test days, AC judge; wall times from ``RUNS/times.csv``
(``name,wall_s``, written by the shell that ran the commands under ``/usr/bin/time``).

Both run on any experiment YAML and run folders: ``time-oracle --config`` a small config, and
``table`` on folders the same commands wrote with it, make a smoke run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd


def time_oracle(config_path: str, out: Path) -> None:
    from evsafe.baselines import oracle
    from evsafe.baselines.oracle_lp import oracle_problem_from_env, solve_oracle_day
    from evsafe.envs.ev_charging_grid import EVChargingGridEnv
    from evsafe.training.builders import build_scenarios, reference_env_config
    from evsafe.training.config import load_config

    config = load_config(config_path)
    scenarios = build_scenarios(config, carve=False)  # the test days Table I is judged on
    env = EVChargingGridEnv(config=reference_env_config(config), scenarios=scenarios)
    policy = oracle()
    rows = []
    for d in range(len(scenarios.test)):
        env.reset(options={"split": "test", "day": d})
        problem = oracle_problem_from_env(env)
        start = time.perf_counter()
        lp = solve_oracle_day(env.scenario, problem)
        lp_s = time.perf_counter() - start
        start = time.perf_counter()
        policy.begin_day(env)
        ac_s = time.perf_counter() - start
        plan = policy.schedules[-1]
        rows.append({"day": env.scenario.name, "lp_solve_s": lp_s, "lp_objective_aud": lp.objective_aud,
                     "ac_oracle_s": ac_s, "ac_lp_solves": int(plan.iterations), "ac_objective_aud": plan.objective_aud})
        print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    frame.to_csv(out / "oracle_times.csv", index=False, float_format="%.4f")
    print(f"{env.n_stations} stations, {env.n_chargers} chargers, {env.n_bus} buses, base_load {env.base_load}: "
          f"LP solve {frame.lp_solve_s.mean():.2f} s per day (max {frame.lp_solve_s.max():.2f}); AC-safe oracle "
          f"{frame.ac_oracle_s.mean():.2f} s per day (max {frame.ac_oracle_s.max():.2f}), "
          f"{frame.ac_lp_solves.mean():.2f} LP solves per day")


COLUMNS = {"cost_aud": "Cost (AUD)", "unfinished_kwh": "UD (kWh)", "vvn": "VVN (AC)", "vva_pu": "VVA (AC, p.u.)",
           "vvn_lindistflow": "VVN (LinDistFlow)"}


def _totals(folder: Path) -> pd.Series:
    summary = pd.read_csv(folder / "summary.csv", index_col="statistic")
    return summary.loc["total"]


def table(runs: Path, out: Path) -> None:
    times = pd.read_csv(runs / "times.csv", index_col="name")["wall_s"] if (runs / "times.csv").exists() else {}
    rows = []
    for name in ("uncontrolled", "rule_based", "mpc", "oracle", "oracle_unconstrained", "sacl", "sac"):
        folder = runs / name
        if name in ("sacl", "sac"):  # evsafe evaluate RUN writes RUN/evaluation/<model>/
            found = sorted(folder.glob("evaluation/*/summary.csv"))
            if not found:
                continue
            folder = found[0].parent
        elif not (folder / "summary.csv").exists():
            continue
        tot = _totals(folder)
        row = {"policy": name, **{k: float(tot[k]) for k in COLUMNS}}
        for key in ("train", "evaluate", "baseline"):
            if f"{name}.{key}" in times:
                row[f"{key}_wall_s"] = float(times[f"{name}.{key}"])
        rows.append(row)
    frame = pd.DataFrame(rows)
    oracle_cost = frame.set_index("policy")["cost_aud"].get("oracle", np.nan)
    frame["oracle_gap_aud"] = frame["cost_aud"] - oracle_cost
    frame.to_csv(out / "table1.csv", index=False, float_format="%.4f")
    lines = ["| Policy | " + " | ".join(COLUMNS.values()) + " | Gap to oracle (AUD) | Wall time |",
             "|---" * (len(COLUMNS) + 3) + "|"]
    for r in frame.to_dict("records"):
        wall = "; ".join(f"{k.split('_')[0]} {r[k]:.0f} s" for k in ("train_wall_s", "evaluate_wall_s", "baseline_wall_s")
                         if k in r and np.isfinite(r[k]))
        lines.append(f"| {r['policy']} | {r['cost_aud']:.1f} | {r['unfinished_kwh']:.1f} | {r['vvn']:.0f} | "
                     f"{r['vva_pu']:.3f} | {r['vvn_lindistflow']:.0f} | {r['oracle_gap_aud']:.1f} | {wall} |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("time-oracle", help="time the oracle's LP and AC-safe plan on each test day")
    t.add_argument("--config", default=str(Path(__file__).with_name("table1_semiurb.yaml")),
                   help="evsafe experiment YAML (default: experiments/table1_semiurb.yaml)")
    t.add_argument("--out", default="docs/results/table1_semiurb", help="folder for oracle_times.csv")
    tb = sub.add_parser("table", help="assemble Table I from the run folders of the CLI commands")
    tb.add_argument("--runs", default="/work/semiurb_runs",
                    help="folder of the reference policies' and learners' run folders (and times.csv)")
    tb.add_argument("--out", default="docs/results/table1_semiurb", help="folder for table1.csv and table1.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.cmd == "time-oracle":
        time_oracle(args.config, out)
    else:
        table(Path(args.runs), out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
