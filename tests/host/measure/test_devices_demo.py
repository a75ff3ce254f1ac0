"""The demo program end to end on the thesis's devices: the virtual machine driven through the Zaber
T-LSR chain emulator and read by the ILD 1302 digital-output emulators (``devices="zaber-ild"``),
on the virtual board and on the linux board (the controller under CPython, the emulators behind
pseudo-terminals), the host stack unchanged. Every characteristic is within its U of the truth,
as on the plain virtual board, and nothing of the devices' lines went wrong."""

from __future__ import annotations

import time

import pytest

from microcmm import programs, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.pty_devices import LinuxRig
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.measure import LocalProber, load, measure
from microcmm.sequencer import session
from tests.host.measure.calibrated import kinematically_calibrated, within_u

# the emulators work byte by byte: the unix port keeps up at 4x, not at the plain board's 8x; the
# linux board and its emulator are two CPython processes beside the host, 2x on two cores
# the whole demo program twice, byte by byte through the emulators: a lab run (make test-lab); the
# devices' boards themselves are proven in make test (tests/firmware/test_devices_board.py)
pytestmark = [pytest.mark.lab, pytest.mark.timeout(600)]
BOARDS = {"sim-zaber-ild": (VirtualBoard, 4.0), "linux": (LinuxRig, 2.0)}


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return kinematically_calibrated(tmp_path_factory.mktemp("devices"))


@pytest.mark.parametrize("kind", BOARDS)
def test_the_demo_program_on_the_zaber_and_ild_devices_is_within_u(calibrated, kind):
    machine, true, power_up, cal, d = calibrated
    program = load(programs.path("demo"), cal)
    start, scale = BOARDS[kind]
    cfg = sim_config(true, workpieces=scene.WORKPIECES, laser_noise=0.002, time_scale=scale,
                     power_up=power_up.tolist(), devices="zaber-ild")
    t0 = time.monotonic()
    with start(cfg) as board, session(board.url, cal, "prototype", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), cal.probe.ball_diameter / 2,
                      error_model=(cal, DEFAULT_ESTIMATOR, "prototype"))
        devices = board.truth()
    print(f"\n{kind}: {program.n_points} points in {time.monotonic() - t0:.0f} s; Zaber driver {devices.get('driver')}")
    checked = within_u(res, machine, cal)
    assert max(u for _, u in checked.values()) < 0.03, checked
    if kind == "linux":
        return  # its drivers' counts stay in the board process: a fault would have stopped the program
    assert devices["driver"]["errors"] == 0 and devices["driver"]["stray"] == 0, devices["driver"]
    for name, (stats, stream) in zip("abc", devices["lasers"], strict=True):
        assert stats == {"implausible": 0, "lost": 0} and stream["lost_low"] + stream["lost_high"] <= 1, (name, stats)
