"""The two registered Gymnasium ids: the paper's formulation and the built-in training formulation,
which any SB3 / sb3-contrib agent can train on and :func:`evsafe.evaluate` scores."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import evsafe
from evsafe.algos import CostPenaltyReward
from evsafe.envs import EVChargingGridEnv
from evsafe.envs.wrappers import EnergyCreditReward
from evsafe.training.builders import build_scenarios
from evsafe.training.config import DEFAULT_ENV, ExperimentConfig
from evsafe.training.run import make_env


def test_the_paper_id_keeps_the_paper_formulation():
    env = gym.make(evsafe.ENV_ID)
    config = env.unwrapped.config
    assert (config.voltage_model, config.action_mode, config.action_granularity) == ("lindistflow", "power", "charger")


def test_the_train_id_is_the_formulation_evsafe_train_trains_sac_on():
    env = gym.make(evsafe.TRAIN_ENV_ID)
    config = env.unwrapped.config
    assert {key: getattr(config, key) for key in DEFAULT_ENV} == DEFAULT_ENV
    assert config.preset == ExperimentConfig().data.preset
    wrappers = []
    inner = env
    while isinstance(inner, gym.Wrapper):
        wrappers.append(type(inner))
        inner = inner.env
    assert CostPenaltyReward in wrappers and EnergyCreditReward in wrappers and isinstance(inner, EVChargingGridEnv)

    # step for step the same rewards as evsafe train's own env for SAC (same day, same actions)
    sac = ExperimentConfig(algo="sac")
    reference = make_env(sac, build_scenarios(sac, carve=False))
    actions = np.random.default_rng(0).uniform(-1, 1, size=(96, env.action_space.shape[0])).astype(np.float32)
    for e in (env, reference):
        e.reset(seed=0, options={"split": "train", "day": 3})
    for action in actions:
        ours, theirs = env.step(action), reference.step(action)
        assert ours[1] == pytest.approx(theirs[1], rel=1e-12, abs=1e-12)
        assert ours[4]["cost"] == theirs[4]["cost"]
        if ours[2] or ours[3]:
            break


def test_the_train_id_takes_config_fields_and_reward_options():
    env = gym.make(evsafe.TRAIN_ENV_ID, preset="stressed", energy_credit_aud_per_kwh=0.0, cost_penalty_mu=0.0)
    assert env.unwrapped.config.preset == "stressed"
    assert not isinstance(env.env, (EnergyCreditReward, CostPenaltyReward))  # only gymnasium's own wrappers
    with pytest.raises(ValueError, match="energy_credit_aud_per_kwh"):
        gym.make(evsafe.TRAIN_ENV_ID, energy_credit_aud_per_kwh=-1.0)


def test_an_sb3_contrib_agent_trains_on_the_train_id_and_is_scored_by_evaluate():
    tqc = pytest.importorskip("sb3_contrib", reason="sb3-contrib is in the dev extras").TQC
    env = gym.make(evsafe.TRAIN_ENV_ID)
    model = tqc("MlpPolicy", env, learning_starts=48, batch_size=32, buffer_size=1_000, seed=0,
                policy_kwargs={"net_arch": [32, 32], "n_quantiles": 5, "n_critics": 2})
    model.learn(64)
    assert model.num_timesteps == 64
    result = evsafe.evaluate(model, env=env, days=[0])
    totals = result.totals
    assert len(result.days) == 1
    for key in ("cost_aud", "unfinished_kwh", "vvn", "vva_pu"):
        assert np.isfinite(totals[key]), key
    assert totals["cost_aud"] > 0  # the day's EVs are charged and paid for
