"""SAC / SACL policies whose actor and critics are shared by every charger (one action per charger).

With ``action_granularity: charger`` the action has one entry per charger (160 on the stressed
presets). SB3's MLP actor maps the whole observation to all of them at once, so each output
has its own weights, learned from its own charger's few connected steps. Here one small network
is shared by every charger instead, and each charger-step trains the same weights:

* the **context** of charger ``c`` (``(B, n_chargers, 2 n_f + n_global)``): its own features
  ``x[b, c]`` (connected flag, ``E^r / E^cap``, time to departure, and for the extended
  observation laxity, V2G headroom, price advantage: ``n_f`` = 6), the mean of those features
  over its station's chargers, and the global entries (PV, prices, bus voltages, time, prices
  ahead);
* :class:`SharedChargerActor`: one MLP (two ReLU layers of ``hidden`` units) on each charger's
  context gives that charger's mean and log-std (shape ``(B, n_chargers)`` each), then SB3's
  squashed Gaussian as usual;
* :class:`PooledChargerCritic`: per head, ``h[b, c] = connected[b, c] * phi([context, a_c])``
  (two ReLU layers of ``hidden`` units), averaged over each station's chargers, flattened with
  the global entries into an MLP of ``net_arch`` that gives ``Q(s, a)`` (``(B, 1)``); so the
  critic sees which action went to which charger.

The per-charger networks run on ``B x n_chargers`` rows, so they are kept narrow (``hidden``,
``train.features_hidden``, default 32; docs/algos.md has the timing behind that default).

:class:`SharedChargerSACPolicy` (SAC) and :class:`SharedChargerSACLagrangianPolicy` (SACL, whose
cost critic is a :class:`PooledChargerCritic` too) are selected by ``train.features:
charger_shared``; DDPG is not supported. Their constructor arguments are plain Python values
(``charger_station``, ``obs_slices``, ``hidden``), so models save and load with SB3.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor, SACPolicy
from torch import nn

from evsafe.algos.extractors import _StationLayout
from evsafe.algos.policies import SACLagrangianPolicy


class _ChargerContext(nn.Module):
    """Each charger's context ``[x_c, station mean of x, global]`` from a flat observation batch."""

    def __init__(self, who: str, observation_space: spaces.Box, action_space: spaces.Box,
                 charger_station: Sequence[int], obs_slices: Mapping[str, Sequence[int]]) -> None:
        super().__init__()
        layout = _StationLayout.parse(who, observation_space, charger_station, obs_slices)
        if get_action_dim(action_space) != layout.n_chargers:
            raise ValueError(f"{who}: needs one action per charger ({layout.n_chargers}; action_granularity "
                             f"'charger', trading 'greedy'), got {get_action_dim(action_space)} actions")
        layout.register(self)
        self.n_chargers, self.n_stations = layout.n_chargers, layout.n_stations
        self.dim = 2 * layout.n_features + layout.n_global

    def forward(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """``(context (B, n_ch, dim), connected (B, n_ch), global entries (B, n_global))``."""
        obs = obs.flatten(1).float()
        x = obs[:, self.charger_idx]  # (B, n_ch, n_f)
        station_mean = th.einsum("sc,bcf->bsf", self.pool, x)[:, self.charger_station]  # (B, n_ch, n_f)
        glob = obs[:, self.global_idx]
        context = th.cat([x, station_mean, glob.unsqueeze(1).expand(-1, self.n_chargers, -1)], dim=2)
        return context, obs[:, self.connected_idx], glob


class SharedChargerActor(Actor):
    """SB3's SAC ``Actor`` with one MLP shared by every charger (module docstring): two layers of
    ``hidden`` units on each charger's context, then one mean and one log-std per charger
    (``net_arch`` is kept for SB3's bookkeeping only)."""

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Box, net_arch: list[int],
                 features_extractor: nn.Module, features_dim: int, activation_fn: type[nn.Module] = nn.ReLU,
                 use_sde: bool = False, *args: Any, charger_station: Sequence[int] = (),
                 obs_slices: Mapping[str, Sequence[int]] | None = None, hidden: int = 32, **kwargs: Any) -> None:
        if use_sde:
            raise ValueError("SharedChargerActor: gSDE is not supported")
        super().__init__(observation_space, action_space, [], features_extractor, features_dim, activation_fn,
                         use_sde, *args, **kwargs)
        self.net_arch = net_arch  # saved for re-creation (super() stored the empty list)
        self.charger_station, self.obs_slices, self.hidden = list(charger_station), dict(obs_slices or {}), int(hidden)
        self.context = _ChargerContext("SharedChargerActor", observation_space, action_space,
                                       self.charger_station, self.obs_slices)
        self.latent_pi = nn.Sequential(*create_mlp(self.context.dim, -1, [self.hidden, self.hidden], activation_fn))
        self.mu, self.log_std = nn.Linear(self.hidden, 1), nn.Linear(self.hidden, 1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(charger_station=self.charger_station, obs_slices=self.obs_slices, hidden=self.hidden)
        return data

    def get_action_dist_params(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        """Mean and log-std per charger, each ``(B, n_chargers)``."""
        ctx, _, _ = self.context(self.extract_features(obs, self.features_extractor))
        latent = self.latent_pi(ctx)  # (B, n_ch, hidden)
        mean = self.mu(latent).squeeze(-1)
        log_std = th.clamp(self.log_std(latent).squeeze(-1), LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std, {}


class PooledChargerCritic(ContinuousCritic):
    """SB3's ``ContinuousCritic`` whose heads read the actions per charger (module docstring):
    ``phi`` (two layers of ``hidden`` units on ``[context, a_c]``), masked by the connected flag
    and station-mean pooled, then ``net_arch`` layers on ``[pooled, global]`` to ``Q`` (``(B, 1)``)."""

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Box, net_arch: list[int],
                 features_extractor: nn.Module, features_dim: int, activation_fn: type[nn.Module] = nn.ReLU,
                 normalize_images: bool = True, n_critics: int = 2, share_features_extractor: bool = True,
                 charger_station: Sequence[int] = (), obs_slices: Mapping[str, Sequence[int]] | None = None,
                 hidden: int = 32) -> None:
        super().__init__(observation_space, action_space, [], features_extractor, features_dim, activation_fn,
                         normalize_images, n_critics, share_features_extractor)
        self.context = _ChargerContext("PooledChargerCritic", observation_space, action_space,
                                       list(charger_station), dict(obs_slices or {}))
        hidden = int(hidden)
        n_global = int(self.context.global_idx.numel())
        self.phis = nn.ModuleList(nn.Sequential(*create_mlp(self.context.dim + 1, hidden, [hidden], activation_fn),
                                                activation_fn()) for _ in range(n_critics))
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(self.context.n_stations * hidden + n_global, 1, net_arch, activation_fn))
            for _ in range(n_critics))
        for idx in range(n_critics):  # ContinuousCritic's own flat heads, replaced by the ones above
            del self._modules[f"qf{idx}"]

    def _q(self, i: int, ctx: th.Tensor, connected: th.Tensor, glob: th.Tensor, actions: th.Tensor) -> th.Tensor:
        h = self.phis[i](th.cat([ctx, actions.unsqueeze(-1)], dim=2)) * connected.unsqueeze(-1)
        pooled = th.einsum("sc,bch->bsh", self.context.pool, h).flatten(1)
        return self.q_networks[i](th.cat([pooled, glob], dim=1))

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        ctx, connected, glob = self.context(features)
        return tuple(self._q(i, ctx, connected, glob, actions) for i in range(self.n_critics))

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return self._q(0, *self.context(features), actions)


class _SharedChargerNetworks:
    """``make_actor`` / ``make_critic`` of the SAC policies below (a mixin before ``SACPolicy``)."""

    def _set_layout(self, charger_station: Sequence[int], obs_slices: Mapping[str, Sequence[int]], hidden: int) -> None:
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"{type(self).__name__}: hidden must be a positive int, got {hidden!r}")
        self.charger_station = [int(s) for s in charger_station]
        self.obs_slices = {name: [int(b[0]), int(b[1])] for name, b in obs_slices.items()}
        self.hidden = hidden

    def _layout_kwargs(self) -> dict[str, Any]:
        return {"charger_station": self.charger_station, "obs_slices": self.obs_slices, "hidden": self.hidden}

    def make_actor(self, features_extractor=None) -> SharedChargerActor:
        kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return SharedChargerActor(**kwargs, **self._layout_kwargs()).to(self.device)

    def make_critic(self, features_extractor=None) -> PooledChargerCritic:
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return PooledChargerCritic(**kwargs, **self._layout_kwargs()).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._layout_kwargs())
        return data


class SharedChargerSACPolicy(_SharedChargerNetworks, SACPolicy):
    """SB3's ``SACPolicy`` with :class:`SharedChargerActor` and :class:`PooledChargerCritic`.

    :param charger_station: each charger's station index (``EVChargingGridEnv.charger_station``)
    :param obs_slices: ``{block: [start, stop]}`` of the observation (``EVChargingGridEnv.obs_slices``)
    :param hidden: width of the per-charger networks (actor and ``phi``)
    """

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Box, lr_schedule, *args: Any,
                 charger_station: Sequence[int] = (), obs_slices: Mapping[str, Sequence[int]] | None = None,
                 hidden: int = 32, **kwargs: Any) -> None:
        self._set_layout(charger_station, obs_slices or {}, hidden)
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)


class SharedChargerSACLagrangianPolicy(_SharedChargerNetworks, SACLagrangianPolicy):
    """:class:`~evsafe.algos.policies.SACLagrangianPolicy` with the shared networks; its cost
    critic is a :class:`PooledChargerCritic` as well (``n_cost_critics`` heads)."""

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Box, lr_schedule, *args: Any,
                 charger_station: Sequence[int] = (), obs_slices: Mapping[str, Sequence[int]] | None = None,
                 hidden: int = 32, **kwargs: Any) -> None:
        self._set_layout(charger_station, obs_slices or {}, hidden)
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)

    def make_cost_critic(self, features_extractor=None) -> PooledChargerCritic:
        kwargs = dict(self.critic_kwargs, n_critics=self.n_cost_critics)
        if self.cost_net_arch is not None:
            kwargs["net_arch"] = self.cost_net_arch
        kwargs = self._update_features_extractor(kwargs, features_extractor)
        return PooledChargerCritic(**kwargs, **self._layout_kwargs()).to(self.device)
