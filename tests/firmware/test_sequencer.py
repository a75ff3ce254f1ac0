"""Movement and measurement control on the virtual board: a reached position and probed points on a
reference sphere, against the plant's ground truth and within the reported uncertainty."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm import Machine, ReachError
from microcmm.board import VirtualBoard, sim_config
from microcmm.fit import fit_sphere
from microcmm.link import Link
from microcmm.sequencer import Sequencer

CENTRE, RADIUS = np.array([14.4187, -217.7315, -30.0]), 10.0


@pytest.fixture(scope="module")
def seq():
    m = Machine.load()
    sphere = {"kind": "sphere", "centre": CENTRE.tolist(), "radius": RADIUS}
    cfg = sim_config(m, workpieces=[sphere], laser_noise=0.005, time_scale=5.0)
    with VirtualBoard(cfg) as board, Link(board.url) as link:
        s = Sequencer(link, m, probe_speed_mm_s=0.5)
        s.configure(deadman_ms=5000)
        s.board = board
        yield s


def test_unreachable_target_is_refused_before_moving(seq):
    before = seq.link.fresh("state").steps
    with pytest.raises(ReachError, match="motor"):
        seq.move_to(seq.m.envelope_centre + [0, 0, 300])
    assert seq.link.fresh("state").steps == before


def test_move_reaches_the_target_within_tolerance(seq):
    seq.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)  # round the sphere, not through it
    target = CENTRE + [0, 0, 25.0]
    got = seq.move_to(target, tol=0.005)
    truth = np.array(seq.board.truth()["tip"])
    assert got.error_mm <= 0.005 or got.corrections == 4
    assert np.linalg.norm(truth - target) < 0.03  # the lasers' noise and the reading model's exactness
    assert np.linalg.norm(truth - got.P) < 3 * np.sqrt(np.trace(got.cov))


def test_probing_a_sphere_gives_its_centre_and_radius(seq):
    points, sigmas = [], []
    normals = [np.array([0, 0, 1.0])] + [np.array([np.cos(a) * np.sin(np.pi / 4), np.sin(a) * np.sin(np.pi / 4),
                                                   np.cos(np.pi / 4)]) for a in np.linspace(0, 2 * np.pi, 6)[:-1]]
    for n in normals:
        res = seq.probe(CENTRE + RADIUS * n, -n, prepos_mm=4.0, overtravel_mm=1.5)
        assert res.hit
        points.append(res.point)
        sigmas.append(np.sqrt(np.trace(res.cov)))
        err = np.linalg.norm(res.point - CENTRE) - RADIUS  # distance from the true surface
        assert abs(err) < max(3 * sigmas[-1], 0.02)
        # each motor's direction of approach (its backlash), as the search's last millimetre runs it
        z_in, z_out = (seq.m.inverse(res.centre + k * n)[0] for k in (0.0, 1.0))
        ran = np.abs(z_in - z_out) > 0.01
        np.testing.assert_array_equal(res.readings[2][ran], np.sign(z_in - z_out)[ran], err_msg=str(n))
    f = fit_sphere(np.array(points))
    assert np.linalg.norm(f.params["centre"] - CENTRE) < 0.05
    assert f.params["radius"] == pytest.approx(RADIUS, abs=0.03)


def test_the_search_runs_straight_along_the_approach(seq):
    """A CMM approaches along the surface normal: its ball correction assumes so. A search of 10 mm
    (one segment straight in pivot heights bent it by 0.15 mm) stays on its line to the contact."""
    n = np.array([0.0, -1.0, 0.0])
    nominal, prepos = CENTRE + RADIUS * n, 10.0
    seq.move_to(CENTRE + [30.0, -30.0, 0.0], tol=0.05)  # beside the sphere, round it
    seq.move_to(nominal + (prepos + seq.m.probe.ball_diameter / 2) * n, tol=0.05)
    start = np.array(seq.board.truth()["tip"])
    res = seq.probe(nominal, -n, prepos_mm=prepos, overtravel_mm=1.5)
    assert res.hit
    stop = res.centre  # the ball's centre at the contact, as the lasers measured it (σ a few µm here)
    along = (stop - start) @ -n
    off = np.linalg.norm((stop - start) - along * -n)
    assert along > prepos - 0.5, f"contact {along:.3f} mm along a {prepos} mm approach"
    assert off < 0.003 + 3 * np.sqrt(np.trace(res.cov)), f"the tip left its line by {off * 1e3:.1f} µm"


def test_moves_at_the_motors_top_speed_are_accepted_in_26_directions(seq):
    top = Sequencer(seq.link, seq.m, speed_mm_s=seq.m.motor.max_speed)
    top.seg_id = seq.seg_id + 100  # its own segment ids on the shared link
    centre = CENTRE + [0.0, -30.0, 20.0]  # clear of the sphere
    top.move_to(centre, tol=0.05)
    for d in [np.array(v) for v in np.ndindex(3, 3, 3) if v != (1, 1, 1)]:
        u = (d - 1) / np.linalg.norm(d - 1)
        for P in (centre + 2.0 * u, centre):
            got = top.move_to(P, tol=0.05)  # a refused segment raises MotionError
            assert got.error_mm <= 0.05, (u, got)


def test_a_search_at_the_motors_top_speed_is_accepted(seq):
    """A search's segments ramp in 50 ms, which at more than 1 mm/s asks more than the motors' 20 mm/s²:
    at 2 mm/s the controller refused the first ("segment refused: bad value"). The ramp now follows
    the speed; at the motors' top speed the search runs and finds the sphere's top."""
    fast = Sequencer(seq.link, seq.m, probe_speed_mm_s=seq.m.motor.max_speed)
    fast.seg_id = seq.seg_id + 200  # its own segment ids on the shared link
    n = np.array([0.0, 0.0, 1.0])
    seq.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)  # round the sphere, then above it
    seq.move_to(CENTRE + [0, 0, 25.0], tol=0.05)
    res = fast.probe(CENTRE + RADIUS * n, -n, prepos_mm=3.0, overtravel_mm=1.5)
    assert res.hit
    # at 4 mm/s the probe overtravels a few µm before the stop: the point is dated at the trigger
    assert abs(np.linalg.norm(res.point - CENTRE) - RADIUS) < max(3 * np.sqrt(np.trace(res.cov)), 0.02)


def test_a_missed_surface_is_a_result(seq):
    res = seq.probe(CENTRE + [30.0, 0, 0], [-1.0, 0, 0], prepos_mm=2.0, overtravel_mm=1.0)  # nothing there
    assert not res.hit and res.point is None


def test_sequential_moves_one_motor_at_a_time_to_tolerance(seq):
    from microcmm.sequencer import _single_motor_poses

    poses = _single_motor_poses(np.array([300.0, 310, 320]), np.array([3.0, -6, 9]), 2)
    assert np.all(np.count_nonzero(np.diff(np.vstack(([300.0, 310, 320], poses)), axis=0), axis=1) == 1)
    np.testing.assert_allclose(poses[-1], [303.0, 304, 329])
    seq.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)
    seq.strategy = "sequential"
    try:
        target = CENTRE + [22.0, 6.0, 22.0]
        got = seq.move_to(target, tol=0.005)
    finally:
        seq.strategy = "coordinated"
    truth = np.array(seq.board.truth()["tip"])
    assert got.strategy == "sequential" and (got.error_mm <= 0.005 or got.corrections >= 4)
    assert np.linalg.norm(truth - target) < 0.03


def test_a_move_refused_for_a_latched_fault_names_the_fault(seq):
    from microcmm.sequencer import MotionError

    assert seq.link.command("estop", reason=1) == 0
    try:
        with pytest.raises(MotionError, match="segment refused: fault latched: e-stop from host"):
            seq.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)
    finally:
        assert seq.link.command("clear_fault", code=0) == 0
        seq.link.drain("fault")
    seq.move_to(CENTRE + [30.0, 0, 25.0], tol=0.05)  # cleared: it moves again
