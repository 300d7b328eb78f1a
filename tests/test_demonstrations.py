"""Demonstrations (evsafe.algos.demonstrations): the tracking action inverts the deadline mapping,
collected transitions are the env's own, and the warm start fills the buffer, clones the actor
and trains the critics with the actor fixed."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from evsafe.algos import SACLagrangian
from evsafe.algos.demonstrations import (
    add_to_replay_buffer,
    behaviour_clone,
    collect_demonstrations,
    tracking_action,
    warm_up_critics,
)
from evsafe.data import ScenarioSet
from evsafe.envs import EVChargingGridEnv
from evsafe.envs.wrappers import EnergyCreditReward
from evsafe.training.config import ExperimentConfig, with_overrides


@pytest.fixture(scope="module")
def days():
    return list(ScenarioSet.default(seed=0, preset="paper", n_days=4).train[:2])


def _env(days, **changes):
    config = ExperimentConfig().env.replace(preset="paper", voltage_model="lindistflow", **changes)
    return EVChargingGridEnv(config=config, scenarios=days)


@pytest.mark.parametrize("granularity", ["station", "charger", "fleet"])
def test_tracking_action_inverts_the_mapping_of_the_actions_own_power(days, granularity):
    """Play random actions; at every step, the tracking action of the power an action produced
    produces the same power again (hand-checkable: the mapping is linear in a per unit)."""
    env, twin = _env(days, action_granularity=granularity), _env(days, action_granularity=granularity)
    rng = np.random.default_rng(0)
    env.reset(options={"day": 0})
    twin.reset(options={"day": 0})
    checked = 0
    for _ in range(env.n_steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        back = tracking_action(twin, np.zeros(env.n_chargers))  # computed before either env steps
        assert back.shape == env.action_space.shape and np.all(back >= -1) and np.all(back <= 1)
        *_, info = env.step(a)
        a_track = tracking_action(twin, info["charger_kw"])
        *_, info_twin = twin.step(a_track)
        np.testing.assert_allclose(info_twin["charger_kw"] @ env._station_of_charger.T,
                                   info["charger_kw"] @ env._station_of_charger.T, atol=1e-6)
        checked += int(np.abs(info["charger_kw"]).sum() > 0)
    assert checked > 10  # the day had charging to track


def test_tracking_action_refuses_other_modes_and_bad_targets(days):
    with pytest.raises(ValueError, match="deadline_g2v"):
        env = _env(days, action_mode="power")
        env.reset(options={"day": 0})
        tracking_action(env, np.zeros(env.n_chargers))
    env = _env(days)
    env.reset(options={"day": 0})
    with pytest.raises(ValueError, match="finite"):
        tracking_action(env, np.full(env.n_chargers, np.nan))


def _plans(env, days):
    """A plan per day: full charging power for every connected charger (kW)."""
    plans = {}
    for d in range(len(days)):
        env.reset(options={"day": d})
        plans[d] = env.schedule.connected[: env.n_steps] * env.layout.charge_kw
    return plans


def test_collected_transitions_are_the_envs_own(days):
    env = EnergyCreditReward(_env(days), 0.26)
    demos = collect_demonstrations(env, _plans(env.unwrapped, days))
    n_steps = env.unwrapped.n_steps
    assert demos.actions.shape == (2, n_steps, env.action_space.shape[0])
    assert demos.dones[:, -1].all() and not demos.dones[:, :-1].any()
    # replaying the recorded actions in a fresh env gives the same rewards, costs and observations
    replay = EnergyCreditReward(_env(days), 0.26)
    for d in range(2):
        obs, _ = replay.reset(options={"day": d})
        np.testing.assert_allclose(obs, demos.observations[d, 0])
        for t in range(n_steps):
            obs, r, *_, info = replay.step(demos.actions[d, t])
            assert r == pytest.approx(demos.rewards[d, t], abs=1e-9)
            assert info["cost"] == pytest.approx(demos.costs[d, t], abs=1e-12)
            np.testing.assert_allclose(obs, demos.next_observations[d, t])
        assert replay.unwrapped.t == n_steps


def test_warm_start_fills_the_buffer_clones_the_actor_and_keeps_it_during_critic_warm_up(days):
    env = _env(days)
    demos = collect_demonstrations(env, _plans(env, days))
    model = SACLagrangian("MlpPolicy", env, seed=0, device="cpu", batch_size=64, learning_starts=0,
                          cost_limit=1.0, policy_kwargs={"net_arch": [32, 32]})
    model._setup_learn(total_timesteps=1)  # the logger that train() writes to
    assert add_to_replay_buffer(model, demos) == 2 * env.n_steps
    assert model.replay_buffer.pos == 2 * env.n_steps
    np.testing.assert_allclose(model.replay_buffer.costs[: 2 * env.n_steps, 0], demos.costs.reshape(-1), rtol=1e-6)

    obs = th.as_tensor(demos.observations.reshape(-1, demos.observations.shape[-1]))
    target = th.as_tensor(demos.actions.reshape(-1, demos.actions.shape[-1]))

    def bc_error() -> float:
        with th.no_grad():
            return float(((model.actor(obs, deterministic=True) - target) ** 2).mean())

    before = bc_error()
    behaviour_clone(model, demos, steps=300, batch_size=64)
    after = bc_error()
    assert after < 0.5 * before, (before, after)

    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    critic_before = [p.detach().clone() for p in model.critic.parameters()]
    cost_critic_before = [p.detach().clone() for p in model.cost_critic.parameters()]
    actor_optimizer = model.actor.optimizer
    warm_up_critics(model, steps=20)
    assert all(th.equal(a, b) for a, b in zip(actor_before, model.actor.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(critic_before, model.critic.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(cost_critic_before, model.cost_critic.parameters(), strict=True))
    assert model.actor.optimizer is actor_optimizer  # restored after the warm-up


def test_config_validates_demonstration_keys():
    with pytest.raises(ValueError, match="train.demonstrations"):
        with_overrides(ExperimentConfig(), train={"demonstrations": "expert"})
    with pytest.raises(ValueError, match="deadline_g2v"):
        with_overrides(ExperimentConfig(), env={"action_mode": "power"}, train={"demonstrations": "oracle"})
    with pytest.raises(ValueError, match="train.demo_bc_steps"):
        with_overrides(ExperimentConfig(), train={"demonstrations": "oracle", "demo_bc_steps": -1})
