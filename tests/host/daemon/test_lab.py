"""A lab of machines on loopback: one zenoh router, four virtual boards with a daemon each that
connects to it (and listens on nothing), one monitor that lists them all and sees one vanish when
its daemon is killed; a second daemon with a machine id already on the network is refused; points
probed on all four at once, none lost or duplicated in the journals or on ``points``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import free_port
from microcmm.daemon import open_session, zenoh_config
from microcmm.daemon.client import DaemonClient, machines
from microcmm.journal import Journal

# four virtual boards and daemons at once: a lab run (make test-lab)
pytestmark = [pytest.mark.lab, pytest.mark.timeout(600)]
IDS = ("cmm-1", "cmm-2", "cmm-3", "cmm-4")
# just above the tip's home pose (-159.15 mm): probed from below, a short way from homing
SPHERE = {"kind": "sphere", "centre": [14.2382, -220.6743, -140.0], "radius": 10.0}
BOTTOM, UP = [14.2382, -220.6743, -150.0], [0, 0, 1]
# per machine; MICROCMM_LAB_PROBES=250 makes it the thousand-point run (about 20 minutes)
PROBES = int(os.environ.get("MICROCMM_LAB_PROBES", "6"))


def microcmm(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "microcmm", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lab")
    port = free_port()
    router = microcmm("router", "--listen", f"tcp/127.0.0.1:{port}")
    procs, boards = [router], []
    try:
        assert json.loads(router.stdout.readline())["router"] == f"tcp/127.0.0.1:{port}"
        for k, mid in enumerate(IDS):
            # real time: a board at 1x takes about a quarter of a core; four boards, their daemons and the
            # router share CI's two cores
            board = VirtualBoard(sim_config(Machine.load(), workpieces=[SPHERE], time_scale=1.0, seed=k + 1)).start()
            boards.append(board)
            d = microcmm("daemon", "--board", board.url, "--id", mid, "--connect", f"tcp/127.0.0.1:{port}",
                         "--journal", str(tmp / f"{mid}.db"), "--quiet", "--state-hz", "10", "--deadman-ms", "2000")
            procs.append(d)
            assert json.loads(d.stdout.readline())["machine"] == mid
        with open_session(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            deadline = time.monotonic() + 60
            while machines(s) != list(IDS) and time.monotonic() < deadline:
                time.sleep(0.2)
            assert machines(s) == list(IDS), machines(s)
            yield s, port, procs, boards, tmp
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for b in boards:
            b.stop()


def test_a_second_daemon_with_a_taken_id_is_refused(lab):
    _, port, _, boards, tmp = lab
    d = microcmm("daemon", "--board", boards[0].url, "--id", IDS[0], "--connect", f"tcp/127.0.0.1:{port}",
                 "--journal", str(tmp / "twin.db"))
    try:
        out, err = d.communicate(timeout=30)
    finally:
        if d.poll() is None:  # it was not refused: never leave it running
            d.kill()
    assert d.returncode == 2 and "already" in err and IDS[0] in err, out + err


def test_four_machines_probe_at_once_and_lose_nothing(lab):
    s, _, _, boards, tmp = lab
    assert machines(s) == list(IDS)
    seen = {mid: [] for mid in IDS}
    sub = s.declare_subscriber("microcmm/*/points", lambda smp: seen[str(smp.key_expr).split("/")[1]].append(
        json.loads(smp.payload.to_string())["id"]))
    results, errors = {}, []

    def run(mid):
        try:
            with DaemonClient(s, mid, action_timeout_s=120) as c:
                c.home()
                results[mid] = [c.probe(BOTTOM, UP, prepos_mm=2.0, overtravel_mm=1.5, feature="bottom")
                                for _ in range(PROBES)]
        except Exception as exc:  # noqa: BLE001 - reported below with the machine's id
            errors.append(f"{mid}: {exc}")

    threads = [threading.Thread(target=run, args=(mid,)) for mid in IDS]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300 + 10 * PROBES)
    time.sleep(0.5)
    sub.undeclare()
    # a restart under starvation fails safe; say whose watchdog reset it
    assert not errors, (errors, [f"{mid}: boots {b.boots}, watchdog resets {b.watchdog_resets}"
                                 for mid, b in zip(IDS, boards, strict=True)])
    for mid in IDS:
        ids = [p["id"] for p in results[mid]]
        wrong = [p for p in results[mid] if not (p["hit"] and abs(p["point_mm"][2] + 150.0) < 0.05)]
        assert not wrong, (mid, wrong)
        with Journal(tmp / f"{mid}.db") as j:
            assert [p.id for p in j.points()] == ids, mid  # each in its own journal, once, in order
        assert seen[mid] == ids, (mid, seen[mid], ids)  # and on points, once each


def test_one_monitor_lists_every_machine_and_sees_one_vanish(lab):
    _, port, procs, _, _ = lab
    mon = microcmm("monitor", "--connect", f"tcp/127.0.0.1:{port}", "--json")
    try:
        appeared, vanished = set(), []
        deadline = time.monotonic() + 30
        while appeared != set(IDS) and time.monotonic() < deadline:
            line = json.loads(mon.stdout.readline())
            if line["kind"] == "appeared":
                appeared.add(line["machine"])
        assert appeared == set(IDS)
        procs[-1].kill()  # cmm-4's daemon dies
        t = time.monotonic()
        while not vanished and time.monotonic() - t < 10:
            line = json.loads(mon.stdout.readline())
            if line["kind"] == "vanished":
                vanished.append((line["machine"], time.monotonic() - t))
        assert vanished and vanished[0][0] == IDS[-1] and vanished[0][1] < 3.0, vanished
    finally:
        mon.kill()
