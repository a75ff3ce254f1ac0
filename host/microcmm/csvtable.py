"""CSV tables as users write them: a header naming the columns (any order, extra columns kept out
of the way), one row per observation. A malformed file is refused with its name, the line and
the field; numbers must be finite."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .errors import MicroCMMError

LEGS = ("a", "b", "c")


class TableFileError(MicroCMMError, ValueError):
    """A CSV input is unreadable or malformed (names the file, line and field)."""


def read_rows(path, columns, text: tuple[str, ...] = ()) -> list[dict]:
    """Rows of the CSV at ``path`` whose header has ``columns``.

    Each column is a finite float, except ``leg`` (a, b or c, returned as 0, 1, 2) and the
    columns named in ``text`` (kept as strings)."""
    path = Path(path)
    try:
        body = path.read_text()
    except UnicodeDecodeError:
        raise TableFileError(f"{path}: not a text (CSV) file") from None
    except OSError as exc:
        raise TableFileError(f"{path}: cannot read: {exc.strerror}") from exc
    reader = csv.DictReader(body.splitlines())
    missing = [c for c in columns if c not in (reader.fieldnames or [])]
    if missing:
        raise TableFileError(f"{path}: header lacks {', '.join(missing)} (needs {','.join(columns)})")
    rows = []
    for line, row in enumerate(reader, start=2):
        rows.append({c: _cell(path, line, c, (row.get(c) or "").strip(), text) for c in columns})
    if not rows:
        raise TableFileError(f"{path}: no rows")
    return rows


def _cell(path, line: int, column: str, value: str, text):
    if column == "leg":
        if value not in LEGS:
            raise TableFileError(f"{path}:{line}: field 'leg': must be a, b or c, got {value!r}")
        return LEGS.index(value)
    if column in text:
        return value
    try:
        number = float(value)
    except ValueError:
        raise TableFileError(f"{path}:{line}: field '{column}': not a number: {value!r}") from None
    if not math.isfinite(number):
        raise TableFileError(f"{path}:{line}: field '{column}': not finite")
    return number


def read_points(path):
    """Points ``(N, 3)`` (mm) from a CSV with columns ``x_mm, y_mm, z_mm``."""
    import numpy as np

    return np.array([[r["x_mm"], r["y_mm"], r["z_mm"]] for r in read_rows(path, ("x_mm", "y_mm", "z_mm"))])
