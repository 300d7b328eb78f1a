"""Small constrained MDPs with closed-form constrained optima (tests and benchmarks).

:class:`TradeoffCMDP` trades reward against cost in one action; :class:`BudgetAllocationCMDP`
asks *where* to spend a budget, as an EV controller spends its voltage budget on the cheap hours.

TradeoffCMDP. Each step the agent picks ``a in [-1, 1]`` (the ``action_dim`` entries are averaged, so larger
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


def _check_sizes(episode_length: Any, action_dim: Any) -> None:
    for name, value in (("episode_length", episode_length), ("action_dim", action_dim)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")


def evaluate_deterministic(model: Any, env: gym.Env, n_episodes: int, seed: int = 1000) -> tuple[float, float]:
    """Mean undiscounted episode reward and ``info["cost"]`` sum of ``model.predict(obs, deterministic=True)``
    over ``n_episodes`` episodes of ``env``, reset with seeds ``seed, seed + 1, ...``."""
    rewards, costs = [], []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        reward = cost = 0.0
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, terminated, truncated, info = env.step(action)
            reward, cost, done = reward + r, cost + info["cost"], terminated or truncated
        rewards.append(reward)
        costs.append(cost)
    return float(np.mean(rewards)), float(np.mean(costs))


class _ToyCMDP(gym.Env):
    """What both toy CMDPs share: ``T`` steps per episode, ``action_dim`` entries in [-1, 1] (averaged)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, episode_length: int, action_dim: int, observation_space: spaces.Box):
        _check_sizes(episode_length, action_dim)
        self.episode_length = episode_length
        self.observation_space = observation_space
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(action_dim,), dtype=np.float32)
        self._t = 0


class TradeoffCMDP(_ToyCMDP):
    """Reward-vs-cost CMDP; see the module docstring for the analytic optimum.

    :param episode_length: ``T``, steps per episode (>= 1)
    :param action_dim: action dimension (>= 1; entries are averaged)
    """

    def __init__(self, episode_length: int = 10, action_dim: int = 1):
        super().__init__(episode_length, action_dim,
                         spaces.Box(low=np.array([-1.0, 0.0], dtype=np.float32), high=1.0, dtype=np.float32))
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


class BudgetAllocationCMDP(_ToyCMDP):
    """Spend a per-episode budget on the steps where it is worth most (a continuous knapsack).

    Each step shows a value ``v_t ~ U(0, 1)`` (i.i.d., observed before acting). The agent picks
    ``a in [-1, 1]`` (entries averaged, as in :class:`TradeoffCMDP`), spends ``u = (a + 1) / 2 in [0, 1]``
    and receives

        reward r = v_t u        cost c = u   (``info["cost"]``)

    for ``episode_length`` steps (then ``truncated=True``). The observation is ``[v_t, t / T]``.

    Derived references (hand computation; ``v`` is i.i.d. and no action changes the future, so they
    hold for every discount factor): the Lagrangian ``v u - lambda u`` is maximised by ``u = 1`` where
    ``v > lambda`` and ``u = 0`` below. With an episode cost limit ``d < T`` the constrained optimum is
    that threshold rule with ``lambda* = q = 1 - d / T`` (it spends ``T P(v > q) = d``) and the
    episode reward ``T (1 - q^2) / 2``. Spending evenly (``u = d / T`` everywhere), which meets the
    limit without learning where to spend, earns ``T (d / T) / 2 = d / 2``. Unconstrained: ``u = 1``,
    reward ``T / 2``, cost ``T``.

    :param episode_length: ``T``, steps per episode (>= 1)
    :param action_dim: action dimension (>= 1; entries are averaged)
    """

    def __init__(self, episode_length: int = 10, action_dim: int = 1):
        super().__init__(episode_length, action_dim, spaces.Box(low=0.0, high=1.0, shape=(2,), dtype=np.float32))
        self._v = 0.0

    @staticmethod
    def optimum(cost_limit: float, episode_length: int) -> tuple[float, float]:
        """``(episode reward, lambda*)`` of the constrained optimum for limit ``d = cost_limit`` (see the class docstring)."""
        if not 0.0 <= cost_limit:
            raise ValueError(f"cost_limit must be >= 0, got {cost_limit!r}")
        q = max(0.0, 1.0 - cost_limit / episode_length)
        return episode_length * (1.0 - q**2) / 2.0, q

    def _obs(self) -> np.ndarray:
        return np.array([self._v, self._t / self.episode_length], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._t = 0
        self._v = float(self.np_random.uniform(0.0, 1.0))
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != self.action_space.shape or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite with shape {self.action_space.shape}, got {action!r}")
        u = (float(np.clip(action, -1.0, 1.0).mean()) + 1.0) / 2.0
        reward = self._v * u
        self._t += 1
        self._v = float(self.np_random.uniform(0.0, 1.0))
        truncated = self._t >= self.episode_length
        return self._obs(), reward, False, truncated, {"cost": u}
