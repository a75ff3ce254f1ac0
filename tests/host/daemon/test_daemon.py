"""The daemon on a real zenoh session (loopback, multicast off) against the virtual board."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.daemon.client import DaemonClient
from microcmm.daemon.session import machine_key
from tests import load


@pytest.fixture(scope="module")
def tmp_journal(tmp_path_factory):
    return tmp_path_factory.mktemp("journal") / "lab-1.db"


@pytest.fixture(scope="module")
def rig(tmp_journal):
    port = free_port()
    sphere = {"kind": "sphere", "centre": [14.4187, -217.7315, -30.0], "radius": 10.0}
    cfg = sim_config(Machine.load(), workpieces=[sphere], laser_noise=0.005, time_scale=5.0)
    with VirtualBoard(cfg) as board:
        log = open(tmp_journal.with_suffix(".log"), "w")  # the daemon's stderr, for the tests to read
        d = spawn_daemon(board.url, port, tmp_journal, "lab 1", "--raw-lasers", "--estimator", "trilateration",
                         stderr=log)
        try:
            with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
                wait_alive(s, True)
                yield board, d, s, port
        finally:
            if d.poll() is None:
                d.kill()
            log.close()


def spawn_daemon(url, port, journal, machine_id="lab-1", *extra, stderr=None):
    """``microcmm daemon`` for the board at ``url``, listening on ``port``, once it printed its banner.

    The boards here run at 5x: a dead-man of 2.5 s of board time is the 500 ms of a real machine
    (the CLI's default of 500 board ms would be 100 ms of real silence, which a loaded host's
    scheduler alone can exceed: three tests failed so under load)."""
    d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", url, "--id", machine_id,
                          "--listen", f"tcp/127.0.0.1:{port}", "--journal", str(journal), "--deadman-ms", "2500",
                          *extra],
                         stdout=subprocess.PIPE, stderr=stderr, text=True)
    assert json.loads(d.stdout.readline())["prefix"] == "microcmm/lab-1"
    return d


def wait_alive(s, alive: bool, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        keys = [str(r.ok.key_expr) for r in s.liveliness().get("microcmm/*/alive", timeout=1)]
        if ("microcmm/lab-1/alive" in keys) == alive:
            return
        time.sleep(0.1)
    raise AssertionError(f"machine never became {'alive' if alive else 'absent'}")


def home(s, timeout=60.0):
    """Home through the daemon and wait until it says the position is known."""
    with DaemonClient(s, "lab-1") as c:
        assert c.home() == {"position": "homed"}
        st = c.status()
    assert not st["needs_homing"] and st["position"] == "homed", st
    return st


def ask(s, key, payload=None):
    replies = list(s.get(key, payload=None if payload is None else json.dumps(payload), timeout=3))
    assert len(replies) == 1, key
    r = replies[0]
    assert str(r.ok.key_expr) == key  # replies on its own concrete key
    return json.loads(r.ok.payload.to_string())


def test_machine_ids_are_sanitised():
    assert machine_key("lab 1/cmm*") == "lab-1-cmm"
    with pytest.raises(ValueError):
        machine_key("///")


def test_status_info_and_commands(rig):
    board, d, s, _ = rig
    st = ask(s, "microcmm/lab-1/cmd/status")["ok"]
    assert st["link"] == "up" and st["needs_homing"] and st["identity"]["board"] == "sim"
    info = ask(s, "microcmm/lab-1/info")
    assert info["schema"] == "microcmm/1" and info["machine_sha256"] == Machine.load().sha256
    assert info["estimator"] == "trilateration"  # --estimator: how this daemon computes every tip
    assert ask(s, "microcmm/lab-1/cmd/clear_fault", {}) == {"ok": "ok"}
    r = ask(s, "microcmm/lab-1/cmd/home", {"bogus": 1})
    assert r["code"] == "bad_payload" and r["field"] == "bogus" and "unknown field" in r["error"], r
    replies = list(s.get("microcmm/lab-1/cmd/stop", payload="{not json", timeout=3))
    assert "not JSON" in json.loads(replies[0].ok.payload.to_string())["error"]
    assert list(s.get("microcmm/lab-2/cmd/status", timeout=1)) == []  # an absent machine: no reply at once


def test_state_telemetry_reaches_a_subscriber_and_the_monitor(rig):
    _, _, s, port = rig
    got, lasers = [], []
    sub = s.declare_subscriber("microcmm/lab-1/telemetry/state", lambda smp: got.append(smp.payload.to_string()))
    raw = s.declare_subscriber("microcmm/lab-1/telemetry/laser", lambda smp: lasers.append(smp.payload.to_string()))
    stats = []
    st = s.declare_subscriber("microcmm/lab-1/telemetry/stats", lambda smp: stats.append(json.loads(
        smp.payload.to_string())))
    time.sleep(1.5)
    for x in (sub, raw, st):
        x.undeclare()
    assert stats and "loop_max_us" in stats[-1]["controller"] and "bad_crc" in stats[-1]["host"]
    assert len(got) >= 10 and "steps" in json.loads(got[-1])
    batch = json.loads(lasers[-1])  # at 5x board time, 750 Hz in batches of 25: ~150 a second
    assert len(lasers) >= 50 and len(batch["samples"]) == 3 * 25 and "first_tick" in batch
    m = subprocess.run([sys.executable, "-m", "microcmm", "monitor", "--connect", f"tcp/127.0.0.1:{port}", "--count",
                        "4", "--json"], capture_output=True, text=True, timeout=30)
    lines = [json.loads(x) for x in m.stdout.splitlines()]
    assert lines[0]["kind"] == "appeared" and lines[0]["machine"] == "lab-1"
    assert any(x["kind"] == "state" for x in lines)


def test_move_and_probe_are_accepted_then_reported_and_journaled(rig, tmp_journal):
    _, _, s, _ = rig
    events, points = [], []
    subs = [s.declare_subscriber("microcmm/lab-1/events/action", lambda smp: events.append(json.loads(
        smp.payload.to_string()))),
            s.declare_subscriber("microcmm/lab-1/points", lambda smp: points.append(json.loads(
                smp.payload.to_string())))]
    refused = ask(s, "microcmm/lab-1/cmd/move", {"target_mm": [44.4187, -217.7315, -5.0]})
    assert refused["code"] == "not_homed" and "needs homing" in refused["error"], refused  # never a guess
    home(s)
    with DaemonClient(s, "lab-1") as c:
        moved = c.move([44.4187, -217.7315, -5.0], tol_mm=0.05)
    assert moved["error_mm"] < 0.05, moved
    n2 = ask(s, "microcmm/lab-1/cmd/probe", {"point_mm": [14.4187, -217.7315, -20.0], "direction": [0, 0, -1],
                                             "prepos_mm": 4.0, "feature": "sphere"})["accepted"]
    assert ask(s, "microcmm/lab-1/cmd/status")["ok"]["link"] == "up"  # status answers during the probe
    busy = ask(s, "microcmm/lab-1/cmd/move", {"target_mm": [44.4187, -217.7315, -5.0]})
    assert busy["code"] == "busy" and busy["running"]["action"] == n2, busy  # refused, never queued
    def finished():  # the probe reported, and its point arrived (zenoh runs each subscriber's callbacks on
        # its own thread, so the point, published first, may be handed over after the report)
        ends = [e for e in events if e["action"] == n2 and e["state"] != "started"]
        return ends and (points or not ends[0].get("result", {}).get("hit"))

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not finished():
        time.sleep(0.2)
    for sub in subs:
        sub.undeclare()
    done = {e["action"]: e for e in events if e["state"] != "started"}
    assert done[n2]["state"] == "done" and done[n2]["result"]["hit"], done[n2]
    assert points and abs(points[0]["point_mm"][2] + 20.0) < 0.05
    history = ask(s, "microcmm/lab-1/points/history")
    assert history[-1]["id"] == points[0]["id"]  # the published point is the journaled one
    from microcmm.daemon.watch import missed_points

    pid = points[0]["id"]  # a monitor that saw pid - 1 and then pid + 1 fetches pid from the journal
    assert [p["id"] for p in missed_points(s, "lab-1", pid - 1, pid + 1)] == [pid]
    assert missed_points(s, "lab-1", pid, pid + 1) == []
    from microcmm.journal import Journal

    with Journal(tmp_journal) as j:
        (p,) = j.points()
        assert p.id == points[0]["id"]
        # the clock model dates the trigger: within 10 ms idle, its queries' round trips wider when busy
        assert p.extra["trigger_host_time_u_s"] < 0.01 * load.loaded(4.0), p.extra
        assert p.estimator == "trilateration"


def test_board_reboot_drops_and_restores_the_link(rig):
    board, _, s, _ = rig
    events = []
    sub = s.declare_subscriber("microcmm/lab-1/events/link", lambda smp: events.append(json.loads(
        smp.payload.to_string())))
    board.reboot()
    deadline = time.monotonic() + 20
    while [e["link"] for e in events][:2] != ["down", "up"] and time.monotonic() < deadline:
        time.sleep(0.1)
    sub.undeclare()
    assert [e["link"] for e in events][:2] == ["down", "up"] and events[1]["needs_homing"]
    assert "restarted" in events[0]["why"]
    wait_alive(s, True)


SLOW_MONITOR = """
import sys, time, zenoh
from microcmm.daemon import open_session, zenoh_config
s = open_session(zenoh_config(connect=[sys.argv[1]]))
sub = s.declare_subscriber("microcmm/lab-1/telemetry/**", lambda smp: time.sleep(0.5))  # never keeps up
print("subscribed", flush=True)
time.sleep(60)
"""


def test_a_stuck_monitor_never_stalls_the_daemon(rig):
    _, _, s, port = rig
    slow = subprocess.Popen([sys.executable, "-c", SLOW_MONITOR, f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert slow.stdout.readline().strip() == "subscribed"
        time.sleep(3.0)  # long enough to fill every buffer towards it
        got = []
        sub = s.declare_subscriber("microcmm/lab-1/telemetry/state", lambda smp: got.append(time.monotonic()))
        time.sleep(2.0)
        sub.undeclare()
        lat = []
        for _ in range(20):
            t = time.perf_counter()
            assert ask(s, "microcmm/lab-1/cmd/clear_fault", {}) == {"ok": "ok"}  # through to the controller
            lat.append(time.perf_counter() - t)
    finally:
        slow.kill()
    assert len(got) >= 80  # 50 Hz asked: the stream to a healthy subscriber goes on
    assert sorted(lat)[10] < 0.05


def test_a_run_is_a_record_in_the_daemons_journal(rig, tmp_journal):
    """measure --daemon's run: begun in the daemon's journal (with the daemon's machine file hash),
    its probes journaled under it, ended; an unknown run cannot be ended."""
    from microcmm.daemon.client import DaemonError
    from microcmm.journal import Journal

    _, _, s, _ = rig
    home(s)
    with DaemonClient(s, "lab-1") as c:
        run = c.run_begin("sphere", "p" * 64, "ann", "SN-9")
        c.move([44.4187, -217.7315, -5.0], tol_mm=0.05)  # beside the sphere, above its top: a clear approach
        r = c.probe([14.4187, -217.7315, -20.0], [0, 0, -1], prepos_mm=4.0, feature="top", program="sphere", run=run)
        assert r["hit"], r
        c.move([44.4187, -217.7315, -5.0], tol_mm=0.05)  # and clear of it again, as a program leaves
        c.run_end(run, "complete")
        with pytest.raises(DaemonError, match="no running run"):
            c.run_end(run, "failed")
    with Journal(tmp_journal) as j:
        (rec,) = [x for x in j.runs() if x.id == run]
        assert rec.complete and (rec.operator, rec.serial) == ("ann", "SN-9"), rec
        assert rec.machine_sha256 == Machine.load().sha256
        assert [p.id for p in j.points(run_id=run)] == [r["id"]]


def test_a_client_computes_with_the_daemons_machine_file(rig, tmp_path, capsys):
    """measure --daemon takes the daemon's machine file (its U is the daemon's machine's), and refuses a
    --machine that is another file, before anything moves."""
    from pathlib import Path

    from microcmm import programs
    from microcmm.cli import main

    _, _, s, port = rig
    with DaemonClient(s, "lab-1") as c:
        m = c.machine()
    assert m.sha256 == Machine.load().sha256, (m.source, m.sha256)
    other = tmp_path / "other.toml"
    other.write_text(Path(Machine.load().source).read_text() + "\n# another file\n")
    rc = main(["measure", str(programs.path("demo")), "--daemon", "lab-1", "--connect", f"tcp/127.0.0.1:{port}",
               "--machine", str(other)])
    err = capsys.readouterr().err
    assert rc == 2 and "is not the file daemon lab-1 computes with" in err, err


def test_a_daemon_that_dies_mid_action_is_said_at_once_not_after_the_timeout(tmp_path):
    """measure --daemon waited its whole action timeout (120 s) and then said "no report": a client
    waiting on an action now hears the daemon's liveliness token vanish and says the daemon went away."""
    from microcmm.daemon.client import DaemonError

    port = free_port()
    with VirtualBoard(sim_config(Machine.load(), time_scale=5.0)) as board:
        d = spawn_daemon(board.url, port, tmp_path / "j.db", "lab-1", "--quiet")
        try:
            with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s, DaemonClient(s, "lab-1") as c:
                wait_alive(s, True)
                c.home()
                n = c.move([44.4187, -217.7315, -60.0], wait=False)  # seconds of motion
                time.sleep(0.3)
                d.kill()
                t = time.monotonic()
                with pytest.raises(DaemonError, match="went away while it ran") as exc:
                    c.result(n, "move", timeout_s=120)
                assert exc.value.code == "no_daemon" and time.monotonic() - t < 10, exc.value
        finally:
            if d.poll() is None:
                d.kill()


def test_a_second_daemon_on_the_same_board_is_refused_naming_the_first(rig, tmp_path):
    """One daemon per board: a second one, under another id on the same network, is refused at start
    (exit 2, naming the daemon that holds the board); a host that goes round zenoh to the board's
    port is refused by the board itself; the first daemon's link never drops."""
    from microcmm.link import Link, LinkError

    board, _, s, port = rig
    refused = board.refused
    d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "ux2",
                          "--connect", f"tcp/127.0.0.1:{port}", "--journal", str(tmp_path / "ux2.db")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = d.communicate(timeout=60)
    finally:
        if d.poll() is None:  # it was not refused: never leave it running
            d.kill()
    assert d.returncode == 2 and "already served by daemon 'lab-1'" in err and board.url in err, out + err
    with pytest.raises(LinkError, match="another host"):
        Link(board.url, timeout=5.0).open()
    assert board.refused == refused + 1
    status = DaemonClient(s, "lab-1").status()
    assert status["link"] == "up", status


def test_sigterm_mid_move_stops_the_machine_and_the_daemon_quietly_within_a_second(rig, tmp_journal):
    board, d, s, _ = rig
    home(s)
    far = [44.4187, -217.7315, -60.0]  # tens of mm: seconds of motion at the daemon's speed
    assert "accepted" in ask(s, "microcmm/lab-1/cmd/move", {"target_mm": far}), "the move was not accepted"
    time.sleep(0.5)
    t = time.monotonic()
    d.send_signal(signal.SIGTERM)
    assert d.wait(timeout=5) == 0
    took = time.monotonic() - t
    assert took < 1.5 * load.loaded(1.5), f"the daemon took {took:.2f} s to stop ({load.per_core():.1f} per core)"
    before = board.truth()["steps"]
    time.sleep(1.0)
    assert board.truth()["steps"] == before, "the machine kept moving after its daemon stopped"
    log = tmp_journal.with_suffix(".log").read_text()
    assert "stacks follow" not in log and "Thread 0x" not in log, log[-3000:]
    assert "cancelled, the machine stopped" in log, log[-3000:]
    wait_alive(s, False, timeout=5)
