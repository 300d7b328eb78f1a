"""Benchmark: EVChargingGridEnv steps per second for each voltage model.

One process, the embedded default scenarios (``ScenarioSet.default(seed=0)``), uniform random
actions in [-1, 1] drawn up front from a seeded numpy generator (so the action sampling is not
timed), ``reset`` included whenever a day ends. Every model runs in the same process and the
speed-up is relative to the ``"pandapower"`` model measured in this run.

    python -m benchmarks.bench_env [--steps 20000] [--pandapower-steps 300] [--repeats 3] [--filter-steps 5000]
    python -m benchmarks.bench_env --batched-only [--batch-sizes 1 16 64 256] [--networks case33bw 1-MV-semiurb--0-sw]
                                    [--batched-steps 20000] [--voltage-models lindistflow ac] [--info-cost]

Prints a markdown table. The best of ``--repeats`` timings is reported (least disturbed by
other load on the machine). A second table times the env behind the voltage safety filter
(:class:`evsafe.safety.SafetyFilter`, default settings, exact AC, case33bw) for three action
streams: uniform random actions in the paper's mapping, uniform random actions in the training
formulation (``deadline_g2v``, one action per station, greedy trading), and every charger at +1
(uncontrolled charging: the filter acts at every step the grid cannot take it); with the share of
steps at which the filter changed the powers and its AC flows per step. One process, one core.

A third table (``--batched-steps > 0``) times :class:`evsafe.envs.BatchedEVChargingGrid` in the
training formulation (``DEFAULT_ENV`` with the chosen voltage model; the networks' default
station layouts): env steps/s = K x vec-env steps / time, uniform random actions, auto-resets
included (every train day's tables built before the timing), for every K of ``--batch-sizes`` and network of ``--networks``. With ``--info-cost`` each
row also gives the share of that time spent building the K ``info`` dicts of a step
(:func:`evsafe.envs.batched.step_infos`, timed on the values of one real step) and the
env steps/s that this part alone would allow: the ceiling of any batched env that keeps
``EVChargingGridEnv``'s per-env ``info``.
"""

# ruff: noqa: E402  (the imports below come after the BLAS thread settings)
from __future__ import annotations

import argparse
import os

# one core: numpy's BLAS must not spread the batched env's small matrix products over threads
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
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


def batched_steps_per_second(env, n_env_steps: int, seed: int = 0) -> float:
    """Env steps/s of a :class:`~evsafe.envs.BatchedEVChargingGrid` (K sub-env steps per call), in
    steady state: every train day's tables are built first (``load_days``, as in any run long
    enough to have met each day once), so the timing has the resets but not the first loads."""
    env.load_days("train")
    k = env.num_envs
    n_calls = max(n_env_steps // k, 1)
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n_calls, k, env.action_space.shape[0]))
    env.seed(seed)
    env.reset()
    for a in actions[: min(20, n_calls)]:
        env.step(a)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return n_calls * k / (time.perf_counter() - start)


def info_seconds_per_step(env, repeats: int = 200) -> float:
    """Seconds one step of ``env`` spends making its ``info`` dicts: one
    :class:`evsafe.envs.batched.StepInfo` per sub-env (:func:`evsafe.envs.batched.step_infos`),
    as ``step_wait`` makes them, on one real step's values. Using an entry other than ``cost``
    later adds that sub-env's other entries (about 6.4 us, measured best of 50 steps at K = 64; not timed here)."""
    from evsafe.envs.batched import ARRAY_INFO_KEYS, LAZY_SCALAR_KEYS, step_infos

    env.seed(0)
    env.reset()
    _, _, _, infos = env.step(np.zeros((env.num_envs, env.action_space.shape[0])))
    cost = np.array([info["cost"] for info in infos])
    scalars = [np.array([info[key] for info in infos]) for key in LAZY_SCALAR_KEYS]
    arrays = [np.array([info[key] for info in infos]) for key in ARRAY_INFO_KEYS]

    def build():
        return step_infos(cost, scalars, arrays)

    build()
    start = time.perf_counter()
    for _ in range(repeats):
        build()
    return (time.perf_counter() - start) / repeats


def batched_rows(networks, batch_sizes, voltage_models, n_env_steps: int, repeats: int, preset: str = "stressed",
                 info_cost: bool = False):
    """``(network, n_bus, n_stations, n_chargers, voltage model, K, env steps/s, info share, info
    ceiling steps/s)`` rows (the last two ``nan`` without ``info_cost``)."""
    from evsafe.envs import BatchedEVChargingGrid
    from evsafe.training.config import DEFAULT_ENV

    rows = []
    for network in networks:
        for model in voltage_models:
            for k in batch_sizes:
                env = BatchedEVChargingGrid(k, **{**DEFAULT_ENV, "voltage_model": model, "network": network,
                                                  "preset": preset})
                sps = max(batched_steps_per_second(env, n_env_steps) for _ in range(repeats))
                share = ceiling = float("nan")
                if info_cost:
                    info_s = min(info_seconds_per_step(env) for _ in range(repeats))
                    share, ceiling = info_s * sps / k, k / info_s
                rows.append((network, env.n_bus, env.n_stations, env.n_chargers, model, k, sps, share, ceiling))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per timing for lindistflow / ac")
    parser.add_argument("--pandapower-steps", type=int, default=300, help="steps per timing for pandapower")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--filter-steps", type=int, default=5_000, help="steps per timing behind the safety filter "
                                                                         "(0 skips that table)")
    parser.add_argument("--batched-steps", type=int, default=20_000,
                        help="env steps per timing of BatchedEVChargingGrid (0 skips that table)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--networks", nargs="+", default=["case33bw", "1-MV-semiurb--0-sw"])
    parser.add_argument("--voltage-models", nargs="+", default=["lindistflow", "ac"])
    parser.add_argument("--batched-only", action="store_true", help="only the BatchedEVChargingGrid table")
    parser.add_argument("--preset", default="stressed", help="scenario preset of the batched table (stations)")
    parser.add_argument("--info-cost", action="store_true",
                        help="batched table: also time building the per-env info dicts of a step")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    if args.batched_only:
        print_batched(args)
        return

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
    if args.batched_steps > 0:
        print_batched(args)


def print_batched(args) -> None:
    print(f"\nBatchedEVChargingGrid env steps/s (training formulation, preset {args.preset}, random actions, "
          f"best of {args.repeats}; {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs)\n")
    print("| network | buses | stations | chargers | voltage model | K | env steps/s | info dicts: share of the "
          "step | info dicts alone: env steps/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for network, n_bus, n_st, n_ch, model, k, sps, share, ceiling in batched_rows(
            args.networks, args.batch_sizes, args.voltage_models, args.batched_steps, args.repeats, args.preset,
            args.info_cost):
        extra = " - | - |" if np.isnan(share) else f" {100 * share:.0f} % | {ceiling:,.0f} |"
        print(f"| {network} | {n_bus} | {n_st} | {n_ch} | {model} | {k} | {sps:,.0f} |{extra}")


if __name__ == "__main__":
    main()
