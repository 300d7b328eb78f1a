"""What an exact resume needs beyond SB3's model zip and replay buffer.

A checkpoint is taken at a day boundary of every env copy (the copies step in lockstep through
days of equal length, so they all start a new day at once), after the gradient steps of the
rollout that ended the days. SB3's zip keeps the weights, the optimisers, the step counters and
the last observations (the first ones of the new days); the replay buffer file keeps the
transitions. What neither keeps is the randomness still to come and which day each copy is on:

* the global generators: torch (SAC's action sampling), numpy (replay sampling, DDPG's action
  noise) and Python's ``random``;
* the model's action space generator (the random actions before ``learning_starts``);
* per env copy: its split, day index and the state of the generator that draws its next day.

:func:`capture` takes them; :func:`restore` puts them back into a model loaded with
``force_reset=False`` and its fresh training env: each copy is reset onto its saved day (through
every wrapper, so the residual base, the filter and the reward wrappers start that day as
they did), its generator is set to the saved state, and the observations are checked against
the model's saved ones, so that anything this module misses fails loudly instead of silently
changing the run.
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from evsafe.envs.batched import BatchedEVChargingGrid
from evsafe.envs.ev_charging_grid import generator_from_state


def capture(model: BaseAlgorithm) -> dict[str, Any]:
    """The state of :mod:`this module's docstring <evsafe.training.resume_state>`, picklable."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
            "action_space": model.action_space.np_random.bit_generator.state,
            "days": day_states(model.get_env())}


def restore(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    """Put ``state`` (:func:`capture`) back into ``model`` and its env.

    Raises:
        ValueError: the env's observations on the saved days differ from the model's saved ones.
    """
    observations = restore_day_states(model.get_env(), state["days"])
    if not np.array_equal(observations, model._last_obs):
        raise ValueError("resume: the env copies restarted on their saved days do not give the checkpoint's "
                         "observations; this checkpoint cannot be resumed exactly")
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


def day_states(venv: VecEnv) -> list[tuple[str, int, dict[str, Any]]]:
    """Per env copy ``(split, day index, its day generator's state)``."""
    base = venv.unwrapped
    if isinstance(base, BatchedEVChargingGrid):
        return base.day_states()
    if not isinstance(base, DummyVecEnv):
        raise TypeError(f"resume state: cannot read the days of a {type(base).__name__}")
    return [(env.unwrapped.split, int(env.unwrapped.day_index), env.unwrapped.np_random.bit_generator.state)
            for env in base.envs]


def restore_day_states(venv: VecEnv, states: list[tuple[str, int, dict[str, Any]]]) -> np.ndarray:
    """Start every env copy of ``venv`` on its day of ``states`` with its generator in the saved
    state; returns the copies' observations, ``(n_envs, obs_dim)``."""
    base = venv.unwrapped
    if isinstance(base, BatchedEVChargingGrid):
        return base.restore_day_states(states)
    if not isinstance(base, DummyVecEnv) or len(base.envs) != len(states):
        raise ValueError(f"resume state: {len(states)} saved days for the env copies of a {type(base).__name__}")
    observations = []
    for env, (split, day, rng_state) in zip(base.envs, states, strict=True):
        obs, _ = env.reset(options={"split": split, "day": int(day)})
        env.unwrapped.np_random = generator_from_state(rng_state)
        observations.append(obs)
    return np.stack(observations)
