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
