"""Named radial networks (evsafe.grid.network): construction, refusal of meshed / disconnected
nets, and the LinDistFlow / AC voltage models against pandapower's runpp on each of them."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from evsafe.grid.network import (
    NETWORK_NAMES,
    RadialNetwork,
    case33bw,
    check_network_name,
    load_network,
)
from evsafe.grid.voltage import LightSimAC, LinDistFlow, PandapowerAC

#: max |v_LinDistFlow - v_runpp| (p.u.) at the nominal load x {0.5, 1.0}, per network (measured
#: values in docs/networks.md; bounds with a margin)
LIN_BOUND_PU = {"case33bw": 0.008, "1-MV-semiurb--0-sw": 0.006, "1-MV-rural--0-sw": 0.008, "mv_oberrhein": 0.01}


def test_registry_names_and_unknown_name():
    assert NETWORK_NAMES[0] == "case33bw"
    assert set(LIN_BOUND_PU) == set(NETWORK_NAMES)
    with pytest.raises(ValueError, match="network must be one of .*'nope'"):
        check_network_name("nope")
    with pytest.raises(ValueError, match="nope"):
        load_network("nope")


def test_case33bw_unchanged():
    nw = load_network("case33bw")
    assert nw.n_bus == 33 and nw.slack_bus == 0
    assert np.isclose(nw.base_p_kw.sum(), 3715.0) and np.isclose(nw.base_q_kvar.sum(), 2300.0)
    assert np.allclose(nw.v_noload_pu, nw.v0_pu)
    assert np.array_equal(nw.source_bus, np.arange(33))
    assert nw.parent[1] == 0 and (nw.parent[1:] >= 0).all()


def test_meshed_net_is_refused_naming_the_loop():
    net = case33bw()
    ties = net.line.index[~net.line.in_service]
    assert len(ties)  # case33bw's five tie lines, out of service in the normal state
    net.line.loc[ties[0], "in_service"] = True
    with pytest.raises(ValueError, match=f"meshed: line {ties[0]} .* closes a loop"):
        RadialNetwork.from_pandapower(net)


def test_disconnected_net_is_refused_naming_an_island_bus():
    net = case33bw()
    line = net.line.index[(net.line.from_bus == 17) | (net.line.to_bus == 17)][0]  # 17 is a leaf (bus 18)
    net.line.loc[line, "in_service"] = False
    with pytest.raises(ValueError, match="disconnected: bus 17 "):
        RadialNetwork.from_pandapower(net)


def test_simbench_with_parallel_transformers_is_refused_unless_radialised():
    import simbench

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net = simbench.get_simbench_net("1-MV-rural--0-sw")
    with pytest.raises(ValueError, match="meshed: .* closes a loop"):
        RadialNetwork.from_pandapower(net)
    nw = load_network("1-MV-rural--0-sw")
    assert nw.n_bus == len(net.bus) - 1  # the two HV busbars are fused by their closed coupler
    assert nw.net.trafo.shape[0] == 2 and (nw.parent >= 0).sum() == nw.n_bus - 1
    assert np.isclose(nw.base_p_kw.sum(), net.load.p_mw.sum() * 1e3)
    assert len(nw.net.sgen) == 0 and len(nw.net.switch) == 0


@pytest.mark.parametrize("name", NETWORK_NAMES)
def test_voltage_models_match_runpp(name):
    nw = load_network(name)
    lin, ac, ref = LinDistFlow(nw), LightSimAC(nw), PandapowerAC(nw)
    for m in (0.5, 1.0):
        p, q = nw.base_p_kw * m, nw.base_q_kvar * m
        v_ref = ref.voltages(p, q)
        assert (nw.v_noload_pu - v_ref).max() > 0.005  # the load pulls the voltage down
        assert np.abs(ac.voltages(p, q) - v_ref).max() < 1e-8
        assert np.abs(lin.voltages(p, q) - v_ref).max() < LIN_BOUND_PU[name]


# --- station layouts by rule, the env config's network ---------------------------------------

def test_placement_rules():
    from evsafe.grid.placement import StationRule, candidate_buses, place_buses

    nw = load_network("case33bw")
    assert place_buses(nw, 4, "weakest").tolist() == [14, 15, 16, 17]  # the end of the longest feeder
    assert place_buses(nw, 4, "spread").tolist() == [8, 17, 21, 32]  # one per lateral
    r = place_buses(nw, 4, "random", seed=1)
    assert r.tolist() == place_buses(nw, 4, "random", seed=1).tolist() and len(set(r.tolist())) == 4
    sb = load_network("1-MV-semiurb--0-sw")
    cand = candidate_buses(sb)
    assert (sb.net.bus.vn_kv.to_numpy()[cand] == 20.0).all() and sb.slack_bus not in cand
    spread = StationRule(n_stations=20, chargers_per_station=3, placement="spread").place(sb)
    assert len({s.bus for s in spread}) == 20 and all(s.n_chargers == 3 for s in spread)
    assert StationRule(n_stations=2, placement="random(7)").seed == 7
    with pytest.raises(ValueError, match="placement must be one of"):
        StationRule(n_stations=2, placement="densest")
    with pytest.raises(ValueError, match="exceeds the 32 candidate buses"):
        place_buses(nw, 40, "spread")
    with pytest.raises(ValueError, match=r"unknown rule key\(s\) \['n_chargers'\]"):
        StationRule.from_mapping({"n_stations": 3, "n_chargers": 2})


def test_env_config_network_and_station_rule():
    from evsafe.envs.ev_charging_grid import EVChargingGridConfig

    assert EVChargingGridConfig().network == "case33bw" and EVChargingGridConfig().stations is None
    with pytest.raises(ValueError, match="EVChargingGridConfig.network must be one of .*'ieee13'"):
        EVChargingGridConfig(network="ieee13")
    cfg = EVChargingGridConfig(network="1-MV-rural--0-sw",
                               stations={"n_stations": 6, "chargers_per_station": 2, "placement": "weakest"})
    assert len(cfg.stations) == 6 and all(s.n_chargers == 2 for s in cfg.stations)
    default = EVChargingGridConfig(network="1-MV-rural--0-sw")  # the preset's stations, re-placed by spread
    assert len(default.stations) == 4 and default.stations[0].n_chargers == 40


def test_cli_network_flag():
    from evsafe.cli import _config, _parser

    c = _config(_parser().parse_args(["baseline", "uncontrolled", "--network", "1-MV-rural--0-sw"]))
    assert c.env.network == "1-MV-rural--0-sw" and len(c.env.stations) == 4
    with pytest.raises(SystemExit):
        _parser().parse_args(["train", "--network", "nope"])


@pytest.mark.parametrize("voltage_model", ["lindistflow", "ac"])
def test_uncontrolled_day_on_simbench(voltage_model):
    from evsafe.envs.ev_charging_grid import EVChargingGridEnv

    env = EVChargingGridEnv(network="1-MV-rural--0-sw", voltage_model=voltage_model, n_days=2,
                            stations={"n_stations": 20, "chargers_per_station": 5, "placement": "weakest"})
    obs, info = env.reset(seed=0, options={"day": 0})
    assert env.n_bus == 96 and env.n_stations == 20 and obs.shape == env.observation_space.shape
    done, steps, energy = False, 0, 0.0
    while not done:
        obs, reward, done, truncated, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
        assert np.isfinite(reward) and info["voltages"].shape == (96,) and not truncated
        energy += info["ev_kw"].sum() * env.dt_h
        steps += 1
    assert steps == env.n_steps and energy > 100.0
    assert info["voltages"].min() > 0.9


def test_experiment_config_round_trip_and_gymnasium_make():
    import gymnasium as gym

    import evsafe
    from evsafe.training.config import config_from_dict

    raw = {"env": {"network": "1-MV-rural--0-sw",
                   "stations": {"n_stations": 5, "chargers_per_station": 2, "placement": "random(4)"}}}
    cfg = config_from_dict(raw)
    again = config_from_dict(cfg.to_dict())  # the rule is saved as its explicit placement
    assert again.env.network == "1-MV-rural--0-sw" and again.env.stations == cfg.env.stations
    assert isinstance(cfg.to_dict()["env"]["stations"], list)
    env = gym.make(evsafe.ENV_ID, network="1-MV-rural--0-sw", n_days=2, voltage_model="lindistflow")
    assert env.unwrapped.n_bus == 96 and env.unwrapped.network.name == "1-MV-rural--0-sw"
