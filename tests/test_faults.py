"""Faults for ``evsafe stress`` (evsafe.envs.faults, the reconfigured network): each changes exactly
what it says, checked against hand computations and against pandapower's own power flow."""

from __future__ import annotations

import numpy as np
import pandapower as pp
import pandapower.networks as pn
import pytest

from evsafe.data import ScenarioSet
from evsafe.envs import EVChargingGridEnv, ResidualAction
from evsafe.envs.faults import (
    VoltageMeasurementFault,
    derate_station,
    more_arrivals,
    price_spike,
    scale_base_load,
)
from evsafe.envs.residual import BaseActionCache
from evsafe.grid.network import load_network, reconfigured_network
from evsafe.grid.voltage import LightSimAC
from tests.helpers import random_actions


@pytest.fixture(scope="module")
def scenarios() -> ScenarioSet:
    return ScenarioSet.default(seed=0, n_days=6)  # the default preset (stressed_spot): 160 chargers


def _env(scenarios, **kwargs) -> EVChargingGridEnv:
    return EVChargingGridEnv(scenarios=scenarios, voltage_model="ac", **kwargs)


def test_delayed_noisy_voltage_measurement_changes_only_the_voltage_entries(scenarios):
    plain, faulty = _env(scenarios), VoltageMeasurementFault(_env(scenarios), noise_pu=0.005, delay_steps=1, seed=3)
    sl = plain.obs_slices["voltages"]
    clean, seen = [plain.reset(options={"split": "test", "day": 0})[0]], [faulty.reset(options={"split": "test", "day": 0})[0]]
    for action in random_actions(plain, seed=0, n=60):
        clean.append(plain.step(action)[0])
        seen.append(faulty.step(action)[0])
    clean, seen = np.array(clean), np.array(seen)
    other = np.ones(clean.shape[1], bool)
    other[sl] = False
    assert np.array_equal(clean[:, other], seen[:, other])  # the grid and everything else unchanged
    # the voltages seen at step k are the clean ones of step k - 1 plus N(0, 0.005 p.u.): obs units x 20
    noise = (seen[1:, sl] - clean[:-1, sl]) / 20.0
    assert noise.std() == pytest.approx(0.005, rel=0.05)
    assert abs(noise.mean()) < 5e-4
    assert np.abs((seen[0, sl] - clean[0, sl]) / 20.0).max() < 0.03  # the first step: its own voltages, noisy
    again = VoltageMeasurementFault(_env(scenarios), noise_pu=0.005, delay_steps=1, seed=3)
    assert np.array_equal(again.reset(options={"split": "test", "day": 0})[0], seen[0])  # same seed, same noise


def test_a_delay_without_noise_repeats_the_previous_steps_voltages(scenarios):
    plain, faulty = _env(scenarios), VoltageMeasurementFault(_env(scenarios), delay_steps=2)
    sl = plain.obs_slices["voltages"]
    c0, s0 = plain.reset(options={"split": "train", "day": 1})[0], faulty.reset(options={"split": "train", "day": 1})[0]
    clean, seen = [c0], [s0]
    for action in random_actions(plain, seed=1, n=10):
        clean.append(plain.step(action)[0])
        seen.append(faulty.step(action)[0])
    assert np.array_equal(seen[0][sl], clean[0][sl]) and np.array_equal(seen[1][sl], clean[0][sl])
    for k in range(2, 11):
        assert np.array_equal(seen[k][sl], clean[k - 2][sl])
    with pytest.raises(ValueError, match="noise_pu"):
        VoltageMeasurementFault(plain, noise_pu=-0.1)
    with pytest.raises(ValueError, match="delay_steps"):
        VoltageMeasurementFault(plain, delay_steps=0.5)


def test_base_load_scaled_on_the_test_days_only(scenarios):
    surged = scale_base_load(scenarios, 1.2)
    assert surged.train == scenarios.train
    plain, hot = _env(scenarios), _env(surged)
    for env in (plain, hot):
        env.reset(options={"split": "test", "day": 0})
    zero = np.zeros(len(scenarios.stations))
    for t in (0, 40, 75):
        p0, q0 = plain.bus_injections(zero, t)
        p1, q1 = hot.bus_injections(zero, t)
        assert np.allclose(p1, 1.2 * p0, rtol=1e-12) and np.allclose(q1, 1.2 * q0, rtol=1e-12)
    with pytest.raises(ValueError, match="factor"):
        scale_base_load(scenarios, 0.0)


def test_price_spike_scales_buy_and_sell_in_the_window_and_keeps_the_forecast(scenarios):
    spiked = price_spike(scenarios, 10.0, 17.0, 19.0)
    for before, after in zip(scenarios.test, spiked.test, strict=True):
        window = np.zeros(96, bool)
        window[68:76] = True  # steps starting 17:00 ... 18:45 (0.25 h steps)
        assert np.allclose(after.buy_aud_per_kwh[window], 10 * before.buy_aud_per_kwh[window])
        assert np.allclose(after.sell_aud_per_kwh[window], 10 * before.sell_aud_per_kwh[window])
        assert np.array_equal(after.buy_aud_per_kwh[~window], before.buy_aud_per_kwh[~window])
        assert np.allclose(after.trade_aud_per_kwh, 0.5 * (after.buy_aud_per_kwh + after.sell_aud_per_kwh))
        assert np.array_equal(after.buy_ahead_aud_per_kwh, before.buy_ahead_aud_per_kwh)  # unannounced
    with pytest.raises(ValueError, match="start_h"):
        price_spike(scenarios, 10.0, 19.0, 17.0)


def test_derated_station_charges_at_half_power(scenarios):
    derated = derate_station(scenarios, 1, 0.5)
    env = _env(derated)
    env.reset(options={"split": "test", "day": 0})
    at_one = env.layout.station == 1
    assert np.all(env.layout.charge_kw[at_one] == 11.0) and np.all(env.layout.charge_kw[~at_one] == 22.0)
    full = np.ones(env.action_space.shape)  # every charger at its largest power
    for _ in range(96):
        _, _, done, _, info = env.step(full)
        assert info["ev_kw"][1] <= 11.0 * at_one.sum() + 1e-9
        if done:
            break
    with pytest.raises(ValueError, match="station"):
        derate_station(scenarios, 9, 0.5)


def test_more_arrivals_adds_half_the_arrivals_without_overlapping_evs(scenarios):
    busier = more_arrivals(scenarios, 0.5, seed=0)
    assert busier.train == scenarios.train
    for before, after in zip(scenarios.test, busier.test, strict=True):
        n0 = before.sessions.station.size + before.turned_away.station.size
        n1 = after.sessions.station.size + after.turned_away.station.size
        assert n1 - n0 == round(0.5 * n0)
        assert after.sessions.station.size >= before.sessions.station.size
        s = after.sessions
        for key in {(int(a), int(b)) for a, b in zip(s.station, s.charger, strict=True)}:
            on = np.flatnonzero((s.station == key[0]) & (s.charger == key[1]))
            stays = sorted(zip(s.arrival_step[on], s.departure_step[on], strict=True))
            assert all(d <= a for (_, d), (a, _) in zip(stays, stays[1:], strict=False)), key
        old = {(int(a), int(b), int(c)) for a, b, c in zip(before.sessions.station, before.sessions.charger,
                                                           before.sessions.arrival_step, strict=True)}
        new = {(int(a), int(b), int(c)) for a, b, c in zip(s.station, s.charger, s.arrival_step, strict=True)}
        assert old <= new  # the day's EVs keep their chargers
    _env(busier).reset(options={"split": "test", "day": 0})  # a valid day for the env


def test_reconfigured_network_matches_pandapower_on_the_switched_net():
    nw = reconfigured_network("case33bw", close=(17, 32), open_=(31, 32))
    assert nw.parent[32] == 17 and nw.parent[31] == 30
    net = pn.case33bw()
    net.line.loc[(net.line.from_bus == 17) & (net.line.to_bus == 32), "in_service"] = True
    net.line.loc[(net.line.from_bus == 31) & (net.line.to_bus == 32), "in_service"] = False
    pp.runpp(net)
    v = LightSimAC(nw).voltages(nw.base_p_kw, nw.base_q_kvar)
    assert np.abs(v - net.res_bus.vm_pu.to_numpy()).max() < 1e-8
    assert np.abs(v - LightSimAC(load_network("case33bw")).voltages(nw.base_p_kw, nw.base_q_kvar)).max() > 1e-3
    with pytest.raises(ValueError, match="closes a loop"):
        reconfigured_network("case33bw", close=(17, 32), open_=(2, 3))
    with pytest.raises(ValueError, match="no out-of-service"):
        reconfigured_network("case33bw", close=(1, 2), open_=(31, 32))


def test_the_shadow_base_cache_tells_a_faulted_grid_from_the_original(scenarios):
    class Idle:  # a base that plays the same actions on any grid
        def begin_day(self, env):
            self.n = env.action_space.shape[0]

        def act(self, obs):
            return np.zeros(self.n)

    cache = BaseActionCache()
    cfg = {"action_mode": "power", "action_granularity": "charger", "trading": "agent"}
    variants = [(scenarios, None), (derate_station(scenarios, 1, 0.5), None),
                (scenarios, reconfigured_network("case33bw", close=(17, 32), open_=(31, 32)))]
    for sc, network in variants:
        ResidualAction(_env(sc, network=network, **cfg), Idle(), cache=cache, base_tag="idle").reset(
            options={"split": "test", "day": 0})
    assert len(cache) == 3  # one entry per grid: none reused across a fault
