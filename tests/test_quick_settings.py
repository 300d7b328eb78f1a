"""``evsafe reproduce --quick``: what the quick settings change, and the shadow base cache shards."""

from __future__ import annotations

from pathlib import Path

from evsafe.reproduce import (
    QUICK_OVERRIDES,
    BaseCacheSpec,
    base_cache_specs,
    quick_config,
    sweep_specs,
)
from evsafe.training.config import ExperimentConfig, config_from_dict, with_overrides
from tests.helpers import TINY


def test_quick_settings_shrink_the_embedded_default_to_twenty_days():
    config = quick_config()
    assert config.data.n_days == QUICK_OVERRIDES["data"]["n_days"] == 20
    assert config.data.validation_days == 3
    assert config.train.episodes == 20
    full = ExperimentConfig()
    assert config.env == full.env and config.data.preset == full.data.preset  # same formulation


def test_quick_settings_never_enlarge_a_smaller_config():
    config = quick_config(config_from_dict(TINY, source="tiny"))
    assert (config.data.n_days, config.data.validation_days) == (5, 1)


def test_quick_settings_keep_the_days_of_data_files(shared_data):
    config = quick_config(with_overrides(ExperimentConfig(), data_dir=str(shared_data)))
    assert config.data.n_days is None  # data.n_days sizes the embedded default only
    assert config.data.validation_days == 3


def test_one_cache_shard_per_worker_when_the_sweep_has_residual_runs(tmp_path: Path):
    base = config_from_dict(TINY, source="tiny")
    residual = sweep_specs(base, 1, False, tmp_path, residual_base="mpc")
    shards = base_cache_specs(residual, n_shards=2)
    assert [(s.shard, s.n_shards) for s in shards] == [(0, 2), (1, 2)]
    assert all(isinstance(s, BaseCacheSpec) for s in shards)
    assert shards[0].config["train"]["base"] == "mpc"
    assert shards[0].config["train"]["base_cache_dir"] == str((tmp_path / "base_cache").resolve())
    assert base_cache_specs(sweep_specs(base, 1, False, tmp_path, residual_base="none"), n_shards=2) == []
