"""The daemon: the controller link on its own thread, republished on zenoh.

Keys, under ``microcmm/<machine-id>/``:
- ``alive``: a liveliness token, held while the controller link is up;
- ``info`` (queryable): versions, machine file hash, board identity, payload schema;
- ``telemetry/state``: state samples, rate-limited, congestion control DROP (a slow
  monitor never stalls the serial path); ``telemetry/laser``: the raw laser batches, when
  enabled (``raw_lasers``), DROP too; ``telemetry/stats``: the controller's stats message
  (loop timing, link counters) beside the host link's counters (frames rejected, lost, resent);
- ``events/<kind>``: fault, move_done, probe_event, link (up / down / needs homing);
- ``cmd/<verb>`` (queryables): status, where, stop, clear_fault, home, jog, move, probe — each
  replies on its own concrete key with JSON ``{"ok": ...}`` or ``{"error": ...}``; move and
  probe reply ``{"accepted": n}`` at once and report on ``events/action``;
- ``points`` (every probed point, after it is in the journal) and ``points/history``
  (queryable: the journal's recent points, for late joiners).
Serial I/O happens only on the link thread; zenoh callbacks put requests on a queue and
read snapshots. Payloads are JSON, schema ``microcmm/1`` (in ``info``).
"""

from __future__ import annotations

import json
import queue
import re
import threading
import time

import numpy as np
import zenoh

import cmmwire

from .. import __version__, estimate
from ..errors import MicroCMMError
from ..estimate import geometry_from_readings
from ..journal import Journal, Point, probed_point
from ..link import Link, LinkError
from ..sequencer import MotionError, Sequencer, all_homed

SCHEMA = "microcmm/1"
RECONNECT_S = 0.5
# after a reconnection the position is trusted again only if the legs the lasers measure agree
# with the motors' step counts through the kinematics this closely (mm)
POSITION_CHECK_MM = 0.05


def machine_key(name: str) -> str:
    """A machine id safe as one zenoh key chunk (no '/', '*', '$', '?', '#', spaces)."""
    key = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-")
    if not key:
        raise ValueError(f"machine id {name!r} has no usable characters")
    return key


def zenoh_config(listen=None, connect=None, config_file=None) -> zenoh.Config:
    """Safe defaults: peer mode, multicast scouting and gossip off, explicit endpoints only."""
    cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if not config_file:
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


class Daemon:
    """``Daemon(url, machine, machine_id, cfg).run(stop_event)``."""

    def __init__(self, url: str, machine, machine_id: str, cfg: zenoh.Config, state_hz: float = 50.0,
                 journal=None, speed_mm_s: float = 3.0, probe_speed_mm_s: float = 1.0, deadman_ms: int = 500,
                 raw_lasers: bool = False, strategy: str = "coordinated"):
        self.url, self.machine = url, machine
        self.speeds = {"speed_mm_s": speed_mm_s, "probe_speed_mm_s": probe_speed_mm_s}
        self.deadman_ms = deadman_ms
        self.raw_lasers = raw_lasers
        self.strategy = strategy
        self.id = machine_key(machine_id)
        self.prefix = f"microcmm/{self.id}"
        self.cfg = cfg
        self.state_hz = state_hz
        self.state_period = 1.0 / state_hz if state_hz > 0 else None
        self.requests: queue.Queue = queue.Queue()
        self.snapshot = {"link": "down", "state": None, "fault": None, "needs_homing": True, "identity": None,
                         "position": "unknown"}
        self.position_lost = True  # until homed, or re-established from the lasers after a reconnection
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.journal_path = journal
        self.configure = True
        self.actions = 0
        self.link = None

    # ------------------------------------------------------------- zenoh side
    def run(self, stop: threading.Event | None = None) -> None:
        """Serve until ``stop`` is set (the caller turns SIGINT/SIGTERM into it)."""
        stop = stop or self.stop
        with zenoh.open(self.cfg) as session:
            self.session = session
            self.token = None
            self.pub_state = session.declare_publisher(f"{self.prefix}/telemetry/state",
                                                       congestion_control=zenoh.CongestionControl.DROP)
            self.pub_stats = session.declare_publisher(f"{self.prefix}/telemetry/stats",
                                                       congestion_control=zenoh.CongestionControl.DROP)
            self.pub_laser = session.declare_publisher(f"{self.prefix}/telemetry/laser",
                                                       congestion_control=zenoh.CongestionControl.DROP)
            queryables = [session.declare_queryable(f"{self.prefix}/info", self._on_info)]
            self.journal = Journal(self.journal_path) if self.journal_path else None
            queryables.append(session.declare_queryable(f"{self.prefix}/points/history", self._on_history))
            for verb in ("status", "where", "stop", "clear_fault", "home", "jog", "move", "probe"):
                queryables.append(session.declare_queryable(f"{self.prefix}/cmd/{verb}",
                                                            lambda q, v=verb: self._on_command(q, v)))
            worker = threading.Thread(target=self._link_loop, args=(stop,), name="link", daemon=True)
            worker.start()
            stop.wait()
            worker.join(timeout=2)
            for q in queryables:
                q.undeclare()
            if self.token is not None:
                self.token.undeclare()
            if self.journal is not None:
                self.journal.close()

    def _publish_event(self, kind: str, payload: dict) -> None:
        self.session.put(f"{self.prefix}/events/{kind}", json.dumps(payload))

    def _on_history(self, query) -> None:
        pts = self.journal.points()[-100:] if self.journal else []
        query.reply(f"{self.prefix}/points/history", json.dumps([self._point_json(p) for p in pts]))

    @staticmethod
    def _point_json(p: Point) -> dict:
        return {"id": p.id, "time_s": p.time_s, "point_mm": list(p.P), "cov_mm2": list(p.cov),
                "estimator": p.estimator, "feature": p.feature, "trigger_tick": p.trigger_tick}

    def _on_info(self, query) -> None:
        with self.lock:
            ident = self.snapshot["identity"]
        query.reply(f"{self.prefix}/info", json.dumps({
            "schema": SCHEMA, "host_version": __version__, "protocol_version": cmmwire.PROTOCOL_VERSION,
            "table_hash": f"0x{cmmwire.TABLE_HASH:08x}", "machine": self.machine.name,
            "machine_sha256": self.machine.sha256, "board": ident}))

    def _on_command(self, query, verb: str) -> None:
        key = f"{self.prefix}/cmd/{verb}"
        try:
            args = json.loads(query.payload.to_string()) if query.payload else {}
        except ValueError:
            query.reply(key, json.dumps({"error": "payload is not JSON"}))
            return
        if verb == "status":  # answered from the snapshot: always, even while a move runs
            with self.lock:
                query.reply(key, json.dumps({"ok": dict(self.snapshot)}))
            return
        if verb == "stop" and self.link is not None:  # reaches the controller even during a move
            self.link.urgent.append(("stop", {"flags": 0}))
            query.reply(key, json.dumps({"ok": "sent"}))
            return
        if verb in ("move", "probe"):  # long actions: accepted now, reported as events
            self.actions += 1
            self.requests.put((verb, dict(args, action=self.actions), {}, threading.Event()))
            query.reply(key, json.dumps({"accepted": self.actions}))
            return
        done = threading.Event()
        box = {}
        self.requests.put((verb, args, box, done))
        if not done.wait(timeout=2.0):
            query.reply(key, json.dumps({"error": "controller busy or unreachable"}))
            return
        query.reply(key, json.dumps(box))

    # -------------------------------------------------------------- link side
    def _link_loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                with Link(self.url, timeout=2.0) as link:
                    self.link = link
                    self._link_up(link)
                    self._serve(link, stop)
            except LinkError as exc:
                self.link = None
                self._link_down(str(exc))
                stop.wait(RECONNECT_S)
            except Exception as exc:  # noqa: BLE001 - the link thread must outlive any one bug: report, reconnect
                self.link = None
                self._link_down(f"internal error: {type(exc).__name__}: {exc}")
                stop.wait(RECONNECT_S)
        self._link_down("daemon stopping")

    def _action(self, link: Link, verb: str, args: dict) -> None:
        """A move or a probe on the link thread; progress and result as events/action."""
        n = args.pop("action")
        self._publish_event("action", {"action": n, "verb": verb, "state": "started"})
        with self.lock:
            unknown = self.snapshot["needs_homing"]
        if unknown:  # a move or a point from a position nobody knows would be a guess
            self._publish_event("action", {"action": n, "verb": verb, "state": "failed",
                                           "error": "the machine needs homing: its position is not known"})
            return
        try:
            seq = self._sequencer(link, args.pop("strategy", None))
            if verb == "move":
                r = seq.move_to(args["target_mm"], tol=float(args.get("tol_mm", 0.005)))
                result = {"reached_mm": r.P.tolist(), "sigma_mm": np.sqrt(np.diag(r.cov)).tolist(),
                          "error_mm": r.error_mm, "strategy": r.strategy, "corrections": r.corrections}
            else:
                r = seq.probe(args["point_mm"], args["direction"], float(args.get("prepos_mm", 3.0)),
                              float(args.get("overtravel_mm", 2.0)))
                result = {"hit": r.hit}
                if r.hit:
                    p = probed_point(r, seq.estimator, self.machine.sha256, str(args.get("program", "")),
                                     str(args.get("feature", "")))
                    if self.journal is not None:
                        self.journal.record(p)  # in the journal before anyone is told
                    result.update(self._point_json(p))
                    self.session.put(f"{self.prefix}/points", json.dumps(result))
            self._publish_event("action", {"action": n, "verb": verb, "state": "done", "result": result})
        except (MotionError, MicroCMMError, KeyError, TypeError, ValueError) as exc:
            self._publish_event("action", {"action": n, "verb": verb, "state": "failed", "error": str(exc)})

    def _sequencer(self, link: Link, strategy: str | None = None) -> Sequencer:
        return Sequencer(link, self.machine, strategy=strategy or self.strategy, **self.speeds)

    def _link_up(self, link: Link) -> None:
        ident = {k: v for k, v in link.identity.fields.items() if k not in ("session",)}
        if self.configure:  # limits, speeds, dead-man from the machine file; state a little above our rate
            period_ms = max(1, int(1000 / (1.25 * self.state_hz))) if self.state_hz > 0 else 0
            try:
                self._sequencer(link).configure(deadman_ms=self.deadman_ms, state_period_ms=period_ms)
            except MotionError as exc:  # e.g. a controller whose travel does not match the file: say so, go on
                self._publish_event("fault", {"code": 0, "text": f"configuration from the machine file refused: {exc}"})
        position, detail = self._restore_position(link)
        self.position_lost = position != "re-established"
        with self.lock:
            self.snapshot.update(link="up", identity=ident, needs_homing=self.position_lost, position=position)
        if self.token is None:
            self.token = self.session.liveliness().declare_token(f"{self.prefix}/alive")
        self._publish_event("link", {"link": "up", "board": ident["board"], "needs_homing": self.position_lost,
                                     "position": position, **detail})

    def _restore_position(self, link: Link) -> tuple[str, dict]:
        """What the position is worth after a (re)connection, never guessed: "needs homing" when the
        controller is not homed (it restarted, or never was), "lost" when its lasers disagree with
        its step counts, else "re-established" (with the tip from the lasers and the motors)."""
        st = link.fresh("state")
        if not all_homed(st.flags):
            return "needs homing", {}
        seq = self._sequencer(link)
        z, r = seq.read()
        zz, l, _ = geometry_from_readings(self.machine, z, r)
        gap = float(np.max(np.abs(l - self.machine.forward(zz, check=False)[1])))
        if not gap <= POSITION_CHECK_MM:
            return "lost", {"leg_gap_mm": gap}
        P, _ = estimate.tip(self.machine, z, r, seq.estimator, seq.budget, with_covariance=False)
        return "re-established", {"leg_gap_mm": gap, "tip_mm": P.tolist()}

    def _link_down(self, why: str) -> None:
        with self.lock:
            was = self.snapshot["link"]
            self.snapshot.update(link="down")
        if self.token is not None:
            self.token.undeclare()
            self.token = None
        if was == "up":
            self._publish_event("link", {"link": "down", "why": why})

    def _serve(self, link: Link, stop: threading.Event) -> None:
        tokens, last = 1.0, time.monotonic()  # a token bucket: state_hz on average, bursts of serial reads pass
        while not stop.is_set():
            link.poll(0.0003)  # 0.3 ms: keeps up with a 1 kHz state stream at a few % of a core
            for msg in link.drain():
                if msg.name == "state":
                    homed = all_homed(msg.flags)
                    state = dict(msg.fields, homed=homed)
                    with self.lock:
                        self.snapshot["state"] = state
                        self.snapshot["needs_homing"] = not homed or self.position_lost
                    now = time.monotonic()
                    tokens, last = min(tokens + (now - last) * self.state_hz, 8.0), now
                    if self.state_period and tokens >= 1.0:
                        tokens -= 1.0
                        self.pub_state.put(json.dumps(state))
                elif msg.name == "stats":  # the controller's loop and link figures with the host's link counters
                    self.pub_stats.put(json.dumps({"controller": msg.fields, "host": link.proto.all_stats()}))
                elif msg.name == "laser_batch" and self.raw_lasers:  # raw 14-bit codes, frames of (a, b, c)
                    self.pub_laser.put(json.dumps(msg.fields))
                elif msg.name in ("fault", "move_done", "probe_event"):
                    if msg.name == "fault":
                        with self.lock:
                            self.snapshot["fault"] = msg.fields
                    self._publish_event(msg.name, msg.fields)
            self._do_requests(link)

    def _do_requests(self, link: Link) -> None:
        while True:
            try:
                verb, args, box, done = self.requests.get_nowait()
            except queue.Empty:
                return
            if verb in ("move", "probe"):
                self._action(link, verb, args)
                continue
            try:
                if verb == "where":  # the tip as the machine measures it now (mm, mm²)
                    P, cov = self._sequencer(link).where()
                    box.update({"ok": {"tip_mm": P.tolist(), "cov_mm2": cov.tolist()}})
                    done.set()
                    continue
                code = link.command(verb, **self._fields(verb, args))
                box.update({"ok": cmmwire.ERRORS[code]} if code == 0 else {"error": cmmwire.ERRORS.get(code, code)})
                if verb == "home" and code == 0:  # homing sets the zero again: the flags say when it is done
                    self.position_lost = False
                    with self.lock:
                        self.snapshot["position"] = "homed"
                if verb == "clear_fault" and code == 0:
                    with self.lock:
                        self.snapshot["fault"] = None
            except (MicroCMMError, TypeError, ValueError, KeyError) as exc:
                box.update({"error": str(exc)})
            done.set()

    @staticmethod
    def _fields(verb: str, args: dict) -> dict:
        """Wire fields for a verb from the JSON arguments (steps/s, ms); unknown arguments refused."""
        spec = {"stop": {"flags": 0}, "clear_fault": {"code": 0}, "home": {"axes": 7, "speed": 20000},
                "jog": {"speed": [0, 0, 0], "duration_ms": 200}}[verb]
        unknown = set(args) - set(spec)
        if unknown:
            raise ValueError(f"{verb}: unknown argument(s) {', '.join(sorted(unknown))}")
        return dict(spec, **args)
