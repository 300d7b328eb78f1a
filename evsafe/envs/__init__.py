"""Gymnasium environments: ``EVChargingGridEnv`` (registered as ``evsafe/EVChargingGrid-v0``)."""

from evsafe.envs.batched import BatchedEVChargingGrid
from evsafe.envs.ev_charging_grid import EVChargingGridConfig, EVChargingGridEnv
from evsafe.envs.residual import BaseActionCache, ResidualAction
from evsafe.envs.wrappers import EnergyCreditReward

__all__ = ["BaseActionCache", "BatchedEVChargingGrid", "EVChargingGridConfig", "EVChargingGridEnv", "EnergyCreditReward",
           "ResidualAction"]
