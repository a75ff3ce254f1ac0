"""The cone: a pointed boss (or a countersink, ``inside``) given by its apex, the axis along which
it widens and its half-angle. Its characteristics follow the NIST convention of ``fit.fit_cone``:
the apex, the axis direction (its angle from the nominal), the half-angle, the form."""

from __future__ import annotations

import numpy as np

from ...fit import fit_cone
from ...fit.feature import perpendicular_frame
from ..results import K95, Row
from . import wire
from .base import Kind, coordinate_rows, coordinates_qif, side
from .round import levels_mm


class Cone(Kind):
    name = "cone"
    has_centre = True
    strategies = ("rings",)
    characteristics = ("apex x", "apex y", "apex z", "axis direction", "half-angle", "form")
    units = {"axis direction": "deg", "half-angle": "deg"}
    min_points = 6
    fitter = staticmethod(fit_cone)
    axis_seeded = True

    def nominal(self, t):
        return {"apex": t.vector("apex_mm"), "axis": t.vector("axis", unit=True),
                "half_angle": np.radians(t.number("half_angle_deg", lo=0.5, hi=89.5)),
                "inside": t.flag("inside", False)}

    def targets(self, t, how, nom):
        """A ring of ``points`` at each of ``levels_mm`` (mm from the apex along the axis), turned by half a step."""
        levels, count = levels_mm(t, 2, positive=True), t.points("points", 3)
        d, psi = nom["axis"], nom["half_angle"]
        e1, e2 = perpendicular_frame(d)
        P, N = [], []
        for k, s in enumerate(levels):
            a = np.pi / count * k + 2 * np.pi * np.arange(count) / count
            radial = np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2
            P.append(nom["apex"] + s * d + s * np.tan(psi) * radial)
            N.append(np.cos(psi) * radial - np.sin(psi) * d)
        N = np.concatenate(N)
        return np.concatenate(P), -N if nom["inside"] else N

    def _about(self, nom, P):
        """Axial positions ``t (...,)`` from the apex, radial distances ``rho (...,)`` mm, radial units ``(..., 3)``."""
        v = np.asarray(P, dtype=float) - nom["apex"]
        t = v @ nom["axis"]
        w = v - t[..., None] * nom["axis"]
        rho = np.linalg.norm(w, axis=-1)
        return t, rho, w / np.maximum(rho, 1e-300)[..., None]

    def normals(self, nom, points):
        _, _, radial = self._about(nom, points)
        n = np.cos(nom["half_angle"]) * radial - np.sin(nom["half_angle"]) * nom["axis"]
        return -n if nom["inside"] else n

    def _distance(self, nom, P):
        """Signed distance ``(...,)`` mm from the nominal cone's surface (+ outside the solid), the apex
        nearest where a point lies behind it."""
        t, rho, _ = self._about(nom, P)
        c, s = np.cos(nom["half_angle"]), np.sin(nom["half_angle"])
        e = rho * c - t * s
        behind = t * c + rho * s < 0  # the nearest point of the surface is the apex
        return np.where(behind, np.hypot(t, rho), e)

    def surface_error(self, nom, points):
        e = self._distance(nom, np.asarray(points).reshape(-1, 3))
        return -e if nom["inside"] else e

    def clearance(self, nom, P, ball_r):
        if nom["inside"]:
            return super().clearance(nom, P, ball_r)
        return self._distance(nom, P) - ball_r

    def detour(self, nom):
        return None if nom["inside"] else (nom["apex"], nom["axis"])

    def top_mm(self, nom, ball_r):
        """Above the apex of a cone that points up; one that widens upwards is bounded by its targets."""
        return float(nom["apex"][2]) + ball_r if nom["axis"][2] < 0 and not nom["inside"] else None

    def datum(self, geom):
        return "point", geom["apex"], geom.get("direction", geom.get("axis"))

    qif = "Cone"  # located at its apex: Diameter 0
    qif_characteristics = {**coordinates_qif("apex "), "axis direction": "UserDefinedAngular",
                           "half-angle": "UserDefinedAngular", "form": "Conicity"}

    def qif_definition(self, nom):
        return [("InternalExternal", side(nom)), ("Diameter", 0.0), ("HalfAngle", np.degrees(nom["half_angle"]))]

    def qif_nominal(self, nom):
        return [("Axis", [("AxisPoint", nom["apex"]), ("Direction", nom["axis"])])]

    def qif_measured(self, fit):
        p = fit.params
        return [("Axis", [("AxisPoint", p["apex"]), ("Direction", p["direction"])]), ("Diameter", 0.0),
                ("HalfAngle", np.degrees(p["half_angle"]),
                 {"combinedUncertainty": np.degrees(fit.sigma["half_angle"])}),
                ("Form", fit.form)]

    def rows(self, feature, fit):
        nom, name = feature.nominal, feature.name
        apex, C = self.centre(fit)
        d = fit.params["direction"]
        e1, e2 = fit.extra["frame"]
        g = np.array([nom["axis"] @ e1, nom["axis"] @ e2])  # the nominal axis seen from the fitted one
        angle = float(np.arctan2(np.linalg.norm(g), nom["axis"] @ d))
        u = g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([1.0, 0.0])
        tilt_var = float(u @ fit.cov[2:4, 2:4] @ u)  # along the direction it is off; rad²
        return [*coordinate_rows(name, "apex ", nom["apex"], apex, C),
                Row(name, "axis direction", 0.0, float(np.degrees(angle)), K95 * float(np.degrees(np.sqrt(tilt_var))),
                    "angle from the nominal axis"),
                Row(name, "half-angle", float(np.degrees(nom["half_angle"])),
                    float(np.degrees(fit.params["half_angle"])), K95 * float(np.degrees(fit.sigma["half_angle"]))),
                Row(name, "form", 0.0, fit.form, None, "max - min residual")]

    def centre(self, fit):
        """The apex ``(3,)`` mm and its covariance: ``apex = x0 − s / sin ψ · d`` differentiated in the
        fit's minimal parameters (shifts and tilts along e1, e2; ψ; s)."""
        psi, s, d = fit.params["half_angle"], fit.params["distance"], fit.params["direction"]
        e1, e2 = fit.extra["frame"]
        lever = s / np.sin(psi)
        J = np.column_stack((e1, e2, -lever * e1, -lever * e2, s * np.cos(psi) / np.sin(psi) ** 2 * d,
                             -d / np.sin(psi)))
        return fit.params["apex"], J @ fit.cov @ J.T

    def outline_nominal(self, feature):
        n = feature.nominal
        return wire.cone(n["apex"], n["axis"], n["half_angle"], feature.points)

    def outline_fit(self, fit, points):
        return wire.cone(fit.params["apex"], fit.params["direction"], fit.params["half_angle"], points)
