"""Every path the docs name exists: markdown links to local files, and backticked
``experiments/*.py``, ``docs/*.md``, ``tests/*.py``, ``notebooks/*`` and ``evsafe/*`` paths."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted([REPO / "README.md", REPO / "CHANGELOG.md", *(REPO / "docs").rglob("*.md")])
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")  # [text](target) or [text](target#anchor)
PATH = re.compile(r"`((?:experiments|docs|tests|notebooks|evsafe)/[\w./-]+?\.(?:py|md|yaml|ipynb|json|csv|png))")


def _targets(doc: Path) -> list[tuple[str, Path]]:
    text = doc.read_text()
    found = []
    for target in LINK.findall(text):
        if "://" in target or target.startswith("mailto:"):
            continue
        found.append((target, (doc.parent / target).resolve()))
    for target in PATH.findall(text):
        found.append((target, (REPO / target).resolve()))
    return found


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_named_path_exists(doc):
    missing = sorted({name for name, path in _targets(doc) if not path.exists()})
    assert not missing, f"{doc.relative_to(REPO)} names paths that do not exist: {missing}"


def test_a_missing_link_or_path_is_caught(tmp_path):
    doc = tmp_path / "page.md"
    doc.write_text("See [the guide](missing.md#top), [a site](https://example.org), `experiments/no_such.py`, "
                   "and `docs/env.md`.\n")
    names = {name for name, path in _targets(doc) if not path.exists()}
    assert names == {"missing.md", "experiments/no_such.py"}
