"""Reading and validating a machine file (TOML).

Dimensional keys carry their unit as a suffix (``dead_distance_mm``, ``epsilon_um``,
``angles_deg``); any unit of the right kind is accepted and converted to the internal
units, millimetres and radians. Every refusal names the file, the field and the reason,
and unknown keys are refused too, because a misspelt key would otherwise silently fall
back to nothing.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from .errors import MachineFileError

# unit suffix -> (kind, factor to internal unit: mm, rad, Hz, mm/s, mm/s², 1)
UNITS = {
    "mm": ("length", 1.0),
    "um": ("length", 1e-3),
    "nm": ("length", 1e-6),
    "m": ("length", 1e3),
    "deg": ("angle", math.pi / 180.0),
    "arcsec": ("angle", math.pi / 180.0 / 3600.0),
    "rad": ("angle", 1.0),
    "hz": ("rate", 1.0),
    "mm_s": ("speed", 1.0),
    "mm_s2": ("acceleration", 1.0),
}


class Table:
    """One TOML table with the path it sits at, handing out checked values."""

    def __init__(self, data, where: str, source: str):
        self.data, self.where, self.source = data, where, source
        self.used: set[str] = set()

    def fail(self, key: str, reason: str):
        """Refuse the field ``key`` of this table, naming the file and the reason."""
        field = f"{self.where}.{key}" if self.where else key
        raise MachineFileError(self.source, field, reason)

    def table(self, key: str) -> Table:
        value = self.raw(key)
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {type(value).__name__}")
        return Table(value, f"{self.where}.{key}" if self.where else key, self.source)

    def tables(self) -> dict[str, Table]:
        """All sub-tables by name (for open-ended sections such as budgets)."""
        return {k: self.table(k) for k in list(self.data) if isinstance(self.data[k], dict)}

    def raw(self, key: str):
        """The value of ``key`` as TOML gave it (marked as used); refuses a missing key."""
        if key not in self.data:
            self.fail(key, "missing")
        self.used.add(key)
        return self.data[key]

    def text(self, key: str, default: str | None = None) -> str:
        if default is not None and key not in self.data:
            return default
        value = self.raw(key)
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {type(value).__name__}")
        return value

    def check_number(self, key: str, value, positive: bool = False, lo=None, hi=None) -> float:
        """``value`` as a finite float within the bounds, or a refusal naming ``key``."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value}")
        if positive and value <= 0:
            self.fail(key, f"must be > 0, got {value}")
        if lo is not None and value < lo:
            self.fail(key, f"must be ≥ {lo:g}, got {value:g}")
        if hi is not None and value > hi:
            self.fail(key, f"must be ≤ {hi:g}, got {value:g}")
        return value

    def number(self, key: str, positive=False, lo=None, hi=None) -> float:
        """A dimensionless number."""
        return self.check_number(key, self.raw(key), positive, lo, hi)

    def numbers(self, key: str, count: int = 3, positive=False, lo=None, hi=None) -> list[float]:
        """A list of ``count`` dimensionless numbers (one per leg)."""
        value = self.raw(key)
        return self._list(key, value, count, 1.0, positive, lo, hi)

    def _list(self, key, value, count, factor, positive, lo, hi):
        if not isinstance(value, list) or len(value) != count:
            self.fail(key, f"must be a list of {count} numbers (legs a, b, c), got {value!r}")
        return [
            self.check_number(f"{key}[{i}]", v, positive, lo, hi) * factor for i, v in enumerate(value)
        ]

    def _unit_key(self, stem: str, kind: str) -> tuple[str, float]:
        """Find the one key ``stem_<unit>`` and return it with its factor to internal units."""
        found = [k for k in self.data if k.startswith(stem + "_") and k[len(stem) + 1 :] in UNITS]
        if not found:
            others = [k for k in self.data if k.startswith(stem + "_")]
            if others:
                unit = others[0][len(stem) + 1 :]
                self.fail(others[0], f"unknown unit '{unit}' (a {kind} is given in one of "
                           f"{', '.join(u for u, (k, _) in UNITS.items() if k == kind)})")
            self.fail(f"{stem}_<unit>", f"missing (a {kind}, e.g. {stem}_{_canonical(kind)})")
        if len(found) > 1:
            self.fail(found[1], f"given twice, also as '{found[0]}'")
        key = found[0]
        unit_kind, factor = UNITS[key[len(stem) + 1 :]]
        if unit_kind != kind:
            self.fail(key, f"wrong unit: '{key[len(stem) + 1:]}' is a {unit_kind}, this field is a {kind}")
        return key, factor

    def has_quantity(self, stem: str) -> bool:
        """Whether the table gives ``stem`` in some unit (``stem_<unit>``): for optional quantities."""
        return any(k.startswith(stem + "_") and k[len(stem) + 1:] in UNITS for k in self.data)

    def quantity(self, stem: str, kind: str, positive=False, lo=None, hi=None) -> float:
        """A number with its unit in the key, converted to internal units (bounds in internal units,
        a refusal in the unit the file wrote: ``epsilon_um = -50`` is "must be ≥ 0, got -50")."""
        key, factor = self._unit_key(stem, kind)
        return self.check_number(key, self.raw(key), positive, *_in_unit(lo, hi, factor)) * factor

    def quantities(self, stem: str, kind: str, count=3, positive=False, lo=None, hi=None):
        """A per-leg list with its unit in the key, converted to internal units."""
        key, factor = self._unit_key(stem, kind)
        return self._list(key, self.raw(key), count, factor, positive, *_in_unit(lo, hi, factor))

    def finish(self) -> None:
        """Refuse keys nobody asked for (typos, fields of another format version)."""
        for key in self.data:
            if key not in self.used:
                self.fail(key, "unknown field")


def _in_unit(lo, hi, factor: float) -> tuple:
    """Bounds in internal units as bounds in the unit of a key whose factor to internal units is ``factor``."""
    return (None if lo is None else float(f"{lo / factor:.12g}"), None if hi is None else float(f"{hi / factor:.12g}"))


def _canonical(kind: str) -> str:
    return {"length": "mm", "angle": "deg", "rate": "hz", "speed": "mm_s", "acceleration": "mm_s2"}[kind]


def read(path: Path) -> tuple[Table, bytes]:
    """Parse a machine file; returns the root table and the file's bytes (for its hash)."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise MachineFileError(source, None, f"cannot read: {exc.strerror}") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise MachineFileError(source, None, f"not valid TOML: {exc}") from exc
    return Table(data, "", source), raw
