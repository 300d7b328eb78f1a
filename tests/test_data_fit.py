"""``python -m evsafe.data.fit``: refitting the embedded default's parameter files to the real
samples gives the committed files (every fitted number, to floating-point round-off)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from evsafe.data.fit import PARAMS, main

#: Fields that record when and how a file was made, not what was fitted.
META = {"fitted_on", "script"}


def _numbers(doc, path=""):
    """``(path, value)`` of every number and string of a JSON document, in order."""
    if isinstance(doc, dict):
        for key in sorted(doc):
            if key not in META:
                yield from _numbers(doc[key], f"{path}.{key}")
    elif isinstance(doc, list):
        for i, item in enumerate(doc):
            yield from _numbers(item, f"{path}[{i}]")
    else:
        yield path, doc


def _assert_same_fit(written: Path, committed: Path) -> None:
    new, old = (list(_numbers(json.loads(p.read_text()))) for p in (written, committed))
    assert [p for p, _ in new] == [p for p, _ in old]
    for (path, a), (_, b) in zip(new, old, strict=True):
        if isinstance(a, float) or isinstance(b, float):
            assert np.isclose(a, b, rtol=1e-9, atol=1e-12), path
        else:
            assert a == b, path


def test_acn_refit_gives_the_committed_parameters(shared_data, tmp_path, capsys):
    out = tmp_path / "acn_sessions.json"
    assert main(["acn", "--acn", str(shared_data / "acn" / "caltech_acndata_sessions_2020.json"),
                 "--out", str(out)]) == 0
    assert "1668 sessions on 47 EVSEs" in capsys.readouterr().out
    _assert_same_fit(out, PARAMS / "acn_sessions.json")


def test_aemo_refit_gives_the_committed_parameters(shared_data, tmp_path):
    out = tmp_path / "aemo_prices.json"
    assert main(["aemo", "--aemo", str(shared_data / "aemo" / "PRICE_AND_DEMAND_202401_VIC1.csv"),
                 "--out", str(out)]) == 0
    _assert_same_fit(out, PARAMS / "aemo_prices.json")


def test_a_span_without_sessions_is_refused_naming_the_options(shared_data, tmp_path):
    with pytest.raises(ValueError, match="--start / --end"):
        main(["acn", "--acn", str(shared_data / "acn" / "caltech_acndata_sessions_2020.json"),
              "--start", "2031-01-01", "--end", "2031-01-31", "--out", str(tmp_path / "x.json")])
    assert not (tmp_path / "x.json").exists()


def test_a_missing_input_file_is_a_usage_error_naming_it(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["aemo", "--aemo", str(tmp_path / "nope.csv")])
    assert exit_info.value.code == 2
    assert "nope.csv is not a file" in capsys.readouterr().err
