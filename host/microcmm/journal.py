"""The journal: every measured point with its raw readings, in SQLite (WAL), before anyone is told.

A point is committed (and the WAL synced) before ``record`` returns, so whatever the
daemon acknowledged or published survives a crash of the daemon or of the machine it runs
on. Each point keeps what it was computed from: controller ticks, step counts, laser
samples, the estimator and the machine file's hash, so it can be recomputed later.

A program's run is a record of its own (``runs``): program and machine hashes, operator, serial,
start, end and state (running, complete, interrupted, failed); every point it measured carries
its run's id, so a report is built from one run and says whether that run was complete. A run
left ``running`` by a process that died is reported as interrupted once a newer run began.
"""

from __future__ import annotations

import csv
import json
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MicroCMMError

SCHEMA = 2  # 1: points only; 2: runs, and each point's run_id
COLUMNS = ("id", "time_s", "machine_sha256", "estimator", "program", "feature", "trigger_tick", "steps",
           "laser", "x_mm", "y_mm", "z_mm", "cov_mm2", "extra", "run_id")
RUN_STATES = ("running", "complete", "interrupted", "failed")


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
    run_id: int | None = None  # the program run it belongs to (None: a point outside a run)


@dataclass
class Run:
    """One run of a program: who, what, when, and how it ended (``state``: one of RUN_STATES)."""

    id: int
    program: str
    program_sha256: str
    machine_sha256: str
    operator: str
    serial: str
    started_s: float
    ended_s: float | None
    state: str
    note: str = ""

    @property
    def complete(self) -> bool:
        return self.state == "complete"

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("id", "program", "program_sha256", "machine_sha256", "operator",
                                              "serial", "started_s", "ended_s", "state", "note")}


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
        extra.update(motors_mm=[float(v) for v in probed.readings[0]], lasers_mm=[float(v) for v in probed.readings[1]],
                     directions=[float(v) for v in probed.readings[2]])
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
        self.lock = threading.Lock()  # the daemon writes points (link thread) and runs (zenoh's threads)
        self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
        row = self.db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        if row is not None and int(row[0]) not in (1, SCHEMA):
            raise JournalError(f"{self.path}: journal schema {row[0]}, this version reads 1 and {SCHEMA}")
        self.db.execute("""CREATE TABLE IF NOT EXISTS points (
            id INTEGER PRIMARY KEY AUTOINCREMENT, time_s REAL NOT NULL, machine_sha256 TEXT NOT NULL,
            estimator TEXT NOT NULL, program TEXT, feature TEXT, trigger_tick INTEGER, steps TEXT, laser TEXT,
            x_mm REAL NOT NULL, y_mm REAL NOT NULL, z_mm REAL NOT NULL, cov_mm2 TEXT NOT NULL, extra TEXT,
            run_id INTEGER)""")
        self.db.execute("""CREATE TABLE IF NOT EXISTS runs (
            id INTEGER PRIMARY KEY AUTOINCREMENT, program TEXT NOT NULL, program_sha256 TEXT, machine_sha256 TEXT,
            operator TEXT, serial TEXT, started_s REAL NOT NULL, ended_s REAL, state TEXT NOT NULL, note TEXT)""")
        if row is not None and int(row[0]) == 1:  # a journal of points only: its points belong to no run
            self.db.execute("ALTER TABLE points ADD COLUMN run_id INTEGER")
            self.db.execute("UPDATE meta SET value = ? WHERE key = 'schema'", (str(SCHEMA),))
        elif row is None:
            self.db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA),))

    def record(self, p: Point) -> int:
        """Store a point durably; returns its id. Refuses a non-finite tip or covariance."""
        P, C = np.asarray(p.P, dtype=float), np.asarray(p.cov, dtype=float).reshape(3, 3)
        if not (np.isfinite(P).all() and np.isfinite(C).all()):
            raise ValueError("refusing to journal a point with a non-finite tip or covariance")
        t = time.time() if p.time_s is None else p.time_s
        with self.lock:
            cur = self.db.execute(
                "INSERT INTO points (time_s, machine_sha256, estimator, program, feature, trigger_tick, steps, laser, "
                "x_mm, y_mm, z_mm, cov_mm2, extra, run_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (t, p.machine_sha256, p.estimator, p.program, p.feature, int(p.trigger_tick),
                 json.dumps(list(p.steps)), json.dumps(list(p.laser)), float(P[0]), float(P[1]), float(P[2]),
                 json.dumps(C.ravel().tolist()), json.dumps(p.extra), p.run_id))
        p.id, p.time_s = cur.lastrowid, t
        return cur.lastrowid

    # ------------------------------------------------------------ runs
    def begin_run(self, program: str, program_sha256: str, machine_sha256: str, operator: str = "",
                  serial: str = "", started_s: float | None = None) -> int:
        """A new run of ``program`` (state running), committed at once; returns its id."""
        t = time.time() if started_s is None else started_s
        with self.lock:
            cur = self.db.execute(
                "INSERT INTO runs (program, program_sha256, machine_sha256, operator, serial, started_s, state, note) "
                "VALUES (?, ?, ?, ?, ?, ?, 'running', '')", (program, program_sha256, machine_sha256, operator,
                                                           serial, t))
        return cur.lastrowid

    def end_run(self, run_id: int, state: str, note: str = "", ended_s: float | None = None) -> None:
        """Close a running run as ``complete``, ``interrupted`` or ``failed`` (``note``: why)."""
        if state not in RUN_STATES[1:]:
            raise ValueError(f"a run ends complete, interrupted or failed, not {state!r}")
        t = time.time() if ended_s is None else ended_s
        with self.lock:
            cur = self.db.execute("UPDATE runs SET state = ?, note = ?, ended_s = ? WHERE id = ? AND state = "
                                  "'running'", (state, note, t, run_id))
        if cur.rowcount != 1:
            raise JournalError(f"{self.path}: no running run {run_id} to end")

    def runs(self, program: str | None = None) -> list[Run]:
        """The runs (of one program), oldest first; a run still ``running`` that a newer run followed is
        given as interrupted (its process went away without ending it)."""
        q = "SELECT * FROM runs" + (" WHERE program = ?" if program is not None else "") + " ORDER BY id"
        out = [Run(*row) for row in self.db.execute(q, () if program is None else (program,))]
        newest = self.db.execute("SELECT MAX(id) FROM runs").fetchone()[0]
        for r in out:
            if r.state == "running" and r.id != newest:
                r.state, r.note = "interrupted", r.note or "never ended: its process went away"
        for r in out:
            if r.ended_s is None and r.state != "running":
                last = self.db.execute("SELECT MAX(time_s) FROM points WHERE run_id = ?", (r.id,)).fetchone()[0]
                r.ended_s = last
        return out

    def run(self, run_id: int) -> Run | None:
        """The run with this id (as :meth:`runs` gives it), or None."""
        return next((r for r in self.runs() if r.id == run_id), None)

    def points(self, since_id: int = 0, program: str | None = None, run_id: int | None = None) -> list[Point]:
        """Points with id > since_id (optionally of one program, of one run), oldest first."""
        q, args = "SELECT * FROM points WHERE id > ?", [since_id]
        for column, value in (("program", program), ("run_id", run_id)):
            if value is not None:
                q += f" AND {column} = ?"
                args.append(value)
        return [self._point(row) for row in self.db.execute(q + " ORDER BY id", args)]

    def point(self, point_id: int) -> Point | None:
        """The point with this id, or None."""
        row = self.db.execute("SELECT * FROM points WHERE id = ?", (point_id,)).fetchone()
        return None if row is None else self._point(row)

    @staticmethod
    def _point(row) -> Point:
        (pid, t, sha, est, prog, feat, tick, steps, laser, x, y, z, cov, extra, run_id) = row
        return Point((x, y, z), tuple(json.loads(cov)), est, sha, tick, tuple(json.loads(steps)),
                     tuple(json.loads(laser)), prog or "", feat or "", json.loads(extra or "{}"), pid, t, run_id)

    def export_csv(self, path, program: str | None = None, run_id: int | None = None) -> int:
        """Write the points as CSV (tip, σ per axis, readings as JSON, each point's run and that run's
        state); returns how many."""
        pts = self.points(program=program, run_id=run_id)
        state = {r.id: r.state for r in self.runs()}
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["id", "time_s", "run", "run_state", "program", "feature", "x_mm", "y_mm", "z_mm", "sx_mm",
                        "sy_mm", "sz_mm", "estimator", "machine_sha256", "trigger_tick", "steps", "laser"])
            for p in pts:
                s = np.sqrt(np.diag(np.reshape(p.cov, (3, 3))))
                w.writerow([p.id, f"{p.time_s:.6f}", p.run_id or "", state.get(p.run_id, ""), p.program, p.feature,
                            *(f"{v:.6f}" for v in p.P), *(f"{v:.6f}" for v in s), p.estimator, p.machine_sha256,
                            p.trigger_tick, json.dumps(list(p.steps)), json.dumps(list(p.laser))])
        return len(pts)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
