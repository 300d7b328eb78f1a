"""EVChargingGridEnv on a hand-built scenario day (independent of the scenario data layer)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import evsafe  # noqa: F401  (registers evsafe/EVChargingGrid-v0)
from evsafe.data import EVSessions, Scenario
from evsafe.envs.ev_charging_grid import EVChargingGridConfig, EVChargingGridEnv
from evsafe.grid import PAPER_STATIONS, ChargerLayout, StationSpec
from evsafe.grid.network import RadialNetwork, case33bw
from evsafe.grid.voltage import LinDistFlow, PandapowerAC
from tests.helpers import DT, N, hand_scenario, random_actions, run_day


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return hand_scenario()


# --- API, spaces, checkers ------------------------------------------------------------------


def test_gymnasium_and_sb3_check_env(scenario):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for model in ("lindistflow", "ac"):
        env = EVChargingGridEnv(preset="paper", scenarios=scenario, voltage_model=model)
        gym_check(env, skip_render_check=True)
        sb3_check(EVChargingGridEnv(preset="paper", scenarios=scenario, voltage_model=model), warn=True)


def test_make_passes_config_fields(scenario):
    env = gym.make("evsafe/EVChargingGrid-v0", preset="paper", scenarios=scenario, voltage_model="ac", beta=0.25, sigma=2.0)
    cfg = env.unwrapped.config
    assert (cfg.voltage_model, cfg.beta, cfg.sigma) == ("ac", 0.25, 2.0)
    assert env.unwrapped.voltage_model.name == "ac"
    n_ch = sum(s.n_chargers for s in PAPER_STATIONS)
    assert env.action_space.shape == (n_ch + 4,)
    assert env.observation_space.shape == (3 * n_ch + 4 + 2 + 33 + 1,)
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    for key in ("cost", "vvn", "vva", "energy_cost", "degradation_cost", "unmet_kwh", "trade_kwh",
                "grid_import_kw", "grid_export_kw", "pv_kw", "voltages", "clipped_kw"):
        assert key in info
    assert info["voltages"].shape == (33,) and info["pv_kw"].shape == (4,)


def test_observation_layout_at_reset(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario)
    obs, info = env.reset(seed=0)
    s = env.obs_slices
    ch = obs[s["chargers"]].reshape(-1, 3)
    # charger 0 of station 0: EV 0 (10 kWh of 60, target 40, leaves at step 30)
    np.testing.assert_allclose(ch[0], [1.0, 30.0 / 60.0, 30.0 / 96.0], rtol=1e-6)
    assert not ch[1:].any()  # nobody else is connected at step 0
    np.testing.assert_allclose(obs[s["pv"]], 0.0)  # night
    np.testing.assert_allclose(obs[s["prices"]], [0.20, 0.05], rtol=1e-6)
    # voltages at reset: step-0 power flow with idle chargers, normalised (v - 1) / 0.05
    np.testing.assert_allclose(obs[s["voltages"]], (info["voltages"] - 1.0) / 0.05, rtol=1e-5, atol=1e-6)
    assert obs[s["voltages"]][0] == 0.0 and obs[s["time"]][0] == 0.0
    # after 36 steps: EV 0 gone, EV 1 (arrives 40) not yet, EV 4 on station 3 charger 2 connected
    for _ in range(36):
        obs, *_ = env.step(np.zeros(env.action_space.shape))
    ch = obs[s["chargers"]].reshape(-1, 3)
    assert ch[0, 0] == 0.0 and ch[15 + 2, 0] == 1.0
    assert ch[17, 2] == pytest.approx((45 - 36) / 96)
    assert obs[s["time"]][0] == pytest.approx(36 / 96)
    assert obs[s["pv"]][2] == pytest.approx(scenario.pv_kw[36, 2] / 13.0, rel=1e-6)  # per kWp


def test_reset_options_pick_days_and_splits():
    days = [hand_scenario(f"d{i}", base=0.3 + 0.1 * i) for i in range(3)]
    env = EVChargingGridEnv(preset="paper", scenarios=days)
    _, info = env.reset(seed=0, options={"day": 2, "split": "test"})
    assert (info["day"], info["split"], info["day_index"]) == ("d2", "test", 2)
    picks = {env.reset(seed=s)[1]["day"] for s in range(20)}
    assert picks == {"d0", "d1", "d2"}
    with pytest.raises(ValueError, match="day"):
        env.reset(options={"day": 3})
    with pytest.raises(ValueError, match="split"):
        env.reset(options={"split": "validation"})
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"dya": 1})


def test_bad_actions_raise(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape)
    a[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        env.step(a)
    a[3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        env.step(a)
    with pytest.raises(ValueError, match="entries"):
        env.step(np.zeros(5))


def test_config_errors_name_the_field(scenario):
    with pytest.raises(ValueError, match=r"stations\[1\]\.bus"):
        EVChargingGridEnv(preset="paper", scenarios=scenario, stations=(StationSpec(bus=8), StationSpec(bus=33),
                                                        StationSpec(bus=22), StationSpec(bus=30)))
    with pytest.raises(ValueError, match="charge_kw"):
        EVChargingGridConfig(stations=({"bus": 8, "charge_kw": -22.0},))
    with pytest.raises(ValueError, match="discharge_kw"):
        StationSpec(bus=8, discharge_kw=-1.0)
    with pytest.raises(ValueError, match="v_lower"):
        EVChargingGridConfig(v_lower=1.05, v_upper=0.95)
    with pytest.raises(ValueError, match="v_lower"):
        EVChargingGridConfig(v_lower=1.0, v_upper=1.0)
    with pytest.raises(ValueError, match="beta"):
        EVChargingGridConfig(beta=1.5)
    with pytest.raises(ValueError, match="sigma"):
        EVChargingGridConfig(sigma=-1.0)
    with pytest.raises(ValueError, match="voltage_model"):
        EVChargingGridConfig(voltage_model="dc")
    with pytest.raises(ValueError, match="v_upper"):
        EVChargingGridConfig(v_upper=float("nan"))
    with pytest.raises(ValueError, match="no field"):
        EVChargingGridEnv(preset="paper", scenarios=scenario, betta=0.5)
    with pytest.raises(ValueError, match="stations"):  # 3 stations for a 4-station scenario
        EVChargingGridEnv(preset="paper", scenarios=scenario, stations=PAPER_STATIONS[:3]).reset(seed=0)


def test_overlapping_sessions_rejected(scenario):
    s = scenario.sessions
    clash = EVSessions(
        station=[0, 0], charger=[0, 0], arrival_step=[0, 10], departure_step=[20, 30],
        e_arrival_kwh=[10.0, 10.0], e_target_kwh=[20.0, 20.0], capacity_kwh=[60.0, 60.0],
        e_min_kwh=[6.0, 6.0], e_max_kwh=[54.0, 54.0], eta_ch=[0.95, 0.95], eta_dis=[0.95, 0.95],
    )
    bad = Scenario("clash", DT, scenario.buy_aud_per_kwh, scenario.sell_aud_per_kwh,
                   scenario.trade_aud_per_kwh, scenario.pv_kw, scenario.base_load_multiplier, clash,
                   EVSessions.empty())
    assert len(s) == 7
    with pytest.raises(ValueError, match="overlap"):
        EVChargingGridEnv(preset="paper", scenarios=bad).reset(seed=0)


def test_charger_layout_of_uneven_stations():
    stations = (StationSpec(bus=8, n_chargers=3, charge_kw=11.0, discharge_kw=7.0),
                StationSpec(bus=12, n_chargers=1, charge_kw=22, discharge_kw=0.0),
                StationSpec(bus=30, n_chargers=2))
    lay = ChargerLayout.from_stations(stations)
    assert (lay.n_stations, lay.n_chargers) == (3, 6)
    np.testing.assert_array_equal(lay.station, [0, 0, 0, 1, 2, 2])
    np.testing.assert_array_equal(lay.offsets, [0, 3, 4])
    np.testing.assert_array_equal(lay.charge_kw, [11.0, 11.0, 11.0, 22.0, 22.0, 22.0])
    np.testing.assert_array_equal(lay.discharge_kw, [7.0, 7.0, 7.0, 0.0, 22.0, 22.0])
    np.testing.assert_array_equal(lay.bus, [8, 8, 8, 12, 30, 30])
    np.testing.assert_array_equal(lay.station_sum_matrix() @ np.arange(6.0), [3.0, 3.0, 9.0])
    assert lay.charge_kw.dtype == np.float64 and lay.station.dtype == np.int64
    with pytest.raises(ValueError, match="read-only"):
        lay.charge_kw[0] = 0.0


# --- physics and bookkeeping over a day -----------------------------------------------------


def test_energy_bookkeeping_over_a_day(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario, sigma=1.7)
    day = run_day(env, random_actions(env, seed=3))
    infos = day["info"]
    assert len(infos) == N
    s = scenario.sessions
    charger_of = env.charger_offsets[s.station] + s.charger
    p = np.array([i["charger_kw"] for i in infos])  # (N, n_ch)
    e_rep = np.array([i["ev_energy_kwh"] for i in infos])
    connected = np.zeros_like(p, dtype=bool)
    total_shortfall = 0.0
    for k in range(len(s)):
        g, a, d = charger_of[k], s.arrival_step[k], s.departure_step[k]
        connected[a:d, g] = True
        pk = p[a:d, g]
        charged = pk[pk > 0].sum() * DT
        discharged = -pk[pk < 0].sum() * DT
        # energy into the battery = charged * eta_ch - discharged / eta_dis (eq. 4)
        e_dep = s.e_arrival_kwh[k] + charged * s.eta_ch[k] - discharged / s.eta_dis[k]
        assert e_rep[d - 1, g] == pytest.approx(e_dep, abs=1e-9)
        # within [E_min, E_max] at every step (eq. 5)
        assert np.all(e_rep[a:d, g] >= s.e_min_kwh[k] - 1e-9)
        assert np.all(e_rep[a:d, g] <= s.e_max_kwh[k] + 1e-9)
        total_shortfall += max(s.e_target_kwh[k] - e_dep, 0.0)
        # the departure step's info flags it
        assert infos[d - 1]["departing"][g]
    # a charger without an EV draws nothing
    assert np.all(p[~connected] == 0.0)
    # departure penalty = sigma x shortfall (eq. 12), all assessed within the day
    unmet = sum(i["unmet_kwh"] for i in infos)
    assert unmet == pytest.approx(total_shortfall, abs=1e-9)
    assert sum(i["unmet_penalty"] for i in infos) == pytest.approx(1.7 * total_shortfall, abs=1e-9)
    assert sum(int(i["departing"].sum()) for i in infos) == len(s)


def test_station_balance_and_reward_every_step(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario, kappa_batt=9000.0, cycle_life=2500.0)
    day = run_day(env, random_actions(env, seed=4))
    s = scenario.sessions
    cap = np.zeros(env.n_chargers)
    prev_e = None
    n_kept = 0
    traded_any = False
    for t, (info, r) in enumerate(zip(day["info"], day["reward"], strict=True)):
        ev = env._station_of_charger @ info["charger_kw"]
        np.testing.assert_allclose(info["ev_kw"], ev, atol=1e-12)
        np.testing.assert_allclose(info["pv_kw"], scenario.pv_kw[t])
        # EV - PV = trade + import - export, import/export never both, trades sum to zero
        np.testing.assert_allclose(ev - info["pv_kw"],
                                   info["trade_kw"] + info["grid_import_kw"] - info["grid_export_kw"], atol=1e-9)
        assert not np.any((info["grid_import_kw"] > 1e-12) & (info["grid_export_kw"] > 1e-12))
        assert abs(info["trade_kw"].sum()) < 1e-9
        assert info["trade_kwh"] == pytest.approx(np.maximum(info["trade_kw"], 0).sum() * DT)
        traded_any |= info["trade_kwh"] > 0
        cost = (info["grid_import_kw"].sum() * scenario.buy_aud_per_kwh[t]
                - info["grid_export_kw"].sum() * scenario.sell_aud_per_kwh[t]) * DT
        assert info["energy_cost"] == pytest.approx(cost, abs=1e-12)
        assert info["station_cost_aud"].sum() == pytest.approx(cost, abs=1e-12)
        # degradation (eq. 6) from the applied powers, independently
        for k in range(len(s)):
            if s.arrival_step[k] <= t < s.departure_step[k]:
                cap[env.charger_offsets[s.station[k]] + s.charger[k]] = s.capacity_kwh[k]
        e_now = info["ev_energy_kwh"]
        p = info["charger_kw"]
        eta_ch = np.full(env.n_chargers, 0.95)
        eta_dis = np.full(env.n_chargers, 0.95)
        eta_ch[5 + 1], eta_dis[5 + 1] = 0.9, 0.85  # EV 2 sits on station 1 charger 1
        de = np.where(p >= 0, p * eta_ch, p / eta_dis) * DT
        deg = 9000.0 * 0.5 * np.sum(np.abs(de)[p != 0] / cap[p != 0]) / 2500.0
        assert info["degradation_cost"] == pytest.approx(deg, rel=1e-12, abs=1e-15)
        assert r == pytest.approx(-(info["energy_cost"] + info["degradation_cost"] + info["unmet_penalty"]))
        # eq. (4) step by step: the reported energy of an EV that stays connected moves by de
        if prev_e is not None:
            kept = (env.schedule.session[t] >= 0) & (env.schedule.session[t] == env.schedule.session[t - 1])
            np.testing.assert_allclose((e_now - prev_e)[kept], de[kept], atol=1e-9)
            n_kept += int(kept.sum())
        prev_e = e_now
    assert n_kept > 0 and traded_any


def test_projection_reports_clipped_power(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario)
    env.reset(seed=0)
    a = np.ones(env.action_space.shape)
    _, _, _, _, info = env.step(a)
    # one EV connected (charger 0, 10 kWh of 54 max: full 22 kW feasible); 19 empty chargers clipped
    assert info["charger_kw"][0] == pytest.approx(22.0)
    assert info["clipped_kw"] == pytest.approx(19 * 22.0)
    # an action beyond the box is projected too, and reported
    a = np.zeros(env.action_space.shape)
    a[0] = 1.5
    a[-1] = 2.0
    _, _, _, _, info = env.step(a)
    assert info["charger_kw"][0] == pytest.approx(22.0)
    assert info["clipped_kw"] == pytest.approx(11.0)
    assert info["trade_action_clipped"] == pytest.approx(0.5)
    # discharging to E_min: 10 kWh -> the first step can take only (10 - 6) x 0.95 / 0.25 kW
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape)
    a[0] = -1.0
    _, _, _, _, info = env.step(a)
    assert info["charger_kw"][0] == pytest.approx(-(10.0 - 6.0) * 0.95 / DT)
    assert info["ev_energy_kwh"][0] == pytest.approx(6.0)
    assert info["clipped_kw"] == pytest.approx(22.0 - 15.2)
    _, _, _, _, info = env.step(a)  # at E_min: nothing left to discharge
    assert info["charger_kw"][0] == 0.0 and info["clipped_kw"] == pytest.approx(22.0)


def test_trading_fraction_actions(scenario):
    env = EVChargingGridEnv(preset="paper", scenarios=scenario)
    n_ch = env.n_chargers
    # midday: PV surplus at stations 0-2 (idle), station 3 charges EV 5 at 22 kW
    actions = np.zeros((N, n_ch + 4))
    actions[:, 15 + 2] = 1.0
    for value, expect_trade in ((-1.0, False), (1.0, True)):
        actions[:, n_ch:] = value
        env.reset(seed=0)
        for t in range(52):  # to 13:00: EV 5 (arrived 12:30) charging at station 3
            _, _, _, _, info = env.step(actions[t])
        assert info["station_net_kw"][3] > 0 and np.all(info["station_net_kw"][:3] < 0)
        if expect_trade:
            bought = info["trade_kw"][3]
            assert bought == pytest.approx(min(info["station_net_kw"][3], -info["station_net_kw"][:3].sum()))
        else:
            assert info["trade_kwh"] == 0.0


# --- voltages -------------------------------------------------------------------------------


def _bus_consumption(env, scenario, info, t):
    net = env.network
    p = net.base_p_kw * scenario.base_load_multiplier[t]
    q = net.base_q_kvar * scenario.base_load_multiplier[t]
    for k, st in enumerate(env.stations):
        p[st.bus] += info["ev_kw"][k] - info["pv_kw"][k]
    return p, q


def test_info_voltages_match_independent_power_flows(scenario):
    network = RadialNetwork.from_pandapower(case33bw())
    reference = PandapowerAC(network)
    lin = LinDistFlow(network)
    for model in ("lindistflow", "ac"):
        env = EVChargingGridEnv(preset="paper", scenarios=scenario, voltage_model=model)
        day = run_day(env, random_actions(env, seed=5))
        for t in (0, 37, 72, 95):
            p, q = _bus_consumption(env, scenario, day["info"][t], t)
            v = day["info"][t]["voltages"]
            if model == "ac":
                np.testing.assert_allclose(v, reference.voltages(p, q), atol=1e-6)
            else:
                np.testing.assert_allclose(v, lin.voltages(p, q), atol=1e-12)
            # the next observation carries these voltages, normalised
            obs_v = day["obs"][t + 1][env.obs_slices["voltages"]]
            np.testing.assert_allclose(obs_v, (v - 1.0) / 0.05, atol=1e-5)
            vvn = int(np.sum(v < 0.95) + np.sum(v > 1.05))
            assert day["info"][t]["vvn"] == vvn
            assert day["info"][t]["cost"] == pytest.approx(0.5 * vvn + 0.5 * day["info"][t]["vva"])


def test_heavy_base_load_violates_and_beta_weights_cost():
    sc = hand_scenario(base=1.0)
    for beta in (0.0, 0.5, 1.0):
        env = EVChargingGridEnv(preset="paper", scenarios=sc, beta=beta)
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
        v = info["voltages"]
        assert info["vvn"] == int(np.sum(v < 0.95)) > 10
        assert info["vva"] == pytest.approx(np.sum(np.maximum(0.95 - v, 0)))
        assert info["cost"] == pytest.approx(beta * info["vvn"] + (1 - beta) * info["vva"])


# --- determinism and vectorised envs --------------------------------------------------------


def test_same_seed_same_trajectory():
    days = [hand_scenario(f"d{i}", base=0.3 + 0.1 * i) for i in range(3)]
    runs = []
    for _ in range(2):
        env = EVChargingGridEnv(preset="paper", scenarios=days, voltage_model="ac")
        runs.append(run_day(env, random_actions(env, seed=7), seed=123))
    a, b = runs
    for oa, ob in zip(a["obs"], b["obs"], strict=True):
        np.testing.assert_array_equal(oa, ob)
    assert a["reward"] == b["reward"]
    assert [i["cost"] for i in a["info"]] == [i["cost"] for i in b["info"]]
    # and a reused env replays the same day identically after reset(seed)
    env = EVChargingGridEnv(preset="paper", scenarios=days, voltage_model="ac")
    run_day(env, random_actions(env, seed=99), seed=5)
    c = run_day(env, random_actions(env, seed=7), seed=123)
    assert c["reward"] == a["reward"]


def _make(scenario, model):
    def thunk():
        return EVChargingGridEnv(preset="paper", scenarios=scenario, voltage_model=model)

    return thunk


def test_dummy_and_subproc_vec_env(scenario):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    actions = random_actions(EVChargingGridEnv(preset="paper", scenarios=scenario), seed=11, n=20)
    results = []
    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = cls([_make(scenario, "lindistflow"), _make(scenario, "ac")])
        venv.seed(0)
        obs = venv.reset()
        rewards, costs = [], []
        for a in actions:
            obs, r, done, infos = venv.step(np.stack([a, a]))
            rewards.append(r.copy())
            costs.append([i["cost"] for i in infos])
        venv.close()
        results.append((np.array(rewards), np.array(costs), obs))
    # DummyVecEnv keeps rewards in a float32 buffer, SubprocVecEnv returns float64
    np.testing.assert_allclose(results[0][0], results[1][0], rtol=1e-6)
    np.testing.assert_array_equal(results[0][1], results[1][1])
    np.testing.assert_array_equal(results[0][2], results[1][2])
    # the two voltage models agree on money (voltages do not enter the reward)
    np.testing.assert_allclose(results[0][0][:, 0], results[0][0][:, 1])
