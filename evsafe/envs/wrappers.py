"""Training-time wrappers of :class:`~evsafe.envs.EVChargingGridEnv` (the env itself stays the
paper's CMDP; evaluation always reads the unwrapped accounting in ``info``)."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np


def energy_credit(reward: float, stored_kwh: float, price_aud_per_kwh: float,
                  info: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    """The energy credit, the one definition that :class:`EnergyCreditReward` and the batched env's
    ``BatchedRewardShaping`` apply: ``(reward + kappa^ref x stored_kwh, new info entries)``, AUD.
    The entries are ``raw_reward`` (kept from ``info`` when an inner wrapper set it, else
    ``reward``) and ``energy_credit_aud``."""
    credit = price_aud_per_kwh * stored_kwh
    return float(reward) + credit, {"raw_reward": float(info.get("raw_reward", reward)), "energy_credit_aud": credit}


def cost_penalty(reward: float, cost: float, mu: float, info: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    """The penalty baselines' reward, the one definition that :class:`evsafe.algos.CostPenaltyReward`
    and ``BatchedRewardShaping`` apply: ``(reward - mu x cost, new info entries)`` with
    ``raw_reward`` kept from ``info`` when an inner wrapper set it, else ``reward``."""
    return float(reward) - mu * float(cost), {"raw_reward": float(info.get("raw_reward", reward))}


class EnergyCreditReward(gym.Wrapper):
    """Reward ``r_t + kappa^ref * sum_i (E_{i,t} - E_{i,t-1})``: each kWh stored in (taken out
    of) a battery is credited (debited) at a reference price ``kappa^ref`` in AUD/kWh.

    Why: the return-to-go of the raw reward (eq. 13) contains the full charging bill of every
    EV that has not arrived yet, which no action can change; its day-to-day spread (tens of
    AUD) swamps the effect of one step's action (well under 1 AUD), so the critics learn the
    timing slowly. With the credit, an EV's bill becomes ``sum_t (kappa^ref - kappa_t / eta) kWh``,
    small when ``kappa^ref`` is near the prices actually paid, and the spread of the returns
    shrinks accordingly.

    The credit changes the optimal policy only through the total battery energy change of a
    day: it is ``kappa^ref`` times the energy each EV takes home minus the energy it arrived
    with. In the ``deadline`` and ``deadline_g2v`` action modes every EV that can reach its
    target leaves with exactly its target (``deadline_g2v`` never charges above it; ``deadline``
    can discharge below it only as far as charging later still reaches it), so the credit is a
    constant of the day and the optimum is unchanged; not in ``deadline_store``, which can
    charge above the target (use ``cap_at_target`` there, below). In ``power`` mode it rewards charging above the
    target when ``kappa^ref`` exceeds the price, so use it there with care.

    ``cap_at_target=True`` credits only energy below each EV's target: ``kappa^ref x sum_i
    (min(E_{i,t}, E^target_i) - min(E_{i,t-1}, E^target_i))``. Then an EV's credit over its stay is
    ``kappa^ref (min(E^dep, E^target) - min(E^arr, E^target))``, a constant of the day wherever
    the target is met, also when the action mode stores energy above the target
    (``deadline_store``, where the plain credit would pay for storing energy the EV then takes
    home). ``evsafe train`` sets it for ``deadline_store``.

    ``info["raw_reward"]`` keeps the env's own reward (AUD), so metrics stay eq. (13)'s.

    :param env: an :class:`EVChargingGridEnv` (its ``info`` carries ``battery_delta_kwh``)
    :param price_aud_per_kwh: ``kappa^ref``, AUD per kWh stored, finite and >= 0
    :param cap_at_target: credit only energy below each EV's target (above)
    """

    def __init__(self, env: gym.Env, price_aud_per_kwh: float, cap_at_target: bool = False):
        super().__init__(env)
        if isinstance(price_aud_per_kwh, bool) or not isinstance(price_aud_per_kwh, (int, float)) \
                or not math.isfinite(price_aud_per_kwh) or price_aud_per_kwh < 0:
            raise ValueError(f"EnergyCreditReward: price_aud_per_kwh must be a finite number >= 0, "
                             f"got {price_aud_per_kwh!r}")
        self.price_aud_per_kwh = float(price_aud_per_kwh)
        self.cap_at_target = bool(cap_at_target)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.cap_at_target:  # before the step: each charger's energy and its EV's target, kWh
            base = self.env.unwrapped
            e_before, target = base.energy_kwh.copy(), base.schedule.e_target_kwh[base.t]
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.cap_at_target:
            e_after = e_before + info["battery_delta_kwh"]
            stored_kwh = float(np.sum(np.minimum(e_after, target) - np.minimum(e_before, target)))
        else:
            stored_kwh = float(np.sum(info["battery_delta_kwh"]))
        reward, entries = energy_credit(reward, stored_kwh, self.price_aud_per_kwh, info)
        return obs, reward, terminated, truncated, dict(info, **entries)
