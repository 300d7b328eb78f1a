"""StationPoolingExtractor (``train.features: station_pooling``): hand-computed pooling, charger
permutation invariance within a station, and SB3 save/load with SAC, DDPG and SACL."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from evsafe.algos.extractors import StationPoolingExtractor, station_pooling_kwargs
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


def test_invariant_to_which_charger_of_a_station_an_ev_uses(env):
    ext = StationPoolingExtractor(env.observation_space, **station_pooling_kwargs(env)["features_extractor_kwargs"])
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
    with pytest.raises(ValueError, match="train.features must be one of"):
        with_overrides(ExperimentConfig(), train={"features": "graph"})
    with pytest.raises(ValueError, match="train.vec_env"):
        with_overrides(ExperimentConfig(), train={"vec_env": "batched"}, safety_filter={"enabled": True})


@pytest.mark.parametrize("algo", ["sacl", "sac", "ddpg"])
def test_learners_train_save_and_load_with_it(algo, tmp_path):
    from evsafe.training.builders import build_scenarios
    from evsafe.training.config import algo_class
    from evsafe.training.run import build_model, make_training_env

    config = with_overrides(ExperimentConfig(), algo=algo, seed=0, episodes=2,
                            train={"features": "station_pooling", "features_hidden": 8, "n_envs": 2,
                                   "eval_every_episodes": 0, "select_model": "final"},
                            algo_params={algo: {"learning_starts": 40, "batch_size": 16}}, **SMALL)
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = build_model(config, env, None, scenarios=scenarios)
    for net in (model.actor, model.critic):
        assert isinstance(net.features_extractor, StationPoolingExtractor)
    model.learn(2 * 96)
    model.save(tmp_path / "m.zip")
    loaded = algo_class(algo).load(tmp_path / "m.zip")
    obs = env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
