"""The documented secure configurations on loopback: a daemon's own (host/docs/zenoh-secure.json5),
and a lab's router (zenoh-router-secure.json5) with a daemon that logs in to it as a client
(zenoh-daemon-client.json5). Sessions must log in; anyone logged in watches and asks for status;
only an operator commands."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port

DOCS = Path(__file__).resolve().parents[3] / "host" / "docs"
DOC = DOCS / "zenoh-secure.json5"


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("secure")
    port = free_port()
    (tmp / "users.txt").write_text("watcher:watch-pw\noperator:op-pw\n")
    cfg = DOC.read_text().replace("/etc/microcmm/zenoh-users.txt", str(tmp / "users.txt"))
    (tmp / "zenoh.json5").write_text(cfg.replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}"))
    with VirtualBoard(sim_config(Machine.load(), time_scale=5.0)) as board:
        d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "lab-1",
                              "--zenoh-config", str(tmp / "zenoh.json5"), "--journal", str(tmp / "j.db")],
                             stdout=subprocess.PIPE, text=True)
        try:
            json.loads(d.stdout.readline())
            yield port
        finally:
            d.terminate()
            d.wait(timeout=5)


def session(port, user=None, password=None, mode="peer"):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    if user:
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return zenoh.open(c)


def observe(port, user=None, password=None, mode="peer"):
    """What a session logged in as ``user`` gets: state samples (up to ten), a status reply, a stop
    reply, liveliness."""
    with session(port, user, password, mode) as s:
        got = []
        deadline = time.monotonic() + 10
        while not list(s.liveliness().get("microcmm/*/alive", timeout=0.5)) and time.monotonic() < deadline:
            if user is None or password.startswith("wrong"):
                break
            time.sleep(0.2)
        sub = s.declare_subscriber("microcmm/lab-1/telemetry/state", lambda smp: got.append(time.monotonic()))
        # wait for ten samples (a fraction of a second's worth): through a router the subscription takes
        # a while to reach the daemon, and on a loaded host the first second once brought only 3 or 6;
        # a session that may not watch gets none however long it waits (the 3 s of the deadline)
        deadline = time.monotonic() + (8.0 if user and not password.startswith("wrong") else 3.0)
        while len(got) < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
        for _ in range(3):  # an error reply (a query timed out on a loaded host, once in a fresh suite): again
            status = [True if r.ok is not None else r.err.payload.to_string()
                      for r in s.get("microcmm/lab-1/cmd/status", timeout=2)]
            if not any(isinstance(x, str) for x in status):
                break
        stop = [json.loads(r.ok.payload.to_string()) for r in s.get("microcmm/lab-1/cmd/stop", payload="{}",
                                                                      timeout=2) if r.ok is not None]
        alive = [str(r.ok.key_expr) for r in s.liveliness().get("microcmm/*/alive", timeout=1)]
    return len(got), status, stop, alive


def test_a_watcher_watches_but_cannot_command(daemon):
    n, status, stop, alive = observe(daemon, "watcher", "watch-pw")
    assert n >= 10 and status == [True] and alive == ["microcmm/lab-1/alive"]
    assert stop == []  # the query is denied: no reply


def test_an_operator_commands(daemon):
    n, status, stop, _ = observe(daemon, "operator", "op-pw")
    assert n >= 10 and status == [True] and stop == [{"ok": "sent", "cancelled": None}]


@pytest.mark.parametrize(("user", "password"), [(None, None), ("watcher", "wrong-pw")])
def test_without_valid_credentials_nothing_is_seen(daemon, user, password):
    assert observe(daemon, user, password) == (0, [], [], [])


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("secure-router")
    port = free_port()
    (tmp / "users.txt").write_text("daemon:daemon-secret\nwatcher:watch-pw\noperator:op-pw\n")
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = (DOCS / "zenoh-router-secure.json5").read_text().replace("/etc/microcmm/zenoh-users.txt",
                                                                     str(tmp / "users.txt"))
    (tmp / "router.json5").write_text(cfg.replace("tcp/127.0.0.1:7447", endpoint))
    (tmp / "daemon.json5").write_text((DOCS / "zenoh-daemon-client.json5").read_text().replace(
        "tcp/127.0.0.1:7447", endpoint))
    r = subprocess.Popen([sys.executable, "-m", "microcmm", "router", "--zenoh-config", str(tmp / "router.json5")],
                         stdout=subprocess.PIPE, text=True)
    with VirtualBoard(sim_config(Machine.load(), time_scale=5.0)) as board:
        d = subprocess.Popen([sys.executable, "-m", "microcmm", "daemon", "--board", board.url, "--id", "lab-1",
                              "--zenoh-config", str(tmp / "daemon.json5"), "--journal", str(tmp / "j.db"), "--quiet"],
                             stdout=subprocess.PIPE, text=True)
        try:
            json.loads(r.stdout.readline())
            json.loads(d.stdout.readline())
            yield port
        finally:
            for p in (d, r):
                p.terminate()
                p.wait(timeout=5)


def test_through_a_secured_router_a_watcher_watches_and_an_operator_commands(router):
    n, status, stop, alive = observe(router, "watcher", "watch-pw", mode="client")
    assert n >= 10 and status == [True] and alive == ["microcmm/lab-1/alive"], (n, status, alive)
    assert stop == []  # denied at the router
    n, status, stop, _ = observe(router, "operator", "op-pw", mode="client")
    assert n >= 10 and status == [True] and stop == [{"ok": "sent", "cancelled": None}], (n, status, stop)


def test_a_secured_router_refuses_strangers(router):
    with pytest.raises(zenoh.ZError):
        session(router, "watcher", "wrong-pw", mode="client")
