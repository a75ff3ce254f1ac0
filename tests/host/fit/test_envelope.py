"""Minimax envelopes (ISO 5459's association of a datum of size) against independent checks: point sets
built with a known envelope; the optimality condition (the contacts' unit directions, weighted, sum to
zero: no shift of the feature can improve on them) proved by a linear programme of its own; a general
optimiser from another start never beating them, nor the least-squares start."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize

from microcmm.fit import fit_circle, fit_cylinder, fit_sphere
from microcmm.fit.envelope import CIRCUMSCRIBED, INSCRIBED, cylinder_envelope, round_envelope


def balanced(G) -> bool:
    """Whether some weights λ ≥ 0, Σλ = 1 make Σ λ_i G_i = 0 (``G (k, p)``): the KKT condition of a
    minimax optimum, each contact's gradient a row."""
    k, p = G.shape
    sol = linprog(np.zeros(k), A_eq=np.vstack([G.T, np.ones(k)]), b_eq=np.r_[np.zeros(p), 1.0],
                  bounds=[(0, None)] * k, method="highs")
    return sol.status == 0


def lobed_circle(rng, n: int, R: float, lobes: float, centre):
    """``n`` points round a circle of radius ``R`` (mm) in 2-D, each pushed out by up to ``lobes``."""
    a = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = R + lobes * rng.random(n)
    return np.asarray(centre) + np.column_stack([r * np.cos(a), r * np.sin(a)])


def test_a_circle_with_points_off_it_on_one_side_is_its_own_envelope():
    """Points on a circle (three a third of a turn apart hold it) and others outside it: the largest
    inscribed circle is that circle; and inside it, the smallest circumscribed one is."""
    c, R = np.array([3.0, -4.0]), 6.0
    a = np.radians([10.0, 130.0, 250.0, 40.0, 75.0, 170.0, 200.0, 300.0, 330.0])
    r = np.r_[R, R, R, R + 0.02, R + 0.005, R + 0.01, R + 0.03, R + 0.001, R + 0.02]
    P = c + np.column_stack([r * np.cos(a), r * np.sin(a)])
    ls = fit_circle(np.column_stack([P, np.zeros(len(P))]))
    e = round_envelope(P, ls.params["centre"][:2], inside=True)
    assert e.method == INSCRIBED and e.radius == pytest.approx(R, abs=1e-9) and np.allclose(e.params["centre"], c,
                                                                                               atol=1e-9), e
    assert set(e.contacts) == {0, 1, 2}
    Q = c + np.column_stack([(2 * R - r) * np.cos(a), (2 * R - r) * np.sin(a)])  # the others inside now
    e = round_envelope(Q, ls.params["centre"][:2], inside=False)
    assert e.method == CIRCUMSCRIBED and e.radius == pytest.approx(R, abs=1e-9) and set(e.contacts) == {0, 1, 2}, e


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(6, 60), st.floats(0.001, 0.2), st.booleans())
def test_round_envelopes_are_optimal_and_bracket_least_squares(seed, n, lobes, inside):
    rng = np.random.default_rng(seed)
    P = lobed_circle(rng, n, 5.0, lobes, [1.0, 2.0])
    ls = fit_circle(np.column_stack([P, np.zeros(n)]))
    c0 = ls.params["centre"][:2]
    if inside and np.max(np.diff(np.r_[np.sort(np.arctan2(*(P - c0).T[::-1])), np.pi * 3])) > np.pi * 0.9:
        return  # a gap of nearly half a turn: no inscribed circle to find
    e = round_envelope(P, c0, inside)
    r = np.linalg.norm(P - e.params["centre"], axis=1)
    assert (r >= e.radius - 1e-9).all() if inside else (r <= e.radius + 1e-9).all()
    at_ls = np.linalg.norm(P - c0, axis=1)  # the start's own envelope: the optimum improves on it
    assert (e.radius >= at_ls.min() - 1e-12) if inside else (e.radius <= at_ls.max() + 1e-12)
    u = (P[list(e.contacts)] - e.params["centre"]) / r[list(e.contacts), None]
    assert len(e.contacts) >= 2 and balanced(u), (e, u)  # no shift of the centre helps
    worst = (lambda x: -np.min(np.linalg.norm(P - x, axis=1))) if inside else \
        (lambda x: np.max(np.linalg.norm(P - x, axis=1)))
    other = minimize(worst, c0 + [0.05, -0.05], method="Nelder-Mead", options={"xatol": 1e-12, "fatol": 1e-14})
    assert (e.radius >= -other.fun - 1e-9) if inside else (e.radius <= other.fun + 1e-9), (e.radius, other.fun)


def test_an_arc_of_a_third_of_a_turn_has_no_inscribed_circle():
    a = np.radians(np.linspace(0, 120, 9))
    P = np.column_stack([5 * np.cos(a), 5 * np.sin(a)])
    with pytest.raises(ArithmeticError, match="do not enclose"):
        round_envelope(P, [0.0, 0.0], inside=True)
    assert round_envelope(P, [0.0, 0.0], inside=False).radius < 5.0  # a circumscribed one is smaller than its arc's


def test_a_sphere_on_its_octahedron_is_its_envelope():
    """The octahedron's six points on a sphere and the cube's eight outside it: the inscribed sphere is
    that sphere, its contacts the six; circumscribed about the cube's (pulled inside) points, the same."""
    octa = np.vstack([np.eye(3), -np.eye(3)])
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) / np.sqrt(3)
    c, R = np.array([1.0, -2.0, 3.0]), 8.0
    P = np.vstack([c + R * octa, c + (R + 0.01) * cube])
    start = fit_sphere(P).params["centre"] + [1e-3, -2e-3, 5e-4]
    e = round_envelope(P, start, inside=True)
    assert e.radius == pytest.approx(R, abs=1e-9) and np.allclose(e.params["centre"], c, atol=1e-9)
    assert set(e.contacts) == set(range(6)), e
    Q = np.vstack([c + R * octa, c + (R - 0.01) * cube])
    assert round_envelope(Q, start, inside=False).radius == pytest.approx(R, abs=1e-9)


@pytest.mark.parametrize("inside", [True, False])
def test_a_tilted_bore_with_lobes_has_its_known_inscribed_cylinder(inside):
    """Three rings of a cylinder tilted 3° and moved: on each ring three points (a third of a turn apart,
    each ring's turned by 40°) lie on the true cylinder, the others off it on the material's side (out of a
    bore, in on a shaft): the true cylinder is the envelope, found from the least-squares axis; the
    optimality condition holds over the axis's four degrees of freedom."""
    R, d = 4.0, np.array([np.sin(np.radians(3.0)), 0.0, np.cos(np.radians(3.0))])
    p0 = np.array([0.5, -0.3, 0.0])
    e1 = np.cross(d, [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    rng = np.random.default_rng(4)
    pts = []
    for k, s in enumerate((-6.0, 0.0, 6.0)):
        a = np.radians(np.arange(0, 360, 30) + 40 * k)
        off = np.where(np.arange(12) % 4 == 0, 0.0, rng.uniform(0.002, 0.02, 12)) * (1 if inside else -1)
        r = R + off
        pts.append(p0 + s * d + (r * np.cos(a))[:, None] * e1 + (r * np.sin(a))[:, None] * e2)
    P = np.vstack(pts)
    ls = fit_cylinder(P)
    e = cylinder_envelope(P, ls.params["point"], ls.params["direction"], inside)
    got = e.params["direction"] * np.sign(e.params["direction"] @ d)
    assert e.radius == pytest.approx(R, abs=1e-9) and np.allclose(got, d, atol=1e-9), e
    foot = p0 + ((e.params["point"] - p0) @ d) * d
    assert np.allclose(e.params["point"], foot, atol=1e-8), e.params
    assert (e.radius <= ls.params["radius"]) if inside else (e.radius >= ls.params["radius"])
    assert len(e.contacts) == 9


def test_a_cylinder_envelope_from_a_noisy_bore_is_optimal():
    """A bore measured with noise and lobes: the inscribed cylinder's contacts balance over shift and
    tilt (the KKT condition by its own programme), and no contact-free point lies inside it."""
    rng = np.random.default_rng(7)
    a = np.tile(np.radians(np.arange(0, 360, 20)), 4)
    s = np.repeat([-5.0, -2.0, 2.0, 5.0], 18)
    r = 3.0 + 0.004 * np.cos(3 * a) + rng.normal(0, 0.001, a.size)
    P = np.column_stack([r * np.cos(a), r * np.sin(a), s]) + [0.01, 0.02, 0.0]
    ls = fit_cylinder(P)
    e = cylinder_envelope(P, ls.params["point"], ls.params["direction"], inside=True)
    from microcmm.fit.zone import _coaxial

    _, residuals = _coaxial(P, e.params["point"], e.params["direction"])
    rr, J = residuals(np.zeros(4))
    assert (rr >= e.radius - 1e-9).all() and e.radius < ls.params["radius"]
    assert len(e.contacts) >= 4 and balanced(J[list(e.contacts)]), e.contacts
