"""What every feature kind answers, with the defaults of a kind that has no solid or no centre.

A kind is one object (see the registry in ``kinds/__init__.py``): how a program states its
nominal, where to probe it, its nominal surface (normals, signed error, clearance for travel),
its fit, the characteristics it reports with their U (k = 2) and the wireframes the web page
draws. Points are ``(n, 3)`` mm, normals ``(n, 3)`` unit vectors pointing out of the material.
"""

from __future__ import annotations

import numpy as np

from ..results import K95, Row


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class Kind:
    name = ""
    strategies: tuple = ()  # the first is the default
    characteristics: tuple = ()  # what ``rows`` reports, the names a program's tolerances use
    units: dict = {}  # characteristic -> unit where it is not mm (angles: deg)
    min_points = 1  # the fit's exactly determined count
    has_centre = False  # whether ``centre`` gives a location (a centre-to-centre distance needs one)

    fitter = None  # the ``microcmm.fit`` function
    axis_seeded = False  # whether the fitter starts from the nominal ``axis`` too (``axis=``)

    def fit(self, points, cov=None, nom: dict | None = None):
        """The least-squares feature (``fit.Fit``) of measured points ``(n, 3)``, covariances ``(n, 3, 3)``;
        ``nom``, the nominal: an axial fit starts from its axis too, to find the right solution."""
        if self.axis_seeded and nom is not None:
            return self.fitter(points, cov, axis=nom["axis"])
        return self.fitter(points, cov)

    def nominal(self, t) -> dict:
        """The nominal geometry from a program's entry ``t`` (``program._Entry``)."""
        raise NotImplementedError

    def targets(self, t, how: str, nom: dict):
        """``(points (n, 3), normals (n, 3))`` of the strategy ``how`` with the entry's settings."""
        raise NotImplementedError

    def normals(self, nom: dict, points) -> np.ndarray:
        """Outward unit normals ``(n, 3)`` of the nominal surface at ``points (n, 3)``."""
        raise NotImplementedError

    def surface_error(self, nom: dict, points) -> np.ndarray:
        """Signed distances ``(n,)`` mm of ``points (n, 3)`` from the nominal surface, + outside."""
        raise NotImplementedError

    def clearance(self, nom: dict, P, ball_r: float) -> np.ndarray:
        """Nominal clearance (mm) of ball centres ``P (..., 3)`` from the solid; +inf: not a solid a
        travel move must go round (planes, lines and bores are bounded by what the program does not say)."""
        return np.full(np.shape(P)[:-1], np.inf)

    def detour(self, nom: dict):
        """``(centre (3,), axis (3,) or None)`` a travel move goes round, or None."""
        return None

    def top_mm(self, nom: dict, ball_r: float) -> float | None:
        """The highest nominal ball-centre height (mm) above the solid, where it bounds the safe height."""
        return None

    def rows(self, feature, fit) -> list[Row]:
        """The characteristics (``Row``) of a fitted feature against its nominal, in ``characteristics`` order."""
        raise NotImplementedError

    def centre(self, fit):
        """``(location (3,) mm, covariance (3, 3) mm²)`` of a centre-like feature, or None."""
        return None

    def datum(self, geom: dict) -> tuple[str, np.ndarray, np.ndarray | None]:
        """What the feature gives an alignment, from its nominal or its fit's ``params``: its locus
        (``"plane"``, ``"line"`` or ``"point"``), a point of it (3,) mm and its direction (3,) or None."""
        raise NotImplementedError

    # QIF 3.0 (``measure.qif``): the feature's element name (``<qif>FeatureNominal`` ...), and what its
    # characteristics are there; a form's needs a tolerance zone, the rest are user-defined
    qif = ""
    qif_characteristics: dict = {}

    def qif_definition(self, nom: dict) -> list:
        """The ``FeatureDefinition``'s children: ``[(tag, value[, attributes])]``, a value a number, a
        vector (3,), a string or a list of children."""
        return []

    def qif_nominal(self, nom: dict) -> list:
        """The ``FeatureNominal``'s geometry children (as :meth:`qif_definition`)."""
        raise NotImplementedError

    def qif_measured(self, fit) -> list:
        """The ``FeatureMeasurement``'s geometry children of a fit, with combined standard uncertainties."""
        raise NotImplementedError

    def outline_nominal(self, feature) -> list[np.ndarray]:
        """Polylines ``[(m, 3)]`` mm of the nominal feature over its targets, for the web page."""
        return []

    def outline_fit(self, fit, points) -> list[np.ndarray]:
        """Polylines ``[(m, 3)]`` mm of the fitted feature over the points it was fitted to."""
        return []


POINT_KEYS = ("point", "centre", "apex")  # a nominal's locations (mm) ...
DIRECTION_KEYS = ("normal", "direction", "axis")  # ... and its unit directions


def moved(nom: dict, R, t) -> dict:
    """A nominal in part coordinates placed on the machine by the frame ``(R (3, 3), t (3,))``."""
    out = dict(nom)
    for k in POINT_KEYS:
        if k in nom:
            out[k] = R @ nom[k] + t
    for k in DIRECTION_KEYS:
        if k in nom:
            out[k] = R @ nom[k]
    return out


def side(nom: dict) -> str:
    """QIF's InternalExternal of a round feature: a bore or a countersink is internal."""
    return "INTERNAL" if nom.get("inside") else "EXTERNAL"


def coordinates_qif(label: str) -> dict:
    """QIF's LinearCoordinate for each of ``label x``, ``label y``, ``label z``."""
    return {f"{label}{a}": "LinearCoordinate" for a in "xyz"}


def coordinate_rows(name: str, label: str, nominal, location, cov) -> list[Row]:
    """Three rows ``label x/y/z`` of a location ``(3,)`` mm with its covariance ``(3, 3)``."""
    return [Row(name, f"{label}{'xyz'[k]}", float(nominal[k]), float(location[k]), K95 * float(np.sqrt(cov[k, k])))
            for k in range(3)]
