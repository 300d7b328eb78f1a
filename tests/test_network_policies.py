"""Every policy on a SimBench net (issue 14, "every policy works on every network"): the reference
policies and the oracle run a test day of ``1-MV-rural--0-sw`` with a 6-station rule, and SACL, SAC
and DDPG build, train a few steps and act there through the same training stack as on case33bw."""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.training.config import ExperimentConfig, with_overrides

NET = {"network": "1-MV-rural--0-sw", "stations": {"n_stations": 6, "chargers_per_station": 2,
                                                     "placement": "weakest"}}


def _config(algo: str = "sacl") -> ExperimentConfig:
    return with_overrides(ExperimentConfig(), algo=algo, seed=0, episodes=2, env=NET,
                          data={"n_days": 4, "validation_days": 0},
                          train={"n_envs": 2, "eval_every_episodes": 0, "select_model": "final"},
                          algo_params={algo: {"learning_starts": 48, "batch_size": 16}})


@pytest.mark.parametrize("policy", ["uncontrolled", "rule_based", "oracle"])
def test_reference_policies_run_a_simbench_day(policy):
    from evsafe import evaluate
    from evsafe.evaluation import baseline_policy
    from evsafe.training.builders import build_scenarios, reference_env_config

    config = _config()
    result = evaluate(baseline_policy(policy), build_scenarios(config), config=reference_env_config(config),
                      days=[0])
    tot = result.totals
    assert np.isfinite(tot["cost_aud"]) and tot["unfinished_kwh"] < 1e-6 and tot["vvn"] >= 0


@pytest.mark.parametrize("algo", ["sacl", "sac", "ddpg"])
def test_learners_train_and_act_on_a_simbench_net(algo):
    from evsafe.training.builders import build_scenarios
    from evsafe.training.run import build_model, make_training_env

    config = _config(algo)
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    assert env.get_attr("n_bus")[0] == 96 and env.action_space.shape == (6,)
    model = build_model(config, env, None, scenarios=scenarios)
    model.learn(96)
    action, _ = model.predict(env.reset(), deterministic=True)
    assert action.shape == (2, 6) and np.all(np.abs(action) <= 1.0)
