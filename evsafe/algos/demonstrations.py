"""Demonstrations: the AC-safe oracle's train-day schedules, replayed in the learner's own action
space, as a warm start of SACL, SAC and DDPG.

The learners' actions (``action_mode="deadline_g2v"``, one action per station) cannot copy the
oracle's per-charger powers, so each step is *tracked*: the action whose mapped station power is
closest to the oracle's planned station charging power (:func:`tracking_action`). How much of
the oracle's saving that keeps is measured in docs/tuning.md (``experiments/ablate.py --references``).

The warm start (:class:`DemonstrationWarmStart`, an SB3 callback, ``train.demonstrations:
oracle``) runs at the start of ``learn`` and is the same for all three algorithms:

1. the demonstration transitions, collected in the training env itself (same wrappers, so
   rewards carry the energy credit and, for SAC / DDPG, the cost penalty; ``info["cost"]`` for
   SACL's cost column), are added to the replay buffer in days of ``n_envs``;
2. behaviour cloning: ``bc_steps`` Adam steps on ``||mu(s) - a_demo||^2`` for the actor's
   deterministic action ``mu(s)`` (SAC / SACL: ``tanh`` of the Gaussian mean; DDPG: the actor),
   then DDPG's target actor is copied;
3. critic warm-up: ``critic_steps`` of the algorithm's own ``train()`` with the actor's optimiser
   frozen, so the reward (and SACL's cost) critics evaluate the cloned policy before the actor
   follows them.

The plans come from the oracle (:func:`evsafe.training.demonstrations.oracle_plans`, which reads
the experiment's config): this module takes them as arrays.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from evsafe.envs import physics


class Demonstrations(NamedTuple):
    """Transitions of whole days, in the training env's spaces and reward units.

    Shapes: ``observations`` / ``next_observations`` ``(n_days, T, obs_dim)``, ``actions``
    ``(n_days, T, act_dim)`` in ``[-1, 1]``, ``rewards`` ``(n_days, T)`` (AUD, as the training
    env pays them), ``costs`` ``(n_days, T)`` (eq. (16) cost units), ``dones`` ``(n_days, T)``
    (True at the day's last step); ``days``: the train-day indices.
    """

    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    costs: np.ndarray
    dones: np.ndarray
    days: tuple[int, ...]


def tracking_action(env: Any, charger_kw: np.ndarray) -> np.ndarray:
    """The action of ``env`` (an :class:`~evsafe.envs.EVChargingGridEnv` at its current step)
    whose applied charging power is closest to ``charger_kw`` (kW per charger, shape
    ``(n_chargers,)``; negative entries count as 0).

    ``deadline_g2v`` maps an action ``a`` linearly onto ``p_must + (a + 1) / 2 (p_fast -
    p_must)`` per charger, so the least-squares fit of each action unit's (station, fleet or
    charger) summed power is closed-form: ``(a + 1) / 2 = clip((P - sum p_must) / sum (p_fast -
    p_must), 0, 1)``. Units with no span (nothing to decide) get ``a = -1``. Trading actions,
    where the agent has them, are the greedy rule's.

    Raises:
        ValueError: ``env`` is not in ``action_mode="deadline_g2v"``, or ``charger_kw`` has the
            wrong shape or non-finite entries.
    """
    cfg = env.config
    if cfg.action_mode != "deadline_g2v":
        raise ValueError(f"tracking_action: needs action_mode 'deadline_g2v', got {cfg.action_mode!r}")
    target = np.asarray(charger_kw, dtype=float)
    if target.shape != (env.n_chargers,) or not np.all(np.isfinite(target)):
        raise ValueError(f"tracking_action: charger_kw must be {env.n_chargers} finite kW values, got shape {target.shape}")
    # the env's own mapping at the two ends of the action range: p_must (a = -1) and p_fast (a = +1)
    n_act = env.n_charger_actions + env.n_trade_actions
    p_lo = env.charger_request(np.full(n_act, -1.0)).p_kw
    p_hi = env.charger_request(np.full(n_act, 1.0)).p_kw
    unit = {"station": env.charger_station, "fleet": np.zeros(env.n_chargers, dtype=int),
            "charger": np.arange(env.n_chargers)}[cfg.action_granularity]
    n_units = env.n_charger_actions
    lo = np.bincount(unit, p_lo, minlength=n_units)
    span = np.bincount(unit, p_hi - p_lo, minlength=n_units)
    want = np.bincount(unit, np.maximum(target, 0.0), minlength=n_units)
    frac = np.where(span > 1e-9, np.clip((want - lo) / np.where(span > 1e-9, span, 1.0), 0.0, 1.0), 0.0)
    action = 2.0 * frac - 1.0
    if env.n_trade_actions:
        trade = physics.greedy_trade_action(float(env._buy[env.t]), float(env._sell[env.t]))
        action = np.concatenate([action, np.full(env.n_trade_actions, trade)])
    return action.astype(np.float32)


def collect_demonstrations(env: gym.Env, plans: dict[int, np.ndarray]) -> Demonstrations:
    """Replay each plan (train day -> charger kW, ``(T, n_chargers)``) in ``env`` (the wrapped
    training env) with :func:`tracking_action`; the transitions as the learner would see them."""
    base = env.unwrapped
    obs_l, next_l, act_l, rew_l, cost_l, done_l = [], [], [], [], [], []
    for d in sorted(plans):
        obs, _ = env.reset(options={"split": "train", "day": d})
        plan = plans[d]
        o, n, a, r, c, dn = [], [], [], [], [], []
        done = False
        while not done:
            action = tracking_action(base, plan[base.t])
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = bool(terminated or truncated)
            o.append(obs), n.append(next_obs), a.append(action), r.append(float(reward))
            c.append(float(info["cost"])), dn.append(done)
            obs = next_obs
        obs_l.append(o), next_l.append(n), act_l.append(a), rew_l.append(r), cost_l.append(c), done_l.append(dn)
    return Demonstrations(np.asarray(obs_l, np.float32), np.asarray(next_l, np.float32), np.asarray(act_l, np.float32),
                          np.asarray(rew_l), np.asarray(cost_l), np.asarray(done_l, bool), tuple(sorted(plans)))


def add_to_replay_buffer(model: BaseAlgorithm, demos: Demonstrations) -> int:
    """Add ``demos`` to ``model.replay_buffer`` as ``n_envs`` days side by side (the buffer's
    layout); returns the number of transitions added. Days beyond a multiple of ``n_envs`` are
    not added (the count says so)."""
    n_envs = model.n_envs
    n_days = (len(demos.days) // n_envs) * n_envs
    for start in range(0, n_days, n_envs):
        sl = slice(start, start + n_envs)
        for t in range(demos.actions.shape[1]):
            infos = [{"cost": float(c)} for c in demos.costs[sl, t]]
            model.replay_buffer.add(demos.observations[sl, t], demos.next_observations[sl, t], demos.actions[sl, t],
                                    demos.rewards[sl, t], demos.dones[sl, t], infos)
    return n_days * demos.actions.shape[1]


def _deterministic_action(model: BaseAlgorithm, obs: th.Tensor) -> th.Tensor:
    """``mu(s)`` in ``[-1, 1]``, with gradient: SAC's squashed mean, or DDPG / TD3's actor."""
    actor = model.actor
    if hasattr(actor, "get_action_dist_params"):  # SAC family: tanh(mean) of the Gaussian
        mean, _, _ = actor.get_action_dist_params(obs)
        return th.tanh(mean)
    return actor(obs)


def behaviour_clone(model: BaseAlgorithm, demos: Demonstrations, steps: int, batch_size: int) -> float:
    """``steps`` Adam steps (the model's learning rate) on the mean squared distance of the actor's
    deterministic action to the demonstrated one; returns the last batch loss. The target
    actor of DDPG / TD3 is then set equal to the actor."""
    obs = th.as_tensor(demos.observations.reshape(-1, demos.observations.shape[-1]), device=model.device)
    act = th.as_tensor(demos.actions.reshape(-1, demos.actions.shape[-1]), device=model.device)
    actor = model.actor
    optimizer = th.optim.Adam(actor.parameters(), lr=model.lr_schedule(1.0))
    generator = th.Generator().manual_seed(int(model.seed or 0))
    loss = th.zeros(())
    for _ in range(steps):
        idx = th.randint(0, obs.shape[0], (batch_size,), generator=generator)
        loss = ((_deterministic_action(model, obs[idx]) - act[idx]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    if getattr(model, "actor_target", None) is not None:
        model.actor_target.load_state_dict(actor.state_dict())
    return float(loss.detach())


class _FrozenOptimizer:
    """Stands in for the actor's optimiser during the critic warm-up: gradients are computed and
    cleared as usual, no step is taken."""

    def __init__(self, optimizer: th.optim.Optimizer) -> None:
        self.optimizer = optimizer
        self.param_groups = optimizer.param_groups

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.optimizer.zero_grad(set_to_none=set_to_none)

    def step(self, closure: Any = None) -> None:
        return None


def warm_up_critics(model: BaseAlgorithm, steps: int) -> None:
    """``steps`` gradient steps of the model's own ``train()`` with the actor held fixed."""
    if steps <= 0:
        return
    real = model.actor.optimizer
    model.actor.optimizer = _FrozenOptimizer(real)
    try:
        model.train(gradient_steps=steps, batch_size=model.batch_size)
    finally:
        model.actor.optimizer = real


class DemonstrationWarmStart(BaseCallback):
    """At the start of training: demonstrations into the replay buffer, behaviour cloning of the
    actor and a critic warm-up (module docstring). Writes what it did to ``report`` (a dict the
    caller stores in ``run.json``) and logs ``demo/bc_loss``, ``demo/transitions``."""

    def __init__(self, demos: Demonstrations, bc_steps: int, critic_steps: int, report: dict[str, Any] | None = None):
        super().__init__()
        self.demos, self.bc_steps, self.critic_steps = demos, int(bc_steps), int(critic_steps)
        self.report = report if report is not None else {}

    def _on_training_start(self) -> None:
        added = add_to_replay_buffer(self.model, self.demos)
        bc_loss = behaviour_clone(self.model, self.demos, self.bc_steps, self.model.batch_size)
        warm_up_critics(self.model, self.critic_steps)
        self.report.update(demo_days=len(self.demos.days), demo_transitions=added, demo_bc_loss=bc_loss,
                           demo_reward_per_day=float(self.demos.rewards.sum(axis=1).mean()))
        self.logger.record("demo/bc_loss", bc_loss)
        self.logger.record("demo/transitions", added)

    def _on_step(self) -> bool:
        return True
