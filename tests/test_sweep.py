"""Sweep backends: local and Ray give byte-identical tables; failed runs are retried, then reported."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from evsafe.reproduce import ReproduceOptions, reproduce
from evsafe.sweep import map_runs
from evsafe.training.config import load_config

TINY = {
    # the paper's 20 chargers and 5 days (4 train, 1 test): the reference policies (MPC, AC oracle) stay quick
    "data": {"preset": "paper", "n_days": 5, "validation_days": 1},
    "train": {"episodes": 1, "eval_every_episodes": 0, "checkpoint_every_episodes": 0, "n_envs": 1,
              "select_model": "final"},
    "algos": {a: {"learning_starts": 48, "batch_size": 32, "net_arch": [32, 32], "buffer_size": 500}
              for a in ("sacl", "sac", "ddpg")},
}


def _config(tmp_path: Path, **algo_overrides):
    raw = yaml.safe_load(yaml.safe_dump(TINY))
    for algo, params in algo_overrides.items():
        raw["algos"][algo].update(params)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_config(path)


def test_map_runs_rejects_bad_backend_and_workers():
    with pytest.raises(ValueError, match="unknown sweep backend 'slurm'"):
        map_runs(str, [1], backend="slurm")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        map_runs(str, [1], workers=0)


def test_local_process_pool_keeps_spec_order():
    assert map_runs(_square, [3, 1, 2], backend="local", workers=2) == [{"x": 9}, {"x": 1}, {"x": 4}]


def _square(x: int) -> dict:
    return {"x": x * x}


@pytest.mark.slow
def test_failed_run_is_retried_once_then_reported(tmp_path):
    # each value passes its own type rule, but SACLagrangian refuses the pair (a cap below the start)
    config = _config(tmp_path, sacl={"lambda_init": 1.0, "lambda_max": 0.5})
    out = tmp_path / "res"
    reproduce(ReproduceOptions(seeds=1, beta_sweep=False, residual_base="none"), out_dir=out, base_config=config)
    runs = pd.read_csv(out / "runs.csv")
    failed = runs[runs["algo"] == "sacl"].iloc[0]
    assert failed["status"] == "failed" and "lambda_max" in failed["error"]
    table = pd.read_csv(out / "table1.csv").set_index("policy")
    assert table.loc["sacl", "failed"] == 1 and table.loc["sacl", "seeds"] == 0
    assert table.loc["sac", "seeds"] == 1 and table.loc["sac", "failed"] == 0
    assert "(1 failed)" in (out / "table1.md").read_text()
    # the reference policies ran in the workers' pool: the same totals as evaluated here, in-process
    from evsafe.training.evaluate import evaluate_baseline

    for name in ("mpc", "rule_based"):
        direct = evaluate_baseline(name, config, safety_filter=False).totals
        assert table.loc[name, "cost_aud"] == pytest.approx(float(direct["cost_aud"]), rel=1e-5)
        assert table.loc[name, "vvn"] == float(direct["vvn"])
    assert (out / "baselines" / "mpc").is_dir() and (out / "baselines" / "rule_based+filter").is_dir()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one local Ray instance at a time
def test_ray_and_local_backends_write_identical_tables(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'evsafe[ray]')")
    config = _config(tmp_path)
    local, ray_out = tmp_path / "local", tmp_path / "ray"
    options = dict(seeds=1, beta_sweep=False, filtered_training_seeds=0, residual_base="none")
    reproduce(ReproduceOptions(**options), out_dir=local, base_config=config)
    reproduce(ReproduceOptions(**options, backend="ray", workers=2), out_dir=ray_out, base_config=config)
    assert (local / "table1.csv").read_bytes() == (ray_out / "table1.csv").read_bytes()
    runs = pd.read_csv(ray_out / "runs.csv")
    assert (runs["status"] == "ok").all() and len(runs) == 3


@pytest.mark.slow
def test_a_sweep_started_again_reuses_every_finished_task_and_writes_the_same_table(tmp_path, monkeypatch):
    from evsafe import reproduce as reproduce_mod

    config = _config(tmp_path)
    out = tmp_path / "res"
    # one worker, in this process, so that the counting below sees every task
    options = ReproduceOptions(seeds=1, beta_sweep=False, filtered_training_seeds=0, residual_base="none", workers=1)
    reproduce(options, out_dir=out, base_config=config)
    first = (out / "table1.csv").read_bytes()
    runs = pd.read_csv(out / "runs.csv")
    # an interrupted sweep: one run lost its result (killed during its evaluation) and is unfinished
    victim = out / runs["run_dir"].iloc[0]
    (victim / reproduce_mod.SWEEP_RESULT).unlink()
    status = json.loads((victim / "run.json").read_text())
    (victim / "run.json").write_text(json.dumps({**status, "finished": False}))
    calls = []
    real_run_one, real_baseline = reproduce_mod.run_one, reproduce_mod.run_baseline
    monkeypatch.setattr(reproduce_mod, "run_one", lambda spec: calls.append(spec.name) or real_run_one(spec))
    monkeypatch.setattr(reproduce_mod, "run_baseline", lambda spec: calls.append(spec.label) or real_baseline(spec))
    reproduce(options, out_dir=out, base_config=config)
    assert calls == [victim.name]  # only the interrupted run ran again; every reference row was reused
    assert (out / "table1.csv").read_bytes() == first
    # other settings in the same folder are not mistaken for the finished ones
    calls.clear()
    other = _config(tmp_path, sacl={"learning_starts": 60})
    reproduce(options, out_dir=out, base_config=other)
    assert set(runs["run_dir"].map(lambda d: Path(d).name)) <= set(calls)  # every run trained again


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one local Ray instance at a time
def test_ray_retries_a_task_whose_worker_died(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'evsafe[ray]')")
    marker = str(tmp_path / "died_once")

    def die_once_then_square(x: int) -> dict:  # pickled by value (a closure), so Ray's workers need no test module
        import os

        if x == 2 and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies, as under SIGKILL or the OOM killer
        return {"x": x * x}

    assert map_runs(die_once_then_square, [1, 2, 3], backend="ray", workers=2) == [{"x": 1}, {"x": 4}, {"x": 9}]
    assert Path(marker).exists()  # the task died once and Ray ran it again
