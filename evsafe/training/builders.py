"""What an experiment's run folder and config build, without the trainer: the scenario set,
the env config and the saved model. :mod:`evsafe.evaluation`, :mod:`evsafe.figures` and the
sweep import these; only :mod:`evsafe.training.run` trains."""

from __future__ import annotations

import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

from evsafe.baselines import reference_policy
from evsafe.baselines.mpc_tuning import MPCTuning
from evsafe.data import ScenarioSet
from evsafe.envs.residual import BaseActionCache, ResidualAction
from evsafe.training.config import ExperimentConfig, algo_class, load_config


def build_scenarios(config: ExperimentConfig, carve: bool = True):
    """The :class:`evsafe.data.ScenarioSet` of a config: real files where given, else the
    embedded default; with ``data.validation_days > 0`` (and ``carve``) the validation set carved
    from its train days (``ScenarioSet.carve_validation``: its ``test`` split is the validation
    days). ``carve=False`` gives the full set, whose test days a run is finally judged on."""

    files = config.data.resolved_files()
    kwargs: dict[str, Any] = {"seed": config.data.split_seed, "dt_h": config.env.dt_h, "preset": config.data.preset}
    if config.env.stations is not None:
        kwargs["stations"] = config.env.stations
    if all(v is None for v in files.values()):
        if config.data.n_days is not None:
            kwargs["n_days"] = config.data.n_days
        scenarios = ScenarioSet.default(**kwargs)
    else:
        if config.data.n_days is not None:
            raise ValueError("data.n_days applies to the embedded default only, not to data files")
        scenarios = ScenarioSet.from_files(**files, **kwargs)
    if carve and config.data.validation_days > 0:
        n_train = len(scenarios.train)
        if config.data.validation_days >= n_train:
            raise ValueError(
                f"data.validation_days={config.data.validation_days} leaves no training day: the data ({scenarios.source}) "
                f"has {n_train} train day(s); set data.validation_days to at most {n_train - 1} (0: no validation split)")
        scenarios = scenarios.carve_validation(config.data.validation_days, seed=config.data.split_seed)
    return scenarios


def env_config(config: ExperimentConfig, **overrides: Any):
    """The :class:`~evsafe.envs.EVChargingGridConfig` of an experiment with ``overrides`` applied
    (its ``preset`` is the experiment's ``data.preset``, so env and scenarios name the same one)."""
    return config.env.replace(preset=config.data.preset, **overrides)


def reference_env_config(config: ExperimentConfig, **overrides: Any):
    """:func:`env_config` in the paper's action mapping (per-charger power actions, one trading
    action per station), the one the reference policies act in: they compute physical charger
    powers, whatever mapping the RL runs train on; every metric comes from the same physics."""
    return env_config(config, action_mode="power", action_granularity="charger", trading="agent", **overrides)


def system_env_config(config: ExperimentConfig, **overrides: Any):
    """The env configuration the learner of ``config`` acts in: :func:`env_config`, or with
    ``train.base`` set :func:`reference_env_config` (the residual wrapper takes power actions)."""
    if config.train.base != "none":
        return reference_env_config(config, **overrides)
    return env_config(config, **overrides)


def wrap_residual(env: Any, config: ExperimentConfig, cache: Any = None):
    """``env`` behind :class:`~evsafe.envs.ResidualAction` on the base ``train.base`` (``train.base_mode``;
    ``cache``: a shared :class:`~evsafe.envs.BaseActionCache`, default a new one on
    ``train.base_cache_dir``), behind :class:`~evsafe.baselines.mpc_tuning.MPCTuning` for
    ``train.base_route: mpc_tuning``, or ``env`` itself without a base."""
    if config.train.base == "none":
        return env
    if config.train.base_route == "mpc_tuning":  # the learner tunes the MPC, which acts live
        return MPCTuning(env, reference_policy("mpc"))
    if cache is None:
        cache = BaseActionCache(config.train.base_cache_dir)

    return ResidualAction(env, reference_policy(config.train.base), base_mode=config.train.base_mode, cache=cache,
                          scale=config.train.residual_scale)


def load_algorithm(cls: type, path: str | Path, **kwargs: Any):
    """``cls.load(path, device="cpu", **kwargs)`` without SB3's spurious n-step warning.

    A model saved with ``n_steps > 1`` stores the n-step buffer class it built; on load SB3 sees
    that class as a "custom" buffer and warns that ``n_steps`` is ignored, although the stored
    ``replay_buffer_kwargs`` carry ``n_steps`` and ``gamma`` and the n-step returns are intact
    (checked below, so a model whose buffer really lost them still raises).
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom `replay_buffer_class`")
        model = cls.load(path, device="cpu", **kwargs)
    n_steps = getattr(model, "n_steps", 1)
    if n_steps > 1 and model.replay_buffer_kwargs.get("n_steps") != n_steps:
        raise ValueError(f"{path}: saved with n_steps={n_steps} but its replay buffer is not an n-step buffer")
    return model


def saved_algorithm(model_path: str | Path) -> str:
    """The name of the SB3 algorithm class that saved ``model_path`` (an SB3 ``.zip``), read from its
    ``data`` member without loading it: from the policy's module (``SAC``, ``TD3``, ``DQN``, ...; SB3
    stores no algorithm name), ``DDPG`` for a TD3 policy with DDPG's fixed ``policy_delay = 1`` and
    ``target_noise_clip = 0``, and ``SACLagrangian`` for evsafe's policy.

    :raises ValueError: naming the file if it is not an SB3 model archive
    """
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        module = str(data["policy_class"]["__module__"])
    except (zipfile.BadZipFile, KeyError, TypeError, json.JSONDecodeError, OSError) as err:
        raise ValueError(f"{model_path}: not a Stable-Baselines3 model archive ({type(err).__name__}: {err})") from None
    if module == "evsafe.algos.policies":
        return "SACLagrangian"
    name = module.split(".")[-2].upper() if module.startswith("stable_baselines3.") else module
    if name == "TD3" and data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0:
        return "DDPG"
    return name


def load_model(path: str | Path, env: Any = None):
    """Load ``model.zip`` of a run folder (or a model file) with the class recorded in its config.

    :raises ValueError: (one line) if the file was saved by another algorithm than the config's,
        naming both
    """
    path = Path(path)
    run_dir = path if path.is_dir() else path.parent
    model_path = path / "model.zip" if path.is_dir() else path
    if not model_path.is_file():
        raise ValueError(f"{path} is neither a run folder with model.zip nor a model file")
    config_path = run_dir / "config.yaml"
    if not config_path.exists():
        raise ValueError(f"{model_path}: no config.yaml beside it to tell which algorithm saved it")
    algo = load_config(config_path).algo
    cls = algo_class(algo)
    saved = saved_algorithm(model_path)
    if saved != cls.__name__:
        raise ValueError(f"{model_path}: saved by {saved}, but {config_path} says algo: {algo} ({cls.__name__}); "
                         "put the run's own model there")
    return load_algorithm(cls, model_path, env=env)


def check_model_spaces(model: Any, env: Any, model_path: str | Path) -> None:
    """Refuse (one line, naming both) a model whose observation or action space differs from ``env``'s."""
    def describe(space: Any) -> str:
        if hasattr(space, "spaces") and isinstance(space.spaces, dict):
            return "Dict(" + ", ".join(f"{k}: {describe(v)}" for k, v in space.spaces.items()) + ")"
        return f"{type(space).__name__}(shape={getattr(space, 'shape', None)}, dtype={getattr(space, 'dtype', None)})"

    for name in ("observation_space", "action_space"):
        mine, theirs = getattr(model, name), getattr(env, name)
        if mine != theirs:
            a, b = describe(mine), describe(theirs)
            detail = f"{a} against {b}" if a != b else f"{a} with other bounds"
            raise ValueError(f"{model_path}: the model's {name} does not match the run's env: {detail}")
