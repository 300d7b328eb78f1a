"""A one-dimensional constrained MDP with a closed-form constrained optimum (tests and benchmarks).

Each step the agent picks ``a in [-1, 1]`` (the ``action_dim`` entries are averaged, so larger
action spaces have the same optimum) and receives

    reward r(a) = -(a - 1)^2            (maximal at a = 1)
    cost   c(a) = a + 1  in [0, 2]      (reported as ``info["cost"]``)

for ``episode_length`` steps (then ``truncated=True``; never ``terminated``). The observation is
``[x_t, t / T]`` with ``x_t ~ U(-1, 1)`` an exogenous signal that does not affect reward or cost.

Derived references (hand computation):

* unconstrained optimum: ``a = 1``, episode reward 0, episode cost ``2 T``;
* with an episode cost limit ``d < 2 T`` the constrained optimum spends the budget evenly,
  ``a* = d / T - 1``, and the per-step Lagrangian ``r(a) - lambda c(a)`` is stationary at ``a*``
  for ``lambda* = 2 (1 - a*)`` (from ``-2 (a - 1) - lambda = 0``);
* for ``d >= 2 T`` the constraint is slack and ``lambda* = 0``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class TradeoffCMDP(gym.Env):
    """Reward-vs-cost CMDP; see the module docstring for the analytic optimum.

    :param episode_length: ``T``, steps per episode (>= 1)
    :param action_dim: action dimension (>= 1; entries are averaged)
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, episode_length: int = 10, action_dim: int = 1):
        if not isinstance(episode_length, int) or episode_length < 1:
            raise ValueError(f"episode_length must be a positive int, got {episode_length!r}")
        if not isinstance(action_dim, int) or action_dim < 1:
            raise ValueError(f"action_dim must be a positive int, got {action_dim!r}")
        self.episode_length = episode_length
        self.observation_space = spaces.Box(low=np.array([-1.0, 0.0], dtype=np.float32), high=1.0, dtype=np.float32)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(action_dim,), dtype=np.float32)
        self._t = 0
        self._x = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self._x, self._t / self.episode_length], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = 0
        self._x = float(self.np_random.uniform(-1.0, 1.0))
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != self.action_space.shape or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite with shape {self.action_space.shape}, got {action!r}")
        a = float(np.clip(action, -1.0, 1.0).mean())
        reward = -((a - 1.0) ** 2)
        cost = a + 1.0
        self._t += 1
        self._x = float(self.np_random.uniform(-1.0, 1.0))
        truncated = self._t >= self.episode_length
        return self._obs(), reward, False, truncated, {"cost": cost}
