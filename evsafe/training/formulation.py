"""The built-in training formulation as a Gymnasium env, for any SB3 or sb3-contrib agent.

``gymnasium.make("evsafe/EVChargingGrid-Train-v0")`` (:data:`TRAIN_ENV_ID`) builds the env that
``evsafe train --algo sac`` trains on: :class:`~evsafe.envs.EVChargingGridEnv` in the built-in
configuration (:data:`~evsafe.training.config.DEFAULT_ENV`: exact AC power flow, the
``deadline_g2v`` action mapping with one action per station, greedy trading, the extended
observation) on the default preset, with the built-in reward shaping of an unconstrained learner:

* :class:`~evsafe.envs.EnergyCreditReward` at ``train.energy_credit_aud_per_kwh`` (AUD/kWh), and
* :class:`~evsafe.algos.CostPenaltyReward` with SAC's ``cost_penalty_mu`` (AUD per unit of safety
  cost), so that an agent that knows nothing of the cost still pays for voltage violations.

``evsafe/EVChargingGrid-v0`` stays the paper's formulation (LinDistFlow, one power action per
charger). Both envs play the embedded default's train days (``reset``) and are scored on its
test days by :func:`evsafe.evaluate`; ``evsafe train`` additionally holds 12 of the train days
out for model selection (``data.validation_days``), which this env does not.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

import evsafe
from evsafe.algos import CostPenaltyReward
from evsafe.envs import EVChargingGridEnv
from evsafe.envs.wrappers import EnergyCreditReward
from evsafe.training.builders import env_config
from evsafe.training.config import ExperimentConfig

#: The Gymnasium id of the built-in training formulation (registered by ``import evsafe``).
TRAIN_ENV_ID = evsafe.TRAIN_ENV_ID
#: The unconstrained learner whose penalty weight the env's reward uses.
PENALTY_ALGO = "sac"


def make_training_formulation(energy_credit_aud_per_kwh: float | None = None, cost_penalty_mu: float | None = None,
                              scenarios: Any = None, **env_kwargs: Any) -> gym.Env:
    """The env of :data:`TRAIN_ENV_ID` (the entry point ``gymnasium.make`` calls).

    Args:
        energy_credit_aud_per_kwh: the credit per kWh stored (default: the built-in
            ``train.energy_credit_aud_per_kwh``); 0: no :class:`~evsafe.envs.EnergyCreditReward`.
        cost_penalty_mu: the penalty per unit of safety cost (default: SAC's built-in
            ``cost_penalty_mu``); 0: no :class:`~evsafe.algos.CostPenaltyReward` (``info["cost"]``
            is there either way, for a constrained agent).
        scenarios: a :class:`~evsafe.data.ScenarioSet` or scenarios (default: the embedded
            default of the env configuration's preset).
        **env_kwargs: :class:`~evsafe.envs.EVChargingGridConfig` fields that replace the built-in ones.
    """
    builtin = ExperimentConfig(algo=PENALTY_ALGO)
    config = env_config(builtin).replace(**env_kwargs)
    credit = builtin.train.energy_credit_aud_per_kwh if energy_credit_aud_per_kwh is None else energy_credit_aud_per_kwh
    mu = builtin.algo_params()["cost_penalty_mu"] if cost_penalty_mu is None else cost_penalty_mu
    env: gym.Env = EVChargingGridEnv(config=config, scenarios=scenarios)
    if credit < 0:
        raise ValueError(f"energy_credit_aud_per_kwh must be >= 0 (AUD/kWh), got {credit!r}")
    if credit > 0:  # deadline_store can store above a target: credit only energy below it there
        env = EnergyCreditReward(env, credit, cap_at_target=config.action_mode == "deadline_store")
    if mu != 0:
        env = CostPenaltyReward(env, mu=mu)
    return env
