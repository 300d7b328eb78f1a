"""``evsafe tune``: an Optuna study scored on validation days, saved and resumable."""

from __future__ import annotations

import pandas as pd
import pytest
import yaml

from evsafe.cli import main
from evsafe.training.config import ExperimentConfig, load_config
from evsafe.tuning import OBJECTIVE_COST_WEIGHT, TuneOptions, objective_value, trial_config
from tests.helpers import TINY

pytest.importorskip("optuna")


def test_trial_config_trains_on_validation_days_only():
    config = trial_config(ExperimentConfig(), "sac", {"learning_rate": 5e-4}, budget_days=8, seed=2)
    assert config.data.validation_days > 0 and config.train.episodes == 8 and config.seed == 2
    assert config.algo_params("sac")["learning_rate"] == 5e-4
    from evsafe.training.run import build_scenarios

    scenarios = build_scenarios(config)
    full = build_scenarios(ExperimentConfig(), carve=False)  # the full set: its test days
    test_names = {s.name for s in full.days("test")}
    assert not test_names & {s.name for s in scenarios.days("train") + scenarios.days("test")}
    assert len(scenarios.days("test")) == config.data.validation_days


def test_objective_prices_sacl_constraint_violation():
    totals = {"cost_aud": 100.0, "safety_cost": 5.0}
    assert objective_value("sac", totals, n_days=10, cost_limit=0.25) == 100.0
    assert objective_value("sacl", totals, n_days=10, cost_limit=0.25) == pytest.approx(
        100.0 + OBJECTIVE_COST_WEIGHT * (5.0 - 2.5))
    assert objective_value("sacl", {"cost_aud": 100.0, "safety_cost": 1.0}, 10, 0.25) == 100.0


def test_bad_options_rejected():
    with pytest.raises(ValueError, match="trials"):
        TuneOptions(trials=0)
    with pytest.raises(ValueError, match="budget_days"):
        TuneOptions(budget_days=-1)


def test_tune_cli_writes_study_and_resumes(tmp_path, capsys):
    base = tmp_path / "tiny.yaml"
    base.write_text(yaml.safe_dump({**TINY, "data": {"validation_days": 2}}))
    out = tmp_path / "study"
    args = ["tune", "--algo", "sac", "--trials", "1", "--budget", "1", "--config", str(base), "--out", str(out)]
    assert main(args) == 0
    assert "best trial 0" in capsys.readouterr().out
    assert main(args) == 0  # resumes the same study: one more trial
    trials = pd.read_csv(out / "trials.csv")
    assert list(trials["number"]) == [0, 1]
    assert (trials["objective"] == trials["cost_aud"]).all()
    assert (out / "study.db").is_file() and (out / "trials" / "trial_001" / "model.zip").is_file()
    best = load_config(out / "best.yaml")
    assert best.algo == "sac" and best.data.validation_days == 2
    # the trial-only settings (no evaluation, no checkpoints) do not leak into the chosen config
    assert best.train.eval_every_episodes == TINY["train"]["eval_every_episodes"]
    assert best.train.checkpoint_every_episodes == TINY["train"]["checkpoint_every_episodes"]
