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
