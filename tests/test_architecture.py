"""The package's layers (pyproject.toml's import-linter contract) hold, function-local imports included."""

from __future__ import annotations

from pathlib import Path

import grimp
import pytest

REPO = Path(__file__).resolve().parents[1]


def test_import_linter_contract_is_kept(monkeypatch):
    from importlinter.cli import lint_imports

    monkeypatch.chdir(REPO)  # lint_imports reads the contract from ./pyproject.toml
    assert lint_imports(no_cache=True) == 0  # 0: every contract kept (its report names any broken import)


@pytest.mark.parametrize(("lower", "upper"), [("evsafe.evaluation", "evsafe.training"), ("evsafe.algos", "evsafe.training"),
                                              ("evsafe.grid", "evsafe.data"), ("evsafe.data", "evsafe.envs")])
def test_the_former_cycles_stay_broken(lower, upper):
    graph = grimp.build_graph("evsafe")  # counts imports inside functions too
    assert graph.find_shortest_chain(importer=lower, imported=upper, as_packages=True) is None
