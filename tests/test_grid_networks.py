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


def test_meshed_net_error_names_a_real_loop():
    """The buses the error lists form a cycle of the net's graph (pandapower's own topology graph
    as the reference), closed by the element it names."""
    import re

    import pandapower.topology as top

    net = case33bw()
    ties = net.line.index[~net.line.in_service]
    net.line.loc[ties[2], "in_service"] = True
    with pytest.raises(ValueError) as err:
        RadialNetwork.from_pandapower(net)
    buses = [int(b) for b in re.search(r"closes a loop: buses ([\d -]+) \(", str(err.value)).group(1).split(" - ")]
    assert buses[0] == buses[-1] and len(set(buses[:-1])) == len(buses) - 1 >= 3
    graph = top.create_nxgraph(net)
    assert all(graph.has_edge(u, v) for u, v in zip(buses, buses[1:], strict=False))
    tie = net.line.loc[ties[2]]
    assert {int(tie.from_bus), int(tie.to_bus)} in [{u, v} for u, v in zip(buses, buses[1:], strict=False)]
    assert f"line {ties[2]}" in str(err.value)


def test_disconnected_net_is_refused_naming_an_island_bus():
    net = case33bw()
    line = net.line.index[(net.line.from_bus == 17) | (net.line.to_bus == 17)][0]  # 17 is a leaf (bus 18)
    net.line.loc[line, "in_service"] = False
    with pytest.raises(ValueError, match="disconnected: bus 17 .* island has 1 bus"):
        RadialNetwork.from_pandapower(net)


def test_disconnected_net_error_lists_the_island():
    """Cut mid-feeder: the island the error lists is the set of buses pandapower's topology finds
    unsupplied."""
    import re

    import pandapower.topology as top

    net = case33bw()
    line = net.line.index[(net.line.from_bus == 12) & (net.line.to_bus == 13)][0]
    net.line.loc[line, "in_service"] = False
    unsupplied = sorted(int(b) for b in top.unsupplied_buses(net))
    assert len(unsupplied) > 3
    with pytest.raises(ValueError) as err:
        RadialNetwork.from_pandapower(net)
    listed = re.search(r"island has (\d+) bus\(es\): ([\d, ]+) \(", str(err.value))
    assert int(listed.group(1)) == len(unsupplied)
    assert [int(b) for b in listed.group(2).split(", ")] == unsupplied


@pytest.mark.parametrize("table", ["shunt", "impedance"])
def test_elements_evsafe_does_not_model_are_refused(table):
    import pandapower as pp

    net = case33bw()
    if table == "shunt":
        pp.create_shunt(net, bus=5, q_mvar=0.1)
    else:
        pp.create_impedance(net, from_bus=3, to_bus=20, rft_pu=0.01, xft_pu=0.01, sn_mva=1.0)
    with pytest.raises(ValueError, match=f"1 in-service {table} element"):
        RadialNetwork.from_pandapower(net)
    net[table]["in_service"] = False
    RadialNetwork.from_pandapower(net)  # out of service: dropped, as every other element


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


# --- base load: the SimBench nets' own load profiles (base_load: network) ---------------------

def _csv_columns(columns):
    """Columns of SimBench's LoadProfile.csv, read here with pandas (independently of evsafe's reader)."""
    import pandas as pd

    from evsafe.data.simbench_profiles import simbench_data_dir

    return pd.read_csv(simbench_data_dir() / "LoadProfile.csv", sep=";", usecols=list(columns))


def test_network_base_load_hand_checked_against_the_csv():
    from evsafe.data import ScenarioSet
    from evsafe.data.base_load import base_load_kw

    net = load_network("1-MV-semiurb--0-sw")
    day = ScenarioSet.default(seed=0, n_days=2, preset="stressed").train[0]  # daily normalisation, peak 0.59
    d, t = day.simbench_day, 75  # 18:45
    assert day.name == f"default-{np.datetime64('2016-01-01') + d}"
    buses, counts = np.unique(net.load_bus, return_counts=True)
    load = int(np.flatnonzero(net.load_bus == buses[counts == 1][3])[0])  # a bus with one load
    bus, prof = int(net.load_bus[load]), net.load_profile[load]
    homes, shops = ("H0-A", "H0-B", "H0-C", "H0-G", "H0-H", "H0-L"), ("G0-A",)
    csv = _csv_columns([f"{prof}_pload", f"{prof}_qload", *(f"{h}_pload" for h in homes + shops)])
    mix = (0.6 * np.mean([csv[f"{h}_pload"] / csv[f"{h}_pload"].mean() for h in homes], axis=0)
           + 0.4 * (csv["G0-A_pload"] / csv["G0-A_pload"].mean()).to_numpy())  # the mix at annual mean 1
    level = 0.59 / mix[96 * d:96 * (d + 1)].max()  # daily normalisation: the mix peaks at 0.59 on the day
    pload, qload = csv[f"{prof}_pload"].to_numpy(), csv[f"{prof}_qload"].to_numpy()
    row = net.net.load.iloc[load]
    p, q = base_load_kw(net, day, "network")
    assert p.shape == q.shape == (96, net.n_bus)
    np.testing.assert_allclose(p[t, bus], level * row.p_mw * 1e3 * pload[96 * d + t] / pload.mean(), rtol=1e-9)
    np.testing.assert_allclose(q[t, bus], level * row.q_mvar * 1e3 * qload[96 * d + t] / pload.mean(), rtol=1e-9)
    p_mix, q_mix = base_load_kw(net, day, "mix")  # the mix: nominal x the scenario's multiplier
    np.testing.assert_array_equal(p_mix[t], net.base_p_kw * day.base_load_multiplier[t])
    np.testing.assert_array_equal(q_mix[t], net.base_q_kvar * day.base_load_multiplier[t])
    assert p[:, net.slack_bus].max() == 0.0 and np.isclose(p[t].sum(), p_mix[t].sum(), rtol=0.5)


def test_network_base_load_keeps_each_loads_annual_energy_under_annual_normalisation():
    from evsafe.data.base_load import base_load_kw
    from evsafe.data.scenario import EVSessions, Scenario
    from evsafe.data.simbench_profiles import base_load_multiplier

    net = load_network("1-MV-rural--0-sw")
    z = np.zeros(24)
    total = {"mix": 0.0, "network": 0.0}
    for d in range(366):  # hourly steps: the resampling is energy preserving
        day = Scenario(f"d{d}", 1.0, z, z, z, np.zeros((24, 1)), base_load_multiplier(d, 1.0, 0.7, "annual"),
                       EVSessions.empty(), EVSessions.empty(), simbench_day=d)
        for mode in total:
            total[mode] = total[mode] + base_load_kw(net, day, mode)[0].sum(axis=0)
    np.testing.assert_allclose(total["network"], total["mix"], rtol=1e-9, atol=1e-6)  # kWh per bus and year


def test_base_load_option_is_validated():
    from evsafe.data import ScenarioSet
    from evsafe.data.base_load import resolve_base_load
    from evsafe.envs.ev_charging_grid import EVChargingGridConfig, EVChargingGridEnv
    from evsafe.grid.network import _BUILDERS

    with pytest.raises(ValueError, match=r"EVChargingGridConfig.base_load must be one of \('auto', 'mix', 'network'\)"):
        EVChargingGridConfig(base_load="simbench")
    with pytest.raises(ValueError, match="EVChargingGridConfig.base_load = 'network': network 'case33bw' has no load"):
        EVChargingGridEnv(base_load="network", n_days=2)
    assert EVChargingGridEnv(n_days=2).base_load == "mix"
    assert resolve_base_load(load_network("mv_oberrhein"), "auto") == "mix"
    assert resolve_base_load(load_network("1-MV-rural--0-sw"), "auto") == "network"
    raw = _BUILDERS["1-MV-rural--0-sw"]()
    raw.load.loc[raw.load.index[5], "profile"] = "lv_suburb9"
    bad = RadialNetwork.from_pandapower(raw, name="edited")
    name = raw.load.name.iloc[5]
    with pytest.raises(ValueError, match=f"load '{name}' of network 'edited' names the load profile 'lv_suburb9'"):
        resolve_base_load(bad, "auto")
    # a scenario that is not a SimBench day cannot take the network's profiles
    day = ScenarioSet.default(seed=0, n_days=2).train[0]
    undated = type(day)(**{**{f: getattr(day, f) for f in day.__dataclass_fields__}, "simbench_day": None})
    env = EVChargingGridEnv(network="1-MV-rural--0-sw", scenarios=[undated], stations=None)
    with pytest.raises(ValueError, match="has no simbench_day: base_load = 'network'"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="simbench_day must be None or an int in"):
        type(day)(**{**{f: getattr(day, f) for f in day.__dataclass_fields__}, "simbench_day": 366})


def test_env_and_oracle_read_the_same_network_base_load():
    from evsafe.baselines import mpc
    from evsafe.baselines.oracle_lp import (
        lindistflow_voltages,
        oracle_problem_from_env,
        problem_injections,
    )
    from evsafe.data.base_load import base_load_kw
    from evsafe.envs.ev_charging_grid import EVChargingGridEnv

    rule = {"n_stations": 6, "chargers_per_station": 2, "placement": "spread"}
    env = EVChargingGridEnv(network="1-MV-rural--0-sw", n_days=2, stations=rule)
    env.reset(seed=0, options={"split": "test", "day": 0})
    assert env.base_load == "network"
    p, q = base_load_kw(env.network, env.scenario, "network")
    idle = -env.scenario.pv_kw
    problem = oracle_problem_from_env(env)
    inj = problem_injections(env.scenario, problem)
    lin = LinDistFlow(env.network)
    v_plan = lindistflow_voltages(env.scenario, problem, np.zeros_like(idle))
    for t in (0, 40, 75):
        bp, bq = env.bus_injections(idle[t], t)
        np.testing.assert_allclose(bp - env._bus_of_station @ idle[t], p[t], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(bq, q[t])
        for a, b in zip(inj(idle[t], t), (bp, bq), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v_plan[t], lin.voltages(p[t], q[t]), rtol=0, atol=1e-12)
    # the MPC plans with the train days' mean per-bus base load (its default forecaster)
    from types import SimpleNamespace

    paper = EVChargingGridEnv(network="1-MV-rural--0-sw", n_days=3, stations=rule)
    obs, _ = paper.reset(seed=0, options={"split": "test", "day": 0})
    policy = mpc(horizon_steps=4, voltage_model="lindistflow")
    policy.begin_day(paper)
    while not np.any(paper.schedule.session[paper.t] >= 0):  # to the first step with an EV
        obs, *_ = paper.step(policy.act(obs))
    action = policy.act(obs)  # one LP on the forecast per-bus base load
    assert action.shape == paper.action_space.shape and np.all(np.isfinite(action)) and policy.plan is not None
    train = paper.scenarios.days("train")
    mean_p = np.mean([base_load_kw(paper.network, d, "network")[0] for d in train], axis=0)
    mean_m = np.mean([d.base_load_multiplier for d in train], axis=0)
    day = SimpleNamespace(n_steps=4, base_load_multiplier=2.0 * mean_m[10:14])
    np.testing.assert_allclose(policy._bus_base_forecast(paper, day, 10)[0], 2.0 * mean_p[10:14], rtol=1e-12)
