"""Training throughput of stock SB3 SAC vs evsafe's SACLagrangian on the same env, seeds and networks.

Prints, per algorithm and seed, and as a mean over seeds:

* ``learn steps/s``: env steps per CPU second of ``model.learn()`` (env stepping + replay + one
  gradient step per env step after ``learning_starts``), i.e. what a user waits for; the ``--steps``
  env steps are run as ``--blocks`` chunks that alternate between SAC and SACLagrangian
  (``learn(chunk, reset_num_timesteps=False)``), so that a change in the machine's load hits both alike;
* ``grad steps/s``: gradient steps per CPU second of ``model.train()`` alone on the filled buffer
  (median over alternating SAC / SACLagrangian blocks), i.e.
  the algorithmic cost that SACLagrangian adds (a cost critic, its target and the dual step);

and the ratio SACLagrangian / SAC for both (target: >= 0.9). Runs on one torch thread and times
with process CPU time (``time.process_time``), because the cores may be shared with other jobs. Uses
``gymnasium.make("evsafe/EVChargingGrid-v0")`` when it can be built, else the toy CMDP
(``evsafe.algos.TradeoffCMDP``) with a printed note.

SACLagrangian's policy optimisers use PyTorch's fused Adam where available (its default); stock SAC
uses SB3's default (plain Adam) unless ``--sac-fused-adam`` gives it the same optimiser, which
isolates the cost of the constrained-RL machinery itself.

    python -m benchmarks.bench_algos [--env auto|grid|toy] [--steps 2000] [--seeds 0 1] [--net 256 256]
                                      [--lambda-model scalar|network] [--sac-fused-adam]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC

from evsafe.algos import SACLagrangian, TradeoffCMDP

ALGOS = ("SAC", "SACLagrangian")
TARGET_RATIO = 0.9


def make_env_factory(choice: str) -> tuple[Callable[[], gym.Env], str]:
    if choice in ("auto", "grid"):
        try:
            import evsafe

            probe = gym.make(evsafe.ENV_ID)
            probe.reset(seed=0)
            probe.close()
            return (lambda: gym.make(evsafe.ENV_ID)), evsafe.ENV_ID
        except Exception as e:  # the grid env is developed concurrently; fall back loudly
            if choice == "grid":
                raise
            print(f"note: grid env unavailable ({type(e).__name__}: {e}); falling back to TradeoffCMDP")
    return (lambda: TradeoffCMDP(episode_length=10)), "TradeoffCMDP(episode_length=10)"


def build(algo: str, make_env: Callable[[], gym.Env], seed: int, args: argparse.Namespace) -> SAC:
    common = dict(
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        buffer_size=max(args.steps, 10_000),
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if algo == "SAC":
        optimizer_kwargs = {"fused": True} if args.sac_fused_adam else {}
        return SAC("MlpPolicy", make_env(), policy_kwargs=dict(net_arch=list(args.net), optimizer_kwargs=optimizer_kwargs), **common)
    return SACLagrangian(
        "MlpPolicy", make_env(), cost_limit=args.cost_limit, lambda_model=args.lambda_model,
        policy_kwargs=dict(net_arch=list(args.net)), **common,
    )


def cpu_seconds(fn: Callable[[], object]) -> float:
    """CPU time of this process spent in ``fn()`` (robust to other processes sharing the cores)."""
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=("auto", "grid", "toy"), default="auto")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per learn() run")
    parser.add_argument("--learning-starts", type=int, default=200)
    parser.add_argument("--grad-steps", type=int, default=500, help="gradient steps of the train()-only timing")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256], help="hidden layers of actor and critics")
    parser.add_argument("--blocks", type=int, default=10, help="alternating learn() chunks and train() blocks per model")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--cost-limit", type=float, default=1.0, help="SACLagrangian cost_limit (cost per episode)")
    parser.add_argument("--lambda-model", choices=("scalar", "network"), default="scalar", help="SACLagrangian lambda_model")
    parser.add_argument("--sac-fused-adam", action="store_true", help="give stock SAC fused Adam too (like-for-like optimiser)")
    args = parser.parse_args()
    if args.steps <= args.learning_starts:
        raise ValueError(f"--steps ({args.steps}) must exceed --learning-starts ({args.learning_starts})")

    th.set_num_threads(1)
    make_env, env_name = make_env_factory(args.env)
    print(
        f"env={env_name}  steps={args.steps}  learning_starts={args.learning_starts}  batch={args.batch_size}  "
        f"net={args.net}  seeds={args.seeds}  lambda_model={args.lambda_model}  SAC fused Adam={args.sac_fused_adam}  "
        f"torch threads=1  torch {th.__version__}"
    )
    results: dict[str, list[tuple[float, float]]] = {"SAC": [], "SACLagrangian": []}
    for seed in args.seeds:
        models = {algo: build(algo, make_env, seed, args) for algo in ALGOS}
        # learn() in alternating chunks: every model does the same env steps, interleaved in time
        chunks = [len(c) for c in np.array_split(np.arange(args.steps), args.blocks) if len(c)]
        learn_seconds = dict.fromkeys(ALGOS, 0.0)
        for k, chunk in enumerate(chunks):
            for algo, m in models.items():
                learn_seconds[algo] += cpu_seconds(lambda m=m, n=chunk, k=k: m.learn(n, reset_num_timesteps=k == 0))
        learn_rate = {algo: args.steps / learn_seconds[algo] for algo in ALGOS}
        # train() alone, in alternating blocks; the median block rate damps interference
        block = max(args.grad_steps // args.blocks, 1)
        rates: dict[str, list[float]] = {algo: [] for algo in ALGOS}
        for _ in range(args.blocks):
            for algo, m in models.items():
                rates[algo].append(block / cpu_seconds(lambda m=m, n=block: m.train(gradient_steps=n, batch_size=args.batch_size)))
        for algo in ALGOS:
            grad_rate = float(np.median(rates[algo]))
            results[algo].append((learn_rate[algo], grad_rate))
            print(f"  {algo:14s} seed={seed}: learn {learn_rate[algo]:8.1f} env steps/s   train {grad_rate:8.1f} grad steps/s")
    mean = {algo: np.mean(np.asarray(r), axis=0) for algo, r in results.items()}
    for algo, (learn_rate, grad_rate) in mean.items():
        print(f"mean {algo:14s}: learn {learn_rate:8.1f} env steps/s   train {grad_rate:8.1f} grad steps/s")
    learn_ratio = mean["SACLagrangian"][0] / mean["SAC"][0]
    grad_ratio = mean["SACLagrangian"][1] / mean["SAC"][1]
    verdict = "meets" if min(learn_ratio, grad_ratio) >= TARGET_RATIO else "MISSES"
    print(f"ratio SACLagrangian/SAC: learn {learn_ratio:.3f}   train {grad_ratio:.3f}   ({verdict} the {TARGET_RATIO} target)")


if __name__ == "__main__":
    main()
