"""The demo program end to end on the thesis's devices: the virtual machine driven through the Zaber
T-LSR chain emulator and read by the ILD 1302 digital-output emulators (``devices="zaber-ild"``),
the host stack unchanged. Every characteristic is within its U of the truth, as on the plain
virtual board, and nothing of the devices' lines went wrong."""

from __future__ import annotations

import time

import pytest

from microcmm import programs, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.measure import LocalProber, load, measure
from microcmm.sequencer import session
from tests.host.measure.calibrated import kinematically_calibrated

TIME_SCALE = 4.0  # the emulators work byte by byte: the unix port keeps up at 4x, not at the plain board's 8x


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return kinematically_calibrated(tmp_path_factory.mktemp("devices"))


def test_the_demo_program_on_the_zaber_and_ild_devices_is_within_u(calibrated):
    machine, true, power_up, cal, d = calibrated
    program = load(programs.path("demo"), cal)
    cfg = sim_config(true, workpieces=scene.WORKPIECES, laser_noise=0.002, time_scale=TIME_SCALE,
                     power_up=power_up.tolist(), devices="zaber-ild")
    t0 = time.monotonic()
    with VirtualBoard(cfg) as board, session(board.url, cal, "prototype", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), cal.probe.ball_diameter / 2,
                      error_model=(cal, DEFAULT_ESTIMATOR, "prototype"))
        devices = board.truth()
    print(f"\n{program.n_points} points in {time.monotonic() - t0:.0f} s; Zaber driver {devices['driver']}")
    truth = scene.truth_in(scene.calibrated_frame(machine, cal))
    checked = {}
    for row in res.rows:
        key = f"{row.feature}/{row.characteristic}"
        if key in truth and row.U95 is not None:
            err = row.measured - truth[key]
            assert abs(err) <= row.U95, f"{key}: error {err * 1e3:+.2f} µm, U {row.U95 * 1e3:.2f} µm"
            checked[key] = (err, row.U95)
    print("  " + "; ".join(f"{k}: {e * 1e3:+.2f} µm (U {u * 1e3:.2f})" for k, (e, u) in checked.items()))
    assert {"reference sphere/diameter", "reference sphere/centre z", "gauge block length/distance"} <= set(checked)
    assert max(u for _, u in checked.values()) < 0.03, checked
    assert devices["driver"]["errors"] == 0 and devices["driver"]["stray"] == 0, devices["driver"]
    for name, (stats, stream) in zip("abc", devices["lasers"], strict=True):
        assert stats == {"implausible": 0, "lost": 0} and stream["lost_low"] + stream["lost_high"] <= 1, (name, stats)
