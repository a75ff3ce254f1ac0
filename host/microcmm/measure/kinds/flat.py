"""The flat kinds: a point on a face, a line on a face, a plane. None of them is a solid a
travel move must go round (their extent is what the program does not say)."""

from __future__ import annotations

import numpy as np

from ...fit import fit_line, fit_plane, fit_point
from .. import strategy
from ..results import K95, Row
from ..strategy import MAX_FEATURE_POINTS
from . import wire
from .base import Kind, coordinate_rows, coordinates_qif, unit


class _Flat(Kind):
    """A kind whose nominal surface is the plane through ``point_mm`` with ``normal``."""

    def normals(self, nom, points):
        return np.broadcast_to(unit(nom["normal"]), np.shape(points)).copy()

    def surface_error(self, nom, points):
        return (np.asarray(points).reshape(-1, 3) - nom["point"]) @ nom["normal"]


class Point(_Flat):
    name = "point"
    has_centre = True
    strategies = ("single",)
    characteristics = ("x", "y", "z", "deviation along the normal")
    fitter = staticmethod(fit_point)

    def nominal(self, t):
        return {"point": t.vector("point_mm"), "normal": t.vector("normal", unit=True)}

    def targets(self, t, how, nom):
        return nom["point"][None, :], nom["normal"][None, :]

    def datum(self, geom):
        return "point", geom["point"], None

    qif = "Point"
    qif_characteristics = {**coordinates_qif(""), "deviation along the normal": "UserDefinedLinear"}

    def qif_nominal(self, nom):
        return [("Location", nom["point"]), ("Normal", nom["normal"])]

    def qif_measured(self, fit):
        u = {f"{a}CombinedUncertainty": s for a, s in zip("xyz", np.sqrt(np.diag(fit.cov)), strict=True)}
        return [("Location", fit.params["point"], u)]

    def rows(self, feature, fit):
        nom, n = feature.nominal, feature.nominal["normal"]
        along = float((fit.params["point"] - nom["point"]) @ n)
        return [*coordinate_rows(feature.name, "", nom["point"], fit.params["point"], fit.cov),
                Row(feature.name, "deviation along the normal", 0.0, along, K95 * float(np.sqrt(n @ fit.cov @ n)))]

    def centre(self, fit):
        return fit.params["point"], fit.cov


class Line(_Flat):
    name = "line"
    strategies = ("row",)
    characteristics = ("straightness",)
    min_points = 2
    fitter = staticmethod(fit_line)

    def nominal(self, t):
        return {"point": t.vector("point_mm"), "direction": t.vector("direction", unit=True),
                "normal": t.vector("normal", unit=True)}

    def targets(self, t, how, nom):
        return strategy.line_row(nom["point"], nom["direction"], nom["normal"], t.number("length_mm", positive=True),
                                 t.points("points", 2))

    def datum(self, geom):
        return "line", geom["point"], geom["direction"]

    qif = "Line"
    qif_characteristics = {"straightness": "Straightness"}

    def qif_nominal(self, nom):
        return [("Location", nom["point"]), ("Direction", nom["direction"]), ("Normal", nom["normal"])]

    def qif_measured(self, fit):
        return [("Location", fit.params["point"]), ("Direction", fit.params["direction"]), ("Form", fit.form)]

    def rows(self, feature, fit):
        return [Row(feature.name, "straightness", 0.0, fit.form, None)]

    def outline_nominal(self, feature):
        return wire.line(feature.nominal["point"], feature.nominal["direction"], feature.points)

    def outline_fit(self, fit, points):
        return wire.line(fit.params["point"], fit.params["direction"], points)


class Plane(_Flat):
    name = "plane"
    strategies = ("grid",)
    characteristics = ("position along the normal", "flatness")
    min_points = 3
    fitter = staticmethod(fit_plane)

    def nominal(self, t):
        return {"point": t.vector("point_mm"), "normal": t.vector("normal", unit=True)}

    def targets(self, t, how, nom):
        size = t._list("size_mm", t.raw("size_mm"), 2, 1.0, False, 0, None)
        counts = t.raw("points")
        if not (isinstance(counts, list) and len(counts) == 2 and all(isinstance(c, int) and c > 0 for c in counts)):
            t.fail("points", f"must be [n1, n2], two positive integers, got {counts!r}")
        if counts[0] * counts[1] > MAX_FEATURE_POINTS:
            t.fail("points", f"a {counts[0]} × {counts[1]} grid is over the {MAX_FEATURE_POINTS} points a feature "
                             "may have")
        return strategy.plane_grid(nom["point"], nom["normal"], size, counts)

    def datum(self, geom):
        return "plane", geom["point"], geom["normal"]

    qif = "Plane"
    qif_characteristics = {"position along the normal": "UserDefinedLinear", "flatness": "Flatness"}

    def qif_nominal(self, nom):
        return [("Location", nom["point"]), ("Normal", nom["normal"])]

    def qif_measured(self, fit):
        return [("Location", fit.params["point"]), ("Normal", fit.params["normal"]), ("Form", fit.form)]

    def rows(self, feature, fit):
        nom = feature.nominal
        offset = float((fit.params["point"] - nom["point"]) @ nom["normal"])
        return [Row(feature.name, "position along the normal", 0.0, offset, K95 * fit.sigma["offset"]),
                Row(feature.name, "flatness", 0.0, fit.form, None)]

    def outline_nominal(self, feature):
        return wire.plane(feature.nominal["point"], feature.nominal["normal"], feature.points)

    def outline_fit(self, fit, points):
        return wire.plane(fit.params["point"], fit.params["normal"], points)
