"""The journal: durable before acknowledged, even when the writer is killed with SIGKILL."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from microcmm.journal import Journal, Point

WRITER = """
import sys, time
from microcmm.journal import Journal, Point
j = Journal(sys.argv[1])
k = 0
while True:
    k += 1
    pid = j.record(Point((k, 0.5 * k, -k), [1e-6, 0, 0, 0, 1e-6, 0, 0, 0, 1e-6], "fused", "abc", k, (k, k, k)))
    print(pid, flush=True)  # the acknowledgement: only after the commit
"""


def point(k=1):
    return Point((14.4, -217.7, -9.3 + k), np.eye(3).ravel() * 1e-6, "fused", "sha", 1234, (1, 2, 3), (5, 6, 7, 8),
                 "prog", "sphere1", {"retract_mm": 2.0})


def test_round_trip_and_csv(tmp_path):
    with Journal(tmp_path / "j.db") as j:
        ids = [j.record(point(k)) for k in range(3)]
        assert ids == [1, 2, 3]
        back = j.points()
        assert back[1].P == pytest.approx((14.4, -217.7, -8.3)) and back[1].steps == (1, 2, 3)
        assert back[0].extra == {"retract_mm": 2.0} and j.points(since_id=2)[0].id == 3
        assert j.export_csv(tmp_path / "p.csv") == 3
    rows = list(csv.DictReader(open(tmp_path / "p.csv")))
    assert rows[0]["feature"] == "sphere1" and float(rows[0]["sx_mm"]) == pytest.approx(1e-3)


def test_refuses_non_finite_points(tmp_path):
    with Journal(tmp_path / "j.db") as j:
        with pytest.raises(ValueError, match="non-finite"):
            j.record(Point((np.nan, 0, 0), np.eye(3).ravel(), "fused", "sha"))
        assert j.points() == []


def test_nothing_acknowledged_is_lost_after_sigkill(tmp_path):
    db = tmp_path / "j.db"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(db)], stdout=subprocess.PIPE, text=True)
    acked = []
    t0 = time.monotonic()
    while len(acked) < 200 and time.monotonic() - t0 < 30:
        acked.append(int(p.stdout.readline()))
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    with Journal(db) as j:
        stored = [q.id for q in j.points()]
    assert set(acked) <= set(stored)  # every acknowledged point survived
    assert stored == list(range(1, len(stored) + 1))  # and nothing half-written


def test_runs_are_records_and_a_run_never_ended_is_interrupted(tmp_path):
    with Journal(tmp_path / "j.db") as j:
        a = j.begin_run("prog", "p-sha", "m-sha", "ann", "SN-1", started_s=100.0)
        for k in range(2):
            p = point(k)
            p.run_id = a
            j.record(p)
        j.end_run(a, "complete", ended_s=130.0)
        b = j.begin_run("prog", "p-sha", "m-sha", "bob", "SN-2", started_s=200.0)  # its process dies: never ended
        c = j.begin_run("other", "o-sha", "m-sha", "cy", "", started_s=300.0)
        runs = {r.id: r for r in j.runs()}
        assert runs[a].complete and (runs[a].operator, runs[a].serial, runs[a].ended_s) == ("ann", "SN-1", 130.0)
        assert runs[b].state == "interrupted" and "never ended" in runs[b].note, runs[b]
        assert runs[c].state == "running"  # the newest: perhaps still measuring
        assert [r.id for r in j.runs("prog")] == [a, b]
        assert [p.run_id for p in j.points(run_id=a)] == [a, a] and j.points(run_id=b) == []
        with pytest.raises(ValueError, match="complete, interrupted or failed"):
            j.end_run(c, "done")
        j.end_run(c, "failed", "move ended early (fault)")
        with pytest.raises(Exception, match="no running run"):
            j.end_run(c, "complete")  # ended once, for good
        j.export_csv(tmp_path / "p.csv")
    rows = list(csv.DictReader(open(tmp_path / "p.csv")))
    assert [(r["run"], r["run_state"]) for r in rows] == [(str(a), "complete")] * 2


def test_a_journal_of_points_only_opens_and_keeps_its_points(tmp_path):
    """Schema 1 (before runs): opened by this version, it gains runs; its points belong to none."""
    import sqlite3

    db = tmp_path / "old.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
    con.execute("INSERT INTO meta VALUES ('schema', '1')")
    con.execute("""CREATE TABLE points (id INTEGER PRIMARY KEY AUTOINCREMENT, time_s REAL NOT NULL,
        machine_sha256 TEXT NOT NULL, estimator TEXT NOT NULL, program TEXT, feature TEXT, trigger_tick INTEGER,
        steps TEXT, laser TEXT, x_mm REAL NOT NULL, y_mm REAL NOT NULL, z_mm REAL NOT NULL, cov_mm2 TEXT NOT NULL,
        extra TEXT)""")
    con.execute("INSERT INTO points VALUES (1, 5.0, 'sha', 'fused', 'prog', 'f', 7, '[1,2,3]', '[]', 1.0, 2.0, 3.0, "
                "'[1e-6,0,0,0,1e-6,0,0,0,1e-6]', '{}')")
    con.commit()
    con.close()
    with Journal(db) as j:
        (p,) = j.points()
        assert p.P == (1.0, 2.0, 3.0) and p.run_id is None and j.runs() == []
        assert j.record(point()) == 2
    with Journal(db) as j:  # and opens again as schema 2
        assert len(j.points()) == 2
