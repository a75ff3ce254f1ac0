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
    f = fit_sphere(np.array(points))
    assert np.linalg.norm(f.params["centre"] - CENTRE) < 0.05
    assert f.params["radius"] == pytest.approx(RADIUS, abs=0.03)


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
