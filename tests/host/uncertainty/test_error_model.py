"""The error model: exact derivatives, AM–MC agreement, shares, adaptive MC, bounded memory."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from microcmm import ReachError
from microcmm.uncertainty import ESTIMATORS, LABELS, SourceVector, adaptive, analytical, pose_at, report, simulate
from microcmm.uncertainty.analytical import complex_step_jacobian, jacobian
from microcmm.uncertainty.montecarlo import RESERVOIR, coverage_factor, numerical_tolerance
from microcmm.uncertainty.sources import SIZE, split


@pytest.fixture(scope="module")
def proto(machine):
    return SourceVector(machine.budgets["prototype"])


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_complex_step_jacobian_matches_central_differences(machine, proto, name):
    f = ESTIMATORS[name]
    pose = pose_at(machine, machine.envelope_centre + [30.0, -25.0, 20.0])  # far from level pivots
    J = jacobian(f, machine, pose, proto)
    h = 1e-6
    E = np.eye(SIZE) * h
    fd = ((f(machine, pose, split(E), proto) - f(machine, pose, split(-E), proto)) / (2 * h)).T
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


def test_closed_form_trilateration_jacobian_is_the_complex_step_one(machine, proto):
    f = ESTIMATORS["trilateration"]
    pose = pose_at(machine, report.envelope_points(machine, 300))
    J = f.jacobian(machine, pose, proto)
    np.testing.assert_allclose(J, complex_step_jacobian(f, machine, pose, proto), rtol=0, atol=1e-13)
    assert jacobian(f, machine, pose, proto) is not None and J.shape == (300, 3, SIZE)


def test_length_sources_enter_alike(machine, proto):
    J = jacobian(ESTIMATORS["trilateration"], machine, pose_at(machine, machine.envelope_centre), proto)
    k_dead, k_read = LABELS.index("dead_distance a"), LABELS.index("laser_reading a")
    np.testing.assert_array_equal(J[:, k_dead], J[:, k_read])
    assert np.all(J[:, LABELS.index("cosine_angle b")] == 0)  # r (cos θ − 1) is flat at θ = 0
    assert np.all(J[:, LABELS.index("leg_angle ab")] == 0)  # trilateration does not use the angles


def test_am_and_mc_agree_within_3_percent_at_30_points(machine):
    r = report.agreement(machine, "prototype", "trilateration", n_points=30, n=20_000)
    assert r["agree_all"] and r["max_relative_difference"] < 0.03
    vols = [p["am_3sigma_vol_um"] for p in r["points"]]
    assert 700 < min(vols) and max(vols) < 800  # thesis Table C-3: 0.70…0.77 mm


def test_reference_method_agrees_away_from_level_pivots_and_says_why_not_near(machine):
    r = report.agreement(machine, "prototype", "reference_a", n_points=30, n=20_000)
    far = [p for p in r["points"] if p["singular_distance_mm"] > 30]
    near = [p for p in r["points"] if p["singular_distance_mm"] < 10]
    assert far and all(p["agree"] for p in far)
    assert near and not any(p["agree"] for p in near)
    assert "level" in r["why"] and "first-order model is not enough" in r["why"]


def test_shares_sum_to_one_and_parts_to_the_variance(machine, proto):
    pts = report.envelope_points(machine, 20)
    for name in ESTIMATORS:
        am = analytical(ESTIMATORS[name], machine, pose_at(machine, pts), proto)
        np.testing.assert_allclose(am.shares.sum(axis=-1), 1.0, rtol=1e-12)
        np.testing.assert_allclose(am.variance_parts.sum(axis=-1), np.diagonal(am.cov, axis1=-2, axis2=-1), rtol=1e-12)
        assert sum(am.grouped_shares().values()) == pytest.approx(np.ones(20), rel=1e-12)


def test_thesis_order_of_contributions(machine, proto):
    """Thesis Fig. 59: the pivot heights dominate, then the leg lengths."""
    shares = analytical(ESTIMATORS["trilateration"], machine, pose_at(machine, machine.envelope_centre),
                        proto).grouped_shares()
    order = sorted(shares, key=lambda k: -shares[k])
    assert order[:2] == ["pivot_z", "dead_distance"] and shares["pivot_z"] > 0.5


def test_table8_beside_the_thesis(machine):
    r = report.table8(machine)
    for budget in ("prototype", "design"):
        assert all(0.9 < x < 1.25 for x in r["rows"][budget]["ratio"]), r["rows"][budget]
    assert "trilateration" in r["why"]


def test_adaptive_mc_stops_at_the_stated_tolerance(machine, proto):
    pose = pose_at(machine, machine.envelope_centre)
    coarse = adaptive(ESTIMATORS["trilateration"], machine, pose, proto, ndig=1)
    fine = adaptive(ESTIMATORS["trilateration"], machine, pose, proto, ndig=2)
    assert coarse.converged and fine.converged
    assert coarse.n % 10_000 == 0 and coarse.n <= fine.n
    last = fine.history[-1]
    assert all(s <= t for s, t in zip(last["spread_mm"], last["tolerance_mm"], strict=True))
    # δ for u = 0.165 mm at two significant digits is 0.005 mm (JCGM 101 §7.9.2)
    assert numerical_tolerance(np.array([0.165]), 2)[0] == pytest.approx(0.005)
    am = analytical(ESTIMATORS["trilateration"], machine, pose, proto)
    np.testing.assert_allclose(fine.sigma, am.sigma, rtol=0.03)


def test_mc_memory_is_bounded(machine, proto):
    pose = pose_at(machine, machine.envelope_centre)
    tracemalloc.start()
    r = simulate(ESTIMATORS["trilateration"], machine, pose, proto, n=1_000_000)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert r.n == 1_000_000 and len(r.samples) == RESERVOIR
    assert peak < 64 * 2**20  # far under the 1 GiB the issue allows


def test_coverage_region(machine, proto):
    assert coverage_factor(0.95, 3) == pytest.approx(2.796, abs=1e-3)
    mc = simulate(ESTIMATORS["trilateration"], machine, pose_at(machine, machine.envelope_centre), proto, 50_000)
    k, semi, axes = mc.ellipsoid()
    np.testing.assert_allclose(axes.T @ mc.cov @ axes, np.diag((semi / k) ** 2), atol=1e-12)
    assert 0.95 <= mc.coverage() <= 0.99  # sums of uniforms have light tails: the normal region is conservative


def test_normal_sources_agree_too(machine, proto):
    budget = machine.budgets["prototype"]
    sv = SourceVector(budget)
    sv.uniform[:] = False
    sv.sigma = sv.epsilon / 3
    pose = pose_at(machine, machine.envelope_centre + [10, 10, 10])
    am = analytical(ESTIMATORS["trilateration"], machine, pose, sv)
    mc = simulate(ESTIMATORS["trilateration"], machine, pose, sv, 40_000)
    np.testing.assert_allclose(am.sigma, mc.sigma, rtol=0.03)
    assert am.sigma[0] == pytest.approx(analytical(ESTIMATORS["trilateration"], machine, pose, proto).sigma[0]
                                        * math.sqrt(3) / 3, rel=1e-9)


def test_bad_input_names_it(machine):
    with pytest.raises(ReachError, match="unreachable"):
        pose_at(machine, machine.envelope_centre + [0, 0, 400])
    with pytest.raises(ValueError, match="unknown estimator 'kalman'"):
        report.estimator("kalman")
    with pytest.raises(ValueError, match="unknown budget 'best'"):
        report.sources(machine, "best")


def test_error_map_shows_reference_method_degrading(machine, tmp_path):
    r = report.error_map(machine, tmp_path, n=15)
    tri, ref = r["estimators"]["trilateration"], r["estimators"]["reference_a"]
    assert tri["max_um"] < 1000 and ref["max_um"] > 100 * tri["max_um"]
    assert ref["median_um"] > 3 * tri["median_um"]
    assert all(open(p, "rb").read(4) == b"\x89PNG" for p in r["plots"])


def test_fused_estimator_is_exact_without_errors_and_never_worse(machine, proto):
    from microcmm.uncertainty.sources import zeros

    pts = report.envelope_points(machine, 12, seed=4)
    pose = pose_at(machine, pts)
    assert np.abs(ESTIMATORS["fused"](machine, pose, zeros((12,)), proto) - pts).max() < 1e-9
    fused = analytical(ESTIMATORS["fused"], machine, pose, proto).sigma_vol
    tri = analytical(ESTIMATORS["trilateration"], machine, pose, proto).sigma_vol
    assert np.all(fused <= tri * 1.0001) and np.mean(fused / tri) < 0.995


def test_fused_am_and_mc_agree(machine):
    r = report.agreement(machine, "prototype", "fused", n_points=6, n=20_000)
    assert r["agree_all"], r["max_relative_difference"]
