"""The Monte-Carlo model (MC, thesis 4.5.2; JCGM 101).

Draws of the 24 sources go through the estimator in chunks, so memory stays bounded for any
number of draws: only the sums for the mean and covariance and a bounded reservoir of
samples (for histograms and the coverage check) are kept. ``simulate`` runs a fixed number
of draws (the thesis used 20 000); ``adaptive`` runs batches until the mean and standard
deviation of every axis are stable to the numerical tolerance of JCGM 101 §7.9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from .compiled import COMPILED
from .estimators import Pose
from .sources import SourceVector, split

CHUNK = 4096
RESERVOIR = 100_000


def coverage_factor(p: float = 0.95, dims: int = 3) -> float:
    """k of the p coverage ellipsoid of a dims-dimensional normal: 2.796 for 95 % in 3-D (JCGM 102)."""
    return math.sqrt(chi2.ppf(p, dims))


@dataclass
class MCResult:
    """MC at one point: nominal tip ``P0`` (3,), ``n`` draws, ``mean`` (3,), ``cov`` (3, 3) in mm / mm²."""

    P0: np.ndarray
    n: int
    mean: np.ndarray
    cov: np.ndarray
    samples: np.ndarray  # (≤ RESERVOIR, 3) deviations from P0, mm
    batches: int = 1
    tolerance: np.ndarray | None = None  # per axis, mm (adaptive runs)
    converged: bool = True
    history: list = field(default_factory=list)

    @property
    def sigma(self):
        return np.sqrt(np.diag(self.cov))

    @property
    def sigma_vol(self):
        return float(np.sqrt(np.trace(self.cov)))

    @property
    def bias(self):
        """Mean deviation from the error-free estimate (mm): nonzero where the estimator is nonlinear."""
        return self.mean - self.P0

    def ellipsoid(self, p: float = 0.95):
        """The p coverage region: ``(k, semi-axes (3,) mm, axes (3, 3) columns)`` around ``mean``."""
        k = coverage_factor(p)
        w, v = np.linalg.eigh(self.cov)
        return k, k * np.sqrt(np.maximum(w, 0.0)), v

    def coverage(self, p: float = 0.95) -> float:
        """Fraction of the kept samples inside the p coverage ellipsoid (≈ p where the output is normal)."""
        d = self.samples - (self.mean - self.P0)
        m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(self.cov), d)
        return float(np.mean(m2 <= coverage_factor(p) ** 2))


class _Sums:
    def __init__(self):
        self.n, self.s1, self.s2, self.kept = 0, np.zeros(3), np.zeros((3, 3)), []

    def add(self, d):
        self.n += d.shape[0]
        self.s1 += d.sum(axis=0)
        self.s2 += d.T @ d
        room = RESERVOIR - sum(len(k) for k in self.kept)
        if room > 0:
            self.kept.append(d[:room].copy())

    def mean_cov(self):
        mean = self.s1 / self.n
        return mean, (self.s2 - self.n * np.outer(mean, mean)) / (self.n - 1)


def _point(pose: Pose) -> Pose:
    if np.shape(pose.P) != (3,):
        raise ValueError("Monte-Carlo runs one point at a time: give the pose of a single tip")
    return pose


def _deviations(estimator, machine, pose, sources, rng, n, P0, compiled):
    """``n`` draws through the estimator (its compiled form where it has one and ``compiled``),
    minus the nominal tip: ``(n, 3)`` mm."""
    draws = sources.draw(rng, n)
    fast = COMPILED.get(estimator) if compiled else None
    P = fast(machine, pose, draws, sources) if fast else estimator(machine, pose, split(draws), sources)
    return P - P0


def _nominal(estimator, machine, pose, sources):
    return estimator(machine, pose, split(np.zeros(24)), sources)


def simulate(estimator, machine, pose: Pose, sources: SourceVector, n: int = 20_000, seed=0,
             compiled: bool = True) -> MCResult:
    """A fixed number ``n`` of draws at one point (``compiled=False``: the NumPy path throughout)."""
    pose = _point(pose)
    rng = np.random.default_rng(seed)
    P0 = _nominal(estimator, machine, pose, sources)
    sums = _Sums()
    for start in range(0, n, CHUNK):
        sums.add(_deviations(estimator, machine, pose, sources, rng, min(CHUNK, n - start), P0, compiled))
    mean, cov = sums.mean_cov()
    return MCResult(P0, n, P0 + mean, cov, np.concatenate(sums.kept))


def numerical_tolerance(u: np.ndarray, ndig: int = 2) -> np.ndarray:
    """JCGM 101 §7.9.2: u written with ndig significant digits as c·10^l gives δ = ½·10^l."""
    exponent = np.floor(np.log10(np.maximum(u, 1e-300))) - (ndig - 1)
    return 0.5 * 10.0 ** exponent


def adaptive(estimator, machine, pose: Pose, sources: SourceVector, ndig: int = 2, p: float = 0.95,
             seed=0, max_draws: int = 5_000_000, compiled: bool = True) -> MCResult:
    """JCGM 101 §7.9: batches of M = max(100/(1−p), 10⁴) draws until, for every axis, twice the
    standard deviations of the batch means and batch σ's over √h fall below δ(σ, ndig)."""
    pose = _point(pose)
    rng = np.random.default_rng(seed)
    P0 = _nominal(estimator, machine, pose, sources)
    M = max(math.ceil(100 / (1 - p)), 10_000)
    sums, means, sigmas, history = _Sums(), [], [], []
    converged = False
    while sums.n + M <= max_draws:
        batch = _Sums()
        for start in range(0, M, CHUNK):
            d = _deviations(estimator, machine, pose, sources, rng, min(CHUNK, M - start), P0, compiled)
            batch.add(d)
            sums.add(d)
        m, c = batch.mean_cov()
        means.append(m)
        sigmas.append(np.sqrt(np.diag(c)))
        h = len(means)
        if h < 2:
            continue
        _, cov = sums.mean_cov()
        delta = numerical_tolerance(np.sqrt(np.diag(cov)), ndig)
        spread = 2 * np.maximum(np.std(means, axis=0, ddof=1), np.std(sigmas, axis=0, ddof=1)) / math.sqrt(h)
        history.append({"draws": sums.n, "spread_mm": spread.tolist(), "tolerance_mm": delta.tolist()})
        if np.all(spread <= delta):
            converged = True
            break
    mean, cov = sums.mean_cov()
    return MCResult(P0, sums.n, P0 + mean, cov, np.concatenate(sums.kept), batches=len(means),
                    tolerance=numerical_tolerance(np.sqrt(np.diag(cov)), ndig), converged=converged,
                    history=history)
