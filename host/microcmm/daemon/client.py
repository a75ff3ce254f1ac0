"""The daemon's client library: one machine's commands, telemetry, points and events over zenoh.

Everything that drives or watches a machine goes through here: the CLI's commands, the
monitor, ``measure --daemon`` (``measure.remote.DaemonProber``), and next the web UI and the
I++ DME server. Keys and payloads are those of ``schema`` (``microcmm/1``)::

    with open_session(zenoh_config(connect=["tcp/127.0.0.1:7447"])) as s:  # retries until it answers
        m = DaemonClient(s, "lab-1")
        m.home()                                   # waits for the report; DaemonError if it failed
        r = m.move([14.4, -217.7, -5.0], tol_mm=0.01)
        p = m.probe([14.4, -217.7, -20.0], [0, 0, -1])   # {"hit", "point_mm", "cov_mm2", "id", ...}

Commands that are refused raise ``DaemonError`` with the daemon's ``code`` (bad_payload,
busy, not_homed, unreachable, link_down, timeout, refused) and, for a bad payload, its
``field``. Actions (home, jog, move, probe) return the accepted action's result once its report
arrives (``wait=False``: the action number at once, reports through ``on_event``).
"""

from __future__ import annotations

import json
import queue
import threading
import time

import zenoh

from ..errors import MicroCMMError
from . import schema

ALIVE_CHECK_S = 2.0  # while waiting on an action: how often to ask whether the daemon still runs

class DaemonError(MicroCMMError, RuntimeError):
    """A daemon refused, failed or did not answer; ``code`` and ``field`` as the daemon said."""

    def __init__(self, message: str, code: str = "", field: str = "", reply: dict | None = None):
        self.code, self.field, self.reply = code, field, reply or {}
        super().__init__(message)


def machines(session: zenoh.Session, timeout_s: float = 1.0) -> list[str]:
    """Ids of the machines whose daemon holds a live link now (their liveliness tokens)."""
    got = session.liveliness().get(f"{schema.ROOT}/*/alive", timeout=timeout_s)
    return sorted({str(r.ok.key_expr).split("/")[1] for r in got if r.ok is not None})


class DaemonClient:
    """One machine's daemon: ``DaemonClient(session, machine_id)``; ``close()`` when done."""

    def __init__(self, session: zenoh.Session, machine_id: str, timeout_s: float = 5.0,
                 action_timeout_s: float = 300.0):
        self.s, self.id = session, machine_id
        self.keys = schema.keys(machine_id)
        self.timeout, self.action_timeout = timeout_s, action_timeout_s
        self._reports: dict[int, queue.Queue] = {}
        self._early: dict[int, list] = {}  # reports that came before their action number was known
        self._lock = threading.Lock()
        self._subs = [session.declare_subscriber(schema.event_key(machine_id, "action"), self._on_action)]

    # -------------------------------------------------------------- commands
    def ask(self, verb: str, args: dict | None = None, timeout_s: float | None = None) -> dict:
        """One query to ``cmd/<verb>``: its JSON reply; DaemonError if refused or unanswered."""
        key = schema.command_key(self.id, verb)
        replies = list(self.s.get(key, payload=json.dumps(args or {}), timeout=timeout_s or self.timeout))
        if not replies:
            raise DaemonError(f"{key}: no daemon answered (is `microcmm daemon` running for {self.id}?)",
                              "no_daemon")
        r = replies[0]
        if r.ok is None:
            raise DaemonError(f"{key}: {r.err.payload.to_string()}", "zenoh")
        body = json.loads(r.ok.payload.to_string())
        if "error" in body:
            raise DaemonError(f"{self.id}: {body['error']}", body.get("code", ""), body.get("field", ""), body)
        return body

    def status(self) -> dict:
        """The daemon's snapshot: link, position (words), needs_homing, state, fault, action."""
        return self.ask("status")["ok"]

    def info(self) -> dict:
        replies = list(self.s.get(self.keys["info"], timeout=self.timeout))
        if not replies or replies[0].ok is None:
            raise DaemonError(f"{self.keys['info']}: no daemon answered", "no_daemon")
        return json.loads(replies[0].ok.payload.to_string())

    def machine(self):
        """The machine file the daemon computes with, as a ``Machine`` (its sha256 the daemon's): kept
        in the user's cache folder under its hash, so a client's U comes from the daemon's own file."""
        import hashlib
        import os
        from pathlib import Path

        from ..machine import Machine

        replies = list(self.s.get(self.keys["machine"], timeout=self.timeout))
        if not replies or replies[0].ok is None:
            raise DaemonError(f"{self.keys['machine']}: no daemon answered", "no_daemon")
        body = json.loads(replies[0].ok.payload.to_string())
        raw = body["text"].encode()
        if hashlib.sha256(raw).hexdigest() != body["sha256"]:
            raise DaemonError(f"{self.id}: its machine file did not arrive whole (sha256 differs)", "refused")
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "microcmm" / "machines"
        cache.mkdir(parents=True, exist_ok=True)
        path = cache / f"{body['sha256'][:16]}-{body['file']}"
        if not path.is_file():
            path.write_bytes(raw)
        return Machine.load(path)

    def where(self) -> dict:
        """The tip now, as the machine measures it: ``{"tip_mm": [3], "cov_mm2": [[3]*3], "motors_mm":
        [3], "lasers_mm": [3], "estimator"}`` (the motor and laser readings it came from, mm)."""
        return self.ask("where")["ok"]

    def record(self, feature: str = "", program: str = "manual") -> dict:
        """Journal the tip as measured now as a point (``where``'s fields and the point's ``id``);
        it is published on ``points`` too, after the journal has it."""
        return self.ask("record", {"feature": feature, "program": program})["ok"]

    def point(self, point_id: int) -> dict:
        """One journaled point with its raw readings (``steps``, ``laser`` codes, ``extra``)."""
        return self.ask("point", {"id": point_id})["ok"]

    def stop(self) -> dict:
        """Stop now (the controller decelerates and flushes; the running action ends as failed)."""
        return self.ask("stop")

    def clear_fault(self, code: int = 0) -> dict:
        return self.ask("clear_fault", {"code": code})

    def home(self, wait: bool = True):
        return self.action("home", {}, wait)

    def jog(self, speed_mm_s, duration_ms: int = 200, wait: bool = True):
        """Each motor at ``speed_mm_s`` (3,) mm/s for ``duration_ms``."""
        return self.action("jog", {"speed_mm_s": [float(v) for v in speed_mm_s], "duration_ms": duration_ms}, wait)

    def move(self, target_mm, tol_mm: float = 0.005, strategy: str | None = None, wait: bool = True, **extra):
        """The tip to ``target_mm`` (3,) mm; result: reached_mm, sigma_mm, error_mm, corrections."""
        args = {"target_mm": [float(v) for v in target_mm], "tol_mm": float(tol_mm), **extra}
        if strategy:
            args["strategy"] = strategy
        return self.action("move", args, wait)

    def probe(self, point_mm, direction, prepos_mm: float = 3.0, overtravel_mm: float = 2.0, feature: str = "",
              program: str = "", strategy: str | None = None, wait: bool = True, speed_mm_s: float | None = None,
              run: int | None = None):
        """Probe the surface point ``point_mm`` along ``direction`` (into it), the slow move at
        ``speed_mm_s`` (default: the daemon's); result: hit and the journaled point (point_mm: the
        contact point on the surface, cov_mm2, id, ...), journaled under ``run`` (:meth:`run_begin`)."""
        args = {"point_mm": [float(v) for v in point_mm], "direction": [float(v) for v in direction],
                "prepos_mm": float(prepos_mm), "overtravel_mm": float(overtravel_mm), "feature": feature,
                "program": program, "run": int(run or 0)}
        if strategy:
            args["strategy"] = strategy
        if speed_mm_s is not None:
            args["speed_mm_s"] = float(speed_mm_s)
        return self.action("probe", args, wait)

    def run_begin(self, program: str, program_sha256: str, operator: str = "", serial: str = "") -> int:
        """A program run recorded in the daemon's journal; its id, for :meth:`probe` and :meth:`run_end`."""
        return self.ask("run_begin", {"program": program, "program_sha256": program_sha256, "operator": operator,
                                      "serial": serial})["ok"]["run"]

    def run_end(self, run: int, state: str, note: str = "") -> None:
        """End a run: ``complete``, ``interrupted`` or ``failed`` (``note``: why)."""
        self.ask("run_end", {"run": run, "state": state, "note": note[:500]})

    def action(self, verb: str, args: dict, wait: bool = True):
        """Ask for an action; its result when ``wait`` (DaemonError if it failed), else its number."""
        n = self.ask(verb, args)["accepted"]
        if not wait:
            return n
        return self.result(n, verb)

    def result(self, n: int, verb: str = "action", timeout_s: float | None = None) -> dict:
        """Wait for action ``n``'s final report: its result, or DaemonError with the daemon's reason."""
        q = self._queue(n)
        t0 = checked = time.monotonic()
        misses = 0
        try:
            while True:
                timeout = timeout_s or self.action_timeout  # read each turn: another thread may shorten it
                try:
                    ev = q.get(timeout=min(max(t0 + timeout - time.monotonic(), 0.0), 0.5))
                except queue.Empty:
                    if time.monotonic() - checked > ALIVE_CHECK_S:  # a daemon that died sends no report
                        checked = time.monotonic()
                        misses = 0 if self.daemon_alive() else misses + 1
                        if misses >= 2:  # twice: one slow answer on a loaded PC is not a death
                            raise DaemonError(f"{verb} (action {n}): the daemon of {self.id} went away while it "
                                              "ran; its result is unknown (the controller's dead-man stops the "
                                              "machine)", "no_daemon") from None
                    if time.monotonic() - t0 < timeout:
                        continue
                    raise DaemonError(f"{verb} (action {n}): no report within {timeout:g} s", "timeout") from None
                if ev["state"] == "done":
                    return ev["result"]
                if ev["state"] == "failed":
                    raise DaemonError(f"{verb} (action {n}) failed: {ev['error']}", "failed", reply=ev)
        finally:
            with self._lock:
                self._reports.pop(n, None)

    def _queue(self, n: int) -> queue.Queue:
        with self._lock:
            q = self._reports.setdefault(n, queue.Queue())
            for ev in self._early.pop(n, []):
                q.put(ev)
            return q

    def daemon_alive(self, timeout_s: float = 1.0) -> bool:
        """Whether the daemon's liveliness token (held while it runs) answers now."""
        return bool(list(self.s.liveliness().get(f"{self.keys['prefix']}/daemon", timeout=timeout_s)))

    def _on_action(self, sample) -> None:
        ev = json.loads(sample.payload.to_string())
        with self._lock:
            q = self._reports.get(ev.get("action"))
            if q is not None:
                q.put(ev)
            else:  # the report may beat the reply that names its number: keep the latest few
                self._early.setdefault(ev.get("action"), []).append(ev)
                while len(self._early) > 64:
                    self._early.pop(next(iter(self._early)))

    # ----------------------------------------------------------- streams
    def _subscribe(self, key: str, callback, decode=True):
        sub = self.s.declare_subscriber(key, lambda smp: callback(
            str(smp.key_expr), json.loads(smp.payload.to_string()) if decode else smp))
        self._subs.append(sub)
        return sub

    def on_state(self, callback):
        """``callback(key, state)`` for each telemetry/state sample (steps, flags, homed, tick ...)."""
        return self._subscribe(self.keys["state"], callback)

    def on_points(self, callback):
        """``callback(key, point)`` for each probed point, after the daemon journaled it."""
        return self._subscribe(self.keys["points"], callback)

    def on_event(self, callback):
        """``callback(key, event)`` for every events/* (link, fault, move_done, probe_event, action)."""
        return self._subscribe(self.keys["events"], callback)

    def history(self, after_id: int | None = None) -> list[dict]:
        """The journal's recent points (the last 100), after ``after_id`` if given."""
        replies = list(self.s.get(self.keys["history"], timeout=self.timeout))
        if not replies or replies[0].ok is None:
            return []
        pts = json.loads(replies[0].ok.payload.to_string())
        return [p for p in pts if after_id is None or p["id"] > after_id]

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []

    def __enter__(self) -> DaemonClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
