"""The MPC with one constant voltage margin, chosen on the validation days (never the test days).

For each ``margin_pu`` of the grid, ``mpc(margin_pu=m)`` plays the validation days carved from
the preset's train split (``data.validation_days`` of ``--config``, an evsafe experiment YAML;
default: the built-in ``ExperimentConfig()``), judged under
exact AC; also ``mpc()`` behind the voltage safety filter (``mpc+filter``). Prints one markdown
row per setting (cost AUD, unmet kWh, AC VVN, VVA p.u., wall time) and writes them as CSV.

Selection rule (the deployable baseline of Table I): the least cost among the margins whose AC
violations are at most ``--vvn-at-most`` (e.g. a residual learner's validation VVN).

    python experiments/mpc_margin.py --preset stressed_spot [--margins 0,0.002,0.004] [--vvn-at-most 40]
        [--config FILE] [--out docs/results/mpc_margin_stressed_spot]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from evsafe.baselines import mpc
from evsafe.evaluation import evaluate, make_eval_env
from evsafe.training.builders import build_scenarios, reference_env_config
from evsafe.training.config import ExperimentConfig, load_config, with_overrides

DEFAULT_MARGINS = (0.0, 0.001, 0.002, 0.004, 0.006, 0.008)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=None,
                        help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    parser.add_argument("--preset", default=None, help="scenario preset (default: the base config's)")
    parser.add_argument("--margins", default=",".join(f"{m:g}" for m in DEFAULT_MARGINS),
                        help="comma-separated margins, p.u.")
    parser.add_argument("--vvn-at-most", type=float, default=None,
                        help="choose the least cost among margins with at most this many AC violations "
                             "(bus-steps)")
    parser.add_argument("--no-filter", action="store_true", help="skip the mpc+filter row")
    parser.add_argument("--out", default=None, help="folder for margins.csv (default: print only)")
    args = parser.parse_args(argv)
    margins = [float(m) for m in args.margins.split(",") if m.strip()]
    base = ExperimentConfig() if args.config is None else load_config(args.config)
    config = with_overrides(base, preset=args.preset, source="mpc_margin")
    scenarios = build_scenarios(config)  # the validation days are its test split
    env = make_eval_env(scenarios, config=reference_env_config(config))
    rows = []
    settings = [(f"mpc(margin_pu={m:g})", m, False) for m in margins]
    if not args.no_filter:
        settings.append(("mpc+filter", 0.0, True))
    for name, margin, filtered in settings:
        start = time.perf_counter()
        totals = evaluate(mpc(margin_pu=margin), env=env, safety_filter=config.safety_filter.replace(enabled=True)
                          if filtered else None).totals
        rows.append({"policy": name, "margin_pu": margin, "filter": filtered, "cost_aud": totals["cost_aud"],
                     "unfinished_kwh": totals["unfinished_kwh"], "vvn": totals["vvn"], "vva_pu": totals["vva_pu"],
                     "wall_s": time.perf_counter() - start})
        r = rows[-1]
        print(f"| {name} | {r['cost_aud']:.1f} | {r['unfinished_kwh']:.1f} | {r['vvn']:.0f} | {r['vva_pu']:.3f} "
              f"| {r['wall_s']:.0f} |", flush=True)
    table = pd.DataFrame(rows)
    if args.vvn_at_most is not None:
        ok = table[(~table["filter"]) & (table["vvn"] <= args.vvn_at_most)]
        chosen = ok.sort_values("cost_aud").iloc[0]["policy"] if len(ok) else "none"
        print(f"chosen (least cost with at most {args.vvn_at_most:g} AC violations): {chosen}")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        table.to_csv(Path(args.out) / "margins.csv", index=False, float_format="%.6g")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
