"""All benchmarks in one run on the current machine (not a test: it prints measured numbers).

1. Env steps per second per voltage model and the speed-up over pandapower
   (``benchmarks/bench_env.py``).
2. Training steps per second of SAC and SACLagrangian on the grid env and their ratio
   (``benchmarks/bench_algos.py``).
3. Wall time of ``evsafe reproduce --quick`` with 1 and 2 workers on the local process pool
   and on a local Ray instance, and the 1 -> 2 worker speed-up of each backend.
4. With ``--full-sweep``: wall time of the full ``evsafe reproduce`` (the built-in settings: 3
   algorithms x 5 seeds, the beta sweep, the filtered-training runs and the reference policies)
   on the local pool with ``--full-workers`` workers (default 2), against the 40-minute target;
   the folder is kept when ``--full-out`` names one.

    python -m benchmarks.bench_all [--quick-episodes N] [--skip-sweep] [--full-sweep [--full-out DIR]]

``--quick-episodes`` overrides the training episodes of every run of the timed sweeps
(default: the ``--quick`` setting, 20). Each sweep writes into a fresh temporary folder.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_script(name: str, *args: str) -> None:
    """Run ``python -m benchmarks.<name>`` from the repository root."""
    print(f"\n## {name} {' '.join(args)}\n", flush=True)
    subprocess.run([sys.executable, "-m", f"benchmarks.{name}", *args], check=True, cwd=REPO)


def time_sweep(backend: str, workers: int, episodes: int | None) -> float:
    cmd = ["evsafe", "reproduce", "--quick", "--backend", backend, "--workers", str(workers)]
    if episodes is not None:
        cmd += ["--episodes", str(episodes)]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([*cmd, "--out", out], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - start


def time_full_sweep(workers: int, out: str | None) -> float:
    """Seconds of the full ``evsafe reproduce`` into ``out`` (a temporary folder when None)."""
    cmd = ["evsafe", "reproduce", "--workers", str(workers), "--no-progress"]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run([*cmd, "--out", out or tmp], check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick-episodes", type=int, default=None)
    parser.add_argument("--skip-sweep", action="store_true", help="skip the reproduce --quick timings")
    parser.add_argument("--full-sweep", action="store_true", help="also time the full evsafe reproduce (about 35 min)")
    parser.add_argument("--full-workers", type=int, default=2)
    parser.add_argument("--full-out", default=None, help="keep the full sweep's results here")
    args = parser.parse_args()
    print(f"# evsafe benchmarks on {platform.node()}: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}")
    run_script("bench_env")
    run_script("bench_algos", "--env", "grid")
    if not args.skip_sweep:
        print("\n## evsafe reproduce --quick wall time\n")
        print("| backend | 1 worker (s) | 2 workers (s) | speed-up 1 -> 2 |")
        print("|---|---|---|---|")
        for backend in ("local", "ray"):
            one = time_sweep(backend, 1, args.quick_episodes)
            two = time_sweep(backend, 2, args.quick_episodes)
            print(f"| {backend} | {one:.1f} | {two:.1f} | {one / two:.2f}x |", flush=True)
    if args.full_sweep:
        wall = time_full_sweep(args.full_workers, args.full_out)
        verdict = "met" if wall <= 40 * 60 else "not met"
        print(f"\n## evsafe reproduce (full sweep, {args.full_workers} workers)\n\n"
              f"{wall / 60:.1f} min wall ({wall:.0f} s); target <= 40 min: {verdict}", flush=True)


if __name__ == "__main__":
    main()
