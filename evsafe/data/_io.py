"""Small helpers shared by the file loaders: reading a file and naming it in errors."""

from __future__ import annotations

from pathlib import Path


def read_text(path: str | Path, *, what: str, encoding: str = "utf-8") -> tuple[Path, str]:
    """Read a whole text file, raising ``ValueError`` naming the file when it is absent or empty.

    Args:
        path: file to read.
        what: short description used in messages, e.g. ``"ACN-Data sessions JSON"``.
        encoding: text encoding (``"utf-8-sig"`` strips a byte-order mark).

    Returns:
        ``(path, text)``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: {what} file does not exist")
    try:
        text = path.read_text(encoding=encoding)
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: {what} file is not valid {encoding} text ({err})") from err
    if not text.strip():
        raise ValueError(f"{path}: {what} file is empty")
    return path, text
