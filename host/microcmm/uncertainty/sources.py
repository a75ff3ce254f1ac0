"""The error sources of thesis Table 5 / 6, as a vector of 24 components, and their budgets.

Per leg a, b, c: pivot x, y, z (joint run-out, runner-block parallelism, motor position),
laser reading, dead distance, cosine-error angle θ, Abbé angle α; per leg pair ab, bc, ca:
the deformation of the angle β between legs. A perturbation is a dict name -> ``(..., 3)``.
"""

from __future__ import annotations

import numba
import numpy as np

from ..machine import ERROR_SOURCES, Budget

NAMES = tuple(ERROR_SOURCES)  # pivot_x, pivot_y, pivot_z, laser_reading, dead_distance, abbe_angle, ...
PARTS = {"leg_angle": ("ab", "bc", "ca")}
LABELS = tuple(f"{name} {part}" for name in NAMES for part in PARTS.get(name, ("a", "b", "c")))
SIZE = len(LABELS)  # 24


def split(vector) -> dict:
    """Perturbation dict from an array ``(..., 24)`` (views, no copies)."""
    return {name: vector[..., 3 * k:3 * k + 3] for k, name in enumerate(NAMES)}


def zeros(shape=(), dtype=float) -> dict:
    """A perturbation of zeros with the batch shape ``shape``."""
    return split(np.zeros(tuple(shape) + (SIZE,), dtype=dtype))


class SourceVector:
    """A budget as arrays over the 24 components: bounds ``epsilon``, ``sigma``, ``uniform`` mask."""

    def __init__(self, budget: Budget):
        self.budget = budget
        self.abbe_offset = budget.abbe_offset
        src = [budget.sources[name] for name in NAMES]
        self.epsilon = np.repeat([s.epsilon for s in src], 3)
        self.sigma = np.repeat([s.sigma for s in src], 3)
        self.uniform = np.repeat([s.distribution == "uniform" for s in src], 3)

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws ``(n, 24)``: uniform in ±ε (δV = 2εR − ε, thesis 4.5.2) or normal with σ = ε/3.

        Single precision (24-bit uniforms, ample for an error's distribution), laid out source
        by source (a view of a ``(24, n)`` array: each source's draws contiguous, which is how
        the estimators read them). The uniforms come from the bit generator's raw 64-bit
        words, two per word, converted in compiled code: the generator's own float interface
        costs a call per number, half the Monte-Carlo's time.
        """
        out = np.empty((SIZE, n + n % 2), dtype=np.float32)
        _uniform(rng.bit_generator.random_raw(out.size // 2), -self.epsilon, 2.0 * self.epsilon, out)
        out = out[:, :n]
        normal = ~self.uniform
        if normal.any():
            out[normal] = rng.standard_normal((int(normal.sum()), n), dtype=np.float32) * \
                self.sigma[normal, None].astype(np.float32)
        return out.T


@numba.njit(cache=True)
def _uniform(raw, low, width, out):
    """``out[i, j] = low[i] + width[i] · u`` with u uniform in [0, 1): 24 bits from each half of
    the 64-bit words ``raw`` (as NumPy makes a float32 from 32 bits); ``out`` has an even number
    of columns, so each row takes whole words."""
    rows, n = out.shape
    half = n // 2
    scale = 2.0 ** -24
    mask = np.uint64(0xFFFFFF)
    for i in range(rows):
        lo, wd = low[i], width[i] * scale
        for j in range(half):
            x = raw[i * half + j]
            out[i, 2 * j] = lo + wd * np.int64((x >> np.uint64(40)) & mask)
            out[i, 2 * j + 1] = lo + wd * np.int64((x >> np.uint64(8)) & mask)
