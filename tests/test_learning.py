"""A learning test that can fail: SAC with evsafe's training formulation, on two fixed days,
ends cheaper than idle charging, than uncontrolled charging and than its own untrained policy.

Fixed seed, small networks, about 30 s on one core. The formulation (action mode, observation,
trading, reward credit, features extractor, n-step returns) is the built-in default of
``ExperimentConfig``, so the test follows the defaults that ``evsafe train`` uses.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import SAC

from evsafe import evaluate
from evsafe.algos import station_features_kwargs
from evsafe.baselines import uncontrolled
from evsafe.data import ScenarioSet
from evsafe.envs import EnergyCreditReward, EVChargingGridEnv
from evsafe.training.config import ExperimentConfig


def test_sac_learns_to_beat_idle_uncontrolled_and_its_untrained_self():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    days = list(ScenarioSet.default(seed=0).train[:2])
    config = ExperimentConfig()
    env = EVChargingGridEnv(config=config.env, scenarios=days)
    train_env = EnergyCreditReward(env, config.train.energy_credit_aud_per_kwh) \
        if config.train.energy_credit_aud_per_kwh > 0 else env
    params = config.algo_params("sac")
    policy_kwargs = {"net_arch": [64, 64]}
    if config.train.features != "flat":  # the built-in features extractor
        policy_kwargs.update(station_features_kwargs(env, config.train.features, config.train.features_hidden))
    model = SAC("MlpPolicy", train_env, seed=0, device="cpu", learning_rate=1e-3, buffer_size=10_000,
                learning_starts=192, batch_size=64, gamma=params["gamma"], n_steps=params["n_steps"],
                ent_coef=params["ent_coef"], policy_kwargs=policy_kwargs)
    eval_env = EVChargingGridEnv(config=config.env, scenarios=days)
    untrained = evaluate(model, env=eval_env).totals["cost_aud"]
    model.learn(30 * 96)  # 30 days on the two days: about 20 s on one core
    trained = evaluate(model, env=eval_env).totals
    idle = evaluate(lambda obs: np.zeros(env.n_chargers + env.n_stations), days).totals["cost_aud"]
    unc = evaluate(uncontrolled(), days).totals["cost_aud"]
    assert trained["unfinished_kwh"] < 1e-6
    assert trained["cost_aud"] < idle and trained["cost_aud"] < unc
    assert trained["cost_aud"] < untrained - 1.0, (trained["cost_aud"], untrained)
