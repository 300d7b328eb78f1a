"""SACL's per-beta cost budget: ``cost_limit_fraction`` x uncontrolled charging's daily safety cost."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evsafe import evaluate
from evsafe.baselines import uncontrolled
from evsafe.data import ScenarioSet
from evsafe.training.config import ExperimentConfig, with_overrides
from evsafe.training.run import resolved_cost_limit, train


@pytest.fixture(scope="module")
def scenarios() -> ScenarioSet:
    return ScenarioSet.default(seed=0, n_days=5, preset="stressed")  # 4 train + 1 test days of the stressed preset


def test_budget_is_the_fraction_of_uncontrolled_cost_at_every_beta(scenarios):
    days = evaluate(uncontrolled(), scenarios, split="train").days  # judged under AC, like the training default
    vvn, vva = days["vvn"].mean(), days["vva_pu"].mean()
    assert vvn > 0 and vva > 0
    for beta in (0.0, 0.5, 1.0):
        config = with_overrides(ExperimentConfig(), beta=beta, algo_params={"sacl": {"cost_limit_fraction": 0.2}})
        # eq. (16): c = beta VVN + (1 - beta) VVA, per day; the budget is 20 % of its mean
        assert resolved_cost_limit(config, scenarios) == pytest.approx(0.2 * (beta * vvn + (1 - beta) * vva), rel=1e-9)
    # at beta = 0 the budget is in VVA units (p.u.), far below the VVN-dominated budget at beta = 1
    low = resolved_cost_limit(with_overrides(ExperimentConfig(), beta=0.0), scenarios)
    high = resolved_cost_limit(with_overrides(ExperimentConfig(), beta=1.0), scenarios)
    assert 0 < low < high / 10


def test_explicit_budget_and_validation(scenarios):
    config = with_overrides(ExperimentConfig(), algo_params={"sacl": {"cost_limit": 2.5, "cost_limit_fraction": None}})
    assert resolved_cost_limit(config, scenarios) == 2.5
    with pytest.raises(ValueError, match="exactly one of cost_limit"):
        with_overrides(ExperimentConfig(), algo_params={"sacl": {"cost_limit": 2.5}})
    with pytest.raises(ValueError, match="exactly one of cost_limit"):
        with_overrides(ExperimentConfig(), algo_params={"sacl": {"cost_limit_fraction": None}})
    with pytest.raises(ValueError, match=r"algos\.sacl\.cost_limit_fraction: expected a finite number >= 0, or null, got -0\.1"):
        with_overrides(ExperimentConfig(), algo_params={"sacl": {"cost_limit_fraction": -0.1}})


def test_training_uses_and_records_the_resolved_budget(tmp_path):
    config = with_overrides(ExperimentConfig(), episodes=4, preset="paper",
                            train={"eval_every_episodes": 0, "checkpoint_every_episodes": 0, "select_model": "final"},
                            algo_params={"sacl": {"learning_starts": 96, "net_arch": [16, 16], "batch_size": 32}})
    run = train(config, tmp_path / "run")
    recorded = json.loads((run / "run.json").read_text())["cost_limit"]
    from evsafe.training.builders import build_scenarios, load_model

    expected = resolved_cost_limit(config, build_scenarios(config))
    assert recorded == pytest.approx(expected, rel=1e-12) and np.isfinite(recorded)
    assert load_model(run).cost_limit == pytest.approx(expected, rel=1e-12)
