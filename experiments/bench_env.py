"""Benchmark: EVChargingGridEnv steps per second for each voltage model.

One process, the embedded default scenarios (``ScenarioSet.default(seed=0)``), uniform random
actions in [-1, 1] drawn up front from a seeded numpy generator (so the action sampling is not
timed), ``reset`` included whenever a day ends. Every model runs in the same process and the
speed-up is relative to the ``"pandapower"`` model measured in this run.

    python experiments/bench_env.py [--steps 20000] [--pandapower-steps 300] [--repeats 3] [--filter-steps 5000]

Prints a markdown table. The best of ``--repeats`` timings is reported (least disturbed by
other load on the machine). A second table times the env behind the voltage safety filter
(:class:`evsafe.safety.SafetyFilter`, default settings, exact AC, case33bw) for three action
streams: uniform random actions in the paper's mapping, uniform random actions in the training
formulation (``deadline_g2v``, one action per station, greedy trading), and every charger at +1
(uncontrolled charging: the filter acts at every step the grid cannot take it); with the share of
steps at which the filter changed the powers and its AC flows per step. One process, one core.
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


def filtered_steps_per_second(env: gym.Env, actions: np.ndarray) -> tuple[float, float, float]:
    """``(steps/s, share of steps the filter changed, AC flows per step)`` of ``actions`` through
    ``env`` (a :class:`~evsafe.safety.SafetyFilter`), resets included."""
    env.reset(seed=0)
    for a in actions[: min(50, len(actions))]:
        env.step(a)
    env.reset(seed=0)
    active = flows = 0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, info = env.step(a)
        active += info["filter_active"]
        flows += info["filter_ac_flows"]
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start), active / len(actions), flows / len(actions)


def filter_rows(scenarios, n_steps: int, repeats: int) -> list[tuple[str, float, float, float]]:
    """The safety-filter rows of the benchmark (see the module docstring)."""
    from evsafe.safety import SafetyFilter
    from evsafe.training.config import DEFAULT_ENV

    rows = []
    rng = np.random.default_rng(0)
    for label, kwargs, kind in (
        ("random actions, paper mapping", {"voltage_model": "ac"}, "random"),
        ("random actions, training formulation", dict(DEFAULT_ENV), "random"),
        ("every charger at +1 (uncontrolled), paper mapping", {"voltage_model": "ac"}, "full"),
    ):
        env = SafetyFilter(EVChargingGridEnv(scenarios=scenarios, **kwargs))
        n_act = env.action_space.shape[0]
        if kind == "random":
            actions = rng.uniform(-1.0, 1.0, size=(n_steps, n_act)).astype(np.float32)
        else:
            base = env.unwrapped
            actions = np.tile(np.concatenate([np.ones(base.n_chargers), -np.ones(base.n_stations)]), (n_steps, 1))
        best = max((filtered_steps_per_second(env, actions) for _ in range(repeats)), key=lambda r: r[0])
        rows.append((label, *best))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per timing for lindistflow / ac")
    parser.add_argument("--pandapower-steps", type=int, default=300, help="steps per timing for pandapower")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--filter-steps", type=int, default=5_000, help="steps per timing behind the safety filter "
                                                                         "(0 skips that table)")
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
    if args.filter_steps > 0:
        print(f"\nbehind the voltage safety filter (evsafe.safety.SafetyFilter, default settings), exact AC, "
              f"best of {args.repeats}\n")
        print("| actions | env.step behind the filter (steps/s) | steps the filter changed | AC flows per step |")
        print("|---|---|---|---|")
        for label, sps, share, flows in filter_rows(scenarios, args.filter_steps, args.repeats):
            print(f"| {label} | {sps:,.0f} | {100 * share:.1f} % | {flows:.2f} |")


if __name__ == "__main__":
    main()
