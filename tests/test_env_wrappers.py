"""EnergyCreditReward on the hand-built day of test_env_ev_charging_grid.py."""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.algos import CostPenaltyReward
from evsafe.envs import EnergyCreditReward, EVChargingGridEnv
from tests.helpers import hand_scenario, random_actions, run_day


@pytest.fixture(scope="module")
def scenario():
    return hand_scenario()


def test_credit_is_price_times_stored_energy(scenario):
    env = EnergyCreditReward(EVChargingGridEnv(scenarios=scenario), price_aud_per_kwh=0.25)
    out = run_day(env, random_actions(env, 1))
    for reward, info in zip(out["reward"], out["info"], strict=True):
        assert reward - info["raw_reward"] == pytest.approx(0.25 * float(np.sum(info["battery_delta_kwh"])), abs=1e-12)
        assert info["energy_credit_aud"] == pytest.approx(reward - info["raw_reward"], abs=1e-12)


def test_credit_is_a_constant_of_the_day_in_deadline_mode(scenario):
    """Every EV leaves with its target (or, the one that cannot reach it, with all that full
    power gives it): the day's credit is 0.25 x (30 + 25 + 20 + 20 + 24 + 42 + 4 x 22 x 0.95
    x 0.25) kWh, whatever the actions."""
    env = EnergyCreditReward(EVChargingGridEnv(scenarios=scenario, action_mode="deadline_g2v"), 0.25)
    expected = 0.25 * (30 + 25 + 20 + 20 + 24 + 42 + 4 * 22 * 0.95 * 0.25)
    for seed in range(5):
        out = run_day(env, random_actions(env, seed))
        assert sum(i["energy_credit_aud"] for i in out["info"]) == pytest.approx(expected, abs=1e-9)


def test_penalty_wrapper_keeps_the_env_reward(scenario):
    inner = EnergyCreditReward(EVChargingGridEnv(scenarios=scenario), 0.25)
    env = CostPenaltyReward(inner, mu=10.0)
    plain = EVChargingGridEnv(scenarios=scenario)
    actions = random_actions(env, 2)
    out, ref = run_day(env, actions), run_day(plain, actions)
    np.testing.assert_allclose([i["raw_reward"] for i in out["info"]], ref["reward"], atol=1e-12)


def test_bad_price_rejected(scenario):
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(ValueError, match="price_aud_per_kwh"):
            EnergyCreditReward(EVChargingGridEnv(scenarios=scenario), bad)
