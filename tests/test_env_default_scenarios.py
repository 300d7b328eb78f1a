"""EVChargingGridEnv on the embedded default ScenarioSet (evsafe.data.scenario_set)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import evsafe  # noqa: F401
from evsafe.data import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.grid.network import RadialNetwork, case33bw
from evsafe.grid.voltage import LightSimAC


@pytest.fixture(scope="module")
def scenarios() -> ScenarioSet:
    return ScenarioSet.default(seed=0)


def _policy_day_vvn(env, split, day, charger_action):
    env.reset(options={"split": split, "day": day})
    a = np.zeros(env.action_space.shape)
    a[: env.n_chargers] = charger_action  # +1: every connected EV at full power (projected)
    a[env.n_chargers:] = -1.0  # no trading (does not change voltages)
    vvn, unmet = 0, 0.0
    while True:
        _, _, terminated, _, info = env.step(a)
        vvn += info["vvn"]
        unmet += info["unmet_kwh"]
        if terminated:
            return vvn, unmet


def test_env_defaults_to_scenarioset_default():
    env = gym.make("evsafe/EVChargingGrid-v0", scenario_seed=0)
    base = env.unwrapped
    assert base.scenarios.source.startswith("embedded default, preset 'stressed_spot', seed 0")
    assert base.stations == base.scenarios.stations
    obs, info = env.reset(seed=0)
    assert info["split"] == "train" and info["day"].startswith("default-")
    assert env.observation_space.contains(obs)


def test_uncontrolled_charging_violates_idle_does_not_under_default_model(scenarios):
    """The env's default model (lindistflow), every default test day: all connected EVs at full
    power cause violations, all chargers idle cause none (docs/calibration.md)."""
    env = EVChargingGridEnv(scenarios=scenarios)
    assert env.voltage_model.name == "lindistflow"
    full = [_policy_day_vvn(env, "test", d, 1.0)[0] for d in range(len(scenarios.test))]
    idle = [_policy_day_vvn(env, "test", d, 0.0)[0] for d in range(len(scenarios.test))]
    assert sum(full) > 0
    assert sum(idle) == 0


def test_uncontrolled_vs_idle_under_ac_and_base_case(scenarios):
    """Exact AC on every default test day (the stressed layout): uncontrolled charging never has fewer
    violations than idle; idle never has more than the base load alone (no EV, no PV) computed
    directly with LightSimAC; and the preset's calibration targets hold (docs/calibration.md):
    idle at most 0.5 violating bus-steps per day, uncontrolled charging at least 20."""
    env = EVChargingGridEnv(scenarios=scenarios, voltage_model="ac")
    network = RadialNetwork.from_pandapower(case33bw())
    base_model = LightSimAC(network)
    full, idle = [], []
    for day, sc in enumerate(scenarios.test):
        vvn_full, unmet_full = _policy_day_vvn(env, "test", day, 1.0)
        vvn_idle, unmet_idle = _policy_day_vvn(env, "test", day, 0.0)
        full.append(vvn_full)
        idle.append(vvn_idle)
        n_base = 0
        for m in sc.base_load_multiplier:
            v = base_model.voltages(network.base_p_kw * m, network.base_q_kvar * m)
            n_base += int(np.sum(v < 0.95) + np.sum(v > 1.05))
        assert vvn_idle <= n_base  # PV only lifts voltages
        assert vvn_full >= vvn_idle
        assert unmet_full <= unmet_idle
    n_days = len(scenarios.test)
    assert sum(idle) <= 0.5 * n_days
    assert sum(full) >= 20 * n_days


def test_lindistflow_counts_fewer_violations_than_ac(scenarios):
    """eq. (11) neglects losses and so over-estimates voltages: on the default days it counts
    no more violations than exact AC (measured: 9 vs 105 bus-steps over the 15 test days under
    uncontrolled charging; see docs/env.md)."""
    lin = EVChargingGridEnv(scenarios=scenarios, voltage_model="lindistflow")
    ac = EVChargingGridEnv(scenarios=scenarios, voltage_model="ac")
    days = range(min(5, len(scenarios.test)))
    n_lin = sum(_policy_day_vvn(lin, "test", d, 1.0)[0] for d in days)
    n_ac = sum(_policy_day_vvn(ac, "test", d, 1.0)[0] for d in days)
    assert n_lin <= n_ac


def test_random_policy_day_bookkeeping_on_default(scenarios):
    env = EVChargingGridEnv(scenarios=scenarios)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    n_sessions = len(env.scenario.sessions)
    departed, steps = 0, 0
    while True:
        obs, r, terminated, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert env.observation_space.contains(obs)
        net = info["ev_kw"] - info["pv_kw"]
        np.testing.assert_allclose(net, info["trade_kw"] + info["grid_import_kw"] - info["grid_export_kw"], atol=1e-9)
        assert r == pytest.approx(-(info["energy_cost"] + info["degradation_cost"] + info["unmet_penalty"]))
        departed += int(info["departing"].sum())
        steps += 1
        if terminated:
            break
    assert steps == env.scenario.n_steps
    assert departed == n_sessions


def test_config_stations_must_match_the_scenario_set(scenarios):
    from evsafe.grid import StationSpec

    moved = (StationSpec(bus=9),) + tuple(scenarios.stations[1:])
    with pytest.raises(ValueError, match="differ from the scenario set"):
        EVChargingGridEnv(scenarios=scenarios, stations=moved)
    env = EVChargingGridEnv(scenarios=scenarios, stations=tuple(scenarios.stations))
    assert env.n_chargers == 160 and env.n_stations == 4
