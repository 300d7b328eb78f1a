"""``evsafe stress``: every policy, with and without the safety filter, under each fault, judged
under exact AC; the filter's promise (no more AC violations than idle wherever the demand floor
allows) is checked per step."""

from __future__ import annotations

import pandas as pd
import pytest
import yaml

from evsafe.cli import main
from evsafe.stress import FAULTS, IDLE, stress
from evsafe.training.config import ExperimentConfig, config_from_dict, with_overrides
from evsafe.training.run import train
from tests.helpers import TINY


@pytest.fixture(scope="module")
def tiny() -> ExperimentConfig:
    return config_from_dict(TINY, source="tiny")


def test_every_policy_and_filter_under_every_fault_gets_a_row(tiny, tmp_path):
    table = stress(["uncontrolled"], tiny, ["none", "price_spike", "voltage_noise"], out_dir=tmp_path)
    assert list(table["policy"]) == [IDLE] * 3 + ["uncontrolled"] * 3 + ["uncontrolled+filter"] * 3
    assert list(table["fault"]) == ["none", "price_spike", "voltage_noise"] * 3
    by = table.set_index(["policy", "fault"])
    # the spike multiplies the evening prices by 10: uncontrolled charging pays more
    assert by.loc[("uncontrolled", "price_spike"), "cost_aud"] > by.loc[("uncontrolled", "none"), "cost_aud"]
    # a measurement fault does not reach a policy that reads the env's state
    assert by.loc[("uncontrolled", "voltage_noise"), "cost_aud"] == by.loc[("uncontrolled", "none"), "cost_aud"]
    assert by.loc[("uncontrolled", "voltage_noise"), "note"] == "reads no voltage measurement"
    assert set(by.xs("uncontrolled+filter")["promise"]) == {"holds"}
    written = pd.read_csv(tmp_path / "stress.csv")
    assert len(written) == 9 and (tmp_path / "stress.md").read_text().startswith("**none**")


def test_the_filter_keeps_its_promise_under_a_load_surge_and_a_reconfiguration():
    # one stressed_spot test day, where uncontrolled charging violates the limits under AC
    config = with_overrides(ExperimentConfig(), data={"n_days": 5, "validation_days": 1})
    table = stress(["uncontrolled"], config, ["base_load", "reconfiguration"], filters=(False, True))
    by = table.set_index(["policy", "fault"])
    for fault in ("base_load", "reconfiguration"):
        assert by.loc[("uncontrolled", fault), "vvn"] > by.loc[(IDLE, fault), "vvn"]  # the fault bites
        filtered = by.loc[("uncontrolled+filter", fault)]
        assert filtered["promise_broken"] == 0, filtered["promise"]
        assert filtered["vvn"] < by.loc[("uncontrolled", fault), "vvn"]
    assert by.loc[(IDLE, "base_load"), "vvn"] > 0  # the surge alone violates: idle is the bar there


def test_a_trained_run_is_played_in_its_own_formulation(tiny, tmp_path):
    run = train(tiny.replace(algo="sac"), tmp_path / "run", progress_bar=False)
    table = stress([str(run)], tiny, ["none", "station_fault"], filters=(False,))
    rows = table[table["policy"] == "run"]
    assert list(rows["fault"]) == ["none", "station_fault"]
    assert rows[["cost_aud", "vvn", "unfinished_kwh"]].notna().all().all()
    other = with_overrides(tiny, preset="stressed")
    with pytest.raises(ValueError, match="data settings"):
        stress([str(run)], other, ["none"])


def test_bad_faults_and_policies_are_one_line_errors(tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    assert main(["stress", "uncontrolled", "--faults", "none,meteor", "--config", str(config)]) == 2
    assert "unknown fault(s) ['meteor']" in capsys.readouterr().err
    assert main(["stress", "no_such_policy", "--config", str(config)]) == 2
    assert "neither a reference policy" in capsys.readouterr().err
    assert main(["stress", "uncontrolled", "--days", "0", "--config", str(config)]) == 2
    assert "--days must be >= 1" in capsys.readouterr().err
    assert set(FAULTS) >= {"voltage_noise", "voltage_delay", "base_load", "price_spike", "reconfiguration",
                           "station_fault", "more_arrivals"}


def test_the_command_writes_the_table(tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    out = tmp_path / "stress"
    assert main(["stress", "rule_based", "--faults", "more_arrivals", "--no-safety-filter", "--config", str(config),
                 "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "**more_arrivals**" in printed and "| rule_based |" in printed and "rule_based+filter" not in printed
    assert printed.rstrip().endswith(f"stress table in {out / 'stress.md'} (and stress.csv)")
