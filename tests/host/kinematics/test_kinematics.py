"""Forward, DPKM and IPKM: the thesis's cross-checks, round trips to 1e-9 mm, property tests."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from microcmm import ReachError
from microcmm.kinematics import thesis
from microcmm.kinematics.reference_motor import singular_height
from microcmm.kinematics.rigid import pivot_distances_sq
from microcmm.vec3 import norm
from tests.conftest import envelope_points

TOL_MM = 1e-9


def test_neutral_pose_matches_machine_md(machine):
    P, l = machine.forward(np.full(3, 300.0))
    np.testing.assert_allclose(l, [407.30, 407.80, 407.55], atol=0.005)
    np.testing.assert_allclose(P, [14.42, -217.73, -9.34], atol=0.005)
    np.testing.assert_allclose(machine.envelope_centre, P)


def test_envelope_figures_match_machine_md(machine):
    P = envelope_points(machine, 20000)
    sol = machine.inverse(P)
    z, l = sol
    assert sol.reach.ok.all()
    assert z.min() == pytest.approx(191.8, abs=0.05) and z.max() == pytest.approx(429.0, abs=0.05)
    assert l.min() == pytest.approx(402.4, abs=0.1) and l.max() == pytest.approx(438.5, abs=0.1)
    assert np.degrees(machine.tilt(z, P)).max() == pytest.approx(14.3, abs=0.05)
    r = machine.laser_reading(l)
    assert r.min() > 18.0 and r.max() < 55.0  # MACHINE.md 9: readings 18…55 mm


def test_forward_of_inverse_1e5_points(machine):
    P = envelope_points(machine, 100_000, seed=1)
    sol = machine.inverse(P)
    assert sol.reach.converged.all() and sol.reach.iterations.max() <= 8
    P2, _ = machine.forward(sol[0])
    assert np.abs(P2 - P).max() < TOL_MM


def constraint_residuals(machine, z, P, l):
    """Independent check of a pose: leg lengths and the angles between legs."""
    u = machine.pivots(z) - P[..., None, :]
    leg = np.abs(norm(u) - l).max()
    cos = np.sum(u * np.roll(u, -1, axis=-2), axis=-1) / (norm(u) * np.roll(norm(u), -1, axis=-1))
    return leg, np.abs(cos - machine.cos_beta).max()


def test_forward_satisfies_rigid_constraints(machine):
    rng = np.random.default_rng(2)
    z = rng.uniform(150, 450, (10000, 3))
    P, l = machine.forward(z, check=False)
    leg, angle = constraint_residuals(machine, z, P, l)
    assert leg < TOL_MM and angle < 1e-13
    assert (P[:, 2] < machine.pivots(z)[..., 2].min(axis=-1)).all()  # tip hangs below the pivots


def level_configurations():
    """Motor heights with one, two or three pivot pairs exactly level, across the travel."""
    t = np.linspace(150, 450, 13)
    out = [np.full(3, v) for v in t]
    out += [np.array([v, v, w]) for v in t for w in (200.0, 380.0)]
    out += [np.array([w, v, v]) for v in t for w in (170.0, 420.0)]
    out += [np.array([v, w, v]) for v in t for w in (250.0, 333.0)]
    return np.array(out)


def test_dpkm_is_defined_at_level_pivots(machine):
    z = level_configurations()
    P, l = machine.forward(z, check=False)
    P2 = machine.dpkm(z, l)
    assert np.abs(P2 - P).max() < TOL_MM
    leg, angle = constraint_residuals(machine, z, P2, l)
    assert leg < TOL_MM and angle < 1e-13


def test_dpkm_matches_thesis_closed_form_away_from_level(machine):
    rng = np.random.default_rng(3)
    z = rng.uniform(160, 440, (300, 3))
    dz = np.abs(z - z[:, [1, 2, 0]])
    z = z[(dz[:, 0] > 5) & (dz[:, 2] > 5)]  # the closed form divides by z_b - z_a and z_c - z_a
    P, l = machine.forward(z, check=False)
    p = machine.pivots(z)
    ours = machine.dpkm(z, l)
    ref = np.array([thesis.dpkm_closed_form(p[k].tolist(), l[k].tolist()) for k in range(len(z))])
    assert np.abs(ours - ref).max() < 1e-7  # the closed form itself loses digits near level pivots
    assert np.abs(ours - P).max() < TOL_MM


def test_thesis_closed_form_breaks_at_level_pivots(machine):
    z = np.full(3, 300.0)
    P, l = machine.forward(z)
    with pytest.raises(ZeroDivisionError):
        thesis.dpkm_closed_form(machine.pivots(z).tolist(), l.tolist())


def test_ipkm_matches_fsolve(machine):
    P = envelope_points(machine, 40, seed=4)
    z, _ = machine.inverse(P)
    ref = np.array([thesis.ipkm_fsolve(machine, p) for p in P])
    assert np.abs(z - ref).max() < 1e-8


def test_dpkm_refuses_lengths_that_cannot_meet(machine):
    z = np.full(3, 300.0)
    with pytest.raises(ValueError, match="do not intersect"):
        machine.dpkm(z, np.array([10.0, 10.0, 10.0]))


def test_ipkm_flags_each_limit_per_point(machine):
    c = machine.envelope_centre
    targets = np.array([c, c + [0, 0, 200.0], c + [0, 0, -250.0], c + [0, 0, 160.0], [np.nan, 0, 0]])
    sol = machine.inverse(targets)  # a batch never raises
    assert sol.reach.ok.tolist() == [True, False, False, False, False]
    broken = sol.reach.broken()
    assert broken["motor a max"][1] and not broken["motor a max"][0]
    assert any(broken[f"motor {leg} min"][2] for leg in "abc")
    assert not sol.reach.converged[4]
    assert "did not converge" in sol.reach.violations((4,))[0]
    assert all(np.isfinite(sol[0][:4]).ravel())


def test_single_unreachable_target_raises_naming_the_limit(machine):
    with pytest.raises(ReachError) as err:
        machine.inverse(machine.envelope_centre + [0, 0, 200.0])
    assert any(v.startswith("motor a ") and "outside 150…450 mm" in v for v in err.value.violations)
    with pytest.raises(ReachError, match="laser reading"):
        machine.forward([150.0, 450.0, 150.0])


def test_jacobian_singular_values_in_envelope(machine):
    z, _ = machine.inverse(envelope_points(machine, 5000, seed=5))
    sv = np.linalg.svd(machine.jacobian(z), compute_uv=False)
    assert sv.min() > 0.47 - 0.01 and sv.max() < 1.48 + 0.01
    assert (sv[:, 0] / sv[:, 2]).max() <= 3.12


def test_jacobian_against_central_differences_and_its_inverse(machine):
    z, _ = machine.inverse(envelope_points(machine, 50, seed=6))
    J = machine.jacobian(z)
    h = 1e-4
    cols = [(machine.forward(z + h * e)[0] - machine.forward(z - h * e)[0]) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(J, np.stack(cols, axis=-1), atol=1e-7)
    eye = np.broadcast_to(np.eye(3), J.shape)
    np.testing.assert_allclose(machine.inverse_jacobian(z) @ J, eye, atol=1e-12)


def test_reference_motor_is_exact_without_errors(machine):
    rng = np.random.default_rng(7)
    z = rng.uniform(200, 420, (500, 3))
    P, l = machine.forward(z, check=False)
    for ref in range(3):
        others = [j for j in range(3) if j != ref]
        star = np.stack([singular_height(z[:, ref], ref, j, machine.origin, machine.slope)
                         for j in others], -1)
        far = (np.abs(z[:, others] - star) > 1.0).all(axis=1)  # nearer, a 0.1 mm hint may pick the twin root
        hint = z + rng.uniform(-0.1, 0.1, z.shape)  # the motors' own, inaccurate, positions
        z_all, P_ref = machine.dpkm_reference(z[far, ref], ref, l[far], hint[far])
        assert np.abs(z_all - z[far]).max() < 1e-8 and np.abs(P_ref - P[far]).max() < 1e-8


def test_reference_motor_is_ill_conditioned_near_level_pivots(machine):
    """∂z_b/∂l_b grows like 1/distance as pivot b nears the reference pivot's height (MACHINE.md 3)."""
    star = singular_height(300.0, 0, 1, machine.origin, machine.slope)
    assert 0 < star - 300.0 < 10.0  # a few mm from exact level, because the paths lean
    gains = []
    for dz in (50.0, 10.0, 1.0, 0.1):
        z = np.array([300.0, star + dz, 330.0])
        _, l = machine.forward(z)
        z1, _ = machine.dpkm_reference(z[0], 0, l + [0.0, 1e-9, 0.0], z)
        gains.append(abs(z1[1] - z[1]) / 1e-9)
    assert gains == sorted(gains) and gains[-1] > 100 * gains[0]


def test_pivot_distances_are_pairs_ab_bc_ca(machine):
    p = machine.pivots(np.array([200.0, 300.0, 400.0]))
    d2 = pivot_distances_sq(p)
    assert d2[0] == pytest.approx(np.sum((p[0] - p[1]) ** 2))
    assert d2[2] == pytest.approx(np.sum((p[2] - p[0]) ** 2))


# ---------------------------------------------------------------- property tests
coord = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(coord, coord, coord))
def test_property_inverse_then_forward(machine, u):
    lo, hi = machine.envelope_bounds
    P = lo + np.array(u) * (hi - lo)
    z, l = machine.inverse(P)
    P2, l2 = machine.forward(z)
    assert np.abs(P2 - P).max() < TOL_MM and np.abs(l2 - l).max() < TOL_MM


reading_scale = st.floats(0.99, 1.01, allow_nan=False)
reading_offset = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(150.0, 450.0), reading_scale, reading_offset, reading_scale, reading_offset)
def test_property_reading_model_pairs_invert(machine, laser_mm, motor_mm, k_l, o_l, k_m, o_m):
    """Each reading model's pair is inverse both ways, per leg, for any calibrated offset and scale."""
    from microcmm.kinematics import readings

    d, home = machine.dead_distance, machine.motor.home
    r, q = np.full(3, laser_mm), np.full(3, motor_mm)
    l = readings.leg_length(r, d, o_l, k_l)
    np.testing.assert_allclose(readings.laser_reading(l, d, o_l, k_l), r, atol=1e-10)
    z = readings.pivot_height(q, home, o_m, k_m)
    np.testing.assert_allclose(readings.motor_reading(z, home, o_m, k_m), q, atol=1e-10)
    assert np.all(np.abs(z - home - o_m - k_m * (q - home)) < 1e-9)


heights = st.floats(150.0, 450.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(heights, heights, heights, st.sampled_from(["free", "ab", "bc", "ca", "all"]))
def test_property_dpkm_of_forward(machine, za, zb, zc, level):
    z = np.array({"free": [za, zb, zc], "ab": [za, za, zc], "bc": [za, zb, zb],
                  "ca": [za, zb, za], "all": [za, za, za]}[level])
    sol = machine.forward(z, check=False)
    P, l = sol
    assert sol.reach.converged
    assert np.abs(machine.dpkm(z, l) - P).max() < TOL_MM


@settings(max_examples=200, deadline=None)
@given(heights, heights, heights)
def test_property_forward_then_inverse(machine, za, zb, zc):
    z = np.array([za, zb, zc])
    P, _ = machine.forward(z, check=False)
    start = z + 1.0  # the IPKM's own start is for the envelope; this covers the whole travel
    z2, _ = machine.inverse(P, z0=start, check=False)
    assert np.abs(z2 - z).max() < 1e-8
