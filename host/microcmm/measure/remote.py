"""A daemon as the prober: moves, probes and the tip's position through its zenoh queryables.

Each long action is accepted at once by the daemon and reported on ``events/action``; the
prober waits for its own action's report. Points come back after the daemon journaled them.
"""

from __future__ import annotations

import json
import queue
import time

import numpy as np
import zenoh

from ..errors import MicroCMMError
from .run import Measured


class RemoteError(MicroCMMError, RuntimeError):
    """The daemon refused, failed or did not answer a request."""


class DaemonProber:
    """``DaemonProber(session, "lab-1", program="demo")``: the runner's prober on a zenoh session."""

    def __init__(self, session: zenoh.Session, machine_id: str, program: str = "", timeout_s: float = 120.0,
                 strategy: str | None = None):
        self.s, self.prefix, self.program, self.timeout = session, f"microcmm/{machine_id}", program, timeout_s
        self.strategy = {"strategy": strategy} if strategy else {}  # the daemon's own when None
        self.events: queue.Queue = queue.Queue()
        self.sub = session.declare_subscriber(f"{self.prefix}/events/action",
                                              lambda smp: self.events.put(json.loads(smp.payload.to_string())))

    def ask(self, verb: str, args: dict | None = None, timeout: float = 5.0) -> dict:
        """One query to ``cmd/<verb>``; its JSON reply, or RemoteError."""
        key = f"{self.prefix}/cmd/{verb}"
        replies = list(self.s.get(key, payload=json.dumps(args or {}), timeout=timeout))
        if not replies:
            raise RemoteError(f"{key}: no daemon answered (is `microcmm daemon` running for this machine?)")
        r = replies[0]
        if r.ok is None:
            raise RemoteError(f"{key}: {r.err.payload.to_string()}")
        body = json.loads(r.ok.payload.to_string())
        if "error" in body:
            raise RemoteError(f"{key}: {body['error']}")
        return body

    def _action(self, verb: str, args: dict) -> dict:
        n = self.ask(verb, args)["accepted"]
        while True:
            try:
                ev = self.events.get(timeout=self.timeout)
            except queue.Empty:
                raise RemoteError(f"{verb} (action {n}): no report within {self.timeout:g} s") from None
            if ev.get("action") != n or ev.get("state") == "started":
                continue
            if ev["state"] == "failed":
                raise RemoteError(f"{verb} (action {n}) failed: {ev['error']}")
            return ev["result"]

    def where(self):
        return np.array(self.ask("where")["ok"]["tip_mm"])

    def move(self, P, tol):
        self._action("move", {"target_mm": [float(v) for v in P], "tol_mm": float(tol), **self.strategy})

    def probe(self, point, direction, prepos_mm, overtravel_mm, feature=""):
        r = self._action("probe", {"point_mm": [float(v) for v in point], "direction": [float(v) for v in direction],
                                   "prepos_mm": prepos_mm, "overtravel_mm": overtravel_mm, "feature": feature,
                                   "program": self.program, **self.strategy})
        if not r["hit"]:
            return Measured(False, None, None)
        return Measured(True, np.array(r["point_mm"]), np.array(r["cov_mm2"]).reshape(3, 3), r["id"])

    def home(self, timeout_s: float = 300.0):
        """Home all axes and wait until the daemon reports the machine homed."""
        self.ask("home")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.ask("status")["ok"]
            if st["state"] and not st["needs_homing"] and st["state"]["queue"] == 0:
                return
            time.sleep(0.2)
        raise RemoteError(f"homing did not finish within {timeout_s:g} s")

    def close(self):
        self.sub.undeclare()
