"""Checked readers: every way a file can be bad becomes one error naming the file.

:func:`read_text`, :func:`read_json`, :func:`read_json_object`, :func:`read_csv_rows` and
:func:`read_npz` turn a file that is truncated, garbled, non-UTF-8 or of the wrong shape into
:class:`~ionocraft.runtime.files.CorruptFile` (a ``ValueError``), whose message names the file
and what is wrong with it. A missing file stays ``FileNotFoundError``. The writers these
files come from are :mod:`ionocraft.runtime.files`.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from ionocraft.runtime.files import CorruptFile


def read_bytes(path: str | Path, what: str = "file") -> bytes:
    path = Path(path)
    if path.is_dir():
        raise CorruptFile(path, f"is a folder, not a {what}")
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise CorruptFile(path, f"cannot read it: {exc.strerror or exc}") from None


def read_text(path: str | Path, what: str = "text file") -> str:
    """The UTF-8 text of ``path``; :class:`CorruptFile` for non-UTF-8 bytes."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CorruptFile(path, f"is not UTF-8 text (byte {exc.start} is "
                                f"{data[exc.start:exc.start + 1]!r}): corrupt, or not a "
                                f"{what}") from None


def read_json(path: str | Path, what: str = "JSON file") -> Any:
    """Parsed JSON of ``path``; :class:`CorruptFile` if it is not UTF-8 or not JSON."""
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CorruptFile(path, f"is not valid JSON (truncated or corrupt): {exc}") from None


def read_json_object(path: str | Path, keys: dict[str, type | tuple[type, ...]],
                     what: str = "JSON file") -> dict[str, Any]:
    """:func:`read_json` that must give an object holding ``keys`` with values of the given
    types; anything else is :class:`CorruptFile` naming the key."""
    obj = read_json(path, what)
    if not isinstance(obj, dict):
        raise CorruptFile(path, f"is not a {what}: expected a JSON object, got "
                                f"{type(obj).__name__}")
    for key, tp in keys.items():
        if key not in obj:
            raise CorruptFile(path, f"is not a {what}: no {key!r} entry")
        if not isinstance(obj[key], tp) or (isinstance(obj[key], bool) and bool not in (
                tp if isinstance(tp, tuple) else (tp,))):
            raise CorruptFile(path, f"{key!r} has the wrong type ({type(obj[key]).__name__})")
    return obj


def read_csv_rows(path: str | Path, required: tuple[str, ...] = ()) -> list[dict[str, str]]:
    """Rows of a CSV table (header + rows of the same width, ending in a line break) as
    dicts of strings. A table cut mid-row, garbled or without the ``required`` columns is
    :class:`CorruptFile` naming the file, the row and the problem. An empty file (or one
    holding only a line break) is a table without rows."""
    path = Path(path)
    text = read_text(path, "CSV table")
    if text.strip() == "":
        if required:
            raise CorruptFile(path, f"is empty: expected the columns {list(required)}")
        return []
    if not text.endswith("\n"):
        raise CorruptFile(path, "does not end with a line break: truncated (cut mid-row)")
    if "\x00" in text:
        raise CorruptFile(path, "holds NUL bytes: garbled")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise CorruptFile(path, f"is not a valid CSV table: {exc}") from None
    header = rows[0]
    if len(set(header)) != len(header) or any(not h for h in header):
        raise CorruptFile(path, f"has a bad header {header!r} (empty or repeated column "
                                "names): garbled")
    missing = [c for c in required if c not in header]
    if missing:
        raise CorruptFile(path, f"lacks the column(s) {missing} (header {header!r})")
    out = []
    for i, row in enumerate(rows[1:], start=1):
        if not row:
            continue
        if len(row) != len(header):
            raise CorruptFile(path, f"row {i} has {len(row)} fields, the header "
                                    f"{len(header)}: cut mid-row or garbled")
        out.append(dict(zip(header, row, strict=True)))
    return out


def read_npz(path: str | Path, what: str = ".npz file") -> dict[str, Any]:
    """Every array of an ``.npz`` archive (no pickle); a truncated or garbled archive (bad
    zip, bad CRC, short member) is :class:`CorruptFile`."""
    import zipfile
    import zlib

    import numpy as np

    path = Path(path)
    if path.is_dir():
        raise CorruptFile(path, f"is a folder, not a {what}")
    try:
        with np.load(path, allow_pickle=False) as d:
            if not isinstance(d, np.lib.npyio.NpzFile):
                raise CorruptFile(path, f"is a single .npy array, not a {what}")
            return {k: np.asarray(d[k]) for k in d.files}
    except (FileNotFoundError, CorruptFile):
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError,
            RuntimeError) as exc:
        raise CorruptFile(path, f"is not a readable {what} (truncated or corrupt): "
                                f"{type(exc).__name__}: {exc}") from None


__all__ = ["read_bytes", "read_csv_rows", "read_json", "read_json_object", "read_npz",
           "read_text"]
