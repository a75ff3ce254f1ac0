"""Characteristics of two features: the distance between two planes (a gauge block's length)
or between two centres (spheres, circles, points, a cone's apex), with its U (k = 2)."""

from __future__ import annotations

import numpy as np

from .kinds import KINDS
from .results import K95, Row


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
        (pa, ca), (pb, cb) = (KINDS[f.kind].centre(f) for f in (fit_a, fit_b))
        v = pb - pa
        d = float(np.linalg.norm(v))
        u = v / d
        var = u @ (ca + cb) @ u
    return Row(derived.name, "distance", derived.nominal, d, K95 * float(np.sqrt(var)),
               f"{derived.features[0]} to {derived.features[1]}")


DERIVED = {"distance": distance}


def measurable(kind_a: str, kind_b: str) -> bool:
    """Whether ``distance`` is defined between features of these kinds: two planes, or two with a centre."""
    return kind_a == kind_b == "plane" or (KINDS[kind_a].has_centre and KINDS[kind_b].has_centre)
