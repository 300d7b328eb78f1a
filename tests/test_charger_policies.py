"""The policies shared by every charger (evsafe.algos.charger_policies), on the hand-built day."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from evsafe.algos import SACLagrangian
from evsafe.algos.charger_policies import SharedChargerSACLagrangianPolicy, SharedChargerSACPolicy
from evsafe.algos.extractors import env_layout_kwargs
from evsafe.envs import EVChargingGridEnv
from tests.helpers import hand_scenario


@pytest.fixture(scope="module")
def env():
    return EVChargingGridEnv(scenarios=hand_scenario(), observation="extended", action_mode="deadline_store",
                             action_granularity="charger", trading="greedy")


def _model(env, cls=SAC, policy=SharedChargerSACPolicy, **kwargs):
    return cls(policy, env, seed=0, learning_starts=8, batch_size=8, device="cpu",
               policy_kwargs={**env_layout_kwargs(env), "hidden": 8, "net_arch": [16, 16]}, **kwargs)


def _swap_chargers(env, obs: np.ndarray, i: int, j: int) -> np.ndarray:
    """``obs`` with chargers ``i`` and ``j`` (same station) exchanged in every per-charger block."""
    out = obs.copy()
    for block in ("chargers", "chargers_extended"):
        start = env.obs_slices[block].start
        a, b = slice(start + 3 * i, start + 3 * i + 3), slice(start + 3 * j, start + 3 * j + 3)
        out[a], out[b] = obs[b], obs[a]
    return out


def _busy_observation(env) -> np.ndarray:
    obs, _ = env.reset(seed=0)
    for _ in range(40):  # mid-morning: several EVs connected
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    return obs


def test_actor_is_shared_by_the_chargers_of_a_station(env):
    """Exchanging two chargers' features (same station) exchanges their actions and nothing else:
    one network maps each charger's context to its action."""
    model = _model(env)
    obs = _busy_observation(env)
    station = np.asarray(env.charger_station)
    i, j = np.flatnonzero(station == station[0])[:2]
    start = env.obs_slices["chargers"].start  # charger i: an EV with energy missing; charger j: empty
    obs[start + 3 * i:start + 3 * i + 3] = [1.0, 0.5, 0.3]
    obs[start + 3 * j:start + 3 * j + 3] = 0.0
    a, _ = model.predict(obs, deterministic=True)
    b, _ = model.predict(_swap_chargers(env, obs, i, j), deterministic=True)
    assert a.shape == (env.n_chargers,) and abs(a[i] - a[j]) > 1e-6
    expected = a.copy()
    expected[[i, j]] = a[[j, i]]
    np.testing.assert_allclose(b, expected, atol=1e-6)


def test_critic_pools_each_charger_with_its_own_action(env):
    """Q is invariant to exchanging two chargers of a station together with their actions, and
    changes when only the actions are exchanged (it knows which action went to which charger)."""
    model = _model(env)
    obs = _busy_observation(env)
    station = np.asarray(env.charger_station)
    i, j = np.flatnonzero(station == station[0])[:2]
    obs_j = obs.copy()
    # charger i: an EV with some energy missing; charger j: empty
    start = env.obs_slices["chargers"].start
    obs_j[start + 3 * i:start + 3 * i + 3] = [1.0, 0.5, 0.3]
    obs_j[start + 3 * j:start + 3 * j + 3] = 0.0
    act = np.zeros(env.n_chargers, dtype=np.float32)
    act[i], act[j] = 0.9, -0.7
    swapped_act = act.copy()
    swapped_act[[i, j]] = act[[j, i]]
    with th.no_grad():
        q = model.critic.q1_forward(th.as_tensor(obs_j[None]), th.as_tensor(act[None]))
        q_both = model.critic.q1_forward(th.as_tensor(_swap_chargers(env, obs_j, i, j)[None]),
                                         th.as_tensor(swapped_act[None]))
        q_actions = model.critic.q1_forward(th.as_tensor(obs_j[None]), th.as_tensor(swapped_act[None]))
    assert float(q) == pytest.approx(float(q_both), abs=1e-5)
    assert abs(float(q) - float(q_actions)) > 1e-6


@pytest.mark.parametrize("cls,policy", [(SAC, SharedChargerSACPolicy), (SACLagrangian, SharedChargerSACLagrangianPolicy)])
def test_learns_saves_and_loads(env, tmp_path, cls, policy):
    model = _model(env, cls, policy, **({"cost_limit": 1.0} if cls is SACLagrangian else {}))
    model.learn(24)
    obs = _busy_observation(env)
    a, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model", device="cpu")
    b, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b)
    if cls is SACLagrangian:
        assert type(loaded.cost_critic).__name__ == "PooledChargerCritic"
    # the policy on its own (SB3's BasePolicy.save / load: its constructor parameters)
    model.policy.save(tmp_path / "policy.pt")
    alone = policy.load(tmp_path / "policy.pt", device="cpu")
    np.testing.assert_array_equal(alone.predict(obs, deterministic=True)[0], a)


def test_wrong_action_layout_refused():
    station_env = EVChargingGridEnv(scenarios=hand_scenario(), observation="extended", action_mode="deadline_g2v",
                                    action_granularity="station", trading="greedy")
    with pytest.raises(ValueError, match="one action per charger"):
        _model(station_env)


def test_config_refuses_charger_shared_outside_sac_and_per_charger_actions():
    from evsafe.training.config import ExperimentConfig, with_overrides

    with pytest.raises(ValueError, match="charger_shared"):
        with_overrides(ExperimentConfig(), algo="ddpg", env={"action_granularity": "charger"},
                       train={"features": "charger_shared"}, source="test")
    with pytest.raises(ValueError, match="charger_shared"):
        with_overrides(ExperimentConfig(), train={"features": "charger_shared"}, source="test")
    config = with_overrides(ExperimentConfig(), algo="sac", env={"action_granularity": "charger"},
                            train={"features": "charger_shared"}, source="test")
    assert config.train.features == "charger_shared"
