"""Atomic file writes: a file a run or sweep writes is either its old content or its new content, never half.

Every writer here writes to a temporary name in the target's own folder (``.<name>.tmp-<pid><suffix>``,
the suffix kept so that writers that pick the format from it, such as ``savefig`` or SB3's
``save``, write the right one), flushes it to disk and renames it over the target with
``os.replace``, which POSIX and Windows both make atomic within one file system. A process killed
mid-write leaves the old file intact and at most a temporary file behind; :func:`remove_stale`
clears those. This module imports nothing from evsafe, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

TMP_MARK = ".tmp-"


def temporary_path(path: str | Path) -> Path:
    """The temporary name :func:`atomic_path` writes ``path`` under (same folder, same suffix)."""
    path = Path(path)
    return path.with_name(f".{path.stem}{TMP_MARK}{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; on a clean exit it replaces ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        yield tmp
        with open(tmp, "rb+") as f:  # the bytes are on disk before the name points at them
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: str | Path, text: str) -> Path:
    """``Path(path).write_text(text)``, atomically (no newline translation: the text is written as given)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(text)
    return Path(path)


def write_with(path: str | Path, writer: Callable[[Path], Any]) -> Path:
    """Call ``writer(tmp)`` to write the new content, then put it in place atomically.

    For example ``write_with(p, model.save)``, ``write_with(p, lambda t: frame.to_csv(t, index=False))``
    or ``write_with(p, fig.savefig)``.
    """
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)


def remove_stale(folder: str | Path) -> list[Path]:
    """Delete temporary files that a killed writer left in ``folder`` (not recursive); returns them."""
    removed = []
    for tmp in Path(folder).glob(f".*{TMP_MARK}*"):
        if tmp.is_file():
            tmp.unlink()
            removed.append(tmp)
    return removed
