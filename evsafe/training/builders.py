"""What an experiment's run folder and config build, without the trainer: the scenario set,
the env config and the saved model. :mod:`evsafe.evaluation`, :mod:`evsafe.figures` and the
sweep import these; only :mod:`evsafe.training.run` trains."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from evsafe.training.config import ExperimentConfig, algo_class, load_config


def build_scenarios(config: ExperimentConfig, carve: bool = True):
    """The :class:`evsafe.data.ScenarioSet` of a config: real files where given, else the
    embedded default; with ``data.validation_days > 0`` (and ``carve``) the validation set carved
    from its train days (``ScenarioSet.carve_validation``: its ``test`` split is the validation
    days). ``carve=False`` gives the full set, whose test days a run is finally judged on."""
    from evsafe.data import ScenarioSet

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
    ``train.base_cache_dir``), or ``env`` itself without a base."""
    if config.train.base == "none":
        return env
    from evsafe.baselines import reference_policy
    from evsafe.envs.residual import BaseActionCache, ResidualAction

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


def load_model(path: str | Path, env: Any = None):
    """Load ``model.zip`` of a run folder (or a model file) with the class recorded in its config."""
    path = Path(path)
    run_dir = path if path.is_dir() else path.parent
    model_path = path / "model.zip" if path.is_dir() else path
    if not model_path.is_file():
        raise ValueError(f"{path} is neither a run folder with model.zip nor a model file")
    config_path = run_dir / "config.yaml"
    if not config_path.exists():
        raise ValueError(f"{model_path}: no config.yaml beside it to tell which algorithm saved it")
    return load_algorithm(algo_class(load_config(config_path).algo), model_path, env=env)
