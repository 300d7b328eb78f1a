"""CostPenaltyReward (penalty baseline for stock SB3) and CostEvalCallback (eval/mean_cost)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3 import DDPG, SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor

from evsafe.algos import CostEvalCallback, CostPenaltyReward, SACLagrangian, TradeoffCMDP

th.set_num_threads(1)


def test_penalty_reward_is_hand_computed_and_info_keeps_raw_values():
    env = CostPenaltyReward(TradeoffCMDP(10), mu=2.0)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.array([0.5], dtype=np.float32))
    # r = -(0.5 - 1)^2 = -0.25, c = 1.5, shaped = -0.25 - 2 * 1.5 = -3.25
    assert reward == pytest.approx(-3.25)
    assert info["raw_reward"] == pytest.approx(-0.25) and info["cost"] == pytest.approx(1.5)
    assert not terminated and not truncated


def test_penalty_reward_validates_mu_and_cost():
    with pytest.raises(ValueError, match="mu"):
        CostPenaltyReward(TradeoffCMDP(), mu=-1.0)
    with pytest.raises(ValueError, match="mu"):
        CostPenaltyReward(TradeoffCMDP(), mu=float("inf"))
    env = CostPenaltyReward(gym.make("Pendulum-v1"), mu=1.0)  # no info["cost"]
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"info\['cost'\] is missing"):
        env.step(np.zeros(1, dtype=np.float32))


def test_stock_ddpg_runs_unchanged_on_wrapped_env():
    env = CostPenaltyReward(TradeoffCMDP(10), mu=2.0)
    model = DDPG("MlpPolicy", env, learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")
    model.learn(150)
    buf = model.replay_buffer
    n = buf.pos
    a = buf.actions[:n, 0, 0].astype(np.float64)  # Box [-1, 1]: stored scaled actions equal env actions
    np.testing.assert_allclose(buf.rewards[:n, 0], -((a - 1) ** 2) - 2.0 * (a + 1), rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_stock_sac_with_penalty_mu_equal_lambda_star_reaches_constrained_optimum():
    # Per step, max_a -(a - 1)^2 - mu (a + 1) is at a = 1 - mu / 2: with mu = lambda* = 2 the penalty
    # method hits the constrained optimum a* = 0 of limit d = 10 (episode cost 10), cf. the SACL tests.
    env = CostPenaltyReward(TradeoffCMDP(10), mu=2.0)
    model = SAC(
        "MlpPolicy", env, learning_starts=200, batch_size=64, gamma=0.9, learning_rate=3e-3,
        policy_kwargs=dict(net_arch=[32, 32]), seed=0, device="cpu",
    ).learn(2000)
    obs = np.random.default_rng(0).uniform([-1, 0], [1, 1], size=(50, 2)).astype(np.float32)
    actions = model.predict(obs, deterministic=True)[0]
    assert abs(float(actions.mean())) < 0.15, float(actions.mean())


class CountingCost(gym.Wrapper):
    """Replaces the cost by 0.5 + t (t = step index): every 10-step episode costs exactly 50."""

    def reset(self, **kwargs):
        self.t = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, cost=0.5 + self.t)
        self.t += 1
        return obs, reward, terminated, truncated, info


@pytest.mark.parametrize("algo", ["SACLagrangian", "SAC"])
def test_cost_eval_callback_logs_mean_episode_cost(tmp_path, algo: str):
    eval_env = Monitor(CountingCost(TradeoffCMDP(10)))
    callback = CostEvalCallback(eval_env, eval_freq=100, n_eval_episodes=3, log_path=str(tmp_path))
    kwargs = dict(learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[16]), seed=0, device="cpu")
    if algo == "SAC":
        model = SAC("MlpPolicy", TradeoffCMDP(10), **kwargs)
    else:
        model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=10.0, **kwargs)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(200, callback=callback)
    # two evaluations of 3 episodes, each episode summing 0.5 + 1.5 + ... + 9.5 = 50
    assert callback.evaluations_costs == [[50.0] * 3, [50.0] * 3]
    log = pd.read_csv(tmp_path / "progress.csv")
    np.testing.assert_allclose(log["eval/mean_cost"].dropna().to_numpy(), [50.0, 50.0])
    assert callback.last_mean_cost == 50.0
    saved = np.load(tmp_path / "evaluations.npz")
    np.testing.assert_allclose(saved["costs"], 50.0)
    assert saved["costs"].shape == (2, 3)
