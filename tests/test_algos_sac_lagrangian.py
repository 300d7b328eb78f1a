"""SACLagrangian learns to respect an episode cost limit on TradeoffCMDP where stock SAC does not.

TradeoffCMDP (evsafe/algos/toy_cmdp.py): reward -(a - 1)^2, cost a + 1 per step, T = 10 steps.
Hand-computed references: unconstrained optimum a = 1 -> episode cost 2 T = 20; with limit d = 10 the
constrained optimum is a* = d / T - 1 = 0 with multiplier lambda* = 2 (1 - a*) = 2.

Each training run is 3000 env steps with [32, 32] networks (about 13 s on one core, measured).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from evsafe.algos import (
    BudgetAllocationCMDP,
    LagrangeConfig,
    LagrangeMultiplier,
    SACLagrangian,
    TradeoffCMDP,
)
from evsafe.algos.toy_cmdp import evaluate_deterministic

th.set_num_threads(1)

T = 10
TIGHT_LIMIT = 10.0  # cost per episode; the unconstrained policy pays about 2 T = 20
LAMBDA_STAR = 2.0  # analytic multiplier at the constrained optimum a* = 0
COMMON = dict(
    learning_starts=200,
    batch_size=64,
    gamma=0.9,
    learning_rate=3e-3,
    policy_kwargs=dict(net_arch=[32, 32]),
    seed=0,
    device="cpu",
)
STEPS = 3000


def evaluate_episode_cost(model, n_episodes: int = 5, seed: int = 123) -> float:
    """Mean undiscounted episode cost of the deterministic policy, by direct rollout."""
    env = TradeoffCMDP(T)
    totals = []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            total += info["cost"]
            done = terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


@pytest.fixture(scope="module")
def stock_sac_cost() -> float:
    model = SAC("MlpPolicy", TradeoffCMDP(T), **COMMON).learn(STEPS)
    return evaluate_episode_cost(model)


@pytest.mark.slow
def test_sac_lagrangian_meets_limit_where_stock_sac_does_not(stock_sac_cost: float):
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(T), cost_limit=TIGHT_LIMIT, **COMMON).learn(STEPS)
    sacl_cost = evaluate_episode_cost(model)
    # Stock SAC goes for a -> 1 (cost -> 20): well above the limit.
    assert stock_sac_cost > 1.5 * TIGHT_LIMIT, stock_sac_cost
    # Tolerance 20 %: with the default Adam dual step (lr 0.01 per gradient step) lambda oscillates
    # around lambda*; over seeds 0, 1, 2 the evaluated cost after 3000 steps was 7.9, 9.4, 11.7.
    assert sacl_cost <= 1.2 * TIGHT_LIMIT, sacl_cost
    assert model.lagrange_multiplier > 0.5  # rose from lambda_init = 0


@pytest.mark.slow
def test_pid_lagrangian_converges_to_analytic_multiplier(stock_sac_cost: float):
    model = SACLagrangian(
        "MlpPolicy", TradeoffCMDP(T), cost_limit=TIGHT_LIMIT, lambda_update="pid", pid_kp=0.05, pid_ki=0.002, **COMMON
    ).learn(STEPS)
    cost = evaluate_episode_cost(model)
    # PID damps the oscillation: cost within 10 % of d and lambda within 0.3 of lambda* = 2
    # (measured over seeds 0, 1, 2: cost 9.8, 10.0, 10.0; lambda 2.00, 1.99, 2.01).
    assert abs(cost - TIGHT_LIMIT) <= 0.1 * TIGHT_LIMIT, cost
    assert abs(model.lagrange_multiplier - LAMBDA_STAR) <= 0.3, model.lagrange_multiplier
    assert cost < stock_sac_cost


def test_critic_budget_for_days_that_end_terminated_matches_hand_computation():
    # EVChargingGridEnv: T = 96 steps of 15 min, each day ends with terminated=True (nothing bootstrapped).
    # A policy spending d / T per step has, from t = 0, the discounted cost sum_{t<96} 0.99^t d / 96
    # = 61.8953 d / 96 (sum_{t<96} 0.99^t = (1 - 0.99^96) / 0.01 = (1 - 0.381047) / 0.01 = 61.8953).
    env = TradeoffCMDP(T)
    model = SACLagrangian("MlpPolicy", env, cost_limit=5.0, gamma=0.99, constraint_estimate="critic", episode_length_steps=96)
    assert model.episode_end == "terminated"  # the default
    assert model.scaled_cost_limit == pytest.approx(5.0 * 61.8953 / 96, rel=1e-5)  # 3.22371
    assert model.scaled_cost_limit == pytest.approx(3.22371, rel=1e-5)
    # gamma_c overrides gamma: sum_{t<96} 0.9^t = (1 - 0.9^96) / 0.1 = (1 - 0.0000405) / 0.1 = 9.99960
    model = SACLagrangian("MlpPolicy", env, cost_limit=5.0, gamma_c=0.9, constraint_estimate="critic", episode_length_steps=96)
    assert model.scaled_cost_limit == pytest.approx(5.0 * 9.99960 / 96, rel=1e-5)
    # time-limit truncation is bootstrapped: the constant rate d / T continues forever, (d / T) / (1 - gamma)
    model = SACLagrangian("MlpPolicy", env, cost_limit=5.0, gamma=0.99, constraint_estimate="critic",
                          episode_length_steps=96, episode_end="truncated")
    assert model.scaled_cost_limit == pytest.approx(5.0 / 96 / 0.01)  # 5.20833
    # the episode estimate compares undiscounted episode sums with d itself
    assert SACLagrangian("MlpPolicy", env, cost_limit=5.0).scaled_cost_limit == 5.0


def test_critic_budget_warns_when_episodes_end_otherwise_than_declared():
    # TradeoffCMDP truncates after T steps; the default episode_end="terminated" contradicts it.
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(T), cost_limit=TIGHT_LIMIT, constraint_estimate="critic",
                          episode_length_steps=T, learning_starts=1000, seed=0, device="cpu")
    with pytest.warns(UserWarning, match="episode_end='terminated'"):
        model.learn(2 * T)
    # declared correctly, but with the wrong T
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(T), cost_limit=TIGHT_LIMIT, constraint_estimate="critic",
                          episode_length_steps=2 * T, episode_end="truncated", learning_starts=1000, seed=0, device="cpu")
    with pytest.warns(UserWarning, match="after 10 steps"):
        model.learn(2 * T)


@pytest.mark.slow
def test_critic_constraint_estimate_meets_limit():
    model = SACLagrangian(
        "MlpPolicy",
        TradeoffCMDP(T),
        cost_limit=TIGHT_LIMIT,
        constraint_estimate="critic",
        episode_length_steps=T,
        episode_end="truncated",  # TradeoffCMDP truncates (bootstrapped)
        **COMMON,
    )
    # (d / T) / (1 - gamma_c) = (10 / 10) / 0.1 = 10 discounted cost units
    assert model.scaled_cost_limit == pytest.approx(10.0)
    model.learn(STEPS)
    cost = evaluate_episode_cost(model)
    assert cost <= 1.2 * TIGHT_LIMIT, cost  # measured 9.0 (seed 0)
    assert model.lagrange_multiplier > 0.5


def test_loose_limit_lets_lambda_fall_to_zero_and_recovers_sac_behaviour():
    # d = 25 > 2 T: the constraint can never bind, so lambda must fall from 1 to 0 (projection).
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(T), cost_limit=25.0, lambda_init=1.0, **COMMON).learn(1500)
    assert model.lagrange_multiplier == 0.0
    assert evaluate_episode_cost(model) > 1.5 * TIGHT_LIMIT  # behaves like unconstrained SAC


def test_bad_constraint_settings_raise():
    env = TradeoffCMDP(T)
    with pytest.raises(ValueError, match="cost_limit"):
        SACLagrangian("MlpPolicy", env)
    with pytest.raises(ValueError, match="cost_limit"):
        SACLagrangian("MlpPolicy", env, cost_limit=-1.0)
    with pytest.raises(ValueError, match="episode_length_steps"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, constraint_estimate="critic")
    with pytest.raises(ValueError, match="constraint_estimate"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, constraint_estimate="batch")
    with pytest.raises(ValueError, match="lambda_update"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, lambda_update="adam")
    with pytest.raises(ValueError, match="lambda_lr"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, lambda_lr=0.0)
    with pytest.raises(ValueError, match="lambda_max"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, lambda_init=2.0, lambda_max=1.0)
    with pytest.raises(ValueError, match="episode_end"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, episode_end="timeout")
    with pytest.raises(ValueError, match="n_cost_critics"):
        SACLagrangian("MlpPolicy", env, cost_limit=1.0, policy_kwargs=dict(n_cost_critics=0))


# --------------------------------------------------------------------------- BudgetAllocationCMDP
# Where to spend a budget (BudgetAllocationCMDP, evsafe/algos/toy_cmdp.py): value v ~ U(0, 1) seen each
# step, reward v u, cost u in [0, 1]. Hand-computed optimum for d = 0.3 T: spend fully where v > q = 0.7,
# lambda* = q = 0.7, episode reward T (1 - q^2) / 2 = 0.255 T; spending evenly earns only d / 2 = 0.15 T.
BUDGET_T = 96  # the EV env's day length: a cost estimate that changes once per 96 steps
BUDGET_D = 0.3 * BUDGET_T
FAST = dict(learning_starts=200, batch_size=64, gamma=0.9, learning_rate=3e-3, ent_coef=0.001,
            policy_kwargs=dict(net_arch=[32, 32]), lambda_max=20.0, cost_window_episodes=1, seed=0, device="cpu")


def evaluate_budget_allocation(model, n_episodes: int = 50) -> tuple[float, float]:
    """Mean episode reward and cost of the deterministic policy on BudgetAllocationCMDP(BUDGET_T)."""
    return evaluate_deterministic(model, BudgetAllocationCMDP(BUDGET_T), n_episodes)


def test_budget_allocation_optimum_is_the_hand_computed_threshold_rule():
    reward_star, lambda_star = BudgetAllocationCMDP.optimum(BUDGET_D, BUDGET_T)
    assert lambda_star == pytest.approx(0.7) and reward_star == pytest.approx(0.255 * BUDGET_T)

    class Threshold:  # spend fully above the value q, nothing below
        def __init__(self, q: float):
            self.q = q

        def predict(self, obs, deterministic=True):
            return np.array([1.0 if obs[0] > self.q else -1.0], dtype=np.float32), None

    reward, cost = evaluate_budget_allocation(Threshold(lambda_star), n_episodes=200)
    assert cost == pytest.approx(BUDGET_D, rel=0.03) and reward == pytest.approx(reward_star, rel=0.03)
    _, always_cost = evaluate_budget_allocation(Threshold(-1.0), n_episodes=1)  # v > -1 always: u = 1
    assert always_cost == BUDGET_T


@pytest.mark.slow
def test_relative_dual_step_reaches_the_constrained_optimum_where_adam_oscillates():
    # Measured (4,000 steps, seeds 0-3, 100 evaluation episodes; docs/tuning.md): lambda_update="relative",
    # lr 1e-3 ended within 10 % of the optimum's reward and the limit in 3 of 4 seeds at T = 96 (seed 0:
    # -1.6 % / -1.9 %, lambda 0.690); Adam (the "gradient" rule, lr 1e-3, 5-episode window) in 1 of 4,
    # its lambda swinging between 0.45 and 0.89 (seed 0: -20.4 % / -23.5 %, lambda 0.774).
    reward_star, lambda_star = BudgetAllocationCMDP.optimum(BUDGET_D, BUDGET_T)
    model = SACLagrangian("MlpPolicy", BudgetAllocationCMDP(BUDGET_T), cost_limit=BUDGET_D, lambda_update="relative",
                          lambda_lr=1e-3, **FAST).learn(4000)
    reward, cost = evaluate_budget_allocation(model)
    assert abs(cost - BUDGET_D) <= 0.1 * BUDGET_D, cost
    assert reward >= 0.9 * reward_star, reward
    assert abs(model.lagrange_multiplier - lambda_star) <= 0.05, model.lagrange_multiplier


def test_relative_dual_step_is_the_hand_computed_projected_step():
    lag = LagrangeMultiplier(LagrangeConfig(lambda_init=0.5, lambda_lr=0.1, lambda_max=0.6, update="relative"))
    lag.update(constraint_estimate=6.0, cost_limit=4.0)  # 0.5 + 0.1 (6 - 4) / 4 = 0.55
    assert lag.value == pytest.approx(0.55)
    lag.update(constraint_estimate=12.0, cost_limit=4.0)  # 0.55 + 0.2 = 0.75, projected to lambda_max 0.6
    assert lag.value == pytest.approx(0.6)
    for _ in range(10):
        lag.update(constraint_estimate=0.0, cost_limit=4.0)  # - 0.1 per step, projected at 0
    assert lag.value == 0.0
    with pytest.raises(ValueError, match="must be > 0"):
        lag.update(constraint_estimate=1.0, cost_limit=0.0)
    with pytest.raises(ValueError, match='lambda_update="relative"'):
        SACLagrangian("MlpPolicy", BudgetAllocationCMDP(4), cost_limit=0.0, lambda_update="relative")
