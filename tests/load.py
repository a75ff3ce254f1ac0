"""How busy the PC running the suite is, for the few bounds that are real time (a stop's latency, a
tick's steps): the 1-minute load average lags a load that has just started, so the suite's own load
(``MICROCMM_TEST_LOAD`` busy processes, xdist's other workers) counts from the first second."""

from __future__ import annotations

import os


def per_core() -> float:
    """Runnable processes per core (≥ 0): the larger of the load average and the suite's own load."""
    own = int(os.environ.get("MICROCMM_TEST_LOAD", "0") or 0)
    own += max(0, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1) - 1)
    return max(os.getloadavg()[0], float(own)) / (os.cpu_count() or 1)


def stretch() -> float:
    """How much longer than on an idle PC a real-time interval may take now (≥ 1)."""
    return max(1.0, per_core())


def busy() -> bool:
    """Whether the PC is loaded (half a runnable process per core or more): real-time bounds widen."""
    return per_core() >= 0.5


def loaded(factor: float) -> float:
    """A real-time bound's multiplier: 1 on an idle PC; ``factor`` times the stretch on a loaded one."""
    return factor * stretch() if busy() else 1.0


def deadman_ms(time_scale: float = 1.0, real_s: float = 1.0) -> int:
    """A dead-man timeout (board ms) for a board whose clock runs ``time_scale`` times real time: ``real_s``
    of real host silence, twice the stretch on a loaded PC (a starved host thread writes its heartbeat
    late; the board's clock does not wait for it)."""
    return int(round(1000 * real_s * time_scale * loaded(2.0)))
