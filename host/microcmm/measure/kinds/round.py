"""The round kinds: a sphere, a circle (a boss or a bore cut by a plane), a cylinder (a boss or
a bore). A sphere and a boss are solids a travel move goes round; a bore is not."""

from __future__ import annotations

import numpy as np

from ...fit import fit_circle, fit_cylinder, fit_sphere
from .. import strategy
from ..results import K95, Row
from . import wire
from .base import Kind, coordinate_rows, coordinates_qif, side, unit


class Sphere(Kind):
    name = "sphere"
    has_centre = True
    strategies = ("iso10360-5", "hemisphere")
    characteristics = ("diameter", "centre x", "centre y", "centre z", "form")
    min_points = 4
    fitter = staticmethod(fit_sphere)

    def nominal(self, t):
        """Centre and diameter; a calibrated artefact also its certificate: ``certified_diameter_mm`` and
        its expanded uncertainty ``certified_u_mm`` (k = 2), what a probe qualification measures against."""
        nom = {"centre": t.vector("centre_mm"), "diameter": t.number("diameter_mm", positive=True)}
        if "certified_diameter_mm" in t.data:
            nom["certified"] = (t.number("certified_diameter_mm", positive=True),
                                t.number("certified_u_mm", lo=0.0) if "certified_u_mm" in t.data else 0.0)
        return nom

    def targets(self, t, how, nom):
        if how == "iso10360-5":
            return strategy.sphere_iso10360_5(nom["centre"], nom["diameter"] / 2)
        elev = t.number("min_elevation_deg", lo=-90, hi=90) if "min_elevation_deg" in t.data else 0.0
        return strategy.sphere_hemisphere(nom["centre"], nom["diameter"] / 2, t.points("points", 5), elev)

    def normals(self, nom, points):
        return unit(np.asarray(points, dtype=float) - nom["centre"])

    def surface_error(self, nom, points):
        return np.linalg.norm(np.asarray(points).reshape(-1, 3) - nom["centre"], axis=1) - nom["diameter"] / 2

    def clearance(self, nom, P, ball_r):
        return np.linalg.norm(P - nom["centre"], axis=-1) - nom["diameter"] / 2 - ball_r

    def detour(self, nom):
        return nom["centre"], None

    def top_mm(self, nom, ball_r):
        return float(nom["centre"][2]) + nom["diameter"] / 2 + ball_r

    def datum(self, geom):
        return "point", geom["centre"], None

    qif = "Sphere"
    qif_characteristics = {"diameter": "SphericalDiameter", **coordinates_qif("centre "), "form": "Sphericity"}

    def qif_definition(self, nom):
        return [("InternalExternal", "EXTERNAL"), ("Diameter", nom["diameter"])]

    def qif_nominal(self, nom):
        return [("Location", nom["centre"])]

    def qif_measured(self, fit):
        return [("Location", fit.params["centre"]),
                qif_diameter(fit),
                ("Form", fit.form)]

    def rows(self, feature, fit):
        nom, name = feature.nominal, feature.name
        return [diameter_row(name, nom, fit),
                *coordinate_rows(name, "centre ", nom["centre"], *self.centre(fit)),
                Row(name, "form", 0.0, fit.form, None, "max - min residual")]

    def centre(self, fit):
        return fit.params["centre"], fit.cov[:3, :3]

    def outline_nominal(self, feature):
        return wire.sphere(feature.nominal["centre"], feature.nominal["diameter"] / 2)

    def outline_fit(self, fit, points):
        return wire.sphere(fit.params["centre"], fit.params["radius"])


class _Axial(Kind):
    """A circle or a cylinder: ``centre_mm``, ``axis``, ``diameter_mm``, ``inside`` (a bore)."""

    def nominal(self, t):
        return {"centre": t.vector("centre_mm"), "axis": t.vector("axis", unit=True),
                "diameter": t.number("diameter_mm", positive=True), "inside": t.flag("inside", False)}

    def _radial(self, nom, P):
        """Signed radial distances ``(...,)`` mm from the nominal axis and their unit directions ``(..., 3)``."""
        v = np.asarray(P, dtype=float) - nom["centre"]
        w = v - (v @ nom["axis"])[..., None] * nom["axis"]
        rho = np.linalg.norm(w, axis=-1)
        return rho, w / rho[..., None]

    def normals(self, nom, points):
        radial = self._radial(nom, points)[1]
        return -radial if nom["inside"] else radial

    def surface_error(self, nom, points):
        rho = self._radial(nom, np.asarray(points).reshape(-1, 3))[0] - nom["diameter"] / 2
        return -rho if nom["inside"] else rho

    def clearance(self, nom, P, ball_r):
        if nom["inside"]:
            return super().clearance(nom, P, ball_r)
        return self._radial(nom, P)[0] - nom["diameter"] / 2 - ball_r  # a boss: keep off its axis

    def detour(self, nom):
        return None if nom["inside"] else (nom["centre"], nom["axis"])

    def qif_definition(self, nom):
        return [("InternalExternal", side(nom)), ("Diameter", nom["diameter"])]


class Circle(_Axial):
    name = "circle"
    has_centre = True
    strategies = ("ring",)
    characteristics = ("diameter", "centre x", "centre y", "centre z", "roundness")
    min_points = 3
    fitter = staticmethod(fit_circle)

    def targets(self, t, how, nom):
        return strategy.circle_ring(nom["centre"], nom["axis"], nom["diameter"] / 2, t.points("points", 3),
                                    nom["inside"])

    def datum(self, geom):
        return "point", geom["centre"], geom.get("normal", geom.get("axis"))

    qif = "Circle"
    qif_characteristics = {"diameter": "Diameter", **coordinates_qif("centre "), "roundness": "Circularity"}

    def qif_nominal(self, nom):
        return [("Location", nom["centre"]), ("Normal", nom["axis"])]

    def qif_measured(self, fit):
        return [("Location", fit.params["centre"]), ("Normal", fit.params["normal"]),
                qif_diameter(fit),
                ("Form", fit.form)]

    def rows(self, feature, fit):
        nom, name = feature.nominal, feature.name
        return [diameter_row(name, nom, fit),
                *coordinate_rows(name, "centre ", nom["centre"], *self.centre(fit)),
                Row(name, "roundness", 0.0, fit.form, None)]

    def centre(self, fit):
        e1, e2 = fit.extra["frame"]  # cov over (offset along the normal, centre e1, centre e2) in the plane's frame
        T = np.column_stack((fit.params["normal"], e1, e2))
        return fit.params["centre"], T @ fit.cov[2:5, 2:5] @ T.T

    def outline_nominal(self, feature):
        return [wire.circle(feature.nominal["centre"], feature.nominal["axis"], feature.nominal["diameter"] / 2)]

    def outline_fit(self, fit, points):
        return [wire.circle(fit.params["centre"], fit.params["normal"], fit.params["radius"])]


class Cylinder(_Axial):
    name = "cylinder"
    strategies = ("rings",)
    characteristics = ("diameter", "cylindricity")
    min_points = 5
    fitter = staticmethod(fit_cylinder)
    axis_seeded = True

    def targets(self, t, how, nom):
        levels = levels_mm(t, 2)
        return strategy.cylinder_rings(nom["centre"], nom["axis"], nom["diameter"] / 2, t.points("points", 3),
                                       levels, nom["inside"])

    def datum(self, geom):
        return "line", geom.get("point", geom.get("centre")), geom.get("direction", geom.get("axis"))

    qif = "Cylinder"
    qif_characteristics = {"diameter": "Diameter", "cylindricity": "Cylindricity"}

    def qif_nominal(self, nom):
        return [("Axis", [("AxisPoint", nom["centre"]), ("Direction", nom["axis"])])]

    def qif_measured(self, fit):
        return [("Axis", [("AxisPoint", fit.params["point"]), ("Direction", fit.params["direction"])]),
                qif_diameter(fit),
                ("Form", fit.form)]

    def rows(self, feature, fit):
        nom, name = feature.nominal, feature.name
        return [diameter_row(name, nom, fit),
                Row(name, "cylindricity", 0.0, fit.form, None)]

    def outline_nominal(self, feature):
        n = feature.nominal
        return wire.cylinder(n["centre"], n["axis"], n["diameter"] / 2, feature.points)

    def outline_fit(self, fit, points):
        return wire.cylinder(fit.params["point"], fit.params["direction"], fit.params["radius"], points)


def diameter_row(name: str, nom: dict, fit) -> Row:
    """The diameter (mm) of a fitted round feature against its nominal, U from the radius's σ."""
    return Row(name, "diameter", nom["diameter"], fit.params["diameter"], K95 * 2 * fit.sigma["radius"])


def qif_diameter(fit) -> tuple:
    """QIF's measured ``Diameter`` with its combined standard uncertainty (mm)."""
    return "Diameter", fit.params["diameter"], {"combinedUncertainty": 2 * fit.sigma["radius"]}


def levels_mm(t, count: int, positive: bool = False) -> list[float]:
    """An entry's ``levels_mm``: at least ``count`` positions along the axis (mm)."""
    levels = t.raw("levels_mm")
    if not isinstance(levels, list) or len(levels) < count:
        t.fail("levels_mm", f"must list at least {count} levels along the axis (mm)")
    return [t.check_number(f"levels_mm[{i}]", v, positive=positive) for i, v in enumerate(levels)]
