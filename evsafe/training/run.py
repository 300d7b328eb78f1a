"""One training run: build scenarios, env and model from an :class:`ExperimentConfig`,
train with TensorBoard logging, periodic held-out evaluation and checkpoints, and resume.

A run folder holds::

    config.yaml                 the resolved configuration (all defaults filled in)
    run.json                    status: algo, seed, target / completed timesteps, finished flag
    episodes.csv                one row per training episode: reward (AUD), cost, vvn, vva (p.u.), unmet_kwh
    tb/                         TensorBoard event files (SB3 keys plus rollout/ep_vvn_mean, ...)
    checkpoints/                model_<steps>_steps.zip, replay_buffer_<steps>_steps.pkl and
                                resume_state_<steps>_steps.pkl at day boundaries (the two newest)
    learning_curve.csv          Table I metrics on the test days every train.eval_every_episodes days
    validation_curve.csv        the same on the validation days (data.validation_days > 0)
    model.zip                   the policy the run gives: the final one, or with train.select_model:
                                validation the best on the validation days (selection_score)
    best_model.zip, final_model.zip   with train.select_model: validation, the selected and the last policy

``sac`` and ``ddpg`` are stock SB3 classes trained on the env wrapped with
:class:`evsafe.algos.CostPenaltyReward`; ``sacl`` is :class:`evsafe.algos.SACLagrangian`
on the unwrapped env, reading ``info["cost"]``.
"""

from __future__ import annotations

import csv
import io
import json
import pickle
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from evsafe import atomic
from evsafe.algos import CostPenaltyReward
from evsafe.algos.callbacks import ActorWarmup
from evsafe.algos.charger_policies import SharedChargerSACLagrangianPolicy, SharedChargerSACPolicy
from evsafe.algos.demonstrations import DemonstrationWarmStart, collect_demonstrations
from evsafe.algos.extractors import env_layout_kwargs, station_features_kwargs
from evsafe.algos.policies import zero_actor_output
from evsafe.baselines import uncontrolled
from evsafe.envs.batched import make_batched_training_env
from evsafe.envs.batched_kernels import ACTION_MODE_CODES
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.envs.residual import BaseActionCache
from evsafe.envs.wrappers import EnergyCreditReward
from evsafe.evaluation import evaluate
from evsafe.safety import SafetyFilter
from evsafe.training import resume_state
from evsafe.training.builders import (  # noqa: F401 (re-exported)
    build_scenarios,
    env_config,
    load_algorithm,
    load_model,
    reference_env_config,
    system_env_config,
    wrap_residual,
)
from evsafe.training.config import ExperimentConfig, algo_class, load_config, save_config
from evsafe.training.demonstrations import oracle_plans

#: Per-step ``info`` keys summed over an episode and written to ``episodes.csv`` / TensorBoard.
EPISODE_SUM_KEYS: tuple[str, ...] = ("cost", "vvn", "vva", "unmet_kwh", "energy_cost", "degradation_cost")


def make_env(config: ExperimentConfig, scenarios, base_cache: Any = None) -> gym.Env:
    """The training env of a config: :class:`EVChargingGridEnv` on random train days in a
    ``Monitor``, with :class:`~evsafe.envs.EnergyCreditReward` when
    ``train.energy_credit_aud_per_kwh > 0`` and :class:`~evsafe.algos.CostPenaltyReward`
    (``algos.<algo>.cost_penalty_mu``) for the algorithms whose :data:`ALGO_TABLE` row says
    ``penalised``; behind the voltage safety filter (:class:`evsafe.safety.SafetyFilter`) when
    ``safety_filter.enabled``; with ``train.base`` set, the learner acts through
    :class:`~evsafe.envs.ResidualAction` (``base_cache``: a shared :class:`~evsafe.envs.BaseActionCache`)."""

    env: gym.Env = EVChargingGridEnv(config=system_env_config(config), scenarios=scenarios)
    if config.safety_filter.enabled:
        env = SafetyFilter(env, config.safety_filter)
    env = wrap_residual(env, config, base_cache)
    env = Monitor(env)
    if config.train.energy_credit_aud_per_kwh > 0:
        # energy above an EV's target can be stored (deadline_store, or a residual correction):
        # credit only energy below it, so the day's credit stays a constant
        env = EnergyCreditReward(env, config.train.energy_credit_aud_per_kwh,
                                 cap_at_target=config.env.action_mode == "deadline_store" or config.train.base != "none")
    if config.spec.penalised:
        env = CostPenaltyReward(env, mu=float(config.algo_params()["cost_penalty_mu"]))
    return env


def training_vec_env(config: ExperimentConfig) -> str:
    """``"single"``, ``"dummy"`` or ``"batched"``: how :func:`make_training_env` steps the
    ``train.n_envs`` copies (``train.vec_env``, with ``"auto"`` resolved: batched when there are
    several copies, no safety filter and an action mode the batched env steps, i.e. not
    ``deadline_store``)."""
    if config.train.n_envs == 1:
        return "single"
    if config.train.vec_env == "auto":
        single_only = (config.safety_filter.enabled or config.env.action_mode not in ACTION_MODE_CODES
                       or config.train.base != "none")
        return "dummy" if single_only else "batched"
    return config.train.vec_env


def make_training_env(config: ExperimentConfig, scenarios) -> gym.Env | VecEnv:
    """The training env: one wrapped env, or ``train.n_envs`` copies in a ``DummyVecEnv`` of
    wrapped envs or in one :class:`~evsafe.envs.BatchedEVChargingGrid` with the same reward
    wrappers (:func:`training_vec_env`). SB3 seeds copy ``i`` with ``seed + i`` in both, so the
    copies draw the same days either way, and the batched env's transitions equal the single
    env's (tests/test_batched_env.py)."""
    kind = training_vec_env(config)
    if kind == "single":
        return make_env(config, scenarios)
    if kind == "batched":
        return make_batched_training_env(config, scenarios)
    cache = base_action_cache(config)  # the copies share the base's actions of each day
    return DummyVecEnv([lambda: make_env(config, scenarios, cache) for _ in range(config.train.n_envs)])


def base_action_cache(config: ExperimentConfig):
    """A :class:`~evsafe.envs.BaseActionCache` for a run with ``train.base`` set (``None`` without one),
    in memory and, with ``train.base_cache_dir``, in that folder."""
    if config.train.base == "none":
        return None

    return BaseActionCache(config.train.base_cache_dir)


def fill_base_cache(config: ExperimentConfig, shard: int = 0, n_shards: int = 1) -> int:
    """Play the shadow base of ``config`` (``train.base``, cached in ``train.base_cache_dir``) on every
    day a run of it reads: the train and validation days of its carved scenario set and the test
    days of the full set. With ``n_shards > 1`` only every ``n_shards``-th day from ``shard`` on, so
    that several processes can fill one cache folder. Returns the days played or found."""

    if config.train.base == "none" or config.train.base_mode != "shadow" or config.train.base_route != "correction":
        raise ValueError("fill_base_cache: needs train.base set, train.base_mode 'shadow' and train.base_route "
                         "'correction'")
    cache = base_action_cache(config)
    carved = build_scenarios(config)
    sets = [(carved, "train"), (carved, "test")]
    if config.data.validation_days > 0:
        sets.append((build_scenarios(config, carve=False), "test"))
    jobs = [(sc, split, day) for sc, split in sets for day in range(len(sc.days(split)))]
    envs: dict[int, Any] = {}
    done = 0
    for k, (sc, split, day) in enumerate(jobs):
        if k % n_shards != shard:
            continue
        if id(sc) not in envs:
            envs[id(sc)] = wrap_residual(EVChargingGridEnv(config=system_env_config(config), scenarios=sc), config, cache)
        envs[id(sc)].reset(options={"split": split, "day": day})
        done += 1
    return done


def uncontrolled_daily_cost(config: ExperimentConfig, scenarios) -> float:
    """Mean daily safety cost ``sum_t c_t`` (eq. 16) of uncontrolled charging on the train days of
    ``scenarios``, at ``config``'s beta and training voltage model (cost units per day)."""

    days = evaluate(uncontrolled(), scenarios, split="train", voltage_model=None,  # the training model
                    config=reference_env_config(config)).days
    return float(days["safety_cost"].mean())


def resolved_cost_limit(config: ExperimentConfig, scenarios) -> float:
    """SACL's ``cost_limit`` ``d`` of ``config`` (cost units per day): the explicit number, or
    ``cost_limit_fraction`` x :func:`uncontrolled_daily_cost`."""
    params = config.algo_params()
    if params.get("cost_limit_fraction") is None:
        return float(params["cost_limit"])
    return float(params["cost_limit_fraction"]) * uncontrolled_daily_cost(config, scenarios)


def build_model(config: ExperimentConfig, env: gym.Env | VecEnv, tensorboard_log: str | None,
                scenarios=None) -> BaseAlgorithm:
    """A fresh model of ``config.algo`` with its hyperparameters from ``config.algos``
    (``scenarios``: the run's scenario set, needed for SACL's ``cost_limit_fraction``)."""
    spec, params = config.spec, config.algo_params()
    # the keys evsafe interprets itself (net_arch, action_noise_sigma, cost_penalty_mu,
    # cost_limit_fraction) never reach SB3
    extra = {key: params.pop(key) for key in spec.extra_keys if key in params}
    if extra.get("cost_limit_fraction") is not None:
        if scenarios is None:
            raise ValueError("build_model: cost_limit_fraction needs the run's scenarios to price uncontrolled charging")
        params["cost_limit"] = resolved_cost_limit(config, scenarios)
    if isinstance(params.get("train_freq"), list):  # YAML has no tuples: SB3 takes (n, "step" | "episode")
        params["train_freq"] = tuple(params["train_freq"])
    policy_kwargs = dict(params.pop("policy_kwargs", {}) or {})
    policy_kwargs.setdefault("net_arch", list(extra["net_arch"]))
    policy_kwargs.setdefault("activation_fn", torch.nn.ReLU)  # paper: two hidden layers, ReLU
    policy: Any = "MlpPolicy"
    if config.train.features == "charger_shared":  # one actor and critic shared by every charger
        policy = {"sac": SharedChargerSACPolicy, "sacl": SharedChargerSACLagrangianPolicy}[config.algo]
        policy_kwargs.update(env_layout_kwargs(env), hidden=config.train.features_hidden)
    elif config.train.features != "flat":
        policy_kwargs.update(station_features_kwargs(env, config.train.features, hidden=config.train.features_hidden))
    common = dict(env=env, seed=config.seed, tensorboard_log=tensorboard_log, verbose=0,
                  policy_kwargs=policy_kwargs, device="cpu")
    if spec.action_noise:
        sigma = float(extra["action_noise_sigma"])
        n_act = int(np.prod(env.action_space.shape))
        common["action_noise"] = NormalActionNoise(mean=np.zeros(n_act), sigma=sigma * np.ones(n_act))
    model = spec.model_class()(policy, **common, **params)
    if config.train.base != "none":  # residual: the untrained deterministic policy is the base
        zero_actor_output(model)
    return model


class EpisodeMetricsCallback(BaseCallback):
    """Sums :data:`EPISODE_SUM_KEYS` of ``info`` over each training episode.

    Writes one row per episode to ``episodes.csv`` (appending on resume) and logs the
    mean of the last 100 episodes as ``rollout/ep_<key>_mean`` (for ``sacl`` the cost
    mean is left to SACLagrangian's own ``rollout/ep_cost_mean``).
    """

    def __init__(self, csv_path: Path, log_cost: bool):
        super().__init__()
        self.csv_path = Path(csv_path)
        self.log_cost = log_cost
        self._sums: np.ndarray | None = None
        self._reward: np.ndarray | None = None
        self._recent: list[dict[str, float]] = []

    def _on_training_start(self) -> None:
        n_envs = self.training_env.num_envs
        self._sums = np.zeros((n_envs, len(EPISODE_SUM_KEYS)))
        self._reward = np.zeros(n_envs)
        # the file's text so far (a resumed run's rows up to its checkpoint); rewritten atomically per episode
        self._text = self.csv_path.open(newline="").read() if self.csv_path.exists() else _csv_line(["timesteps", "reward_aud", *EPISODE_SUM_KEYS])

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        dones = self.locals["dones"]
        for i, info in enumerate(infos):
            self._sums[i] += [float(info.get(k, 0.0)) for k in EPISODE_SUM_KEYS]
            # Raw env reward (before any cost penalty), so convergence is comparable across algorithms.
            self._reward[i] += float(info.get("raw_reward", self.locals["rewards"][i]))
            if dones[i]:
                row = dict(zip(EPISODE_SUM_KEYS, self._sums[i].tolist(), strict=True))
                row["reward_aud"] = float(self._reward[i])
                self._text += _csv_line([self.num_timesteps, row["reward_aud"], *self._sums[i].tolist()])
                atomic.write_text(self.csv_path, self._text)
                self._recent = (self._recent + [row])[-100:]
                self._sums[i] = 0.0
                self._reward[i] = 0.0
        if self._recent:
            for key in ("reward_aud", *EPISODE_SUM_KEYS):
                if key == "cost" and not self.log_cost:
                    continue
                self.logger.record(f"rollout/ep_{key}_mean", float(np.mean([r[key] for r in self._recent])))
        return True


#: Columns of ``learning_curve.csv``: the Table I metrics of the held-out days at each evaluation.
#: ``lambda`` is SACL's Lagrange multiplier at the evaluation (``nan`` for the other algorithms).
LEARNING_CURVE_COLUMNS: tuple[str, ...] = ("timesteps", "train_days", "cost_aud", "unfinished_kwh", "vvn", "vva_pu",
                                           "safety_cost", "lambda")
#: The Table I metrics among :data:`LEARNING_CURVE_COLUMNS` (also logged as ``eval/<key>``).
LEARNING_CURVE_METRICS: tuple[str, ...] = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "safety_cost")


class LearningCurveCallback(BaseCallback):
    """Every ``every`` env steps, evaluates the current policy (deterministic) on the held-out
    days with :func:`evsafe.evaluate` (the same code as Table I) and appends one row to
    ``learning_curve.csv`` (:data:`LEARNING_CURVE_COLUMNS`: totals over those days, AUD / kWh /
    bus-steps / p.u.) and, for SACL, the multiplier ``lambda`` at that moment; also logs ``eval/cost_aud``, ``eval/unfinished_kwh``, ``eval/vvn``,
    ``eval/vva_pu`` and ``eval/safety_cost`` to TensorBoard. A row is also written at step 0
    (the untrained policy) and at the end of training. On resume, rows after the checkpoint
    were dropped by :func:`resume` and are recomputed.
    """

    def __init__(self, eval_env: gym.Env, days: Sequence[int], csv_path: Path, every: int, steps_per_day: int,
                 selector: Any = None, best_path: Path | None = None, best_score: Sequence[float] | None = None,
                 log_prefix: str = "eval"):
        super().__init__()
        self.log_prefix = log_prefix
        self.eval_env = eval_env
        self.days = list(days)
        self.csv_path = Path(csv_path)
        self.every = every
        self.steps_per_day = steps_per_day
        self._next = 0
        self._last_row_steps: int | None = None  # timesteps of the last row this callback wrote
        #: model selection (``train.select_model: validation``): ``selector(totals)`` -> score,
        #: lower is better; the best policy so far is saved to ``best_path``
        self.selector, self.best_path = selector, best_path
        self.best_score: tuple[float, ...] | None = tuple(best_score) if best_score is not None else None
        self.best_timesteps: int | None = None

    def _on_training_start(self) -> None:
        if not self.csv_path.exists():
            atomic.write_text(self.csv_path, ",".join(LEARNING_CURVE_COLUMNS) + "\n")
            self._evaluate()
        else:  # a run folder written before a column was added: keep its rows, add the column (nan)
            old = pd.read_csv(self.csv_path)
            if tuple(old.columns) != LEARNING_CURVE_COLUMNS:
                atomic.write_with(self.csv_path, lambda tmp: old.reindex(columns=list(LEARNING_CURVE_COLUMNS)).to_csv(
                    tmp, index=False, float_format="%.10g"))
        self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
            self._next = (self.num_timesteps // self.every + 1) * self.every
        return True

    def _on_training_end(self) -> None:
        if self._last_row_steps != self.num_timesteps:
            self._evaluate()

    def _evaluate(self) -> None:
        totals = evaluate(self.model, split="test", days=self.days, env=self.eval_env).totals
        row = {"timesteps": self.num_timesteps, "train_days": self.num_timesteps / self.steps_per_day,
               **{k: float(totals[k]) for k in LEARNING_CURVE_METRICS},
               "lambda": float(getattr(self.model, "lagrange_multiplier", float("nan")))}
        line = ",".join(f"{row[k]:.10g}" for k in LEARNING_CURVE_COLUMNS) + "\n"
        atomic.write_text(self.csv_path, self.csv_path.read_text() + line)
        self._last_row_steps = self.num_timesteps
        for key in LEARNING_CURVE_METRICS:
            self.logger.record(f"{self.log_prefix}/{key}", row[key])
        if self.selector is not None and self.best_path is not None:
            score = tuple(float(x) for x in self.selector(totals))
            if self.best_score is None or score < self.best_score:
                self.best_score, self.best_timesteps = score, self.num_timesteps
                atomic.write_with(self.best_path, self.model.save)
                _update_status(self.best_path.parent, selected_timesteps=self.num_timesteps, selection_score=list(score))


class CheckpointWithBuffer(BaseCallback):
    """Saves a checkpoint (model, replay buffer, :mod:`~evsafe.training.resume_state`) at the
    first day boundary of every env copy at least ``every`` steps after the previous one, and
    updates ``run.json``.

    The copies step in lockstep through days of ``steps_per_day`` steps, so they all start a day
    when ``num_timesteps`` is a multiple of ``n_envs x steps_per_day``. The save happens at the
    start of the rollout after that boundary: SB3 has stored every transition up to
    ``num_timesteps`` and done the gradient steps of the rollout that ended the days, and the
    copies have just started their next days, so a resumed run continues exactly where the
    checkpoint was taken.
    """

    def __init__(self, run_dir: Path, every: int, steps_per_day: int):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every = every
        self.steps_per_day = steps_per_day
        self._next = every

    def _on_training_start(self) -> None:
        self._period = self.training_env.num_envs * self.steps_per_day
        self._next = self.num_timesteps + self.every

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next and self.num_timesteps % self._period == 0:
            save_checkpoint(self.model, self.run_dir)
            self._next = self.num_timesteps + self.every


#: Checkpoint pairs a run keeps: the newest and the one before it, the fallback if the newest is damaged.
KEPT_CHECKPOINTS = 2


def save_checkpoint(model: BaseAlgorithm, run_dir: Path) -> Path:
    """Save model, replay buffer and resume state (:func:`evsafe.training.resume_state.capture`)
    as the run's newest checkpoint, each file atomically (:mod:`evsafe.atomic`), the resume state
    last; once all three are in place and ``run.json`` points at them, all but the
    :data:`KEPT_CHECKPOINTS` newest checkpoints are deleted (a replay buffer is tens of MB)."""
    ckpt = Path(run_dir) / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    atomic.remove_stale(ckpt)
    steps = model.num_timesteps
    path = ckpt / f"model_{steps}_steps.zip"
    state = resume_state.capture(model)  # before anything is written: saving draws no random number
    atomic.write_with(path, model.save)
    atomic.write_with(ckpt / f"replay_buffer_{steps}_steps.pkl", model.save_replay_buffer)
    atomic.write_with(_state_path(path), lambda tmp: tmp.write_bytes(pickle.dumps(state)))
    _update_status(run_dir, completed_timesteps=steps, last_checkpoint=path.name)
    for _, old_model, old_buffer in _checkpoint_pairs(run_dir)[KEPT_CHECKPOINTS:]:
        for old in (old_model, old_buffer, _state_path(old_model)):
            old.unlink(missing_ok=True)
    return path


def _state_path(model_zip: Path) -> Path:
    """The resume-state file of the checkpoint whose model is ``model_zip``."""
    return model_zip.with_name(model_zip.name.replace("model_", "resume_state_").replace(".zip", ".pkl"))


def _update_status(run_dir: Path, **changes: Any) -> dict[str, Any]:
    status_path = Path(run_dir) / "run.json"
    status = json.loads(status_path.read_text()) if status_path.exists() else {}
    status.update(changes)
    atomic.write_text(status_path, json.dumps(status, indent=2))
    return status


def _checkpoint_pairs(run_dir: Path) -> list[tuple[int, Path, Path]]:
    """``(steps, model_zip, replay_buffer_pkl)`` of every complete checkpoint, newest first:
    model, buffer and resume state, or only the first two in a run folder written before resume
    states existed (``run.json`` without ``exact_resume``)."""
    ckpt = Path(run_dir) / "checkpoints"
    status_path = Path(run_dir) / "run.json"
    exact = status_path.exists() and json.loads(status_path.read_text()).get("exact_resume", False)
    pairs = []
    for model_zip in ckpt.glob("model_*_steps.zip"):
        steps = int(model_zip.stem.split("_")[1])
        buffer = ckpt / f"replay_buffer_{steps}_steps.pkl"
        if buffer.exists() and (_state_path(model_zip).exists() or not exact):
            pairs.append((steps, model_zip, buffer))
    return sorted(pairs, reverse=True)


def latest_checkpoint(run_dir: Path) -> tuple[Path, Path] | None:
    """``(model_zip, replay_buffer_pkl)`` of the newest checkpoint with both files, or ``None``."""
    pairs = _checkpoint_pairs(run_dir)
    return None if not pairs else (pairs[0][1], pairs[0][2])


def load_checkpoint(run_dir: Path, config: ExperimentConfig, env: Any) -> BaseAlgorithm:
    """The model of the newest checkpoint that loads, with its replay buffer.

    A damaged newest checkpoint (a cut or garbled file) is reported in one line on stderr and the
    previous one is tried. :raises ValueError: (one line) if no checkpoint loads.
    """
    pairs = _checkpoint_pairs(run_dir)
    if not pairs:
        raise ValueError(f"{run_dir} has no checkpoint to resume from; start it again with train")
    failures = []
    for steps, model_zip, buffer in pairs:
        state_file = _state_path(model_zip)
        try:
            # with a resume state the env is not reset: resume_state.restore puts each copy on its saved day
            model = load_algorithm(algo_class(config.algo), model_zip, env=env, tensorboard_log=str(run_dir / "tb"),
                                   force_reset=not state_file.exists())
            model.load_replay_buffer(buffer)
            if state_file.exists():
                resume_state.restore(model, pickle.loads(state_file.read_bytes()))
            else:
                print(f"evsafe: checkpoint at {steps} steps in {run_dir} has no resume state (an older run); the "
                      "resumed run restarts its env copies and random generators, so it is not the uninterrupted "
                      "run bit for bit", file=sys.stderr)
        except Exception as err:  # any damage: zip, pickle, torch or shape errors
            failures.append(f"{model_zip.name} ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})")
            print(f"evsafe: checkpoint at {steps} steps in {run_dir} is damaged ({failures[-1]}); "
                  "trying the previous one", file=sys.stderr)
            continue
        return model
    raise ValueError(f"{run_dir}: no usable checkpoint ({'; '.join(failures)}); start the run again with train")


def total_timesteps(config: ExperimentConfig, scenarios) -> int:
    if config.train.timesteps is not None:
        return int(config.train.timesteps)
    return int(config.train.episodes * scenarios.days("train")[0].n_steps)


def selection_score(config: ExperimentConfig, totals: Any, n_days: int, cost_limit: float | None) -> tuple[float, float]:
    """Score of one evaluated policy for ``train.select_model: validation`` (lower is better),
    by the algorithm's own objective on the evaluation days (``totals``: their sums, AUD and
    eq. (16) cost units):

    * ``sacl`` (constrained, ``cost_limit`` ``d`` per day): the cheapest policy whose mean daily
      safety cost is at most ``d``, ``(0, cost_aud)``; a policy above it scores ``(1,
      safety_cost)``, so a feasible one always wins and, with none, the safest;
    * ``sac`` / ``ddpg`` (penalised): their training objective, ``(0, cost_aud + mu *
      safety_cost)`` with ``mu = cost_penalty_mu`` (AUD per cost unit).
    """
    cost, safety = float(totals["cost_aud"]), float(totals["safety_cost"])
    if config.spec.penalised:
        return 0.0, cost + float(config.algo_params()["cost_penalty_mu"]) * safety
    if cost_limit is None:
        raise ValueError("selection_score: a constrained algorithm needs its cost_limit")
    return (0.0, cost) if safety / n_days <= cost_limit else (1.0, safety)


def _callbacks(config: ExperimentConfig, scenarios, run_dir: Path, model: BaseAlgorithm | None = None) -> CallbackList:
    steps_per_day = scenarios.days("train")[0].n_steps
    callbacks: list[BaseCallback] = [EpisodeMetricsCallback(run_dir / "episodes.csv", log_cost=not config.spec.logs_cost)]
    if config.train.eval_every_episodes > 0:
        cache = base_action_cache(config)

        def eval_env(days_of):
            env = EVChargingGridEnv(config=system_env_config(config), scenarios=days_of)
            if config.safety_filter.enabled:  # the held-out days see the system the run trains: policy + filter
                env = SafetyFilter(env, config.safety_filter)
            return wrap_residual(env, config, cache)

        def n_eval(days_of) -> int:
            n = len(days_of.days("test"))
            return n if config.train.eval_days is None else min(config.train.eval_days, n)

        every = config.train.eval_every_episodes * steps_per_day
        validating = config.data.validation_days > 0
        # the test days of the full set (Fig. 5); with validation days, `scenarios` is the carved set
        test_set = build_scenarios(config, carve=False) if validating else scenarios
        callbacks.append(LearningCurveCallback(eval_env(test_set), range(n_eval(test_set)),
                                               run_dir / "learning_curve.csv", every, steps_per_day))
        if validating:  # the validation days (the carved set's test split): model selection
            selection: dict[str, Any] = {}
            if config.train.select_model == "validation":
                cost_limit = getattr(model, "cost_limit", None)
                status = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
                n_val = n_eval(scenarios)
                selection = dict(selector=lambda totals: selection_score(config, totals, n_val, cost_limit),
                                 best_path=run_dir / "best_model.zip",
                                 best_score=status.get("selection_score") if (run_dir / "best_model.zip").exists()
                                 else None)
            callbacks.append(LearningCurveCallback(eval_env(scenarios), range(n_eval(scenarios)),
                                                   run_dir / "validation_curve.csv", every, steps_per_day,
                                                   log_prefix="validation", **selection))
    if config.train.base != "none" and config.train.residual_actor_warmup_days > 0:
        callbacks.append(ActorWarmup(config.train.residual_actor_warmup_days * steps_per_day))
    if config.train.checkpoint_every_episodes > 0:
        callbacks.append(CheckpointWithBuffer(run_dir, config.train.checkpoint_every_episodes * steps_per_day,
                                              steps_per_day))
    return CallbackList(callbacks)


def train(config: ExperimentConfig, run_dir: str | Path, progress_bar: bool = False) -> Path:
    """Train ``config`` from scratch into ``run_dir`` (created; must not already hold a run)."""
    run_dir = Path(run_dir)
    if (run_dir / "run.json").exists():
        raise ValueError(f"{run_dir} already holds a run; use resume to continue it")
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    scenarios = build_scenarios(config)
    target = total_timesteps(config, scenarios)
    save_config(config, run_dir / "config.yaml")
    _update_status(run_dir, algo=config.algo, seed=config.seed, target_timesteps=target,
                   completed_timesteps=0, finished=False, exact_resume=True)
    model = build_model(config, make_training_env(config, scenarios), tensorboard_log=str(run_dir / "tb"),
                        scenarios=scenarios)
    if config.algo == "sacl":
        _update_status(run_dir, cost_limit=float(model.cost_limit))
    warm_start = _demonstration_warm_start(config, scenarios, run_dir)
    return _learn(model, config, scenarios, run_dir, target, progress_bar, reset=True, warm_start=warm_start)


def _demonstration_warm_start(config: ExperimentConfig, scenarios, run_dir: Path) -> BaseCallback | None:
    """The :class:`~evsafe.algos.demonstrations.DemonstrationWarmStart` of ``train.demonstrations``
    (``None`` for ``"none"``); its report lands in ``run.json`` once training starts."""
    if config.train.demonstrations == "none":
        return None

    cache = config.train.demo_cache_dir or (run_dir.parent / "demonstration_cache")
    demos = collect_demonstrations(make_env(config, scenarios), oracle_plans(config, scenarios, cache_dir=cache))

    class _Recorded(DemonstrationWarmStart):
        def _on_training_start(self) -> None:
            super()._on_training_start()
            _update_status(run_dir, demonstrations=config.train.demonstrations, **self.report)

    return _Recorded(demos, config.train.demo_bc_steps, config.train.demo_critic_steps)


def resume(run_dir: str | Path, progress_bar: bool = False) -> Path:
    """Continue an interrupted run from its last checkpoint (model and replay buffer)."""
    run_dir = Path(run_dir)
    if not (run_dir / "run.json").exists() or not (run_dir / "config.yaml").exists():
        raise ValueError(f"{run_dir} is not an evsafe run folder (no run.json / config.yaml)")
    config = load_config(run_dir / "config.yaml")
    status = json.loads((run_dir / "run.json").read_text())
    if status.get("finished"):
        return run_dir
    if latest_checkpoint(run_dir) is None:
        raise ValueError(f"{run_dir} has no checkpoint to resume from; start it again with train")
    torch.set_num_threads(1)
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = load_checkpoint(run_dir, config, env)
    _truncate_episodes(run_dir / "episodes.csv", model.num_timesteps)
    _truncate_episodes(run_dir / "learning_curve.csv", model.num_timesteps)
    _truncate_episodes(run_dir / "validation_curve.csv", model.num_timesteps)
    return _learn(model, config, scenarios, run_dir, int(status["target_timesteps"]), progress_bar, reset=False)


def train_or_resume(config: ExperimentConfig, run_dir: str | Path) -> Path:
    """The run folder's one owner for sweeps: a finished run of the same config is left as it is,
    an interrupted one with a checkpoint is resumed, and anything else (no folder, a run that died
    before its first checkpoint, or a folder that holds a run of other settings) is trained from
    scratch into ``run_dir``."""
    run_dir = Path(run_dir)
    status_file = run_dir / "run.json"
    same_config = (run_dir / "config.yaml").exists() and load_config(run_dir / "config.yaml").to_dict() == config.to_dict()
    if status_file.exists() and same_config:
        if json.loads(status_file.read_text()).get("finished", False):
            return run_dir
        if latest_checkpoint(run_dir) is not None:
            return resume(run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    return train(config, run_dir)


def _truncate_episodes(csv_path: Path, up_to: int) -> None:
    """Drop episode rows logged after the checkpoint we resume from (they will be re-run)."""
    if not csv_path.exists():
        return
    rows = list(csv.reader(csv_path.open()))
    kept = [rows[0]] + [r for r in rows[1:] if int(r[0]) <= up_to]
    atomic.write_text(csv_path, "".join(_csv_line(r) for r in kept))


def _csv_line(row: Sequence[Any]) -> str:
    """One CSV row as the ``csv`` module writes it (``\\r\\n``-terminated)."""
    buffer = io.StringIO()
    csv.writer(buffer).writerow(row)
    return buffer.getvalue()


def _learn(model: BaseAlgorithm, config: ExperimentConfig, scenarios, run_dir: Path, target: int,
           progress_bar: bool, reset: bool, warm_start: BaseCallback | None = None) -> Path:
    remaining = target - model.num_timesteps
    if remaining > 0:
        callbacks = _callbacks(config, scenarios, run_dir, model)
        if warm_start is not None:  # first, so the untrained-policy evaluation sees the warm start
            callbacks = CallbackList([warm_start, *callbacks.callbacks])
        model.learn(total_timesteps=remaining, callback=callbacks,
                    reset_num_timesteps=reset, progress_bar=progress_bar, tb_log_name="run")
    if config.train.select_model == "validation" and (run_dir / "best_model.zip").exists():
        atomic.write_with(run_dir / "final_model.zip", model.save)
        atomic.write_with(run_dir / "model.zip", lambda tmp: shutil.copyfile(run_dir / "best_model.zip", tmp))
    else:
        atomic.write_with(run_dir / "model.zip", model.save)
    _update_status(run_dir, completed_timesteps=model.num_timesteps, finished=True)
    return run_dir
