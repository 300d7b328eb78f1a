"""Calibrate and check the scenario presets (evsafe.data.presets) under exact AC.

For each preset, on ``ScenarioSet.default(seed=0, preset=...)`` (60 train + 15 test days) and
under the exact AC power flow (``voltage_model="ac"``, lightsim2grid), this script measures
the four targets of docs/calibration.md:

1. ``idle``: every charger idle (base load and PV alone): at most 0.5 violating bus-steps per day;
2. ``uncontrolled``: every connected EV at full power on arrival: at least 20 per day;
3. the AC-safe oracle (``evsafe.baselines.oracle()``, LinDistFlow corrected against AC replays):
   0 violating bus-steps where the day allows it (``ac_vvn_excess``, the bus-steps the idle day
   does not force, is 0 on every day) and never more than idle;
4. the price of safety: the AC-safe oracle costs at least 3 % more than
   ``oracle(voltage_limits=False)``.

Targets 1-2 are printed for the train days (where the presets were chosen) and the test days
(where they are reported); 3-4 need one LP per day and run on the test days only. A scan of
the base-load peak multiplier (idle AC violations per train day) shows where the 0.5-per-day
limit falls. Runtime: about 2 minutes for ``stressed`` on an idle core (measured 2 min 3 s; the
stressed oracle dominates), well under a minute for ``paper``, about 30 minutes for
``stressed_spot`` (measured beside a training sweep on the 2 cores; under its spot tariff the
oracle's LPs need exclusivity binaries, 83.5 s per day).

Usage::

    python experiments/calibrate_presets.py [--presets paper stressed stressed_spot] [--out results/calibration]
                                            [--n-days 75]

``--n-days`` (default 75, the embedded default's) sizes every ``ScenarioSet.default`` the script
builds (a fifth of the days are test days); a smaller set makes a smoke run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.baselines import oracle, uncontrolled
from evsafe.data import DEFAULT_N_DAYS, ScenarioSet
from evsafe.data.presets import PRESET_NAMES, get_preset
from evsafe.evaluation import evaluate

#: Multipliers of the idle scan (daily normalisation).
SCAN = (0.57, 0.58, 0.59, 0.60, 0.61)
IDLE_MAX_PER_DAY = 0.5
UNCONTROLLED_MIN_PER_DAY = 20.0
PRICE_OF_SAFETY_MIN = 0.03


def idle_policy(n_actions: int, n_chargers: int):
    """Every charger at 0 kW and no trading (trading does not change any bus injection)."""
    action = np.concatenate([np.zeros(n_chargers), -np.ones(n_actions - n_chargers)])
    return lambda obs: action


def measure(preset: str, scenarios: ScenarioSet) -> dict[str, float]:
    """The four targets (and what they are made of) of ``preset`` on its ``scenarios``."""
    n_ch = sum(s.n_chargers for s in scenarios.stations)
    n_act = n_ch + len(scenarios.stations)
    row: dict[str, float] = {"preset": preset, "chargers": n_ch}
    for split in ("train", "test"):
        idle = evaluate(idle_policy(n_act, n_ch), scenarios, split=split).days
        unc = evaluate(uncontrolled(), scenarios, split=split).days
        row[f"idle_vvn_per_day_{split}"] = float(idle.vvn.mean())
        row[f"uncontrolled_vvn_per_day_{split}"] = float(unc.vvn.mean())
        row[f"uncontrolled_vvn_lindistflow_per_day_{split}"] = float(unc.vvn_lindistflow.mean())
        if split == "test":
            row["idle_vvn_test_total"] = float(idle.vvn.sum())
            row["uncontrolled_cost_aud_test"] = float(unc.cost_aud.sum())
    t0 = time.perf_counter()
    safe_policy = oracle()
    safe = evaluate(safe_policy, scenarios).days
    row["oracle_solve_s_per_day"] = (time.perf_counter() - t0) / len(safe)
    free = evaluate(oracle(voltage_limits=False), scenarios).days
    lin = evaluate(oracle(voltage_model="lindistflow"), scenarios).days
    row["oracle_cost_aud"] = float(safe.cost_aud.sum())
    row["oracle_vvn"] = float(safe.vvn.sum())
    row["oracle_vvn_excess"] = float(sum(s.ac_vvn_excess for s in safe_policy.schedules))
    row["oracle_iterations_mean"] = float(np.mean([s.iterations for s in safe_policy.schedules]))
    row["oracle_days_above_idle"] = float(sum(s.ac_vvn > s.ac_vvn_idle for s in safe_policy.schedules))
    row["oracle_unconstrained_cost_aud"] = float(free.cost_aud.sum())
    row["oracle_unconstrained_vvn"] = float(free.vvn.sum())
    row["oracle_lindistflow_cost_aud"] = float(lin.cost_aud.sum())
    row["oracle_lindistflow_vvn"] = float(lin.vvn.sum())
    row["price_of_safety"] = row["oracle_cost_aud"] / row["oracle_unconstrained_cost_aud"] - 1.0
    return row


def idle_scan(preset: str, n_days: int = DEFAULT_N_DAYS) -> list[tuple[float, float]]:
    out = []
    for m in SCAN:
        scenarios = ScenarioSet.default(seed=0, preset=preset, n_days=n_days, peak_load_multiplier=m)
        n_ch = sum(s.n_chargers for s in scenarios.stations)
        idle = evaluate(idle_policy(n_ch + len(scenarios.stations), n_ch), scenarios, split="train").days
        out.append((m, float(idle.vvn.mean())))
    return out


def report(row: dict[str, float], test_days: int) -> str:
    checks = [
        ("idle AC VVN per test day", f"<= {IDLE_MAX_PER_DAY}", row["idle_vvn_per_day_test"],
         row["idle_vvn_per_day_test"] <= IDLE_MAX_PER_DAY),
        ("uncontrolled AC VVN per test day", f">= {UNCONTROLLED_MIN_PER_DAY:.0f}", row["uncontrolled_vvn_per_day_test"],
         row["uncontrolled_vvn_per_day_test"] >= UNCONTROLLED_MIN_PER_DAY),
        (f"AC-safe oracle: bus-steps idle does not force ({test_days} days)", "0", row["oracle_vvn_excess"],
         row["oracle_vvn_excess"] == 0 and row["oracle_days_above_idle"] == 0),
        ("price of safety (oracle / oracle without limits - 1)", f">= {PRICE_OF_SAFETY_MIN:.0%}",
         row["price_of_safety"], row["price_of_safety"] >= PRICE_OF_SAFETY_MIN),
    ]
    lines = [f"## preset {row['preset']} ({get_preset(row['preset']).description})", "",
             "| target | required | measured | met |", "|---|---|---|---|"]
    for name, req, value, ok in checks:
        shown = f"{value:.1%}" if "price" in name else f"{value:.2f}"
        lines.append(f"| {name} | {req} | {shown} | {'yes' if ok else 'NO'} |")
    lines += [
        "",
        f"Train days: idle {row['idle_vvn_per_day_train']:.2f}, uncontrolled {row['uncontrolled_vvn_per_day_train']:.1f} "
        f"AC-violating bus-steps per day (LinDistFlow: {row['uncontrolled_vvn_lindistflow_per_day_train']:.1f}).",
        f"Test days ({test_days}): idle {row['idle_vvn_test_total']:.0f} bus-steps in all; uncontrolled "
        f"{row['uncontrolled_cost_aud_test']:.1f} AUD, LinDistFlow {row['uncontrolled_vvn_lindistflow_per_day_test']:.1f} per day; "
        f"AC-safe oracle {row['oracle_cost_aud']:.1f} AUD, AC VVN {row['oracle_vvn']:.0f}, "
        f"{row['oracle_iterations_mean']:.1f} LP solves per day, {row['oracle_solve_s_per_day']:.1f} s per day; "
        f"oracle(voltage_limits=False) {row['oracle_unconstrained_cost_aud']:.1f} AUD, AC VVN {row['oracle_unconstrained_vvn']:.0f}; "
        f"LinDistFlow-safe oracle {row['oracle_lindistflow_cost_aud']:.1f} AUD, AC VVN {row['oracle_lindistflow_vvn']:.0f}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="+", choices=PRESET_NAMES, default=list(PRESET_NAMES))
    parser.add_argument("--out", default="results/calibration", help="folder for presets.csv")
    parser.add_argument("--n-days", type=int, default=DEFAULT_N_DAYS,
                        help=f"days of the embedded default scenarios (default: {DEFAULT_N_DAYS}, "
                             "a fifth of them test days)")
    args = parser.parse_args(argv)
    rows = []
    for preset in args.presets:
        scenarios = ScenarioSet.default(seed=0, preset=preset, n_days=args.n_days)
        row = measure(preset, scenarios)
        rows.append(row)
        print(report(row, len(scenarios.test)), flush=True)
        scan = idle_scan(preset, args.n_days)
        print("\nIdle AC VVN per train day by base-load peak multiplier: "
              + ", ".join(f"{m:.2f}: {v:.2f}" for m, v in scan) + "\n", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(out / "presets.csv", index=False, float_format="%.6g")
    print(f"written {out / 'presets.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
