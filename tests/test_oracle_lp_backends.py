"""The day LP's back ends agree: the direct HiGHS build (``backend="highs"``) and the warm MPC model
(:class:`evsafe.baselines.receding_lp.RecedingDayLP`) against the cvxpy statement of the same
problem (the reference).

Hand-built days of 24 one-hour steps: a TOU day on which the voltage limit binds, a day with
negative wholesale prices (exclusivity binaries), and a day whose sell price exceeds the buy price
for some hours (the per-station import / export binaries).
"""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.baselines import mpc
from evsafe.baselines.oracle import ACModelCache
from evsafe.baselines.oracle_lp import (
    oracle_problem_from_env,
    solve_oracle_day,
    solve_oracle_day_ac,
)
from evsafe.data import EVSessions, Scenario
from evsafe.data.scenario_set import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import evaluate
from evsafe.grid import StationSpec
from tests.helpers import hand_sessions

N, DT = 24, 1.0
HOURS = np.arange(N)
STATIONS = (StationSpec(bus=17, n_chargers=4, charge_kw=22.0, discharge_kw=22.0, pv_kwp=40.0),
            StationSpec(bus=32, n_chargers=3, charge_kw=22.0, discharge_kw=22.0, pv_kwp=30.0))
TOU = np.where((HOURS >= 17) & (HOURS < 21), 0.40, np.where((HOURS >= 9) & (HOURS < 17), 0.22, 0.15))
SUN = np.clip(np.sin((HOURS + 0.5 - 6.0) / 12.0 * np.pi), 0.0, None)
ROWS = [(0, 0, 0, 10, 10.0, 50.0), (0, 1, 2, 14, 12.0, 54.0), (0, 2, 5, 18, 15.0, 45.0), (0, 3, 1, 23, 20.0, 50.0),
        (1, 0, 0, 12, 10.0, 52.0), (1, 1, 6, 24, 14.0, 50.0), (1, 2, 3, 20, 18.0, 44.0), (0, 0, 12, 24, 20.0, 54.0)]


def _day(name: str, buy, sell, load: float, pv_scale: float = 1.0, flat_load: bool = False) -> Scenario:
    buy, sell = np.asarray(buy, float), np.asarray(sell, float)
    mult = np.full(N, load) if flat_load else load * (0.6 + 0.4 * np.sin(np.clip(HOURS - 6, 0, None) / 18.0 * np.pi))
    return Scenario(name, DT, buy, sell, 0.5 * (buy + sell), pv_scale * np.outer(SUN, [40.0, 30.0]), mult,
                    hand_sessions(ROWS, e_max_kwh=57.0), EVSessions.empty())


DAYS = {
    # two cheap night hours under a heavy flat base load and no PV: charging every EV in them would
    # pull the far end of the feeder below V_lower, so the voltage limit binds
    "tou_binding": _day("tou_binding", np.where((HOURS >= 2) & (HOURS < 4), 0.10, 0.30), 0.05 + 0.03 * np.cos(HOURS),
                        load=0.57, pv_scale=0.0, flat_load=True),
    # a midday spell of negative wholesale prices under a spot pass-through tariff
    "negative_prices": _day("negative_prices", (w := 0.06 - 0.12 * SUN) + 0.12, w, load=0.6, pv_scale=1.5),
    # wholesale above retail for three evening hours: stations do not trade then
    "no_trade": _day("no_trade", TOU, np.where((HOURS >= 18) & (HOURS < 21), 0.6, 0.05), load=0.6),
}


def _env(day: Scenario, **kw) -> EVChargingGridEnv:
    train = tuple(_day(f"train-{k}", day.buy_aud_per_kwh, day.sell_aud_per_kwh * (0.8 + 0.2 * k), load=0.5)
                  for k in range(2))
    scenarios = ScenarioSet(train=train, test=(day,), stations=STATIONS, dt_h=DT, source="hand-built")
    env = EVChargingGridEnv(scenarios=scenarios, action_mode="power", action_granularity="charger", trading="agent",
                            voltage_model="ac", **kw)
    env.reset(options={"split": "test", "day": 0})
    return env


@pytest.mark.parametrize("name", list(DAYS))
@pytest.mark.parametrize("voltage_limits", [True, False])
def test_direct_highs_build_has_the_cvxpy_optimum(name, voltage_limits):
    env = _env(DAYS[name])
    pb = oracle_problem_from_env(env, voltage_limits=voltage_limits)
    fast = solve_oracle_day(env.scenario, pb)
    ref = solve_oracle_day(env.scenario, pb, backend="cvxpy")
    assert fast.objective_aud == pytest.approx(ref.objective_aud, rel=1e-6, abs=1e-6)
    assert fast.voltage_slack_pu == pytest.approx(ref.voltage_slack_pu, abs=1e-7)
    if voltage_limits:  # within the limits wherever the reference is (the slack above is the same)
        assert fast.vvn_lindistflow <= ref.vvn_lindistflow
    if name != "tou_binding":
        assert fast.binaries > 0 and ref.binaries > 0  # the binaries' days do need them


def test_voltage_limit_binds_on_the_tou_day():
    env = _env(DAYS["tou_binding"])
    pb = oracle_problem_from_env(env)
    bound = solve_oracle_day(env.scenario, pb)
    free = solve_oracle_day(env.scenario, pb._replace(voltage_limits=False))
    assert bound.objective_aud > free.objective_aud + 0.5  # the limits cost something
    assert bound.v_pu.min() >= pb.v_lower_pu - 1e-9


@pytest.mark.parametrize("name", list(DAYS))
def test_ac_iteration_agrees_between_backends(name):
    env = _env(DAYS[name])
    pb = oracle_problem_from_env(env)
    ac = ACModelCache().get(env)
    fast = solve_oracle_day_ac(env.scenario, pb, ac)
    ref = solve_oracle_day_ac(env.scenario, pb, ac, backend="cvxpy")
    assert fast.ac_vvn_unplanned == ref.ac_vvn_unplanned == 0
    assert fast.objective_aud == pytest.approx(ref.objective_aud, rel=2e-3)


@pytest.mark.parametrize("name", list(DAYS))
def test_warm_mpc_plans_as_the_fresh_lp(name):
    # Every plan of the warm model is an optimum of its step's receding LP: played in lockstep (the
    # reference's actions applied to both, so both plan from the same state), the objective of
    # every step's plan equals the reference LP's to 1e-6 relative. LinDistFlow limits, so that
    # each step's LP depends on the state only (the AC offsets would depend on the previous plan,
    # which a degenerate LP may choose differently).
    env_warm, env_ref = _env(DAYS[name]), _env(DAYS[name])
    warm = mpc(lp_backend="warm", voltage_model="lindistflow")
    ref = mpc(lp_backend="cvxpy", voltage_model="lindistflow")
    obs_w, _ = env_warm.reset(options={"split": "test", "day": 0})
    obs_r, _ = env_ref.reset(options={"split": "test", "day": 0})
    warm.begin_day(env_warm)
    ref.begin_day(env_ref)
    planned = 0
    for _ in range(N):
        warm.act(obs_w)
        action = ref.act(obs_r)
        if ref.plan is not None:
            assert warm.plan.objective_aud == pytest.approx(ref.plan.objective_aud, rel=1e-6, abs=1e-6)
            planned += 1
        obs_w, *_ = env_warm.step(action)
        obs_r, *_ = env_ref.step(action)
    assert planned >= 20


@pytest.mark.parametrize("name", ["negative_prices"])
def test_warm_mpc_closed_loop_day(name):
    # Closed loop under AC-corrected limits: the days agree with the reference's to 3 % of cost (on
    # days this small a degenerate plan moves a few kWh between equally priced hours, after which
    # the days differ) and neither leaves demand unmet.
    days = {backend: evaluate(mpc(lp_backend=backend), env=_env(DAYS[name])).days for backend in ("warm", "cvxpy")}
    assert days["warm"]["cost_aud"].iloc[0] == pytest.approx(days["cvxpy"]["cost_aud"].iloc[0], rel=0.03, abs=0.5)
    assert days["warm"]["unfinished_kwh"].iloc[0] == pytest.approx(0.0, abs=1e-6)
