"""Shared fixtures (the default machine, points of its work envelope) and the session's rules: load
mode, and a run that leaves the work tree as it found it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from microcmm import Machine


@pytest.fixture(scope="session")
def machine() -> Machine:
    return Machine.load()


def envelope_points(machine: Machine, n: int, seed: int = 0):
    """``n`` uniform random tips (mm) in the work envelope, corners and faces included."""
    lo, hi = machine.envelope_bounds
    rng = np.random.default_rng(seed)
    corners = np.array([[lo[0] if i & 1 else hi[0], lo[1] if i & 2 else hi[1], lo[2] if i & 4 else hi[2]]
                        for i in range(8)])
    return np.concatenate([corners, lo + rng.random((n - 8, 3)) * (hi - lo)])


ROOT = Path(__file__).resolve().parent.parent


def tree_status() -> str | None:
    """``git status --porcelain`` of the work tree, or None outside a git checkout."""
    try:
        r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout if r.returncode == 0 else None


def pytest_sessionstart(session):
    """Load mode: ``MICROCMM_TEST_LOAD=N make test`` runs the suite beside N busy processes (one per
    core on CI's two), as a loaded lab PC or a shared CI runner would; every test must still pass.
    The work tree's status is taken too: the run must leave it as it found it."""
    if hasattr(session.config, "workerinput"):
        return  # an xdist worker: the controller does both
    n = int(os.environ.get("MICROCMM_TEST_LOAD", "0") or 0)
    session.config._busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    if n:
        print(f"\nload mode: {n} busy processes beside the suite", flush=True)
    session.config._tree = tree_status()


def pytest_sessionfinish(session):
    for p in getattr(session.config, "_busy", []):
        p.kill()
        p.wait()
    before = getattr(session.config, "_tree", None)
    after = tree_status() if before is not None else None
    if after is not None and after != before:
        new = sorted(set(after.splitlines()) - set(before.splitlines()))
        print(f"\nthe tests left files in the work tree (git status): {new}", flush=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
