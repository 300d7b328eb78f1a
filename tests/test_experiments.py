"""The scripts of experiments/ and benchmarks/: each prints its ``--help``, and each experiment
runs end to end on the tiny config (or its smallest options), in this process.

The experiments are loaded from their files (they are scripts, not a package, and import no
sibling); the benchmarks are imported as the package they are (``python -m benchmarks.NAME``).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from evsafe.cli import main as evsafe_main
from tests.helpers import TINY

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
SCRIPTS = sorted(p.stem for p in EXPERIMENTS.glob("*.py"))
BENCHMARKS = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py") if p.name != "__init__.py")

@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("config") / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY))
    return path


@pytest.fixture
def script(monkeypatch):
    """``script(name)``: experiments/<name>.py loaded as a fresh module."""

    def load(name: str):
        monkeypatch.setattr(sys, "argv", [f"{name}.py"])  # argparse's prog
        spec = importlib.util.spec_from_file_location(f"experiments_{name}", EXPERIMENTS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


def run(script, name: str, *argv) -> None:
    """experiments/<name>.py's ``main`` on ``argv`` (paths as strings); it must return 0 or None."""
    assert script(name).main([str(a) for a in argv]) in (0, None)


def finite(frame: pd.DataFrame, columns) -> bool:
    return bool(np.isfinite(frame[list(columns)].to_numpy(dtype=float)).all())


def _same_text(a: str, b: str) -> bool:
    """``a`` inside ``b``, ignoring whitespace (argparse rewraps, and may break at hyphens)."""
    return "".join(a.split()) in "".join(b.split())


# ------------------------------------------------------------------------------------------ --help

@pytest.mark.parametrize("name", SCRIPTS)
def test_experiment_help_prints_usage_and_description(name, script, capsys):
    module = script(name)
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {name}.py")
    assert _same_text(module.__doc__.split("\n\n")[0], out)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_help_prints_usage(name, monkeypatch, capsys):
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "1")  # what some benchmarks set on import; undone after the test
    module = importlib.import_module(f"benchmarks.{name}")
    monkeypatch.setattr(sys, "argv", [f"{name}.py", "--help"])
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"]) if inspect.signature(module.main).parameters else module.main()
    assert stop.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: {name}.py")


# ------------------------------------------------------------------------------------- smoke runs

def test_ablate_runs_a_variant_and_the_references(script, tiny_config, tmp_path, capsys):
    run(script, "ablate", "--variants", "default", "--algos", "sac", "--seeds", "0", "--episodes", "1",
        "--workers", "1", "--config", tiny_config, "--out", tmp_path, "--references")
    rows = pd.read_csv(tmp_path / "ablation.csv")
    assert list(rows.columns) == ["variant", "algo", "seed", "episodes", "cost_aud", "unfinished_kwh", "vvn",
                                  "vva_pu", "wall_s"]
    assert rows[["variant", "algo", "seed", "episodes"]].values.tolist() == [["default", "sac", 0, 1]]
    assert finite(rows, ["cost_aud", "unfinished_kwh", "vvn", "vva_pu"]) and rows["cost_aud"].iloc[0] > 0
    out = capsys.readouterr().out
    for policy in ("uncontrolled", "oracle", "constant +1 (default formulation)", "AC-safe oracle tracked"):
        assert f"{{'policy': '{policy}" in out
    assert re.search(r"default\s+sac\s+cost\s+[\d.]+ ± +0\.0", out)


def test_action_space_ceiling_prints_every_row(script, tiny_config, capsys):
    run(script, "action_space_ceiling", "--config", tiny_config)
    out = capsys.readouterr().out
    assert out.startswith("preset 'paper', 1 validation days, AC judge")
    rows = re.findall(r"^(.+?)\s+cost\s+(-?[\d.]+) AUD\s+UD\s+(-?[\d.]+) kWh\s+VVN\s+(\d+)", out, flags=re.M)
    assert len(rows) == 7 + 4 + 5  # rules, storage, store_mode
    assert rows[-1][0] == "the AC-safe oracle tracked in deadline_store per charger"
    assert all(np.isfinite(float(cost)) for _, cost, _, _ in rows)


def test_calibrate_presets_writes_the_targets(script, tmp_path, capsys):
    run(script, "calibrate_presets", "--presets", "paper", "--n-days", "5", "--out", tmp_path)
    rows = pd.read_csv(tmp_path / "presets.csv")
    assert list(rows["preset"]) == ["paper"]
    assert finite(rows, ["idle_vvn_per_day_test", "uncontrolled_vvn_per_day_test", "oracle_cost_aud",
                         "price_of_safety"])
    out = capsys.readouterr().out
    assert "## preset paper" in out and "Test days (1): idle" in out
    assert "Idle AC VVN per train day by base-load peak multiplier: 0.57:" in out


def test_calibrate_safety_filter_chooses_a_setting(script, capsys):
    run(script, "calibrate_safety_filter", "--preset", "paper", "--days", "1", "--quick")
    out = capsys.readouterr().out
    assert out.startswith("train days: 1 of preset 'paper'")
    grid = [line for line in out.splitlines() if re.match(r"\| \d \| [\d.e-]+ \| (uncontrolled|rule_based|random) \|", line)]
    assert len(grid) == 6 * 3  # QUICK_GRID x streams
    assert "chosen: ac_flows = " in out  # the paper preset's day is safe under every setting
    voltage_first = out.split("voltage before demand (protect_demand: false) at the chosen setting:")[1]
    assert len(re.findall(r"^\| (uncontrolled|rule_based|random) \| \d+ \| [\d.]+ \| [\d.]+ \|$", voltage_first,
                          flags=re.M)) == 3


def test_calibrate_tariffs_writes_the_price_of_safety(script, tiny_config, tmp_path):
    run(script, "calibrate_tariffs", "--days", "0", "--tariffs", "tou", "solar_soak", "--residential-chargers", "10",
        "--workplace-chargers", "10", "--config", tiny_config, "--out", tmp_path)
    rows = pd.read_csv(tmp_path / "price_of_safety_tariffs.csv")
    assert list(rows["tariff"]) == ["tou", "solar_soak"] and list(rows["days"]) == [1, 1]
    assert finite(rows, ["oracle_aud", "floor_aud", "price_of_safety_pct", "uncontrolled_vvn_ac_per_day"])
    assert (rows["oracle_aud"] >= rows["floor_aud"] * (1 - 1e-4)).all()  # the floor has no voltage limits


def test_compare_training_model_trains_under_each_model(script, tiny_config, tmp_path, capsys):
    run(script, "compare_training_model", "--config", tiny_config, "--seeds", "1", "--workers", "1",
        "--out", tmp_path)
    runs = pd.read_csv(tmp_path / "runs.csv")
    assert list(runs["training_model"]) == ["lindistflow", "ac"] and list(runs["status"]) == ["ok", "ok"]
    assert finite(runs, ["cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow"])
    table = (tmp_path / "table.md").read_text()
    assert table.strip() in capsys.readouterr().out
    assert re.search(r"^\| lindistflow \| [\d.]+ ± nan \|", table, flags=re.M)
    assert re.search(r"^\| ac \| [\d.]+ ± nan \|.* \| 1 \|$", table, flags=re.M)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, tiny_config) -> Path:
    """A results folder of ``evsafe reproduce --quick`` on the tiny config (one seed, one episode)."""
    out = tmp_path_factory.mktemp("sweep")
    with warnings.catch_warnings():  # no run trained behind the filter, so no Fig. 6
        warnings.filterwarnings("ignore", message="fig6_training_violations.png not drawn")
        assert evsafe_main(["reproduce", "--quick", "--config", str(tiny_config), "--episodes", "1", "--seeds", "1",
                            "--no-beta-sweep", "--residual-base", "none", "--filtered-training-seeds", "0",
                            "--no-safety-filter", "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    return out


@pytest.mark.xdist_group("experiments")
def test_eval_voltage_first_on_a_sweep(script, sweep, capsys):
    run(script, "eval_voltage_first", sweep, "--workers", "1")
    rows = pd.read_csv(sweep / "voltage_first.csv")
    assert sorted(rows["run"]) == ["ddpg_seed0_beta0.5", "sac_seed0_beta0.5", "sacl_seed0_beta0.5"]
    assert not rows["trained_behind_filter"].any()
    assert finite(rows, ["cost_aud", "unfinished_kwh", "vvn", "vva_pu", "filter_steps"])
    assert (sweep / "runs" / "sac_seed0_beta0.5" / "evaluation" / "ac_filter_voltage_first" / "summary.csv").is_file()
    assert "sac+filter voltage-first, 1 seeds: cost" in capsys.readouterr().out


@pytest.mark.xdist_group("experiments")
def test_extra_seeds_joins_the_sweep(script, sweep, tiny_config, tmp_path, capsys):
    run(script, "extra_seeds", tmp_path, "--sweep", sweep, "--config", tiny_config, "--algos", "sacl,sac",
        "--seeds", "1", "--workers", "1")
    rows = pd.read_csv(tmp_path / "runs_all_seeds.csv")
    assert rows[["algo", "seed"]].values.tolist() == [["sacl", 0], ["sacl", 1], ["sac", 0], ["sac", 1]]
    assert finite(rows, ["cost_aud", "vvn", "vva_pu"]) and set(rows["status"]) == {"ok"}
    assert finite(rows[rows["seed"] == 1], ["cost_aud_filtered", "vvn_filtered"])
    assert (tmp_path / "row_sac_seed1_beta0.5.csv").is_file()
    out = capsys.readouterr().out
    assert "sacl (2 seeds): cost_aud" in out and re.search(r"sacl - sac cost_aud: [+-][\d.]+ \(Welch p = ", out)


def test_mpc_margin_writes_one_row_per_setting(script, tiny_config, tmp_path, capsys):
    run(script, "mpc_margin", "--config", tiny_config, "--margins", "0,0.004", "--vvn-at-most", "1000",
        "--out", tmp_path)
    rows = pd.read_csv(tmp_path / "margins.csv")
    assert list(rows["policy"]) == ["mpc(margin_pu=0)", "mpc(margin_pu=0.004)", "mpc+filter"]
    assert finite(rows, ["cost_aud", "unfinished_kwh", "vvn", "vva_pu"])
    assert "chosen (least cost with at most 1000 AC violations): mpc(margin_pu=" in capsys.readouterr().out


@pytest.mark.slow  # 100 chargers, three learners on the batched env: 14 s, 28 s while numba compiles it
def test_policies_on_networks_runs_every_policy(script, tiny_config, tmp_path):
    run(script, "policies_on_networks", "--config", tiny_config, "--networks", "case33bw", "--days", "1",
        "--episodes", "2", "--out", tmp_path)  # a multiple of the 2 env copies
    rows = pd.read_csv(tmp_path / "runs.csv")
    assert list(rows["policy"]) == ["uncontrolled", "rule_based", "mpc", "oracle", "sacl", "sac", "ddpg"]
    assert set(rows["network"]) == {"case33bw"} and set(rows["n_bus"]) == {33}
    assert finite(rows, ["cost_aud", "vvn_ac", "unfinished_kwh", "wall_s"])
    assert finite(rows[rows["policy"] == "oracle"], ["lp_solve_s_per_day", "oracle_s_per_day", "lp_solves_per_day"])
    assert finite(rows[rows["policy"].isin(["sacl", "sac", "ddpg"])], ["train_s"])


def test_table1_semiurb_times_the_oracle(script, tiny_config, tmp_path, capsys):
    run(script, "table1_semiurb", "time-oracle", "--config", tiny_config, "--out", tmp_path)
    rows = pd.read_csv(tmp_path / "oracle_times.csv")
    assert len(rows) == 1 and finite(rows, ["lp_solve_s", "lp_objective_aud", "ac_oracle_s", "ac_objective_aud"])
    assert rows["ac_lp_solves"].iloc[0] >= 1
    assert "LP solves per day" in capsys.readouterr().out


def test_table1_semiurb_assembles_the_table(script, tiny_config, tmp_path, capsys):
    runs, config = tmp_path / "runs", str(tiny_config)
    for policy in ("uncontrolled", "oracle"):
        assert evsafe_main(["baseline", policy, "--config", config, "--out", str(runs / policy), "--no-progress"]) == 0
    assert evsafe_main(["train", "--algo", "sac", "--config", config, "--out", str(runs / "sac"), "--no-progress"]) == 0
    assert evsafe_main(["evaluate", str(runs / "sac"), "--no-progress"]) == 0
    (runs / "times.csv").write_text("name,wall_s\nsac.train,12.0\noracle.baseline,3.0\n")
    capsys.readouterr()
    run(script, "table1_semiurb", "table", "--runs", runs, "--out", tmp_path / "table")
    rows = pd.read_csv(tmp_path / "table" / "table1.csv").set_index("policy")
    assert list(rows.index) == ["uncontrolled", "oracle", "sac"]
    assert finite(rows, ["cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow", "oracle_gap_aud"])
    assert rows.loc["oracle", "oracle_gap_aud"] == 0 and rows.loc["sac", "train_wall_s"] == 12.0
    assert re.search(r"^\| sac \| [\d.]+ \| .* \| train 12 s \|$", capsys.readouterr().out, flags=re.M)


def test_toy_cmdp_duals_prints_one_line_per_run(script, capsys):
    run(script, "toy_cmdp_duals", "--T", "10", "--seeds", "0", "--rules", "relative", "--steps", "300")
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    assert re.match(r"relative\s+T  10 seed 0: reward +-?[\d.]+ \(.*\) cost +-?[\d.]+ .* within 10 %: (True |False) "
                    r"lambda [\d.]+ trace \[", lines[0])
