"""A characteristic as a metrologist reads it: nominal, measured, deviation, the expanded
uncertainty U (k = 2, about 95 %), the tolerance and the verdict. Each feature kind makes its
rows (``kinds``), the derived characteristics theirs (``derived``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

K95 = 2.0  # coverage factor
FORMS = ("form", "straightness", "flatness", "roundness", "cylindricity")  # max - min residual characteristics


@lru_cache(maxsize=256)
def expected_range(n: int) -> float:
    """E[max - min] of ``n`` independent standard normal values (d2 of the range chart: 3.931 for 25),
    by integrating 1 - Φ(x)ⁿ - (1 - Φ(x))ⁿ over x."""
    from scipy import integrate
    from scipy.stats import norm

    if n < 2:
        return 0.0
    return float(integrate.quad(lambda x: 1.0 - norm.cdf(x) ** n - norm.sf(x) ** n, -np.inf, np.inf)[0])


def noise_floor(covs, normals) -> float:
    """What the points' noise alone makes of a form value (mm): the expected range of as many normal
    deviations as points, of the points' RMS σ along their normals (``covs (n, 3, 3)`` mm², ``normals
    (n, 3)``). A perfect feature measures about this much form."""
    var = np.einsum("ni,nij,nj->n", normals, covs, normals)
    return float(np.sqrt(np.mean(var)) * expected_range(len(var))) if len(var) else 0.0


@dataclass
class Row:
    feature: str
    characteristic: str
    nominal: float | None  # in ``unit``
    measured: float | None
    U95: float | None  # expanded uncertainty (k = 2); None where no uncertainty is stated (form)
    note: str = ""
    tolerance: tuple | None = None  # (lower, upper) limits of the deviation, in ``unit``
    unit: str = "mm"  # of nominal, measured, U and tolerance: mm, or deg for an angle
    noise_floor: float | None = None  # a form's: what the points' noise alone measures as form (mm)
    zone: bool = False  # a geometric tolerance's zone: a value ≥ 0 that only its upper limit bounds
    by_draws: bool = False  # U by Monte Carlo draws of the points (run.drawn_u95): zones, constructed features

    @property
    def deviation(self) -> float | None:
        return None if self.nominal is None or self.measured is None else self.measured - self.nominal

    @property
    def verdict(self) -> str | None:
        """ISO 14253-1 against the tolerance: "pass" when the deviation ± U lies inside it
        (conformance proven), "fail" when it lies wholly outside (nonconformance proven),
        "inconclusive" between. A zone (a geometric tolerance's, a tolerated form's) is one-sided: "pass"
        when value + U is within its limit, "fail" when value − U is over it. A form without U (a range,
        which the points' noise can only enlarge) passes on its value and fails only when its value less
        its noise floor is over the limit. None: no tolerance, or nothing measured."""
        if self.tolerance is None or self.deviation is None:
            return None
        lo, hi = self.tolerance
        if self.noise_floor is not None and self.U95 is None:  # a form without U (yet): see the docstring
            d = self.deviation
            return "pass" if d <= hi else "fail" if d - self.noise_floor > hi else "inconclusive"
        if self.zone:  # one-sided: nothing below the zone's width can fail
            d, u = self.deviation, self.U95 or 0.0
            return "pass" if d + u <= hi else "fail" if d - u > hi else "inconclusive"
        d, u = self.deviation, self.U95 or 0.0
        if lo + u <= d <= hi - u:
            return "pass"
        if d < lo - u or d > hi + u:
            return "fail"
        return "inconclusive"

    @property
    def label(self) -> str:
        """The characteristic with its unit where that is not mm: ``half-angle (deg)``."""
        return self.characteristic if self.unit == "mm" else f"{self.characteristic} ({self.unit})"

    def as_dict(self) -> dict:
        out = dict(asdict(self), deviation=self.deviation, verdict=self.verdict)
        out["tolerance"] = None if self.tolerance is None else list(self.tolerance)
        return out
