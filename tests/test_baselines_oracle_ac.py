"""The AC-corrected oracle: offsets in the LP, the AC iteration, its stopping rule and its reports.

References are independent of the code under test: a hand-built day whose LinDistFlow-safe
optimum violates under AC (checked with pandapower's runpp, not the lightsim2grid model the
oracle iterates with), LinDistFlow voltages recomputed from the env's injections, analytic
voltage arrays for the violation counts, and the env's own AC evaluation of the idle policy.
"""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.baselines import oracle
from evsafe.baselines.oracle_lp import (
    excess_violations,
    oracle_problem_from_env,
    problem_injections,
    solve_oracle_day,
    station_net_kw,
    unplanned_violations,
)
from evsafe.data import EVSessions, Scenario
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import evaluate
from evsafe.grid import StationSpec
from evsafe.grid.voltage import LinDistFlow, PandapowerAC

N, DT = 24, 1.0
V_LO, V_UP = 0.95, 1.05


def stressed_day(multiplier: float = 0.55) -> Scenario:
    """24 one-hour steps, one 5-charger station at bus 17 (the end of case33bw's main feeder).

    Base load x 0.55 leaves bus 17 at about 0.9557 p.u. under LinDistFlow and 0.954 under AC with
    every charger idle (inside the band), but 110 kW at bus 17 would pull LinDistFlow to about
    0.948: the LinDistFlow limit binds. Five EVs plugged in all day each need 40 kWh, and
    electricity is cheap (0.10 AUD/kWh) only in steps 2-3, so the LinDistFlow oracle charges up to
    the LinDistFlow limit there, where AC (which has losses) is a few thousandths lower.
    """
    buy = np.full(N, 0.40)
    buy[2:4] = 0.10
    sell = np.full(N, 0.05)
    n_ev = 5
    sessions = EVSessions(
        station=[0] * n_ev, charger=list(range(n_ev)), arrival_step=[0] * n_ev, departure_step=[N] * n_ev,
        e_arrival_kwh=[10.0] * n_ev, e_target_kwh=[50.0] * n_ev, capacity_kwh=[60.0] * n_ev,
        e_min_kwh=[0.0] * n_ev, e_max_kwh=[60.0] * n_ev, eta_ch=[0.9] * n_ev, eta_dis=[0.9] * n_ev,
    )
    return Scenario("stressed", DT, buy, sell, 0.5 * (buy + sell), np.zeros((N, 1)), np.full(N, multiplier),
                    sessions, EVSessions.empty())


STATION = (StationSpec(bus=17, n_chargers=5, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0),)


def env_for(scenario: Scenario, voltage_model: str = "ac") -> EVChargingGridEnv:
    return EVChargingGridEnv(scenarios=[scenario], stations=STATION, voltage_model=voltage_model)


def pandapower_voltages(env: EVChargingGridEnv, p_kw: np.ndarray) -> np.ndarray:
    """Voltages of a charger schedule by pandapower's runpp (an AC solver independent of lightsim2grid)."""
    model = PandapowerAC(env.network)
    net = station_net_kw(p_kw, env.scenario, env.stations)
    return np.stack([model.voltages(*env.bus_injections(net[t], t)) for t in range(env.n_steps)])


@pytest.fixture(scope="module")
def stressed():
    env = env_for(stressed_day())
    plain, corrected = oracle(voltage_model="lindistflow"), oracle()
    res_plain = evaluate(plain, env=env)
    res_corr = evaluate(corrected, env=env)
    return env, plain.schedules[0], corrected.schedules[0], res_plain, res_corr


def test_lindistflow_oracle_violates_under_ac_and_corrected_oracle_does_not(stressed):
    env, plain, corr, res_plain, res_corr = stressed
    # the uncorrected plan meets the LinDistFlow limits but not AC, on a day whose idle AC is clean
    assert plain.vvn_lindistflow == 0 and plain.voltage_slack_pu == 0.0
    assert plain.ac_vvn_idle == 0
    assert plain.ac_vvn > 0 and res_plain.totals["vvn"] == plain.ac_vvn
    # the corrected plan is clean under AC (the env's evaluation, strict comparisons) ...
    assert corr.voltage_model == "ac" and corr.iterations >= 2
    assert corr.ac_vvn == 0 and corr.ac_vvn_unplanned == 0 and corr.ac_vvn_excess == 0
    assert res_corr.totals["vvn"] == 0
    # ... and under pandapower's AC, an independent solver; the uncorrected one clearly is not
    v_corr, v_plain = pandapower_voltages(env, corr.p_kw), pandapower_voltages(env, plain.p_kw)
    assert v_corr.min() >= V_LO - 1e-7
    assert v_plain.min() < V_LO - 1e-4
    # both deliver every EV; the tighter limits cost more, and the replay reproduces the LP objective
    assert res_corr.totals["unfinished_kwh"] == pytest.approx(0.0, abs=1e-6)
    assert res_corr.totals["cost_aud"] == pytest.approx(corr.objective_aud, rel=1e-6)
    assert corr.objective_aud > plain.objective_aud
    # the log: iteration 1 is the LinDistFlow plan, the last one has no unplanned violation
    assert corr.iteration_log[0][2] == plain.ac_vvn and corr.iteration_log[-1][0] == 0


def test_corrected_offsets_are_the_ac_minus_lindistflow_gap(stressed):
    env, _, corr, _, _ = stressed
    # the offsets are negative (AC is below LinDistFlow: losses), zero at the substation, and the
    # planned voltages are LinDistFlow plus offset
    assert np.all(corr.offset_pu[:, 0] == 0.0)
    assert corr.offset_pu[:, 17].max() < -1e-4
    np.testing.assert_allclose(corr.v_pu, corr.v_lindistflow_pu + corr.offset_pu, atol=1e-12)
    # LinDistFlow voltages recomputed from the env's injections
    lin = LinDistFlow(env.network)
    net = station_net_kw(corr.p_kw, env.scenario, env.stations)
    v_lin = np.stack([lin.voltages(*env.bus_injections(net[t], t)) for t in range(N)])
    np.testing.assert_allclose(corr.v_lindistflow_pu, v_lin, atol=1e-9)


def test_lindistflow_mode_is_the_plain_lp_with_zero_offsets():
    env = env_for(stressed_day(), voltage_model="lindistflow")
    env.reset(options={"split": "test", "day": 0})
    problem = oracle_problem_from_env(env)
    reference = solve_oracle_day(env.scenario, problem)
    zero = solve_oracle_day(env.scenario, problem, voltage_offset_pu=np.zeros((N, env.n_bus)))
    pol = oracle(voltage_model="lindistflow")
    pol.begin_day(env)
    sched = pol.schedules[0]
    assert sched.voltage_model == "lindistflow" and sched.iterations == 1
    assert np.array_equal(sched.offset_pu, np.zeros((N, env.n_bus)))
    assert np.array_equal(sched.p_kw, reference.p_kw) and sched.objective_aud == reference.objective_aud
    assert np.array_equal(zero.p_kw, reference.p_kw)
    np.testing.assert_array_equal(sched.v_pu, sched.v_lindistflow_pu)
    # without voltage limits there is nothing to iterate; the AC report is context only
    floor = oracle(voltage_limits=False)
    floor.begin_day(env)
    assert floor.schedules[0].voltage_model == "none" and floor.schedules[0].iterations == 1
    assert floor.schedules[0].ac_vvn is not None


def test_problem_injections_equal_the_envs():
    env = env_for(stressed_day(0.4))
    env.reset(options={"split": "test", "day": 0})
    inj = problem_injections(env.scenario, oracle_problem_from_env(env))
    rng = np.random.default_rng(0)
    for t in (0, 5, 23):
        net = rng.normal(0.0, 50.0, size=env.n_stations)
        for mine, theirs in zip(inj(net, t), env.bus_injections(net, t), strict=True):
            np.testing.assert_array_equal(mine, theirs)


def test_violation_classes_on_hand_voltages():
    # bus-steps (columns): clean; caused (idle clean); idle violates, schedule equal; idle violates,
    # schedule worse; idle violates, schedule better but still out; high side caused; high side forced
    v_idle = np.array([[0.96, 0.96, 0.948, 0.948, 0.948, 1.04, 1.06]])
    v = np.array([[0.955, 0.949, 0.948, 0.947, 0.949, 1.051, 1.06]])
    excess = excess_violations(v, v_idle, V_LO, V_UP)
    np.testing.assert_array_equal(excess, [[False, True, False, True, False, True, False]])
    plan = np.array([[0.955, 0.951, 0.949, 0.951, 0.949, 1.049, 1.06]])
    np.testing.assert_array_equal(unplanned_violations(v, plan, V_LO, V_UP),
                                  [[False, True, False, True, False, True, False]])


def test_default_days_corrected_oracle_is_no_less_safe_than_idle_under_ac():
    from evsafe.data import ScenarioSet

    # 8 train + 2 test days of each preset. On test day 1 of the stressed preset (160 chargers; in
    # one-hour steps here, to keep the test fast) the LP is degenerate and its iterates move load
    # to where the previous offset is stale: 5, 1, 2, then 0 unplanned violations (the backoff)
    runs = [(ScenarioSet.default(seed=0, n_days=10, preset="paper"), [0, 1]),
            (ScenarioSet.default(seed=0, n_days=10, preset="stressed", dt_h=1.0), [1])]
    for scenarios, days in runs:
        check_no_less_safe_than_idle(scenarios, days)


def check_no_less_safe_than_idle(scenarios, days) -> None:
    pol = oracle()
    res = evaluate(pol, scenarios, voltage_model="ac", days=days)
    n_actions = sum(s.n_chargers for s in scenarios.stations) + len(scenarios.stations)
    idle = evaluate(lambda obs: np.zeros(n_actions), scenarios, voltage_model="ac", days=days)  # every charger idle
    for sched, (_, row), (_, idle_row) in zip(pol.schedules, res.days.iterrows(), idle.days.iterrows(), strict=True):
        assert row["vvn"] <= idle_row["vvn"]
        # the oracle's own AC replay is the env's AC evaluation of the schedule
        assert sched.ac_vvn == row["vvn"] and sched.ac_vvn_idle == idle_row["vvn"]
        assert sched.ac_vvn_unplanned == 0 and sched.ac_vvn_excess == 0
        assert row["cost_aud"] == pytest.approx(sched.objective_aud, rel=1e-6)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="voltage_model must be one of .*'pandapower'"):
        oracle(voltage_model="pandapower")
    with pytest.raises(ValueError, match="max_iterations must be an int >= 1, got 0"):
        oracle(max_iterations=0)
    with pytest.raises(ValueError, match="margin_pu must be a number in \\[0, 0.05\\) p.u., got -0.001"):
        oracle(margin_pu=-0.001)
    env = env_for(stressed_day())
    env.reset(options={"split": "test", "day": 0})
    problem = oracle_problem_from_env(env)
    with pytest.raises(ValueError, match=r"voltage_offset_pu must have shape \(n_steps, n_bus\) = \(24, 33\), got \(24, 32\)"):
        solve_oracle_day(env.scenario, problem, voltage_offset_pu=np.zeros((N, 32)))
    bad = np.zeros((N, env.n_bus))
    bad[3, 7] = np.nan
    with pytest.raises(ValueError, match=r"must be finite, got nan at \(step, bus\) = \(3, 7\)"):
        solve_oracle_day(env.scenario, problem, voltage_offset_pu=bad)
