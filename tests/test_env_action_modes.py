"""The ``deadline`` action mode and the ``extended`` observation of EVChargingGridEnv, on the
hand-built day of test_env_ev_charging_grid.py (independent of the scenario data layer)."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import TOU_LOOKAHEAD_H, EVChargingGridEnv
from tests.helpers import hand_scenario, random_actions, run_day


@pytest.fixture(scope="module")
def scenario():
    return hand_scenario()


def _unmet(env, actions):
    return sum(i["unmet_kwh"] for i in run_day(env, actions)["info"])


def test_deadline_mode_never_leaves_reachable_demand_unmet(scenario):
    """Property test: for any action sequence, the deadline mapping leaves exactly the demand
    that even full power from arrival cannot meet (one EV of the hand day: 34 kWh needed in 4
    steps at 22 kW), and no more."""
    power = EVChargingGridEnv(scenarios=scenario)
    n = power.action_space.shape[0]
    full = np.ones((96, n), dtype=np.float32)
    floor_kwh = _unmet(power, full)
    # hand computation: the infeasible EV gets 4 steps x 22 kW x 0.95 x 0.25 h = 20.9 kWh of its 34 kWh
    assert floor_kwh == pytest.approx(54.0 - 20.0 - 4 * 22 * 0.95 * 0.25, abs=1e-9)
    env = EVChargingGridEnv(scenarios=scenario, action_mode="deadline")
    for seed in range(20):
        actions = random_actions(env, seed)
        if seed % 4 == 1:
            actions = -np.ones_like(actions)  # the most V2G the mapping allows, every step
        elif seed % 4 == 2:
            actions = np.sign(actions)  # bang-bang
        assert _unmet(env, actions) == pytest.approx(floor_kwh, abs=1e-9), seed
    # the paper's mapping does leave demand unmet under random actions
    assert _unmet(power, random_actions(power, 0)) > floor_kwh + 10.0


def test_deadline_mode_keeps_eqs_1_to_5(scenario):
    env = EVChargingGridEnv(scenarios=scenario, action_mode="deadline")
    out = run_day(env, random_actions(env, 3))
    cap = 22.0
    for info in out["info"]:
        p = info["charger_kw"]
        assert np.all(p <= cap + 1e-9) and np.all(p >= -cap - 1e-9)
        e = info["ev_energy_kwh"]
        conn = e > 0
        assert np.all(e[conn] >= 5.0 - 1e-9) and np.all(e[conn] <= 54.0 + 1e-9)
        assert info["clipped_kw"] == 0.0  # inside the box nothing is projected away
        assert info["deadline_shift_kw"] >= 0.0


def test_deadline_anchor_powers_hand_computed():
    """One EV, 10 kWh short of its target with 3 steps left at 22 kW, eta 0.9, dt 0.25 h:
    later = 2 x 22 x 0.9 x 0.25 = 9.9 kWh, so p_must = (10 - 9.9) / (0.9 x 0.25) = 0.444 kW;
    fastest = min(22, 10 / 0.225) = 22 kW; no V2G possible. A second EV 2 kWh above its target
    with 5 steps left may discharge min(22, (4 x 4.95 + 2) x 0.9 / 0.25) = 22 kW."""
    kw = np.array([22.0, 22.0])
    args = dict(e_kwh=np.array([30.0, 42.0]), e_target_kwh=np.array([40.0, 40.0]),
                steps_left=np.array([3, 5]), lower_kw=-kw, upper_kw=kw, charge_kw=kw,
                eta_ch=np.array([0.9, 0.9]), eta_dis=np.array([0.9, 0.9]), dt_h=0.25)
    p_m1, must = physics.deadline_power_kw(np.array([-1.0, -1.0]), **args)
    p_0, _ = physics.deadline_power_kw(np.array([0.0, 0.0]), **args)
    p_1, _ = physics.deadline_power_kw(np.array([1.0, 1.0]), **args)
    p_half, _ = physics.deadline_power_kw(np.array([0.5, -0.5]), **args)
    assert must[0] == pytest.approx(0.1 / 0.225)
    np.testing.assert_allclose(p_m1, [0.1 / 0.225, -22.0])
    np.testing.assert_allclose(p_0, [0.1 / 0.225, 0.0])
    np.testing.assert_allclose(p_1, [22.0, 0.0])  # above its target the second EV never charges
    np.testing.assert_allclose(p_half, [0.5 * (0.1 / 0.225 + 22.0), -11.0])


def test_extended_observation(scenario):
    env = EVChargingGridEnv(scenarios=scenario, observation="extended", action_mode="deadline")
    check_env(env, skip_render_check=True)
    paper = EVChargingGridEnv(scenarios=scenario)
    obs, _ = env.reset(seed=0)
    obs_p, _ = paper.reset(seed=0)
    sl = env.obs_slices
    n_paper = obs_p.shape[0]
    np.testing.assert_array_equal(obs[:n_paper], obs_p)  # the paper's entries come first, unchanged
    assert obs.shape[0] == n_paper + 3 * env.n_chargers + len(TOU_LOOKAHEAD_H)
    ext = obs[sl["chargers_extended"]].reshape(env.n_chargers, 3)
    # charger 0 of station 0 at step 0: EV with 10 kWh, target 40, leaves at step 30, eta 0.95:
    # laxity = (30 - 30 / (22 x 0.95 x 0.25)) / 96; no headroom; price advantage 0 (flat 0.20
    # until the EV leaves)
    assert ext[0, 0] == pytest.approx((30 - 30 / (22 * 0.95 * 0.25)) / 96, rel=1e-6)
    assert ext[0, 1] == 0.0 and ext[0, 2] == pytest.approx(0.0)
    assert np.all(ext[1:, :] == 0.0)  # every other charger is empty at step 0
    # TOU lookahead at step 0: hours 1..8 ahead are all 0.20 AUD/kWh on the hand day
    np.testing.assert_allclose(obs[sl["tou_ahead"]], 0.20, rtol=1e-6)
    # at step 64 (16:00) the 2 h ahead price is the 17-20 h peak
    for _ in range(64):
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert obs[sl["tou_ahead"]][0] == pytest.approx(0.34, rel=1e-6)  # 17:00
    assert obs[sl["tou_ahead"]][4] == pytest.approx(0.20, rel=1e-6)  # 21:00
    assert env.observation_space.contains(obs)


def test_reference_policies_refuse_other_action_mappings(scenario):
    from evsafe import evaluate
    from evsafe.baselines import rule_based, uncontrolled

    for policy in (rule_based(), uncontrolled()):
        with pytest.raises(ValueError, match="action_mode='power'"):
            evaluate(policy, [scenario], action_mode="deadline")
        with pytest.raises(ValueError, match="action_granularity"):
            evaluate(policy, [scenario], action_granularity="station")


def test_station_granularity_broadcasts_to_chargers(scenario):
    """One action per station equals the per-charger env given that action on each charger."""
    per_station = EVChargingGridEnv(scenarios=scenario, action_mode="deadline", action_granularity="station")
    per_charger = EVChargingGridEnv(scenarios=scenario, action_mode="deadline")
    assert per_station.action_space.shape == (2 * per_station.n_stations,)
    a_st = random_actions(per_station, 5)
    counts = [s.n_chargers for s in per_station.stations]
    a_ch = np.concatenate([np.repeat(a_st[:, :per_station.n_stations], counts, axis=1),
                           a_st[:, per_station.n_stations:]], axis=1)
    out_s, out_c = run_day(per_station, a_st), run_day(per_charger, a_ch)
    np.testing.assert_array_equal(out_s["reward"], out_c["reward"])
    for i_s, i_c in zip(out_s["info"], out_c["info"], strict=True):
        np.testing.assert_array_equal(i_s["charger_kw"], i_c["charger_kw"])
    per_station.reset(seed=0)
    with pytest.raises(ValueError, match="station granularity"):
        per_station.step(np.zeros(per_station.n_chargers + per_station.n_stations))


def test_fleet_action_and_greedy_trading(scenario):
    """One action for every charger, trading by the greedy rule: the same day as the
    per-charger env given that action on every charger and f = 1 where buy >= sell, else 0."""
    fleet = EVChargingGridEnv(scenarios=scenario, action_mode="deadline_g2v", action_granularity="fleet",
                              trading="greedy")
    per_charger = EVChargingGridEnv(scenarios=scenario, action_mode="deadline_g2v")
    assert fleet.action_space.shape == (1,)
    a = random_actions(fleet, 7)
    buy, sell = scenario.buy_aud_per_kwh, scenario.sell_aud_per_kwh
    trade = np.where(buy >= sell, 1.0, -1.0)[:, None] * np.ones((1, fleet.n_stations))
    a_full = np.concatenate([np.repeat(a, fleet.n_chargers, axis=1), trade], axis=1)
    out_f, out_c = run_day(fleet, a), run_day(per_charger, a_full)
    np.testing.assert_array_equal(out_f["reward"], out_c["reward"])
    assert any(i["trade_kwh"] > 0 for i in out_f["info"])
    with pytest.raises(ValueError, match="trading must be one of"):
        EVChargingGridEnv(scenarios=scenario, trading="never")
