"""The error sources of thesis Table 5 / 6, as a vector of 24 components, and their budgets.

Per leg a, b, c: pivot x, y, z (joint run-out, runner-block parallelism, motor position),
laser reading, dead distance, cosine-error angle θ, Abbé angle α; per leg pair ab, bc, ca:
the deformation of the angle β between legs. A perturbation is a dict name -> ``(..., 3)``.
"""

from __future__ import annotations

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

        Single precision (24-bit draws, ample for an error's distribution) halves the cost of
        the generator, which is a third of the Monte-Carlo's time; sums stay in double.
        """
        f32 = np.float32
        out = rng.random((n, SIZE), dtype=f32)
        out *= (2.0 * self.epsilon).astype(f32)
        out -= self.epsilon.astype(f32)
        if not self.uniform.all():
            normal = rng.standard_normal((n, SIZE), dtype=f32) * self.sigma.astype(f32)
            out = np.where(self.uniform, out, normal)
        return out
