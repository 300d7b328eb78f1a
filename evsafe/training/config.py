"""Experiment configuration: dataclasses loaded from YAML and validated at the edge.

An experiment file (see ``experiments/*.yaml``) has these top-level keys, each optional::

    algo: sacl                 # sacl | sac | ddpg
    seed: 0                    # RL seed (torch, env RNG, action noise)
    env: {beta: 0.5, ...}      # fields of evsafe.envs.EVChargingGridConfig (EXPERIMENT_ENV_KEYS)
    data: {dir: null, ...}     # DataConfig: real-data files, or the embedded default when all are null
    train: {episodes: 200, ...}  # TrainConfig
    algos:                     # rl-zoo style: SB3 constructor keyword arguments per algorithm
      sacl: {learning_rate: 3.0e-4, net_arch: [256, 256], cost_limit_fraction: 0.05}
      sac: {..., cost_penalty_mu: 10.0}
      ddpg: {..., action_noise_sigma: 0.1, cost_penalty_mu: 10.0}
    safety_filter: {enabled: false, ac_flows: 4, ...}  # evsafe.safety.SafetyFilterConfig

What each algorithm is (class, built-in hyperparameters, env wrapper, action noise, who logs
the cost) is one table, :data:`ALGO_TABLE`. Scenario data is set in ``data:`` only; the env
config keys that build scenarios for ``gymnasium.make`` (``scenario_seed``, ``sessions_path``,
...) are rejected in ``env:``, because training takes its days from ``data:``.

Every unknown key, at any level, is rejected with a ``ValueError`` that names the key and
the file, as is a value of the wrong type.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from evsafe import atomic
from evsafe.data.presets import DEFAULT_PRESET, PRESET_NAMES
from evsafe.envs.ev_charging_grid import EVChargingGridConfig
from evsafe.envs.residual import BASE_MODES
from evsafe.safety.filter import SafetyFilterConfig
from evsafe.training.hyperparameters import check_hyperparameters


#: Shared off-policy settings (the paper gives no hyperparameters; these are SB3's SAC defaults
#: except a buffer of 20,000 steps, which holds every step of the default 200 training days
#: (19,200; a larger buffer learns the same but costs memory and checkpoint size), and a warm-up
#: of 10 days (960 steps) of random actions). Two hidden layers of 256 ReLU units (paper: two
#: hidden layers, ReLU).
def _common() -> dict[str, Any]:
    return {"learning_rate": 3.0e-4, "buffer_size": 20_000, "learning_starts": 960, "batch_size": 256,
            "tau": 0.005, "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "net_arch": [256, 256]}


@dataclass(frozen=True)
class AlgoSpec:
    """Everything evsafe knows about one algorithm (rl-zoo3's ``ALGOS`` plus its hyperparameters).

    Attributes:
        name: the name in configs and on the command line.
        class_path: ``"module:Class"`` of the SB3 model class (imported on first use).
        defaults: built-in hyperparameters; ``algos.<name>`` in a YAML file overrides them key by key.
        extra_keys: keys of ``defaults`` that evsafe interprets itself instead of passing to SB3.
        penalised: trains on :class:`evsafe.algos.CostPenaltyReward` with ``cost_penalty_mu``.
        action_noise: gets Gaussian action noise of std ``action_noise_sigma`` (DDPG).
        logs_cost: logs ``rollout/ep_cost_mean`` itself (SACLagrangian), so the run's episode
            callback does not.
    """

    name: str
    class_path: str
    defaults: Mapping[str, Any]
    extra_keys: frozenset[str] = frozenset({"net_arch"})
    penalised: bool = False
    action_noise: bool = False
    logs_cost: bool = False

    def model_class(self):
        """The SB3 model class (e.g. :class:`~evsafe.algos.SACLagrangian`, SB3's ``SAC``)."""

        module, name = self.class_path.split(":")
        return getattr(importlib.import_module(module), name)


#: SACL's default cost budget rule (``algos.sacl.cost_limit_fraction``): ``cost_limit`` (``d`` of
#: eq. 19, safety cost per day) = this fraction of the mean daily safety cost ``c_t`` (eq. 16, at
#: the run's beta and training voltage model) of uncontrolled charging on the run's train days,
#: so the budget is in the units of ``c_t`` at every beta and binds at each of them
#: (:func:`evsafe.training.run.uncontrolled_daily_cost`). An explicit ``cost_limit`` number with
#: ``cost_limit_fraction: null`` sets ``d`` directly. Chosen on the stressed preset's validation
#: days (docs/tuning.md has the study).
COST_LIMIT_FRACTION = 0.05

#: The algorithms and their built-in hyperparameters (the studies that chose them: docs/tuning.md):
#: 1-step returns (``n_steps`` 1; SACL sums its costs over the same steps); a fixed entropy
#: coefficient of 0.001 for SAC and SACL (with the energy credit of
#: ``train.energy_credit_aud_per_kwh`` the per-step rewards are small, and a larger coefficient keeps
#: the policy near its random start); for SACL a slow, capped multiplier (``lambda_lr`` 1e-3,
#: ``lambda_max`` 20) and two cost critics aggregated by max; ``cost_limit`` (SACL's ``d``, a
#: "small tolerance" in the paper) from :data:`COST_LIMIT_FRACTION`; ``cost_penalty_mu`` 10 AUD per
#: unit of safety cost for the penalty baselines SAC and DDPG; DDPG action noise std 0.1 (of the
#: action range [-1, 1]).
ALGO_TABLE: dict[str, AlgoSpec] = {
    "sacl": AlgoSpec(
        "sacl", "evsafe.algos:SACLagrangian",
        {**_common(), "ent_coef": 0.001, "n_steps": 1, "cost_limit": None,
         "cost_limit_fraction": COST_LIMIT_FRACTION, "lambda_init": 0.0,
         "lambda_lr": 1.0e-3, "lambda_max": 20.0, "constraint_estimate": "episode",
         "cost_window_episodes": 5, "policy_kwargs": {"n_cost_critics": 2}},
        extra_keys=frozenset({"net_arch", "cost_limit_fraction"}), logs_cost=True),
    "sac": AlgoSpec(
        "sac", "stable_baselines3:SAC",
        {**_common(), "ent_coef": 0.001, "n_steps": 1, "cost_penalty_mu": 10.0},
        extra_keys=frozenset({"net_arch", "cost_penalty_mu"}), penalised=True),
    "ddpg": AlgoSpec(
        "ddpg", "stable_baselines3:DDPG",
        {**_common(), "learning_rate": 1.0e-3, "n_steps": 1, "action_noise_sigma": 0.1, "cost_penalty_mu": 10.0},
        extra_keys=frozenset({"net_arch", "action_noise_sigma", "cost_penalty_mu"}), penalised=True,
        action_noise=True),
}
ALGOS: tuple[str, ...] = tuple(ALGO_TABLE)
#: Built-in hyperparameters per algorithm (the ``defaults`` column of :data:`ALGO_TABLE`).
DEFAULT_ALGOS: dict[str, dict[str, Any]] = {name: dict(spec.defaults) for name, spec in ALGO_TABLE.items()}

#: evsafe's training formulation (the same for SACL, SAC and DDPG): ``env`` keys of an
#: experiment that differ from :class:`evsafe.envs.EVChargingGridConfig`'s defaults (which are
#: the paper's CMDP). A YAML ``env:`` section overrides them key by key; the paper's
#: formulation is ``experiments/table1_paper.yaml``. Chosen on validation days
#: (docs/tuning.md): deadline-feasible charging without V2G (no demand is ever left unmet that
#: could be met), the extended observation (laxity, headroom, price advantage, TOU lookahead),
#: one charger action per station, and greedy trading (f = 1 whenever buy >= sell, which is optimal);
#: trained under exact AC (``voltage_model: ac``), the model every table judges safety with.
DEFAULT_ENV: dict[str, Any] = {"voltage_model": "ac", "action_mode": "deadline_g2v", "observation": "extended",
                               "action_granularity": "station", "trading": "greedy"}

#: ``EVChargingGridConfig`` fields that only build the scenario set of ``gymnasium.make``; an
#: experiment takes its days from ``data:``, so they are rejected in ``env:``.
SCENARIO_ENV_KEYS: frozenset[str] = frozenset(
    {"scenario_seed", "preset", "sessions_path", "prices_path", "solar_path", "n_days", "test_fraction"})

#: Sources of demonstrations (``train.demonstrations``; :mod:`evsafe.training.demonstrations`).
DEMONSTRATION_SOURCES: tuple[str, ...] = ("none", "oracle")

#: The largest run seed (numpy's ``SeedSequence`` and SB3's ``set_random_seed`` take 32-bit seeds).
MAX_SEED: int = 2**32 - 1

#: SB3 constructor arguments that evsafe sets itself (env, seed, logging, buffer class).
_RESERVED_ALGO_KEYS = frozenset(
    {"policy", "env", "seed", "tensorboard_log", "verbose", "device", "_init_setup_model",
     "replay_buffer_class", "action_noise"}
)


@dataclass(frozen=True)
class DataConfig:
    """Where scenarios come from. All paths ``None`` means the embedded default.

    Attributes:
        dir: a folder laid out like ``../shared/data`` (``acn/*.json``, ``aemo/*.csv``,
            ``elia/*.csv``); any of the three that is missing falls back to the default.
        sessions, prices, solar: explicit files (override ``dir``).
        preset: scenario preset (:mod:`evsafe.data.presets`): station layout and base-load
            level (and buy tariff); ``"stressed_spot"`` (default: the stressed layout under a spot
            pass-through tariff, where respecting the voltage limits costs the perfect-foresight
            plan a share of its cost, docs/calibration.md), ``"stressed"`` (the same layout under the TOU
            tariff, where the limits bind but cost the plan almost nothing) or ``"paper"`` (the
            paper's layout).
            ``env.stations``, when given, replaces the preset's layout.
        n_days: number of days of the embedded default (``None``: 75, i.e. 60 train + 15 test);
            a smaller set makes smoke runs and tests fast. Not used with data files.
        split_seed: seed of the train/test day split (independent of the RL seed).
        validation_days: when > 0, train on the train days minus this many, carved by
            ``ScenarioSet.carve_validation`` (seeded by ``split_seed``); the model is chosen on
            them (``train.select_model``), and tuning and ablations score on them, never on the
            test days. Default 12 of the 60 train days of the embedded default.
    """

    dir: str | None = None
    sessions: str | None = None
    prices: str | None = None
    solar: str | None = None
    preset: str = DEFAULT_PRESET
    n_days: int | None = None
    split_seed: int = 0
    validation_days: int = 12

    def resolved_files(self) -> dict[str, Path | None]:
        """The three data files to load (``None`` = embedded default); errors name the missing path."""
        files: dict[str, Path | None] = {"sessions": None, "prices": None, "solar": None}
        if self.dir is not None:
            root = Path(self.dir)
            if not root.is_dir():
                raise ValueError(f"data.dir: {root} is not a directory")
            for key, pattern in (("sessions", "acn/*.json"), ("prices", "aemo/*.csv"), ("solar", "elia/*.csv")):
                found = sorted(root.glob(pattern))
                if len(found) > 1:
                    raise ValueError(
                        f"data.dir: {root} holds several files matching {pattern} ({[p.name for p in found]}); "
                        f"name one with data.{key}"
                    )
                files[key] = found[0] if found else None
            if all(v is None for v in files.values()):
                raise ValueError(f"data.dir: {root} holds none of acn/*.json, aemo/*.csv, elia/*.csv")
        for key in ("sessions", "prices", "solar"):
            value = getattr(self, key)
            if value is not None:
                path = Path(value)
                if not path.is_file():
                    raise ValueError(f"data.{key}: file {path} does not exist")
                files[key] = path
        return files


#: Which policy of a run ``model.zip`` holds (``train.select_model``).
SELECT_MODELS = ("final", "validation")


@dataclass(frozen=True)
class TrainConfig:
    """Training budget, evaluation and checkpoint cadence.

    Attributes:
        episodes: training episodes (one episode = one scenario day, counted over all
            ``n_envs`` copies); the paper reports convergence within 100 episodes. Default 200
            days in 4 copies: the gradient steps of 50 days (docs/tuning.md).
        timesteps: total env steps; when set it overrides ``episodes``.
        eval_every_episodes: evaluate on held-out test days every this many episodes (0 = never).
        eval_days: number of test days per periodic evaluation (``None`` = all test days).
        checkpoint_every_episodes: save model + replay buffer every this many episodes (0 = never).
        n_envs: parallel copies of the env stepped together (SB3 ``DummyVecEnv``, each drawing
            its own days); ``episodes`` counts the days of all copies together, and SB3's
            ``train_freq`` / ``gradient_steps`` then count per vectorised step, so ``n_envs``
            days of data cost the gradient steps of one.
        energy_credit_aud_per_kwh: when > 0, train on
            :class:`evsafe.envs.EnergyCreditReward` with this reference price (AUD per kWh
            stored in a battery); evaluation always scores the env's own eq. (13) cost. Default
            0.26 AUD/kWh: the shoulder TOU rate 0.2362 divided by a charging efficiency of about
            0.9, the price at which most demand is bought.
        demonstrations: ``"none"`` or ``"oracle"``: warm-start the learner from the AC-safe
            oracle's train-day schedules replayed in its action space
            (:mod:`evsafe.algos.demonstrations`: replay buffer, behaviour cloning, critic warm-up);
            needs ``env.action_mode: deadline_g2v``.
        demo_bc_steps: behaviour-cloning gradient steps on the demonstrations (>= 0).
        demo_critic_steps: critic warm-up gradient steps with the actor held fixed (>= 0).
        demo_cache_dir: where the oracle's plans are cached (``None``: ``demonstration_cache``
            beside the run folder, shared by the runs of one sweep).
        select_model: ``"final"``: ``model.zip`` is the policy at the end of training;
            ``"validation"``: the policy of the learning-curve evaluation (every
            ``eval_every_episodes``, on the validation days, so ``data.validation_days > 0``)
            that scores best by the algorithm's own objective
            (:func:`evsafe.training.run.selection_score`), the last one kept as
            ``final_model.zip``.
        features: how the actor and critics read the observation (default
            ``"station_summary"``, chosen on the stressed validation days, docs/tuning.md): ``"flat"`` (SB3's
            ``FlattenExtractor``, the whole flat vector) or ``"station_pooling"``
            (:class:`evsafe.algos.StationPoolingExtractor`: one MLP shared by every charger,
            mean-pooled per station, plus the global entries) or ``"station_summary"``
            (:class:`evsafe.algos.StationSummaryExtractor`: fixed per-station statistics of the
            connected chargers' features, no learned encoder); the same for all algorithms. Or
            ``"charger_shared"`` (:mod:`evsafe.algos.charger_policies`, SAC and SACL with one
            action per charger only): one actor network shared by every charger and critics
            that pool each charger's features and action per station.
        features_hidden: width of the station-pooling encoder (units per layer and per station)
            and of ``"charger_shared"``'s per-charger networks; not used by ``"station_summary"``.
        vec_env: how the ``n_envs`` copies are stepped: ``"dummy"`` (SB3 ``DummyVecEnv`` of
            wrapped ``EVChargingGridEnv``s), ``"batched"`` (:class:`evsafe.envs.BatchedEVChargingGrid`,
            array-stepped, the same transitions; not with the safety filter) or ``"auto"``
            (batched when ``n_envs > 1``, the filter is off and ``env.action_mode`` is not
            ``"deadline_store"``, else dummy).
        base: ``"none"`` (default) or a reference policy the learner corrects
            (:data:`RESIDUAL_BASES`: ``"mpc"``, ``"rule_based"``, ``"uncontrolled"``): the run
            trains through :class:`evsafe.envs.ResidualAction`, one correction per station on top
            of the base's charger powers, in the env of the reference policies (the paper's power
            actions: ``env.action_mode``, ``action_granularity`` and ``trading`` are not used) and
            with the actor's output layer initialised to zero, so the untrained deterministic
            policy is the base. Its energy credit counts energy below each EV's target only.
        base_mode: where the base acts, ``"shadow"`` (default: in a copy of the day with its own
            actions, computed once per day) or ``"live"`` (on the corrected state, every step);
            :data:`evsafe.envs.residual.BASE_MODES`.
        base_route: how the learner uses its base: ``"correction"`` (default: one bounded
            correction per station on top of the base's charger powers,
            :class:`evsafe.envs.ResidualAction`) or ``"mpc_tuning"`` (``train.base: mpc`` only: each
            step the learner sets the MPC's voltage margin and a correction of its buy-price forecast,
            and the MPC acts on the real state, :class:`evsafe.baselines.mpc_tuning.MPCTuning`;
            ``base_mode`` and ``residual_scale`` do not apply); :data:`BASE_ROUTES`.
        residual_scale: how far a correction of 1 moves a charger's power from the base's towards
            the end of its deadline-feasible interval, in ``(0, 1]``
            (:class:`evsafe.envs.ResidualAction`'s ``scale``; docs/tuning.md).
        residual_actor_warmup_days: with ``train.base`` set, the actor is held at its start (the
            base) for this many training days (over all copies) while the critics learn
            (:class:`evsafe.algos.callbacks.ActorWarmup`); 0: none.
        base_cache_dir: where the shadow base's actions of each day are kept as files
            (:class:`evsafe.envs.BaseActionCache`), so the runs of a sweep share them; ``None``
            (default): in memory, for the run only.
    """

    episodes: int = 200
    timesteps: int | None = None
    eval_every_episodes: int = 10
    eval_days: int | None = None
    checkpoint_every_episodes: int = 10
    n_envs: int = 4
    energy_credit_aud_per_kwh: float = 0.26
    demonstrations: str = "none"
    demo_bc_steps: int = 2000
    demo_critic_steps: int = 2000
    demo_cache_dir: str | None = None
    select_model: str = "validation"
    features: str = "station_summary"
    features_hidden: int = 32
    vec_env: str = "auto"
    base: str = "none"
    base_mode: str = "shadow"
    base_route: str = "correction"
    residual_scale: float = 0.3
    residual_actor_warmup_days: int = 40
    base_cache_dir: str | None = None


#: ``train.features`` values.
FEATURES = ("flat", "station_pooling", "station_summary", "charger_shared")
#: ``train.vec_env`` values.
VEC_ENVS = ("dummy", "batched", "auto")
#: ``train.base`` values: no base, or the reference policy a residual learner corrects.
RESIDUAL_BASES = ("none", "mpc", "rule_based", "uncontrolled")
#: ``train.base_route`` values: correct the base's powers, or (MPC only) tune the MPC.
BASE_ROUTES = ("correction", "mpc_tuning")


def _default_env():
    return EVChargingGridConfig(**DEFAULT_ENV)


@dataclass(frozen=True)
class ExperimentConfig:
    """One training run (or the template of a sweep).

    Attributes:
        algo: ``sacl``, ``sac`` or ``ddpg`` (:data:`ALGO_TABLE`).
        seed: RL seed (torch, the env's day draws, action noise).
        env: the env configuration, built once (:data:`DEFAULT_ENV` over the paper's defaults).
        data, train: :class:`DataConfig`, :class:`TrainConfig`.
        algos: hyperparameters per algorithm (:data:`DEFAULT_ALGOS` with the file's overrides).
        safety_filter: :class:`evsafe.safety.SafetyFilterConfig` (the ``safety_filter:`` section):
            with ``enabled: true`` the run trains and is evaluated behind the voltage safety filter.
    """

    algo: str = "sacl"
    seed: int = 0
    env: Any = field(default_factory=_default_env)  # EVChargingGridConfig (imported lazily)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    algos: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: copy.deepcopy(DEFAULT_ALGOS))
    safety_filter: SafetyFilterConfig = field(default_factory=SafetyFilterConfig)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo: unknown algorithm {self.algo!r}; choose one of {', '.join(ALGOS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed (--seed): expected an integer in [0, {MAX_SEED}] (numpy's seed range), got {self.seed!r}")
        for name in ("episodes", "eval_every_episodes", "checkpoint_every_episodes"):
            if getattr(self.train, name) < 0:
                raise ValueError(f"train.{name} must be >= 0, got {getattr(self.train, name)!r}")
        if self.train.n_envs < 1:
            raise ValueError(f"train.n_envs must be >= 1, got {self.train.n_envs!r}")
        if not 0 <= self.train.energy_credit_aud_per_kwh < float("inf"):
            raise ValueError(f"train.energy_credit_aud_per_kwh must be a finite number >= 0, "
                             f"got {self.train.energy_credit_aud_per_kwh!r}")

        if self.train.demonstrations not in DEMONSTRATION_SOURCES:
            raise ValueError(f"train.demonstrations must be one of {DEMONSTRATION_SOURCES}, "
                             f"got {self.train.demonstrations!r}")
        if self.train.demonstrations != "none" and self.env.action_mode != "deadline_g2v":
            raise ValueError(f"train.demonstrations: {self.train.demonstrations!r} needs env.action_mode "
                             f"'deadline_g2v', got {self.env.action_mode!r}")
        if self.train.select_model not in SELECT_MODELS:
            raise ValueError(f"train.select_model must be one of {SELECT_MODELS}, got {self.train.select_model!r}")
        if self.train.select_model == "validation" and (self.data.validation_days <= 0
                                                        or self.train.eval_every_episodes <= 0):
            raise ValueError("train.select_model: 'validation' needs data.validation_days > 0 and "
                             f"train.eval_every_episodes > 0, got {self.data.validation_days} and "
                             f"{self.train.eval_every_episodes}")
        if self.train.features not in FEATURES:
            raise ValueError(f"train.features must be one of {FEATURES}, got {self.train.features!r}")
        if self.train.features == "charger_shared" and (
                self.algo not in ("sac", "sacl") or self.env.action_granularity != "charger" or self.env.trading != "greedy"):
            raise ValueError("train.features: 'charger_shared' needs algo sac or sacl, env.action_granularity "
                             f"'charger' and env.trading 'greedy', got {self.algo!r}, "
                             f"{self.env.action_granularity!r}, {self.env.trading!r}")
        hidden = self.train.features_hidden
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"train.features_hidden must be a positive integer, got {hidden!r}")
        if self.train.vec_env not in VEC_ENVS:
            raise ValueError(f"train.vec_env must be one of {VEC_ENVS}, got {self.train.vec_env!r}")
        if self.train.vec_env == "batched" and self.safety_filter.enabled:
            raise ValueError("train.vec_env: 'batched' cannot train behind the safety filter "
                             "(safety_filter.enabled); use 'dummy' or 'auto'")
        if self.train.vec_env == "batched" and self.env.action_mode == "deadline_store":
            raise ValueError("train.vec_env: 'batched' does not step env.action_mode 'deadline_store'; "
                             "use 'dummy' or 'auto'")
        if self.train.base not in RESIDUAL_BASES:
            raise ValueError(f"train.base must be one of {RESIDUAL_BASES}, got {self.train.base!r}")

        if self.train.base_mode not in BASE_MODES:
            raise ValueError(f"train.base_mode must be one of {BASE_MODES}, got {self.train.base_mode!r}")
        if self.train.base_route not in BASE_ROUTES:
            raise ValueError(f"train.base_route must be one of {BASE_ROUTES}, got {self.train.base_route!r}")
        if self.train.base_route == "mpc_tuning" and self.train.base != "mpc":
            raise ValueError(f"train.base_route 'mpc_tuning' tunes the MPC: it needs train.base 'mpc', "
                             f"got {self.train.base!r}")
        scale = self.train.residual_scale
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < scale <= 1.0:
            raise ValueError(f"train.residual_scale must be a number in (0, 1], got {scale!r}")
        warmup = self.train.residual_actor_warmup_days
        if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
            raise ValueError(f"train.residual_actor_warmup_days must be an integer >= 0, got {warmup!r}")
        if self.train.base != "none":
            if self.train.vec_env == "batched":
                raise ValueError("train.vec_env: 'batched' does not step a residual learner (train.base "
                                 f"{self.train.base!r}); use 'dummy' or 'auto'")
            if self.train.features == "charger_shared" or self.train.demonstrations != "none":
                raise ValueError(f"train.base {self.train.base!r}: the residual learner acts per station; it takes neither "
                                 f"train.features 'charger_shared' nor train.demonstrations (got "
                                 f"{self.train.features!r}, {self.train.demonstrations!r})")
        for name in ("demo_bc_steps", "demo_critic_steps"):
            value = getattr(self.train, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"train.{name} must be an integer >= 0, got {value!r}")
        if self.data.preset not in PRESET_NAMES:
            raise ValueError(f"data.preset must be one of {PRESET_NAMES}, got {self.data.preset!r}")
        n_days = self.data.n_days
        if n_days is not None and (isinstance(n_days, bool) or not isinstance(n_days, int) or not 2 <= n_days <= 366):
            raise ValueError(f"data.n_days must be null or an integer in [2, 366], got {n_days!r}")
        if self.data.validation_days < 0:
            raise ValueError(f"data.validation_days must be >= 0, got {self.data.validation_days!r}")
        if self.train.timesteps is not None and self.train.timesteps <= 0:
            raise ValueError(f"train.timesteps must be > 0, got {self.train.timesteps!r}")
        if self.train.timesteps is None and self.train.episodes <= 0:
            raise ValueError("train.episodes must be > 0 when train.timesteps is not set")
        if self.train.timesteps is None and self.train.episodes % self.train.n_envs:
            n, episodes = self.train.n_envs, self.train.episodes
            near = [v for v in (episodes // n * n, (episodes // n + 1) * n) if v > 0]
            raise ValueError(f"train.episodes ({episodes}) must be a multiple of train.n_envs "
                             f"({n}): every env copy plays whole days; use episodes "
                             f"{' or '.join(map(str, near))} (--episodes), or set train.timesteps (--timesteps)")
        for algo, params in self.algos.items():
            validate_algo_params(algo, params, where=f"algos.{algo}")
            if algo == "sacl":
                _check_cost_limit(params)

    @property
    def spec(self) -> AlgoSpec:
        """This run's row of :data:`ALGO_TABLE`."""
        return ALGO_TABLE[self.algo]

    def algo_params(self, algo: str | None = None) -> dict[str, Any]:
        """Hyperparameters of ``algo`` (default: this run's algorithm) as a plain dict."""
        return dict(self.algos.get(algo or self.algo, {}))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (what ``config.yaml`` in a run folder holds)."""
        out = {"algo": self.algo, "seed": self.seed, "env": env_to_dict(self.env),
               "data": dataclasses.asdict(self.data), "train": dataclasses.asdict(self.train),
               "algos": {k: copy.deepcopy(dict(v)) for k, v in self.algos.items()},
               "safety_filter": dataclasses.asdict(self.safety_filter)}
        return out

    def replace(self, **changes: Any) -> ExperimentConfig:
        return dataclasses.replace(self, **changes)


def env_to_dict(env: Any) -> dict[str, Any]:
    """The experiment keys of an ``EVChargingGridConfig`` as plain data (stations as dicts)."""
    out = {}
    for f in dataclasses.fields(env):
        if f.name in SCENARIO_ENV_KEYS:
            continue
        value = getattr(env, f.name)
        if f.name == "stations" and value is not None:
            value = [dataclasses.asdict(st) for st in value]
        out[f.name] = value
    return out


def with_overrides(config: ExperimentConfig, *, algo: str | None = None, seed: int | None = None,
                   episodes: int | None = None, timesteps: int | None = None, beta: float | None = None,
                   voltage_model: str | None = None, data_dir: str | None = None, preset: str | None = None,
                   algo_params: Mapping[str, Mapping[str, Any]] | None = None,
                   env: Mapping[str, Any] | None = None, data: Mapping[str, Any] | None = None,
                   train: Mapping[str, Any] | None = None, safety_filter: Mapping[str, Any] | None = None,
                   source: str = "overrides") -> ExperimentConfig:
    """``config`` with the given settings changed (``None`` = keep), validated again.

    The one place where command-line, sweep, tuning and ablation overrides are applied:
    ``episodes`` clears ``timesteps`` (an explicit budget in days replaces one in steps);
    ``algo_params``, ``env``, ``data`` and ``train`` update their sections key by key.
    """
    raw = config.to_dict()
    if algo is not None:
        raw["algo"] = algo
    if seed is not None:
        raw["seed"] = seed
    if timesteps is not None:
        raw["train"]["timesteps"] = timesteps
    if episodes is not None:
        raw["train"]["episodes"] = episodes
        raw["train"]["timesteps"] = None
    if beta is not None:
        raw["env"]["beta"] = beta
    if voltage_model is not None:
        raw["env"]["voltage_model"] = voltage_model
    if data_dir is not None:
        raw["data"]["dir"] = data_dir
    if preset is not None:
        raw["data"]["preset"] = preset
    for name, params in (algo_params or {}).items():
        raw["algos"].setdefault(name, {}).update(copy.deepcopy(dict(params)))
    raw["env"].update(env or {})
    raw["data"].update(data or {})
    raw["train"].update(train or {})
    raw["safety_filter"].update(safety_filter or {})
    return config_from_dict(raw, source=source)


def _check_cost_limit(params: Mapping[str, Any]) -> None:
    """SACL takes its budget from exactly one of ``cost_limit`` (a number) and ``cost_limit_fraction``."""
    limit, fraction = params.get("cost_limit"), params.get("cost_limit_fraction")
    if (limit is None) == (fraction is None):
        raise ValueError("algos.sacl: set exactly one of cost_limit (the daily safety-cost budget d) and "
                         f"cost_limit_fraction (d as a fraction of uncontrolled charging's), got cost_limit={limit!r}, "
                         f"cost_limit_fraction={fraction!r}")


def algo_class(algo: str):
    """The model class of ``algo``: :class:`~evsafe.algos.SACLagrangian`, SB3's ``SAC`` or ``DDPG``."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    return ALGO_TABLE[algo].model_class()


def validate_algo_params(algo: str, params: Mapping[str, Any], where: str) -> None:
    """Reject hyperparameter keys that the algorithm's constructor does not take, and values of the
    wrong type or range (:mod:`evsafe.training.hyperparameters`), naming ``<where>.<key>``."""
    if algo not in ALGOS:
        raise ValueError(f"{where}: unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    if not isinstance(params, Mapping):
        raise ValueError(f"{where}: expected a mapping of hyperparameters, got {type(params).__name__}")
    accepted = set(inspect.signature(algo_class(algo).__init__).parameters) - _RESERVED_ALGO_KEYS - {"self"}
    accepted |= ALGO_TABLE[algo].extra_keys
    for key in params:
        if key not in accepted:
            raise ValueError(f"{where}.{key}: unknown hyperparameter for {algo} (accepted: {', '.join(sorted(accepted))})")
    check_hyperparameters(params, where)


def _typed(cls, data: Any, where: str):
    """Build dataclass ``cls`` from a mapping, naming unknown keys and wrong types."""
    if data is None:
        return cls()
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in known:
            raise ValueError(f"{where}.{key}: unknown key (known: {', '.join(known)})")
    kwargs = {}
    for key, value in data.items():
        default = getattr(cls(), key) if key in known else None
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ValueError(f"{where}.{key}: expected true/false, got {value!r}")
        if isinstance(default, int) and not isinstance(default, bool):
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{where}.{key}: expected an integer, got {value!r}")
        if isinstance(default, float) and (not isinstance(value, (int, float)) or isinstance(value, bool)):
            raise ValueError(f"{where}.{key}: expected a number, got {value!r}")
        kwargs[key] = value
    return cls(**kwargs)


def build_env_config(params: Mapping[str, Any], where: str = "env"):
    """The :class:`evsafe.envs.EVChargingGridConfig` of an experiment's ``env:`` section:
    :data:`DEFAULT_ENV` with ``params`` on top. Unknown keys, the scenario-building keys of
    :data:`SCENARIO_ENV_KEYS` and bad values (the config's own validation, which names the
    field) raise ``ValueError``."""

    known = {f.name for f in dataclasses.fields(EVChargingGridConfig)} - SCENARIO_ENV_KEYS
    for key in params:
        if key in SCENARIO_ENV_KEYS:
            raise ValueError(f"{where}.{key}: sets the scenarios of gymnasium.make only; an experiment takes its "
                             f"days from data: (dir, sessions, prices, solar, preset, split_seed, validation_days)")
        if key not in known:
            raise ValueError(f"{where}.{key}: unknown env setting (known: {', '.join(sorted(known))})")
    try:
        return EVChargingGridConfig(**{**DEFAULT_ENV, **params})
    except (ValueError, TypeError) as err:
        raise ValueError(f"{where}: {err}") from None


def config_from_dict(raw: Mapping[str, Any], source: str = "<dict>") -> ExperimentConfig:
    """Validate a plain mapping (from YAML or code) into an :class:`ExperimentConfig`.

    Errors are ``ValueError`` messages of the form ``"<source>: <key path>: <problem>"``.
    """
    try:
        if not isinstance(raw, Mapping):
            raise ValueError(f"expected a mapping at the top level, got {type(raw).__name__}")
        top = {f.name for f in dataclasses.fields(ExperimentConfig)}
        for key in raw:
            if key == "cost_penalty_mu":
                raise ValueError("cost_penalty_mu: now a hyperparameter of the penalty baselines: "
                                 "set algos.sac.cost_penalty_mu / algos.ddpg.cost_penalty_mu")
            if key not in top:
                raise ValueError(f"{key}: unknown key (known: {', '.join(sorted(top))})")
        env = raw.get("env") or {}
        if not isinstance(env, Mapping):
            raise ValueError(f"env: expected a mapping, got {type(env).__name__}")
        algos = raw.get("algos") or {}
        if not isinstance(algos, Mapping):
            raise ValueError(f"algos: expected a mapping, got {type(algos).__name__}")
        return ExperimentConfig(
            algo=raw.get("algo", "sacl"),
            seed=raw.get("seed", 0),  # type and range checked by ExperimentConfig
            env=build_env_config(env),
            data=_typed(DataConfig, raw.get("data"), "data"),
            train=_typed(TrainConfig, raw.get("train"), "train"),
            algos=_merge_algos(algos),
            safety_filter=_typed(SafetyFilterConfig, raw.get("safety_filter"), "safety_filter"),
        )
    except (ValueError, TypeError) as err:
        raise ValueError(f"{source}: {err}") from None


def _merge_algos(overrides: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Built-in hyperparameters with ``overrides`` applied key by key (unknown algorithms rejected)."""
    merged = copy.deepcopy(DEFAULT_ALGOS)
    for algo, params in overrides.items():
        if algo not in ALGOS:
            raise ValueError(f"algos.{algo}: unknown algorithm (choose from {', '.join(ALGOS)})")
        if params is not None and not isinstance(params, Mapping):
            raise ValueError(f"algos.{algo}: expected a mapping of hyperparameters, got {type(params).__name__}")
        merged[algo].update(params or {})
    return merged


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment YAML file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {path} does not exist")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    return config_from_dict(raw or {}, source=str(path))


def save_config(config: ExperimentConfig, path: str | Path) -> None:
    atomic.write_text(path, yaml.safe_dump(config.to_dict(), sort_keys=False))
