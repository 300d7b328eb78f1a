"""SAC policies with an additional cost critic ``Q_c(s, a)`` and its target network.

The cost critic estimates the discounted cost-to-go ``Q_c(s, a) = E[sum_t gamma_c^t c_t | s, a]``
whose expectation under the policy is the paper's ``J_c(pi)`` (section IV). It is an SB3
:class:`~stable_baselines3.common.policies.ContinuousCritic` built with the same builder, feature
extractor rules and optimiser class as SAC's reward critics; only the number of heads
(``n_cost_critics``) and, optionally, the hidden layers (``cost_net_arch``) differ.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import SACPolicy


class SACLagrangianPolicy(SACPolicy):
    """SB3's ``SACPolicy`` plus ``cost_critic`` / ``cost_critic_target``.

    Accepts every ``SACPolicy`` argument (``net_arch``, ``n_critics``, ``share_features_extractor``, ...)
    and, through ``policy_kwargs``:

    :param n_cost_critics: number of cost-critic heads; with more than one, :meth:`cost_value`
        aggregates them pessimistically with ``max`` (a cost is to be kept low). Default 1.
    :param cost_net_arch: hidden layer sizes of the cost critic; ``None`` (default) reuses the
        reward critic's hidden layers.
    """

    cost_critic: ContinuousCritic
    cost_critic_target: ContinuousCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        *args: Any,
        n_cost_critics: int = 1,
        cost_net_arch: list[int] | None = None,
        **kwargs: Any,
    ):
        if not isinstance(n_cost_critics, int) or n_cost_critics < 1:
            raise ValueError(f"n_cost_critics must be a positive int, got {n_cost_critics!r}")
        if cost_net_arch is not None and (
            not isinstance(cost_net_arch, list) or not all(isinstance(n, int) and n > 0 for n in cost_net_arch)
        ):
            raise ValueError(f"cost_net_arch must be a list of positive ints or None, got {cost_net_arch!r}")
        # SACPolicy.__init__ builds actor and reward critics; the cost critic is built after it.
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        self.n_cost_critics = n_cost_critics
        self.cost_net_arch = cost_net_arch
        self._build_cost_critic(lr_schedule)

    def _build_cost_critic(self, lr_schedule: Schedule) -> None:
        if self.share_features_extractor:
            self.cost_critic = self.make_cost_critic(features_extractor=self.actor.features_extractor)
            # As for SAC's reward critic: the shared extractor is trained by the actor loss only.
            params = [p for name, p in self.cost_critic.named_parameters() if "features_extractor" not in name]
        else:
            self.cost_critic = self.make_cost_critic(features_extractor=None)
            params = list(self.cost_critic.parameters())
        self.cost_critic_target = self.make_cost_critic(features_extractor=None)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic.optimizer = self.optimizer_class(
            params,
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        self.cost_critic_target.set_training_mode(False)

    def make_cost_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> ContinuousCritic:
        """A ``ContinuousCritic`` with ``n_cost_critics`` heads (SB3's own critic builder)."""
        kwargs = dict(self.critic_kwargs, n_critics=self.n_cost_critics)
        if self.cost_net_arch is not None:
            kwargs["net_arch"] = self.cost_net_arch
        kwargs = self._update_features_extractor(kwargs, features_extractor)
        return ContinuousCritic(**kwargs).to(self.device)

    @staticmethod
    def aggregate_cost(q_costs: tuple[th.Tensor, ...]) -> th.Tensor:
        """Pessimistic aggregate of cost heads: elementwise max, shape ``(B, 1)``."""
        if len(q_costs) == 1:
            return q_costs[0]
        return th.max(th.cat(q_costs, dim=1), dim=1, keepdim=True).values

    def cost_value(self, obs: PyTorchObs, actions: th.Tensor, target: bool = False) -> th.Tensor:
        """``max_j Q_c,j(s, a)`` of the cost critic (or of its target), shape ``(B, 1)``."""
        critic = self.cost_critic_target if target else self.cost_critic
        return self.aggregate_cost(critic(obs, actions))

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.cost_critic.set_training_mode(mode)  # the target always stays in eval mode

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            n_cost_critics=self.n_cost_critics,
            cost_net_arch=self.cost_net_arch,
            share_features_extractor=self.share_features_extractor,
        )
        return data


MlpPolicy = SACLagrangianPolicy


class MultiInputPolicy(SACLagrangianPolicy):
    """:class:`SACLagrangianPolicy` for ``Dict`` observations (SB3's ``CombinedExtractor`` by default)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        *args: Any,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        **kwargs: Any,
    ):
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            *args,
            features_extractor_class=features_extractor_class,
            **kwargs,
        )


def zero_actor_output(model: Any, log_std: float | None = None) -> None:
    """Set the weights and bias of the actor's output layer (the mean action's ``Linear``) to zero,
    in place, so the deterministic action of every observation is 0 (``tanh(0)`` for SAC / SACL,
    the last ``Linear`` before DDPG's ``Tanh``); the target actor, where there is one, is synced.

    A residual learner (:class:`evsafe.envs.ResidualAction`) then starts as its base. With
    ``log_std`` (SAC / SACL only) the log-std head's weights are zeroed too and its bias set to
    ``log_std``, so the policy's first explorations stay near the base (std ``exp(log_std)`` before
    the ``tanh``).

    Raises:
        ValueError: the model's actor has no ``mu`` output layer of that form.
    """
    mu = getattr(getattr(model, "actor", None), "mu", None)
    layer = mu
    if isinstance(mu, th.nn.Sequential):
        linears = [m for m in mu if isinstance(m, th.nn.Linear)]
        layer = linears[-1] if linears else None
    if not isinstance(layer, th.nn.Linear):
        raise ValueError(f"zero_actor_output: {type(model).__name__}'s actor has no Linear output layer 'mu'")
    with th.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()
    if log_std is not None:
        head = getattr(model.actor, "log_std", None)
        if not isinstance(head, th.nn.Linear):
            raise ValueError(f"zero_actor_output: {type(model).__name__}'s actor has no Linear log_std head")
        with th.no_grad():
            head.weight.zero_()
            head.bias.fill_(float(log_std))
    if getattr(model, "actor_target", None) is not None:
        model.actor_target.load_state_dict(model.actor.state_dict())
