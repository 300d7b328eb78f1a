"""Residual control (``evsafe.envs.ResidualAction``, ``train.base``): the untrained residual policy is
its base to the cent, corrections never leave reachable demand unmet, and bad input is refused.

Days are hand-built with 24 one-hour steps and two stations, so that the MPC base plans in a
fraction of a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from evsafe.baselines import mpc, rule_based, uncontrolled
from evsafe.data import Scenario
from evsafe.data.scenario_set import ScenarioSet
from evsafe.envs import BaseActionCache, EVChargingGridEnv, ResidualAction
from evsafe.evaluation import evaluate
from evsafe.training.config import ExperimentConfig, with_overrides
from evsafe.training.run import build_model
from tests.helpers import HOURLY_STATIONS, hourly_day

N, DT = 24, 1.0
STATIONS = HOURLY_STATIONS
HOURS = np.arange(N)
BUY = np.where((HOURS >= 17) & (HOURS < 21), 0.40, np.where((HOURS >= 9) & (HOURS < 17), 0.22, 0.15))
POWER_ENV = dict(action_mode="power", action_granularity="charger", trading="agent", observation="extended",
                 voltage_model="ac")


def _day(name: str, rows, sell_level: float = 0.05, load: float = 0.5) -> Scenario:
    return hourly_day(name, rows, BUY, np.full(N, sell_level) + 0.03 * np.cos(HOURS / N * 2 * np.pi), load)


# every target is reachable at full power during the stay (feasible days)
ROWS_A = [(0, 0, 1, 9, 20.0, 40.0), (0, 1, 6, 20, 15.0, 45.0), (0, 2, 3, 15, 10.0, 35.0),
          (1, 0, 12, 24, 25.0, 50.0), (1, 1, 2, 22, 20.0, 50.0)]
ROWS_B = [(0, 0, 0, 12, 30.0, 50.0), (0, 1, 8, 18, 10.0, 30.0), (0, 2, 14, 24, 20.0, 44.0),
          (1, 0, 4, 16, 15.0, 40.0), (1, 1, 10, 23, 12.0, 35.0)]
TRAIN = (_day("train-a", ROWS_B, sell_level=0.03, load=0.45), _day("train-b", ROWS_A, sell_level=0.07, load=0.55))
TEST = (_day("test-a", ROWS_A), _day("test-b", ROWS_B, sell_level=0.06, load=0.6))


def _scenarios() -> ScenarioSet:
    return ScenarioSet(train=TRAIN, test=TEST, stations=STATIONS, dt_h=DT, source="hand-built")


def _power_env(scenarios=None) -> EVChargingGridEnv:
    return EVChargingGridEnv(scenarios=scenarios or _scenarios(), **POWER_ENV)


def _config(algo: str, base: str) -> ExperimentConfig:
    return with_overrides(ExperimentConfig(), algo=algo, train={"base": base},
                          algo_params={"sacl": {"cost_limit": 1.0, "cost_limit_fraction": None}})


@pytest.mark.parametrize("algo, base_mode", [("sacl", "shadow"), ("sac", "shadow"), ("ddpg", "shadow"), ("sac", "live")])
def test_untrained_residual_policy_is_its_base_to_the_cent(algo, base_mode):
    scenarios = _scenarios()
    reference = evaluate(mpc(), env=_power_env(scenarios)).days
    env = ResidualAction(_power_env(scenarios), mpc(), base_mode=base_mode)
    model = build_model(_config(algo, "mpc"), env, tensorboard_log=None)
    residual = evaluate(model, env=env).days
    assert len(residual) == 2
    np.testing.assert_allclose(residual["cost_aud"], reference["cost_aud"], rtol=0, atol=0.005)
    np.testing.assert_array_equal(residual["vvn"], reference["vvn"])
    assert reference["cost_aud"].sum() > 1.0  # the base does charge


def _random_base(seed: int):
    rng = np.random.default_rng(seed)

    class RandomBase:
        def begin_day(self, env):
            self.n = env.n_chargers + env.n_stations

        def act(self, obs):
            return rng.uniform(-1.0, 1.0, self.n)

    return RandomBase()


@pytest.mark.parametrize("seed", range(6))
def test_random_corrections_never_leave_reachable_demand_unmet(seed):
    # any base (here one that plays random powers, V2G included) and any corrections: every EV of
    # the two feasible days leaves with its target
    rng = np.random.default_rng(100 + seed)
    env = ResidualAction(_power_env(), _random_base(seed), base_mode="live")
    days = evaluate(lambda obs: rng.uniform(-1.0, 1.0, env.action_space.shape), env=env).days
    assert days["unfinished_kwh"].max() <= 1e-9
    # the same random base played unwrapped does leave demand unmet (so the check can fail)
    bare = evaluate(_random_base(seed), env=_power_env()).days
    assert bare["unfinished_kwh"].sum() > 1.0


def test_corrections_reach_both_ends_of_the_deadline_interval():
    env = ResidualAction(_power_env(), uncontrolled(), base_mode="live")
    obs, _ = env.reset(options={"split": "test", "day": 1})
    inner = env.unwrapped
    # step 0: EV (0, 0) with 20 kWh to go and 12 steps left: +1 charges at 22 kW (full rating),
    # -1 goes down to the least charging that still reaches the target, here 0 kW (no V2G is added
    # to a base that does not discharge)
    up, _ = env.residual_powers(np.ones(2))
    down, _ = env.residual_powers(-np.ones(2))
    assert inner.charger_request(up).p_kw[0] == pytest.approx(22.0)
    assert inner.charger_request(down).p_kw[0] == pytest.approx(0.0)
    half = ResidualAction(_power_env(), uncontrolled(), base_mode="live", scale=0.5)
    half.reset(options={"split": "test", "day": 1})
    assert half.unwrapped.charger_request(half.residual_powers(-np.ones(2))[0]).p_kw[0] == pytest.approx(11.0)
    # -1 at every step: each EV gives back all it can and still leaves with its target; where it
    # must charge (no slack left) it charges at least that
    obs, _ = env.reset(options={"split": "test", "day": 1})
    bound_steps, done = 0, False
    while not done:
        must = inner.deadline_floor_kw()
        down, _ = env.residual_powers(-np.ones(2))
        p = inner.charger_request(down).p_kw
        assert np.all(p[must > 0] >= must[must > 0] - 1e-9)
        bound_steps += int(np.any(must > 0))
        obs, _, done, _, info = env.step(-np.ones(2))
        assert info["unmet_kwh"] <= 1e-9
    assert bound_steps > 0


def test_observation_gains_the_base_power_per_station():
    env = ResidualAction(_power_env(), uncontrolled(), base_mode="shadow")
    obs, _ = env.reset(options={"split": "test", "day": 0})
    block = env.obs_slices["base_action"]
    assert obs.shape == env.observation_space.shape and block.stop == obs.shape[0]
    obs, *_ = env.step(np.zeros(2))  # step 1: EV (0, 0) charges at full power under uncontrolled
    assert obs[block][0] == pytest.approx(22.0 / 66.0, abs=1e-6)
    assert obs[block][1] == 0.0  # station 1's first EV arrives at step 2
    assert env.observation_space.contains(obs)


def test_shadow_actions_are_cached_and_shared():
    cache = BaseActionCache()
    a = ResidualAction(_power_env(), rule_based(), cache=cache)
    b = ResidualAction(_power_env(), rule_based(), cache=cache)
    a.reset(options={"split": "test", "day": 0})
    assert len(cache) == 1
    b.reset(options={"split": "test", "day": 0})
    assert len(cache) == 1
    b.reset(options={"split": "test", "day": 1})
    assert len(cache) == 2


def test_shadow_cache_on_disk_is_read_back(tmp_path):
    first = BaseActionCache(tmp_path)
    ResidualAction(_power_env(), rule_based(), cache=first).reset(options={"split": "test", "day": 0})
    files = list(tmp_path.glob("*.npy"))
    assert len(files) == 1
    second = BaseActionCache(tmp_path)
    env = ResidualAction(_power_env(), rule_based(), cache=second)
    env.reset(options={"split": "test", "day": 0})
    key = files[0].stem
    np.testing.assert_array_equal(second.get(key), first.get(key))


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="power actions"):
        ResidualAction(EVChargingGridEnv(scenarios=_scenarios(), action_mode="deadline_g2v",
                                         action_granularity="station", trading="greedy"), uncontrolled())
    with pytest.raises(ValueError, match="base_mode"):
        ResidualAction(_power_env(), uncontrolled(), base_mode="later")
    with pytest.raises(ValueError, match="begin_day"):
        ResidualAction(_power_env(), object())
    env = ResidualAction(_power_env(), uncontrolled())
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(2))
    env.reset(options={"split": "test", "day": 0})
    with pytest.raises(ValueError, match="non-finite values at indices \\[1\\]"):
        env.step(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="2 entries"):
        env.step(np.zeros(3))
    _, _, _, _, info = env.step(np.array([3.0, 0.0]))
    assert info["residual_action_clipped"] == pytest.approx(2.0)


def test_config_checks_the_base_keys():
    with pytest.raises(ValueError, match="train.base must be one of"):
        with_overrides(ExperimentConfig(), train={"base": "oracle"})
    with pytest.raises(ValueError, match="train.base_mode must be one of"):
        with_overrides(ExperimentConfig(), train={"base": "mpc", "base_mode": "ghost"})
    with pytest.raises(ValueError, match="'batched' does not step a residual learner"):
        with_overrides(ExperimentConfig(), train={"base": "mpc", "vec_env": "batched"})


def test_actor_warmup_holds_the_actor_while_the_critic_learns():
    import torch as th
    from stable_baselines3 import SAC

    from evsafe.algos.callbacks import ActorWarmup
    from evsafe.algos.toy_cmdp import TradeoffCMDP

    model = SAC("MlpPolicy", TradeoffCMDP(episode_length=10), seed=0, learning_starts=20, batch_size=16,
                policy_kwargs={"net_arch": [16, 16]}, device="cpu")
    start = {k: v.clone() for k, v in model.actor.state_dict().items()}
    critic_start = {k: v.clone() for k, v in model.critic.state_dict().items()}
    model.learn(60, callback=ActorWarmup(80))
    assert all(th.equal(start[k], v) for k, v in model.actor.state_dict().items())  # held
    assert not all(th.equal(critic_start[k], v) for k, v in model.critic.state_dict().items())  # learning
    model.learn(60, callback=ActorWarmup(80), reset_num_timesteps=False)
    assert not all(th.equal(start[k], v) for k, v in model.actor.state_dict().items())  # released after 80 steps
    with pytest.raises(ValueError, match="timesteps must be an int >= 0"):
        ActorWarmup(-1)


def test_fill_base_cache_plays_every_day_a_run_reads(tmp_path):
    from evsafe.training.builders import build_scenarios
    from evsafe.training.run import fill_base_cache

    config = with_overrides(ExperimentConfig(), preset="paper", data={"n_days": 5, "validation_days": 1},
                            train={"base": "rule_based", "base_cache_dir": str(tmp_path)})
    carved, full = build_scenarios(config), build_scenarios(config, carve=False)
    expected = len(carved.days("train")) + len(carved.days("test")) + len(full.days("test"))
    assert fill_base_cache(config, shard=0, n_shards=2) + fill_base_cache(config, shard=1, n_shards=2) == expected
    assert len(list(tmp_path.glob("*.npy"))) == expected
    assert fill_base_cache(config) == expected  # a second pass finds them all
    with pytest.raises(ValueError, match="needs train.base set"):
        fill_base_cache(ExperimentConfig())


def test_store_coordinate_inverts_the_store_mapping():
    from evsafe.envs import physics

    rng = np.random.default_rng(3)
    v2g, must = -rng.uniform(0, 11, 200), rng.uniform(0, 5, 200)
    fast = must + rng.uniform(0, 6, 200)
    full = fast + rng.uniform(0, 11, 200)
    a = rng.uniform(-1, 1, 200)
    p = physics.store_power_kw(a, v2g, must, fast, full)
    np.testing.assert_allclose(physics.store_coordinate(p, v2g, must, fast, full), a, atol=1e-12)
    # the anchors themselves, and a power beyond the ends maps to the nearer end
    np.testing.assert_array_equal(physics.store_coordinate(np.stack([v2g, must, fast, full]), v2g, must, fast, full),
                                  np.repeat([[-1.0], [-0.5], [0.0], [1.0]], 200, axis=1))
    assert physics.store_coordinate(np.array([99.0]), v2g[:1], must[:1], fast[:1], full[:1])[0] == 1.0


# ------------------------------------------------------------------ the second route: the learner tunes the MPC

@pytest.mark.parametrize("algo", ["sacl", "sac", "ddpg"])
def test_untrained_mpc_tuning_policy_is_the_mpc_to_the_cent(algo):
    from evsafe.baselines.mpc_tuning import MPCTuning

    scenarios = _scenarios()
    reference = evaluate(mpc(), env=_power_env(scenarios)).days
    env = MPCTuning(_power_env(scenarios))
    config = with_overrides(_config(algo, "mpc"), train={"base_route": "mpc_tuning"})
    tuned = evaluate(build_model(config, env, tensorboard_log=None), env=env).days
    np.testing.assert_allclose(tuned["cost_aud"], reference["cost_aud"], rtol=0, atol=0.005)
    np.testing.assert_array_equal(tuned["vvn"], reference["vvn"])


def test_mpc_tuning_sets_the_margin_and_the_buy_price_correction():
    from evsafe.baselines.mpc_tuning import MPCTuning

    env = MPCTuning(_power_env(), max_margin_pu=0.01, max_price_bias_aud_per_kwh=0.05)
    assert env.parameters(np.array([0.5, -0.4])) == pytest.approx((0.005, -0.02))
    assert env.parameters(np.array([-1.0, 0.0])) == (0.0, 0.0)  # a_0 <= 0: the MPC's own margin
    env.reset(seed=0, options={"split": "test", "day": 0})
    _, _, _, _, info = env.step(np.array([1.5, 0.2], dtype=np.float32))  # outside the box: clipped, reported
    assert info["mpc_margin_pu"] == pytest.approx(0.01) and info["mpc_buy_bias_aud_per_kwh"] == pytest.approx(0.01)
    assert info["tuning_action_clipped"] == pytest.approx(0.5)
    # the full margin keeps the MPC further from the limits: no more violations, at a cost
    tight = evaluate(lambda obs: np.array([1.0, 0.0], dtype=np.float32), env=MPCTuning(_power_env())).totals
    own = evaluate(mpc(), env=_power_env()).totals
    assert tight["vvn"] <= own["vvn"] and tight["cost_aud"] >= own["cost_aud"] - 1e-6
    assert tight["unfinished_kwh"] <= 1e-6
    with pytest.raises(ValueError, match="2 finite numbers"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="max_margin_pu"):
        MPCTuning(_power_env(), max_margin_pu=0.2)
    with pytest.raises(ValueError, match="needs train.base 'mpc'"):
        with_overrides(ExperimentConfig(), train={"base": "rule_based", "base_route": "mpc_tuning"})
    with pytest.raises(ValueError, match="train.base_route must be one of"):
        with_overrides(ExperimentConfig(), train={"base": "mpc", "base_route": "tune"})
