"""Evaluation callback that also reports the safety cost of the evaluated episodes."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback

from evsafe.algos.buffers import DEFAULT_COST_KEY, read_costs


class CostEvalCallback(EvalCallback):
    """SB3's :class:`~stable_baselines3.common.callbacks.EvalCallback` plus ``eval/mean_cost``.

    For every evaluated episode the per-step ``info[cost_key]`` is summed (undiscounted, env cost
    units per episode); ``eval/mean_cost`` is the mean of these sums over the ``n_eval_episodes``
    episodes that SB3's ``evaluate_policy`` counts (so it matches ``eval/mean_reward`` episode for
    episode). The sums are kept in ``evaluations_costs`` (one list per evaluation) and saved as
    ``costs`` in ``evaluations.npz`` when ``log_path`` is set. Works with any SB3 model (stock SAC too).

    :param eval_env: evaluation env (its ``info`` must carry ``cost_key``; a missing key raises)
    :param cost_key: ``info`` key of the per-step cost (default ``"cost"``)
    :param kwargs: every other ``EvalCallback`` argument (``eval_freq``, ``n_eval_episodes``, ...)
    """

    def __init__(self, eval_env: Any, *args: Any, cost_key: str = DEFAULT_COST_KEY, **kwargs: Any):
        super().__init__(eval_env, *args, **kwargs)
        self.cost_key = cost_key
        self.evaluations_costs: list[list[float]] = []
        self.last_mean_cost = float("nan")
        self._episode_costs: list[float] = []
        self._running_costs = np.zeros(self.eval_env.num_envs, dtype=np.float64)

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        env_idx: int = locals_["i"]
        info: dict[str, Any] = locals_["info"]
        self._running_costs[env_idx] += read_costs([info], self.cost_key, 1, dtype=np.float64)[0]
        if not locals_["done"]:
            return
        # evaluate_policy counts an episode when done (and, with a Monitor, when info has "episode").
        if not locals_.get("is_monitor_wrapped", False) or "episode" in info:
            self._episode_costs.append(float(self._running_costs[env_idx]))
            # Recorded on every finished episode; the last record before SB3's dump is the full mean.
            self.last_mean_cost = float(np.mean(self._episode_costs))
            self.logger.record("eval/mean_cost", self.last_mean_cost)
        self._running_costs[env_idx] = 0.0

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self._episode_costs = []
            self._running_costs[:] = 0.0
        continue_training = super()._on_step()
        if evaluating:
            self.evaluations_costs.append(list(self._episode_costs))
            if self.log_path is not None:
                np.savez(
                    self.log_path,
                    timesteps=self.evaluations_timesteps,
                    results=self.evaluations_results,
                    ep_lengths=self.evaluations_length,
                    costs=self.evaluations_costs,
                    **({"successes": self.evaluations_successes} if self.evaluations_successes else {}),
                )
        return continue_training
