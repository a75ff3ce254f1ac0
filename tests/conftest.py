"""Shared fixtures: the default machine and points of its work envelope."""

from __future__ import annotations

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


def pytest_sessionstart(session):
    """Load mode: ``MICROCMM_TEST_LOAD=N make test`` runs the suite beside N busy processes (one per
    core on CI's two), as a loaded lab PC or a shared CI runner would; every test must still pass."""
    import os
    import subprocess
    import sys

    n = int(os.environ.get("MICROCMM_TEST_LOAD", "0") or 0)
    session.config._busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    if n:
        print(f"\nload mode: {n} busy processes beside the suite", flush=True)


def pytest_sessionfinish(session):
    for p in getattr(session.config, "_busy", []):
        p.kill()
        p.wait()
