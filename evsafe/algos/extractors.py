"""Features extractors that know the layout of :class:`~evsafe.envs.EVChargingGridEnv`'s observation.

SB3's default ``FlattenExtractor`` hands the actor and the critics the whole flat observation:
on the stressed preset 1,008 numbers, 960 of them six features of each of 160 chargers, most of
them zero (no EV connected). :class:`StationPoolingExtractor` replaces it with a Deep Sets
encoder (Zaheer et al., "Deep Sets", NeurIPS 2017): one small MLP ``phi``, shared by every
charger, maps each connected charger's features to an embedding; a station's embedding is the
mean over its chargers (unconnected chargers contribute zero), so it does not depend on which
charger an EV happens to be plugged into, and every charger-step trains the same weights. The
features passed on are the station embeddings followed by the global entries of the observation
(PV, prices, bus voltages, time, and the buy prices known ahead for the ``"extended"`` observation).

It is an SB3 ``BaseFeaturesExtractor``: SAC, DDPG and :class:`~evsafe.algos.SACLagrangian` use
it unchanged through ``policy_kwargs`` (``features_extractor_class`` /
``features_extractor_kwargs``); ``evsafe train`` selects it with ``train.features:
station_pooling`` (:func:`station_pooling_kwargs` builds the kwargs from the env).
:class:`StationSummaryExtractor` (``train.features: station_summary``) has no learned encoder:
it passes on fixed statistics per station (occupancy, and the mean, minimum and maximum of
each charger feature over the connected EVs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

#: Observation blocks with three entries per charger (``EVChargingGridEnv.obs_slices``).
CHARGER_BLOCKS: tuple[str, ...] = ("chargers", "chargers_extended")
#: Observation blocks passed on unchanged.
GLOBAL_BLOCKS: tuple[str, ...] = ("pv", "prices", "voltages", "time", "tou_ahead", "base_action")
#: Features per charger per block.
FEATURES_PER_CHARGER_BLOCK = 3


class _StationLayout(NamedTuple):
    """Where each charger's features and the global entries sit in the flat observation, and
    the station-mean pooling matrix (shared by the extractors below)."""

    charger_idx: np.ndarray  # (n_chargers, n_features): observation index of each charger feature
    global_idx: np.ndarray  # (n_global,): observation indices passed on unchanged
    pool: np.ndarray  # (n_stations, n_chargers): 1 / n_chargers(s) where charger c is at station s
    # register() adds the derived buffers: ``members`` (1 where charger c is at station s) and
    # ``charger_station`` (each charger's station index)

    @property
    def n_chargers(self) -> int:
        return int(self.charger_idx.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.charger_idx.shape[1])

    @property
    def n_stations(self) -> int:
        return int(self.pool.shape[0])

    @property
    def n_global(self) -> int:
        return int(self.global_idx.size)

    @classmethod
    def parse(cls, who: str, observation_space: spaces.Box, charger_station: Sequence[int],
              obs_slices: Mapping[str, Sequence[int]]) -> _StationLayout:
        station = np.asarray(charger_station, dtype=np.int64).reshape(-1)
        if station.size == 0 or station.min() < 0:
            raise ValueError(f"{who}: charger_station must be non-negative station indices, got {charger_station!r}")
        n_obs = int(np.prod(observation_space.shape))
        slices = {name: (int(b[0]), int(b[1])) for name, b in obs_slices.items()}
        for name, (start, stop) in slices.items():
            if not 0 <= start <= stop <= n_obs:
                raise ValueError(f"{who}: obs_slices[{name!r}] = {(start, stop)} outside the "
                                 f"observation of {n_obs} entries")
        charger_blocks = [name for name in CHARGER_BLOCKS if name in slices]
        if "chargers" not in slices:
            raise ValueError(f"{who}: obs_slices has no 'chargers' block")
        n_ch, n_st = station.size, int(station.max()) + 1
        for name in charger_blocks:
            start, stop = slices[name]
            if stop - start != FEATURES_PER_CHARGER_BLOCK * n_ch:
                raise ValueError(f"{who}: obs_slices[{name!r}] has {stop - start} entries, "
                                 f"expected {FEATURES_PER_CHARGER_BLOCK} x {n_ch} chargers")
        global_idx = np.concatenate([np.arange(*slices[name]) for name in GLOBAL_BLOCKS if name in slices]
                                    or [np.zeros(0, dtype=np.int64)])
        charger_idx = np.stack([np.arange(*slices[name]).reshape(n_ch, FEATURES_PER_CHARGER_BLOCK)
                                for name in charger_blocks], axis=1).reshape(n_ch, -1)
        pool = np.zeros((n_st, n_ch), dtype=np.float32)  # mean over each station's chargers
        pool[station, np.arange(n_ch)] = 1.0
        counts = pool.sum(axis=1, keepdims=True)
        if np.any(counts == 0):
            raise ValueError(f"{who}: stations {np.flatnonzero(counts[:, 0] == 0).tolist()} have no charger")
        return cls(charger_idx, global_idx, pool / counts)

    def register(self, module: nn.Module) -> None:
        """The index tensors and the pooling matrix as (non-persistent) buffers of ``module``:
        rebuilt from the kwargs on load, moved with ``.to(device)``."""
        module.register_buffer("charger_idx", th.as_tensor(self.charger_idx, dtype=th.long), persistent=False)
        module.register_buffer("connected_idx", th.as_tensor(self.charger_idx[:, 0], dtype=th.long), persistent=False)
        module.register_buffer("global_idx", th.as_tensor(self.global_idx, dtype=th.long), persistent=False)
        module.register_buffer("pool", th.as_tensor(self.pool), persistent=False)
        module.register_buffer("members", th.as_tensor((self.pool > 0).astype(np.float32)), persistent=False)
        module.register_buffer("charger_station", th.as_tensor(self.pool.argmax(axis=0), dtype=th.long),
                               persistent=False)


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
        if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
            raise ValueError(f"StationPoolingExtractor: hidden must be a positive int, got {hidden!r}")
        layout = _StationLayout.parse("StationPoolingExtractor", observation_space, charger_station, obs_slices)
        hidden = int(hidden)
        super().__init__(observation_space, features_dim=layout.n_stations * hidden + layout.n_global)
        self.n_chargers, self.n_stations, self.hidden = layout.n_chargers, layout.n_stations, hidden
        layout.register(self)
        self.phi = nn.Sequential(nn.Linear(layout.n_features, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU())

    def forward(self, observations: th.Tensor) -> th.Tensor:
        obs = observations.flatten(1).float()
        x = obs[:, self.charger_idx]  # (B, n_ch, f)
        h = self.phi(x) * obs[:, self.connected_idx].unsqueeze(-1)  # (B, n_ch, hidden)
        z = th.einsum("sc,bch->bsh", self.pool, h)  # (B, n_st, hidden)
        return th.cat([z.flatten(1), obs[:, self.global_idx]], dim=1)


class StationSummaryExtractor(BaseFeaturesExtractor):
    """Fixed per-station statistics of the connected chargers' features, plus the global entries.

    No learned weights: what a dispatcher would read off a station's panel. For a batch of
    observations ``obs`` (shape ``(B, n_obs)``), with ``x[b, c]`` charger ``c``'s features after
    its connected flag (``(B, n_chargers, n_f)``: ``E^r / E^cap`` and time to departure per day
    length, and for the extended observation laxity, V2G headroom and price advantage) and
    ``m[b, c]`` its connected flag, each station ``s`` gives

    * its occupancy ``sum_{c in s} m[b, c] / n_chargers(s)`` (1 entry),
    * the mean, the minimum and the maximum of each feature over its connected chargers
      (``3 x n_f`` entries; 0 when no EV is connected),

    so ``1 + 3 n_f`` entries per station (16 for the extended observation), followed by the
    global entries: features of shape ``(B, n_stations x (1 + 3 n_f) + n_global)``; on the
    stressed preset 4 x 16 + 48 = 112 numbers instead of 1,008. Every feature keeps the
    observation's own scale (fractions of capacity or of the day, AUD/kWh / price scale).

    Args:
        observation_space: the env's flat ``Box`` observation space.
        charger_station: station index of each charger (``EVChargingGridEnv.charger_station``).
        obs_slices: ``{block: (start, stop)}`` of the observation (``EVChargingGridEnv.obs_slices``).

    Raises:
        ValueError: the slices do not match the space, a charger block has the wrong length, or
            ``charger_station`` is malformed.
    """

    def __init__(self, observation_space: spaces.Box, charger_station: Sequence[int],
                 obs_slices: Mapping[str, Sequence[int]]) -> None:
        layout = _StationLayout.parse("StationSummaryExtractor", observation_space, charger_station, obs_slices)
        n_f = layout.n_features - 1  # features after the connected flag
        super().__init__(observation_space, features_dim=layout.n_stations * (1 + 3 * n_f) + layout.n_global)
        self.n_chargers, self.n_stations, self.n_charger_features = layout.n_chargers, layout.n_stations, n_f
        layout.register(self)
        # each charger block is contiguous (3 entries per charger): read it as a view, not a gather
        starts = layout.charger_idx[0, ::FEATURES_PER_CHARGER_BLOCK]
        self.charger_blocks = tuple((int(a), int(a) + FEATURES_PER_CHARGER_BLOCK * layout.n_chargers) for a in starts)
        # what makes two instances compute the same features (see forward's batch cache)
        self._layout_key = (tuple(int(s) for s in layout.pool.argmax(axis=0)), self.charger_blocks,
                            tuple(int(i) for i in layout.global_idx))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """The features of a batch (shape ``(B, features_dim)``).

        The features depend on nothing but the observations, and one SAC / SACL / TD3 gradient
        step hands the same sampled batch to the actor, the critics, their targets and the cost
        critics (each with its own instance of this extractor: SB3's
        ``share_features_extractor=False``). So the result is kept on the batch tensor itself, as
        the attribute ``_evsafe_station_summary`` keyed by the layout, and the other instances
        (and repeated calls) reuse it instead of recomputing it: 2 computations per gradient step
        instead of 8 for SACL, the same numbers. The entry dies with the batch; it is not used
        when the batch was modified in place since (its ``_version`` changed) or when it
        requires a gradient."""
        if observations.requires_grad:
            return self._summary(observations)
        cache = getattr(observations, "_evsafe_station_summary", None)
        entry = cache.get(self._layout_key) if cache is not None else None
        if entry is not None and entry[0] == observations._version and entry[1].device == self.pool.device:
            return entry[1]
        features = self._summary(observations)
        if cache is None:
            cache = {}
            observations._evsafe_station_summary = cache
        cache[self._layout_key] = (observations._version, features)
        return features

    def _summary(self, observations: th.Tensor) -> th.Tensor:
        obs = observations.flatten(1).float()
        batch = obs.shape[0]
        per_charger = th.cat([obs[:, a:b].reshape(batch, self.n_chargers, FEATURES_PER_CHARGER_BLOCK)
                              for a, b in self.charger_blocks], dim=2)  # (B, n_ch, 1 + n_f)
        m = per_charger[:, :, 0] > 0.5  # (B, n_ch) connected
        x = per_charger[:, :, 1:]  # (B, n_ch, n_f)
        occupancy = m.float() @ self.pool.T  # (B, n_st)
        count = m.float() @ self.members.T  # (B, n_st) connected EVs per station
        inside = m.unsqueeze(-1)
        mean = th.einsum("sc,bcf->bsf", self.members, th.where(inside, x, 0.0))
        mean = mean / count.clamp(min=1.0).unsqueeze(-1)  # (B, n_st, n_f)
        # per-station min / max: one scatter over the chargers (each belongs to one station)
        index = self.charger_station.view(1, -1, 1).expand_as(x)
        low = x.new_full((batch, self.n_stations, self.n_charger_features), th.inf)
        low = low.scatter_reduce(1, index, th.where(inside, x, th.inf), reduce="amin")
        high = x.new_full((batch, self.n_stations, self.n_charger_features), -th.inf)
        high = high.scatter_reduce(1, index, th.where(inside, x, -th.inf), reduce="amax")
        any_ev = (count > 0).unsqueeze(-1)
        low, high = th.where(any_ev, low, 0.0), th.where(any_ev, high, 0.0)
        stations = th.cat([occupancy.unsqueeze(-1), mean, low, high], dim=2)  # (B, n_st, 1 + 3 n_f)
        return th.cat([stations.flatten(1), obs[:, self.global_idx]], dim=1)


def station_features_kwargs(env: Any, features: str = "station_pooling", hidden: int = 32) -> dict[str, Any]:
    """``policy_kwargs`` entries that give a policy the features extractor ``features`` for ``env``
    (an ``EVChargingGridEnv``, a wrapper of one, or an SB3 ``VecEnv`` of them): ``"station_pooling"``
    (:class:`StationPoolingExtractor`, ``hidden`` units) or ``"station_summary"``
    (:class:`StationSummaryExtractor`). Plain Python values only, so the model saves and loads
    with SB3's ``save`` / ``load``.

    Raises:
        ValueError: an unknown ``features`` name.
    """
    if features not in STATION_EXTRACTORS:
        raise ValueError(f"features: expected one of {tuple(STATION_EXTRACTORS)}, got {features!r}")
    kwargs = env_layout_kwargs(env)
    if features == "station_pooling":
        kwargs["hidden"] = int(hidden)
    return {"features_extractor_class": STATION_EXTRACTORS[features], "features_extractor_kwargs": kwargs}


def env_layout_kwargs(env: Any) -> dict[str, Any]:
    """``{"charger_station": [...], "obs_slices": {block: [start, stop]}}`` of ``env`` (an
    ``EVChargingGridEnv``, a wrapper of one, or an SB3 ``VecEnv`` of them), as plain Python values."""
    if hasattr(env, "get_attr"):  # a VecEnv: every copy has the same layout
        charger_station = env.get_attr("charger_station", indices=[0])[0]
        obs_slices = env.get_attr("obs_slices", indices=[0])[0]
    else:  # the outermost wrapper that has them (a residual wrapper adds a block)
        charger_station, obs_slices = env.get_wrapper_attr("charger_station"), env.get_wrapper_attr("obs_slices")
    return {"charger_station": [int(s) for s in np.asarray(charger_station).reshape(-1)],
            "obs_slices": {name: [int(s.start), int(s.stop)] for name, s in obs_slices.items()}}


def station_pooling_kwargs(env: Any, hidden: int = 32) -> dict[str, Any]:
    """:func:`station_features_kwargs` for :class:`StationPoolingExtractor`."""
    return station_features_kwargs(env, "station_pooling", hidden)


#: ``train.features`` names of the extractors above.
STATION_EXTRACTORS: dict[str, type[BaseFeaturesExtractor]] = {
    "station_pooling": StationPoolingExtractor,
    "station_summary": StationSummaryExtractor,
}
