"""Bad input at the edge of a run: a one-line error that names the value, before anything is written."""

from __future__ import annotations

import subprocess
import sys

import pytest
from stable_baselines3 import SAC, TD3

from evsafe.algos import TradeoffCMDP
from evsafe.training.builders import build_scenarios, load_model, saved_algorithm
from evsafe.training.config import ExperimentConfig, save_config, with_overrides
from evsafe.training.evaluate import evaluate_run
from evsafe.training.run import make_env

TINY = dict(data={"preset": "paper", "n_days": 6, "validation_days": 2},
            algo_params={a: {"net_arch": [8]} for a in ("sac", "ddpg")})


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "evsafe.cli", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("seed", ["-1", str(2**32)])
def test_seed_out_of_range_is_refused_before_a_run_folder_exists(tmp_path, seed):
    out = tmp_path / "run"
    proc = _cli("train", "--algo", "sacl", "--seed", seed, "--episodes", "2", "--out", str(out))
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    assert f"seed (--seed): expected an integer in [0, 4294967295] (numpy's seed range), got {seed}" in proc.stderr
    assert not out.exists()
    with pytest.raises(ValueError, match=r"seed \(--seed\)"):
        with_overrides(ExperimentConfig(), seed=int(seed))


def test_validation_days_that_leave_no_training_day_name_the_key():
    config = with_overrides(ExperimentConfig(), data={"preset": "paper", "n_days": 6, "validation_days": 5})
    n_train = len(build_scenarios(config, carve=False).train)
    assert n_train <= 5  # the embedded default's 6 days split into train and test
    with pytest.raises(ValueError, match=rf"data\.validation_days=5 leaves no training day: .* has {n_train} train day\(s\); "
                                         rf"set data\.validation_days to at most {n_train - 1}"):
        build_scenarios(config)


def _run_folder(tmp_path, algo: str, model) -> str:
    run = tmp_path / f"{algo}_run"
    run.mkdir()
    save_config(with_overrides(ExperimentConfig(), algo=algo, **TINY), run / "config.yaml")
    model.save(run / "model.zip")
    return str(run)


def test_evaluate_refuses_a_model_of_another_algorithm_naming_both(tmp_path):
    config = with_overrides(ExperimentConfig(), algo="sac", **TINY)
    env = make_env(config, build_scenarios(config))
    run = _run_folder(tmp_path, "sac", TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0))
    proc = _cli("evaluate", run)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "saved by TD3, but" in proc.stderr and "says algo: sac (SAC)" in proc.stderr, proc.stderr
    # the DDPG baseline's own file is told apart from TD3's (SB3 stores no algorithm name)
    ddpg_config = with_overrides(ExperimentConfig(), algo="ddpg", **TINY)
    from stable_baselines3 import DDPG

    ddpg_run = _run_folder(tmp_path, "ddpg", DDPG("MlpPolicy", make_env(ddpg_config, build_scenarios(ddpg_config)),
                                                  policy_kwargs={"net_arch": [8]}, seed=0))
    assert saved_algorithm(f"{ddpg_run}/model.zip") == "DDPG"
    assert type(load_model(ddpg_run)).__name__ == "DDPG"
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"junk\.zip: not a Stable-Baselines3 model archive"):
        saved_algorithm(tmp_path / "junk.zip")


def test_evaluate_refuses_a_model_whose_spaces_are_not_the_runs(tmp_path):
    run = _run_folder(tmp_path, "sac", SAC("MlpPolicy", TradeoffCMDP(4), policy_kwargs={"net_arch": [8]}, seed=0))
    with pytest.raises(ValueError, match=r"sac_run: the model's observation_space does not match the run's env: "
                                         r"Box\(shape=\(2,\), dtype=float32\) against Box\(shape=\(168,\), dtype=float32\)$"):
        evaluate_run(run)
    proc = _cli("evaluate", run)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "does not match the run's env" in proc.stderr, proc.stderr
