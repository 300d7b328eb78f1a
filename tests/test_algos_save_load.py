"""SACLagrangian: save/load round trip, SAC's standard arguments, logger keys, multiplier rules."""

from __future__ import annotations

import glob
import inspect
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from evsafe.algos import (
    LagrangeConfig,
    LagrangeMultiplier,
    SACLagrangian,
    SACLagrangianPolicy,
    TradeoffCMDP,
    fast_update,
    lagrange,
    sac_lagrangian,
)

th.set_num_threads(1)

SMALL = dict(learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), seed=1, device="cpu")


def _state_equal(a: Any, b: Any) -> bool:
    if isinstance(a, th.Tensor):
        return isinstance(b, th.Tensor) and a.shape == b.shape and bool(th.isclose(a, b, rtol=0, atol=0, equal_nan=True).all())
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_state_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_state_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


# ------------------------------------------------------------------ multiplier rules (hand computed)
def test_gradient_rule_moves_lambda_by_lr_and_projects_at_zero():
    lag = LagrangeMultiplier(LagrangeConfig(lambda_init=0.015, lambda_lr=0.01))
    lag.update(constraint_estimate=3.0, cost_limit=1.0)  # violated: Adam's first step is exactly +lr
    assert lag.value == pytest.approx(0.025, abs=1e-7)
    for _ in range(10):  # slack: after Adam momentum reverses, lambda descends and stops at 0
        lag.update(constraint_estimate=0.0, cost_limit=1.0)
    assert lag.value == 0.0


def test_gradient_rule_respects_lambda_max():
    lag = LagrangeMultiplier(LagrangeConfig(lambda_init=0.0, lambda_lr=0.5, lambda_max=1.2))
    for _ in range(10):
        lag.update(5.0, 1.0)
    assert lag.value == pytest.approx(1.2)


def test_pid_rule_matches_hand_computation():
    lag = LagrangeMultiplier(LagrangeConfig(lambda_init=0.2, update="pid", pid_kp=0.5, pid_ki=0.1, pid_kd=1.0))
    # step 1: e = 3 - 1 = 2, I = 0.2 + 0.1 * 2 = 0.4, no previous estimate -> lambda = 0.5 * 2 + 0.4 = 1.4
    lag.update(3.0, 1.0)
    assert lag.value == pytest.approx(1.4)
    # step 2: e = 4 - 1 = 3, I = 0.7, rise = 1 -> lambda = 1.5 + 0.7 + 1.0 = 3.2
    lag.update(4.0, 1.0)
    assert lag.value == pytest.approx(3.2)
    # step 3: e = 0 - 1 = -1, I = 0.6, rise = 0 -> lambda = -0.5 + 0.6 = 0.1
    lag.update(0.0, 1.0)
    assert lag.value == pytest.approx(0.1)
    # step 4: e = -5, I = max(0, 0.6 - 0.5) = 0.1, lambda = max(0, -2.5 + 0.1) = 0
    lag.update(-4.0, 1.0)
    assert lag.value == 0.0 and float(lag.pid_integral) == pytest.approx(0.1)


def test_lambda_defaults_have_one_home():
    # SACLagrangian's constructor defaults are LagrangeConfig's (both read evsafe.algos.lagrange.DEFAULT_*)
    signature = inspect.signature(SACLagrangian.__init__).parameters
    config = LagrangeConfig()
    for arg, field in (("lambda_init", "lambda_init"), ("lambda_lr", "lambda_lr"), ("lambda_max", "lambda_max"),
                       ("lambda_update", "update"), ("pid_kp", "pid_kp"), ("pid_ki", "pid_ki"), ("pid_kd", "pid_kd")):
        assert signature[arg].default == getattr(config, field), arg
    assert signature["lambda_model"].default == lagrange.DEFAULT_LAMBDA_MODEL == "scalar"


def test_entropy_step_gradient_equals_sb3_autograd():
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, ent_coef="auto_0.3", **SMALL)
    log_prob = th.randn(32, 1)
    reference = model.log_ent_coef.detach().clone().requires_grad_(True)
    (-(reference * (log_prob + model.target_entropy).detach()).mean()).backward()  # SB3's SAC loss
    stats = {"ent_coef_loss": []}
    alpha = model._entropy_coefficient_step(log_prob, stats)
    assert float(alpha) == pytest.approx(0.3)  # alpha before the step, as in SB3
    th.testing.assert_close(model.log_ent_coef.grad, reference.grad)
    expected_loss = -(reference.detach() * (log_prob + model.target_entropy)).mean()
    assert float(stats["ent_coef_loss"][0]) == pytest.approx(float(expected_loss), rel=1e-6)


def test_nonfinite_estimate_raises():
    with pytest.raises(ValueError, match="not finite"):
        LagrangeMultiplier(LagrangeConfig()).update(float("nan"), 1.0)


# ------------------------------------------------------------------------------- save / load
@pytest.mark.parametrize("rule", ["gradient", "pid"])
def test_save_load_round_trip_and_learn_continues(tmp_path, rule: str):
    env = TradeoffCMDP(10)
    lr = 0.01
    # cost_limit 0 is always violated (cost >= 0, and > 0 for a > -1), so lambda rises monotonically
    model = SACLagrangian(
        "MlpPolicy", env, cost_limit=0.0, lambda_init=5.0, lambda_lr=lr, lambda_update=rule, pid_ki=lr,
        policy_kwargs=dict(net_arch=[16, 16], n_cost_critics=2), learning_starts=50, batch_size=32, seed=1, device="cpu",
    )
    model.learn(300)
    saved_lambda = model.lagrange_multiplier
    assert saved_lambda > 5.0 + 0.5 * lr * 100  # rose during ~250 gradient steps
    model.save(tmp_path / "sacl")
    loaded = SACLagrangian.load(tmp_path / "sacl", env=TradeoffCMDP(10), device="cpu")

    assert isinstance(loaded.policy, SACLagrangianPolicy) and loaded.policy.n_cost_critics == 2
    assert loaded.lagrange_multiplier == saved_lambda
    assert loaded.lambda_update == rule and loaded.cost_limit == 0.0
    for name in ("cost_critic", "cost_critic_target", "critic", "actor", "lagrange"):
        assert _state_equal(getattr(model, name).state_dict(), getattr(loaded, name).state_dict()), name
    assert _state_equal(model.cost_critic.optimizer.state_dict(), loaded.cost_critic.optimizer.state_dict())
    if rule == "gradient":
        assert _state_equal(model.lagrange.optimizer.state_dict(), loaded.lagrange.optimizer.state_dict())
    else:
        assert float(loaded.lagrange.pid_integral) == float(model.lagrange.pid_integral)
    # the device-dependent fused-Adam choice is not saved into policy_kwargs
    assert loaded.policy_kwargs == model.policy_kwargs and "optimizer_kwargs" not in loaded.policy_kwargs
    # the aliases point into the loaded policy (so training updates the saved networks)
    assert loaded.cost_critic is loaded.policy.cost_critic

    obs = np.random.default_rng(0).uniform(-1, 1, size=(32, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])

    n_updates = loaded._n_updates
    loaded.learn(100, reset_num_timesteps=False)
    new_updates = loaded._n_updates - n_updates
    assert new_updates == 100
    # lambda continued from its saved value (not from lambda_init = 5): it keeps rising, by at most
    # lr per gradient step (Adam's step bound; the PID integral adds ki * violation <= ki * 20 per step)
    step_bound = lr * new_updates * (1.0 if rule == "gradient" else 20.0)
    assert saved_lambda < loaded.lagrange_multiplier <= saved_lambda + step_bound + 1e-6


def test_fused_adam_is_a_default_that_can_be_turned_off_and_is_dropped_where_unsupported(tmp_path, monkeypatch):
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, **SMALL)
    optimizers = [model.actor.optimizer, model.critic.optimizer, model.cost_critic.optimizer,
                  model.ent_coef_optimizer, model.lagrange.optimizer]
    fused = fast_update.fused_adam_available("cpu")
    assert all(bool(opt.param_groups[0].get("fused")) == fused for opt in optimizers)
    plain = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, **{
        **SMALL, "policy_kwargs": dict(net_arch=[16, 16], optimizer_kwargs=dict(fused=False, eps=1e-5))})
    assert not plain.actor.optimizer.param_groups[0]["fused"] and plain.critic.optimizer.param_groups[0]["eps"] == 1e-5
    if not fused:
        return
    model.learn(80)
    model.save(tmp_path / "fused")
    # loading where the fused kernel cannot run (e.g. PyTorch 2.3 on CPU) falls back to the plain step
    for module in (sac_lagrangian, fast_update):  # both hold the name (evsafe.algos.fast_update defines it)
        monkeypatch.setattr(module, "fused_adam_available", lambda device_type: False)
    loaded = SACLagrangian.load(tmp_path / "fused", env=TradeoffCMDP(10), device="cpu")
    for opt in (loaded.actor.optimizer, loaded.critic.optimizer, loaded.cost_critic.optimizer,
                loaded.ent_coef_optimizer, loaded.lagrange.optimizer):
        assert not opt.param_groups[0]["fused"]
    loaded.learn(20, reset_num_timesteps=False)


def test_scalar_multiplier_is_the_same_for_every_state():
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, lambda_init=0.7, **SMALL)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 2)).astype(np.float32)
    np.testing.assert_allclose(model.lagrange_multiplier_at(obs), 0.7, rtol=1e-6)
    assert model.lagrange_multiplier_at(obs[0]).shape == (1,)


# ------------------------------------------------------------------ SAC's standard arguments
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(train_freq=4, gradient_steps=2, ent_coef="auto"),
        dict(train_freq=(1, "episode"), gradient_steps=-1, ent_coef=0.1),
        dict(train_freq=3, gradient_steps=1, ent_coef="auto_0.5", target_update_interval=2),
    ],
)
def test_sac_standard_arguments_give_same_update_schedule_as_sac(kwargs: dict[str, Any]):
    sac = SAC("MlpPolicy", TradeoffCMDP(10), **SMALL, **kwargs).learn(200)
    sacl = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, **SMALL, **kwargs).learn(200)
    assert sacl._n_updates == sac._n_updates > 0
    assert sacl.num_timesteps == sac.num_timesteps >= 200  # SB3 completes the last rollout (e.g. 201 for train_freq=3)
    if kwargs["ent_coef"] == 0.1:
        assert sacl.log_ent_coef is None and float(sacl.ent_coef_tensor) == pytest.approx(0.1)
    else:
        init = 0.5 if kwargs["ent_coef"] == "auto_0.5" else 1.0
        assert float(th.exp(sacl.log_ent_coef.detach())) != pytest.approx(init)  # temperature was tuned


def test_learning_rate_schedule_applies_to_cost_critic():
    schedule = lambda progress_remaining: 1e-3 * progress_remaining  # noqa: E731
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=5.0, learning_rate=schedule, **SMALL).learn(120)
    lr_actor = model.actor.optimizer.param_groups[0]["lr"]
    assert lr_actor < 1e-3
    assert model.cost_critic.optimizer.param_groups[0]["lr"] == lr_actor


# ---------------------------------------------------------------------------------- logging
class ConstantCostEnv(gym.Env):
    """Cost 0.5 + t at step t of a 4-step episode: episode sum 0.5 + 1.5 + 2.5 + 3.5 = 8, last step 3.5."""

    def __init__(self):
        self.observation_space = spaces.Box(-1, 1, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Box(-1, 1, shape=(1,), dtype=np.float32)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        cost = 0.5 + self.t
        self.t += 1
        return np.zeros(1, dtype=np.float32), 0.0, False, self.t >= 4, {"cost": cost}


def test_logger_keys_and_episode_cost_sums(tmp_path):
    model = SACLagrangian("MlpPolicy", ConstantCostEnv(), cost_limit=1.0, **SMALL)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(120, log_interval=1)


    log = pd.read_csv(tmp_path / "progress.csv")
    for key in ("train/lambda", "train/cost_critic_loss", "train/qc_mean", "rollout/ep_cost_mean", "train/constraint_estimate"):
        assert key in log.columns, key
    # per-episode sums (8.0), not the last step's cost (3.5)
    np.testing.assert_allclose(log["rollout/ep_cost_mean"].dropna().to_numpy(), 8.0)
    np.testing.assert_allclose(log["train/constraint_estimate"].dropna().to_numpy(), 8.0)
    assert (log["train/lambda"].dropna() > 0).all()


def test_tensorboard_log(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    SACLagrangian("MlpPolicy", ConstantCostEnv(), cost_limit=1.0, tensorboard_log=str(tmp_path), **SMALL).learn(120, log_interval=1)
    files = glob.glob(str(tmp_path / "SACLagrangian_1" / "events.out.tfevents.*"))
    assert files
    acc = EventAccumulator(files[0])
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/lambda", "train/cost_critic_loss", "train/qc_mean", "rollout/ep_cost_mean"} <= tags
