"""From fitted features to the characteristics a metrologist reads: nominal, measured, deviation
and the expanded uncertainty U (k = 2, about 95 %) propagated from the points' covariances."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

K95 = 2.0  # coverage factor

# the characteristics each kind reports (``feature_rows``), the names a program's tolerances use
CHARACTERISTICS = {
    "sphere": ("diameter", "centre x", "centre y", "centre z", "form"),
    "circle": ("diameter", "centre x", "centre y", "centre z", "roundness"),
    "cylinder": ("diameter", "cylindricity"),
    "plane": ("position along the normal", "flatness"),
    "line": ("straightness",),
    "point": ("x", "y", "z", "deviation along the normal"),
}


@dataclass
class Row:
    feature: str
    characteristic: str
    nominal: float | None  # mm
    measured: float | None  # mm
    U95: float | None  # mm, expanded uncertainty (k = 2); None where no uncertainty is stated (form)
    note: str = ""
    tolerance: tuple | None = None  # (lower, upper) limits of the deviation, mm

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

    def as_dict(self) -> dict:
        out = dict(asdict(self), deviation=self.deviation, verdict=self.verdict)
        out["tolerance"] = None if self.tolerance is None else list(self.tolerance)
        return out


def toleranced(rows: list[Row], tolerances: dict) -> list[Row]:
    """``rows`` with the program's tolerances (characteristic -> (lower, upper) mm) attached."""
    for r in rows:
        r.tolerance = tolerances.get(r.characteristic)
    return rows


def centre_cov(fit) -> np.ndarray:
    """Covariance ``(3, 3)`` (mm²) of a centre-like feature's location (sphere, circle, point)."""
    if fit.kind == "sphere":
        return fit.cov[:3, :3]
    if fit.kind == "point":
        return fit.cov
    if fit.kind == "circle":  # (offset along the normal, centre_e1, centre_e2) in the plane's frame
        e1, e2 = fit.extra["frame"]
        T = np.column_stack((fit.params["normal"], e1, e2))
        return T @ fit.cov[2:5, 2:5] @ T.T
    raise ValueError(f"a {fit.kind} has no centre")


def location(fit) -> np.ndarray:
    return fit.params["centre"] if fit.kind in ("sphere", "circle") else fit.params["point"]


def _coords(name, nominal, fit):
    C = centre_cov(fit)
    P = location(fit)
    return [Row(name, f"centre {'xyz'[k]}" if fit.kind != "point" else "xyz"[k], float(nominal[k]), float(P[k]),
                K95 * float(np.sqrt(C[k, k]))) for k in range(3)]


def feature_rows(feature, fit) -> list[Row]:
    """The characteristics of one fitted feature against its nominal."""
    nom, name = feature.nominal, feature.name
    if fit.kind == "sphere":
        return [Row(name, "diameter", nom["diameter"], fit.params["diameter"], K95 * 2 * fit.sigma["radius"]),
                *_coords(name, nom["centre"], fit), Row(name, "form", 0.0, fit.form, None, "max - min residual")]
    if fit.kind == "circle":
        return [Row(name, "diameter", nom["diameter"], fit.params["diameter"], K95 * 2 * fit.sigma["radius"]),
                *_coords(name, nom["centre"], fit), Row(name, "roundness", 0.0, fit.form, None)]
    if fit.kind == "cylinder":
        return [Row(name, "diameter", nom["diameter"], fit.params["diameter"], K95 * 2 * fit.sigma["radius"]),
                Row(name, "cylindricity", 0.0, fit.form, None)]
    if fit.kind == "plane":
        n = nom["normal"]
        offset = float((fit.params["point"] - nom["point"]) @ n)
        return [Row(name, "position along the normal", 0.0, offset, K95 * fit.sigma["offset"]),
                Row(name, "flatness", 0.0, fit.form, None)]
    if fit.kind == "line":
        return [Row(name, "straightness", 0.0, fit.form, None)]
    n = nom["normal"]
    along = float((fit.params["point"] - nom["point"]) @ n)
    return [*_coords(name, nom["point"], fit),
            Row(name, "deviation along the normal", 0.0, along, K95 * float(np.sqrt(n @ fit.cov @ n)))]


def distance(derived, fit_a, fit_b) -> Row:
    """Plane to plane along the first plane's normal, otherwise centre to centre (mm)."""
    if fit_a.kind == "plane" and fit_b.kind == "plane":
        n = fit_a.params["normal"]
        e1, e2 = fit_a.extra["frame"]
        v = fit_b.params["point"] - fit_a.params["point"]
        d = abs(float(v @ n))
        lever = np.array([1.0, v @ e1, v @ e2])  # the offset and both tilts of the first plane move it
        var = lever @ fit_a.cov @ lever + fit_b.sigma["offset"] ** 2
    else:
        v = location(fit_b) - location(fit_a)
        d = float(np.linalg.norm(v))
        u = v / d
        var = u @ (centre_cov(fit_a) + centre_cov(fit_b)) @ u
    return Row(derived.name, "distance", derived.nominal, d, K95 * float(np.sqrt(var)),
               f"{derived.features[0]} to {derived.features[1]}")
