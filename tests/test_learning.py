"""Learning tests that can fail, on two fixed days, fixed seeds, small networks:

* SAC with evsafe's training formulation ends cheaper than idle charging, than uncontrolled
  charging and than its own untrained policy (about 30 s on one core). The formulation (action
  mode, observation, trading, reward credit, features extractor, n-step returns) is the built-in
  default of ``ExperimentConfig``, so the test follows the defaults that ``evsafe train`` uses.
* Residual SAC on an MPC whose buy-price forecast is deliberately wrong ends cheaper than that
  MPC (about 20 s on one core): the residual learner learns what its base misses.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

from evsafe import evaluate
from evsafe.algos import station_features_kwargs
from evsafe.baselines import uncontrolled
from evsafe.data import ScenarioSet
from evsafe.envs import EnergyCreditReward, EVChargingGridEnv
from evsafe.training.config import ExperimentConfig, with_overrides
from tests.helpers import HOURLY_STATIONS, hourly_day


@pytest.mark.slow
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


class _HalvedShiftedBuyForecast:
    """The MPC's forecasts with a wrong buy price: half the day's price two hours earlier, so
    the MPC waits for a cheap spell that comes two hours after it is really there and believes
    every later hour cheaper than the hour it sees."""

    def __init__(self):
        from evsafe.baselines.mpc import TrainMeanForecaster

        self.mean = TrainMeanForecaster()

    def __call__(self, env, start, n):
        forecast = self.mean(env, start, n)
        return forecast._replace(buy_aud_per_kwh=0.5 * np.roll(env.scenario.buy_aud_per_kwh, 2)[start:start + n])


def _wrong_forecast_days():
    hours = np.arange(24)
    buy = np.where((hours >= 9) & (hours < 13), 0.08, np.where((hours >= 17) & (hours < 21), 0.45, 0.30))
    sell = np.full(24, 0.05)
    # EVs that stay through the cheap morning spell; every target reachable at full power
    rows_a = [(0, 0, 7, 18, 10.0, 50.0), (0, 1, 8, 20, 15.0, 52.0), (0, 2, 6, 16, 12.0, 45.0),
              (1, 0, 8, 19, 15.0, 50.0), (1, 1, 7, 22, 20.0, 50.0)]
    rows_b = [(0, 0, 8, 17, 20.0, 50.0), (0, 1, 6, 18, 10.0, 40.0), (0, 2, 9, 21, 12.0, 44.0),
              (1, 0, 7, 16, 15.0, 40.0), (1, 1, 8, 20, 12.0, 45.0)]
    # the same two days train and are evaluated (as copies: a scenario set keeps its splits disjoint)
    return ScenarioSet(train=(hourly_day("a", rows_a, buy, sell, 0.5), hourly_day("b", rows_b, buy, sell, 0.55)),
                       test=(hourly_day("a-eval", rows_a, buy, sell, 0.5), hourly_day("b-eval", rows_b, buy, sell, 0.55)),
                       stations=HOURLY_STATIONS, dt_h=1.0, source="hand-built")


@pytest.mark.slow
def test_residual_sac_learns_what_a_wrongly_informed_mpc_misses():
    from stable_baselines3.common.monitor import Monitor

    from evsafe.algos import CostPenaltyReward
    from evsafe.algos.callbacks import ActorWarmup
    from evsafe.baselines import mpc
    from evsafe.envs import ResidualAction
    from evsafe.training.run import build_model

    torch.manual_seed(0)
    torch.set_num_threads(1)
    scenarios = _wrong_forecast_days()
    fields = dict(action_mode="power", action_granularity="charger", trading="agent", observation="extended",
                  voltage_model="lindistflow")
    # the built-in residual formulation (evsafe.training.run.make_env with train.base: mpc):
    # ResidualAction at the built-in scale, the energy credit capped at the targets, SAC's penalty
    config = with_overrides(ExperimentConfig(), algo="sac", seed=0, train={"base": "mpc"},
                            algo_params={"sac": {"learning_starts": 48, "batch_size": 64, "net_arch": [64, 64]}})

    def residual_env():
        return ResidualAction(EVChargingGridEnv(scenarios=scenarios, **fields), mpc(forecaster=_HalvedShiftedBuyForecast()),
                              scale=config.train.residual_scale)

    train_env = EnergyCreditReward(Monitor(residual_env()), config.train.energy_credit_aud_per_kwh, cap_at_target=True)
    train_env = CostPenaltyReward(train_env, mu=float(config.algo_params()["cost_penalty_mu"]))
    model = build_model(config, train_env, tensorboard_log=None)
    eval_env = residual_env()
    base = evaluate(mpc(forecaster=_HalvedShiftedBuyForecast()), env=EVChargingGridEnv(scenarios=scenarios, **fields)).totals
    informed = evaluate(mpc(), env=EVChargingGridEnv(scenarios=scenarios, **fields)).totals["cost_aud"]
    assert base["cost_aud"] > informed + 20.0  # the wrong forecast does cost the MPC (73.8 against 10.6 AUD)
    assert evaluate(model, env=eval_env).totals["cost_aud"] == pytest.approx(base["cost_aud"], abs=0.005)  # starts as its base
    model.learn(60 * 24, callback=ActorWarmup(10 * 24))  # 60 days, the actor held for the first 10
    trained = evaluate(model, env=eval_env).totals
    assert trained["unfinished_kwh"] < 1e-6
    assert trained["cost_aud"] < base["cost_aud"] - 5.0, (trained["cost_aud"], base["cost_aud"])
