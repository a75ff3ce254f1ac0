"""The journal: every measured point with its raw readings, in SQLite (WAL), before anyone is told.

A point is committed (and the WAL synced) before ``record`` returns, so whatever the
daemon acknowledged or published survives a crash of the daemon or of the machine it runs
on. Each point keeps what it was computed from: controller ticks, step counts, laser
samples, the estimator and the machine file's hash, so it can be recomputed later.
"""

from __future__ import annotations

import csv
import json
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MicroCMMError

SCHEMA = 1
COLUMNS = ("id", "time_s", "machine_sha256", "estimator", "program", "feature", "trigger_tick", "steps",
           "laser", "x_mm", "y_mm", "z_mm", "cov_mm2", "extra")


class JournalError(MicroCMMError, OSError):
    """The journal file cannot be opened or is not a journal."""


@dataclass
class Point:
    """One measured point: tip (mm), its covariance (mm²) and the raw readings it came from."""

    P: tuple
    cov: tuple  # 3 x 3, row-major
    estimator: str
    machine_sha256: str
    trigger_tick: int = 0
    steps: tuple = ()
    laser: tuple = ()  # raw laser samples around the trigger
    program: str = ""
    feature: str = ""
    extra: dict = field(default_factory=dict)
    id: int | None = None
    time_s: float | None = None


# a point's temperatures (°C) and the correction its laser readings got (mm: lasers_mm has it added)
THERMAL_KEYS = ("leg_C", "part_C", "leg_correction_mm")


def journal_thermal(th: dict) -> dict:
    """The journal's record of a temperature correction (:meth:`Sequencer.thermal`), where one was made."""
    if th.get("leg_C") is None:
        return {}
    return {"leg_C": th["leg_C"], "part_C": th["part_C"],
            "leg_correction_mm": [float(v) for v in th["leg_correction_mm"]]}


def thermal_record(d: dict) -> dict | None:
    """The thermal record (:data:`THERMAL_KEYS`) a journal extra or a probe reply carries, or None."""
    return {k: d[k] for k in THERMAL_KEYS} if all(k in d for k in THERMAL_KEYS) else None


def probed_point(probed, estimator: str, machine_sha256: str, program: str = "", feature: str = "") -> Point:
    """The journal's record of a hit (``sequencer.Probed``): the point, its covariance, the raw
    readings it came from, and the trigger's host time by the clock model (s) where known."""
    extra = {}
    if probed.trigger_time is not None:
        t, u = probed.trigger_time
        extra = {"trigger_host_time_s": t, "trigger_host_time_u_s": u}
    if probed.readings is not None:  # what a calibration from artefacts fits: the readings, not the tip
        extra.update(motors_mm=[float(v) for v in probed.readings[0]], lasers_mm=[float(v) for v in probed.readings[1]])
    if probed.thermal is not None:
        extra.update(journal_thermal(probed.thermal))
    return Point(tuple(probed.point), tuple(probed.cov.ravel()), estimator, machine_sha256, probed.trigger_tick,
                 tuple(probed.raw["steps"]), tuple(probed.raw["samples"]), program=program, feature=feature,
                 extra=extra)


class Journal:
    """``with Journal(path) as j: j.record(point)``; one writer, any number of readers."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self.db.execute("PRAGMA journal_mode=WAL")
        except sqlite3.Error as exc:  # a folder, an unwritable place, not a database
            raise JournalError(f"{self.path}: cannot open the journal: {exc}") from None
        self.db.execute("PRAGMA synchronous=FULL")  # a committed point is on disk when record() returns
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        self.db.execute("""CREATE TABLE IF NOT EXISTS points (
            id INTEGER PRIMARY KEY AUTOINCREMENT, time_s REAL NOT NULL, machine_sha256 TEXT NOT NULL,
            estimator TEXT NOT NULL, program TEXT, feature TEXT, trigger_tick INTEGER, steps TEXT, laser TEXT,
            x_mm REAL NOT NULL, y_mm REAL NOT NULL, z_mm REAL NOT NULL, cov_mm2 TEXT NOT NULL, extra TEXT)""")
        row = self.db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        if row is None:
            self.db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA),))
        elif int(row[0]) != SCHEMA:
            raise ValueError(f"{self.path}: journal schema {row[0]}, this version writes {SCHEMA}")

    def record(self, p: Point) -> int:
        """Store a point durably; returns its id. Refuses a non-finite tip or covariance."""
        P, C = np.asarray(p.P, dtype=float), np.asarray(p.cov, dtype=float).reshape(3, 3)
        if not (np.isfinite(P).all() and np.isfinite(C).all()):
            raise ValueError("refusing to journal a point with a non-finite tip or covariance")
        t = time.time() if p.time_s is None else p.time_s
        cur = self.db.execute(
            "INSERT INTO points (time_s, machine_sha256, estimator, program, feature, trigger_tick, steps, laser, "
            "x_mm, y_mm, z_mm, cov_mm2, extra) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (t, p.machine_sha256, p.estimator, p.program, p.feature, int(p.trigger_tick), json.dumps(list(p.steps)),
             json.dumps(list(p.laser)), float(P[0]), float(P[1]), float(P[2]), json.dumps(C.ravel().tolist()),
             json.dumps(p.extra)))
        p.id, p.time_s = cur.lastrowid, t
        return cur.lastrowid

    def points(self, since_id: int = 0, program: str | None = None) -> list[Point]:
        """Points with id > since_id (optionally of one program), oldest first."""
        q = "SELECT * FROM points WHERE id > ?" + (" AND program = ?" if program is not None else "") + " ORDER BY id"
        args = (since_id,) + ((program,) if program is not None else ())
        return [self._point(row) for row in self.db.execute(q, args)]

    def point(self, point_id: int) -> Point | None:
        """The point with this id, or None."""
        row = self.db.execute("SELECT * FROM points WHERE id = ?", (point_id,)).fetchone()
        return None if row is None else self._point(row)

    @staticmethod
    def _point(row) -> Point:
        (pid, t, sha, est, prog, feat, tick, steps, laser, x, y, z, cov, extra) = row
        return Point((x, y, z), tuple(json.loads(cov)), est, sha, tick, tuple(json.loads(steps)),
                     tuple(json.loads(laser)), prog or "", feat or "", json.loads(extra or "{}"), pid, t)

    def export_csv(self, path, program: str | None = None) -> int:
        """Write the points as CSV (tip, σ per axis, readings as JSON); returns how many."""
        pts = self.points(program=program)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["id", "time_s", "program", "feature", "x_mm", "y_mm", "z_mm", "sx_mm", "sy_mm", "sz_mm",
                        "estimator", "machine_sha256", "trigger_tick", "steps", "laser"])
            for p in pts:
                s = np.sqrt(np.diag(np.reshape(p.cov, (3, 3))))
                w.writerow([p.id, f"{p.time_s:.6f}", p.program, p.feature, *(f"{v:.6f}" for v in p.P),
                            *(f"{v:.6f}" for v in s), p.estimator, p.machine_sha256, p.trigger_tick,
                            json.dumps(list(p.steps)), json.dumps(list(p.laser))])
        return len(pts)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
