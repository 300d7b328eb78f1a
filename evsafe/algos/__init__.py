"""evsafe.algos: constrained off-policy RL on Stable-Baselines3 (SAC-Lagrangian) and the penalty baseline.

Public API::

    from evsafe.algos import SACLagrangian, CostEvalCallback, CostPenaltyReward
"""

from __future__ import annotations

from evsafe.algos.buffers import (
    CostDictReplayBuffer,
    CostDictReplayBufferSamples,
    CostNStepReplayBuffer,
    CostReplayBuffer,
    CostReplayBufferSamples,
)
from evsafe.algos.callbacks import CostEvalCallback
from evsafe.algos.charger_policies import SharedChargerSACLagrangianPolicy, SharedChargerSACPolicy
from evsafe.algos.cost_penalty import CostPenaltyReward
from evsafe.algos.extractors import (
    StationPoolingExtractor,
    StationSummaryExtractor,
    env_layout_kwargs,
    station_features_kwargs,
    station_pooling_kwargs,
)
from evsafe.algos.lagrange import LagrangeConfig, LagrangeMultiplier, LagrangeNetwork
from evsafe.algos.policies import MultiInputPolicy, SACLagrangianPolicy
from evsafe.algos.sac_lagrangian import SACLagrangian
from evsafe.algos.toy_cmdp import BudgetAllocationCMDP, TradeoffCMDP

__all__ = [
    "CostDictReplayBuffer",
    "CostDictReplayBufferSamples",
    "CostEvalCallback",
    "CostNStepReplayBuffer",
    "CostPenaltyReward",
    "CostReplayBuffer",
    "CostReplayBufferSamples",
    "LagrangeConfig",
    "LagrangeMultiplier",
    "LagrangeNetwork",
    "MultiInputPolicy",
    "SACLagrangian",
    "SACLagrangianPolicy",
    "SharedChargerSACLagrangianPolicy",
    "SharedChargerSACPolicy",
    "StationPoolingExtractor",
    "StationSummaryExtractor",
    "TradeoffCMDP",
    "BudgetAllocationCMDP",
    "env_layout_kwargs",
    "station_features_kwargs",
    "station_pooling_kwargs",
]
