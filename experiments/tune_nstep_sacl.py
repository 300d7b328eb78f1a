"""Prototype: n-step returns for SACLagrangian, to measure what the proposed library change buys.

Historical record of the tuning study (docs/tuning.md): when it was written ``SACLagrangian``
refused ``n_steps > 1``; the library now implements it (``SACLagrangian(n_steps=...)`` with
``evsafe.algos.CostNStepReplayBuffer``), and the built-in settings use that. This file does NOT change the library: it
plugs a replay buffer into ``SACLagrangian(replay_buffer_class=...)`` that returns, for each
sampled step ``t``, the n-step sums

    R = sum_{k<m} gamma^k r_{t+k},   C = sum_{k<m} gamma^k c_{t+k}   (m <= n, cut at the day's end)

and encodes the bootstrap discount ``gamma^m`` in the ``dones`` field as
``dones = 1 - gamma^(m-1)`` (``1`` at a terminal), so that SACL's unchanged targets
``R + (1 - dones) gamma Q'`` and ``C + (1 - dones) gamma_c Q_c'`` are exactly the n-step targets
(needs ``gamma_c == gamma``). This is an experiment-only trick; the proposal is to implement
n-step costs properly in ``CostReplayBuffer`` / ``SACLagrangian.train`` (use ``data.discounts``).
The dual update (``constraint_estimate="episode"``) reads episode cost sums, not the buffer.

    python experiments/tune_nstep_sacl.py --episodes 100 --n-steps 16 --seed 0
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from evsafe.algos import SACLagrangian
from evsafe.algos.buffers import CostReplayBuffer, CostReplayBufferSamples
from evsafe.evaluation import evaluate_run
from evsafe.training.config import config_from_dict, save_config
from evsafe.training.run import EpisodeMetricsCallback, build_scenarios, make_env


class NStepCostReplayBuffer(CostReplayBuffer):
    """:class:`CostReplayBuffer` sampling n-step reward and cost sums (see the module docstring).

    :param n_steps: maximum number of summed steps ``n`` (cut at the first terminal)
    :param gamma: discount of rewards and costs (must equal the model's ``gamma`` and ``gamma_c``)
    """

    def __init__(self, *args: Any, n_steps: int = 16, gamma: float = 0.99, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if self.optimize_memory_usage or self.n_envs != 1:
            raise ValueError("NStepCostReplayBuffer: only n_envs=1 without optimize_memory_usage")
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> CostReplayBufferSamples:
        n = self.n_steps
        idx = (batch_inds[:, None] + np.arange(n)[None, :]) % self.buffer_size       # (B, n)
        dones = self.dones[idx, 0] > 0.5                                               # terminal flags
        # never read past the newest stored step: treat it as an episode end for the sum
        stop = dones | (idx == (self.pos - 1) % self.buffer_size)
        first = np.where(stop.any(axis=1), stop.argmax(axis=1), n - 1)                 # last summed index
        mask = np.arange(n)[None, :] <= first[:, None]
        disc = self.gamma ** np.arange(n, dtype=np.float64)[None, :]
        rewards = (self.rewards[idx, 0] * disc * mask).sum(axis=1, keepdims=True)
        costs = (self.costs[idx, 0] * disc * mask).sum(axis=1, keepdims=True)
        last = idx[np.arange(len(batch_inds)), first]
        terminal = dones[np.arange(len(batch_inds)), first]
        # (1 - d) gamma = gamma^m with m = first + 1 summed steps; d = 1 at a true terminal
        pseudo_done = np.where(terminal, 1.0, 1.0 - self.gamma ** first)[:, None]
        return CostReplayBufferSamples(
            observations=self.to_torch(self.observations[batch_inds, 0, :]),
            actions=self.to_torch(self.actions[batch_inds, 0, :]),
            next_observations=self.to_torch(self.next_observations[last, 0, :]),
            dones=self.to_torch(pseudo_done.astype(np.float32)),
            rewards=self.to_torch(rewards.astype(np.float32)),
            discounts=None,
            costs=self.to_torch(costs.astype(np.float32)),
        )


def run(episodes: int, seed: int, n_steps: int, algo_over: dict[str, Any], env_over: dict[str, Any],
        root: Path, name: str) -> dict[str, Any]:
    config = config_from_dict({"algo": "sacl", "seed": seed, "env": env_over,
                               "train": {"episodes": episodes, "eval_every_episodes": 0,
                                         "checkpoint_every_episodes": 0},
                               "algos": {"sacl": algo_over}}, source=f"tune_nstep:{name}")
    run_dir = root / f"{name}_e{episodes}_s{seed}"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    torch.set_num_threads(1)
    save_config(config, run_dir / "config.yaml")
    scenarios = build_scenarios(config)
    env = make_env(config, scenarios)
    params = config.algo_params()
    net_arch = list(params.pop("net_arch", [256, 256]))
    policy_kwargs = dict(params.pop("policy_kwargs", {}) or {})
    policy_kwargs.setdefault("net_arch", net_arch)
    policy_kwargs.setdefault("activation_fn", torch.nn.ReLU)
    gamma = float(params.get("gamma", 0.99))
    model = SACLagrangian("MlpPolicy", env, seed=seed, verbose=0, device="cpu", policy_kwargs=policy_kwargs,
                          replay_buffer_class=NStepCostReplayBuffer,
                          replay_buffer_kwargs={"n_steps": n_steps, "gamma": gamma}, **params)
    steps = episodes * scenarios.days("train")[0].n_steps
    start = time.perf_counter()
    model.learn(steps, callback=EpisodeMetricsCallback(run_dir / "episodes.csv", log_cost=False))
    wall = time.perf_counter() - start
    model.save(run_dir / "model.zip")
    result, _ = evaluate_run(run_dir)
    t = result.totals
    from tune_rl import charger_energy_kwh  # same directory

    row = {"name": name, "algo": "sacl", "episodes": episodes, "seed": seed,
           "algo_overrides": {**algo_over, "n_steps(prototype)": n_steps}, "env_overrides": env_over,
           "cost_aud": round(float(t["cost_aud"]), 1), "unfinished_kwh": round(float(t["unfinished_kwh"]), 1),
           "vvn": int(round(float(t["vvn"]))), "vva_pu": round(float(t["vva_pu"]), 4),
           "energy_cost_aud": round(float(t["energy_cost_aud"]), 1), "sold_kwh": round(float(t["sold_kwh"]), 1),
           "train_wall_s": round(wall, 1), "lambda_final": round(model.lagrange_multiplier, 3)}
    row.update(charger_energy_kwh(run_dir))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-steps", type=int, default=16)
    parser.add_argument("--algo", default="{}", help="JSON overrides of DEFAULT_ALGOS['sacl']")
    parser.add_argument("--env", default="{}", help="JSON env overrides")
    parser.add_argument("--name", default="sacl_nstep")
    parser.add_argument("--root", default="/tmp/tune/runs")
    parser.add_argument("--out", default="/tmp/tune/results.jsonl")
    args = parser.parse_args()
    row = run(args.episodes, args.seed, args.n_steps, json.loads(args.algo), json.loads(args.env),
              Path(args.root), args.name)
    with open(args.out, "a") as f:
        f.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
