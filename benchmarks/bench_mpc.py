"""Wall time of the MPC per day with each LP back end, on the same test days, and the ratio.

``mpc(lp_backend=B)`` for ``B`` in ``warm`` (one HiGHS model per day, edited between solves:
the default), ``highs`` (a fresh HiGHS model per solve) and ``cvxpy`` (the reference
formulation), each on the first ``--days`` test days of a preset, judged under exact AC. Prints
seconds per day, the Table I totals (cost AUD, unmet kWh, AC VVN) and each back end's speed-up
over ``cvxpy``.

    python -m benchmarks.bench_mpc --preset stressed_spot --days 3 [--backends warm,highs,cvxpy]
"""

from __future__ import annotations

import argparse
import time

from evsafe.baselines import mpc
from evsafe.data import ScenarioSet
from evsafe.evaluation import evaluate, make_eval_env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="stressed_spot")
    parser.add_argument("--days", type=int, default=3, help="first test days to play (default 3)")
    parser.add_argument("--backends", default="warm,highs,cvxpy")
    args = parser.parse_args(argv)
    scenarios = ScenarioSet.default(seed=0, preset=args.preset)
    env = make_eval_env(scenarios, action_mode="power", action_granularity="charger", trading="agent",
                        preset=args.preset)
    days = list(range(args.days))
    seconds = {}
    print("| back end | s per day | cost (AUD) | UD (kWh) | AC VVN |")
    print("|---|---|---|---|---|")
    for backend in args.backends.split(","):
        start = time.perf_counter()
        totals = evaluate(mpc(lp_backend=backend), env=env, days=days).totals
        seconds[backend] = (time.perf_counter() - start) / len(days)
        print(f"| {backend} | {seconds[backend]:.2f} | {totals['cost_aud']:.1f} | {totals['unfinished_kwh']:.1f} "
              f"| {totals['vvn']:.0f} |", flush=True)
    if "cvxpy" in seconds:
        for backend, s in seconds.items():
            print(f"{backend}: {seconds['cvxpy'] / s:.1f}x the cvxpy MPC's speed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
