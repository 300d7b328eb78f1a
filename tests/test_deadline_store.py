"""The ``deadline_store`` action mode (storage above the target) and the energy credit capped at
the target, on the hand-built day of test_env_ev_charging_grid.py."""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.envs import EnergyCreditReward, EVChargingGridEnv, physics
from tests.helpers import hand_scenario, random_actions, run_day


@pytest.fixture(scope="module")
def scenario():
    return hand_scenario()


def test_store_anchor_powers_hand_computed():
    """EV 0: 10 kWh short of its target, 3 steps left at 22 kW, eta 0.9, dt 0.25 h: p_must =
    (10 - 2 x 22 x 0.9 x 0.25) / 0.225 = 0.444 kW, no V2G, fastest 22 kW (= full power). EV 1:
    2 kWh above its target with 5 steps left: may discharge 22 kW, p_must = fastest to the
    target = 0, and full power (22 kW) stores above the target."""
    kw = np.array([22.0, 22.0])
    args = dict(e_kwh=np.array([30.0, 42.0]), e_target_kwh=np.array([40.0, 40.0]),
                steps_left=np.array([3, 5]), lower_kw=-kw, upper_kw=kw, charge_kw=kw,
                eta_ch=np.array([0.9, 0.9]), eta_dis=np.array([0.9, 0.9]), dt_h=0.25)
    must0 = 0.1 / 0.225
    expected = {-1.0: [must0, -22.0], -0.75: [must0, -11.0], -0.5: [must0, 0.0], -0.25: [0.5 * (must0 + 22.0), 0.0],
                0.0: [22.0, 0.0], 0.5: [22.0, 11.0], 1.0: [22.0, 22.0]}
    for a, want in expected.items():
        p, must = physics.deadline_store_power_kw(np.full(2, a), **args)
        np.testing.assert_allclose(p, want, err_msg=f"a = {a}")
        np.testing.assert_allclose(must, [must0, 0.0])


def test_store_mode_meets_every_reachable_target(scenario):
    """Property test, as for ``deadline``: whatever the actions (random, all +1 = store at full
    power, all -1 = the most V2G, bang-bang), exactly the demand that full power from arrival
    cannot meet is left unmet (the hand day's one infeasible EV)."""
    power = EVChargingGridEnv(scenarios=scenario)
    floor_kwh = sum(i["unmet_kwh"] for i in run_day(power, np.ones((96, power.action_space.shape[0]), np.float32))["info"])
    env = EVChargingGridEnv(scenarios=scenario, action_mode="deadline_store")
    for seed in range(12):
        actions = random_actions(env, seed)
        if seed % 4 == 1:
            actions = np.ones_like(actions)
        elif seed % 4 == 2:
            actions = -np.ones_like(actions)
        elif seed % 4 == 3:
            actions = np.sign(actions)
        assert sum(i["unmet_kwh"] for i in run_day(env, actions)["info"]) == pytest.approx(floor_kwh, abs=1e-9), seed


def test_store_mode_contains_deadline_g2v_and_stores(scenario):
    """a = -0.5 and a = 0 are deadline_g2v's -1 and +1, step for step; a = +1 leaves EVs above
    their target (energy stored), which deadline_g2v never does."""
    store = EVChargingGridEnv(scenarios=scenario, action_mode="deadline_store")
    g2v = EVChargingGridEnv(scenarios=scenario, action_mode="deadline_g2v")
    n = store.action_space.shape[0]
    for a_store, a_g2v in ((-0.5, -1.0), (0.0, 1.0)):
        out = run_day(store, np.full((96, n), a_store, np.float32))
        ref = run_day(g2v, np.full((96, n), a_g2v, np.float32))
        for i, j in zip(out["info"], ref["info"], strict=True):
            np.testing.assert_allclose(i["charger_kw"], j["charger_kw"], atol=1e-12)
    full = run_day(store, np.ones((96, n), np.float32))
    stored = sum(float(np.sum(i["battery_delta_kwh"])) for i in full["info"])
    to_target = sum(float(np.sum(i["battery_delta_kwh"])) for i in run_day(g2v, np.ones((96, n), np.float32))["info"])
    assert stored > to_target + 1.0


def test_capped_credit_is_a_constant_of_the_day_in_store_mode(scenario):
    """With ``cap_at_target`` the day's credit is 0.25 x the energy each EV needed to reach its
    target (the constant of test_env_wrappers.py), whatever the actions; the plain credit also
    pays for the energy stored above the target."""
    expected = 0.25 * (30 + 25 + 20 + 20 + 24 + 42 + 4 * 22 * 0.95 * 0.25)
    capped = EnergyCreditReward(EVChargingGridEnv(scenarios=scenario, action_mode="deadline_store"), 0.25,
                                cap_at_target=True)
    plain = EnergyCreditReward(EVChargingGridEnv(scenarios=scenario, action_mode="deadline_store"), 0.25)
    for seed in range(6):
        actions = random_actions(capped, seed)
        if seed == 1:
            actions = np.ones_like(actions)
        out = run_day(capped, actions)
        assert sum(i["energy_credit_aud"] for i in out["info"]) == pytest.approx(expected, abs=1e-9), seed
        for reward, info in zip(out["reward"], out["info"], strict=True):
            assert reward - info["raw_reward"] == pytest.approx(info["energy_credit_aud"], abs=1e-12)
    n = plain.action_space.shape[0]
    plain_credit = sum(i["energy_credit_aud"] for i in run_day(plain, np.ones((96, n), np.float32))["info"])
    assert plain_credit > expected + 0.25


def test_store_mode_trains_on_single_envs_only(scenario):
    from evsafe.envs import BatchedEVChargingGrid
    from evsafe.training.config import ExperimentConfig, with_overrides
    from evsafe.training.run import training_vec_env

    with pytest.raises(ValueError, match="deadline_store"):
        BatchedEVChargingGrid(2, EVChargingGridEnv(scenarios=scenario).config.replace(action_mode="deadline_store"),
                              scenarios=[scenario])
    config = with_overrides(ExperimentConfig(), env={"action_mode": "deadline_store"}, source="test")
    assert training_vec_env(config) == "dummy"
    with pytest.raises(ValueError, match="deadline_store"):
        with_overrides(ExperimentConfig(), env={"action_mode": "deadline_store"}, train={"vec_env": "batched"},
                       source="test")
