"""Characteristics and their U from fitted features: against the scatter of repeated measurements."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm.fit import fit_plane
from microcmm.measure import evaluate
from microcmm.measure.program import Derived, Feature, Program, Settings
from microcmm.measure.results import distance
from microcmm.measure.run import FeatureResult
from microcmm.measure.strategy import plane_grid, sphere_iso10360_5


def block_faces(rng, sigma, length=10.0):
    a, na = plane_grid([0.0, 0, 0], [-1, 0, 0], (3.0, 3.0), (3, 3))
    b, nb = plane_grid([length, 0, 0], [1, 0, 0], (3.0, 3.0), (3, 3))
    return a + rng.normal(0, sigma, a.shape), b + rng.normal(0, sigma, b.shape), na, nb


def test_plane_to_plane_distance_and_its_uncertainty_match_the_scatter():
    rng = np.random.default_rng(11)
    sigma, cov = 0.003, np.eye(3) * 0.003**2
    d = Derived("length", "distance", ("A", "B"), 10.0, 1)
    rows = []
    for _ in range(600):
        a, b, _, _ = block_faces(rng, sigma)
        rows.append(distance(d, fit_plane(a, cov), fit_plane(b, cov)))
    measured = np.array([r.measured for r in rows])
    assert np.mean(measured) == pytest.approx(10.0, abs=3 * sigma / np.sqrt(600))
    assert np.std(measured) == pytest.approx(rows[0].U95 / 2, rel=0.12)  # U is k = 2


def test_evaluate_reports_every_characteristic_and_an_undetermined_feature():
    rng = np.random.default_rng(12)
    P, n = sphere_iso10360_5([0.0, 0, 0], 10.0)
    sphere = Feature("ball", "sphere", {"centre": np.zeros(3), "diameter": 20.0}, P, n, 3)
    a, b, na, nb = block_faces(rng, 0.001)
    fa = Feature("A", "plane", {"point": np.zeros(3), "normal": np.array([-1.0, 0, 0])}, a, na, 9)
    fb = Feature("B", "plane", {"point": np.array([10.0, 0, 0]), "normal": np.array([1.0, 0, 0])}, b, nb, 12)
    cov = np.broadcast_to(np.eye(3) * 1e-6, (25, 3, 3))
    from microcmm.fit import fit_sphere

    pts = P + rng.normal(0, 0.001, P.shape)
    results = [FeatureResult(sphere, pts, cov, 0, fit_sphere(pts, cov)),
               FeatureResult(fa, a, cov[:9], 0, fit_plane(a, cov[:9])),
               FeatureResult(fb, b[:2], cov[:2], 7, None, "a plane needs at least 4 points, got 2")]
    prog = Program("t", "t.toml", Settings(), [sphere, fa, fb], [Derived("L", "distance", ("A", "B"), 10.0, 20)])
    res = evaluate(prog, results)
    by = {(r.feature, r.characteristic): r for r in res.rows}
    assert by[("ball", "diameter")].measured == pytest.approx(20.0, abs=0.005)
    assert by[("ball", "diameter")].U95 > 0 and by[("ball", "form")].U95 is None
    assert by[("B", "plane")].measured is None and "not determined" in by[("B", "plane")].note
    assert by[("L", "distance")].measured is None  # never a number from an undetermined feature
    assert res.as_dict()["features"][2]["missed"] == 7


def test_shared_errors_widen_a_location_not_a_length(machine):
    """With the error model, U covers the budget's errors as shared by all points: a sphere's centre
    gets about a point's own uncertainty (it does not average out over 25 points), while a length,
    where they cancel, keeps the (larger) independent U."""
    from microcmm.estimate import tip
    from microcmm.fit import fit_point, fit_sphere

    c = machine.envelope_centre - [0, 0, 15.0]
    P, n = sphere_iso10360_5(c, 10.0)
    sphere = Feature("ball", "sphere", {"centre": c, "diameter": 20.0}, P, n, 3)
    ends = [c + [15.0, 0, 0], c + [25.0, 0, 0]]
    fa, fb = (Feature(name, "point", {"point": e, "normal": np.array([s, 0, 0.0])}, e[None], np.array([[s, 0, 0.0]]),
                      5) for name, e, s in (("A", ends[0], -1.0), ("B", ends[1], 1.0)))

    def cov(points):
        z, _ = machine.inverse(points)
        return tip(machine, z, machine.forward(z)[1] - machine.dead_distance)[1]

    feats = [FeatureResult(sphere, P, cov(P), 0, fit_sphere(P, cov(P)))]
    for f in (fa, fb):
        feats.append(FeatureResult(f, f.points, cov(f.points), 0, fit_point(f.points, cov(f.points))))
    prog = Program("t", "t.toml", Settings(), [sphere, fa, fb], [Derived("L", "distance", ("A", "B"), 10.0, 9)])
    plain = {(r.feature, r.characteristic): r.U95 for r in evaluate(prog, feats).rows}
    shared = {(r.feature, r.characteristic): r.U95 for r in evaluate(prog, feats, (machine, "fused", "prototype")).rows}
    point_u = 2 * np.sqrt(np.mean(np.diagonal(cov(P), axis1=1, axis2=2)))
    assert shared[("ball", "centre x")] > 2 * plain[("ball", "centre x")]
    assert shared[("ball", "centre x")] > 0.5 * point_u
    assert shared[("L", "distance")] == plain[("L", "distance")]  # the independent U is the larger here
