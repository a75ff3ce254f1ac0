"""The compiled Monte-Carlo path: the same estimator on the same draws as the NumPy path, and
draws with the distribution the budget states."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm.uncertainty import ESTIMATORS, SourceVector, pose_at, simulate
from microcmm.uncertainty.compiled import COMPILED
from microcmm.uncertainty.sources import SIZE, split


@pytest.fixture(scope="module", params=["prototype", "design"])
def budget(machine, request):
    return SourceVector(machine.budgets[request.param])


@pytest.mark.parametrize("name", ["trilateration", "reference_a", "reference_b", "reference_c"])
@pytest.mark.parametrize("offset", [[0, 0, 0], [20, 10, -30], [-35, 30, 40], [40, -40, -45]])
def test_compiled_form_is_the_estimator(machine, budget, name, offset):
    f = ESTIMATORS[name]
    pose = pose_at(machine, machine.envelope_centre + np.array(offset, dtype=float))
    draws = budget.draw(np.random.default_rng(7), 5001)  # odd: the strided layout too
    numpy_tips = f(machine, pose, split(draws), budget)
    spread = np.ptp(numpy_tips, axis=0).min()  # mm: 0.3 µm (design, trilateration) to 14 mm (prototype, reference)
    # equal to rounding: 1e-10 mm, or where the reference method is ill-conditioned (level pivots,
    # MACHINE.md 3) rounding amplified as much as the errors are, 1e-8 of their spread
    tol = 1e-10 if name == "trilateration" else max(1e-10, 1e-8 * spread)
    np.testing.assert_allclose(COMPILED[f](machine, pose, draws, budget), numpy_tips, rtol=0, atol=tol)
    assert spread > 100 * tol


@pytest.mark.parametrize("name", ["trilateration", "reference_b"])
def test_simulate_gives_the_same_result_either_way(machine, budget, name):
    pose = pose_at(machine, machine.envelope_centre + [10.0, -5.0, 20.0])
    fast = simulate(ESTIMATORS[name], machine, pose, budget, 30_001, seed=3)
    slow = simulate(ESTIMATORS[name], machine, pose, budget, 30_001, seed=3, compiled=False)
    np.testing.assert_allclose(fast.cov, slow.cov, rtol=1e-9, atol=0)
    np.testing.assert_allclose(fast.mean, slow.mean, rtol=0, atol=1e-11)


@pytest.mark.parametrize("n", [1, 2, 4095, 200_000])
def test_uniform_draws_fill_the_stated_interval(machine, n):
    sv = SourceVector(machine.budgets["prototype"])
    d = sv.draw(np.random.default_rng(0), n)
    assert d.shape == (n, SIZE) and d.dtype == np.float32
    assert np.all(np.abs(d) <= sv.epsilon.astype(np.float32))
    if n >= 100_000:  # the moments of U(-ε, ε): mean 0, σ = ε/√3, to the sampling error
        sigma = sv.epsilon / np.sqrt(3)
        np.testing.assert_allclose(d.mean(axis=0) / sigma, 0, atol=5 / np.sqrt(n))
        np.testing.assert_allclose(d.std(axis=0) / sigma, 1, atol=5 / np.sqrt(n))
        assert np.all(np.abs(d).max(axis=0) > 0.999 * sv.epsilon)
        assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 5 / np.sqrt(n)  # the two halves of a word independent


def test_normal_draws_only_where_the_budget_says(machine):
    sv = SourceVector(machine.budgets["prototype"])
    sv.uniform[3:6] = False
    sv.sigma = sv.epsilon / 3
    d = sv.draw(np.random.default_rng(1), 100_000).astype(float)
    assert np.all(np.abs(d[:, sv.uniform]) <= sv.epsilon[sv.uniform])
    np.testing.assert_allclose(d[:, 3:6].std(axis=0), sv.sigma[3:6], rtol=0.02)
    assert np.abs(d[:, 3:6]).max() > 3.5 * sv.sigma[3]  # tails beyond ε = 3σ: a normal, not a uniform
