"""Gymnasium environments: ``EVChargingGridEnv`` (registered as ``evsafe/EVChargingGrid-v0``)."""

from evsafe.envs.ev_charging_grid import EVChargingGridConfig, EVChargingGridEnv

__all__ = ["EVChargingGridConfig", "EVChargingGridEnv"]
