"""evaluate(): determinism, agreement with a hand-summed loop over info, policy kinds, voltage models."""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.baselines import rule_based, uncontrolled
from evsafe.data import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import DAY_METRICS, evaluate


@pytest.fixture(scope="module")
def scenarios():
    return ScenarioSet.default(seed=0)


def test_same_policy_same_numbers(scenarios):
    a = evaluate(rule_based(), scenarios, days=[0, 1])
    b = evaluate(rule_based(), scenarios, days=[0, 1])
    assert a.days.equals(b.days)


def test_day_rows_match_info_summed_by_hand(scenarios):
    result = evaluate(uncontrolled(), scenarios, days=[2])
    env = EVChargingGridEnv(scenarios=scenarios)
    obs, _ = env.reset(options={"split": "test", "day": 2})
    cost = vvn = vva = unmet = 0.0
    done = False
    while not done:
        action = np.concatenate([env.schedule.connected[env.t], -np.ones(env.n_stations)])
        obs, reward, done, _, info = env.step(action)
        cost -= reward
        vvn += info["vvn"]
        vva += info["vva"]
        unmet += info["unmet_kwh"]
    row = result.days.loc[2]
    assert row["cost_aud"] == pytest.approx(cost, rel=1e-12)
    assert row["vvn"] == vvn and row["vva_pu"] == pytest.approx(vva, rel=1e-12)
    assert row["unfinished_kwh"] == pytest.approx(unmet, abs=1e-12)
    assert row["reward_aud"] == pytest.approx(-cost, rel=1e-12)


def test_policy_kinds_agree(scenarios):
    # the same constant action as a callable and as a precomputed schedule gives the same day
    env = EVChargingGridEnv(scenarios=scenarios)
    n_act = env.action_space.shape[0]
    const = np.zeros(n_act)
    const[: env.n_chargers] = 0.5
    by_callable = evaluate(lambda obs: const, scenarios, days=[0])
    schedule = np.broadcast_to(const, (1, scenarios.days("test")[0].n_steps, n_act)).copy()
    by_schedule = evaluate(schedule, scenarios, days=[0])
    assert by_callable.days.equals(by_schedule.days)
    with pytest.raises(ValueError, match="action schedule must have shape"):
        evaluate(schedule[:, :10, :][None], scenarios, days=[0])


def test_ac_judges_by_default_with_lindistflow_beside(scenarios):
    ac = evaluate(uncontrolled(), scenarios, days=[0, 1], record_steps=True)
    lin = evaluate(uncontrolled(), scenarios, days=[0, 1], voltage_model="lindistflow", record_steps=True)
    assert ac.voltage_model == "ac" and lin.voltage_model == "lindistflow"
    # same schedule, same money; only the voltages (and so VVN / VVA) differ
    assert ac.totals["cost_aud"] == pytest.approx(lin.totals["cost_aud"], rel=1e-12)
    gap = np.abs(ac.voltages - lin.voltages).max()
    assert 0 < gap < 0.05
    assert set(DAY_METRICS) <= set(ac.days.columns)
    # the LinDistFlow columns of the AC evaluation are the LinDistFlow evaluation's own VVN / VVA
    np.testing.assert_array_equal(ac.days["vvn_lindistflow"], lin.days["vvn"])
    np.testing.assert_allclose(ac.days["vva_lindistflow"], lin.days["vva_pu"], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(lin.days["vvn_lindistflow"], lin.days["vvn"])
    # and they recount eq. (14) on the recorded LinDistFlow voltages
    assert lin.days["vvn"].sum() == int(np.sum((lin.voltages < 0.95) | (lin.voltages > 1.05)))
    # LinDistFlow neglects losses: it never counts more violations than AC here
    assert ac.days["vvn"].sum() >= ac.days["vvn_lindistflow"].sum() > 0


def test_write_tables(tmp_path, scenarios):
    result = evaluate(rule_based(), scenarios, days=[0, 1])
    out = result.write(tmp_path / "eval", name="rule_based")
    assert {"days.csv", "summary.csv", "table.md"} <= {p.name for p in out.iterdir()}
    assert "| rule_based |" in (out / "table.md").read_text()
    assert list(result.summary.index) == ["total", "mean", "std"]


def test_progress_bar_only_when_asked(scenarios, capfd):
    capfd.readouterr()
    evaluate(uncontrolled(), scenarios, days=[0, 1])
    assert capfd.readouterr() == ("", "")  # the Python API prints nothing by default
    evaluate(uncontrolled(), scenarios, days=[0, 1], progress=True)
    out, err = capfd.readouterr()
    assert out == "" and "test days (ac)" in err and "2/2" in err
