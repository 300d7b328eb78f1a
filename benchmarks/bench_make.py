"""Seconds one ``gymnasium.make`` of each registered evsafe id takes: the first in a fresh process
(imports, the network and the parameter files loaded once per process) and the next ones.

    python -m benchmarks.bench_make [--repeats 5]

Each id is timed in its own fresh interpreter (a subprocess), so that the first call pays what a
user's first call pays. Prints one row per id: first call, median of the later calls.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Sequence

import evsafe

_TIMER = """
import json, statistics, time
import gymnasium as gym
import evsafe
seconds = []
for _ in range({repeats} + 1):
    start = time.perf_counter()
    gym.make({env_id!r})
    seconds.append(time.perf_counter() - start)
print(json.dumps({{"first_s": seconds[0], "later_s": statistics.median(seconds[1:])}}))
"""


def time_make(env_id: str, repeats: int) -> dict[str, float]:
    """``{"first_s", "later_s"}`` of ``gymnasium.make(env_id)`` in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", _TIMER.format(env_id=env_id, repeats=repeats)],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="later calls timed per id (median printed)")
    args = parser.parse_args(argv)
    print("| id | first make (s) | later makes, median (s) |")
    print("|---|---|---|")
    for env_id in (evsafe.ENV_ID, evsafe.TRAIN_ENV_ID):
        t = time_make(env_id, args.repeats)
        print(f"| `{env_id}` | {t['first_s']:.2f} | {t['later_s']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
