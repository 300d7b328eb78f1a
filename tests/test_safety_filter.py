"""The voltage safety filter (evsafe.safety) on hand-built days of the paper's layout: the QP
against cvxpy, the guarantees (never a larger violation, eqs. 1-5, the deadline floor, safe
requests unchanged, least violation when the base load violates), bad input, the wrapper with
SB3, and the YAML / CLI integration on a tiny budget."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import yaml

from evsafe.data import EVSessions, Scenario
from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.grid.voltage import LightSimAC, LinDistFlow
from evsafe.safety import (
    FILTER_INFO_KEYS,
    SafetyFilter,
    SafetyFilterConfig,
    VoltageSafetyFilter,
    filter_config,
    solve_filter_qp,
)

N, DT = 96, 0.25
#: cvxpy reference solves at tight tolerances (Clarabel's defaults leave ~1e-3 kW of error here)
TIGHT = {"solver": cp.CLARABEL, "tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12}
STATION_BUSES = (8, 12, 22, 30)  # the paper's layout (PAPER_STATIONS): 5 x 22 kW chargers each


def filter_day(base: float = 0.52, tight: bool = True, name: str = "filter day") -> Scenario:
    """One day at a constant base load of ``base`` x case33bw nominal (0.52: every charger idle is
    safe under AC, min 0.9565 p.u.; all 20 chargers at 22 kW are not, 0.946 p.u.), no PV, TOU prices.
    On every station chargers 0-3 get an EV from 10:00 to 18:00 that needs 30 kWh (6 of its 32
    steps at full power: much slack). With ``tight``, charger 4 of station 3 gets an EV that needs
    30 kWh in 4 steps, more than full power gives (20.9 kWh): its ``p_must`` is full power."""
    h = np.arange(N) * DT
    buy = np.where((h >= 17) & (h < 20), 0.34, np.where((h >= 7) & (h < 17), 0.24, 0.20))
    sell = np.full(N, 0.05)
    station, charger, arr, dep, e0, target = [], [], [], [], [], []
    for s in range(4):
        for c in range(4):
            station.append(s), charger.append(c), arr.append(40), dep.append(72), e0.append(10.0), target.append(40.0)
    if tight:
        station.append(3), charger.append(4), arr.append(40), dep.append(44), e0.append(10.0), target.append(40.0)
    k = len(station)
    sessions = EVSessions(station=station, charger=charger, arrival_step=arr, departure_step=dep, e_arrival_kwh=e0,
                          e_target_kwh=target, capacity_kwh=[60.0] * k, e_min_kwh=[6.0] * k, e_max_kwh=[54.0] * k,
                          eta_ch=[0.95] * k, eta_dis=[0.95] * k)
    return Scenario(name, DT, buy, sell, (buy + sell) / 2, np.zeros((N, 4)), np.full(N, base), sessions,
                    EVSessions.empty())


def full_power(env) -> np.ndarray:
    """The uncontrolled request of the paper's mapping: +1 on every charger, no trading."""
    return np.concatenate([np.ones(env.n_chargers), -np.ones(env.n_stations)])


def make_env(day: Scenario, **kwargs) -> EVChargingGridEnv:
    return EVChargingGridEnv(scenarios=day, preset="paper", **kwargs)


def step_to(env, t: int, action=None):
    env.reset(options={"day": 0})
    a = np.zeros(env.action_space.shape) if action is None else action
    for _ in range(t):
        env.step(a)


def cvxpy_filter_qp(env, request_kw, lo, hi, margin_pu, v_offset=None, relaxed=None):
    """The filter's QP of the current step, built from first principles with cvxpy (LinDistFlow,
    the env's injections); ``relaxed=(lower, upper)`` replaces the voltage bounds per bus."""
    lin = LinDistFlow(env.network)
    t = env.t
    v_zero = lin.voltages(*env.bus_injections(-env.scenario.pv_kw[t], t))
    if v_offset is not None:
        v_zero = v_zero + v_offset
    s = lin.sensitivity_pu_per_kw @ env.layout.bus_placement_matrix(env.n_bus)
    p = cp.Variable(env.n_chargers)
    n_st = env.layout.station_sum_matrix() @ p
    v = v_zero + s @ n_st
    buses = np.flatnonzero(np.any(s != 0, axis=1))
    lower = np.full(env.n_bus, env.config.v_lower + margin_pu)
    upper = np.full(env.n_bus, env.config.v_upper - margin_pu)
    if relaxed is not None:
        lower, upper = relaxed
    cons = [p >= lo, p <= hi, v[buses] >= lower[buses], v[buses] <= upper[buses]]
    cp.Problem(cp.Minimize(cp.sum_squares(p - request_kw)), cons).solve(**TIGHT)
    return np.asarray(p.value)


# --- the QP ---------------------------------------------------------------------------------


def test_qp_matches_cvxpy_on_random_instances():
    """Random requests, boxes, weights and base voltages on the stressed layout's sensitivities
    (4 stations at buses 16, 17, 31, 32, 40 chargers each): the numpy solution equals cvxpy's."""
    from evsafe.grid.network import RadialNetwork, case33bw

    net = RadialNetwork.from_pandapower(case33bw())
    lin = LinDistFlow(net)
    s = lin.sensitivity_pu_per_kw[:, [16, 17, 31, 32]]
    rows = np.flatnonzero(np.any(s != 0, axis=1))
    rng = np.random.default_rng(7)
    n_changed = 0
    for trial in range(12):
        st = np.repeat(np.arange(4), 40)
        conn = rng.random(160) < rng.uniform(0.3, 1.0)
        r = np.where(conn, 22.0 if trial % 3 == 0 else rng.uniform(-5.0, 22.0, 160), 0.0)
        must = np.where(conn & (rng.random(160) < 0.3), rng.uniform(0.0, 22.0, 160), 0.0)
        lo, hi = np.where(r >= 0, np.minimum(r, must), r), np.maximum(r, 0.0)
        w = rng.uniform(0.5, 2.0, 160) if trial % 2 else None
        mult = rng.uniform(0.35, 0.6)
        c = lin.voltages(np.asarray(net.base_p_kw) * mult, np.asarray(net.base_q_kvar) * mult)[rows]
        lower, upper = 0.951 - c, 1.049 - c
        res = solve_filter_qp(r, lo, hi, st, 4, s[rows], lower, upper, weights=w)
        assert res.converged
        n_changed += res.changed
        p = cp.Variable(160)
        n = cp.hstack([cp.sum(p[st == k]) for k in range(4)])
        weight = np.ones(160) if w is None else w
        cp.Problem(cp.Minimize(cp.sum(cp.multiply(weight, cp.square(p - r)))),
                   [p >= lo, p <= hi, s[rows] @ n >= res.lower_pu, s[rows] @ n <= res.upper_pu]).solve(**TIGHT)
        np.testing.assert_allclose(res.p_kw, p.value, atol=1e-6)
        value = s[rows] @ np.bincount(st, weights=res.p_kw, minlength=4)
        assert np.all(value >= res.lower_pu - 1e-12) and np.all(value <= res.upper_pu + 1e-12)
    assert n_changed >= 8  # most instances did need the filter


def test_qp_input_checks():
    st, s = np.zeros(2, dtype=int), -np.ones((1, 1)) * 1e-4
    with pytest.raises(ValueError, match="request_kw has non-finite"):
        solve_filter_qp(np.array([np.nan, 1.0]), np.zeros(2), np.ones(2), st, 1, s, [-1.0], [1.0])
    with pytest.raises(ValueError, match="lo <= request <= hi"):
        solve_filter_qp(np.array([2.0, 1.0]), np.zeros(2), np.ones(2), st, 1, s, [-1.0], [1.0])
    with pytest.raises(ValueError, match="weights"):
        solve_filter_qp(np.ones(2), np.zeros(2), np.ones(2), st, 1, s, [-1.0], [1.0], weights=np.array([1.0, 0.0]))


# --- the filter on a hand-built day ------------------------------------------------------------


def test_violating_request_filtered_and_matches_cvxpy():
    """At 10:00 every EV arrives and asks for 22 kW: under LinDistFlow (exact prediction, so the QP
    is fully determined by the env's state) that violates; the filtered powers equal a cvxpy solve of
    the same QP built from first principles, and the step is safe."""
    day = filter_day(base=0.55, tight=False)
    plain = make_env(day)
    step_to(plain, 40)
    _, _, _, _, info_plain = plain.step(full_power(plain))
    assert info_plain["vvn"] > 0  # the unfiltered request violates

    env = SafetyFilter(make_env(day))
    base = env.unwrapped
    step_to(env, 40)
    request = base.charger_request(full_power(base))
    p_must = base.deadline_floor_kw()
    lo, hi = env.filter.box_kw(request.p_kw, p_must)
    expected = cvxpy_filter_qp(base, request.p_kw, lo, hi, env.filter.band_margin_pu)
    _, _, _, _, info = env.step(full_power(base))
    np.testing.assert_allclose(info["charger_kw"], expected, atol=1e-6)
    assert info["filter_active"] and info["vvn"] == 0
    assert info["filter_shift_kw"] == pytest.approx(np.abs(request.p_kw - info["charger_kw"]).sum())
    assert info["filter_v_min_actual_pu"] == pytest.approx(info["filter_v_min_predicted_pu"], abs=1e-12)  # exact model
    assert info["filter_v_min_actual_pu"] >= 0.95 + env.filter.band_margin_pu - 1e-12
    assert info["filter_v_min_request_pu"] == pytest.approx(info_plain["voltages"].min(), abs=1e-12)
    for key in FILTER_INFO_KEYS:
        assert key in info


def test_ac_day_unfiltered_violates_filtered_safe():
    """The whole day under exact AC at full power: 0 violations behind the filter (the AC flows
    of the filter verify each applied step), many without; the EVs still get their energy."""
    from evsafe import evaluate
    from evsafe.baselines import uncontrolled

    day = filter_day(tight=False)
    plain = evaluate(uncontrolled(), env=make_env(day, voltage_model="ac"))
    filtered = evaluate(uncontrolled(), env=make_env(day, voltage_model="ac"), safety_filter=True)
    assert plain.totals["vvn"] > 10 and filtered.totals["vvn"] == 0
    assert filtered.totals["filter_steps"] > 0 and filtered.totals["filter_shift_kwh"] > 0
    assert filtered.totals["unfinished_kwh"] == pytest.approx(0.0, abs=1e-9)
    assert plain.totals["filter_steps"] == 0


def test_filtered_days_are_deterministic():
    """The same day twice behind one filter (its private AC model restarts flat every episode)
    and in a fresh one: bit-for-bit the same powers and voltages."""
    day = filter_day(tight=False)
    env, fresh = SafetyFilter(make_env(day, voltage_model="ac")), SafetyFilter(make_env(day, voltage_model="ac"))
    runs = []
    for e in (env, env, fresh):
        e.reset(options={"day": 0})
        trace = []
        for _ in range(N):
            _, _, term, _, info = e.step(full_power(e.unwrapped))
            trace.append(np.concatenate([info["charger_kw"], info["voltages"]]))
            if term:
                break
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


def test_never_increases_a_violation_and_keeps_eqs_1_to_5():
    """Random power requests at many states of a day under AC: the filtered powers' exact AC
    violation (VVN and VVA) is never above the request's, and the powers stay within eqs. (1)-(5)
    and within the box (curtail only, never below min(request, p_must))."""
    env = SafetyFilter(make_env(filter_day(base=0.55), voltage_model="ac"))
    base = env.unwrapped
    ac = LightSimAC(base.network)
    rng = np.random.default_rng(3)
    env.reset(options={"day": 0})
    active = 0
    for _t in range(N):
        action = rng.uniform(-1.0, 1.0, base.action_space.shape)
        if _t % 3 == 0:
            action[:base.n_chargers] = 1.0
        request = base.charger_request(action)
        p, info = env.filter.filter_action(action)
        active += info["filter_active"]
        assert np.all(p >= request.lower_kw - 1e-12) and np.all(p <= request.upper_kw + 1e-12)
        lo, hi = env.filter.box_kw(request.p_kw, base.deadline_floor_kw())
        assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12)
        net = lambda q: base.layout.station_sum_matrix() @ q - base.scenario.pv_kw[base.t]  # noqa: E731
        v_req = ac.voltages(*base.bus_injections(net(request.p_kw), base.t))
        v_flt = ac.voltages(*base.bus_injections(net(p), base.t))
        lo_v, hi_v = base.config.v_lower, base.config.v_upper
        assert physics.voltage_violation_number(v_flt, lo_v, hi_v) <= physics.voltage_violation_number(v_req, lo_v, hi_v)
        assert physics.voltage_violation_amount(v_flt, lo_v, hi_v) <= physics.voltage_violation_amount(v_req, lo_v, hi_v) + 1e-12
        _, _, term, _, step_info = env.step(action)
        np.testing.assert_allclose(step_info["charger_kw"], p, atol=1e-9)
        e = step_info["ev_energy_kwh"][base.schedule.connected[base.t - 1] > 0]
        assert np.all(e >= 6.0 - 1e-9) and np.all(e <= 54.0 + 1e-9)
        if term:
            break
    assert active >= 5


def test_safe_requests_pass_unchanged():
    """A day on which nothing violates: every step is bit-for-bit the unfiltered env's, and a
    safe request given directly comes back unchanged."""
    day = filter_day(base=0.3)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (N, 24)).astype(np.float32)
    plain, env = make_env(day, voltage_model="ac"), SafetyFilter(make_env(day, voltage_model="ac"))
    plain.reset(options={"day": 0})
    env.reset(options={"day": 0})
    for a in actions:
        _, r_p, _, _, i_p = plain.step(a)
        _, r_f, term, _, i_f = env.step(a)
        assert not i_f["filter_active"] and i_f["filter_shift_kw"] == 0.0 and i_f["filter_verified"] is True
        np.testing.assert_array_equal(i_f["charger_kw"], i_p["charger_kw"])
        np.testing.assert_array_equal(i_f["voltages"], i_p["voltages"])
        assert r_f == r_p
        if term:
            break
    step_to(env, 41, full_power(env.unwrapped))
    request = env.unwrapped.charger_request(full_power(env.unwrapped)).p_kw
    p, info = env.filter.filter_powers(request)
    assert not info["filter_active"]
    np.testing.assert_allclose(p, request, rtol=0, atol=1e-9)


def test_base_load_violating_day_returns_least_violating_action():
    """At 0.66 x nominal the base load alone violates: the filter does not raise, it returns the
    least-violating action (every charger at its floor: p_must with protect_demand, else 0), which
    is what the lexicographic cvxpy reference gives, and reports the relaxation."""
    day = filter_day(base=0.66)
    for protect in (True, False):
        env = SafetyFilter(make_env(day), protect_demand=protect)
        base = env.unwrapped
        step_to(env, 40)
        request = base.charger_request(full_power(base)).p_kw
        p_must = base.deadline_floor_kw()
        p, info = env.filter.filter_action(full_power(base))
        floor = p_must if protect else np.zeros_like(p_must)
        np.testing.assert_allclose(p, np.minimum(request, floor), atol=1e-12)
        assert info["filter_relaxed"] and info["filter_active"]
        if protect:
            assert p_must.max() > 0 and info["filter_at_demand_floor"] >= 1
        # lexicographic reference: least violation per bus first (the box's best: all at lo), then
        # the nearest powers with those voltages
        lo, hi = env.filter.box_kw(request, p_must if protect else None)
        lin = LinDistFlow(base.network)
        net_lo = base.layout.station_sum_matrix() @ lo
        v_best = lin.voltages(*base.bus_injections(net_lo, base.t))
        m = env.filter.band_margin_pu
        relaxed = (np.minimum(np.full(base.n_bus, 0.95 + m), v_best), np.full(base.n_bus, 1.05 - m))
        np.testing.assert_allclose(p, cvxpy_filter_qp(base, request, lo, hi, m, relaxed=relaxed), atol=1e-6)
        _, _, _, _, step_info = env.step(full_power(base))
        assert step_info["vvn"] > 0  # the base load's violation remains; nothing more could be done


def test_deadline_guarantee_kept_and_the_voltage_first_trade_off():
    """deadline_g2v, one action per station, random and full actions, under AC. With
    protect_demand (default) the filter never cuts below p_must, so exactly the demand that even
    full power from arrival cannot meet (the tight EV's) is left unmet, as without the filter; the
    violations that remain are the ones p_must forces (``filter_relaxed``). With
    protect_demand=False voltage wins: no violation, and demand the request would have met is cut."""
    day = filter_day(base=0.55)
    kw = dict(voltage_model="ac", action_mode="deadline_g2v", action_granularity="station", trading="greedy")
    unreachable = 30.0 - 4 * 22 * 0.95 * 0.25  # the tight EV: 30 kWh needed, 20.9 kWh possible

    def run(env, actions):
        env.reset(options={"day": 0})
        unmet, vvn, forced = 0.0, 0, 0
        for a in actions:
            _, _, term, _, info = env.step(a)
            unmet += info["unmet_kwh"]
            vvn += info["vvn"]
            forced += info["vvn"] * bool(info.get("filter_relaxed", False))
            if term:
                break
        return unmet, vvn, forced

    rng = np.random.default_rng(11)
    for seed in range(3):
        actions = np.ones((N, 4)) if seed == 0 else rng.uniform(-1.0, 1.0, (N, 4))
        plain_unmet, plain_vvn, _ = run(make_env(day, **kw), actions)
        unmet, vvn, forced = run(SafetyFilter(make_env(day, **kw)), actions)
        assert plain_unmet == pytest.approx(unreachable, abs=1e-9)
        assert unmet == pytest.approx(unreachable, abs=1e-9), seed  # the deadline guarantee holds
        assert vvn == forced and vvn <= plain_vvn  # what remains is what p_must forces
        if seed == 0:
            assert plain_vvn > 0
            v_unmet, v_vvn, _ = run(SafetyFilter(make_env(day, **kw), protect_demand=False), actions)
            assert v_vvn == 0 and v_unmet > unreachable + 1.0  # voltage first: safe, demand cut


def test_previous_step_offset_mode():
    """ac_flows=0 runs no power flow of its own: the loss offset is the previous step's AC-minus-
    LinDistFlow gap (the oracle's correction); the prediction is that offset plus LinDistFlow."""
    day = filter_day(tight=False)
    env = SafetyFilter(make_env(day, voltage_model="ac"), ac_flows=0, margin_pu=0.003)
    base = env.unwrapped
    step_to(env, 40)
    lin = LinDistFlow(base.network)
    net_prev, t_prev = base.last_flow
    gap = base.voltages_pu - lin.voltages(*base.bus_injections(net_prev, t_prev))
    request = base.charger_request(full_power(base))
    lo, hi = env.filter.box_kw(request.p_kw, base.deadline_floor_kw())
    expected = cvxpy_filter_qp(base, request.p_kw, lo, hi, 0.003, v_offset=gap)
    _, _, _, _, info = env.step(full_power(base))
    np.testing.assert_allclose(info["charger_kw"], expected, atol=1e-6)
    assert info["filter_ac_flows"] == 0 and info["filter_verified"] is None and info["vvn"] == 0


# --- configuration, bad input, wrapper --------------------------------------------------------


def test_bad_settings_and_requests_name_the_value():
    with pytest.raises(ValueError, match=r"safety_filter.margin_pu .*got -0.1"):
        SafetyFilterConfig(margin_pu=-0.1)
    with pytest.raises(ValueError, match=r"safety_filter.margin_pu .*got nan"):
        SafetyFilterConfig(margin_pu=float("nan"))
    with pytest.raises(ValueError, match=r"safety_filter.ac_flows .*got 2.5"):
        SafetyFilterConfig(ac_flows=2.5)
    with pytest.raises(ValueError, match="unknown key"):
        filter_config({"margin": 0.01})
    env = SafetyFilter(make_env(filter_day()))
    step_to(env, 40)
    request = np.full(env.unwrapped.n_chargers, 5.0)
    request[3] = np.nan
    with pytest.raises(ValueError, match=r"not finite at chargers \[3\]"):
        env.filter.filter_powers(request)
    with pytest.raises(ValueError, match="non-finite"):
        env.filter.filter_action(np.full(env.action_space.shape, np.nan))
    with pytest.raises(ValueError, match="already has a power filter"):
        SafetyFilter(env)
    with pytest.raises(ValueError, match="weights"):
        VoltageSafetyFilter(env.unwrapped, weights=np.ones(3))


def test_wrapper_passes_gymnasium_and_sb3_checks():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = SafetyFilter(make_env(filter_day(), voltage_model="ac", action_mode="deadline_g2v",
                                action_granularity="station", trading="greedy"))
    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=True)
    env.close()
    assert env.unwrapped.power_filter is None


def test_yaml_section_and_cli_flags(tmp_path, capsys):
    """``safety_filter:`` in the YAML (validated, naming the key), ``evsafe baseline ... --safety-filter``,
    ``evsafe train --safety-filter`` and ``evsafe evaluate RUN`` (as trained) / ``--no-safety-filter``."""
    import pandas as pd

    from evsafe.cli import main
    from evsafe.training.config import load_config
    from tests.helpers import TINY

    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"safety_filter": {"margin_pu": 0.5}}))
    assert main(["baseline", "uncontrolled", "--config", str(bad), "--no-progress"]) == 2
    assert "safety_filter.margin_pu" in capsys.readouterr().err
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({**TINY, "safety_filter": {"margin_pu": 2.0e-4}}))
    assert load_config(cfg).safety_filter == SafetyFilterConfig(margin_pu=2.0e-4)
    out = tmp_path / "b"
    assert main(["baseline", "uncontrolled", "--config", str(cfg), "--safety-filter", "--out", str(out),
                 "--no-progress"]) == 0
    assert "| uncontrolled+filter |" in capsys.readouterr().out
    assert "filter_steps" in pd.read_csv(out / "days.csv").columns

    run = tmp_path / "run"
    assert main(["train", "--algo", "sac", "--config", str(cfg), "--safety-filter", "--out", str(run),
                 "--no-progress", "--episodes", "1"]) == 0
    config = load_config(run / "config.yaml")
    assert config.safety_filter.enabled and config.safety_filter.margin_pu == 2.0e-4
    assert main(["evaluate", str(run), "--no-progress"]) == 0
    assert "| sac+filter |" in capsys.readouterr().out
    assert (run / "evaluation" / "ac_filter" / "days.csv").exists()
    assert main(["evaluate", str(run), "--no-safety-filter", "--no-progress"]) == 0
    assert "| sac |" in capsys.readouterr().out
    assert (run / "evaluation" / "ac" / "days.csv").exists()


def test_evaluation_takes_an_explicit_filter_config():
    from evsafe.safety import SafetyFilterConfig
    from evsafe.training.config import ExperimentConfig
    from evsafe.training.evaluate import run_filter_config

    config = ExperimentConfig()
    assert run_filter_config(config, None) is None and run_filter_config(config, False) is None
    assert run_filter_config(config, True) == config.safety_filter.replace(enabled=True)
    voltage_first = run_filter_config(config, SafetyFilterConfig(protect_demand=False))
    assert voltage_first.enabled and not voltage_first.protect_demand
