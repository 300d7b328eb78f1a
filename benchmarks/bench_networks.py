"""Benchmark: env and SAC training throughput against network size (issue 14, "What to show").

For each network of ``--networks`` (default: case33bw, the two SimBench MV nets, mv_oberrhein),
the same station layout, a rule of 20 stations x 5 chargers (22 kW) at the weakest buses, the
training formulation (``evsafe.training.config.DEFAULT_ENV``: deadline_g2v, one action per station,
greedy trading, extended observation) and each network's default base load (``base_load: auto``):

* ``env steps/s`` of one :class:`~evsafe.envs.EVChargingGridEnv`, uniform random actions, resets
  included (``bench_env.steps_per_second``), LinDistFlow and exact AC (lightsim2grid);
* SAC training throughput: evsafe's training stack for ``algo: sac`` (built-in hyperparameters,
  ``train.n_envs`` = 4 copies in the ``BatchedEVChargingGrid``, AC, the energy credit and cost
  penalty wrappers) after a warm-up of ``learning_starts`` = one vec-env day (384 env steps,
  random actions), ``model.learn`` over ``--train-days`` training days (96 vec-env steps per 4
  days, one gradient step of batch 256 each): env steps/s and gradient steps/s of that stretch
  (wall clock). No evaluation, no checkpoints, no TensorBoard.

One process; numpy's BLAS and torch on one thread each. Best of ``--repeats`` (least disturbed by
other load), the networks timed in turn within each repeat. Writes ``--out``/networks_throughput.csv and networks_throughput.png.

    python -m benchmarks.bench_networks [--out docs/results/networks_throughput] [--env-steps 3000]
                                         [--train-days 8] [--repeats 2]
"""

# ruff: noqa: E402  (the imports below come after the BLAS thread settings)
from __future__ import annotations

import argparse
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
import datetime
import platform
import time
import warnings
from pathlib import Path

import pandas as pd
import torch

from benchmarks.bench_env import steps_per_second
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.training.builders import build_scenarios
from evsafe.training.config import config_from_dict
from evsafe.training.run import build_model, make_training_env

NETWORKS = ("case33bw", "1-MV-rural--0-sw", "mv_oberrhein", "1-MV-semiurb--0-sw")
RULE = {"n_stations": 20, "chargers_per_station": 5, "placement": "weakest"}


def training_rates(network: str, train_days: int) -> tuple[float, float]:
    """``(env steps/s, gradient steps/s)`` of SAC's ``learn`` over ``train_days`` days after the warm-up."""
    config = config_from_dict({"algo": "sac", "env": {"network": network, "stations": RULE},
                               "algos": {"sac": {"learning_starts": 384}}}, source="bench_networks")
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = build_model(config, env, None, scenarios)
    n_envs = config.train.n_envs
    model.learn(384)  # one vec-env day, random actions until learning_starts
    steps = train_days * 96
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    return steps / wall, steps / n_envs / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--networks", nargs="+", default=list(NETWORKS))
    ap.add_argument("--env-steps", type=int, default=3000)
    ap.add_argument("--train-days", type=int, default=8, help="training days timed (a multiple of 4)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="docs/results/networks_throughput")
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    best: dict[str, dict] = {n: {"network": n} for n in args.networks}
    for repeat in range(args.repeats):  # round robin: a change in the machine's load hits every network alike
        for network in args.networks:
            row = best[network]
            for model in ("lindistflow", "ac"):
                env = EVChargingGridEnv(network=network, voltage_model=model, stations=RULE, action_mode="deadline_g2v",
                                        action_granularity="station", trading="greedy", observation="extended")
                row.update(n_bus=env.n_bus, n_stations=env.n_stations, n_chargers=env.n_chargers, base_load=env.base_load)
                key = f"env_steps_per_s_{model}"
                row[key] = max(row.get(key, 0.0), steps_per_second(env, args.env_steps))
            env_rate, grad_rate = training_rates(network, args.train_days)
            if env_rate > row.get("sac_env_steps_per_s", 0.0):
                row["sac_env_steps_per_s"], row["sac_grad_steps_per_s"] = env_rate, grad_rate
            print(repeat, row, flush=True)
    rows = list(best.values())
    frame = pd.DataFrame(rows).sort_values("n_bus")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "networks_throughput.csv", index=False, float_format="%.1f")
    print(f"measured {datetime.datetime.now().isoformat(timespec='minutes')} on {platform.node()} "
          f"({os.cpu_count()} cores, {platform.processor() or platform.machine()}), torch {torch.__version__}")
    print("| network | buses | chargers | base load | env steps/s LinDistFlow | env steps/s AC "
          "| SAC env steps/s | SAC gradient steps/s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in frame.itertuples():
        print(f"| {r.network} | {r.n_bus} | {r.n_chargers} | {r.base_load} | {r.env_steps_per_s_lindistflow:,.0f} "
              f"| {r.env_steps_per_s_ac:,.0f} | {r.sac_env_steps_per_s:,.0f} | {r.sac_grad_steps_per_s:,.0f} |")
    plot(frame, out / "networks_throughput.png")


def plot(frame: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    x = frame["n_bus"].to_numpy()
    short = {"1-MV-rural--0-sw": "SB rural", "1-MV-semiurb--0-sw": "SB semiurb", "mv_oberrhein": "oberrhein"}
    labels = [f"{short.get(n, n)}\n{b}" for n, b in zip(frame["network"], x, strict=True)]
    for col, label, marker in (("env_steps_per_s_lindistflow", "env, LinDistFlow", "o"),
                               ("env_steps_per_s_ac", "env, AC (lightsim2grid)", "s")):
        a.plot(x, frame[col], marker=marker, label=label)
    a.set(xlabel="buses", ylabel="env steps / s (one env)", title="Env throughput (20 stations x 5 chargers)")
    a.set_ylim(bottom=0)
    a.legend()
    b.plot(x, frame["sac_env_steps_per_s"], marker="o", label="env steps / s")
    b.plot(x, frame["sac_grad_steps_per_s"], marker="s", label="gradient steps / s")
    b.set(xlabel="buses", ylabel="per second (wall)", title="SAC training (4 envs batched, AC)")
    b.set_ylim(bottom=0)
    b.legend()
    for ax in (a, b):
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
