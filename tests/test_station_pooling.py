"""StationPoolingExtractor (``train.features: station_pooling``) and StationSummaryExtractor
(``train.features: station_summary``): hand-computed pooling and statistics, charger permutation
invariance within a station, and SB3 save/load with SAC, DDPG and SACL."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from evsafe.algos.extractors import (
    StationPoolingExtractor,
    StationSummaryExtractor,
    station_features_kwargs,
    station_pooling_kwargs,
)
from evsafe.envs import EVChargingGridConfig, EVChargingGridEnv
from evsafe.training.config import ExperimentConfig, with_overrides

SMALL = dict(data={"n_days": 4, "validation_days": 0})


@pytest.fixture(scope="module")
def env():
    from evsafe.data import ScenarioSet

    scenarios = ScenarioSet.default(seed=0, n_days=4)
    e = EVChargingGridEnv(config=EVChargingGridConfig(action_mode="deadline_g2v", action_granularity="station",
                                                      trading="greedy", observation="extended"),
                          scenarios=scenarios)
    e.reset(seed=0)
    return e


def _observations(env, n: int = 6) -> np.ndarray:
    """Observations of a day under random actions (some chargers connected, some not)."""
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=1)
    rows = []
    for _ in range(60):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        rows.append(obs)
    return np.asarray(rows[-n:], dtype=np.float32)


def test_features_equal_hand_computed_pooling(env):
    kw = station_pooling_kwargs(env, hidden=8)["features_extractor_kwargs"]
    ext = StationPoolingExtractor(env.observation_space, **kw)
    obs = _observations(env)
    with th.no_grad():
        got = ext(th.as_tensor(obs)).numpy()
    sl = env.obs_slices
    n_ch = env.n_chargers
    per_charger = np.concatenate([obs[:, sl["chargers"]].reshape(-1, n_ch, 3),
                                  obs[:, sl["chargers_extended"]].reshape(-1, n_ch, 3)], axis=2)
    assert (per_charger[:, :, 0] > 0).any() and (per_charger[:, :, 0] == 0).any()
    with th.no_grad():
        phi = ext.phi(th.as_tensor(per_charger)).numpy()
    phi *= per_charger[:, :, :1]  # unconnected chargers contribute nothing
    expected = []
    for s in range(env.n_stations):
        members = np.flatnonzero(env.charger_station == s)
        expected.append(phi[:, members].sum(axis=1) / members.size)
    glob = np.concatenate([obs[:, sl[name]] for name in ("pv", "prices", "voltages", "time", "tou_ahead")], axis=1)
    expected = np.concatenate([np.concatenate(expected, axis=1), glob], axis=1)
    assert got.shape == (obs.shape[0], env.n_stations * 8 + glob.shape[1]) == (obs.shape[0], ext.features_dim)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


def test_summary_equals_hand_computed_statistics(env):
    """Occupancy, then mean / min / max of each charger feature over the connected EVs, per
    station, computed with numpy boolean masks; a station with no EV gives zeros."""
    ext = StationSummaryExtractor(env.observation_space,
                                  **station_features_kwargs(env, "station_summary")["features_extractor_kwargs"])
    obs = _observations(env)
    obs[0, env.obs_slices["chargers"].start::3][:env.n_chargers][env.charger_station == 2] = 0.0  # empty station
    with th.no_grad():
        got = ext(th.as_tensor(obs)).numpy()
    sl, n_ch = env.obs_slices, env.n_chargers
    x = np.concatenate([obs[:, sl["chargers"]].reshape(-1, n_ch, 3),
                        obs[:, sl["chargers_extended"]].reshape(-1, n_ch, 3)], axis=2)
    glob = np.concatenate([obs[:, sl[name]] for name in ("pv", "prices", "voltages", "time", "tou_ahead")], axis=1)
    for b in range(obs.shape[0]):
        row = []
        for s in range(env.n_stations):
            at = env.charger_station == s
            conn = at & (x[b, :, 0] > 0.5)
            f = x[b, conn, 1:]
            stats = np.concatenate([f.mean(0), f.min(0), f.max(0)]) if conn.any() else np.zeros(15)
            row.append(np.concatenate([[conn.sum() / at.sum()], stats]))
        expected = np.concatenate(row + [glob[b]])
        np.testing.assert_allclose(got[b], expected, rtol=1e-5, atol=1e-6)
    assert got.shape[1] == ext.features_dim == env.n_stations * 16 + glob.shape[1]
    assert np.all(got[0, 2 * 16:3 * 16] == 0.0)  # station 2 emptied in row 0
    assert (x[:, :, 0] > 0).sum() > 0


def test_summary_batch_cache_is_shared_and_never_stale(env):
    """The features are kept on the batch tensor: a second instance with the same layout reuses
    them (the same numbers as its own computation), an in-place change of the batch or a batch
    that requires a gradient is computed afresh, and another layout never sees them."""
    kwargs = station_features_kwargs(env, "station_summary")["features_extractor_kwargs"]
    first, second = (StationSummaryExtractor(env.observation_space, **kwargs) for _ in range(2))
    obs = th.as_tensor(_observations(env))
    fresh = second._summary(obs.clone())
    out = first(obs)
    assert second(obs) is out  # computed once for both instances
    assert th.equal(out, fresh)
    before = out.clone()
    obs[:, env.obs_slices["pv"]] += 0.5  # in place: the cached entry is stale now
    changed = second(obs)
    assert changed is not out and th.equal(changed, second._summary(obs.clone()))
    assert not th.equal(changed, before)
    grad_obs = obs.clone().requires_grad_(True)
    assert first(grad_obs) is not first(grad_obs)  # no cache for a batch that requires a gradient
    other = dict(kwargs, charger_station=[int(s) % 2 for s in kwargs["charger_station"]])  # 2 stations
    other_ext = StationSummaryExtractor(env.observation_space, **other)
    assert other_ext(obs).shape[1] == other_ext.features_dim != second.features_dim
    assert th.equal(other_ext(obs), other_ext._summary(obs.clone()))


@pytest.mark.parametrize("cls", [StationPoolingExtractor, StationSummaryExtractor])
def test_invariant_to_which_charger_of_a_station_an_ev_uses(env, cls):
    name = "station_pooling" if cls is StationPoolingExtractor else "station_summary"
    ext = cls(env.observation_space, **station_features_kwargs(env, name)["features_extractor_kwargs"])
    obs = _observations(env)
    members = np.flatnonzero(env.charger_station == 1)
    perm = np.arange(env.n_chargers)
    perm[members] = np.random.default_rng(3).permutation(members)
    swapped = obs.copy()
    for name in ("chargers", "chargers_extended"):
        block = obs[:, env.obs_slices[name]].reshape(obs.shape[0], env.n_chargers, 3)
        swapped[:, env.obs_slices[name]] = block[:, perm].reshape(obs.shape[0], -1)
    assert not np.array_equal(swapped, obs)
    with th.no_grad():
        np.testing.assert_allclose(ext(th.as_tensor(swapped)).numpy(), ext(th.as_tensor(obs)).numpy(), atol=1e-6)


def test_malformed_layout_is_refused(env):
    kw = station_pooling_kwargs(env)["features_extractor_kwargs"]
    with pytest.raises(ValueError, match="chargers"):
        StationPoolingExtractor(env.observation_space, **{**kw, "charger_station": kw["charger_station"][:-1]})
    with pytest.raises(ValueError, match="hidden"):
        StationPoolingExtractor(env.observation_space, **{**kw, "hidden": 0})
    with pytest.raises(ValueError, match=r"stations \[1\] have no charger"):  # station 1 left empty
        StationSummaryExtractor(env.observation_space, obs_slices=kw["obs_slices"],
                                charger_station=[0] * (len(kw["charger_station"]) - 1) + [2])
    with pytest.raises(ValueError, match="features: expected one of"):
        station_features_kwargs(env, "graph")
    with pytest.raises(ValueError, match="train.features must be one of"):
        with_overrides(ExperimentConfig(), train={"features": "graph"})
    with pytest.raises(ValueError, match="train.vec_env"):
        with_overrides(ExperimentConfig(), train={"vec_env": "batched"}, safety_filter={"enabled": True})


@pytest.mark.parametrize("algo,features", [("sacl", "station_pooling"), ("sac", "station_pooling"),
                                           ("ddpg", "station_pooling"), ("sacl", "station_summary"),
                                           ("ddpg", "station_summary")])
def test_learners_train_save_and_load_with_it(algo, features, tmp_path):
    from evsafe.training.builders import build_scenarios
    from evsafe.training.config import algo_class
    from evsafe.training.run import build_model, make_training_env

    config = with_overrides(ExperimentConfig(), algo=algo, seed=0, episodes=2,
                            train={"features": features, "features_hidden": 8, "n_envs": 2,
                                   "eval_every_episodes": 0, "select_model": "final"},
                            algo_params={algo: {"learning_starts": 40, "batch_size": 16}}, **SMALL)
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = build_model(config, env, None, scenarios=scenarios)
    for net in (model.actor, model.critic):
        assert isinstance(net.features_extractor,
                          StationPoolingExtractor if features == "station_pooling" else StationSummaryExtractor)
    model.learn(2 * 96)
    model.save(tmp_path / "m.zip")
    loaded = algo_class(algo).load(tmp_path / "m.zip")
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
