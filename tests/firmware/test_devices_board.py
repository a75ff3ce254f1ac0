"""The thesis's devices on the virtual board (``sim_config(devices="zaber-ild")``): the plant driven
through a byte-level Zaber T-LSR chain emulator and read by three ILD 1302 digital-output emulators,
each on a serial line at its baud rate, the firmware's real drivers on the controller's side; and
the ``linux`` board (the same controller under CPython) on the same emulators through pseudo-
terminals. The host stack runs on both unchanged: it homes, reaches a position, probes a sphere within the point's
uncertainty; the probe trigger stops the stages within the latency the line allows; a stage that
answers with an error, a chain with a stage missing, a garbled or lost laser stream: a latched fault
naming the device, and no point recorded."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from microcmm import Machine
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.pty_devices import LinuxRig
from microcmm.board.virtual import DEVICES
from microcmm.link import Link
from microcmm.sequencer import MotionError, Sequencer
from tests import load
from tests.firmware.conftest import SPHERE
from tests.waits import until

CENTRE, RADIUS = np.array(SPHERE["centre"]), SPHERE["radius"]
DRIFT_PPM = DEVICES["zaber-ild"]["ild_drift_ppm"]
PROBE_SPEED = 0.5  # mm/s
# from the controller's stop to the stages standing, at worst: one move packet already on the line,
# the broadcast stop itself (6.25 ms each at 9600 baud), the stage's command latency (0.5 ms); the
# controller's own reaction is a tick on an idle machine, more on a loaded one (stated, not bounded)
LINE_STOP_MS = 2 * 6.25 + 0.5
# the linux board polls the trigger (a byte on a pty from the emulator, which runs in its own loop)
# every tick: 20 ms on an idle PC; it cannot say when it sent the stop, so its reaction is in the bound,
# and on a loaded PC (its processes wait their turn: 62 ms seen at a load of 2 per core) it scales
# with the load per core; so do the emulated lines' own delays: the byte-level emulators run in the
# board's ticks, which a starved process stretches (47 ms seen from stop to standing beside three
# xdist workers: doubtful, not explained by the one-packet rule), so a loaded PC bounds it looser
LINUX_REACTION_MS = 20.0


def board(kind="sim-zaber-ild", **devices):
    # powered up at home: homing from above would drive the tip through the sphere below it
    cfg = sim_config(Machine.load(), workpieces=[SPHERE], laser_noise=0.002, time_scale=2.0, devices="zaber-ild")
    cfg["devices"].update(devices)
    return LinuxRig(cfg) if kind == "linux" else VirtualBoard(cfg)


def sequencer(link, m):
    faults = []
    link.on("fault", lambda msg: faults.append(msg.fields))
    s = Sequencer(link, m, probe_speed_mm_s=PROBE_SPEED)
    s.configure(deadman_ms=4000)
    s.faults = faults
    return s


def wait_fault(seq, text, timeout=5.0):
    """The first latched fault whose text has ``text``, waiting for it; fails naming what came."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        seq.link.poll(0.05)
        hit = [f for f in seq.faults if text in f["text"]]
        if hit:
            return hit[0]
    raise AssertionError(f"no fault with {text!r}; faults: {seq.faults}")


# the linux board's run here (a minute and a half) is in the lab tier: the default tier keeps its board
# contract on the same emulators (tests/firmware/test_boards.py) and this module through the virtual board
@pytest.fixture(scope="module", params=["sim-zaber-ild", pytest.param("linux", marks=pytest.mark.lab)])
def rig(request):
    m = Machine.load()
    with board(request.param) as b, Link(b.url) as link:
        s = sequencer(link, m)
        s.home()
        s.board = b
        yield s


def test_the_host_homes_moves_and_probes_through_the_devices(rig):
    s = rig
    truth = s.board.truth()
    assert truth["steps"] == [0, 0, 0] and s.link.fresh("state").steps == [0, 0, 0], truth
    s.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)
    target = CENTRE + [0, 0, 25.0]
    got = s.move_to(target, tol=0.005)
    truth = s.board.truth()
    # the step counts the host sees are the stages' own positions
    assert s.link.fresh("state").steps == [round(p) for p in truth["stage_positions"]], truth
    assert np.linalg.norm(np.array(truth["tip"]) - got.P) < 3 * np.sqrt(np.trace(got.cov)), (truth["tip"], got.P)
    errors, reactions, latencies = [], [], []
    for n in ([0, 0, 1.0], [0.6, 0, 0.8], [-0.6, 0, 0.8], [0, 0.6, 0.8], [0, -0.6, 0.8]):
        n = np.array(n)
        s.move_to(CENTRE + 16 * n + [0, 0, 8.0], tol=0.05)  # over the sphere, then down beside it
        res = s.probe(CENTRE + RADIUS * n, -n, prepos_mm=2.0, overtravel_mm=1.0)
        assert res.hit
        err = np.linalg.norm(res.point - CENTRE) - RADIUS
        assert abs(err) < max(3 * np.sqrt(np.trace(res.cov)), 0.01), (n, err, res.cov)
        errors.append(err)
        truth = s.board.truth()
        stops = [(t - truth["trigger_tick"]) / 1000 for t in truth["stopped_ticks"] if t is not None]
        assert stops, truth  # the stop reached the stages (moving, or between two setpoints)
        if "stop_sent_tick" in truth:  # the virtual board knows when its controller sent the stop
            reactions.append((truth["stop_sent_tick"] - truth["trigger_tick"]) / 1000)
            line = [ms - reactions[-1] for ms in stops]
            assert all(0 < ms <= LINE_STOP_MS * load.loaded(4) for ms in line), f"stop to standing {line} ms, {truth}"
        else:
            bound = (LINE_STOP_MS + LINUX_REACTION_MS) * load.loaded(2)
            assert all(0 < ms <= bound for ms in stops), (stops, bound, truth)
        latencies.append(max(stops))
    print(f"\n{type(s.board).__name__}: probed errors (µm): {np.round(np.array(errors) * 1e3, 2)}; trigger to stop "
          f"(ms): {np.round(latencies, 2)}, of which the controller's reaction {np.round(reactions, 2)}")
    truth = s.board.truth()
    lasers = truth.get("lasers", [])  # the virtual board's receivers (the linux board keeps its own)
    rates = truth.get("laser_rates_hz")  # the virtual board's receivers again
    for rate, ppm in zip(rates or [], DRIFT_PPM if rates else [], strict=True):  # each sensor's own clock
        # measured to ~10 ppm over a minute: the sensors' clocks (30, -20, 45 ppm off) told apart
        assert rate == pytest.approx(1e6 / 1333 / (1 + ppm * 1e-6), rel=2e-5), truth["laser_rates_hz"]
    assert all(stats["implausible"] == 0 and stream["lost_high"] + stream["lost_low"] <= 1 for stats, stream in lasers)


def test_a_contact_while_the_stages_follow_the_searchs_end_is_the_searchs(rig):
    """A serial chain follows its setpoints some ms behind (one packet at a time, 6.25 ms each): a search
    whose setpoints end a few µm past the surface meets it while the stages still run on. That contact
    is the search's: it was "probe trigger outside an armed move", a latched fault, the search read as
    ended without contact and its retract refused (issue 33's intermittent mid-program fault)."""
    s = rig
    n = np.array([0.0, 0.0, 1.0])
    s.probe_speed = 1.0  # mm/s: the stages' lag behind the setpoints (10-20 ms) is then past the margin
    try:
        for overtravel in (0.008, 0.005):  # mm past the surface; the probe triggers 1 µm into it
            s.move_to(CENTRE + 16 * n + [0, 0, 8.0], tol=0.05)
            res = s.probe(CENTRE + RADIUS * n, -n, prepos_mm=1.0, overtravel_mm=overtravel)
            assert res.hit and not s.faults, (overtravel, res, s.faults)
            err = np.linalg.norm(res.point - CENTRE) - RADIUS
            assert abs(err) < max(3 * np.sqrt(np.trace(res.cov)), 0.01), (overtravel, err, res.cov)
    finally:
        s.probe_speed = PROBE_SPEED


def test_a_stage_that_answers_with_an_error_is_a_latched_fault_naming_it(rig):
    s = rig
    s.link.command("clear_fault", code=0)
    s.board.truth("zaber 2 error 20")
    try:
        with pytest.raises(MotionError):
            s.move_to(CENTRE + [30.0, 0, 28.0], tol=0.05)
        f = wait_fault(s, "zaber stage 2")
        assert "target position out of range" in f["text"] and f["detail"] == 1, f
        assert s.link.fresh("state").flags & 0x0008, "the fault is latched"  # STATE_FAULT
    finally:
        s.board.truth("zaber 2 error 0")
        s.link.command("clear_fault", code=0)
        s.faults.clear()


def test_a_garbled_laser_stream_during_probing_records_nothing(rig):
    s = rig
    s.move_to(CENTRE + [0, 0, 25.0], tol=0.05)
    out = {}

    def probe():
        try:
            out["result"] = s.probe(CENTRE + [0, 0, RADIUS], np.array([0, 0, -1.0]), prepos_mm=3.0, overtravel_mm=1.0)
        except MotionError as exc:
            out["error"] = exc

    t = threading.Thread(target=probe)
    t.start()
    contact_z = CENTRE[2] + RADIUS + s.m.probe.ball_diameter / 2  # the ball's centre at the touch (mm)
    until(lambda: s.board.truth()["tip"][2] < contact_z + 2.0, 30,
          "the tip 1 mm into the slow approach")  # 2 mm short of the surface: 4 s at 0.5 mm/s
    s.board.truth("laser 1 garbage")
    t.join(timeout=30)
    assert "result" not in out, f"a point was recorded: {out}"
    assert "error" in out
    f = wait_fault(s, "laser b")  # the driver's own (garbled, implausible) or the probing move's (an error code)
    assert f["code"] == 7, f
    s.link.command("clear_fault", code=0)
    s.faults.clear()


def test_a_chain_with_a_stage_missing_and_a_lost_laser_are_named():
    m = Machine.load()
    with board(missing_stages=[3]) as b, Link(b.url) as link:
        s = sequencer(link, m)
        f = wait_fault(s, "zaber chain")
        assert f["text"] == "zaber chain: 2 of 3 stages answer (stage 3 missing)" and f["code"] == 10, f
        s.link.command("clear_fault", code=0)
        b.truth("laser 2 silent")
        f = wait_fault(s, "laser c")
        assert f["text"].startswith("laser c: no data for") and f["code"] == 7, f
