"""Characteristics and their U from fitted features: against the scatter of repeated measurements."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm.fit import fit_plane
from microcmm.measure import evaluate
from microcmm.measure.derived import distance
from microcmm.measure.kinds import KINDS
from microcmm.measure.program import Derived, Feature, Program, Settings
from microcmm.measure.results import Row
from microcmm.measure.run import FeatureResult, feature_rows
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


@pytest.mark.parametrize(("deviation", "U", "tolerance", "verdict"), [
    (0.0, 0.01, (-0.05, 0.05), "pass"),
    (0.04, 0.01, (-0.05, 0.05), "pass"),  # 0.04 + 0.01 reaches the limit: still proven inside
    (0.045, 0.01, (-0.05, 0.05), "inconclusive"),
    (0.055, 0.01, (-0.05, 0.05), "inconclusive"),
    (0.07, 0.01, (-0.05, 0.05), "fail"),
    (-0.07, 0.01, (-0.05, 0.05), "fail"),
    (0.0, 0.2, (-0.05, 0.05), "inconclusive"),  # U wider than the tolerance: nothing can be proven
    (0.02, None, (-0.05, 0.05), "pass"),  # a form: no U, judged on its value
    (0.03, 0.001, (0.0, 0.02), "fail"),  # asymmetric limits
    (0.01, 0.001, (0.0, 0.02), "pass"),
    (0.01, 0.001, None, None),
])
def test_the_verdict_follows_iso_14253_1(deviation, U, tolerance, verdict):
    row = Row("f", "c", 10.0, 10.0 + deviation, U, tolerance=tolerance)
    assert row.verdict == verdict
    assert row.as_dict()["verdict"] == verdict
    assert Row("f", "c", 10.0, None, None, tolerance=(-1, 1)).verdict is None  # not measured: no verdict


def test_every_kind_reports_the_characteristics_its_tolerances_name():
    z, o = np.array([0.0, 0, 1]), np.zeros(3)
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.column_stack((5 * np.cos(t), 5 * np.sin(t), 0 * t))
    round_ = {"centre": o, "axis": z, "diameter": 10.0, "inside": False}
    cases = {"sphere": (sphere_iso10360_5(o, 10.0)[0], {"centre": o, "diameter": 20.0}),
             "circle": (ring, round_), "cylinder": (ring + np.repeat([[0, 0, 0.0], [0, 0, 3.0]], 6, axis=0), round_),
             "plane": (plane_grid(o, z, (4.0, 4.0), (3, 3))[0], {"point": o, "normal": z}),
             "line": (np.column_stack((t, 0 * t, 0 * t)), {"point": o, "direction": np.array([1.0, 0, 0]),
                                                          "normal": z}),
             "point": (np.zeros((3, 3)), {"point": o, "normal": z})}
    cone = KINDS["cone"]
    ring2 = np.concatenate([np.column_stack((s * np.tan(0.5) * np.cos(t), s * np.tan(0.5) * np.sin(t), 0 * t + s))
                            for s in (4.0, 9.0)])
    cases["cone"] = (ring2, {"apex": o, "axis": z, "half_angle": 0.5, "inside": False})
    assert set(cases) == set(KINDS)
    rng = np.random.default_rng(3)
    for kind, (P, nominal) in cases.items():
        P = P + rng.normal(0, 1e-4, P.shape)
        fit = KINDS[kind].fit(P, np.repeat(np.eye(3)[None] * 1e-8, len(P), axis=0))
        rows = feature_rows(Feature("f", kind, nominal, P, P, 1), fit)
        assert tuple(r.characteristic for r in rows) == KINDS[kind].characteristics, kind
        assert all(r.unit == KINDS[kind].units.get(r.characteristic, "mm") for r in rows), kind
    assert cone.units == {"axis direction": "deg", "half-angle": "deg"}


def test_the_expected_range_is_the_range_charts_d2():
    from microcmm.measure.results import expected_range

    for n, d2 in ((2, 1.128), (5, 2.326), (10, 3.078), (25, 3.931)):  # the SPC tables' d2
        assert expected_range(n) == pytest.approx(d2, abs=5e-4), n
    z = np.random.default_rng(3).normal(size=(20000, 25))
    assert np.mean(z.max(1) - z.min(1)) == pytest.approx(expected_range(25), rel=0.01)


@pytest.mark.parametrize("form, verdict", [(0.045, "pass"), (0.0588, "inconclusive"), (0.09, "inconclusive"),
                                           (0.12, "fail")])
def test_a_form_fails_only_beyond_what_its_noise_could_make(form, verdict):
    """A perfect Ø 20 mm sphere measured form 58.8 µm against 50 µm and was failed; with points of
    σ 15 µm (25 points: a noise floor of 59 µm) it is inconclusive, and fails only past 50 + 59 µm."""
    row = Row("ball", "form", 0.0, form, None, tolerance=(-0.05, 0.05), noise_floor=0.015 * 3.931)
    assert row.verdict == verdict


@pytest.mark.parametrize("form, verdict", [(0.006, "pass"), (0.008, "inconclusive"), (0.0125, "inconclusive"),
                                           (0.014, "fail")])
def test_a_tolerated_form_with_its_u_is_a_one_sided_zone(form, verdict):
    """A flatness the drawing tolerates (⏥ 0.010) with its U by draws (3 µm): ISO 14253-1's one-sided
    rule, as every geometric zone (value + U within the limit passes, value − U over it fails), the
    noise floor (4 µm) only reported."""
    row = Row("top", "flatness", 0.0, form, 0.003, tolerance=(0.0, 0.01), noise_floor=0.004, zone=True)
    assert row.verdict == verdict


def test_a_perfect_spheres_form_is_its_noise_floor_and_the_row_says_so():
    from microcmm.fit import fit_sphere
    from microcmm.measure.run import with_noise_floor

    P, n = sphere_iso10360_5([0.0, 0, 0], 10.0)
    sphere = Feature("ball", "sphere", {"centre": np.zeros(3), "diameter": 20.0}, P, n, 3, {"form": (-0.05, 0.05)})
    sigma, forms, floors = 0.015, [], []
    cov = np.broadcast_to(np.eye(3) * sigma ** 2, (25, 3, 3))
    for seed in range(200):
        pts = P + np.random.default_rng(seed).normal(0, sigma, P.shape)
        fit = fit_sphere(pts, cov)
        rows = {r.characteristic: r for r in with_noise_floor(feature_rows(sphere, fit),
                                                               FeatureResult(sphere, pts, cov, 0, fit))}
        forms.append(rows["form"].measured)
        floors.append(rows["form"].noise_floor)
        assert rows["form"].measured <= np.ptp(fit.residuals) + 1e-12  # the minimum zone, never wider than LS
    assert np.allclose(floors, sigma * 3.931, rtol=1e-3) and "noise floor 59.0 µm" in rows["form"].note
    # the zone has 4 degrees of freedom to narrow itself by: its width is under the floor
    assert 0.7 < np.mean(forms) / floors[0] < 0.9, np.mean(forms) / floors[0]  # 0.80 (LS: 0.91)
    assert np.mean([f - floors[0] > 0.05 for f in forms]) == 0.0  # a perfect sphere is never failed


def test_flatness_and_roundness_rows_are_the_minimum_zone_with_least_squares_beside():
    from microcmm.fit import fit_circle
    from microcmm.fit.zone import flatness, roundness
    from microcmm.measure.run import with_noise_floor

    rng = np.random.default_rng(185)  # test_zone's adversarial plate: least squares a third wider
    P = np.column_stack([rng.uniform(-10, 10, (8, 2)), rng.uniform(-0.01, 0.01, 8)])
    P[:2, 2] += 0.03
    up = np.tile([0, 0, 1.0], (8, 1))
    face = Feature("F", "plane", {"point": np.zeros(3), "normal": up[0]}, P, up, 3, {"flatness": (-0.05, 0.05)})
    cov = np.broadcast_to(np.eye(3) * 1e-8, (8, 3, 3))
    plane = fit_plane(P)
    row = next(r for r in with_noise_floor(feature_rows(face, plane), FeatureResult(face, P, cov, 0, plane))
               if r.characteristic == "flatness")
    ls = float(np.ptp(fit_plane(P).residuals))
    assert row.measured == pytest.approx(flatness(P).width, abs=1e-12) and row.measured < ls / 1.3
    assert f"minimum zone; least squares {ls * 1e3:.1f} µm" in row.note, row.note
    ang = np.linspace(0, 2 * np.pi, 13)[:-1]
    r = 10 + 0.004 * np.sign(np.sin(3 * ang)) + rng.uniform(-0.001, 0.001, 12)
    C = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.full(12, 5.0)])
    ring = Feature("R", "circle", {"centre": np.array([0, 0, 5.0]), "axis": np.array([0, 0, 1.0]), "diameter": 20.0,
                                   "inside": False}, C, np.zeros((12, 3)), 5)
    fit = fit_circle(C)
    measured = FeatureResult(ring, C, np.zeros((12, 3, 3)), 0, fit)
    row = next(r for r in with_noise_floor(feature_rows(ring, fit), measured) if r.characteristic == "roundness")
    assert row.measured == pytest.approx(roundness(C[:, :2]).width, abs=1e-9) and row.measured <= fit.form + 1e-12
