"""Features extractors that know the layout of :class:`~evsafe.envs.EVChargingGridEnv`'s observation.

SB3's default ``FlattenExtractor`` hands the actor and the critics the whole flat observation:
on the stressed preset 1,008 numbers, 960 of them six features of each of 160 chargers, most of
them zero (no EV connected). :class:`StationPoolingExtractor` replaces it with a Deep Sets
encoder (Zaheer et al., "Deep Sets", NeurIPS 2017): one small MLP ``phi``, shared by every
charger, maps each connected charger's features to an embedding; a station's embedding is the
mean over its chargers (unconnected chargers contribute zero), so it does not depend on which
charger an EV happens to be plugged into, and every charger-step trains the same weights. The
features passed on are the station embeddings followed by the global entries of the observation
(PV, prices, bus voltages, time, and the TOU prices ahead for the ``"extended"`` observation).

It is an SB3 ``BaseFeaturesExtractor``: SAC, DDPG and :class:`~evsafe.algos.SACLagrangian` use
it unchanged through ``policy_kwargs`` (``features_extractor_class`` /
``features_extractor_kwargs``); ``evsafe train`` selects it with ``train.features:
station_pooling`` (:func:`station_pooling_kwargs` builds the kwargs from the env).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

#: Observation blocks with three entries per charger (``EVChargingGridEnv.obs_slices``).
CHARGER_BLOCKS: tuple[str, ...] = ("chargers", "chargers_extended")
#: Observation blocks passed on unchanged.
GLOBAL_BLOCKS: tuple[str, ...] = ("pv", "prices", "voltages", "time", "tou_ahead")
#: Features per charger per block.
FEATURES_PER_CHARGER_BLOCK = 3


class StationPoolingExtractor(BaseFeaturesExtractor):
    """Per-charger shared encoder, mean-pooled per station, plus the global observation entries.

    For a batch of observations ``obs`` (shape ``(B, n_obs)``):

    * ``x[b, c]``: charger ``c``'s features (``(B, n_chargers, 3 x n_blocks)``: connected flag,
      ``E^r / E^cap``, time to departure per day length, and for the extended observation
      laxity, V2G headroom and price advantage);
    * ``h[b, c] = connected[b, c] * phi(x[b, c])`` with ``phi`` two ReLU layers of ``hidden``
      units (shape ``(B, n_chargers, hidden)``);
    * ``z[b, s] = sum_{c in s} h[b, c] / n_chargers(s)`` (shape ``(B, n_stations, hidden)``);
    * features ``[z.flatten(1), obs[:, global]]``, shape ``(B, n_stations x hidden + n_global)``.

    Args:
        observation_space: the env's flat ``Box`` observation space.
        charger_station: station index of each charger (``EVChargingGridEnv.charger_station``).
        obs_slices: ``{block: (start, stop)}`` of the observation (``EVChargingGridEnv.obs_slices``).
        hidden: width of ``phi``'s layers and of each station embedding.

    Raises:
        ValueError: the slices do not match the space, a charger block has the wrong length, or
            ``charger_station`` / ``hidden`` are malformed.
    """

    def __init__(self, observation_space: spaces.Box, charger_station: Sequence[int],
                 obs_slices: Mapping[str, Sequence[int]], hidden: int = 32) -> None:
        station = np.asarray(charger_station, dtype=np.int64).reshape(-1)
        if station.size == 0 or station.min() < 0:
            raise ValueError(f"StationPoolingExtractor: charger_station must be non-negative station indices, got {charger_station!r}")
        if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
            raise ValueError(f"StationPoolingExtractor: hidden must be a positive int, got {hidden!r}")
        n_obs = int(np.prod(observation_space.shape))
        slices = {name: (int(b[0]), int(b[1])) for name, b in obs_slices.items()}
        for name, (start, stop) in slices.items():
            if not 0 <= start <= stop <= n_obs:
                raise ValueError(f"StationPoolingExtractor: obs_slices[{name!r}] = {(start, stop)} outside the "
                                 f"observation of {n_obs} entries")
        charger_blocks = [name for name in CHARGER_BLOCKS if name in slices]
        if "chargers" not in slices:
            raise ValueError("StationPoolingExtractor: obs_slices has no 'chargers' block")
        n_ch, n_st = station.size, int(station.max()) + 1
        for name in charger_blocks:
            start, stop = slices[name]
            if stop - start != FEATURES_PER_CHARGER_BLOCK * n_ch:
                raise ValueError(f"StationPoolingExtractor: obs_slices[{name!r}] has {stop - start} entries, "
                                 f"expected {FEATURES_PER_CHARGER_BLOCK} x {n_ch} chargers")
        global_idx = np.concatenate([np.arange(*slices[name]) for name in GLOBAL_BLOCKS if name in slices]
                                    or [np.zeros(0, dtype=np.int64)])
        hidden = int(hidden)
        super().__init__(observation_space, features_dim=n_st * hidden + int(global_idx.size))
        self.n_chargers, self.n_stations, self.hidden = n_ch, n_st, hidden
        # index tensors (buffers: saved with the model, moved with .to(device))
        charger_idx = np.stack([np.arange(*slices[name]).reshape(n_ch, FEATURES_PER_CHARGER_BLOCK)
                                for name in charger_blocks], axis=1).reshape(n_ch, -1)
        self.register_buffer("charger_idx", th.as_tensor(charger_idx, dtype=th.long), persistent=False)
        self.register_buffer("connected_idx", th.as_tensor(charger_idx[:, 0], dtype=th.long), persistent=False)
        self.register_buffer("global_idx", th.as_tensor(global_idx, dtype=th.long), persistent=False)
        pool = np.zeros((n_st, n_ch), dtype=np.float32)  # mean over each station's chargers
        pool[station, np.arange(n_ch)] = 1.0
        counts = pool.sum(axis=1, keepdims=True)
        if np.any(counts == 0):
            raise ValueError(f"StationPoolingExtractor: stations {np.flatnonzero(counts[:, 0] == 0).tolist()} have no charger")
        self.register_buffer("pool", th.as_tensor(pool / counts), persistent=False)
        self.phi = nn.Sequential(nn.Linear(charger_idx.shape[1], hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU())

    def forward(self, observations: th.Tensor) -> th.Tensor:
        obs = observations.flatten(1).float()
        x = obs[:, self.charger_idx]  # (B, n_ch, f)
        h = self.phi(x) * obs[:, self.connected_idx].unsqueeze(-1)  # (B, n_ch, hidden)
        z = th.einsum("sc,bch->bsh", self.pool, h)  # (B, n_st, hidden)
        return th.cat([z.flatten(1), obs[:, self.global_idx]], dim=1)


def station_pooling_kwargs(env: Any, hidden: int = 32) -> dict[str, Any]:
    """``policy_kwargs`` entries that give a policy :class:`StationPoolingExtractor` for ``env``
    (an ``EVChargingGridEnv``, a wrapper of one, or an SB3 ``VecEnv`` of them; plain Python
    values only, so the model saves and loads with SB3's ``save`` / ``load``)."""
    if hasattr(env, "get_attr"):  # a VecEnv: every copy has the same layout
        charger_station = env.get_attr("charger_station", indices=[0])[0]
        obs_slices = env.get_attr("obs_slices", indices=[0])[0]
    else:
        base = env.unwrapped
        charger_station, obs_slices = base.charger_station, base.obs_slices
    return {
        "features_extractor_class": StationPoolingExtractor,
        "features_extractor_kwargs": {
            "charger_station": [int(s) for s in np.asarray(charger_station).reshape(-1)],
            "obs_slices": {name: [int(s.start), int(s.stop)] for name, s in obs_slices.items()},
            "hidden": int(hidden),
        },
    }
