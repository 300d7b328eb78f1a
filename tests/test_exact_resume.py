"""Exact resume: a run killed with SIGKILL during a day, during an evaluation or while writing a
checkpoint, then resumed, gives the uninterrupted run's episodes.csv, learning curves and weights
bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
import yaml

from evsafe.training.builders import load_model
from evsafe.training.config import config_from_dict
from evsafe.training.run import latest_checkpoint, resume, train
from tests.helpers import TINY

REPO = Path(__file__).resolve().parents[1]
#: SACL on two env copies (the batched env), 8 training days (4 per copy), a checkpoint every 2
#: days (192 steps: one day per copy), held-out evaluations every 2 days with model selection on
#: the validation day
CONFIG = {**TINY, "algo": "sacl",
          "train": {**TINY["train"], "episodes": 8, "n_envs": 2, "checkpoint_every_episodes": 2,
                    "eval_every_episodes": 2}}
COMPARED = ("episodes.csv", "learning_curve.csv", "validation_curve.csv")

#: The killed run: ``train`` in a subprocess whose ``KILL`` hook sends itself SIGKILL at one point.
KILLED_RUN = textwrap.dedent('''
    import os, signal, sys
    from pathlib import Path
    sys.path.insert(0, {repo!r})
    from evsafe import atomic
    from evsafe.training import run
    from evsafe.training.config import load_config

    where, run_dir = sys.argv[1], Path(sys.argv[2])
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)
    if where == "day":  # in the middle of the fourth (last) day of each copy, after the checkpoint at 576 steps
        step = run.EpisodeMetricsCallback._on_step
        def on_step(self):
            if self.num_timesteps >= 3 * 2 * 96 + 2 * 40:
                die()
            return step(self)
        run.EpisodeMetricsCallback._on_step = on_step
    elif where == "evaluation":  # inside the validation evaluation at 576 steps (two evaluations every 192)
        evaluate, calls = run.evaluate, []
        def killing_evaluate(*args, **kwargs):
            calls.append(1)
            if len(calls) == 8:
                die()
            return evaluate(*args, **kwargs)
        run.evaluate = killing_evaluate
    elif where == "checkpoint":  # the third checkpoint's replay buffer half written under its temporary name
        write_with = atomic.write_with
        def killing_write(path, writer):
            if Path(path).name == "replay_buffer_576_steps.pkl":
                tmp = atomic.temporary_path(path)
                writer(tmp)
                tmp.write_bytes(tmp.read_bytes()[: tmp.stat().st_size // 2])
                die()
            return write_with(path, writer)
        run.atomic.write_with = killing_write
    run.train(load_config(run_dir.parent / "config.yaml"), run_dir)
''')


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("uninterrupted")
    return train(config_from_dict(CONFIG, source="exact resume"), root / "run")


def _weights(path: Path) -> dict[str, torch.Tensor]:
    model = load_model(path)
    return {**{f"policy.{k}": v for k, v in model.policy.state_dict().items()},
            "lambda": torch.tensor(model.lagrange_multiplier)}


@pytest.mark.slow
@pytest.mark.parametrize("where", ["day", "evaluation", "checkpoint"])
def test_a_run_killed_anywhere_resumes_into_the_uninterrupted_run(where, uninterrupted, tmp_path):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(CONFIG))
    run_dir = tmp_path / "run"
    script = tmp_path / "killed.py"
    script.write_text(KILLED_RUN.format(repo=str(REPO)))
    killed = subprocess.run([sys.executable, str(script), where, str(run_dir)], capture_output=True, text=True,
                            timeout=600)
    assert killed.returncode == -9, killed.stderr[-2000:]  # it died by SIGKILL, at the chosen point
    assert not json.loads((run_dir / "run.json").read_text())["finished"]
    model_zip, _ = latest_checkpoint(run_dir)
    # the newest complete checkpoint: 576 steps, or 384 when the one at 576 was not yet written
    # (killed in the evaluation at 576 steps, which comes before that checkpoint) or half written
    assert model_zip.name == ("model_576_steps.zip" if where == "day" else "model_384_steps.zip")
    resume(run_dir)
    for name in COMPARED:
        assert (run_dir / name).read_bytes() == (uninterrupted / name).read_bytes(), name
    for name in ("model.zip", "final_model.zip"):
        ours, theirs = _weights(run_dir / name), _weights(uninterrupted / name)
        assert ours.keys() == theirs.keys()
        assert all(torch.equal(ours[k], theirs[k]) for k in ours), name
