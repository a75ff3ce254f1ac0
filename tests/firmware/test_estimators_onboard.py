"""The estimators on the virtual board: tips from the machine's own readings against the plant's
ground truth, for a true machine that differs from its file within the prototype budget."""

from __future__ import annotations

import numpy as np

from microcmm import Machine, estimate
from microcmm.board import VirtualBoard, sim_config
from microcmm.calibration import planning, simulate
from microcmm.calibration.parameters import NAMES, apply
from microcmm.link import Link
from tests.firmware.conftest import MM
from tests.firmware.rig import POWER_UP, Rig, tour


def test_fused_is_the_default_and_beats_the_reference_motor_method():
    m = Machine.load()
    theta = simulate.true_theta(m, seed=8)
    for k in "abc":  # the motors and lasers read true; the geometry is off within the budget
        theta[NAMES.index(f"motor_scale {k}")], theta[NAMES.index(f"laser_scale {k}")] = 1.0, 1.0
        theta[NAMES.index(f"laser_offset {k}")] = 0.0
    offset = np.array([theta[NAMES.index(f"motor_offset {k}")] for k in "abc"])
    true = apply(m, theta)
    cfg = sim_config(true, laser_noise=0.01, time_scale=20.0, power_up=(offset + POWER_UP).tolist())
    with VirtualBoard(cfg) as board, Link(board.url) as link:
        assert link.command("configure", deadman_ms=30_000, state_period_ms=10, laser_batch=25, laser_period_us=1333,
                            travel_min=[-int(140 * MM)] * 3, travel_max=[int(140 * MM)] * 3,
                            speed_max=[int(4 * MM)] * 3, accel_max=[int(20 * MM)] * 3) == 0
        rig = Rig(link, board, m, np.random.default_rng(1))
        rows = []
        for P in tour(planning.candidates(m, 12, seed=31)):
            rig.move_to(P)
            rows.append(rig.observe())
    z, r, truth = (np.array(x) for x in zip(*rows, strict=True))
    rms = {}
    for name in ("fused", "trilateration", "reference_a"):
        P, cov = estimate.tip(m, z, r, name)
        err = P - truth
        rms[name] = float(np.sqrt(np.mean(np.sum(err * err, axis=-1))))
        vol = np.sqrt(np.trace(cov, axis1=-2, axis2=-1))
        assert np.all(np.linalg.norm(err, axis=-1) < 3 * vol), name  # inside the reported uncertainty
    print("rms volumetric error against the plant's truth (mm):", rms)
    assert estimate.DEFAULT_ESTIMATOR == min(rms, key=rms.get) or rms["fused"] <= 1.02 * min(rms.values())
    assert rms["fused"] < rms["reference_a"]
