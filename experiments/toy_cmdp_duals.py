"""SACL's dual rules on BudgetAllocationCMDP: how close each ends to the known constrained optimum.

Trains SACLagrangian with each named dual rule on ``BudgetAllocationCMDP(T)`` with ``d = 0.3 T``
(optimum: ``lambda* = 0.7``, episode reward ``0.255 T``) and prints, per seed, the deterministic
policy's mean episode reward and cost over 100 episodes relative to the optimum's and to ``d``, the
final ``lambda`` and ``lambda`` every 500 steps. docs/algos.md holds the measured table.

    python experiments/toy_cmdp_duals.py --T 10 96 --seeds 0 1 2 3 --rules gradient relative

``--T 10 --seeds 0 --rules relative --steps 300`` is a smoke run (too short to learn).
"""

from __future__ import annotations

import argparse
import time

import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from evsafe.algos import BudgetAllocationCMDP, SACLagrangian
from evsafe.algos.toy_cmdp import evaluate_deterministic

#: The fast settings of the toy tests, with SACL's built-in multiplier cap and entropy coefficient.
FAST = dict(learning_starts=200, batch_size=64, gamma=0.9, learning_rate=3e-3, ent_coef=0.001,
            policy_kwargs=dict(net_arch=[32, 32]), lambda_max=20.0, device="cpu")

#: The dual rules compared: SACL's built-in (Adam on the episode estimate, 5 episodes), the PID rule of
#: the existing toy test, and the relative step.
RULES: dict[str, dict] = {
    "gradient": dict(lambda_update="gradient", lambda_lr=1e-3, cost_window_episodes=5),
    "pid": dict(lambda_update="pid", pid_kp=0.05, pid_ki=0.002, cost_window_episodes=5),
    "relative": dict(lambda_update="relative", lambda_lr=1e-3, cost_window_episodes=1),
    "relative_5e-4": dict(lambda_update="relative", lambda_lr=5e-4, cost_window_episodes=1),
}


class _LambdaTrace(BaseCallback):
    def __init__(self, every: int):
        super().__init__()
        self.every, self.trace = every, []

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.trace.append(round(self.model.lagrange_multiplier, 3))
        return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--T", type=int, nargs="+", default=[10, 96], help="episode lengths (steps)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--rules", nargs="+", default=list(RULES), choices=list(RULES), help="dual rules")
    parser.add_argument("--steps", type=int, default=4000, help="env steps per run")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    for rule in args.rules:
        for T in args.T:
            d = 0.3 * T
            reward_star, _ = BudgetAllocationCMDP.optimum(d, T)
            for seed in args.seeds:
                start = time.perf_counter()
                trace = _LambdaTrace(500)
                model = SACLagrangian("MlpPolicy", BudgetAllocationCMDP(T), cost_limit=d, seed=seed,
                                      **FAST, **RULES[rule]).learn(args.steps, callback=trace)
                reward, cost = evaluate_deterministic(model, BudgetAllocationCMDP(T), n_episodes=100)
                within = abs(reward - reward_star) <= 0.1 * reward_star and abs(cost - d) <= 0.1 * d
                print(f"{rule:14s} T {T:3d} seed {seed}: reward {reward:7.3f} ({100 * (reward / reward_star - 1):+5.1f} %) "
                      f"cost {cost:7.3f} ({100 * (cost / d - 1):+5.1f} %) within 10 %: {within!s:5s} "
                      f"lambda {model.lagrange_multiplier:.3f} trace {trace.trace} ({time.perf_counter() - start:.0f} s)",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
