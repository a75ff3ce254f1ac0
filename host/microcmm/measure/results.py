"""A characteristic as a metrologist reads it: nominal, measured, deviation, the expanded
uncertainty U (k = 2, about 95 %), the tolerance and the verdict. Each feature kind makes its
rows (``kinds``), the derived characteristics theirs (``derived``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

K95 = 2.0  # coverage factor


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

    @property
    def deviation(self) -> float | None:
        return None if self.nominal is None or self.measured is None else self.measured - self.nominal

    @property
    def verdict(self) -> str | None:
        """ISO 14253-1 against the tolerance: "pass" when the deviation ± U lies inside it
        (conformance proven), "fail" when it lies wholly outside (nonconformance proven),
        "inconclusive" between; a form with no stated U is judged on its value. None: no
        tolerance, or nothing measured."""
        if self.tolerance is None or self.deviation is None:
            return None
        lo, hi = self.tolerance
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
