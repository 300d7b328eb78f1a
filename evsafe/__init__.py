"""evsafe: safe reinforcement learning for EV charging stations on distribution grids.

Importing :mod:`evsafe` registers two gymnasium environments (lazily: their modules are imported
only when an env is made):

* ``evsafe/EVChargingGrid-v0`` (:data:`ENV_ID`): the paper's formulation
  (:class:`evsafe.envs.EVChargingGridEnv` with its default configuration);
* ``evsafe/EVChargingGrid-Train-v0`` (:data:`TRAIN_ENV_ID`): the formulation ``evsafe train``
  trains SAC on (:func:`evsafe.training.formulation.make_training_formulation`).
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "evsafe/EVChargingGrid-v0"
TRAIN_ENV_ID = "evsafe/EVChargingGrid-Train-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="evsafe.envs.ev_charging_grid:EVChargingGridEnv")
if TRAIN_ENV_ID not in gym.registry:
    gym.register(id=TRAIN_ENV_ID, entry_point="evsafe.training.formulation:make_training_formulation")


def __getattr__(name: str):
    # Lazy access to the evaluation entry point so `import evsafe` stays light.
    if name == "evaluate":
        # lazy: `import evsafe` only registers the env, without torch / pandapower
        from evsafe.evaluation import evaluate

        return evaluate
    raise AttributeError(f"module 'evsafe' has no attribute {name!r}")


__all__ = ["ENV_ID", "TRAIN_ENV_ID", "__version__", "evaluate"]
