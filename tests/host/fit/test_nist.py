"""Feature fits against the NIST Algorithm Testing System reference pairs (tests/data/nist-l2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from microcmm.fit import UnderConstrained, fit_cone, fit_line, fit_plane, fit_sphere

DATA = Path(__file__).resolve().parents[2] / "data" / "nist-l2"


def load(kind: str, name: str):
    lines = (DATA / kind / f"{name}.ds").read_text().split("\n")
    n = int(lines[0])
    pts = np.array([[float(v) for v in ln.split()] for ln in lines[1:n + 1]])
    ref = np.array([float(v) for v in (DATA / kind / f"{name}.fit").read_text().split()])
    return pts, ref


def same_sense(v, ref):
    """``v`` turned to the reference's sense (NIST's directions have arbitrary sign), checked equal to it."""
    v = v * np.sign(v @ ref)
    np.testing.assert_allclose(v, ref, atol=1e-12)
    return v


@pytest.mark.parametrize("name", ["sph5", "sph14", "sph20"])
def test_sphere(name):
    pts, ref = load("Sphere", name)
    f = fit_sphere(pts)
    np.testing.assert_allclose(f.params["centre"], ref[:3], rtol=0, atol=1e-11)
    assert f.params["diameter"] == pytest.approx(ref[3], abs=1e-11)


@pytest.mark.parametrize("name", ["pla7", "pla22"])
def test_plane(name):
    pts, ref = load("Plane", name)
    f = fit_plane(pts)
    n = same_sense(f.params["normal"], ref[3:6])
    assert abs((f.params["point"] - ref[:3]) @ n) < 1e-11


def test_line3d():
    pts, ref = load("Line3d", "lin3")
    f = fit_line(pts)
    d = same_sense(f.params["direction"], ref[3:6])
    offset = f.params["point"] - ref[:3]
    assert np.linalg.norm(offset - (offset @ d) * d) < 1e-10  # distance between the lines


@pytest.mark.parametrize("name", sorted(p.stem for p in (DATA / "Line2d").glob("*.ds")))
def test_line2d(name):
    """Lines in a coordinate plane (one coordinate constant): the 3-D fit is the 2-D orthogonal regression."""
    pts, ref = load("Line2d", name)
    f = fit_line(pts)
    d = same_sense(f.params["direction"], ref[3:6])
    offset = f.params["point"] - ref[:3]
    assert np.linalg.norm(offset - (offset @ d) * d) < 1e-9


def test_cone():
    """Axis point (the centroid's foot), direction, orthogonal distance to the surface, apex angle."""
    pts, ref = load("Cone", "con17")
    f = fit_cone(pts)
    same_sense(f.params["direction"], ref[3:6])
    offset = f.params["point"] - ref[:3]
    assert np.linalg.norm(offset) < 1e-10  # both the centroid's foot on the axis
    assert f.params["distance"] == pytest.approx(ref[6], abs=1e-10)
    assert f.params["apex_angle_deg"] == pytest.approx(ref[7], abs=1e-10)


def test_sphere_on_a_cap_beats_the_algebraic_fit():
    """LESSONS: a 30° cap with 0.05 mm noise biases the algebraic radius; the geometric fit is not."""
    from microcmm.fit.sphere import algebraic_sphere

    rng = np.random.default_rng(1)
    R, errs_geo, errs_alg = 10.0, [], []
    for _ in range(20):
        th = rng.uniform(0, np.radians(30), 200)
        ph = rng.uniform(0, 2 * np.pi, 200)
        pts = R * np.stack((np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)), -1)
        pts += rng.normal(0, 0.05, pts.shape)
        errs_geo.append(fit_sphere(pts).params["radius"] - R)
        errs_alg.append(algebraic_sphere(pts)[1] - R)
    assert abs(np.mean(errs_geo)) < 0.3 * abs(np.mean(errs_alg))


def test_covariance_matches_scatter_of_repeated_fits():
    rng = np.random.default_rng(2)
    th = rng.uniform(0, np.pi, 50)
    ph = rng.uniform(0, 2 * np.pi, 50)
    base = 5 * np.stack((np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)), -1)
    fits = [fit_sphere(base + rng.normal(0, 0.01, base.shape), cov=np.eye(3) * 1e-4) for _ in range(400)]
    radii = np.array([f.params["radius"] for f in fits])
    predicted = np.sqrt(fits[0].cov[3, 3])
    assert np.std(radii) == pytest.approx(predicted, rel=0.15)


def exact_sets():
    """For each kind, a point set ``(n, 3)`` that determines it exactly, and the kind's fit."""
    from microcmm.fit import fit_circle, fit_cylinder

    a = np.radians([0.0, 100.0, 230.0])
    ring = np.column_stack((5 * np.cos(a), 5 * np.sin(a), 0 * a)) + [1.0, 2.0, 3.0]
    tet = np.array([[1.0, 1, 1], [-1, -1, 1], [-1, 1, -1], [1, -1, -1]]) * 3 / np.sqrt(3)
    b = np.radians([0.0, 72, 150, 215, 290])
    cyl = np.column_stack((4 * np.cos(b), 4 * np.sin(b), [0.0, 3, 6, 1, 5]))
    c = np.radians([0.0, 60, 130, 200, 250, 310])
    cone = np.column_stack(((np.array([4.0, 5, 6, 7, 8, 9]) * np.tan(0.4))[:, None] * np.column_stack(
        (np.cos(c), np.sin(c))), [4.0, 5, 6, 7, 8, 9]))
    return {"line": ([[0.0, 0, 0], [3.0, 4, 12]], fit_line), "plane": (ring, fit_plane), "circle": (ring, fit_circle),
            "sphere": (tet, fit_sphere), "cylinder": (cyl, fit_cylinder), "cone": (cone, fit_cone)}


@pytest.mark.parametrize("kind", ["line", "plane", "circle", "sphere", "cylinder", "cone"])
def test_exactly_determined_fits_have_zero_residuals_and_the_points_covariance(kind):
    """2 points for a line, 3 for a plane and a circle, 4 for a sphere, 5 for a cylinder, 6 for a cone:
    a fit through every point, its covariance propagated from the points' (checked against the
    scatter of fits of perturbed points), NaN without them; one point fewer is refused. Five points
    lie on several cylinders and six on several cones (the fit finds one of them, a perturbed set
    another), so their scatter says nothing about one solution's covariance and is not compared."""
    P, fit = exact_sets()[kind]
    P = np.asarray(P, dtype=float)
    f = fit(P, np.broadcast_to(np.eye(3) * 1e-8, (len(P), 3, 3)))
    assert f.dof == 0 or kind in ("line", "circle")
    np.testing.assert_allclose(f.residuals, 0.0, atol=1e-9)
    assert np.isfinite(f.cov).all() and np.all(np.diag(f.cov) > 0)
    assert np.isnan(np.diag(fit(P).cov)).all()
    rng = np.random.default_rng(4)
    name = f.cov_names[-1]
    key = {"radius": "radius", "offset": None, "tilt_e2": None, "distance": "distance"}.get(name)
    if key is not None and kind not in ("cylinder", "cone"):
        spread = [fit(P + rng.normal(0, 1e-4, P.shape)).params[key] for _ in range(400)]
        assert np.std(spread) == pytest.approx(f.sigma[name], rel=0.15)
    with pytest.raises(UnderConstrained):
        fit(P[:-1])


def test_under_constrained_fits_are_reported():
    with pytest.raises(UnderConstrained, match="at least 4"):
        fit_sphere(np.zeros((3, 3)))
    tiny = np.array([[np.cos(a), np.sin(a), 1e-9 * a] for a in np.linspace(0, 1e-4, 10)])
    with pytest.raises(UnderConstrained):
        fit_sphere(tiny * 10 + 1)
    with pytest.raises(ValueError, match="NaN"):
        fit_plane([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 1, 1]])
