"""SAC-Lagrangian (SACL): SB3's SAC with a cost critic and a dual-ascent Lagrange multiplier.

Section IV of the paper solves

    max_pi E_{s~D}[V_soft(s)]  s.t.  J_c(pi) < d                                       (19)

through the Lagrangian

    L(pi, lambda) = E_{s~D}[V_soft(s)] + lambda (d - J_c(pi)),                          (20)

with ``V_soft`` the entropy-regularised value (eq. (17)), ``Q_soft`` its action value (eq. (18))
and ``J_c(pi) = E[sum_t gamma_c^t c_t]`` the expected discounted auxiliary cost (eq. (16)
defines ``c_t``). Each gradient step of :meth:`SACLagrangian.train` does, top to bottom:

1. SAC's entropy-temperature step (``ent_coef="auto"``), unchanged;
2. SAC's soft Bellman step for the reward critics ``Q_soft`` (eq. (18));
3. a TD step for the cost critic, ``Q_c(s, a) <- c + gamma_c (1 - done) max_j Q_c,targ,j(s', a')``,
   ``a' ~ pi(s')``, no entropy term (``done`` excludes time-limit truncation, as in SB3);
4. the primal step on eq. (20): SAC's actor loss plus ``lambda * Q_c(s, pi(s))`` with ``lambda``
   detached (optionally divided by ``1 + lambda``);
5. Polyak updates of all target networks;
6. the dual step on eq. (20) (see :mod:`evsafe.algos.lagrange`) every ``lambda_update_interval``
   gradient steps once ``num_timesteps >= lambda_warmup_steps``.

Constraint estimate ``J_c`` for the dual step (``constraint_estimate=``):

* ``"episode"`` (default, OmniSafe's choice): the mean *undiscounted* cost sum of the last
  ``cost_window_episodes`` finished training episodes, compared with ``cost_limit`` (cost per episode).
* ``"critic"``: the batch mean of ``max_j Q_c,j(s, pi(s))`` over replay states, i.e. the paper's
  discounted ``J_c``. The per-episode limit ``d`` is converted to that scale as
  ``d_disc = d / (T (1 - gamma_c))`` with ``T = episode_length_steps``: a policy that spends its
  budget at the constant rate ``d / T`` per step has exactly this discounted cost-to-go from every
  state, because time-limit truncations are bootstrapped (SB3's ``handle_timeout_termination``),
  so ``Q_c`` is an infinite-horizon discounted sum.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import polyak_update, safe_mean
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
from torch.nn import functional as F

from evsafe.algos.buffers import (
    DEFAULT_COST_KEY,
    CostDictReplayBuffer,
    CostNStepReplayBuffer,
    CostReplayBuffer,
    CostReplayBufferSamples,
    read_costs,
)
from evsafe.algos.lagrange import LagrangeConfig, LagrangeMultiplier
from evsafe.algos.policies import MlpPolicy, MultiInputPolicy, SACLagrangianPolicy

SelfSACLagrangian = TypeVar("SelfSACLagrangian", bound="SACLagrangian")


@contextmanager
def _frozen(modules: tuple[th.nn.Module, ...], keep: th.nn.Module) -> Iterator[None]:
    """Temporarily stop autograd from computing parameter gradients of ``modules``.

    The actor loss differentiates through the critics only to reach the actor; the critics'
    parameter gradients would be discarded by their next ``zero_grad()`` anyway (as in SB3's SAC),
    so skipping them changes no number and saves the weight-gradient part of their backward pass.
    Parameters that also belong to ``keep`` (a features extractor shared with the actor) are left alone.
    """
    kept = {id(p) for p in keep.parameters()}
    params = [p for m in modules for p in m.parameters() if p.requires_grad and id(p) not in kept]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)

CONSTRAINT_ESTIMATES = ("episode", "critic")


class SACLagrangian(SAC):
    """SAC with a cost critic and a Lagrange multiplier (the paper's SACL, section IV).

    Takes every :class:`stable_baselines3.SAC` argument (``learning_rate``, ``buffer_size``,
    ``learning_starts``, ``batch_size``, ``tau``, ``gamma``, ``train_freq``, ``gradient_steps``,
    ``ent_coef``, ``target_update_interval``, ``policy_kwargs`` (with ``n_cost_critics`` and
    ``cost_net_arch`` for the cost critic), ``tensorboard_log``, ``seed``, ...) except HER, which is
    refused. ``n_steps > 1`` selects :class:`~evsafe.algos.buffers.CostNStepReplayBuffer` (n-step
    reward and cost sums with one discount, so ``gamma_c`` must equal ``gamma``). The cost critic shares SAC's ``learning_rate`` schedule, ``tau`` and
    ``target_update_interval``.

    :param cost_limit: ``d`` of eq. (19), in the env's cost units summed over one episode (>= 0).
        Required (``None`` raises).
    :param cost_key: ``info`` key of the per-step cost (default ``"cost"``; a missing key raises)
    :param gamma_c: discount of the cost critic (``None``: same as ``gamma``)
    :param constraint_estimate: ``"episode"`` or ``"critic"`` (see the module docstring)
    :param cost_window_episodes: ``N``, the number of last training episodes averaged by ``"episode"``
    :param episode_length_steps: ``T`` in env steps, required by ``"critic"`` for the limit conversion
    :param lambda_init: initial ``lambda`` (>= 0)
    :param lambda_lr: step size of the ``"gradient"`` dual update
    :param lambda_max: projection upper bound (``None``: unbounded)
    :param lambda_update: ``"gradient"`` (Adam on eq. (20), then projection) or ``"pid"``
    :param pid_kp, pid_ki, pid_kd: PID-Lagrangian gains (``lambda_update="pid"``)
    :param lambda_update_interval: dual step every this many gradient steps (k >= 1)
    :param lambda_warmup_steps: no dual step before this many env steps (``num_timesteps``)
    :param rescale_actor_loss: divide the actor loss by ``1 + lambda`` (keeps its scale bounded)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: SACLagrangianPolicy
    cost_critic: ContinuousCritic
    cost_critic_target: ContinuousCritic
    lagrange: LagrangeMultiplier

    def __init__(
        self,
        policy: str | type[SACLagrangianPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 100,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        # --- constrained-RL arguments ---
        cost_limit: float | None = None,
        cost_key: str = DEFAULT_COST_KEY,
        gamma_c: float | None = None,
        constraint_estimate: str = "episode",
        cost_window_episodes: int = 10,
        episode_length_steps: int | None = None,
        lambda_init: float = 0.0,
        lambda_lr: float = 0.01,
        lambda_max: float | None = None,
        lambda_update: str = "gradient",
        pid_kp: float = 0.0,
        pid_ki: float = 0.01,
        pid_kd: float = 0.0,
        lambda_update_interval: int = 1,
        lambda_warmup_steps: int = 0,
        rescale_actor_loss: bool = False,
        _init_setup_model: bool = True,
    ):
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        if n_steps > 1 and gamma_c is not None and gamma_c != gamma:
            raise ValueError(
                f"n-step returns sum rewards and costs with one discount: gamma_c ({gamma_c}) must equal "
                f"gamma ({gamma}) or be None when n_steps={n_steps}"
            )
        replay_buffer_kwargs = dict(replay_buffer_kwargs or {})
        if replay_buffer_kwargs.setdefault("cost_key", cost_key) != cost_key:
            raise ValueError(
                f"replay_buffer_kwargs['cost_key']={replay_buffer_kwargs['cost_key']!r} "
                f"disagrees with cost_key={cost_key!r}"
            )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=use_sde_at_warmup,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.cost_limit = cost_limit
        self.cost_key = cost_key
        self.gamma_c = gamma_c
        self.constraint_estimate = constraint_estimate
        self.cost_window_episodes = cost_window_episodes
        self.episode_length_steps = episode_length_steps
        self.lambda_init = lambda_init
        self.lambda_lr = lambda_lr
        self.lambda_max = lambda_max
        self.lambda_update = lambda_update
        self.pid_kp = pid_kp
        self.pid_ki = pid_ki
        self.pid_kd = pid_kd
        self.lambda_update_interval = lambda_update_interval
        self.lambda_warmup_steps = lambda_warmup_steps
        self.rescale_actor_loss = rescale_actor_loss
        # Per-episode cost sums of finished training episodes and running sums per env.
        self.ep_cost_buffer: deque[float] | None = None
        self._running_episode_cost: np.ndarray | None = None
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup
    def _validate_constraint_settings(self) -> None:
        if self.cost_limit is None:
            raise ValueError("SACLagrangian needs cost_limit= (the per-episode cost budget d of eq. (19))")
        if not isinstance(self.cost_limit, (int, float)) or not math.isfinite(self.cost_limit) or self.cost_limit < 0:
            raise ValueError(f"cost_limit must be a finite number >= 0, got {self.cost_limit!r}")
        if self.gamma_c is not None and not (0.0 <= self.gamma_c < 1.0):
            raise ValueError(f"gamma_c must be in [0, 1), got {self.gamma_c!r}")
        if self.constraint_estimate not in CONSTRAINT_ESTIMATES:
            raise ValueError(f"constraint_estimate must be one of {CONSTRAINT_ESTIMATES}, got {self.constraint_estimate!r}")
        if not isinstance(self.cost_window_episodes, int) or self.cost_window_episodes < 1:
            raise ValueError(f"cost_window_episodes must be a positive int, got {self.cost_window_episodes!r}")
        if self.constraint_estimate == "critic" and (
            not isinstance(self.episode_length_steps, int) or self.episode_length_steps < 1
        ):
            raise ValueError(
                'constraint_estimate="critic" needs episode_length_steps= (T, env steps per episode) to '
                f"convert the per-episode cost_limit to the discounted scale; got {self.episode_length_steps!r}"
            )
        if not isinstance(self.lambda_update_interval, int) or self.lambda_update_interval < 1:
            raise ValueError(f"lambda_update_interval must be a positive int, got {self.lambda_update_interval!r}")
        if not isinstance(self.lambda_warmup_steps, int) or self.lambda_warmup_steps < 0:
            raise ValueError(f"lambda_warmup_steps must be an int >= 0, got {self.lambda_warmup_steps!r}")

    def _setup_model(self) -> None:
        self._validate_constraint_settings()
        lagrange_config = LagrangeConfig(
            lambda_init=self.lambda_init,
            lambda_lr=self.lambda_lr,
            lambda_max=self.lambda_max,
            update=self.lambda_update,
            pid_kp=self.pid_kp,
            pid_ki=self.pid_ki,
            pid_kd=self.pid_kd,
        )
        if self.replay_buffer_class is None:
            dict_obs = isinstance(self.observation_space, spaces.Dict)
            if self.n_steps > 1:
                if dict_obs:
                    raise ValueError("n-step returns are not supported for Dict observation spaces (as in SB3)")
                self.replay_buffer_class = CostNStepReplayBuffer
                self.replay_buffer_kwargs.update({"n_steps": self.n_steps, "gamma": self.gamma})
            else:
                self.replay_buffer_class = CostDictReplayBuffer if dict_obs else CostReplayBuffer
        if issubclass(self.replay_buffer_class, HerReplayBuffer) or not issubclass(
            self.replay_buffer_class, (CostReplayBuffer, CostDictReplayBuffer, CostNStepReplayBuffer)
        ):
            raise ValueError(
                f"replay_buffer_class={self.replay_buffer_class.__name__} does not store costs; SACLagrangian "
                "needs CostReplayBuffer, CostNStepReplayBuffer or CostDictReplayBuffer (HER is not supported)"
            )
        if not (isinstance(self.policy_class, type) and issubclass(self.policy_class, SACLagrangianPolicy)):
            raise ValueError(f"policy must be a SACLagrangianPolicy (or 'MlpPolicy'), got {self.policy_class!r}")
        n_steps, self.n_steps = self.n_steps, 1  # the buffer is chosen above: keep SB3 from re-choosing it
        try:
            super()._setup_model()
        finally:
            self.n_steps = n_steps
        self.lagrange = LagrangeMultiplier(lagrange_config).to(self.device)
        if self.ep_cost_buffer is None:
            self.ep_cost_buffer = deque(maxlen=max(self._stats_window_size, self.cost_window_episodes))

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.cost_critic = self.policy.cost_critic
        self.cost_critic_target = self.policy.cost_critic_target

    # ------------------------------------------------------------ properties
    @property
    def lagrange_multiplier(self) -> float:
        """Current Lagrange multiplier ``lambda`` of eq. (20) (dimensionless, >= 0)."""
        return self.lagrange.value

    @property
    def cost_gamma(self) -> float:
        """Discount of the cost critic, ``gamma_c`` (``gamma`` unless set)."""
        return float(self.gamma if self.gamma_c is None else self.gamma_c)

    @property
    def scaled_cost_limit(self) -> float:
        """``d`` on the scale of the constraint estimate: per episode, or ``d / (T (1 - gamma_c))``."""
        assert self.cost_limit is not None
        if self.constraint_estimate == "episode":
            return float(self.cost_limit)
        assert self.episode_length_steps is not None
        return float(self.cost_limit) / (self.episode_length_steps * (1.0 - self.cost_gamma))

    def episode_cost_estimate(self) -> float | None:
        """Mean cost sum of the last ``cost_window_episodes`` finished training episodes (or ``None``)."""
        if not self.ep_cost_buffer:
            return None
        window = list(self.ep_cost_buffer)[-self.cost_window_episodes :]
        return float(np.mean(window))

    # ------------------------------------------------------------- training
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)  # SAC's lr schedule, also for the cost critic

        stats: dict[str, list[th.Tensor]] = {
            k: [] for k in ("ent_coef", "ent_coef_loss", "critic_loss", "cost_critic_loss", "actor_loss", "qc_pi")
        }
        dual: dict[str, list[float]] = {"lambda_loss": [], "constraint_estimate": []}
        gamma_c = self.cost_gamma

        for gradient_step in range(gradient_steps):
            data: CostReplayBufferSamples = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr,assignment]
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)

            # 1. entropy temperature alpha (SAC, ent_coef="auto"): keep H(pi) near the target entropy.
            ent_coef = self._entropy_coefficient_step(log_prob, stats)

            # n-step samples (n_steps > 1) carry summed rewards / costs and their bootstrap discount gamma^m
            discount = self.gamma if data.discounts is None else data.discounts
            discount_c = gamma_c if data.discounts is None else data.discounts
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                # 2. soft Bellman target of Q_soft, eq. (18): r + gamma (1 - done) (min_i Q_targ,i(s',a') - alpha log pi(a'|s'))
                next_q = th.min(th.cat(self.critic_target(data.next_observations, next_actions), dim=1), dim=1, keepdim=True).values
                target_q = data.rewards + (1 - data.dones) * discount * (next_q - ent_coef * next_log_prob.reshape(-1, 1))
                # 3. cost TD target, J_c of eq. (19): c + gamma_c (1 - done) max_j Q_c,targ,j(s', a'), no entropy term
                next_qc = self.policy.cost_value(data.next_observations, next_actions, target=True)
                target_qc = data.costs + (1 - data.dones) * discount_c * next_qc

            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in self.critic(data.observations, data.actions))
            self._optimizer_step(self.critic.optimizer, critic_loss)  # type: ignore[arg-type]
            cost_critic_loss = 0.5 * sum(F.mse_loss(qc, target_qc) for qc in self.cost_critic(data.observations, data.actions))
            self._optimizer_step(self.cost_critic.optimizer, cost_critic_loss)  # type: ignore[arg-type]

            # 4. primal step on eq. (20): minimise E[alpha log pi - min_i Q_i(s, pi(s)) + lambda Q_c(s, pi(s))],
            #    i.e. maximise V_soft (eq. (17)) - lambda J_c, with lambda held fixed (detached).
            lam = self.lagrange.detached()
            with _frozen((self.critic, self.cost_critic), keep=self.actor):  # gradients flow to the actor only
                q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1, keepdim=True).values
                qc_pi = self.policy.cost_value(data.observations, actions_pi)
            actor_loss = (ent_coef * log_prob - q_pi + lam * qc_pi).mean()
            if self.rescale_actor_loss:
                actor_loss = actor_loss / (1.0 + lam)
            self._optimizer_step(self.actor.optimizer, actor_loss)

            # 5. target networks (Polyak averaging, SAC's tau and interval)
            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
                polyak_update(self.cost_critic.parameters(), self.cost_critic_target.parameters(), self.tau)

            # 6. dual step on eq. (20): lambda <- proj_[0, lambda_max](lambda + lr (J_c - d)) (or PID)
            if (self._n_updates + gradient_step) % self.lambda_update_interval == 0 and (
                self.num_timesteps >= self.lambda_warmup_steps
            ):
                if self.constraint_estimate == "critic":
                    j_c: float | None = float(qc_pi.detach().mean())
                else:
                    j_c = self.episode_cost_estimate()
                if j_c is not None:
                    dual["lambda_loss"].append(self.lagrange.update(j_c, self.scaled_cost_limit))
                    dual["constraint_estimate"].append(j_c)

            for key, value in (
                ("ent_coef", ent_coef),
                ("critic_loss", critic_loss),
                ("cost_critic_loss", cost_critic_loss),
                ("actor_loss", actor_loss),
                ("qc_pi", qc_pi.mean()),
            ):
                stats[key].append(value.detach())  # type: ignore[union-attr]

        self._n_updates += gradient_steps
        self._record_train_stats(stats, dual)

    def _entropy_coefficient_step(self, log_prob: th.Tensor, stats: dict[str, list[th.Tensor]]) -> th.Tensor:
        """SAC's temperature update (unchanged); returns the detached alpha for this gradient step."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        assert isinstance(self.target_entropy, float)
        ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        self._optimizer_step(self.ent_coef_optimizer, ent_coef_loss)
        stats["ent_coef_loss"].append(ent_coef_loss.detach())
        return ent_coef

    @staticmethod
    def _optimizer_step(optimizer: th.optim.Optimizer, loss: th.Tensor) -> None:
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    def _record_train_stats(self, stats: dict[str, list[th.Tensor]], dual: dict[str, list[float]]) -> None:
        def mean(values: list[th.Tensor]) -> float:
            return float(th.stack(values).mean())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", mean(stats["ent_coef"]))
        self.logger.record("train/actor_loss", mean(stats["actor_loss"]))
        self.logger.record("train/critic_loss", mean(stats["critic_loss"]))
        if stats["ent_coef_loss"]:
            self.logger.record("train/ent_coef_loss", mean(stats["ent_coef_loss"]))
        self.logger.record("train/cost_critic_loss", mean(stats["cost_critic_loss"]))
        self.logger.record("train/qc_mean", mean(stats["qc_pi"]))
        self.logger.record("train/lambda", self.lagrange_multiplier)
        if dual["constraint_estimate"]:
            self.logger.record("train/lambda_loss", float(np.mean(dual["lambda_loss"])))
            self.logger.record("train/constraint_estimate", float(np.mean(dual["constraint_estimate"])))
            self.logger.record("train/cost_limit", self.scaled_cost_limit)

    # ------------------------------------------------- episode cost tracking
    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        env_will_reset = reset_num_timesteps or self._last_obs is None
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if reset_num_timesteps or self.ep_cost_buffer is None:
            self.ep_cost_buffer = deque(maxlen=max(self._stats_window_size, self.cost_window_episodes))
        n_envs = self.n_envs
        if env_will_reset or self._running_episode_cost is None or self._running_episode_cost.shape != (n_envs,):
            self._running_episode_cost = np.zeros(n_envs, dtype=np.float64)
        return result

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        if dones is None:  # called without episode boundaries: nothing to accumulate
            return
        assert self._running_episode_cost is not None and self.ep_cost_buffer is not None
        self._running_episode_cost += read_costs(infos, self.cost_key, len(infos), dtype=np.float64)
        for env_idx in np.flatnonzero(dones):
            self.ep_cost_buffer.append(float(self._running_episode_cost[env_idx]))
            self._running_episode_cost[env_idx] = 0.0

    def dump_logs(self) -> None:
        if self.ep_cost_buffer:
            self.logger.record("rollout/ep_cost_mean", safe_mean(list(self.ep_cost_buffer)))
        super().dump_logs()

    def learn(
        self: SelfSACLagrangian,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "SACLagrangian",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfSACLagrangian:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    # ------------------------------------------------------------ save/load
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "cost_critic", "cost_critic_target", "lagrange"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, torch_variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "cost_critic.optimizer", "lagrange"]
        if self.lagrange.optimizer is not None:
            state_dicts.append("lagrange.optimizer")
        return state_dicts, torch_variables
