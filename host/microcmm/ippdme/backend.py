"""The machine behind the I++ server: a daemon, through its client library (``DaemonClient``).

Runs the core's jobs (home, where, goto, ptmeas, clear) as daemon actions, so every point measured over
I++ is in the daemon's journal like any other (program ``ippdme``, feature the I++ tag), and turns
the daemon's refusals and failures into I++ errors. Telemetry (the open-loop tip, homed) and
faults come back through ``on_state`` / ``on_event`` callbacks.
"""

from __future__ import annotations

import time

import numpy as np

from ..daemon.client import DaemonClient, DaemonError
from .errors import IppError

REFUSALS = {"not_homed": 508, "unreachable": 2500, "busy": 1011, "bad_payload": 502, "link_down": 503,
            "no_daemon": 503, "timeout": 503, "zenoh": 503}


# the controller's fault for a contact outside an armed move: I++ calls that a collision (2504, as
# NIST's test files answer it), not the generic "machine in error state"
COLLISION = "probe trigger outside an armed move"


def ipp_error(exc: DaemonError, method: str, kind: str) -> IppError:
    """The I++ error for a daemon's refusal or failure of ``kind`` (home, goto, ptmeas, where)."""
    why = str(exc)
    if exc.code == "failed":
        if "e-stop" in why:
            return IppError(500, method, why)
        if COLLISION in why:
            return IppError(2504, method, why)
        return IppError(1005 if kind == "home" else 1011, method, why)
    return IppError(REFUSALS.get(exc.code, 511), method, why)


class DaemonBackend:
    """``run(job)`` -> the result dict ``Core.job_done`` takes; IppError when the daemon says no."""

    def __init__(self, client: DaemonClient, ball_radius_mm: float):
        self.c, self.ball = client, ball_radius_mm

    def watch(self, on_state, on_fault) -> None:
        """``on_state(tip_mm | None, homed, now_s)`` for telemetry; ``on_fault(IppError)``."""
        self.c.on_state(lambda _k, st: on_state(st.get("tip_mm"), bool(st.get("homed")), time.monotonic()))

        def event(key, ev):
            kind = key.rsplit("/", 1)[-1]
            if kind == "fault":
                code = {"e-stop": 500, COLLISION: 2504}.get(ev.get("name"), 1000)
                on_fault(IppError(code, "HealthCheck", f"{ev.get('name')}: {ev.get('text', '')}"))
            elif kind == "link" and ev.get("link") == "down":
                on_fault(IppError(503, "HealthCheck", ev.get("why", "")))
        self.c.on_event(event)

    def homed(self) -> bool:
        st = self.c.status()
        return st["link"] == "up" and not st["needs_homing"]

    def stop(self) -> None:
        try:
            self.c.stop()
        except DaemonError:
            pass  # the daemon or its link is gone: the controller's dead-man stops the machine

    def run(self, job) -> dict:
        try:
            return getattr(self, f"_{job.kind}")(job)
        except DaemonError as exc:
            raise ipp_error(exc, job.method, job.kind) from None

    def _clear(self, job) -> dict:
        if self.c.status().get("fault"):
            self.c.clear_fault()
        return {}

    def _where(self, job) -> dict:
        return {"tip_mm": self.c.where()["tip_mm"]}

    def _home(self, job) -> dict:
        self._clear(job)  # homing is how an operator brings a faulted machine back
        self.c.home()
        return self._where(job)

    def _goto(self, job) -> dict:
        a = job.args
        r = self.c.move(a["target_mm"], tol_mm=0.005, speed_mm_s=a["speed_mm_s"])
        return {"tip_mm": r["reached_mm"]}

    def _ptmeas(self, job) -> dict:
        a = job.args
        ijk = np.asarray(a["ijk_machine"], dtype=float)
        r = self.c.probe(a["point_mm"], (-ijk).tolist(), prepos_mm=a["approach_mm"], overtravel_mm=a["search_mm"],
                         program="ippdme", feature=job.tag, speed_mm_s=a["speed_mm_s"])
        end = np.asarray(a["approach_point_mm"], dtype=float)  # where the daemon retracts to
        if not r["hit"]:
            return {"centre_mm": None, "end_mm": end.tolist(), "tip_mm": end.tolist()}
        centre = np.asarray(r["point_mm"]) + self.ball * ijk  # the daemon gives the contact point
        if a["retract_mm"] >= 0:  # §6.3.2.13: from the contact point along IJK by Retract
            end = centre + a["retract_mm"] * ijk
            self.c.move(end.tolist(), tol_mm=0.005)
        return {"centre_mm": centre.tolist(), "end_mm": end.tolist(), "tip_mm": end.tolist(),
                "cov_mm2": r.get("cov_mm2"), "id": r.get("id")}
