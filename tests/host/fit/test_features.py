"""Circle, cylinder and point fits: NIST ATS references, a second independent minimiser, and
the propagated covariance against the scatter of repeated fits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from microcmm.fit import UnderConstrained, fit_circle, fit_cone, fit_cylinder, fit_point
from tests.host.fit.test_nist import load


def same_direction(a, b):
    return a * np.sign(a @ b)


def line_distance(p, d, q):
    """Distance of point ``q`` from the line through ``p`` along unit ``d``."""
    o = q - p
    return np.linalg.norm(o - (o @ d) * d)


@pytest.mark.parametrize("name", ["cir5", "cir10", "cir22"])
def test_circle3d_nist(name):
    pts, ref = load("Circle3d", name)
    f = fit_circle(pts)
    np.testing.assert_allclose(f.params["centre"], ref[:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(same_direction(f.params["normal"], ref[3:6]), ref[3:6], atol=1e-12)
    assert f.params["diameter"] == pytest.approx(ref[6], abs=1e-9)


def test_cylinder_nist():
    pts, ref = load("Cylinder", "cyl21")
    f = fit_cylinder(pts)
    d = same_direction(f.params["direction"], ref[3:6])
    np.testing.assert_allclose(d, ref[3:6], atol=1e-12)
    assert line_distance(f.params["point"], d, ref[:3]) < 1e-10
    np.testing.assert_allclose(f.params["point"], ref[:3], atol=1e-10)  # both: the centroid's foot
    assert f.params["diameter"] == pytest.approx(ref[6], abs=1e-10)


def cylinder_points(rng, n, R, length, axis, centre, noise, arc=2 * np.pi):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    a = rng.uniform(0, arc, n)
    t = rng.uniform(-length / 2, length / 2, n)
    P = centre + R * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2) + t[:, None] * axis
    return P + rng.normal(0, noise, P.shape)


@pytest.mark.parametrize("length", [40.0, 2.0])  # a long bore and a short disc: the seed finds both axes
def test_cylinder_matches_an_independent_minimiser(length):
    """scipy's trust-region minimiser on another parameterisation (axis angles, any point) agrees."""
    rng = np.random.default_rng(4)
    P = cylinder_points(rng, 300, 6.0, length, [0.2, -0.3, 1.0], np.array([10.0, -5, 30]), 0.01)
    f = fit_cylinder(P)

    def res(x):
        th, ph, px, py, R = x
        d = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        v = P - np.array([px, py, 0.0])
        return np.linalg.norm(v - (v @ d)[:, None] * d, axis=1) - R

    d0 = f.params["direction"] * np.sign(f.params["direction"][2])
    x0 = f.params["point"] - f.params["point"][2] / d0[2] * d0  # the axis where it crosses z = 0
    start = [np.arccos(d0[2]) + 0.01, np.arctan2(d0[1], d0[0]) - 0.01, x0[0] + 0.1, x0[1] - 0.1, 5.8]
    ref = least_squares(res, start, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert ref.x[4] == pytest.approx(f.params["radius"], abs=1e-9)
    assert np.sum(ref.fun ** 2) == pytest.approx(np.sum(f.residuals ** 2), rel=1e-9)
    assert f.form == pytest.approx(np.ptp(f.residuals))


def test_circle_and_cylinder_covariance_matches_the_scatter():
    rng = np.random.default_rng(5)
    sigma = 0.005
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack((8 * np.cos(a), 8 * np.sin(a), np.zeros_like(a)), -1) + [3.0, 4, 5]
    circles = [fit_circle(ring + rng.normal(0, sigma, ring.shape), cov=np.eye(3) * sigma**2) for _ in range(400)]
    r = np.array([c.params["radius"] for c in circles])
    cz = np.array([c.params["centre"][2] for c in circles])
    assert np.std(r) == pytest.approx(np.sqrt(circles[0].cov[5, 5]), rel=0.15)
    assert np.std(cz) == pytest.approx(np.sqrt(circles[0].cov[2, 2]), rel=0.15)  # offset along the normal
    base = cylinder_points(np.random.default_rng(6), 60, 5.0, 20.0, [0, 0, 1], np.zeros(3), 0.0)
    cyls = [fit_cylinder(base + rng.normal(0, sigma, base.shape), cov=np.eye(3) * sigma**2) for _ in range(300)]
    r = np.array([c.params["radius"] for c in cyls])
    assert np.std(r) == pytest.approx(np.sqrt(cyls[0].cov[4, 4]), rel=0.15)


def test_short_arcs_are_reported_not_fitted():
    a = np.linspace(0, 1e-3, 12)
    arc = np.stack((10 * np.cos(a), 10 * np.sin(a), np.zeros_like(a)), -1)
    arc += np.random.default_rng(7).normal(0, 1e-4, arc.shape) * [1, 1, 1]
    with pytest.raises(UnderConstrained):
        fit_circle(arc)
    with pytest.raises(UnderConstrained, match="at least 5"):
        fit_cylinder(arc[:4])
    narrow = cylinder_points(np.random.default_rng(8), 40, 5.0, 10.0, [0, 0, 1], np.zeros(3), 0.0, arc=1e-3)
    with pytest.raises(UnderConstrained):
        fit_cylinder(narrow)


def test_point_is_the_mean_with_its_covariance():
    rng = np.random.default_rng(9)
    pts = rng.normal([1.0, 2, 3], 0.01, (10, 3))
    f = fit_point(pts, cov=np.eye(3) * 1e-4)
    np.testing.assert_allclose(f.params["point"], pts.mean(axis=0))
    np.testing.assert_allclose(f.cov, np.eye(3) * 1e-5)
    assert fit_point(pts).sigma["x"] == pytest.approx(np.std(pts[:, 0], ddof=1) / np.sqrt(10))
    assert np.isnan(fit_point(pts[:1]).cov).all()  # one point, no covariance given: no uncertainty either


def cone_points(rng, n, apex, axis, half_angle, t_range, noise, arc=2 * np.pi):
    """Points on the cone of ``apex``, unit ``axis`` (widening along it), ``half_angle`` (rad), at
    axial distances ``t_range`` from the apex; normal noise ``noise`` mm along the surface normal."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    a = rng.uniform(0, arc, n)
    t = rng.uniform(*t_range, n)
    radial = np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2
    P = apex + t[:, None] * axis + (t * np.tan(half_angle))[:, None] * radial
    normal = np.cos(half_angle) * radial - np.sin(half_angle) * axis
    return P + rng.normal(0, noise, n)[:, None] * normal


@pytest.mark.parametrize("half_angle_deg", [5.0, 30.0, 60.0])  # near a cylinder, a countersink, near a plane
def test_cone_recovers_a_known_cone_and_agrees_with_an_independent_minimiser(half_angle_deg):
    rng = np.random.default_rng(10)
    apex, axis, psi = np.array([4.0, -3.0, 12.0]), np.array([0.3, 0.2, -1.0]), np.radians(half_angle_deg)
    exact = fit_cone(cone_points(rng, 200, apex, axis, psi, (5.0, 15.0), 0.0))
    d = axis / np.linalg.norm(axis)
    assert exact.params["half_angle"] == pytest.approx(psi, abs=1e-10)
    np.testing.assert_allclose(exact.params["apex"], apex, atol=1e-9)
    np.testing.assert_allclose(exact.params["direction"], d, atol=1e-12)  # widening along the axis given
    assert exact.rms < 1e-10
    P = cone_points(rng, 300, apex, axis, psi, (5.0, 15.0), 0.01, arc=np.pi)
    f = fit_cone(P)

    def res(x):  # another parameterisation: apex anywhere, axis by two angles, the half-angle
        th, ph, ax, ay, az, a = x
        u = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        v = P - [ax, ay, az]
        t = v @ u
        rho = np.linalg.norm(v - t[:, None] * u, axis=1)
        return rho * np.cos(a) - t * np.sin(a)

    u0 = f.params["direction"]
    start = [np.arccos(u0[2]) + 0.01, np.arctan2(u0[1], u0[0]) - 0.01, *(f.params["apex"] + 0.05),
             f.params["half_angle"] * 0.98]
    ref = least_squares(res, start, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert ref.x[5] == pytest.approx(f.params["half_angle"], abs=1e-8)
    assert np.sum(ref.fun ** 2) == pytest.approx(np.sum(f.residuals ** 2), rel=1e-8)


def test_cone_covariance_matches_the_scatter():
    rng = np.random.default_rng(11)
    sigma, psi = 0.005, np.radians(20)
    base = cone_points(np.random.default_rng(12), 80, np.zeros(3), [0, 0, 1], psi, (4.0, 12.0), 0.0)
    fits = [fit_cone(base + rng.normal(0, sigma, base.shape), cov=np.eye(3) * sigma**2) for _ in range(300)]
    angle = np.array([f.params["half_angle"] for f in fits])
    k = fits[0].cov_names.index("half_angle")
    assert np.std(angle) == pytest.approx(np.sqrt(fits[0].cov[k, k]), rel=0.15)
    with pytest.raises(UnderConstrained, match="at least 6"):
        fit_cone(base[:5])
