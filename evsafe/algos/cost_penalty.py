"""Fixed-penalty reward shaping for the paper's conventional-RL baselines (SAC and DDPG)."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from evsafe.algos.buffers import DEFAULT_COST_KEY, read_costs
from evsafe.envs.wrappers import cost_penalty


class CostPenaltyReward(gym.Wrapper):
    """Reward ``r_t - mu * c_t`` with ``c_t = info[cost_key]``: the penalty baseline.

    Stock SB3 algorithms (SAC, DDPG, ...) train on the shaped reward unchanged; ``info`` keeps
    ``info["raw_reward"]`` (the env's reward) and ``info[cost_key]`` (the raw cost), so the same
    evaluation code can report reward and cost of every method.

    :param env: env whose ``step()`` info carries ``cost_key``
    :param mu: penalty weight, finite and >= 0 (reward units per cost unit)
    :param cost_key: ``info`` key of the per-step cost (default ``"cost"``)
    :raises ValueError: for a bad ``mu``, or at ``step()`` when the cost is missing or not finite
    """

    def __init__(self, env: gym.Env, mu: float, cost_key: str = DEFAULT_COST_KEY):
        super().__init__(env)
        if not isinstance(mu, (int, float)) or not math.isfinite(mu) or mu < 0:
            raise ValueError(f"CostPenaltyReward: mu must be a finite number >= 0, got {mu!r}")
        self.mu = float(mu)
        self.cost_key = cost_key

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = float(read_costs([info], self.cost_key, 1, dtype=np.float64)[0])
        # an inner reward wrapper may already have recorded the env's own reward: cost_penalty keeps it
        reward, entries = cost_penalty(reward, cost, self.mu, info)
        return obs, reward, terminated, truncated, dict(info, **entries)
