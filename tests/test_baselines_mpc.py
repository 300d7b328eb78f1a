"""The MPC baseline: its information set, its agreement with the oracle under perfect information,
feasibility, forecasters and argument checks.

Days are hand-built with 24 one-hour steps (each MPC step solves a small LP), in a scenario set
whose train days differ from the test day, so the train-mean forecaster cannot read the test day.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from evsafe.baselines import PerfectForecaster, TrainMeanForecaster, mpc, oracle
from evsafe.baselines.mpc import PersistenceForecaster
from evsafe.data import EVSessions, Scenario
from evsafe.data.scenario_set import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import evaluate
from evsafe.grid import StationSpec

N, DT = 24, 1.0
STATIONS = (StationSpec(bus=17, n_chargers=2, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0),
            StationSpec(bus=32, n_chargers=2, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0))
HOURS = np.arange(N)
# a TOU-like tariff: off-peak 0.20, shoulder 0.24 (9-17, 20-22), peak 0.34 (7-9, 17-20), AUD/kWh
BUY = np.where((HOURS >= 7) & (HOURS < 9) | (HOURS >= 17) & (HOURS < 20), 0.34,
               np.where((HOURS >= 9) & (HOURS < 17) | (HOURS >= 20) & (HOURS < 22), 0.24, 0.20))
SUN = np.clip(np.sin((HOURS + 0.5 - 6.0) / 12.0 * np.pi), 0.0, None)  # 6:00-18:00


def sessions(rows) -> EVSessions:
    """EVs from rows ``(station, charger, arrival, departure, e_arrival_kwh, e_target_kwh)`` (60 kWh batteries)."""
    if not rows:
        return EVSessions.empty()
    st, ch, a, d, e0, e1 = (list(c) for c in zip(*rows, strict=True))
    n = len(rows)
    return EVSessions(station=st, charger=ch, arrival_step=a, departure_step=d, e_arrival_kwh=e0, e_target_kwh=e1,
                      capacity_kwh=[60.0] * n, e_min_kwh=[6.0] * n, e_max_kwh=[54.0] * n,
                      eta_ch=[0.95] * n, eta_dis=[0.95] * n)


def day(name: str, rows, sell_level: float = 0.06, pv_scale: float = 1.0, load: float = 0.45,
        sell=None, pv=None, mult=None) -> Scenario:
    sell = np.full(N, sell_level) + 0.04 * np.cos(HOURS / N * 2 * np.pi) if sell is None else sell
    pv = np.outer(SUN * pv_scale, [13.0, 10.0]) if pv is None else pv
    mult = load * (0.6 + 0.4 * np.sin(np.clip(HOURS - 6, 0, None) / 18.0 * np.pi)) if mult is None else mult
    return Scenario(name, DT, BUY, sell, 0.5 * (BUY + sell), pv, mult, sessions(rows), EVSessions.empty())


TRAIN = (day("train-a", [], sell_level=0.03, pv_scale=0.6, load=0.40),
         day("train-b", [], sell_level=0.08, pv_scale=1.0, load=0.50),
         day("train-c", [], sell_level=0.05, pv_scale=0.8, load=0.45))
# EVs that arrive at different times, every target reachable at full power during the stay
TEST_ROWS = [(0, 0, 1, 9, 20.0, 40.0), (0, 1, 6, 20, 15.0, 45.0), (1, 0, 3, 15, 10.0, 35.0),
             (1, 1, 12, 24, 25.0, 50.0), (0, 0, 14, 22, 20.0, 50.0)]


def env_with(test_day: Scenario, train=TRAIN, **kw) -> EVChargingGridEnv:
    scenarios = ScenarioSet(train=train, test=(test_day,), stations=STATIONS, dt_h=DT, source="hand-built")
    return EVChargingGridEnv(scenarios=scenarios, **kw)


def actions_up_to(policy, env: EVChargingGridEnv, last_step: int) -> np.ndarray:
    """The policy's actions of steps ``0 .. last_step`` on the env's test day 0."""
    obs, _ = env.reset(options={"split": "test", "day": 0})
    policy.begin_day(env)
    out = []
    for _ in range(last_step + 1):
        action = np.asarray(policy.act(obs), dtype=float)
        out.append(action)
        obs, *_ = env.step(action)
    return np.stack(out)


def changed_after(scenario: Scenario, last_step: int) -> Scenario:
    """The same day with everything that happens after ``last_step`` changed: sell price, PV and base
    load of the later steps, and the EVs that arrive later (one removed, one moved and given more
    demand, one added). The TOU buy tariff is published in advance, so it is known and unchanged."""
    later = HOURS > last_step
    sell = np.where(later, -0.05 + 0.3 * np.sin(HOURS), scenario.sell_aud_per_kwh)
    pv = np.where(later[:, None], scenario.pv_kw * 0.2, scenario.pv_kw)
    mult = np.where(later, scenario.base_load_multiplier * 1.3, scenario.base_load_multiplier)
    rows = [r for r in TEST_ROWS if r[2] <= last_step]
    rows += [(0, 0, last_step + 3, 23, 10.0, 52.0), (1, 1, last_step + 1, 24, 12.0, 50.0)]
    return Scenario(scenario.name, DT, BUY, sell, 0.5 * (BUY + sell), pv, mult, sessions(rows), EVSessions.empty())


@pytest.mark.parametrize("forecaster", [None, PersistenceForecaster(half_life_h=2.0)], ids=["train_mean", "persistence"])
def test_mpc_uses_no_information_from_the_future(forecaster):
    last = 10
    original = day("test", TEST_ROWS)
    changed = changed_after(original, last)
    assert not np.array_equal(changed.sessions.arrival_step, original.sessions.arrival_step)
    a = actions_up_to(mpc(forecaster=forecaster), env_with(original), last)
    b = actions_up_to(mpc(forecaster=forecaster), env_with(changed), last)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[:, :4]).max() > 0.1  # it does act (not idle all along)


def test_the_future_check_detects_foresight():
    # the same check with the perfect forecaster (which reads the future) must see a difference
    last = 10
    original = day("test", TEST_ROWS)
    a = actions_up_to(mpc(forecaster=PerfectForecaster()), env_with(original), last)
    b = actions_up_to(mpc(forecaster=PerfectForecaster()), env_with(changed_after(original, last)), last)
    assert not np.array_equal(a, b)


# every EV connected from step 0 (staggered departures), one station of 5 chargers at bus 17 under
# base load x 0.55, so that the LinDistFlow voltage limit binds in the cheap hours (as in
# tests/test_baselines_oracle_ac.py)
ALL_AT_ZERO = [(0, k, 0, d, 10.0, t) for k, (d, t) in enumerate([(8, 40.0), (12, 50.0), (16, 45.0), (20, 54.0), (24, 50.0)])]
BUS17 = (StationSpec(bus=17, n_chargers=5, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0),)


def all_connected_day(load: float) -> Scenario:
    buy = BUY.copy()
    buy[2:4] = 0.10  # two cheap hours: the ~200 kWh of demand would need ~100 kW at bus 17 in them
    sell = 0.05 + 0.03 * np.cos(HOURS)
    return Scenario("all-at-zero", DT, buy, sell, 0.5 * (buy + sell), np.zeros((N, 1)), np.full(N, load),
                    sessions(ALL_AT_ZERO), EVSessions.empty())  # no PV: nothing cheaper than the two hours


@pytest.mark.parametrize("voltage_model, rel", [("lindistflow", 1e-6), ("ac", 5e-3)])
def test_mpc_with_perfect_information_costs_what_the_oracle_costs(voltage_model, rel):
    # With every EV known from step 0 and a perfect forecast, the MPC's first plan is the oracle's
    # and every later plan is the optimal continuation of it (principle of optimality), so the day
    # costs the same. LinDistFlow (the limits bind): up to solver tolerance, within 1e-6 relative.
    # AC: both plan on AC-corrected limits, but not the same ones: the oracle iterates over the
    # whole day (and backs off where an iterate surprised it), the MPC makes one solve per step
    # with the offsets of its previous plan; both end within a few 1e-5 p.u. of the limit, which
    # is worth about 0.1 % of this day's cost (measured 35.694 vs 35.657 AUD): within 5e-3 relative.
    load = 0.55
    scenario = all_connected_day(load)
    env = EVChargingGridEnv(scenarios=[scenario], stations=BUS17, voltage_model=voltage_model)
    orc = oracle(voltage_model=voltage_model)
    res_oracle = evaluate(orc, env=env)
    pol = mpc(forecaster=PerfectForecaster(), voltage_model=voltage_model)
    res_mpc = evaluate(pol, env=env)
    sched = orc.schedules[0]
    assert sched.voltage_slack_pu == 0.0
    v_min = sched.v_pu.min() if voltage_model == "lindistflow" else sched.v_ac_pu.min()
    assert 0.95 < v_min < 0.95 + 1e-4  # the limit binds (LinDistFlow: to 1e-7; AC: measured 2.9e-5)
    assert res_mpc.totals["cost_aud"] == pytest.approx(res_oracle.totals["cost_aud"], rel=rel)
    assert res_mpc.totals["unfinished_kwh"] == pytest.approx(0.0, abs=1e-6)
    assert res_mpc.totals["vvn"] == res_oracle.totals["vvn"] == 0
    assert len(pol.solve_times_s) == N and min(pol.solve_times_s) > 0.0


@pytest.mark.parametrize("horizon_steps", [None, 4])
def test_mpc_leaves_no_unmet_demand_on_a_feasible_day(horizon_steps):
    env = env_with(day("test", TEST_ROWS), voltage_model="ac")
    pol = mpc(horizon_steps=horizon_steps)
    res = evaluate(pol, env=env)
    assert res.totals["unfinished_kwh"] == pytest.approx(0.0, abs=1e-6)
    assert res.totals["clipped_kwh"] == pytest.approx(0.0, abs=1e-6)
    # one solve per step with an EV connected (steps 1..23), each timed
    assert len(pol.solve_times_s) == len(pol.iterations) == 23
    assert 0.0 < pol.mean_solve_time_s <= pol.max_solve_time_s
    if horizon_steps is not None:
        assert pol.plan.p_kw.shape[0] <= horizon_steps


def test_mpc_on_a_default_day_meets_demand():
    from evsafe.data import ScenarioSet as Set

    scenarios = Set.default(seed=0, n_days=10, preset="paper")  # 20 chargers: ~60 LP steps in ~4 s
    pol = mpc()
    res = evaluate(pol, scenarios, voltage_model="ac", days=[0])
    assert res.totals["unfinished_kwh"] == pytest.approx(0.0, abs=1e-6)
    assert res.totals["cost_aud"] > 0 and len(pol.solve_times_s) > 0


def test_train_mean_forecaster_is_the_step_mean_of_the_train_days():
    env = env_with(day("test", TEST_ROWS))
    env.reset(options={"split": "test", "day": 0})
    fc = TrainMeanForecaster()
    got = fc(env, 5, 7)
    np.testing.assert_allclose(got.sell_aud_per_kwh, sum(d.sell_aud_per_kwh[5:12] for d in TRAIN) / 3, rtol=1e-12)
    np.testing.assert_allclose(got.pv_kw, sum(d.pv_kw[5:12] for d in TRAIN) / 3, rtol=1e-12)
    np.testing.assert_allclose(got.base_load_multiplier, sum(d.base_load_multiplier[5:12] for d in TRAIN) / 3,
                               rtol=1e-12)
    assert fc.profile(env) is fc.profile(env)  # computed once per scenario set


def test_persistence_forecaster_fades_the_measured_deviation():
    # train days: constant multiplier 0.4 and sell 0.05; the test day has 0.6 and 0.25: at step t the
    # sell deviation (0.20, measured now) and the multiplier deviation (0.20, measured at t - 1)
    # halve every half-life (2 one-hour steps)
    flat = dict(sell=np.full(N, 0.05), pv=np.zeros((N, 2)), mult=np.full(N, 0.4))
    train = tuple(day(f"flat-{k}", [], **flat) for k in range(2))
    test = day("test", TEST_ROWS, sell=np.full(N, 0.25), pv=np.zeros((N, 2)), mult=np.full(N, 0.6))
    env = env_with(test, train=train)
    env.reset(options={"split": "test", "day": 0})
    got = PersistenceForecaster(half_life_h=2.0)(env, 6, 4)
    np.testing.assert_allclose(got.sell_aud_per_kwh, 0.05 + 0.20 * 0.5 ** (np.arange(4) / 2.0), rtol=1e-12)
    np.testing.assert_allclose(got.base_load_multiplier, 0.4 + 0.20 * 0.5 ** ((np.arange(4) + 1) / 2.0), rtol=1e-12)
    at_start = PersistenceForecaster(half_life_h=2.0)(env, 0, 3)
    np.testing.assert_allclose(at_start.base_load_multiplier, 0.4)  # nothing measured yet


def test_bad_arguments_and_forecasts_are_named():
    with pytest.raises(ValueError, match="horizon_steps must be None .* got 0"):
        mpc(horizon_steps=0)
    with pytest.raises(ValueError, match="voltage_model must be one of .* got 'exact'"):
        mpc(voltage_model="exact")
    with pytest.raises(ValueError, match="ac_iterations_per_step must be an int >= 1, got 0"):
        mpc(ac_iterations_per_step=0)
    with pytest.raises(ValueError, match="half_life_h must be a number > 0 hours, got 0"):
        PersistenceForecaster(half_life_h=0)

    def short(env, start, n):
        fc = PerfectForecaster()(env, start, n)
        return fc._replace(pv_kw=fc.pv_kw[:-1])

    env = env_with(day("test", TEST_ROWS))
    with pytest.raises(ValueError, match=r"forecaster function returned pv_kw of shape \(22, 2\) .* expected finite values of shape \(23, 2\)"):
        evaluate(mpc(forecaster=short), env=env)
    deadline_env = env_with(day("test", TEST_ROWS), action_mode="deadline")
    with pytest.raises(ValueError, match="mpc: needs an env with action_mode='power'"):
        evaluate(mpc(), env=deadline_env)



# ----------------------------------------------------------------- a spot pass-through buy tariff
SPOT_ADDER = 0.12  # AUD/kWh, SpotPassThroughTariff's default


def spot(scenario: Scenario, forecast: np.ndarray) -> Scenario:
    """``scenario`` under a spot pass-through tariff: buy = sell + adder, with ``forecast`` as the
    buy price known in advance."""
    buy = scenario.sell_aud_per_kwh + SPOT_ADDER
    return Scenario(scenario.name, DT, buy, scenario.sell_aud_per_kwh, 0.5 * (buy + scenario.sell_aud_per_kwh),
                    scenario.pv_kw, scenario.base_load_multiplier, scenario.sessions, scenario.turned_away,
                    buy_forecast_aud_per_kwh=forecast)


SPOT_FORECAST = np.mean([d.sell_aud_per_kwh for d in TRAIN], axis=0) + SPOT_ADDER
SPOT_TRAIN = tuple(spot(d, SPOT_FORECAST) for d in TRAIN)


def test_mpc_under_a_spot_tariff_uses_no_future_buy_price():
    # under a spot tariff the buy price is not published: changing it after step t (with the sell
    # price, PV, load and later EVs) must leave the actions up to t unchanged
    last = 10
    original = spot(day("test", TEST_ROWS, sell=-0.04 + 0.2 * np.sin(HOURS / 3.0)), SPOT_FORECAST)
    changed = spot(changed_after(original, last), SPOT_FORECAST)
    buy = np.where(HOURS > last, 0.6, changed.buy_aud_per_kwh)  # every later step expensive
    changed = Scenario(changed.name, DT, buy, changed.sell_aud_per_kwh, 0.5 * (buy + changed.sell_aud_per_kwh),
                       changed.pv_kw, changed.base_load_multiplier, changed.sessions, changed.turned_away,
                       buy_forecast_aud_per_kwh=SPOT_FORECAST)
    a = actions_up_to(mpc(), env_with(original, train=SPOT_TRAIN), last)
    b = actions_up_to(mpc(), env_with(changed, train=SPOT_TRAIN), last)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[:, :4]).max() > 0.1
    # and the check sees foresight: an MPC that plans with the day's own buy price (its forecast
    # set to the true price) acts differently
    a_fore = actions_up_to(mpc(), env_with(spot(original, original.buy_aud_per_kwh), train=SPOT_TRAIN), last)
    b_fore = actions_up_to(mpc(), env_with(dataclasses.replace(changed, buy_forecast_aud_per_kwh=changed.buy_aud_per_kwh),
                                           train=SPOT_TRAIN), last)
    assert not np.array_equal(a_fore, b_fore)
