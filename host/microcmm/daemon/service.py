"""The daemon: the controller link on its own thread, republished on zenoh.

Keys, under ``microcmm/<machine-id>/``:
- ``alive``: a liveliness token, held while the controller link is up; ``daemon``: another,
  held while the daemon runs (a second daemon with the same id is refused);
- ``info`` (queryable): versions, machine file hash, board identity, payload schema;
- ``telemetry/state``: state samples, rate-limited, congestion control DROP (a slow
  monitor never stalls the serial path); ``telemetry/laser``: the raw laser batches, when
  enabled (``raw_lasers``), DROP too; ``telemetry/stats``: the controller's stats message
  (loop timing, link counters) beside the host link's counters (frames rejected, lost, resent);
- ``events/<kind>``: fault, move_done, probe_event, link (up / down / needs homing); these and
  ``points`` go out through the ``Outbox`` (BLOCK, above the telemetry's priority, off the link thread);
- ``cmd/<verb>`` (queryables): status, where, record, point, stop, clear_fault, home, jog, move, probe — each
  replies on its own concrete key with JSON ``{"ok": ...}`` or ``{"error": text, "code": ...}``
  (codes: bad_payload with its ``field``, busy, not_homed, unreachable, link_down, timeout,
  refused); the actions home, jog, move and probe reply ``{"accepted": n}`` once checked (their
  payload, the position, the reach, nothing else running) and report on ``events/action``. A
  command is either accepted and runs, or refused and never runs; ``stop`` always wins (it
  cancels the running action too);
- ``points`` (every probed point, after it is in the journal) and ``points/history``
  (queryable: the journal's recent points, for late joiners).
Serial I/O happens only on the link thread; every controller message reaches the link's
handlers there (state and events flow while an action runs); zenoh callbacks check payloads
(``schema``), put requests on a queue and read snapshots. The link, the position and the
action slot are explicit state machines (``states``). Payloads are JSON, schema ``microcmm/1``.
"""

from __future__ import annotations

import hashlib
import json
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

import cmmwire

from .. import __version__, estimate
from ..errors import MicroCMMError, ReachError
from ..estimate import geometry_from_readings
from ..journal import THERMAL_KEYS, Journal, Point, journal_thermal, probed_point
from ..link import Link, LinkError
from ..sequencer import MotionError, Sequencer, all_homed, reach
from . import schema
from .outbox import Outbox
from .schema import SCHEMA, PayloadError
from .session import machine_key, open_session
from .states import ActionSlot, LinkState, PositionState, StateError

RECONNECT_S = 0.5
# after a reconnection the position is trusted again only if the legs the lasers measure agree
# with the motors' step counts through the kinematics this closely (mm)
POSITION_CHECK_MM = 0.05
CLAIM_WAIT_S = 0.5  # for the network's liveliness tokens to reach a new session, before the id check
REQUEST_WAIT_S = 2.0  # a quick command not taken up by the link thread within this is withdrawn
ACTIONS = ("home", "jog", "move", "probe")
MOVING = ("jog", "move", "probe")  # need a known position


class MachineIdTaken(MicroCMMError, RuntimeError):
    """Another daemon on the network serves this machine id, or this board."""


def board_key(url: str) -> str:
    """The key expression of a board's claim: ``microcmm-board/<hash of its URL>`` (a URL holds
    characters a key cannot: ``/``, ``:``; ``localhost`` and ``127.0.0.1`` name one board)."""
    u = url.strip().lower().replace("://localhost:", "://127.0.0.1:")
    return "microcmm-board/" + hashlib.sha256(u.encode()).hexdigest()[:20]


@dataclass
class Request:
    """A quick command (clear_fault, where, record) for the link thread; withdrawn if not taken in time."""

    verb: str
    args: dict
    reply: dict = field(default_factory=dict)
    done: threading.Event = field(default_factory=threading.Event)
    _state: str = "pending"  # pending -> running -> done, or pending -> withdrawn
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def take(self) -> bool:
        """The link thread's claim; False if the asker already withdrew it (it must not run)."""
        with self._lock:
            if self._state != "pending":
                return False
            self._state = "running"
            return True

    def withdraw(self) -> bool:
        """The asker's; False if it already runs (then wait for it)."""
        with self._lock:
            if self._state != "pending":
                return False
            self._state = "withdrawn"
            return True


def refusal(code: str, text: str, **extra) -> dict:
    return {"error": text, "code": code, **extra}


class Daemon:
    """``Daemon(url, machine, machine_id, cfg).run(stop_event)``."""

    def __init__(self, url: str, machine, machine_id: str, cfg: zenoh.Config, state_hz: float = 50.0,
                 journal=None, speed_mm_s: float = 3.0, probe_speed_mm_s: float = 1.0, deadman_ms: int = 500,
                 raw_lasers: bool = False, strategy: str = "coordinated", verbose: bool = False,
                 estimator: str = estimate.DEFAULT_ESTIMATOR):
        self.url, self.machine = url, machine
        self.estimator = estimator  # how every tip and point is computed from the readings
        self.speeds = {"speed_mm_s": speed_mm_s, "probe_speed_mm_s": probe_speed_mm_s}
        self.deadman_ms = deadman_ms
        self.raw_lasers = raw_lasers
        self.strategy = strategy
        self.verbose = verbose
        self.id = machine_key(machine_id)
        self.prefix = f"microcmm/{self.id}"
        self.cfg = cfg
        self.state_hz = state_hz
        self.schemas = schema.schemas_for(machine)
        self.requests: queue.Queue = queue.Queue()
        self.link_state, self.position, self.slot = LinkState(), PositionState(), ActionSlot()
        self.snapshot = {"link": "down", "state": None, "fault": None, "needs_homing": True, "identity": None,
                         "position": "needs homing", "action": None}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.journal_path = journal
        self.configure = True
        self.link = None
        self._tokens, self._last_state = 1.0, time.monotonic()

    def say(self, text: str) -> None:
        """A line for the operator on the daemon's terminal (stderr: stdout carries the JSON banner)."""
        if self.verbose:
            print(f"{time.strftime('%H:%M:%S')} {self.id}: {text}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------- zenoh side
    def run(self, stop: threading.Event | None = None, ready=None) -> None:
        """Serve until ``stop`` is set (the caller turns SIGINT/SIGTERM into it); ``ready()`` is
        called once the machine id is held and every key is declared."""
        stop = stop or self.stop
        self.journal = Journal(self.journal_path) if self.journal_path else None  # an unusable one: before zenoh
        try:
            with open_session(self.cfg, None, stop, lambda exc: self.say(f"waiting for zenoh: {exc}")) as session:
                self._serve_session(session, stop, ready)
        finally:
            if self.journal is not None:
                self.journal.close()

    def _serve_session(self, session, stop: threading.Event, ready) -> None:
        self.session = session
        self.token = None
        self._claim_id(session)
        drop = zenoh.CongestionControl.DROP
        self.pub_state = session.declare_publisher(f"{self.prefix}/telemetry/state", congestion_control=drop)
        self.pub_stats = session.declare_publisher(f"{self.prefix}/telemetry/stats", congestion_control=drop)
        self.pub_laser = session.declare_publisher(f"{self.prefix}/telemetry/laser", congestion_control=drop)
        self.outbox = Outbox(session, self.say)  # events and points: these must arrive
        queryables = [session.declare_queryable(f"{self.prefix}/info", self._on_info),
                      session.declare_queryable(f"{self.prefix}/machine", self._on_machine),
                      session.declare_queryable(f"{self.prefix}/points/history", self._on_history)]
        for verb in ("status", "where", "record", "point", "run_begin", "run_end", "stop", "clear_fault", *ACTIONS):
            queryables.append(session.declare_queryable(schema.command_key(self.id, verb),
                                                        lambda q, v=verb: self._on_command(q, v)))
        worker = threading.Thread(target=self._link_loop, args=(stop,), name="link", daemon=True)
        worker.start()
        if ready is not None:
            ready()
        stop.wait()
        # a running action ends at its next step, and the machine stops, as an operator's stop does: a
        # busy daemon shuts down as quickly and quietly as an idle one (its link thread joins in time)
        if (cancelled := self.slot.cancel()) is not None and self.link is not None:
            self.link.urgent.append(("stop", {"flags": 0}))
            self.say(f"stopping: action {cancelled.n} ({cancelled.verb}) cancelled, the machine stopped")
        worker.join(timeout=2)
        self.outbox.close()  # after the link thread's last word ("link down")
        for q in queryables:
            q.undeclare()
        self.claim.undeclare()
        self.board_claim.undeclare()
        if self.token is not None:
            self.token.undeclare()

    def _claim_id(self, session) -> None:
        """Hold ``<prefix>/daemon`` and the board's claim (liveliness tokens) for as long as this daemon
        runs; refuse to start if another daemon on the network holds either: two daemons never merge
        into one machine, nor fight over one board (each would take the link from the other)."""
        key, board = f"{self.prefix}/daemon", board_key(self.url)
        time.sleep(CLAIM_WAIT_S)  # let the session learn the tokens already on the network
        if list(session.liveliness().get(key, timeout=CLAIM_WAIT_S)):
            raise MachineIdTaken(f"machine id {self.id!r} is already served by another daemon on this network")
        got = session.liveliness().get(f"{board}/*", timeout=CLAIM_WAIT_S)
        holders = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in got if r.ok is not None]
        if holders:
            raise MachineIdTaken(f"board {self.url} is already served by daemon {holders[0]!r} on this network: "
                                 "one daemon per board")
        self.claim = session.liveliness().declare_token(key)
        self.board_claim = session.liveliness().declare_token(f"{board}/{self.id}")

    def _publish_event(self, kind: str, payload: dict) -> None:
        self.outbox.put(schema.event_key(self.id, kind), json.dumps(payload))

    def _on_history(self, query) -> None:
        pts = self.journal.points()[-100:] if self.journal else []
        query.reply(f"{self.prefix}/points/history", json.dumps([self._point_json(p) for p in pts]))

    @staticmethod
    def _point_json(p: Point) -> dict:
        return {"id": p.id, "time_s": p.time_s, "point_mm": list(p.P), "cov_mm2": list(p.cov),
                "estimator": p.estimator, "program": p.program, "feature": p.feature, "trigger_tick": p.trigger_tick,
                **{k: p.extra[k] for k in ("motors_mm", "lasers_mm", "directions", *THERMAL_KEYS) if k in p.extra}}

    def _on_machine(self, query) -> None:
        """The machine file this daemon computes with (its text, name and sha256): a client's U and
        verdicts must come from this file, not from one of its own."""
        query.reply(f"{self.prefix}/machine", json.dumps({
            "name": self.machine.name, "sha256": self.machine.sha256, "file": Path(self.machine.source).name,
            "text": Path(self.machine.source).read_bytes().decode("utf-8")}))  # bytes as hashed: no newline edits

    def _on_info(self, query) -> None:
        with self.lock:
            ident = self.snapshot["identity"]
        query.reply(f"{self.prefix}/info", json.dumps({
            "schema": SCHEMA, "host_version": __version__, "protocol_version": cmmwire.PROTOCOL_VERSION,
            "table_hash": f"0x{cmmwire.TABLE_HASH:08x}", "machine": self.machine.name,
            "machine_sha256": self.machine.sha256, "estimator": self.estimator, "board": ident}))

    def _on_command(self, query, verb: str) -> None:
        key = schema.command_key(self.id, verb)
        try:
            args = schema.parse(verb, query.payload.to_bytes() if query.payload else None, self.schemas)
            reply = self._answer(verb, args)
        except PayloadError as exc:
            reply = exc.reply()
        query.reply(key, json.dumps(reply))

    def _answer(self, verb: str, args: dict) -> dict:
        """The reply to one checked command; decides at once whether it will run."""
        if verb == "status":  # from the snapshot: always, even while an action runs
            with self.lock:
                return {"ok": dict(self.snapshot)}
        if verb == "point":  # from the journal: a point's raw readings, link or no link
            p = self.journal.point(args["id"]) if self.journal is not None else None
            if p is None:
                return refusal("refused", f"no point {args['id']} in this daemon's journal")
            return {"ok": {**self._point_json(p), "steps": list(p.steps),
                           "laser": list(p.laser), "extra": p.extra}}
        if verb in ("run_begin", "run_end"):  # the journal's record of a program run, link or no link
            return self._run_record(verb, args)
        link = self.link
        if not self.link_state.up or link is None:
            return refusal("link_down", "the controller is not connected")
        if verb == "stop":  # reaches the controller even during an action, and ends the action
            cancelled = self.slot.cancel()
            link.urgent.append(("stop", {"flags": 0}))
            self.say("stop" + (f" (cancels action {cancelled.n}, {cancelled.verb})" if cancelled else ""))
            return {"ok": "sent", "cancelled": cancelled.n if cancelled else None}
        if verb in ACTIONS:
            return self._accept(verb, args)
        busy = self.slot.current
        if busy is not None:
            return refusal("busy", f"busy: action {busy.n} ({busy.verb}) is running", running=busy.summary())
        req = Request(verb, args)
        self.requests.put(req)
        if not req.done.wait(REQUEST_WAIT_S) and req.withdraw():
            return refusal("timeout", f"the link did not take {verb} within {REQUEST_WAIT_S:g} s: not sent")
        req.done.wait()
        return req.reply

    def _accept(self, verb: str, args: dict) -> dict:
        """Accept an action (its number) or refuse it; nothing is queued that will not run."""
        if verb in MOVING and not self.position.known:
            return refusal("not_homed", f"{verb}: the machine needs homing: its position is "
                           f"{self.position.words}")
        try:
            self._check_reach(verb, args)
        except ReachError as exc:
            return refusal("unreachable", f"{verb}: {exc}", violations=exc.violations)
        try:
            action = self.slot.take(verb, args)
        except StateError as exc:
            busy = self.slot.current
            return refusal("busy", str(exc), running=busy.summary() if busy else None)
        with self.lock:
            self.snapshot["action"] = action.summary()
        self.requests.put(action)
        return {"accepted": action.n}

    def _check_reach(self, verb: str, args: dict) -> None:
        """ReachError for a target the machine cannot reach, before anything is accepted."""
        if verb in ("move", "probe"):
            reach(self.machine, args)

    # -------------------------------------------------------------- link side
    def _link_loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                with Link(self.url, timeout=2.0) as link:
                    self._link_up(link)
                    self._serve(link, stop)
            except LinkError as exc:
                self._link_down(str(exc))
                stop.wait(RECONNECT_S)
            except Exception as exc:  # noqa: BLE001 - the link thread must outlive any one bug: report, reconnect
                self._link_down(f"internal error: {type(exc).__name__}: {exc}")
                stop.wait(RECONNECT_S)
        self._link_down("daemon stopping")

    def _sequencer(self, link: Link, strategy: str | None = None, abort=None, **speeds) -> Sequencer:
        return Sequencer(link, self.machine, estimator=self.estimator, strategy=strategy or self.strategy,
                         abort=abort, **{**self.speeds, **speeds})

    def _link_up(self, link: Link) -> None:
        ident = {k: v for k, v in link.identity.fields.items() if k not in ("session",)}
        for name in ("state", "stats", "laser_batch", "fault", "move_done", "probe_event"):
            link.on(name, getattr(self, f"_on_{name}"))
        if self.configure:  # limits, speeds, dead-man from the machine file; state a little above our rate
            period_ms = max(1, int(1000 / (1.25 * self.state_hz))) if self.state_hz > 0 else 0
            seq = self._sequencer(link)
            if not seq.configured(ident["config_crc"], deadman_ms=self.deadman_ms, state_period_ms=period_ms):
                try:
                    seq.configure(deadman_ms=self.deadman_ms, state_period_ms=period_ms)
                except MotionError as exc:  # e.g. a controller whose travel does not match the file: say so
                    self._publish_event("fault", {"code": 0, "text": f"configuration from the machine file "
                                                                      f"refused: {exc}"})
        verdict, detail = self._restore_position(link)
        self.position.connected(verdict)
        self.link = link
        self.link_state.connected()
        self._update(link="up", identity=ident)
        if self.token is None:
            self.token = self.session.liveliness().declare_token(f"{self.prefix}/alive")
        self.say(f"link up ({ident['board']} {ident['build']}), position {self.position.words}")
        if ident.get("reset"):
            self.say(f"the controller restarted: {ident['reset']}")
        self._publish_event("link", {"link": "up", "board": ident["board"], "needs_homing": not self.position.known,
                                     "position": self.position.words, "reset": ident.get("reset", ""), **detail})

    def _update(self, **fields) -> None:
        """The snapshot from the state machines and ``fields``, under the lock."""
        with self.lock:
            self.snapshot.update(fields, position=self.position.words, needs_homing=not self.position.known)

    def _restore_position(self, link: Link) -> tuple[str, dict]:
        """What the position is worth after a (re)connection, never guessed: "needs homing" when the
        controller is not homed (it restarted, or never was), "lost" when its lasers disagree with
        its step counts, else "re-established" (with the tip from the lasers and the motors)."""
        st = link.fresh("state")
        if not all_homed(st.flags):
            return "needs homing", {}
        seq = self._sequencer(link)
        z, r = seq.read()
        zz, legs, _ = geometry_from_readings(self.machine, z, r)
        gap = float(np.max(np.abs(legs - self.machine.forward(zz, check=False)[1])))
        if not gap <= POSITION_CHECK_MM:
            return "lost", {"leg_gap_mm": gap}
        P, _ = estimate.tip(self.machine, z, r, seq.estimator, seq.budget, with_covariance=False)
        return "re-established", {"leg_gap_mm": gap, "tip_mm": P.tolist()}

    def _link_down(self, why: str) -> None:
        self.link = None
        was = self.link_state.up
        self.link_state.disconnected()
        self.position.disconnected()
        self._fail_pending(f"link down: {why}")
        self._update(link="down")
        if self.token is not None:
            self.token.undeclare()
            self.token = None
        if was:
            self.say(f"link down: {why}")
            self._publish_event("link", {"link": "down", "why": why})

    def _fail_pending(self, why: str) -> None:
        """Every queued request and action ends now, reported: none runs on a later link."""
        while True:
            try:
                item = self.requests.get_nowait()
            except queue.Empty:
                return
            if isinstance(item, Request):
                if item.take():
                    item.reply.update(refusal("link_down", why))
                    item.done.set()
            else:
                self.slot.release(item)
                self._report(item, "failed", error=why)

    # ---------------------------------------------------- controller messages
    def _on_state(self, msg) -> None:
        homed = all_homed(msg.flags)
        if not homed and self.position.known:  # the controller lost its zero: our position is a guess now
            self.position.unhomed()
        state = dict(msg.fields, homed=homed)
        fault = None
        if msg.flags & cmmwire.table.STATE_FAULT:
            fault = self.snapshot["fault"] or {"code": None, "text": "a fault is latched (from before this "
                                                                      "connection): clear_fault clears it"}
        self._update(state=state, fault=fault)
        now = time.monotonic()  # a token bucket: state_hz on average, bursts of serial reads pass
        self._tokens, self._last_state = min(self._tokens + (now - self._last_state) * self.state_hz, 8.0), now
        if self.state_hz > 0 and self._tokens >= 1.0:
            self._tokens -= 1.0
            state["tip_mm"] = self._open_loop_tip(msg.steps) if self.position.known else None
            state["time_s"] = self._wall_time(msg.tick)
            self.pub_state.put(json.dumps(state))

    def _wall_time(self, tick: int) -> float:
        """The sample's controller tick as wall-clock time (s since the epoch, the clock model's
        estimate; the receive time until the model is fitted): a screen's latency is measured from it."""
        clock = self.link.clock if self.link is not None else None
        now_mono, now_wall = time.monotonic(), time.time()
        t = clock.host_time(tick)[0] if clock is not None and clock.ready else now_mono
        return round(now_wall - now_mono + t, 6)

    def _open_loop_tip(self, steps) -> list[float] | None:
        """The tip (mm) from the step counts alone (the machine file's kinematics): what a screen
        shows while moving; points come from the lasers."""
        z = self.machine.pivot_height(self.machine.motor.home + np.asarray(steps) * self.machine.motor.microstep)
        P, _ = self.machine.forward(z, check=False)
        return [round(float(v), 6) for v in P]

    def _on_stats(self, msg) -> None:  # the controller's loop and link figures with the host's link counters
        link = self.link  # None while the connection is still being set up
        self.pub_stats.put(json.dumps({"controller": msg.fields, "host": link.proto.all_stats() if link else {}}))

    def _on_laser_batch(self, msg) -> None:  # raw 14-bit codes, frames of (a, b, c)
        if self.raw_lasers:
            self.pub_laser.put(json.dumps(msg.fields))

    def _on_fault(self, msg) -> None:
        fault = {**msg.fields, "name": cmmwire.FAULTS.get(msg.code, "unknown")}
        self._update(fault=fault)
        self.say(f"fault {msg.code} ({fault['name']}): {msg.text}")
        self._publish_event("fault", fault)

    def _on_move_done(self, msg) -> None:
        self._publish_event("move_done", msg.fields)

    def _on_probe_event(self, msg) -> None:
        self._publish_event("probe_event", msg.fields)

    # --------------------------------------------------------------- the work
    def _serve(self, link: Link, stop: threading.Event) -> None:
        while not stop.is_set():
            link.poll(0.0003)  # 0.3 ms: keeps up with a 1 kHz state stream at a few % of a core
            link.drain()  # the handlers saw everything; between actions nothing waits for the inbox
            while True:
                try:
                    item = self.requests.get_nowait()
                except queue.Empty:
                    break
                if isinstance(item, Request):
                    self._quick(link, item)
                else:
                    self._run_action(link, item)

    def _quick(self, link: Link, req: Request) -> None:
        if not req.take():
            return  # withdrawn by its asker: it was reported as not sent
        try:
            if req.verb in ("where", "record"):
                req.reply.update({"ok": self._where(link, req)})
            else:
                code = link.command("clear_fault", code=req.args["code"])
                if code == 0:
                    self._update(fault=None)
                    req.reply.update({"ok": "ok"})
                else:
                    req.reply.update(refusal("refused", cmmwire.ERRORS.get(code, str(code)), result=code))
        except MicroCMMError as exc:
            req.reply.update(refusal("refused", str(exc)))
            if isinstance(exc, LinkError):
                raise
        finally:
            req.done.set()

    def _where(self, link: Link, req: Request) -> dict:
        """The tip as the machine measures it now (mm, mm²) with the readings it came from (motor
        and laser readings, mm); ``record`` also journals it as a point (the operator's "record
        the last reading") and publishes it on ``points`` after the journal has it."""
        seq = self._sequencer(link)
        th = seq.thermal()
        z, r = seq.read(thermal_now=th)
        P, cov = seq.tip(z, r, th)
        readings = {"motors_mm": z.tolist(), "lasers_mm": r.tolist(), **journal_thermal(th)}
        out = {"tip_mm": P.tolist(), "cov_mm2": cov.tolist(), **readings, "estimator": seq.estimator}
        if req.verb == "record":
            steps = tuple(link.fresh("state").steps)
            p = Point(tuple(P), tuple(cov.ravel()), seq.estimator, self.machine.sha256, steps=steps,
                      program=req.args["program"], feature=req.args["feature"], extra=readings)
            if self.journal is not None:
                self.journal.record(p)
            out.update(self._point_json(p), hit=True)
            self.outbox.put(f"{self.prefix}/points", json.dumps(out))
        return out

    def _report(self, action, state: str, **extra) -> None:
        self._publish_event("action", {"action": action.n, "verb": action.verb, "state": state, **extra})

    def _run_action(self, link: Link, action) -> None:
        """One action on the link thread; progress and result as events/action. The slot is free
        before the final report goes out (a client that got it may ask for the next action at once).
        A lost link ends the action (reported) and goes on up to the reconnection."""
        self._report(action, "started")
        lost = None
        try:
            if action.cancelled.is_set():
                raise MotionError("stopped by the operator before it started")
            outcome = {"state": "done", "result": getattr(self, f"_do_{action.verb}")(link, action)}
        except MicroCMMError as exc:
            outcome = {"state": "failed", "error": str(exc)}
            lost = exc if isinstance(exc, LinkError) else None
        self.slot.release(action)
        self._update(action=None)
        self._report(action, **outcome)
        if lost is not None:
            raise lost

    def _do_home(self, link: Link, action) -> dict:
        self.position.home_started()
        self._update()
        self.say("homing")
        try:
            self._sequencer(link, abort=action.cancelled).home()
        except MicroCMMError:
            self.position.home_failed()
            self._update()
            raise
        if not all_homed(link.fresh("state").flags):
            self.position.home_failed()
            self._update()
            raise MotionError("homing ended but the controller does not report every axis homed")
        self.position.home_done()
        self._update()
        self.say("homed")
        return {"position": self.position.words}

    def _do_jog(self, link: Link, action) -> dict:
        steps = self._sequencer(link, abort=action.cancelled).jog(action.args["speed_mm_s"],
                                                                  action.args["duration_ms"])
        return {"steps": steps}

    def _do_move(self, link: Link, action) -> dict:
        a = action.args
        speeds = {"speed_mm_s": a["speed_mm_s"]} if "speed_mm_s" in a else {}
        seq = self._sequencer(link, a.get("strategy"), abort=action.cancelled, **speeds)
        r = seq.move_to(a["target_mm"], tol=a["tol_mm"])
        return {"reached_mm": r.P.tolist(), "sigma_mm": np.sqrt(np.diag(r.cov)).tolist(),
                "error_mm": r.error_mm, "strategy": r.strategy, "corrections": r.corrections}

    def _run_record(self, verb: str, args: dict) -> dict:
        """Begin a run in this daemon's journal (with this daemon's machine file hash), or end one."""
        if self.journal is None:
            return refusal("refused", "this daemon keeps no journal: no run can be recorded")
        if verb == "run_begin":
            return {"ok": {"run": self.journal.begin_run(args["program"], args["program_sha256"], self.machine.sha256,
                                                        args["operator"], args["serial"])}}
        try:
            self.journal.end_run(args["run"], args["state"], args["note"])
        except MicroCMMError as exc:
            return refusal("refused", str(exc))
        return {"ok": "ended"}

    def _do_probe(self, link: Link, action) -> dict:
        a = action.args
        speeds = {"probe_speed_mm_s": a["speed_mm_s"]} if "speed_mm_s" in a else {}
        seq = self._sequencer(link, a.get("strategy"), abort=action.cancelled, **speeds)
        r = seq.probe(a["point_mm"], a["direction"], a["prepos_mm"], a["overtravel_mm"])
        result = {"hit": r.hit}
        if r.hit:
            p = probed_point(r, seq.estimator, self.machine.sha256, a["program"], a["feature"])
            p.run_id = a["run"] or None
            if self.journal is not None:
                self.journal.record(p)  # in the journal before anyone is told
            result.update(self._point_json(p))
            self.outbox.put(f"{self.prefix}/points", json.dumps(result))
        return result
