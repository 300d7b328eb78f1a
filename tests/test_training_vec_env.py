"""``train.vec_env``: training on one BatchedEVChargingGrid gives the same model, bit for bit, as
training on a DummyVecEnv of wrapped single envs (same seeds, same days, same transitions)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from evsafe.training.config import ExperimentConfig, with_overrides


def _trained_parameters(algo: str, vec_env: str) -> tuple[str, np.ndarray]:
    from evsafe.training.builders import build_scenarios
    from evsafe.training.run import build_model, make_training_env

    config = with_overrides(ExperimentConfig(), algo=algo, seed=3, episodes=2,
                            data={"n_days": 4, "validation_days": 0},
                            train={"vec_env": vec_env, "n_envs": 2, "eval_every_episodes": 0, "select_model": "final"},
                            algo_params={algo: {"learning_starts": 60, "batch_size": 32}})
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = build_model(config, env, None, scenarios=scenarios)
    model.learn(2 * 96)
    return type(env.unwrapped if hasattr(env, "unwrapped") else env).__name__, th.cat(
        [p.detach().flatten() for p in model.policy.parameters()]).numpy()


@pytest.mark.parametrize("algo", ["sacl", "sac"])
def test_batched_training_equals_dummy_vec_env_training(algo):
    th.set_num_threads(1)
    _, dummy = _trained_parameters(algo, "dummy")
    _, batched = _trained_parameters(algo, "batched")
    np.testing.assert_array_equal(dummy, batched)


def test_auto_picks_batched_without_filter_and_dummy_with_it():
    from evsafe.training.run import training_vec_env

    assert training_vec_env(ExperimentConfig()) == "batched"
    assert training_vec_env(with_overrides(ExperimentConfig(), safety_filter={"enabled": True})) == "dummy"
    assert training_vec_env(with_overrides(ExperimentConfig(), train={"n_envs": 1}, episodes=200)) == "single"
    assert training_vec_env(with_overrides(ExperimentConfig(), train={"vec_env": "dummy"})) == "dummy"


def test_cli_n_envs_flag():
    from evsafe.cli import _config, _parser

    config = _config(_parser().parse_args(["train", "--algo", "sac", "--n-envs", "8"]))
    assert config.train.n_envs == 8
    with pytest.raises(ValueError, match=r"train.episodes \(200\) must be a multiple of train.n_envs \(16\).*"
                                         r"use episodes 192 or 208"):
        _config(_parser().parse_args(["train", "--n-envs", "16"]))
    assert _config(_parser().parse_args(["train", "--n-envs", "16", "--episodes", "208"])).train.episodes == 208
