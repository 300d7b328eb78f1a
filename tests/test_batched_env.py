"""BatchedEVChargingGrid (evsafe.envs.batched) against K independent EVChargingGridEnvs stepped
the way SB3's DummyVecEnv steps them: same seeds, same actions, same transitions (to 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.envs import BatchedEVChargingGrid, EVChargingGridEnv

TRAINING = {"action_mode": "deadline_g2v", "action_granularity": "station", "trading": "greedy",
            "observation": "extended"}
PAPER = {"action_mode": "power", "action_granularity": "charger", "trading": "agent", "observation": "paper"}


def _compare(n_envs, n_steps, seed=3, action_scale=1.0, **config):
    batched = BatchedEVChargingGrid(n_envs, n_days=5, **config)
    refs = [EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network)
            for _ in range(n_envs)]  # the same config, days and network, built independently
    batched.seed(seed)
    obs = batched.reset()
    ref_obs = np.stack([env.reset(seed=seed + k)[0] for k, env in enumerate(refs)])
    np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=1e-6)
    assert obs.dtype == np.float32 and obs.shape == (n_envs, *batched.observation_space.shape)
    rng = np.random.default_rng(seed)
    n_done = 0
    for _ in range(n_steps):
        actions = rng.uniform(-action_scale, action_scale, size=(n_envs, batched.action_space.shape[0]))
        obs, rewards, dones, infos = batched.step(actions)
        for k, env in enumerate(refs):
            o, r, term, trunc, info = env.step(actions[k])
            assert dones[k] == term and not trunc
            assert abs(rewards[k] - r) < 1e-9
            assert set(infos[k]) - {"terminal_observation", "TimeLimit.truncated"} == set(info)
            for key, value in info.items():
                np.testing.assert_allclose(infos[k][key], value, rtol=0, atol=1e-9, err_msg=key)
            if term:
                n_done += 1
                np.testing.assert_allclose(infos[k]["terminal_observation"], o, rtol=0, atol=1e-6)
                assert infos[k]["TimeLimit.truncated"] is False
                o, _ = env.reset()
            np.testing.assert_allclose(obs[k], o, rtol=0, atol=1e-6)
    return n_done


def test_training_formulation_matches_independent_envs_across_auto_reset():
    assert _compare(3, 96 + 20, **TRAINING) == 3  # every sub-env finished a day and auto-reset


def test_paper_formulation_with_clipped_actions():
    _compare(2, 60, action_scale=1.3, **PAPER)


def test_ac_per_env():
    _compare(2, 12, voltage_model="ac", **TRAINING)


@pytest.mark.parametrize("base_load", ["auto", "mix"])  # auto: each load's own SimBench profile
def test_simbench_network_with_station_rule(base_load):
    _compare(2, 24, network="1-MV-rural--0-sw", base_load=base_load,
             stations={"n_stations": 8, "chargers_per_station": 3, "placement": "spread"}, **TRAINING)


def test_network_base_load_under_ac():
    _compare(2, 8, network="1-MV-rural--0-sw", voltage_model="ac", base_load="network",
             stations={"n_stations": 4, "chargers_per_station": 2, "placement": "weakest"}, **TRAINING)


def test_options_and_sb3_api():
    env = BatchedEVChargingGrid(2, n_days=5, **TRAINING)
    env.set_options({"split": "test", "day": 0})
    env.reset()
    assert env.split == ["test", "test"] and env.day_index.tolist() == [0, 0]
    assert env.reset_infos[0]["split"] == "test"
    assert env.get_attr("n_stations") == [4, 4] and env.env_is_wrapped(object) == [False, False]
    assert env.load_days("train") == len(env.scenarios.train)  # every train day's tables, once
    assert {key for key in env._slot_of if key[0] == "train"} == {("train", d) for d in range(len(env.scenarios.train))}
    with pytest.raises(ValueError, match="actions must have shape"):
        env.step(np.zeros((2, 99)))
    with pytest.raises(ValueError, match="n_envs must be a positive integer"):
        BatchedEVChargingGrid(0)


@pytest.mark.parametrize("algo", ["sac", "sacl"])
def test_training_stack_matches_make_training_env(algo):
    from evsafe.envs.batched import make_batched_training_env
    from evsafe.training.config import ExperimentConfig, with_overrides
    from evsafe.training.run import make_training_env

    config = with_overrides(ExperimentConfig(), algo=algo, env={"voltage_model": "lindistflow"},
                            data={"n_days": 5}, train={"n_envs": 2})
    scenarios = EVChargingGridEnv(config.env, n_days=5).scenarios
    batched, dummy = make_batched_training_env(config, scenarios), make_training_env(config, scenarios)
    batched.seed(5)
    dummy.seed(5)
    np.testing.assert_allclose(batched.reset(), dummy.reset(), atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(100):  # across the end of the first day (96 steps)
        actions = rng.uniform(-1, 1, size=(2, batched.action_space.shape[0]))
        obs, rew, done, infos = batched.step(actions)
        obs_d, rew_d, done_d, infos_d = dummy.step(actions)
        np.testing.assert_allclose(obs, obs_d, atol=1e-6)
        np.testing.assert_allclose(rew, rew_d, rtol=1e-6, atol=1e-6)  # DummyVecEnv keeps float32
        assert (done == done_d).all()
        for a, b in zip(infos, infos_d, strict=True):
            assert set(a) == set(b)
            for key in ("raw_reward", "energy_credit_aud", "cost"):
                if key in b:
                    assert abs(a[key] - b[key]) < 1e-9
            if "episode" in b:
                assert abs(a["episode"]["r"] - b["episode"]["r"]) < 1e-3 and a["episode"]["l"] == b["episode"]["l"]


def test_sub_envs_at_different_steps():
    """Sub-envs out of step with each other (one reset mid-day) use the gathered-index path."""
    batched = BatchedEVChargingGrid(3, n_days=5, **TRAINING)
    refs = [EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network) for _ in range(3)]
    batched.seed(1)
    batched.reset()
    for k, env in enumerate(refs):
        env.reset(seed=1 + k)
    rng = np.random.default_rng(1)
    for step in range(40):
        if step == 10:  # sub-env 1 starts a test day now; the others go on
            batched._reset_one(1, 99, {"split": "test", "day": 0})
            refs[1].reset(seed=99, options={"split": "test", "day": 0})
        actions = rng.uniform(-1, 1, size=(3, batched.action_space.shape[0]))
        obs, rewards, _, infos = batched.step(actions)
        for k, env in enumerate(refs):
            o, r, _, _, info = env.step(actions[k])
            assert abs(rewards[k] - r) < 1e-9
            np.testing.assert_allclose(obs[k], o, atol=1e-6)
            np.testing.assert_allclose(infos[k]["voltages"], info["voltages"], atol=1e-9)
    assert batched.t.tolist() == [40, 30, 40]


def test_pairwise_sum_is_numpys_summation_order():
    """The kernels' sums over chargers / stations / buses equal ``ndarray.sum`` bit for bit (the
    reference is numpy itself), for every length up to 300 and for long runs."""
    from evsafe.envs.batched_kernels import pairwise_sum

    rng = np.random.default_rng(0)
    for n in [*range(301), 500, 1024, 1031, 5000, 100_001]:
        x = rng.standard_normal(n + 3) * 10.0 ** rng.uniform(-6, 6, n + 3)  # wide magnitudes: order matters
        assert pairwise_sum(x, 2, n) == x[2:2 + n].sum(), n
    for n in (0, 1, 3, 8, 130):  # all -0.0: numpy's sum is +0.0 (it adds the run to +0.0)
        assert not np.signbit(pairwise_sum(np.full(n, -0.0), 0, n))
    x = rng.standard_normal(1000)
    assert pairwise_sum(x, 0, 1000) != sum(x.tolist())  # a left-to-right sum rounds differently here


def test_bit_identical_to_independent_envs_over_many_days():
    """Ten sub-envs on ten different days (the day stacks grow past their first 8 slots), the
    training formulation, across the end of the day: what the compiled charger kernel computes
    (powers, energies, degradation, unmet demand) and every observation entry but the voltages
    equal independent envs' to the last bit, not just to 1e-9. The station sums and the voltages
    come from BLAS products of another shape than the single env's (``(K, n_ch) @ S^T`` against
    ``S @ p``, ``(K, 2 n_bus) @ M^T`` against ``M @ [p; q]``), so they, the energy cost, the
    reward and the safety cost agree to rounding (1e-12)."""
    batched = BatchedEVChargingGrid(10, n_days=14, **TRAINING)
    refs = [EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network)
            for _ in range(10)]
    assert len(batched.scenarios.train) >= 10
    batched._options = [{"split": "train", "day": k} for k in range(10)]  # as set_options, one per sub-env
    batched.seed(11)
    obs = batched.reset()
    ref_obs = [env.reset(seed=11 + k, options={"split": "train", "day": k})[0] for k, env in enumerate(refs)]
    np.testing.assert_allclose(obs, np.stack(ref_obs), rtol=0, atol=1e-6)
    assert len(batched._slot_of) == 10 and len(batched._stacks["buy"]) == 16
    v_entries = np.arange(batched.observation_space.shape[0])[batched.obs_slices["voltages"]]

    def bits(x):
        return np.ascontiguousarray(x).tobytes()

    rng = np.random.default_rng(11)
    for _ in range(100):
        actions = rng.uniform(-1, 1, size=(10, batched.action_space.shape[0]))
        obs, rewards, dones, infos = batched.step(actions)
        for k, env in enumerate(refs):
            o, r, term, _, info = env.step(actions[k])
            for key in ("degradation_cost", "unmet_kwh", "deadline_shift_kw", "clipped_kw", "charger_kw",
                        "ev_energy_kwh", "battery_delta_kwh", "clipped_kw_per_charger"):
                assert bits(infos[k][key]) == bits(info[key]), key  # signs of zeros included
            assert abs(rewards[k] - r) < 1e-12
            for key in ("energy_cost", "ev_kw", "grid_import_kw", "station_cost_aud", "voltages", "cost", "vva"):
                np.testing.assert_allclose(infos[k][key], info[key], rtol=0, atol=1e-12, err_msg=key)
            if term:
                assert bits(np.delete(infos[k]["terminal_observation"], v_entries)) == bits(np.delete(o, v_entries))
                o, _ = env.reset()
            assert bits(np.delete(obs[k], v_entries)) == bits(np.delete(o, v_entries))
            np.testing.assert_allclose(obs[k][v_entries], o[v_entries], rtol=0, atol=1e-6)


def test_step_info_is_indistinguishable_from_the_eager_dict():
    """StepInfo adds its array entries on first use; every way of looking at it sees the dict the
    single env builds (same keys in the same order, same values), and copies are plain dicts."""
    import copy
    import pickle

    from evsafe.envs.batched import StepInfo

    batched = BatchedEVChargingGrid(2, n_days=5, **TRAINING)
    ref = EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network)
    batched.seed(4)
    batched.reset()
    ref.reset(seed=4)
    actions = np.random.default_rng(4).uniform(-1, 1, size=(2, batched.action_space.shape[0]))
    info_ref = ref.step(actions[0])[4]
    eager = {**info_ref, "TimeLimit.truncated": False}

    def fresh():
        batched.seed(4)
        batched.reset()
        info = batched.step(actions)[3][0]
        assert isinstance(info, StepInfo) and info._batch is not None  # nothing added yet
        assert dict.__len__(info) == 2  # cost and TimeLimit.truncated only
        return info

    def same(a, b):
        assert list(a) == list(b)
        for key in b:
            np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)

    info = fresh()
    assert info["cost"] == eager["cost"] and info.get("TimeLimit.truncated") is False
    assert info.get("is_success") is None and "voltages" in info and info._batch is not None  # nothing added
    np.testing.assert_allclose(info["voltages"], eager["voltages"], atol=1e-12)  # first lazy entry used
    assert info._batch is None and list(info) == list(eager) and len(info) == len(eager)
    info = fresh()
    assert info["vvn"] == eager["vvn"] and type(info["vvn"]) is type(eager["vvn"]) is int  # python numbers
    assert type(info["step"]) is int and type(info["energy_cost"]) is float
    for view in (lambda i: dict(i), lambda i: {**i}, lambda i: i.copy(), lambda i: dict(i.items()),
                 lambda i: copy.copy(i), lambda i: copy.deepcopy(i), lambda i: pickle.loads(pickle.dumps(i))):
        info = fresh()
        plain = view(info)
        assert type(plain) is dict
        same(plain, eager)
    info = fresh()
    assert info.get("charger_kw") is not None and info.get("nope", 3) == 3
    info = fresh()
    info["terminal_observation"] = "x"  # a new key before the arrays: kept, after them
    assert list(info)[-1] == "terminal_observation" and list(info)[:-1] == list(eager)
    info = fresh()
    info["voltages"] = "replaced"  # writing a lazy key adds the arrays first, then overwrites
    assert info["voltages"] == "replaced" and info.pop("charger_kw") is not None and "charger_kw" not in info
    a = fresh()
    assert a != {"cost": a["cost"]} and not (a == {}) and a._batch is None  # == sees every key
    with pytest.raises(KeyError):
        fresh()["nope"]
    assert type(StepInfo.fromkeys(["a"])) is dict and StepInfo({"a": 1}) == {"a": 1}
    plain = StepInfo({"a": 1})  # made directly: a plain dict with nothing to add
    assert len(plain) == 1 and list(plain) == ["a"] and "voltages" not in plain and plain.get("cost") is None


def test_power_mode_zero_actions_keep_numpys_signed_zeros():
    """The paper's mapping with all-zero actions: np.maximum / np.minimum return their second
    argument on a tie, so connected chargers draw +0.0 kW in the single env; the kernels' min /
    max must do the same (Python's would give -0.0)."""
    batched = BatchedEVChargingGrid(1, n_days=5, **PAPER)
    ref = EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network)
    batched.seed(2)
    batched.reset()
    ref.reset(seed=2)
    for _ in range(60):
        info = batched.step(np.zeros((1, batched.action_space.shape[0])))[3][0]
        info_ref = ref.step(np.zeros(batched.action_space.shape[0]))[4]
        for key in ("charger_kw", "battery_delta_kwh", "ev_energy_kwh", "clipped_kw_per_charger"):
            assert np.signbit(info[key]).tolist() == np.signbit(info_ref[key]).tolist(), key


def test_reset_does_not_change_the_infos_already_returned():
    """A manual reset() after a step writes the new day's voltages into a copy: the infos the
    step returned (filled or not) keep that step's voltages."""
    batched = BatchedEVChargingGrid(2, n_days=5, **TRAINING)
    batched.seed(0)
    batched.reset()
    infos = batched.step(np.full((2, batched.action_space.shape[0]), 0.5))[3]
    kept = infos[0]["voltages"].copy()  # fills infos[0]; infos[1] stays lazy
    lazy = infos[1]
    expected = batched.voltages_pu[1].copy()
    batched.reset()
    np.testing.assert_array_equal(infos[0]["voltages"], kept)
    np.testing.assert_array_equal(lazy["voltages"], expected)


def test_station_spec_refuses_a_charger_that_cannot_charge():
    from evsafe.grid.stations import StationSpec

    with pytest.raises(ValueError, match="charge_kw must be > 0"):
        StationSpec(bus=8, charge_kw=0.0)
    StationSpec(bus=8, discharge_kw=0.0)  # no V2G is fine


def test_active_chargers_lists():
    from evsafe.envs.batched_kernels import active_chargers

    mask = np.array([[False, True, False, True], [False, False, False, False], [True, True, True, True]])
    n, idx = active_chargers(mask)
    assert n.tolist() == [2, 0, 4]
    assert idx[0, :2].tolist() == [1, 3] and idx[2].tolist() == [0, 1, 2, 3]
    assert idx.dtype == np.int32 and n.dtype == np.int64


@pytest.mark.parametrize("config", [TRAINING, PAPER, {**TRAINING, "action_mode": "deadline",
                                                       "action_granularity": "charger", "observation": "paper"}])
def test_kernels_skip_only_what_is_zero(config):
    """The kernels compute only the chargers with an EV (or one arriving next); the others' outputs
    are zero-filled. Against the same kernels run over every charger (the dense path: ``over``
    set, all chargers listed as connected), every output and observation entry is the same to the
    last bit, signs of zeros included, over two days of random actions in [-1, 1]."""
    from evsafe.envs import batched_kernels as kernels

    env = BatchedEVChargingGrid(4, n_days=5, preset="stressed", **config)
    env.seed(4)
    env.reset()
    st, cfg, k_envs, n_ch = env._stacks, env.config, env.num_envs, env.n_chargers
    every_n = np.full_like(st["connected_n"], n_ch)
    every_idx = np.broadcast_to(np.arange(n_ch, dtype=np.int32), st["connected_idx"].shape).copy()
    rng = np.random.default_rng(4)
    n_skipped = 0
    for _ in range(2 * env.n_steps):
        a = rng.uniform(-1, 1, size=(k_envs, env.action_space.shape[0]))
        results = []
        for over in (np.zeros(k_envs, dtype=bool), np.ones(k_envs, dtype=bool)):
            outs = [np.full((k_envs, n_ch), np.nan) for _ in range(5)] + [np.full((k_envs, 4), np.nan)]
            kernels.charger_step(a, env._action_col, env._mode, over, env.slot, env.t, env.energy_kwh,
                                 st["connected"], st["e_min_kwh"], st["e_max_kwh"], st["eta_ch"], st["eta_dis"],
                                 st["e_target_kwh"], st["capacity_kwh"], st["departing"], st["departure_step"],
                                 st["arriving"], st["e_arrival_kwh"], st["active_n"], st["active_idx"],
                                 env._charge_kw, env._discharge_kw, env.dt_h, cfg.kappa_batt * 0.5, cfg.cycle_life,
                                 *outs)
            results.append([x.tobytes() for x in outs])
        assert results[0] == results[1]
        sparse = env._observations(env._rows)
        ext = (st["steps_left"], st["inv_full_step_kwh"]) if env._extended else (st["inv_capacity"],) * 2
        dense = np.full_like(sparse, np.nan)
        kernels.observations(env._rows, env.slot, env.t, env.energy_kwh, env.voltages_pu, st["static_obs"],
                             st["e_target_kwh"], st["inv_capacity"], *ext, every_n, every_idx, env._er_start,
                             env._v_start, env._v_mid, env._v_half_inv, env._extended, env._ext_start,
                             1.0 / env.n_steps, dense)
        assert sparse.tobytes() == dense.tobytes()
        n_skipped += int((n_ch - st["active_n"][env.slot, env.t]).sum())
        env.step(a)
    assert n_skipped > 0.5 * 2 * env.n_steps * k_envs * n_ch  # most charger-steps had nothing to compute


# --- every supported formulation x reward shaping, against the single env ---------------------

from itertools import product  # noqa: E402

from evsafe.algos import CostPenaltyReward  # noqa: E402
from evsafe.envs.batched import BatchedRewardShaping  # noqa: E402
from evsafe.envs.batched_kernels import ACTION_MODE_CODES  # noqa: E402
from evsafe.envs.ev_charging_grid import ACTION_GRANULARITIES, OBSERVATIONS, TRADING_MODES  # noqa: E402
from evsafe.envs.wrappers import EnergyCreditReward  # noqa: E402

#: reward shaping of the training env: (energy credit AUD/kWh or None, cost penalty mu or None)
SHAPINGS = {"none": (None, None), "credit": (0.26, None), "penalty": (None, 10.0), "credit+penalty": (0.26, 10.0)}
FORMULATIONS = list(product(ACTION_MODE_CODES, ACTION_GRANULARITIES, TRADING_MODES, OBSERVATIONS))


def _shaped_single(env, price, mu):
    """The single env behind the wrappers ``evsafe.training.run.make_env`` puts on it, in its order."""
    if price is not None:
        env = EnergyCreditReward(env, price)
    if mu is not None:
        env = CostPenaltyReward(env, mu=mu)
    return env


@pytest.mark.parametrize("shaping", list(SHAPINGS))
@pytest.mark.parametrize(("mode", "granularity", "trading", "observation"), FORMULATIONS,
                         ids=["-".join(f) for f in FORMULATIONS])
def test_every_formulation_and_shaping_matches_the_single_env(mode, granularity, trading, observation, shaping):
    config = {"action_mode": mode, "action_granularity": granularity, "trading": trading, "observation": observation,
              "preset": "stressed"}
    price, mu = SHAPINGS[shaping]
    n_envs, seed = 2, 11
    batched = BatchedEVChargingGrid(n_envs, n_days=5, **config)
    venv = BatchedRewardShaping(batched, price, mu) if (price, mu) != (None, None) else batched
    refs = [_shaped_single(EVChargingGridEnv(batched.config, scenarios=batched.scenarios, network=batched.network),
                           price, mu) for _ in range(n_envs)]
    batched.seed(seed)
    obs = venv.reset()
    ref_obs = np.stack([env.reset(seed=seed + k)[0] for k, env in enumerate(refs)])
    np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=1e-6)
    rng = np.random.default_rng(seed)
    for step in range(40):
        scale = 1.4 if step % 3 == 0 else 1.0  # actions beyond [-1, 1] every third step (they are clipped)
        actions = rng.uniform(-scale, scale, size=(n_envs, batched.action_space.shape[0]))
        obs, rewards, _, infos = venv.step(actions)
        for k, env in enumerate(refs):
            o, r, _, _, info = env.step(actions[k])
            assert abs(rewards[k] - r) < 1e-9, (step, k)
            for key, value in info.items():
                np.testing.assert_allclose(infos[k][key], value, rtol=0, atol=1e-9, err_msg=f"{key} at step {step}")
            np.testing.assert_allclose(obs[k], o, rtol=0, atol=1e-6)
