"""Model selection on validation days (``train.select_model: validation``) and where a run is
judged (``evaluate_run(days=...)``)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from evsafe.training.builders import build_scenarios, load_model
from evsafe.training.config import ExperimentConfig, with_overrides
from evsafe.training.evaluate import evaluate_run
from evsafe.training.run import selection_score, train

SMALL = dict(data={"preset": "paper", "n_days": 6, "validation_days": 2},
             algo_params={a: {"learning_starts": 96, "net_arch": [16, 16], "batch_size": 32} for a in ("sacl", "sac")})


def test_selection_score_follows_each_algorithms_objective():
    sac = with_overrides(ExperimentConfig(), algo="sac")
    mu = sac.algo_params()["cost_penalty_mu"]
    # penalised: cost + mu x safety cost (AUD), hand-computed
    assert selection_score(sac, {"cost_aud": 100.0, "safety_cost": 2.0}, 4, None) == (0.0, 100.0 + mu * 2.0)
    sacl = with_overrides(ExperimentConfig(), algo="sacl")
    # constrained, d = 1 per day over 4 days: safety 3.9 is feasible, 4.1 is not
    feasible = selection_score(sacl, {"cost_aud": 500.0, "safety_cost": 3.9}, 4, 1.0)
    infeasible = selection_score(sacl, {"cost_aud": 100.0, "safety_cost": 4.1}, 4, 1.0)
    safer_infeasible = selection_score(sacl, {"cost_aud": 900.0, "safety_cost": 4.05}, 4, 1.0)
    assert feasible == (0.0, 500.0) and feasible < infeasible  # any feasible policy beats a cheaper infeasible one
    assert safer_infeasible < infeasible  # among infeasible ones, the safest
    with pytest.raises(ValueError, match="cost_limit"):
        selection_score(sacl, {"cost_aud": 1.0, "safety_cost": 0.0}, 4, None)


def test_config_refuses_selection_without_validation_days():
    with pytest.raises(ValueError, match="train.select_model"):
        with_overrides(ExperimentConfig(), train={"select_model": "validation"}, data={"validation_days": 0})
    with pytest.raises(ValueError, match="eval_every_episodes > 0"):
        with_overrides(ExperimentConfig(), train={"eval_every_episodes": 0})  # selection is the default
    with pytest.raises(ValueError, match="train.select_model must be one of"):
        with_overrides(ExperimentConfig(), train={"select_model": "best"})


@pytest.mark.parametrize("algo", ["sacl", "sac"])
def test_selected_model_is_the_best_evaluated_one_and_the_last_is_kept(algo, tmp_path):
    config = with_overrides(ExperimentConfig(), algo=algo, episodes=4, source="test",
                            train={"eval_every_episodes": 1, "checkpoint_every_episodes": 0, "n_envs": 1,
                                   "select_model": "validation"}, **SMALL)
    run = train(config, tmp_path / algo)
    status = json.loads((run / "run.json").read_text())
    curve = pd.read_csv(run / "validation_curve.csv")
    assert len(pd.read_csv(run / "learning_curve.csv")) == len(curve)  # the test-day curve beside it
    assert {"model.zip", "final_model.zip", "best_model.zip"} <= {p.name for p in run.iterdir()}
    # the recorded choice is the minimum of the learning-curve rows by the algorithm's objective
    n_days = len(build_scenarios(config).days("test"))
    cost_limit = status.get("cost_limit")
    scores = [selection_score(config, row, n_days, cost_limit) for _, row in curve.iterrows()]
    best = int(np.argmin([s[0] * 1e12 + s[1] for s in scores]))
    assert status["selected_timesteps"] == int(curve["timesteps"].iloc[best])
    assert tuple(status["selection_score"]) == pytest.approx(scores[best])
    # model.zip is the selected policy: it reproduces the selected row's validation cost
    result, out = evaluate_run(run, days="validation", voltage_model="ac")
    assert result.totals["cost_aud"] == pytest.approx(curve["cost_aud"].iloc[best], rel=1e-9)
    assert out == run / "evaluation" / "validation" / "ac"
    final = load_model(run / "final_model.zip")
    assert final.num_timesteps == status["completed_timesteps"]
    # the multiplier's trajectory: SACL's lambda at each evaluation, nan for SAC
    lam = pd.read_csv(run / "learning_curve.csv")["lambda"].to_numpy()
    if algo == "sacl":
        # the last row is taken at the last env step, before that step's gradient updates; each dual
        # (Adam, lr 1e-3) step moves lambda by about 1e-3 at most
        assert np.all(lam >= 0.0) and lam[-1] > 0.0 and lam[-1] == pytest.approx(final.lagrange_multiplier, abs=0.01)
    else:
        assert np.isnan(lam).all()


def test_evaluate_run_judges_on_the_test_days_not_the_validation_days(tmp_path):
    config = with_overrides(ExperimentConfig(), algo="sac", episodes=2, source="test",
                            train={"eval_every_episodes": 0, "checkpoint_every_episodes": 0, "n_envs": 1,
                                   "select_model": "final"}, **SMALL)
    run = train(config, tmp_path / "run")
    test_result, _ = evaluate_run(run, voltage_model="lindistflow")
    val_result, _ = evaluate_run(run, voltage_model="lindistflow", days="validation")
    full = build_scenarios(config, carve=False)
    carved = build_scenarios(config)
    assert len(test_result.days) == len(full.days("test"))
    assert len(val_result.days) == len(carved.days("test")) == 2
    assert {d.name for d in carved.days("test")} <= {d.name for d in full.days("train")}
    with pytest.raises(ValueError, match="days must be"):
        evaluate_run(run, days="train")
