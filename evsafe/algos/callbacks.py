"""Evaluation callback that also reports the safety cost of the evaluated episodes."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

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


class ActorWarmup(BaseCallback):
    """Hold the actor at its initial weights for the first ``timesteps`` env steps of training, so
    the critics (reward and cost) learn the value of the policy the run starts from before the
    actor follows their gradient (a residual learner's critic burn-in: a zero-initialised actor is
    its base, and an actor that follows an untrained critic leaves it at once).

    Implementation: the actor's parameters (and the target actor's, where there is one) are saved
    at the start of training and restored at the start of every rollout (and at the end of
    training) until ``timesteps``; the actor's optimiser state is reset with them. The critics and SACL's multiplier train as usual.
    """

    def __init__(self, timesteps: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 0:
            raise ValueError(f"ActorWarmup: timesteps must be an int >= 0, got {timesteps!r}")
        self.timesteps = timesteps
        self._saved: dict | None = None

    def _on_training_start(self) -> None:
        if self.model.num_timesteps < self.timesteps:
            actor = self.model.actor
            self._saved = {"actor": copy.deepcopy(actor.state_dict()),
                           "optimizer": copy.deepcopy(actor.optimizer.state_dict())}
            target = getattr(self.model, "actor_target", None)
            if target is not None:
                self._saved["target"] = copy.deepcopy(target.state_dict())

    def _on_training_end(self) -> None:
        self._on_rollout_start()  # the last gradient step of a run that ends inside the warm-up

    def _on_rollout_start(self) -> None:
        if self._saved is None:
            return
        self.model.actor.load_state_dict(self._saved["actor"])
        self.model.actor.optimizer.load_state_dict(self._saved["optimizer"])
        if "target" in self._saved:
            self.model.actor_target.load_state_dict(self._saved["target"])
        if self.model.num_timesteps >= self.timesteps:
            self._saved = None  # from here on the actor trains

    def _on_step(self) -> bool:
        return True
