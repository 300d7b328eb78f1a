"""Benchmark: EVChargingGridEnv steps per second for each voltage model.

One process, the embedded default scenarios (``ScenarioSet.default(seed=0)``), uniform random
actions in [-1, 1] drawn up front from a seeded numpy generator (so the action sampling is not
timed), ``reset`` included whenever a day ends. Every model runs in the same process and the
speed-up is relative to the ``"pandapower"`` model measured in this run.

    python experiments/bench_env.py [--steps 20000] [--pandapower-steps 300] [--repeats 3]

Prints a markdown table. The best of ``--repeats`` timings is reported (least disturbed by
other load on the machine).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

import gymnasium as gym
import numpy as np

import evsafe
from evsafe.data import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv


def steps_per_second(env: gym.Env, n_steps: int, seed: int = 0) -> float:
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_steps, env.action_space.shape[0]))
    actions = actions.astype(np.float32)
    env.reset(seed=seed)
    for a in actions[: min(50, n_steps)]:  # warm-up (caches, first-call overheads)
        env.step(a)
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per timing for lindistflow / ac")
    parser.add_argument("--pandapower-steps", type=int, default=300, help="steps per timing for pandapower")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    warnings.simplefilter("ignore")

    scenarios = ScenarioSet.default(seed=0)
    rows = []
    for model in ("pandapower", "ac", "lindistflow"):
        n = args.pandapower_steps if model == "pandapower" else args.steps
        env = EVChargingGridEnv(scenarios=scenarios, voltage_model=model)
        raw = max(steps_per_second(env, n) for _ in range(args.repeats))
        made = gym.make(evsafe.ENV_ID, scenarios=scenarios, voltage_model=model)
        wrapped = max(steps_per_second(made, n) for _ in range(args.repeats))
        rows.append((model, raw, wrapped))
    ref = rows[0][1]
    print(f"EVChargingGridEnv steps/s, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}")
    print(f"default scenarios (seed 0), random actions, best of {args.repeats}\n")
    print("| voltage model | env.step (steps/s) | via gymnasium.make (steps/s) | speed-up vs pandapower |")
    print("|---|---|---|---|")
    for model, raw, wrapped in reversed(rows):
        print(f"| {model} | {raw:,.0f} | {wrapped:,.0f} | {raw / ref:,.0f}x |")


if __name__ == "__main__":
    main()
