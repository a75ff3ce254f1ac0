"""A daemon as the prober: moves, probes and the tip's position through the daemon client library.

Each long action is accepted at once by the daemon and reported on ``events/action``; the
prober waits for its own action's report. Points come back after the daemon journaled them.
"""

from __future__ import annotations

import numpy as np
import zenoh

from ..daemon.client import DaemonClient, DaemonError
from ..journal import thermal_record
from .run import Measured


class DaemonProber:
    """``DaemonProber(session, "lab-1", program="demo")``: the runner's prober on a zenoh session."""

    def __init__(self, session: zenoh.Session, machine_id: str, program: str = "", timeout_s: float = 120.0,
                 strategy: str | None = None):
        self.client = DaemonClient(session, machine_id, action_timeout_s=timeout_s)
        self.program, self.strategy = program, strategy  # the daemon's own strategy when None
        self.run_id: int | None = None

    def begin_run(self, program, operator: str, serial: str) -> int:
        """The run recorded in the daemon's journal: its points carry its id."""
        self.run_id = self.client.run_begin(program.name, program.sha256, operator, serial)
        return self.run_id

    def end_run(self, state: str, note: str = "") -> None:
        if self.run_id is not None:
            try:
                self.client.run_end(self.run_id, state, note)
            except DaemonError:
                pass  # the daemon went away: its journal shows the run unended, reported as interrupted
        self.run_id = None

    def ask(self, verb: str, args: dict | None = None, timeout: float = 5.0) -> dict:
        return self.client.ask(verb, args, timeout)

    def where(self):
        return np.array(self.client.where()["tip_mm"])

    def move(self, P, tol):
        self.client.move(P, tol, self.strategy)

    def probe(self, point, direction, prepos_mm, overtravel_mm, feature=""):
        r = self.client.probe(point, direction, prepos_mm, overtravel_mm, feature, self.program, self.strategy,
                              run=self.run_id)
        if not r["hit"]:
            return Measured(False, None, None)
        readings = np.array(r["motors_mm"] + r["lasers_mm"] + r.get("directions", [0.0] * 3)) if "motors_mm" in r \
            else None
        return Measured(True, np.array(r["point_mm"]), np.array(r["cov_mm2"]).reshape(3, 3), r["id"], readings,
                        thermal_record(r))

    def home(self, timeout_s: float = 300.0):
        """Home all axes; returns once the daemon reports the machine homed."""
        self.client.result(self.client.home(wait=False), "home", timeout_s)

    def close(self):
        self.client.close()
