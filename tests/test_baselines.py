"""Reference policies: the oracle LP against analytic optima, bounds between policies, failures."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import highspy
import numpy as np
import pytest

from evsafe.baselines import oracle, rule_based, uncontrolled
from evsafe.baselines.oracle_lp import OracleError, oracle_problem_from_env, solve_oracle_day
from evsafe.data import EVSessions, Scenario
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import evaluate
from evsafe.grid import StationSpec

N = 96
DT = 0.25
KAPPA, LCYC, CAP = 12_000.0, 3_000.0, 60.0
# degradation of 1 kWh into or out of the battery (eq. 6 x kappa): 0.5 kappa / (E_cap L_cyc)
DEGR_PER_KWH = 0.5 * KAPPA / (CAP * LCYC)


def one_ev_day(buy, sell, pv_kw=0.0, arrival=32, departure=48, e_arr=10.0, e_target=30.0, eta=0.9):
    buy = np.broadcast_to(np.asarray(buy, float), (N,)).copy()
    sell = np.broadcast_to(np.asarray(sell, float), (N,)).copy()
    sessions = EVSessions(
        station=[0], charger=[0], arrival_step=[arrival], departure_step=[departure],
        e_arrival_kwh=[e_arr], e_target_kwh=[e_target], capacity_kwh=[CAP], e_min_kwh=[0.0],
        e_max_kwh=[CAP], eta_ch=[eta], eta_dis=[eta],
    )
    return Scenario("hand", DT, buy, sell, 0.5 * (buy + sell), np.full((N, 1), pv_kw), np.full(N, 0.3),
                    sessions, EVSessions.empty())


def one_ev_env(scenario, **kw):
    station = (StationSpec(bus=8, n_chargers=1, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0),)
    return EVChargingGridEnv(scenarios=[scenario], stations=station, kappa_batt=KAPPA, cycle_life=LCYC, **kw)


@pytest.mark.parametrize("sigma", [1.0, 0.2])
def test_oracle_one_ev_flat_prices_matches_analytic_optimum(sigma):
    # Flat buy 0.30 AUD/kWh, sell 0.05: no arbitrage, so the optimum either delivers the 20 kWh
    # need at buy / eta + degradation per kWh stored, or pays sigma per kWh short, whichever is less.
    env = one_ev_env(one_ev_day(0.30, 0.05), sigma=sigma)
    pol = oracle(voltage_limits=False)
    result = evaluate(pol, env=env, split="test")
    per_kwh = min(0.30 / 0.9 + DEGR_PER_KWH, sigma)
    assert pol.schedules[0].objective_aud == pytest.approx(20.0 * per_kwh, rel=1e-6)
    assert result.totals["cost_aud"] == pytest.approx(20.0 * per_kwh, rel=1e-6)


def test_oracle_charges_in_the_cheap_window():
    # Cheap 0.10 in steps 40..43 (4 steps x 22 kW x 0.25 h x 0.9 = 19.8 kWh stored), 0.40 otherwise:
    # the optimum stores 19.8 kWh cheaply and 0.2 kWh at 0.40.
    buy = np.full(N, 0.40)
    buy[40:44] = 0.10
    env = one_ev_env(one_ev_day(buy, 0.0), sigma=5.0)
    pol = oracle(voltage_limits=False)
    evaluate(pol, env=env)
    expected = 19.8 * (0.10 / 0.9 + DEGR_PER_KWH) + 0.2 * (0.40 / 0.9 + DEGR_PER_KWH)
    assert pol.schedules[0].objective_aud == pytest.approx(expected, rel=1e-6)


@pytest.mark.slow
def test_relaxed_exclusivity_is_enforced_when_burning_energy_pays():
    # Negative wholesale price and a PV surplus: charging and discharging at once would burn the
    # surplus; the oracle must add binaries and still replay through the env (which cannot do both).
    env = one_ev_env(one_ev_day(0.30, -0.50, pv_kw=13.0, arrival=0, departure=N, e_arr=30.0, e_target=30.0),
                     sigma=1.0)
    pol = oracle(voltage_limits=False)
    result = evaluate(pol, env=env)
    sched = pol.schedules[0]
    assert sched.binaries > 0
    assert result.totals["cost_aud"] == pytest.approx(sched.objective_aud, rel=1e-6, abs=1e-9)


@pytest.fixture(scope="module")
def default_results():
    from evsafe.data import ScenarioSet

    scenarios = ScenarioSet.default(seed=0, n_days=15, preset="stressed")  # 3 test days (TOU: the spot oracle is slower)
    days = None  # every test day
    orc = oracle()
    res = {
        "uncontrolled": evaluate(uncontrolled(), scenarios, days=days),
        "rule_based": evaluate(rule_based(), scenarios, days=days),
        "oracle": evaluate(orc, scenarios, days=days),
        "floor": evaluate(oracle(voltage_limits=False), scenarios, days=days),
    }
    return res, orc


@pytest.mark.slow
def test_oracle_bounds_and_replay(default_results):
    res, orc = default_results
    cost = {k: r.totals["cost_aud"] for k, r in res.items()}
    assert cost["oracle"] <= cost["rule_based"] + 1e-6
    assert cost["floor"] <= cost["uncontrolled"] + 1e-6
    assert cost["floor"] <= cost["oracle"] + 1e-6
    # the replay through the env reproduces every day's LP objective
    for sched, (_, row) in zip(orc.schedules, res["oracle"].days.iterrows(), strict=True):
        assert row["cost_aud"] == pytest.approx(sched.objective_aud, rel=1e-6)
        # the env's AC judge sees the oracle's own AC replay; the AC-safe plan adds no violation
        # that the idle day does not force
        assert row["vvn"] == sched.ac_vvn and sched.ac_vvn_excess == 0 and sched.ac_vvn <= sched.ac_vvn_idle


def test_uncontrolled_violates_rule_based_breaks_oracle_is_safest(default_results):
    """On the stressed preset uncontrolled charging violates, and the rule-based heuristic breaks:
    it piles the residential EVs into the off-peak window (22:00-24:00), which violates more than
    charging on arrival, and its voltage back-off pushes charging into dearer hours (measured on
    these 3 days: 607 vs 352 AC bus-steps, 4437.7 vs 3363.5 AUD; README Table I). The AC-safe
    oracle has no violation (the idle days have none) and costs far less than both."""
    res, orc = default_results
    unc, rule, best = res["uncontrolled"].totals, res["rule_based"].totals, res["oracle"].totals
    assert unc["unfinished_kwh"] <= 0.01 * unc["bought_kwh"]
    assert 0 < unc["vvn"] < rule["vvn"]
    assert unc["cost_aud"] < rule["cost_aud"]
    assert best["vvn"] == sum(s.ac_vvn_idle for s in orc.schedules) == 0
    assert best["cost_aud"] < 0.5 * unc["cost_aud"]


def test_oracle_reports_solver_failure(monkeypatch):
    env = one_ev_env(one_ev_day(0.30, 0.05))
    env.reset(options={"split": "test", "day": 0})
    problem = oracle_problem_from_env(env)

    def fail(self, *args, **kwargs):
        raise cp.error.SolverError("boom")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    with pytest.raises(OracleError, match="HiGHS failed on scenario 'hand'"):
        solve_oracle_day(env.scenario, problem, backend="cvxpy")
    # the direct HiGHS build: a failed run and a non-optimal model status are named the same way
    monkeypatch.setattr(highspy.Highs, "run", lambda self: highspy.HighsStatus.kError)
    with pytest.raises(OracleError, match="HiGHS failed on scenario 'hand'"):
        solve_oracle_day(env.scenario, problem)


def test_oracle_reports_infeasible_status(monkeypatch):
    env = one_ev_env(one_ev_day(0.30, 0.05))
    env.reset(options={"split": "test", "day": 0})
    problem = oracle_problem_from_env(env)

    def infeasible(self, *args, **kwargs):
        self._status = cp.INFEASIBLE
        return float("inf")

    monkeypatch.setattr(cp.Problem, "solve", infeasible)
    monkeypatch.setattr(cp.Problem, "status", property(lambda self: cp.INFEASIBLE))
    with pytest.raises(OracleError, match="status 'infeasible'"):
        solve_oracle_day(env.scenario, problem, backend="cvxpy")
    monkeypatch.setattr(highspy.Highs, "getModelStatus", lambda self: highspy.HighsModelStatus.kInfeasible)
    with pytest.raises(OracleError, match="HiGHS status 'Infeasible'"):
        solve_oracle_day(env.scenario, problem)


def test_oracle_uses_penalised_slack_when_base_load_violates():
    # Base load x 3 puts the far end of case33bw below 0.95 p.u. with no EV at all: the LP must
    # still return a schedule and report the slack it needed.
    sc = one_ev_day(0.30, 0.05)
    heavy = Scenario(sc.name, sc.dt_h, sc.buy_aud_per_kwh, sc.sell_aud_per_kwh, sc.trade_aud_per_kwh, sc.pv_kw,
                     np.full(N, 3.0), sc.sessions, sc.turned_away)
    env = one_ev_env(heavy)
    pol = oracle()
    result = evaluate(pol, env=env)
    assert pol.schedules[0].voltage_slack_pu > 0
    assert result.totals["vvn"] > 0


def test_oracle_solve_prints_nothing(capfd):
    # HiGHS writes its "Running HiGHS ... Copyright" banner to the process's stdout when the
    # process builds its first highspy.Highs, so only a fresh interpreter shows whether it leaks;
    # the child inherits the descriptors capfd captures. Its exit status says the day was solved.
    code = (
        "from evsafe.baselines.oracle_lp import oracle_problem_from_env, solve_oracle_day\n"
        "from evsafe.data import ScenarioSet\n"
        "from evsafe.envs.ev_charging_grid import EVChargingGridEnv\n"
        "env = EVChargingGridEnv(scenarios=ScenarioSet.default(seed=0, preset='paper', n_days=5))\n"
        "env.reset(options={'split': 'test', 'day': 0})\n"
        "schedule = solve_oracle_day(env.scenario, oracle_problem_from_env(env))\n"
        "raise SystemExit(0 if schedule.status == 'optimal' else 3)\n"
    )
    capfd.readouterr()
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    # and in this process (banner already shown or not, a solve leaves no solver log)
    env = one_ev_env(one_ev_day(0.30, 0.05))
    env.reset(options={"split": "test", "day": 0})
    assert solve_oracle_day(env.scenario, oracle_problem_from_env(env)).status == "optimal"
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_exclusivity_falls_back_to_whole_steps_for_interchangeable_evs():
    """Six identical EVs parked beside a 3 kW PV surplus sold at -0.50 AUD/kWh for four steps:
    the relaxation burns the surplus with one EV charging and discharging at once, and each round
    of per-pair binaries only moves the burning to another EV (six rounds before none is left).
    With max_rounds=3 the fallback binds every connected charger of those steps and reaches the
    same optimum as the per-pair rounds do with enough of them; without it the solve failed."""
    n_ev = 6
    buy, sell = np.full(N, 0.30), np.full(N, 0.05)
    sell[40:44] = -0.50
    pv = np.zeros((N, 1))
    pv[40:44] = 3.0
    sessions = EVSessions(
        station=[0] * n_ev, charger=list(range(n_ev)), arrival_step=[36] * n_ev, departure_step=[48] * n_ev,
        e_arrival_kwh=[30.0] * n_ev, e_target_kwh=[30.0] * n_ev, capacity_kwh=[CAP] * n_ev,
        e_min_kwh=[0.0] * n_ev, e_max_kwh=[CAP] * n_ev, eta_ch=[0.9] * n_ev, eta_dis=[0.9] * n_ev,
    )
    scenario = Scenario("burn", DT, buy, sell, 0.5 * (buy + sell), pv, np.full(N, 0.3), sessions, EVSessions.empty())
    station = (StationSpec(bus=8, n_chargers=n_ev, charge_kw=22.0, discharge_kw=22.0, pv_kwp=3.0),)
    env = EVChargingGridEnv(scenarios=[scenario], stations=station, kappa_batt=KAPPA, cycle_life=LCYC, sigma=1.0)
    problem = oracle_problem_from_env(env, voltage_limits=False)
    per_pair = solve_oracle_day(scenario, problem, max_rounds=10)  # needs 7 solves
    fallback = solve_oracle_day(scenario, problem, max_rounds=3)
    assert fallback.objective_aud == pytest.approx(per_pair.objective_aud, rel=1e-6, abs=1e-9)
    assert fallback.objective_aud > 0.0  # burning is not free once it is excluded
    assert fallback.binaries >= n_ev * 4  # every EV of the four steps
    with pytest.raises(OracleError, match="rounds of exclusivity binaries per"):
        solve_oracle_day(scenario, problem, max_rounds=0)
