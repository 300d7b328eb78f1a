"""End to end through the ``evsafe`` command line on a tiny budget, and its error paths."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from evsafe.cli import main
from evsafe.training.config import ExperimentConfig, load_config
from tests.helpers import TINY

REPO = Path(__file__).resolve().parents[1]

@pytest.fixture
def tiny_config(tmp_path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one line, no traceback
    return err


@pytest.mark.parametrize("algo", ["sacl", "sac", "ddpg"])
def test_train_writes_model_tensorboard_and_config_then_evaluate(algo, tmp_path, tiny_config, capsys):
    run = tmp_path / algo
    assert main(["train", "--algo", algo, "--config", str(tiny_config), "--out", str(run), "--no-progress",
                 "--seed", "3", "--beta", "0.25"]) == 0
    assert (run / "model.zip").is_file()
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    config = load_config(run / "config.yaml")
    assert config.algo == algo and config.seed == 3 and config.env.beta == 0.25
    episodes = pd.read_csv(run / "episodes.csv")
    assert list(episodes["timesteps"]) == [96, 192]
    assert json.loads((run / "run.json").read_text())["finished"] is True

    from evsafe.training.run import load_model

    model = load_model(run)
    assert type(model).__name__ == {"sacl": "SACLagrangian", "sac": "SAC", "ddpg": "DDPG"}[algo]

    capsys.readouterr()
    assert main(["evaluate", str(run)]) == 0
    captured = capsys.readouterr()
    assert f"| {algo} |" in captured.out
    assert "test days (ac)" in captured.err and "1/1" in captured.err  # the progress bar (AC judges)
    assert "1/1" not in captured.out
    days = pd.read_csv(run / "evaluation" / "ac" / "days.csv")
    assert len(days) == 1  # every test day of the config's 5-day scenario set
    assert config.data.preset == "paper" and config.data.n_days == 5


def test_resume_continues_from_the_last_checkpoint(tmp_path, tiny_config, monkeypatch):
    from evsafe.training import run as run_mod

    run = tmp_path / "interrupted"
    original = run_mod.EpisodeMetricsCallback._on_step

    def crash_after_first_day(self):
        if self.num_timesteps > 150:
            raise KeyboardInterrupt("simulated crash")
        return original(self)

    monkeypatch.setattr(run_mod.EpisodeMetricsCallback, "_on_step", crash_after_first_day)
    with pytest.raises(KeyboardInterrupt):
        main(["train", "--algo", "sacl", "--config", str(tiny_config), "--out", str(run), "--no-progress"])
    status = json.loads((run / "run.json").read_text())
    assert status["finished"] is False and status["completed_timesteps"] == 96
    monkeypatch.setattr(run_mod.EpisodeMetricsCallback, "_on_step", original)

    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    status = json.loads((run / "run.json").read_text())
    assert status["finished"] is True and status["completed_timesteps"] == 192
    assert list(pd.read_csv(run / "episodes.csv")["timesteps"]) == [96, 192]
    # the checkpoint the run resumed from holds every transition of its first day and its resume state
    from evsafe.algos import SACLagrangian

    model = SACLagrangian.load(run / "checkpoints" / "model_96_steps.zip", device="cpu")
    model.load_replay_buffer(run / "checkpoints" / "replay_buffer_96_steps.pkl")
    assert model.replay_buffer.size() == 96
    assert (run / "checkpoints" / "resume_state_96_steps.pkl").exists()


@pytest.mark.slow
def test_reproduce_quick_writes_table_and_figures(tmp_path, tiny_config):
    out = tmp_path / "results"
    assert main(["reproduce", "--quick", "--config", str(tiny_config), "--episodes", "1", "--seeds", "1",
                 "--out", str(out)]) == 0
    table = pd.read_csv(out / "table1.csv")
    assert list(table["policy"]) == ["sacl", "sacl+filter", "sac", "sac+filter", "ddpg", "ddpg+filter",
                                     "sacl (residual on mpc)", "sacl (residual on mpc)+filter",
                                     "sac (residual on mpc)", "sac (residual on mpc)+filter",
                                     "ddpg (residual on mpc)", "ddpg (residual on mpc)+filter", "uncontrolled",
                                     "uncontrolled+filter", "rule_based", "rule_based+filter", "mpc", "mpc+filter",
                                     "oracle", "oracle_unconstrained", "sacl+filter (filtered training)",
                                     "sac+filter (filtered training)"]
    by_policy = table.set_index("policy")
    for name in ("sacl", "uncontrolled", "rule_based"):  # the safety filter never adds violations here
        assert by_policy.loc[name + "+filter", "vvn"] <= by_policy.loc[name, "vvn"]
        assert by_policy.loc[name + "+filter", "filter_cost_aud"] == pytest.approx(
            by_policy.loc[name + "+filter", "cost_aud"] - by_policy.loc[name, "cost_aud"])
    for col in ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow", "vva_lindistflow", "cost_aud_std",
                "seeds", "oracle_gap", "floor_gap"):
        assert col in table.columns
    oracle = table.set_index("policy").loc["oracle"]
    assert oracle["oracle_gap"] == 0.0
    assert (table["oracle_gap"] >= -1e-6).all()  # the oracle is a lower bound of every policy
    floor = table.set_index("policy").loc["oracle_unconstrained"]
    assert floor["floor_gap"] == 0.0 and (table["floor_gap"] >= -1e-6).all()  # the floor of every policy
    for fig in ("fig2_reward_convergence.png", "fig3_station_power.png", "fig4_vva_histogram.png",
                "fig4_beta_sweep.png", "fig6_training_violations.png"):
        assert (out / fig).stat().st_size > 1000
    assert "| sacl |" in (out / "table1.md").read_text() and "VVN (LinDistFlow)" in (out / "table1.md").read_text()
    runs = pd.read_csv(out / "runs.csv")
    assert sorted(runs["beta"].unique()) == [0.0, 0.5, 1.0] and (runs["status"] == "ok").all()
    assert sorted(runs.loc[runs["base"] == "mpc", "algo"]) == ["ddpg", "sac", "sacl"]  # the residual learners
    assert any((out / "base_cache").glob("*.npy"))  # their shadow MPC's days, shared by the runs
    assert sorted(runs.loc[runs["safety_filter"], "algo"]) == ["sac", "sacl"]  # trained behind the filter
    sacl = runs[runs["algo"] == "sacl"]
    assert (sacl["cost_limit"] > 0).all() and (sacl["final_lambda"] >= 0).all()
    # the budget is in c_t units at each beta: VVA only at beta = 0, VVN only at beta = 1
    limits = sacl.set_index("beta")["cost_limit"]
    assert limits[0.0] < limits[1.0]


def test_experiments_table1_yaml_is_the_builtin_default(capsys):
    assert load_config(REPO / "experiments" / "table1.yaml") == ExperimentConfig()
    # the defaults live in one place: the YAML names nothing, `evsafe config` prints them all
    assert yaml.safe_load((REPO / "experiments" / "table1.yaml").read_text()) == {}
    capsys.readouterr()
    assert main(["config", "--algo", "sac"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    from evsafe.training.config import config_from_dict

    assert config_from_dict(printed, source="evsafe config") == ExperimentConfig(algo="sac")


def test_wrong_algo_name(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "ppo"])
    assert exc.value.code == 2
    assert "invalid choice: 'ppo'" in _error(capsys)


def test_missing_data_dir(tmp_path, capsys):
    assert main(["train", "--data-dir", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")]) == 2
    err = _error(capsys)
    assert "data.dir" in err and "is not a directory" in err


def test_unreadable_and_invalid_configs(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train: [unclosed\n")
    assert main(["train", "--config", str(bad)]) == 2
    assert "not valid YAML" in _error(capsys)
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("train:\n  episodez: 3\n")
    assert main(["train", "--config", str(unknown)]) == 2
    assert "train.episodez: unknown key" in _error(capsys)
    hyper = tmp_path / "hyper.yaml"
    hyper.write_text("algos:\n  sac:\n    learning_rat: 0.1\n")
    assert main(["train", "--config", str(hyper)]) == 2
    assert "algos.sac.learning_rat: unknown hyperparameter" in _error(capsys)
    env = tmp_path / "env.yaml"
    env.write_text("env:\n  betta: 0.3\n")
    assert main(["train", "--config", str(env)]) == 2
    assert "env.betta: unknown env setting" in _error(capsys)
    assert main(["train", "--config", str(tmp_path / "missing.yaml")]) == 2
    assert "does not exist" in _error(capsys)


def test_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path)]) == 2
    assert "not an evsafe run folder" in _error(capsys)
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not an evsafe run folder" in _error(capsys)


@pytest.mark.slow
def test_compare_notebook_runs_on_a_quick_sweep(tmp_path, tiny_config, monkeypatch):
    nbformat = pytest.importorskip("nbformat", reason="the dev extra (nbformat, nbclient) is not installed")
    nbclient = pytest.importorskip("nbclient", reason="the dev extra (nbformat, nbclient) is not installed")
    out = tmp_path / "results"
    assert main(["reproduce", "--quick", "--config", str(tiny_config), "--episodes", "1", "--out", str(out)]) == 0
    notebook = nbformat.read(REPO / "notebooks" / "compare.ipynb", as_version=4)
    monkeypatch.setenv("EVSAFE_RESULTS", str(out))
    client = nbclient.NotebookClient(notebook, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(REPO / "notebooks")}})
    client.execute()
    printed = "".join(o.get("text", "") for c in notebook.cells if c.cell_type == "code" for o in c.outputs)
    assert "training runs" in printed and "violating bus-steps" in printed
    assert (out / "nb_fig4.png").exists()


def test_bad_env_value_names_the_field(tmp_path, capsys):
    cfg = tmp_path / "beta.yaml"
    cfg.write_text("env:\n  beta: 1.5\n")
    assert main(["train", "--config", str(cfg)]) == 2
    assert "beta" in _error(capsys)
    assert main(["train", "--beta", "-0.5", "--out", str(tmp_path / "r")]) == 2
    assert "beta" in _error(capsys)


def test_baseline_progress_bar_and_no_progress(tmp_path, capsys):
    assert main(["baseline", "uncontrolled", "--out", str(tmp_path / "a")]) == 0
    captured = capsys.readouterr()
    assert "| uncontrolled |" in captured.out and "15/15" in captured.err
    assert main(["baseline", "uncontrolled", "--out", str(tmp_path / "b"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "| uncontrolled |" in captured.out and captured.err == ""


def test_baseline_preset_and_ac_judge(tmp_path, capsys):
    """``--preset`` picks the layout; AC judges by default, LinDistFlow sits beside it."""
    assert main(["baseline", "uncontrolled", "--preset", "paper", "--out", str(tmp_path / "p"), "--no-progress"]) == 0
    paper = pd.read_csv(tmp_path / "p" / "days.csv")
    assert main(["baseline", "uncontrolled", "--out", str(tmp_path / "s"), "--no-progress"]) == 0
    stressed = pd.read_csv(tmp_path / "s" / "days.csv")
    assert main(["baseline", "uncontrolled", "--voltage-model", "lindistflow", "--out", str(tmp_path / "l"),
                 "--no-progress"]) == 0
    lin = pd.read_csv(tmp_path / "l" / "days.csv")
    table = (tmp_path / "s" / "table.md").read_text()
    assert "VVN LinDistFlow" in table and "| ac |" in table
    # the default (stressed_spot: the stressed layout) has 160 chargers: they draw far more than the paper's 20, and
    # violate far more under AC
    assert stressed["bought_kwh"].sum() > 4 * paper["bought_kwh"].sum()
    assert stressed["vvn"].sum() >= 20 * len(stressed) > paper["vvn"].sum()
    np.testing.assert_array_equal(stressed["vvn_lindistflow"], lin["vvn"])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["baseline", "uncontrolled", "--preset", "nope"])
    assert exc.value.code == 2 and "--preset" in capsys.readouterr().err


def test_reproduce_workers_default_to_the_available_cores(tmp_path, monkeypatch, capsys):
    from evsafe import reproduce as reproduce_mod

    seen = []
    monkeypatch.setattr(reproduce_mod, "reproduce", lambda options, **kw: seen.append(options) or "table")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(7)), raising=False)  # 7 cores usable
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    assert main(["reproduce", "--workers", "3", "--out", str(tmp_path)]) == 0
    assert [o.workers for o in seen] == [7, 3]
    assert reproduce_mod.ReproduceOptions().workers == 7
    monkeypatch.delattr(os, "sched_getaffinity")  # no affinity mask (macOS, Windows): all the cores
    monkeypatch.setattr(os, "cpu_count", lambda: 5)
    assert reproduce_mod.ReproduceOptions().workers == 5
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--help"])
    assert exc.value.code == 0
    assert "default: the number of CPU cores" in " ".join(capsys.readouterr().out.split())
