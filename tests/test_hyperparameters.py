"""Every ``algos.*`` hyperparameter is checked for type and range before anything is built."""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

from evsafe.training.config import (
    _RESERVED_ALGO_KEYS,
    ALGO_TABLE,
    ALGOS,
    DEFAULT_ALGOS,
    ExperimentConfig,
    algo_class,
    with_overrides,
)
from evsafe.training.hyperparameters import HYPERPARAMETER_RULES


def _accepted(algo: str) -> set[str]:
    keys = set(inspect.signature(algo_class(algo).__init__).parameters) - _RESERVED_ALGO_KEYS - {"self"}
    return keys | ALGO_TABLE[algo].extra_keys


@pytest.mark.parametrize("algo", ALGOS)
def test_every_accepted_key_has_a_rule_and_the_built_in_values_pass_it(algo):
    assert _accepted(algo) <= set(HYPERPARAMETER_RULES), _accepted(algo) - set(HYPERPARAMETER_RULES)
    for key, value in DEFAULT_ALGOS[algo].items():
        assert HYPERPARAMETER_RULES[key].accepts(value), (key, value)


# (algo, key, bad value, good value): each bad value is refused with a message naming the key
CASES = [
    ("sac", "batch_size", "big", 64), ("sac", "batch_size", 0, 1), ("sac", "batch_size", 2.5, 2),
    ("sac", "batch_size", True, 8), ("sac", "learning_rate", 0.0, 1e-4), ("sac", "learning_rate", "fast", 3e-4),
    ("sac", "learning_rate", float("nan"), 1e-3), ("sac", "gamma", 1.5, 0.9), ("sac", "tau", 0.0, 1.0),
    ("sac", "buffer_size", -1, 100), ("sac", "learning_starts", -5, 0), ("sac", "train_freq", 0, [2, "episode"]),
    ("sac", "train_freq", [1, "day"], [4, "step"]), ("sac", "gradient_steps", 0, -1), ("sac", "ent_coef", -0.1, "auto_0.1"),
    ("sac", "ent_coef", "auto_x", "auto"), ("sac", "target_entropy", "high", -2.0), ("sac", "net_arch", [], [8]),
    ("sac", "net_arch", [64, "wide"], [64, 64]), ("sac", "net_arch", 64, [64]), ("sac", "policy_kwargs", [1], {}),
    ("sac", "cost_penalty_mu", -1.0, 0.0), ("sac", "use_sde", "yes", False), ("sac", "n_steps", 0, 3),
    ("ddpg", "action_noise_sigma", -0.1, 0.2), ("ddpg", "optimize_memory_usage", 1, False),
    ("sacl", "lambda_lr", 0, 1e-3), ("sacl", "lambda_init", -1.0, 0.5), ("sacl", "lambda_max", "inf", None),
    ("sacl", "constraint_estimate", "batch", "critic"), ("sacl", "cost_window_episodes", 0, 1),
    ("sacl", "lambda_update", "adam", "pid"), ("sacl", "pid_ki", -0.1, 0.1), ("sacl", "gamma_c", 2.0, None),
    ("sacl", "episode_end", "timeout", "truncated"), ("sacl", "lambda_net_arch", [0], None),
    ("sacl", "lambda_warmup_steps", -1, 0), ("sacl", "cost_key", "", "cost"),
]


@pytest.mark.parametrize(("algo", "key", "bad", "good"), CASES)
def test_bad_values_are_refused_naming_the_key(algo, key, bad, good):
    with pytest.raises(ValueError, match=rf"algos\.{algo}\.{key}: expected .*, got "):
        with_overrides(ExperimentConfig(), algo=algo, algo_params={algo: {key: bad}})
    params = {key: good}
    if algo == "sacl" and key == "lambda_max" and good is None:
        params["lambda_init"] = 0.0
    with_overrides(ExperimentConfig(), algo=algo, algo_params={algo: params})  # the good value passes


def test_cli_refuses_a_wrongly_typed_hyperparameter_in_one_line_before_a_run_folder_exists(tmp_path):
    yaml_path = tmp_path / "bad.yaml"
    yaml_path.write_text("algos:\n  sac:\n    batch_size: big\n")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "evsafe.cli", "train", "--algo", "sac", "--config", str(yaml_path),
                           "--episodes", "4", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "algos.sac.batch_size: expected an integer >= 1, got 'big'" in proc.stderr, proc.stderr
    assert str(yaml_path) in proc.stderr
    assert not out.exists()


def test_train_freq_from_yaml_reaches_sb3_as_its_tuple():
    from stable_baselines3.common.type_aliases import TrainFrequencyUnit

    from evsafe.training.builders import build_scenarios
    from evsafe.training.run import build_model, make_env

    config = with_overrides(ExperimentConfig(), algo="sac", data={"preset": "paper", "n_days": 5, "validation_days": 1},
                            algo_params={"sac": {"train_freq": [2, "episode"], "net_arch": [8]}})  # a YAML list
    scenarios = build_scenarios(config)
    model = build_model(config, make_env(config, scenarios), tensorboard_log=None, scenarios=scenarios)
    assert model.train_freq.frequency == 2 and model.train_freq.unit == TrainFrequencyUnit.EPISODE
