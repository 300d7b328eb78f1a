"""Replay buffers that store the CMDP's per-step safety cost next to each transition.

SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` keeps ``(s, a, s', done, r)``.
A constrained MDP needs one more scalar per transition, the auxiliary cost ``c_t`` of the
paper's section III (eq. (16), ``c_t = beta c_{t,n} + (1 - beta) c_{t,a}``), which the
environment reports as ``info["cost"]``. These buffers read it from ``infos`` *before*
delegating to SB3's ``add()`` (so a missing cost leaves the buffer untouched) and return
samples whose first fields are exactly SB3's, followed by ``costs``.

Costs are never passed through ``VecNormalize.normalize_reward``: the constraint
``J_c(pi) <= d`` is stated in the environment's own cost units, and rescaling costs would
silently change the limit.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize

#: Default ``info`` key holding the per-step safety cost.
DEFAULT_COST_KEY = "cost"


class CostReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` fields, in SB3's order, followed by ``costs``.

    Shapes for a batch of ``B`` transitions: ``observations`` / ``next_observations``
    ``(B, *obs_shape)``, ``actions`` ``(B, action_dim)`` (scaled to [-1, 1]),
    ``dones`` ``(B, 1)`` (1 only for true terminations: time-limit truncations are 0, as in SB3),
    ``rewards`` ``(B, 1)`` (normalised when a ``VecNormalize`` env is passed),
    ``discounts`` ``None`` for 1-step samples, else the bootstrap discount ``gamma^m`` of each n-step
    sample (:class:`CostNStepReplayBuffer`), ``costs`` ``(B, 1)`` (raw env units; n-step sums there).
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    costs: th.Tensor


class CostDictReplayBufferSamples(NamedTuple):
    """SB3's ``DictReplayBufferSamples`` fields followed by ``costs`` ``(B, 1)``."""

    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    costs: th.Tensor


def _refuse_unsupported(kwargs: dict[str, Any], cls_name: str) -> None:
    """Raise a clear error for replay options whose cost handling is not implemented."""
    if "n_steps" in kwargs:
        raise ValueError(
            f"{cls_name} samples 1-step transitions (got n_steps={kwargs['n_steps']!r}); "
            "use CostNStepReplayBuffer (SACLagrangian(n_steps=...) selects it) for n-step returns."
        )
    unknown = sorted(kwargs)
    if unknown:
        raise ValueError(f"{cls_name} got unsupported keyword argument(s) {unknown}.")


def read_costs(
    infos: list[dict[str, Any]], cost_key: str, n_envs: int, dtype: np.typing.DTypeLike = np.float32
) -> np.ndarray:
    """Per-env safety costs of one vectorised step, shape ``(n_envs,)`` (``dtype``, float32 by default).

    :raises ValueError: when ``infos`` has the wrong length, an info dict lacks ``cost_key``,
        or a cost is not a finite real number.
    """
    if len(infos) != n_envs:
        raise ValueError(f"expected {n_envs} info dicts (one per env), got {len(infos)}")
    costs = np.empty(n_envs, dtype=dtype)
    for env_idx, info in enumerate(infos):
        if cost_key not in info:
            raise ValueError(
                f"info[{cost_key!r}] is missing for env {env_idx} (info keys: {sorted(info)}); "
                "a constrained algorithm needs the per-step safety cost from the environment"
            )
        value = info[cost_key]
        try:
            cost = float(value)
        except (TypeError, ValueError) as e:
            raise ValueError(f"info[{cost_key!r}]={value!r} for env {env_idx} is not a real number") from e
        if not math.isfinite(cost):
            raise ValueError(f"info[{cost_key!r}]={cost!r} for env {env_idx} is not finite")
        costs[env_idx] = cost
    return costs


class _CostColumn:
    """Mixin for SB3 replay buffers: a ``costs`` array beside ``rewards``, filled from ``infos``
    before SB3's ``add()`` advances ``pos`` (so a missing cost leaves the buffer untouched).
    Its ``__init__`` is SB3's buffer signature plus ``cost_key``; keyword arguments SB3 would
    accept but the cost column cannot honour are refused by name."""

    cost_key: str
    costs: np.ndarray
    buffer_size: int
    n_envs: int
    pos: int

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        cost_key: str = DEFAULT_COST_KEY,
        **kwargs: Any,
    ):
        _refuse_unsupported(kwargs, type(self).__name__)
        super().__init__(  # type: ignore[call-arg]
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        self._init_costs(cost_key)

    def _init_costs(self, cost_key: str) -> None:
        self.cost_key = cost_key
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs: Any, next_obs: Any, action: np.ndarray, reward: np.ndarray, done: np.ndarray,
            infos: list[dict[str, Any]]) -> None:
        self.costs[self.pos] = read_costs(infos, self.cost_key, self.n_envs)
        super().add(obs, next_obs, action, reward, done, infos)  # type: ignore[misc]


class CostReplayBuffer(_CostColumn, ReplayBuffer):
    """SB3 replay buffer with a ``costs`` array aligned with ``rewards``.

    :param buffer_size: max number of transitions (split across ``n_envs`` as in SB3)
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: SB3's memory-saving variant (next obs stored in ``observations``)
    :param handle_timeout_termination: treat ``TimeLimit.truncated`` as non-terminal (SB3 default)
    :param cost_key: ``info`` key holding the per-step safety cost (default ``"cost"``)
    """

    costs: np.ndarray

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> CostReplayBufferSamples:
        # Same assembly as SB3's ReplayBuffer._get_samples, restated so that the env index
        # drawn for each sample is also used for its cost (SB3 draws it inside the method).
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :]
        else:
            next_obs = self.next_observations[batch_inds, env_indices, :]
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        rewards = self.rewards[batch_inds, env_indices].reshape(-1, 1)
        return CostReplayBufferSamples(
            observations=self.to_torch(self._normalize_obs(self.observations[batch_inds, env_indices, :], env)),
            actions=self.to_torch(self.actions[batch_inds, env_indices, :]),
            next_observations=self.to_torch(self._normalize_obs(next_obs, env)),
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(rewards, env)),
            discounts=None,
            costs=self.to_torch(self.costs[batch_inds, env_indices].reshape(-1, 1)),  # never normalised
        )


class CostDictReplayBuffer(_CostColumn, DictReplayBuffer):
    """Dict-observation variant of :class:`CostReplayBuffer` (same parameters, same ``cost_key``)."""

    costs: np.ndarray

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> CostDictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        obs = self._normalize_obs({k: v[batch_inds, env_indices, :] for k, v in self.observations.items()}, env)
        next_obs = self._normalize_obs({k: v[batch_inds, env_indices, :] for k, v in self.next_observations.items()}, env)
        assert isinstance(obs, dict) and isinstance(next_obs, dict)
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        rewards = self.rewards[batch_inds, env_indices].reshape(-1, 1)
        return CostDictReplayBufferSamples(
            observations={k: self.to_torch(v) for k, v in obs.items()},
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations={k: self.to_torch(v) for k, v in next_obs.items()},
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(rewards, env)),
            discounts=None,
            costs=self.to_torch(self.costs[batch_inds, env_indices].reshape(-1, 1)),
        )


class CostNStepReplayBuffer(_CostColumn, NStepReplayBuffer):
    """SB3's n-step replay buffer with costs: samples carry n-step reward *and* cost sums.

    For a sampled step ``t`` with ``m <= n`` steps before the episode ends (SB3's masking, cut
    at the first termination or truncation), ``rewards = sum_{k<m} gamma^k r_{t+k}``,
    ``costs = sum_{k<m} gamma^k c_{t+k}`` (same ``gamma``, so ``gamma_c`` must equal it) and
    ``discounts = gamma^m`` bootstraps both critics from the same ``s_{t+m}``. The cost sums
    come from SB3's own n-step computation run on the cost array with the same sampled env
    indices, so rewards and costs are aggregated by one piece of code; costs are never
    normalised.

    :param n_steps: steps summed per sample (SB3's ``n_steps``)
    :param gamma: discount of both sums
    :param cost_key: ``info`` key holding the per-step safety cost (default ``"cost"``)
    """

    costs: np.ndarray

    def __init__(self, *args: Any, cost_key: str = DEFAULT_COST_KEY, **kwargs: Any):
        NStepReplayBuffer.__init__(self, *args, **kwargs)  # SB3's signature (n_steps, gamma), not the mixin's
        self._init_costs(cost_key)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> CostReplayBufferSamples:
        rng_state = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)
        np.random.set_state(rng_state)  # draw the same env indices for the cost sums
        rewards = self.rewards
        try:
            self.rewards = self.costs
            cost_samples = super()._get_samples(batch_inds, None)  # env=None: costs are never normalised
        finally:
            self.rewards = rewards
        return CostReplayBufferSamples(*samples, costs=cost_samples.rewards)
