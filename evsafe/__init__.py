"""evsafe: safe reinforcement learning for EV charging stations on distribution grids.

Importing :mod:`evsafe` registers the gymnasium environment ``evsafe/EVChargingGrid-v0``
(lazily: the env module is imported only when the env is made).
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"

ENV_ID = "evsafe/EVChargingGrid-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="evsafe.envs.ev_charging_grid:EVChargingGridEnv")


def __getattr__(name: str):
    # Lazy access to the evaluation entry point so `import evsafe` stays light.
    if name == "evaluate":
        # lazy: `import evsafe` only registers the env, without torch / pandapower
        from evsafe.evaluation import evaluate

        return evaluate
    raise AttributeError(f"module 'evsafe' has no attribute {name!r}")


__all__ = ["ENV_ID", "__version__", "evaluate"]
