"""Atomic writes and checkpoint fall-back: a damaged newest checkpoint resumes from the previous one."""

from __future__ import annotations

import json
import os

import pandas as pd
import pytest
import yaml

from evsafe import atomic
from evsafe.cli import main
from evsafe.training.run import KEPT_CHECKPOINTS, latest_checkpoint

#: Four one-day episodes with a checkpoint after each but the last (small networks: about a second per day).
TINY = {
    "data": {"preset": "paper", "n_days": 5, "validation_days": 1},
    "train": {"episodes": 4, "eval_every_episodes": 1, "eval_days": 1, "checkpoint_every_episodes": 1, "n_envs": 1},
    "algos": {"sac": {"learning_starts": 48, "batch_size": 32, "net_arch": [16], "buffer_size": 2000}},
}


def test_atomic_write_keeps_the_old_content_when_the_writer_fails(tmp_path):
    target = tmp_path / "table.csv"
    atomic.write_text(target, "old\n")

    def half_then_crash(tmp):
        tmp.write_text("ne")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic.write_with(target, half_then_crash)
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]  # no temporary file left
    # the temporary name keeps the suffix (savefig and SB3's save pick the format from it)
    assert atomic.temporary_path(target).suffix == ".csv" and atomic.temporary_path(target).name.startswith(".")
    stale = atomic.temporary_path(tmp_path / "model.zip")
    stale.write_bytes(b"half")
    assert atomic.remove_stale(tmp_path) == [stale] and not stale.exists()


def _interrupted_run(tmp_path, monkeypatch):
    """A SAC run killed (an exception) after its third checkpoint, before it was marked finished."""
    from evsafe.training import run as run_mod

    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    run = tmp_path / "run"
    save = run_mod.save_checkpoint

    def save_then_die_at_288(model, run_dir):
        path = save(model, run_dir)
        if model.num_timesteps >= 288:
            raise KeyboardInterrupt("killed")
        return path

    monkeypatch.setattr(run_mod, "save_checkpoint", save_then_die_at_288)
    with pytest.raises(KeyboardInterrupt):
        main(["train", "--algo", "sac", "--config", str(config), "--out", str(run), "--no-progress"])
    monkeypatch.undo()
    return run


def test_checkpoints_keep_the_previous_pair_and_a_damaged_newest_falls_back(tmp_path, monkeypatch, capsys):
    run = _interrupted_run(tmp_path, monkeypatch)
    kept = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert kept == ["model_192_steps.zip", "model_288_steps.zip", "replay_buffer_192_steps.pkl",
                    "replay_buffer_288_steps.pkl", "resume_state_192_steps.pkl",
                    "resume_state_288_steps.pkl"], kept  # KEPT_CHECKPOINTS newest checkpoints
    assert KEPT_CHECKPOINTS == 2
    model_zip, buffer = latest_checkpoint(run)
    assert model_zip.name == "model_288_steps.zip"
    with open(buffer, "r+b") as f:  # cut the newest replay buffer to half, as a crash outside evsafe might
        f.truncate(os.path.getsize(buffer) // 2)
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "checkpoint at 288 steps" in err and "is damaged" in err and "trying the previous one" in err
    assert "Traceback" not in err
    status = json.loads((run / "run.json").read_text())
    assert status["finished"] is True and status["completed_timesteps"] == 384
    assert list(pd.read_csv(run / "episodes.csv")["timesteps"]) == [96, 192, 288, 384]  # days 3-4 re-run from 192


def test_resume_with_no_usable_checkpoint_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    run = _interrupted_run(tmp_path, monkeypatch)
    for path in (run / "checkpoints").glob("model_*_steps.zip"):
        path.write_bytes(b"garbage")
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--no-progress"]) != 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("evsafe: error:") and "no usable checkpoint" in lines[-1], lines
    assert not any("Traceback" in line for line in lines)
