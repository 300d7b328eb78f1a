"""Experiment configuration (YAML -> dataclasses) and training runs with checkpoints and resume."""

from evsafe.training.config import ExperimentConfig, config_from_dict, load_config, save_config

__all__ = ["ExperimentConfig", "config_from_dict", "load_config", "save_config"]
