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
   steps 2 and 3 share one backward pass (their graphs are disjoint);
4. the primal step on eq. (20): SAC's actor loss plus ``lambda * Q_c(s, pi(s))`` with ``lambda``
   detached (optionally divided by ``1 + lambda``); with ``lambda_model="network"`` the multiplier is
   ``lambda(s)``, per sample;
5. Polyak updates of all target networks;
6. the dual step on eq. (20) (see :mod:`evsafe.algos.lagrange`) every ``lambda_update_interval``
   gradient steps once ``num_timesteps >= lambda_warmup_steps``.

Constraint estimate ``J_c`` for the dual step (``constraint_estimate=``):

* ``"episode"`` (default, OmniSafe's choice): the mean *undiscounted* cost sum of the last
  ``cost_window_episodes`` finished training episodes, compared with ``cost_limit`` (cost per episode).
* ``"critic"``: the batch mean of ``max_j Q_c,j(s, pi(s))`` over replay states, i.e. the paper's
  discounted ``J_c``, compared with the discounted budget of a policy that spends the per-episode
  limit ``d`` at the constant rate ``d / T`` per step (``T = episode_length_steps``), counted from
  the start of an episode:

  - ``episode_end="terminated"`` (default; ``EVChargingGridEnv`` ends each day with ``terminated=True``,
    nothing is bootstrapped past the last step): ``d_disc = (d / T) sum_{t<T} gamma_c^t
    = (d / T) (1 - gamma_c^T) / (1 - gamma_c)``, e.g. ``61.9 d / T`` for ``gamma_c = 0.99``, ``T = 96``;
  - ``episode_end="truncated"`` (time-limit truncation, bootstrapped by SB3's
    ``handle_timeout_termination``, e.g. :class:`~evsafe.algos.TradeoffCMDP`): ``Q_c`` is an
    infinite-horizon sum and ``d_disc = (d / T) / (1 - gamma_c)``.

  This is the usual SAC-Lagrangian conversion (e.g. WCSAC). The replay states are spread over the
  whole episode and, with ``"terminated"``, late states have less cost-to-go than ``s_0``, so the
  batch mean is below ``J_c(s_0)`` for the same policy: the constraint is then somewhat looser than
  the per-episode limit.

With ``lambda_model="network"`` the dual step trains ``lambda(s)`` on
``E_s[lambda(s) (d - J_c(s))]``: ``J_c(s) = max_j Q_c,j(s, pi(s))`` per replay state for
``"critic"`` (a state-wise constraint on the same ``d_disc`` scale), and the one episode estimate
for every state for ``"episode"`` (then ``lambda(s)`` rises or falls everywhere together).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from contextlib import nullcontext
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, PyTorchObs, Schedule
from stable_baselines3.common.utils import polyak_update, safe_mean
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer
from torch.nn import functional as F

from evsafe.algos.buffers import (
    DEFAULT_COST_KEY,
    CostDictReplayBuffer,
    CostDictReplayBufferSamples,
    CostNStepReplayBuffer,
    CostReplayBuffer,
    CostReplayBufferSamples,
    read_costs,
)
from evsafe.algos.fast_update import (
    frozen,
    fused_adam_available,
    lerp_,
    set_entropy_gradient,
    trainable_params_except,
    with_fused_adam,
)
from evsafe.algos.lagrange import (
    DEFAULT_LAMBDA_INIT,
    DEFAULT_LAMBDA_LR,
    DEFAULT_LAMBDA_MAX,
    DEFAULT_LAMBDA_MODEL,
    DEFAULT_LAMBDA_UPDATE,
    DEFAULT_PID_KD,
    DEFAULT_PID_KI,
    DEFAULT_PID_KP,
    LAMBDA_MODELS,
    LagrangeConfig,
    LagrangeMultiplier,
    LagrangeNetwork,
)
from evsafe.algos.policies import MlpPolicy, MultiInputPolicy, SACLagrangianPolicy

SelfSACLagrangian = TypeVar("SelfSACLagrangian", bound="SACLagrangian")

CONSTRAINT_ESTIMATES = ("episode", "critic")
EPISODE_ENDS = ("terminated", "truncated")


class SACLagrangian(SAC):
    """SAC with a cost critic and a Lagrange multiplier (the paper's SACL, section IV).

    Takes every :class:`stable_baselines3.SAC` argument (``learning_rate``, ``buffer_size``,
    ``learning_starts``, ``batch_size``, ``tau``, ``gamma``, ``train_freq``, ``gradient_steps``,
    ``ent_coef``, ``target_update_interval``, ``policy_kwargs`` (with ``n_cost_critics`` and
    ``cost_net_arch`` for the cost critic), ``tensorboard_log``, ``seed``, ...) except HER, which is
    refused. ``n_steps > 1`` selects :class:`~evsafe.algos.buffers.CostNStepReplayBuffer` (n-step
    reward and cost sums with one discount, so ``gamma_c`` must equal ``gamma``). The cost critic
    shares SAC's ``learning_rate`` schedule, ``tau`` and ``target_update_interval``. Adam / AdamW
    policy optimisers use PyTorch's fused implementation where the device supports it (same update,
    fewer kernel calls) unless ``policy_kwargs["optimizer_kwargs"]`` sets ``fused`` or ``foreach``;
    that and the other speed-only mechanics live in :mod:`evsafe.algos.fast_update`, behind
    ``fast_update``.

    :param cost_limit: ``d`` of eq. (19), in the env's cost units summed over one episode (>= 0).
        Required (``None`` raises).
    :param cost_key: ``info`` key of the per-step cost (default ``"cost"``; a missing key raises)
    :param gamma_c: discount of the cost critic (``None``: same as ``gamma``)
    :param constraint_estimate: ``"episode"`` or ``"critic"`` (see the module docstring)
    :param cost_window_episodes: ``N``, the number of last training episodes averaged by ``"episode"``
    :param episode_length_steps: ``T`` in env steps per episode (96 for a day of 15-min steps),
        required by ``"critic"`` for the limit conversion
    :param episode_end: how episodes end, for the ``"critic"`` conversion: ``"terminated"`` (default,
        not bootstrapped, as in ``EVChargingGridEnv``) or ``"truncated"`` (time limit, bootstrapped).
        A finished training episode that disagrees (or whose length is not ``T``) triggers a warning.
    :param lambda_model: ``"scalar"`` (default: one ``lambda``) or ``"network"`` (the paper's Lagrange
        network ``lambda(s)``, see :class:`~evsafe.algos.lagrange.LagrangeNetwork`)
    :param lambda_net_arch: hidden layers of the Lagrange network (``None``: the actor's, SB3 default
        ``[256, 256]``, as the paper uses one two-hidden-layer ReLU architecture for all networks)
    :param lambda_init: initial ``lambda`` (>= 0; the network starts at ``max(lambda_init, 0.01)``)
    :param lambda_lr: step size of the ``"gradient"`` and ``"relative"`` dual updates (the network's Adam learning rate)
    :param lambda_max: projection upper bound (``None``: unbounded)
    :param lambda_update: ``"gradient"`` (Adam on eq. (20), then projection), ``"pid"`` or ``"relative"`` (a plain
        step on ``(J_c - d) / d``; both scalar only)
    :param pid_kp, pid_ki, pid_kd: PID-Lagrangian gains (``lambda_update="pid"``)
    :param lambda_update_interval: dual step every this many gradient steps (k >= 1)
    :param lambda_warmup_steps: no dual step before this many env steps (``num_timesteps``)
    :param rescale_actor_loss: divide the actor loss by ``1 + lambda`` (keeps its scale bounded)
    :param fast_update: ``True`` (default): the speed-only mechanics of :mod:`evsafe.algos.fast_update`
        (fused Adam, frozen critic weights in the actor step, one multi-tensor Polyak call, the
        temperature gradient set directly); ``False``: the plain PyTorch / SB3 operations, the same
        update up to float rounding
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    policy: SACLagrangianPolicy
    cost_critic: ContinuousCritic
    cost_critic_target: ContinuousCritic
    lagrange: LagrangeMultiplier | LagrangeNetwork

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
        episode_end: str = "terminated",
        lambda_model: str = DEFAULT_LAMBDA_MODEL,
        lambda_net_arch: list[int] | None = None,
        lambda_init: float = DEFAULT_LAMBDA_INIT,
        lambda_lr: float = DEFAULT_LAMBDA_LR,
        lambda_max: float | None = DEFAULT_LAMBDA_MAX,
        lambda_update: str = DEFAULT_LAMBDA_UPDATE,
        pid_kp: float = DEFAULT_PID_KP,
        pid_ki: float = DEFAULT_PID_KI,
        pid_kd: float = DEFAULT_PID_KD,
        lambda_update_interval: int = 1,
        lambda_warmup_steps: int = 0,
        rescale_actor_loss: bool = False,
        fast_update: bool = True,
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
        self.episode_end = episode_end
        self.lambda_model = lambda_model
        self.lambda_net_arch = lambda_net_arch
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
        self.fast_update = fast_update
        # Per-episode cost sums of finished training episodes and running sums / lengths per env.
        self.ep_cost_buffer: deque[float] | None = None
        self._running_episode_cost: np.ndarray | None = None
        self._running_episode_length: np.ndarray | None = None
        self._warned_episode_end = False
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup
    def _validate_constraint_settings(self) -> None:
        if self.cost_limit is None:
            raise ValueError("SACLagrangian needs cost_limit= (the per-episode cost budget d of eq. (19))")
        if not isinstance(self.cost_limit, (int, float)) or not math.isfinite(self.cost_limit) or self.cost_limit < 0:
            raise ValueError(f"cost_limit must be a finite number >= 0, got {self.cost_limit!r}")
        if self.lambda_update == "relative" and not self.cost_limit > 0:
            raise ValueError(f'lambda_update="relative" steps on (J_c - d) / d: cost_limit must be > 0, got {self.cost_limit!r}')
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
        if self.episode_end not in EPISODE_ENDS:
            raise ValueError(f"episode_end must be one of {EPISODE_ENDS}, got {self.episode_end!r}")
        if self.lambda_model not in LAMBDA_MODELS:
            raise ValueError(f"lambda_model must be one of {LAMBDA_MODELS}, got {self.lambda_model!r}")
        if self.lambda_model == "network" and self.lambda_update != "gradient":
            raise ValueError(
                f'lambda_model="network" is trained by gradient steps: lambda_update must be "gradient", got {self.lambda_update!r}'
            )
        if not isinstance(self.lambda_update_interval, int) or self.lambda_update_interval < 1:
            raise ValueError(f"lambda_update_interval must be a positive int, got {self.lambda_update_interval!r}")
        if not isinstance(self.lambda_warmup_steps, int) or self.lambda_warmup_steps < 0:
            raise ValueError(f"lambda_warmup_steps must be an int >= 0, got {self.lambda_warmup_steps!r}")

    def _policy_kwargs_for_device(self) -> dict[str, Any]:
        """``policy_kwargs`` with fused Adam where supported and ``fast_update`` (:func:`~evsafe.algos.fast_update.with_fused_adam`).

        Only the policy built now gets it (``self.policy_kwargs`` is saved unchanged), so a model
        saved on one device and loaded on another decides again.
        """
        return with_fused_adam(self.policy_kwargs, self.device.type) if self.fast_update else dict(self.policy_kwargs)

    def _setup_model(self) -> None:
        self._validate_constraint_settings()
        if not isinstance(self.fast_update, bool):
            raise ValueError(f"fast_update must be true or false, got {self.fast_update!r}")
        fused = {"fused": True} if self.fast_update and fused_adam_available(self.device.type) else {}
        lagrange_config = LagrangeConfig(
            lambda_init=self.lambda_init,
            lambda_lr=self.lambda_lr,
            lambda_max=self.lambda_max,
            update=self.lambda_update,
            pid_kp=self.pid_kp,
            pid_ki=self.pid_ki,
            pid_kd=self.pid_kd,
            optimizer_kwargs=fused,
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
        # SB3 must neither re-choose the buffer (n_steps) nor save the device-dependent optimiser choice.
        n_steps, self.n_steps = self.n_steps, 1
        policy_kwargs, self.policy_kwargs = self.policy_kwargs, self._policy_kwargs_for_device()
        try:
            super()._setup_model()
        finally:
            self.n_steps = n_steps
            self.policy_kwargs = policy_kwargs
        if self.ent_coef_optimizer is not None and fused:  # SAC's temperature optimiser, same settings, fused
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1), **fused)  # type: ignore[list-item]
        if self.lambda_model == "network":
            net_arch = self.lambda_net_arch if self.lambda_net_arch is not None else self.policy.actor_kwargs["net_arch"]
            self.lagrange = LagrangeNetwork(
                self.observation_space, lagrange_config, list(net_arch), normalize_images=self.policy.normalize_images
            ).to(self.device)
        else:
            self.lagrange = LagrangeMultiplier(lagrange_config).to(self.device)
        if self.ep_cost_buffer is None:
            self.ep_cost_buffer = deque(maxlen=max(self._stats_window_size, self.cost_window_episodes))

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.cost_critic = self.policy.cost_critic
        self.cost_critic_target = self.policy.cost_critic_target
        # Parameter lists used by every gradient step (load() and .to(device) keep these Parameter objects):
        # online / target critics for Polyak averaging, and the critic parameters frozen in the actor step.
        self._polyak_params = (
            [*self.critic.parameters(), *self.cost_critic.parameters()],
            [*self.critic_target.parameters(), *self.cost_critic_target.parameters()],
        )
        self._actor_step_frozen = trainable_params_except((self.critic, self.cost_critic), keep=self.actor)

    # ------------------------------------------------------------ properties
    @property
    def lagrange_multiplier(self) -> float:
        """Current Lagrange multiplier ``lambda`` of eq. (20) (dimensionless, >= 0).

        With ``lambda_model="network"``: the batch mean of ``lambda(s)`` at the last gradient step
        (saved with the model); :meth:`lagrange_multiplier_at` gives ``lambda(s)`` per state.
        """
        return self.lagrange.value

    def lagrange_multiplier_at(self, observation: np.ndarray | dict[str, np.ndarray]) -> np.ndarray:
        """``lambda(s)`` for one observation or a batch (as the env returns them), shape ``(n,)``.

        Constant over states for ``lambda_model="scalar"``.
        """
        obs_tensor, _ = self.policy.obs_to_tensor(observation)
        with th.no_grad():
            if isinstance(self.lagrange, LagrangeNetwork):
                lam = self.lagrange(obs_tensor).reshape(-1)
            else:
                n = len(next(iter(obs_tensor.values())) if isinstance(obs_tensor, dict) else obs_tensor)
                lam = self.lagrange.detached().expand(n)
        return lam.cpu().numpy()

    @property
    def cost_gamma(self) -> float:
        """Discount of the cost critic, ``gamma_c`` (``gamma`` unless set)."""
        return float(self.gamma if self.gamma_c is None else self.gamma_c)

    @property
    def scaled_cost_limit(self) -> float:
        """``d`` on the scale of the constraint estimate (module docstring).

        ``"episode"``: ``d`` (cost per episode). ``"critic"``: ``(d / T) sum_{t<T} gamma_c^t`` for
        ``episode_end="terminated"``, ``(d / T) / (1 - gamma_c)`` for ``"truncated"`` (discounted cost units).
        """
        assert self.cost_limit is not None
        if self.constraint_estimate == "episode":
            return float(self.cost_limit)
        assert self.episode_length_steps is not None
        T, gamma_c = self.episode_length_steps, self.cost_gamma
        horizon_sum = (1.0 - gamma_c**T) / (1.0 - gamma_c) if self.episode_end == "terminated" else 1.0 / (1.0 - gamma_c)
        return float(self.cost_limit) / T * horizon_sum

    def episode_cost_estimate(self) -> float | None:
        """Mean cost sum of the last ``cost_window_episodes`` finished training episodes (or ``None``)."""
        if not self.ep_cost_buffer:
            return None
        window = list(self.ep_cost_buffer)[-self.cost_window_episodes :]
        return float(np.mean(window))

    # ------------------------------------------------------------- training
    def _critic_targets(
        self, data: CostReplayBufferSamples | CostDictReplayBufferSamples, ent_coef: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """TD targets of the reward critics (eq. (18)) and of the cost critic, each ``(B, 1)``, no gradient.

        1-step samples bootstrap with ``gamma`` (``gamma_c``); n-step samples (``n_steps > 1``) carry
        summed rewards / costs and their own bootstrap discount ``gamma^m`` in ``data.discounts``.
        """
        discount = self.gamma if data.discounts is None else data.discounts
        discount_c = self.cost_gamma if data.discounts is None else data.discounts
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
            # soft Bellman target of Q_soft, eq. (18): r + gamma (1 - done) (min_i Q_targ,i(s',a') - alpha log pi(a'|s'))
            next_q = th.min(th.cat(self.critic_target(data.next_observations, next_actions), dim=1), dim=1, keepdim=True).values
            target_q = data.rewards + (1 - data.dones) * discount * (next_q - ent_coef * next_log_prob.reshape(-1, 1))
            # cost TD target for J_c of eq. (19): c + gamma_c (1 - done) max_j Q_c,targ,j(s', a'), same a', no entropy term
            next_qc = self.policy.cost_value(data.next_observations, next_actions, target=True)
            target_qc = data.costs + (1 - data.dones) * discount_c * next_qc
        return target_q, target_qc

    def _multiplier(self, obs: PyTorchObs) -> th.Tensor:
        """``lambda`` for the batch: a detached 0-d tensor (scalar), or ``lambda(s)`` ``(B, 1)`` with its graph (network)."""
        if isinstance(self.lagrange, LagrangeNetwork):
            return self.lagrange(obs)
        return self.lagrange.detached()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)  # SAC's lr schedule, also for the cost critic

        stats: dict[str, list[th.Tensor]] = {
            k: [] for k in ("ent_coef", "ent_coef_loss", "critic_loss", "cost_critic_loss", "actor_loss", "qc_pi", "lambda")
        }
        dual: dict[str, list[float]] = {"lambda_loss": [], "constraint_estimate": []}
        network = isinstance(self.lagrange, LagrangeNetwork)
        cost_limit = self.scaled_cost_limit
        episode_estimate = self.episode_cost_estimate()  # no episode ends during train()
        online_params, target_params = self._polyak_params  # reward and cost critics, one multi-tensor call

        for gradient_step in range(gradient_steps):
            data: CostReplayBufferSamples = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr,assignment]
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)

            # 1. entropy temperature alpha (SAC, ent_coef="auto"): keep H(pi) near the target entropy.
            ent_coef = self._entropy_coefficient_step(log_prob, stats)

            # 2. + 3. reward critics (eq. (18)) and cost critic regress on their TD targets; the two
            #    losses have disjoint graphs, so one backward pass gives each critic its own gradient.
            target_q, target_qc = self._critic_targets(data, ent_coef)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in self.critic(data.observations, data.actions))
            cost_critic_loss = 0.5 * sum(F.mse_loss(qc, target_qc) for qc in self.cost_critic(data.observations, data.actions))
            self.critic.optimizer.zero_grad()
            self.cost_critic.optimizer.zero_grad()
            (critic_loss + cost_critic_loss).backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()
            self.cost_critic.optimizer.step()

            # 4. primal step on eq. (20): minimise E[alpha log pi - min_i Q_i(s, pi(s)) + lambda Q_c(s, pi(s))],
            #    i.e. maximise V_soft (eq. (17)) - lambda J_c, with lambda (or lambda(s)) held fixed (detached).
            lam = self._multiplier(data.observations)
            lam_fixed = lam.detach()
            with frozen(self._actor_step_frozen) if self.fast_update else nullcontext():  # gradients flow to the actor only
                q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1, keepdim=True).values
                qc_pi = self.policy.cost_value(data.observations, actions_pi)  # the same a ~ pi(s) as for Q_soft
            actor_loss = ent_coef * log_prob - q_pi + lam_fixed * qc_pi
            if self.rescale_actor_loss:
                actor_loss = actor_loss / (1.0 + lam_fixed)
            actor_loss = actor_loss.mean()
            self._optimizer_step(self.actor.optimizer, actor_loss)

            # 5. target networks (Polyak averaging, SAC's tau and interval)
            if gradient_step % self.target_update_interval == 0:
                if self.fast_update:
                    lerp_(target_params, online_params, self.tau)
                else:
                    polyak_update(online_params, target_params, self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

            # 6. dual step on eq. (20): lambda <- proj_[0, lambda_max](lambda + lr (J_c - d)) (or PID), or one
            #    optimiser step of the Lagrange network on E_s[lambda(s) (d - J_c(s))]
            if (self._n_updates + gradient_step) % self.lambda_update_interval == 0 and (
                self.num_timesteps >= self.lambda_warmup_steps
            ):
                if self.constraint_estimate == "critic":
                    j_c: float | None = float(qc_pi.detach().mean())
                else:
                    j_c = episode_estimate
                if j_c is not None:
                    if network:
                        assert isinstance(self.lagrange, LagrangeNetwork)
                        violation = qc_pi.detach() - cost_limit if self.constraint_estimate == "critic" else j_c - cost_limit
                        dual["lambda_loss"].append(self.lagrange.update(lam, violation))
                    else:
                        dual["lambda_loss"].append(self.lagrange.update(j_c, cost_limit))
                    dual["constraint_estimate"].append(j_c)
            if network:
                self.lagrange.record_mean(lam_fixed)  # type: ignore[union-attr]
                stats["lambda"].append(lam_fixed.mean())

            for key, value in (
                ("ent_coef", ent_coef),
                ("critic_loss", critic_loss),
                ("cost_critic_loss", cost_critic_loss),
                ("actor_loss", actor_loss),
                ("qc_pi", qc_pi.mean()),
            ):
                stats[key].append(value.detach())  # type: ignore[union-attr]

        self._n_updates += gradient_steps
        self._record_train_stats(stats, dual, network)

    def _entropy_coefficient_step(self, log_prob: th.Tensor, stats: dict[str, list[th.Tensor]]) -> th.Tensor:
        """SAC's temperature update; returns the detached alpha for this gradient step.

        Loss ``-log(alpha) (log pi + H_target)`` averaged over the batch, as in SB3 (with
        ``fast_update`` its gradient is set directly, :func:`~evsafe.algos.fast_update.set_entropy_gradient`).
        """
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            return self.ent_coef_tensor
        ent_coef = th.exp(self.log_ent_coef.detach())
        assert isinstance(self.target_entropy, float)
        if self.fast_update:
            stats["ent_coef_loss"].append(set_entropy_gradient(self.log_ent_coef, log_prob, self.target_entropy))
        else:
            ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            stats["ent_coef_loss"].append(ent_coef_loss.detach())
        self.ent_coef_optimizer.step()
        return ent_coef

    @staticmethod
    def _optimizer_step(optimizer: th.optim.Optimizer, loss: th.Tensor) -> None:
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    def _record_train_stats(self, stats: dict[str, list[th.Tensor]], dual: dict[str, list[float]], network: bool) -> None:
        def mean(values: list[th.Tensor]) -> float:
            return float(np.mean([v.item() for v in values]))

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", mean(stats["ent_coef"]))
        self.logger.record("train/actor_loss", mean(stats["actor_loss"]))
        self.logger.record("train/critic_loss", mean(stats["critic_loss"]))
        if stats["ent_coef_loss"]:
            self.logger.record("train/ent_coef_loss", mean(stats["ent_coef_loss"]))
        self.logger.record("train/cost_critic_loss", mean(stats["cost_critic_loss"]))
        self.logger.record("train/qc_mean", mean(stats["qc_pi"]))
        # scalar: lambda after this call's dual steps; network: batch mean of lambda(s), averaged over the steps
        self.logger.record("train/lambda", mean(stats["lambda"]) if network and stats["lambda"] else self.lagrange_multiplier)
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
            self._running_episode_length = np.zeros(n_envs, dtype=np.int64)
        return result

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        if dones is None:  # called without episode boundaries: nothing to accumulate
            return
        assert self._running_episode_cost is not None and self.ep_cost_buffer is not None
        if self._running_episode_length is None or self._running_episode_length.shape != self._running_episode_cost.shape:
            self._running_episode_length = np.zeros(self._running_episode_cost.shape, dtype=np.int64)
        self._running_episode_cost += read_costs(infos, self.cost_key, len(infos), dtype=np.float64)
        self._running_episode_length += 1
        for env_idx in np.flatnonzero(dones):
            self.ep_cost_buffer.append(float(self._running_episode_cost[env_idx]))
            self._check_episode_end(infos[env_idx], int(self._running_episode_length[env_idx]))
            self._running_episode_cost[env_idx] = 0.0
            self._running_episode_length[env_idx] = 0

    def _check_episode_end(self, info: dict[str, Any], length: int) -> None:
        """Warn once when a finished episode contradicts the ``"critic"`` budget's ``T`` or ``episode_end``."""
        if self.constraint_estimate != "critic" or self._warned_episode_end:
            return
        truncated = bool(info.get("TimeLimit.truncated", False))
        expected_truncated = self.episode_end == "truncated"
        if truncated != expected_truncated or length != self.episode_length_steps:
            self._warned_episode_end = True
            warnings.warn(
                f"a training episode ended {'truncated' if truncated else 'terminated'} after {length} steps, but the "
                f'constraint_estimate="critic" budget assumes episode_end={self.episode_end!r} after '
                f"episode_length_steps={self.episode_length_steps}: scaled_cost_limit may be on the wrong scale",
                stacklevel=2,
            )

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
    def set_parameters(
        self,
        load_path_or_dict: str | dict[str, dict],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """SB3's ``set_parameters``; then optimisers saved as ``fused`` fall back to the plain Adam step where
        this PyTorch / device cannot run the fused kernel (e.g. a CPU model saved with PyTorch >= 2.4, loaded with 2.3)."""
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        if fused_adam_available(self.device.type):
            return
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer, self.ent_coef_optimizer, self.lagrange.optimizer]
        for optimizer in optimizers:
            for group in optimizer.param_groups if optimizer is not None else ():
                if group.get("fused"):
                    group["fused"] = False

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "cost_critic", "cost_critic_target", "lagrange", "_polyak_params", "_actor_step_frozen"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # "lagrange" is the scalar multiplier (with its PID state) or the Lagrange network, per lambda_model.
        state_dicts, torch_variables = super()._get_torch_save_params()
        state_dicts = [*state_dicts, "cost_critic.optimizer", "lagrange"]
        if self.lagrange.optimizer is not None:
            state_dicts.append("lagrange.optimizer")
        return state_dicts, torch_variables
