"""Kinematic calibration from artefacts on the table, without a reference instrument.

Two kinds of information identify the parameters θ:

- the machine's own redundancy: six readings (three motors, three lasers) for the three
  coordinates of the tip at every touch, so every touch gives three equations on θ whatever the
  tip is (the legs' lengths, the pivots' heights and the tetrahedron's angles must agree);
- the artefacts: a touch of a sphere puts the ball's centre at ``R + r`` from the sphere's
  centre (outer spheres); a certified diameter fixes ``R``, a certified length between two
  sphere centres (a ball bar, two spheres of a plate) fixes the scale, and with both the
  effective ball radius ``r`` (the probe qualification) comes out of the same fit.

The unknowns are θ, every touch's tip ``(N, 3)``, every sphere's centre ``(M, 3)`` and radius
``(M,)`` and the ball's radius, fitted at once (Levenberg–Marquardt, whitened by the stated
noise). What no artefact can fix is found by the rank test of :func:`kinematic.identifiable`
with the nuisance unknowns taken first, and held at the machine file's values: where the
machine's frame lies (three translations and three rotations: a CMM calibrated without a master
instrument defines its own frame, and every part is aligned in it), the lasers' offsets against
the dead distances, and the scale when no length is certified. Derivatives are exact: complex
step through the calibration model for the readings, closed forms for the artefacts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..errors import ProgramError
from ..fit import fit_sphere
from . import kinematic
from .model import estimate_tips, predict_readings
from .parameters import MAPS, NAMES, SCALES, SIZE, moved, vector

STEP = kinematic.STEP
MIN_TOUCHES = 6  # per sphere: 4 fix its centre and radius, two more check them (a miss leaves a check)
PLACE_MM = 1.0  # two placements whose centres are closer than this are one placement measured twice
# a map term's prior σ as a share of its device's datasheet error: a stage's accuracy (the T-LSR300A's 90 µm:
# 10 µm), a laser's linearity (the ILD 1302's 200 µm: 22 µm; the lasers' share tried at 1/9, 1/36 and held,
# on 4 twins with every fault, the shipped program and one with twice its touches at two heights: tip error
# RMS 11.5 / 11.6 / 11.7 µm and 4.6 / 4.9 / 5.2 µm),
# chosen on twins (tools/bench_maps.py, 10 machines, tip error RMS unmapped → mapped: stages' errors alone
# 8.5 → 5.1 µm, every device fault 12.4 → 10.1 µm, none 1.5 → 1.8 µm); twice as wide, the maps trade with
# the geometry and a machine with every fault gets worse
MAP_PRIOR = 1 / 9
# what ``maps="auto"`` chooses from, each device's terms as one: every subset of them is a model
DEVICE_TERMS = {"stages": ("motor_map2", "motor_map3"), "lasers": ("laser_map2", "laser_map3"),
                "backlash": ("motor_backlash",)}
MODELS = [c for k in range(len(DEVICE_TERMS) + 1) for c in itertools.combinations(DEVICE_TERMS, k)]
# the nuisance unknowns' scales (mm) for the rank test and the optimiser, like SCALES for θ
TIP_SCALE, CENTRE_SCALE, RADIUS_SCALE = 0.01, 0.01, 1e-3


@dataclass
class Touches:
    """What the artefact program measured, and what the artefacts' certificates say.

    ``z_read``, ``r_read`` ``(N, 3)`` mm: motor and laser readings at each trigger; ``sphere`` ``(N,)``:
    the index into ``names`` of the sphere each touch was on; ``diameters``: per sphere
    ``(D mm, U mm k=2)`` or None where not certified; ``lengths``: ``(i, j, L mm, U mm k=2)`` between
    sphere centres; ``ball_radius_mm``: the stated ball's radius, the start; σ in mm; ``directions``
    ``(N, 3)``: each motor's direction of approach to its reading (±1; 0 where not known: a backlash
    cannot then be told).
    """

    z_read: np.ndarray
    r_read: np.ndarray
    sphere: np.ndarray
    names: list
    diameters: list
    lengths: list
    ball_radius_mm: float
    sigma_motor: float
    sigma_laser: float
    sigma_probe: float
    directions: np.ndarray | None = None

    def __post_init__(self):
        self.z_read, self.r_read = (np.asarray(a, dtype=float) for a in (self.z_read, self.r_read))
        self.sphere = np.asarray(self.sphere, dtype=int)
        n = len(self.sphere)
        self.directions = np.zeros((n, 3)) if self.directions is None else np.asarray(self.directions, dtype=float)
        for name in ("z_read", "r_read", "directions"):
            a = getattr(self, name)
            if a.shape != (n, 3) or not np.isfinite(a).all():
                raise ValueError(f"touches: {name} must be finite, shape ({n}, 3), got {a.shape}")
        for name in ("sigma_motor", "sigma_laser", "sigma_probe"):
            if not getattr(self, name) > 0:
                raise ValueError(f"touches: {name} must be > 0")
        for k, name in enumerate(self.names):
            if np.sum(self.sphere == k) < MIN_TOUCHES:
                raise ValueError(f"sphere '{name}': {int(np.sum(self.sphere == k))} touches, a calibration needs "
                                 f"≥ {MIN_TOUCHES} on every sphere")
        for k, d in enumerate(self.diameters):
            if d is not None and not d[1] > 0:
                raise ValueError(f"sphere '{self.names[k]}': certified_u_mm must be > 0 (its certificate states "
                                 f"the diameter's expanded uncertainty)")
        for i, j, _, u in self.lengths:
            if not u > 0:
                raise ValueError(f"length '{self.names[i]}' to '{self.names[j]}': certified_u_mm must be > 0")
        if not self.lengths:
            raise ValueError("no certified length: a calibration from artefacts needs one (a ball bar's or a "
                             "sphere plate's centre distance, certified_mm on a distance between two spheres); "
                             "without it the machine's scale is unknown")
        if all(d is None for d in self.diameters):
            raise ValueError("no certified sphere diameter (certified_diameter_mm): without one the ball's "
                             "effective radius cannot be told from the spheres' sizes")

    @property
    def n(self) -> int:
        return len(self.sphere)

    @property
    def m(self) -> int:
        return len(self.names)


def map_groups(maps) -> tuple:
    """The parameter groups a calibration's ``maps`` argument (False, True, or groups) carries."""
    return MAPS if maps is True else tuple(maps or ())


def _prior(machine, name: str) -> float:
    """σ (mm) of a map term's or a backlash's prior: MAP_PRIOR of its device's datasheet error for a map; a
    stage's datasheet backlash itself for its backlash (told well wherever its touches came both ways)."""
    if name.startswith("motor_backlash"):
        return machine.motor.backlash
    return MAP_PRIOR * (machine.motor.accuracy if name.startswith("motor") else machine.laser.linearity)


class Problem:
    """The whitened residuals and their exact Jacobian over ``x = (θ, tips, centres, radii, ball)``."""

    def __init__(self, machine, t: Touches, maps=False):
        self.t, self.home = t, machine.motor.home
        # the devices' maps, where asked for, with a prior (each term N(0, σ²), σ = MAP_PRIOR of its device's
        # datasheet error): the artefacts tell a map term from the geometry only weakly, and unheld it
        # trades with the pivot paths and extrapolates wildly beyond the artefacts' poses
        groups = map_groups(maps)
        self.maps = np.array([NAMES.index(n) for n in NAMES if n.startswith(groups)] if groups else [], dtype=int)
        self.map_sigma = np.array([_prior(machine, NAMES[k]) for k in self.maps])
        self.measured = np.concatenate((t.z_read, t.r_read), axis=-1)  # (N, 6)
        self.w_read = 1 / np.array([t.sigma_motor] * 3 + [t.sigma_laser] * 3)
        self.cert = [(k, d[0] / 2, d[1] / 4) for k, d in enumerate(t.diameters) if d is not None]  # (k, R, σ_R)
        n, m = t.n, t.m
        self.size = SIZE + 3 * n + 4 * m + 1
        self.tips = slice(SIZE, SIZE + 3 * n)
        self.centres = slice(self.tips.stop, self.tips.stop + 3 * m)
        self.radii = slice(self.centres.stop, self.centres.stop + m)
        self.ball = self.size - 1
        self.scales = np.concatenate((SCALES, np.full(3 * n, TIP_SCALE), np.full(3 * m, CENTRE_SCALE),
                                      np.full(m + 1, RADIUS_SCALE)))

    def start(self, theta0) -> np.ndarray:
        """``x`` from the machine file's θ: tips as it reports them, spheres fitted to them (each radius the
        mean distance of its tips less the stated ball's)."""
        t = self.t
        P = estimate_tips(theta0, self.home, t.z_read, t.r_read, t.directions)
        centres = np.array([fit_sphere(P[t.sphere == k]).params["centre"] for k in range(t.m)])
        radii = [np.mean(np.linalg.norm(P[t.sphere == k] - centres[k], axis=-1)) - t.ball_radius_mm
                 for k in range(t.m)]
        return np.concatenate((theta0, P.ravel(), centres.ravel(), radii, [t.ball_radius_mm]))

    def unpack(self, x):
        n, m = self.t.n, self.t.m
        return (x[:SIZE], x[self.tips].reshape(n, 3), x[self.centres].reshape(m, 3), x[self.radii], x[self.ball])

    def residuals(self, x) -> np.ndarray:
        """Readings ``(6N)``, touches ``(N)``, certified diameters and lengths, each over its σ."""
        t = self.t
        theta, P, c, R, r = self.unpack(x)
        z, lr = predict_readings(theta, self.home, P, t.z_read, t.directions)
        read = (self.measured - np.concatenate((z, lr), axis=-1)) * self.w_read
        touch = (np.linalg.norm(P - c[t.sphere], axis=-1) - R[t.sphere] - r) / t.sigma_probe
        cert = [(R[k] - radius) / s for k, radius, s in self.cert]
        length = [(np.linalg.norm(c[i] - c[j]) - L) / (u / 2) for i, j, L, u in t.lengths]
        return np.concatenate((read.ravel(), touch, cert, length, theta[self.maps] / self.map_sigma))

    def jacobian(self, x) -> np.ndarray:
        """``∂residuals/∂(x/scales)`` ``(rows, size)``: complex step for the readings, closed forms else."""
        t = self.t
        theta, P, c, R, r = self.unpack(x)
        n = t.n
        J = np.zeros((7 * n + len(self.cert) + len(t.lengths) + len(self.maps), self.size))
        for k in range(SIZE):  # readings by the parameters
            tc = theta.astype(complex)
            tc[k] += 1j * STEP
            z, lr = predict_readings(tc, self.home, P, t.z_read, t.directions)
            J[:6 * n, k] = -(np.concatenate((z, lr), axis=-1).imag / STEP * self.w_read).ravel()
        rows6 = np.arange(6 * n).reshape(n, 6)
        for a in range(3):  # readings by their own tip: a 6×3 block per touch
            Pc = P.astype(complex)
            Pc[:, a] += 1j * STEP
            z, lr = predict_readings(theta.astype(complex), self.home, Pc, t.z_read, t.directions)
            d = -np.concatenate((z, lr), axis=-1).imag / STEP * self.w_read  # (n, 6)
            J[rows6, (self.tips.start + 3 * np.arange(n) + a)[:, None]] = d
        row = 6 * n + np.arange(n)
        u = (P - c[t.sphere]) / np.linalg.norm(P - c[t.sphere], axis=-1)[:, None] / t.sigma_probe
        for a in range(3):
            J[row, self.tips.start + 3 * np.arange(n) + a] = u[:, a]
            J[row, self.centres.start + 3 * t.sphere + a] = -u[:, a]
        J[row, self.radii.start + t.sphere] = -1 / t.sigma_probe
        J[row, self.ball] = -1 / t.sigma_probe
        base = 7 * n
        for q, (k, _, s) in enumerate(self.cert):
            J[base + q, self.radii.start + k] = 1 / s
        base += len(self.cert)
        for q, (i, j, _, uL) in enumerate(t.lengths):
            v = (c[i] - c[j]) / np.linalg.norm(c[i] - c[j]) / (uL / 2)
            J[base + q, self.centres.start + 3 * i:self.centres.start + 3 * i + 3] = v
            J[base + q, self.centres.start + 3 * j:self.centres.start + 3 * j + 3] = -v
        J[base + len(t.lengths) + np.arange(len(self.maps)), self.maps] = 1 / self.map_sigma
        return J * self.scales


@dataclass
class ArtefactCalibration:
    """The outcome: θ̂ with its covariance over the identified parameters (like
    :class:`kinematic.Calibration`), the spheres and the ball as the fit found them."""

    calibration: kinematic.Calibration
    centres: np.ndarray  # (M, 3) mm, in the calibrated machine's frame
    radii: np.ndarray  # (M,) mm
    radii_sigma: np.ndarray  # (M,) mm
    ball_radius: float  # mm, the effective radius (pre-travel included)
    ball_sigma: float  # mm
    touch_rms_um: float  # |P − c| − R − r after the fit
    form_mm: np.ndarray  # (M,) mm: each sphere's range of those residuals (its probing form, calibrated)
    reading_rms_um: dict  # motor, laser
    dof: int
    maps: dict | None = None  # where chosen (maps="auto"): the groups carried, and each model's AIC


def _places(t: Touches, centres) -> None:
    """Refuse two placements of the artefacts at one place (they add no geometry), naming them."""
    for i in range(t.m):
        for j in range(i + 1, t.m):
            if np.linalg.norm(centres[i] - centres[j]) < PLACE_MM:
                raise ValueError(f"spheres '{t.names[i]}' and '{t.names[j]}' were measured at one place "
                                 f"({np.linalg.norm(centres[i] - centres[j]):.3g} mm apart): a placement seen "
                                 f"again adds noise, not geometry")


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def frame_directions(prob: Problem, x) -> np.ndarray:
    """The six rigid motions of everything at once (the machine, the tips, the spheres) as unit
    columns ``(size, 6)`` in scaled unknowns: the directions no measurement sees (exact, complex step)."""
    theta, P, c, R, r = prob.unpack(x)
    cols = []
    for k in range(6):
        w, tr = np.zeros(3, dtype=complex), np.zeros(3, dtype=complex)
        (w if k < 3 else tr)[k % 3] = 1j * STEP
        rot = np.eye(3) + _skew(w)  # first order is exact for the derivative at zero
        th = moved(theta, prob.home, rot, tr)
        y = np.concatenate((th, (P @ rot.T + tr).ravel(), (c @ rot.T + tr).ravel(), R, [r]))
        cols.append(y.imag / STEP / prob.scales)
    q, _ = np.linalg.qr(np.array(cols).T)
    return q


def choose(machine, t: Touches, max_nfev: int = 100) -> ArtefactCalibration:
    """The calibration of :data:`MODELS` (the devices' terms carried: none, the stages' maps, the
    lasers', the stages' backlash, and every combination) whose Akaike information criterion (χ² + 2 ×
    the parameters identified) is least: the data decide which terms they carry (a fixed choice is
    up to twice as bad one way or the other: README, tools/bench_maps.py). It needs the noise stated
    as it is: a σ stated too small makes every model's χ² large, and the largest model wins."""
    fits = [calibrate(machine, t, max_nfev, tuple(g for d in model for g in DEVICE_TERMS[d])) for model in MODELS]
    aic = [f.calibration.chi2_dof * f.dof + 2 * len(f.calibration.keep) for f in fits]
    k = int(np.argmin(aic))
    fits[k].maps = {"chosen": list(MODELS[k]), "terms": [g for d in MODELS[k] for g in DEVICE_TERMS[d]],
                    "models": [{"devices": list(m), "aic": a, "chi2_per_dof": f.calibration.chi2_dof}
                               for m, a, f in zip(MODELS, aic, fits, strict=True)]}
    return fits[k]


def calibrate(machine, t: Touches, max_nfev: int = 100, maps=False) -> ArtefactCalibration:
    """Identify θ (and the artefacts, and the ball) from the touches; start from the machine file.
    ``maps``: the devices' error maps too (each motor's and each laser's u² and u³ terms,
    :mod:`kinematics.readings`; True: all, or the groups named, e.g. ``("motor_map2", "motor_map3")``: the
    stages' alone; "auto": the data choose, :func:`choose`), as far as the touches tell them from the
    geometry (the rank test says which they could not).

    The frame is fixed by inner constraints: the solution has no part of a rigid motion against
    the start (in scaled unknowns), so the calibrated machine keeps the machine file's frame as
    closely as a rigid motion can, and no parameter has to be held for it.
    """
    if maps == "auto":
        return choose(machine, t, max_nfev)
    prob = Problem(machine, t, maps)
    theta0 = vector(machine)
    x0 = prob.start(theta0)
    _places(t, x0[prob.centres].reshape(t.m, 3))
    P0 = x0[prob.tips].reshape(t.n, 3)
    J0 = prob.jacobian(x0)
    G = frame_directions(prob, x0) * np.median(np.linalg.norm(J0, axis=0))  # rows as strong as the data's
    nuisance = list(range(SIZE, prob.size))
    keep, dropped = kinematic.identifiable(np.vstack((J0, G.T)),
                                           nuisance + kinematic.PRIORITY + prob.maps.tolist())
    keep = np.sort(keep)
    held_nuisance = [k for k in dropped if k >= SIZE]
    if held_nuisance:
        raise ValueError(f"the artefacts leave {len(held_nuisance)} of their own unknowns undetermined (a sphere "
                         f"touched in one plane, a length with nothing to pin it): probe every sphere over its "
                         f"upper half")
    dropped = {k: {j: c for j, c in combo.items() if j < SIZE} for k, combo in dropped.items()}
    scale = prob.scales[keep]
    Gk = np.linalg.qr(G[keep])[0] * np.linalg.norm(G[:, 0])

    def at(y):
        x = x0.copy()
        x[keep] = x0[keep] + y * scale
        return x

    sol = least_squares(lambda y: np.concatenate((prob.residuals(at(y)), Gk.T @ y)), np.zeros(len(keep)),
                        jac=lambda y: np.vstack((prob.jacobian(at(y))[:, keep], Gk.T)), method="lm", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    x = at(sol.x)
    data = len(sol.fun) - Gk.shape[1]  # the last rows are the frame's constraints
    J = sol.jac[:data]  # the Jacobian at the solution, as the optimiser last evaluated it
    sv = np.linalg.svd(np.vstack((J, Gk.T)), compute_uv=False)
    # the inner-constraint covariance: the pseudo-inverse of JᵀJ, whose null space is the frame
    gg = Gk @ Gk.T
    cov = (np.linalg.inv(J.T @ J + gg) - gg / np.linalg.norm(G[:, 0]) ** 4) * np.outer(scale, scale)
    dof = J.shape[0] - (J.shape[1] - G.shape[1])
    chi2 = float(sol.fun[:data] @ sol.fun[:data]) / dof
    is_theta = keep < SIZE
    theta = x[:SIZE]
    before, after = (prob.measured - np.concatenate(predict_readings(th, prob.home, P, t.z_read, t.directions),
                                                    axis=-1)
                     for th, P in ((theta0, P0), (theta, x[prob.tips].reshape(t.n, 3))))
    cal = kinematic.Calibration(theta, theta0, keep[is_theta], cov[np.ix_(is_theta, is_theta)], dropped, before,
                                after, chi2, float(sv[0] / sv[-1]), sv, sol.nfev)
    sigma = dict(zip(keep.tolist(), np.sqrt(np.diag(cov)), strict=True))
    _, P, c, R, r = prob.unpack(x)
    touch = np.linalg.norm(P - c[t.sphere], axis=-1) - R[t.sphere] - r
    return ArtefactCalibration(cal, c, R, np.array([sigma[prob.radii.start + k] for k in range(t.m)]), float(r),
                               float(sigma[prob.ball]), float(np.sqrt(np.mean(touch ** 2)) * 1e3),
                               np.array([np.ptp(touch[t.sphere == k]) for k in range(t.m)]),
                               {"motor": float(np.sqrt(np.mean(after[:, :3] ** 2)) * 1e3),
                                "laser": float(np.sqrt(np.mean(after[:, 3:] ** 2)) * 1e3)}, dof)


def check(program) -> None:
    """Refuse, before any motor moves, a program a calibration from artefacts cannot use
    (:class:`~microcmm.errors.ProgramError`, naming the line and the field)."""
    src = program.source
    for k, f in enumerate(program.features):
        if f.kind != "sphere":
            raise ProgramError(src, f.line, f"feature[{k}].kind", f"a calibration from artefacts probes spheres (a "
                               f"reference sphere, the balls of a ball bar or a plate), not a {f.kind}")
        if len(f.points) * program.settings.repeats < MIN_TOUCHES:
            raise ProgramError(src, f.line, f"feature[{k}].strategy", f"{len(f.points)} points on '{f.name}': a "
                               f"calibration needs ≥ {MIN_TOUCHES} on every sphere")
        if "certified" in f.nominal and not f.nominal["certified"][1] > 0:
            raise ProgramError(src, f.line, f"feature[{k}].certified_u_mm", "a certified diameter needs its "
                               "certificate's expanded uncertainty (> 0 mm)")
        for g in program.features[:k]:
            gap = float(np.linalg.norm(f.nominal["centre"] - g.nominal["centre"]))
            if gap < PLACE_MM:
                raise ProgramError(src, f.line, f"feature[{k}].centre_mm", f"'{f.name}' and '{g.name}' are one "
                                   f"placement ({gap:.3g} mm apart): a placement seen again adds noise, not geometry")
    for k, d in enumerate(program.derived):
        if d.certified is not None and not d.certified[1] > 0:
            raise ProgramError(src, d.line, f"derived[{k}].certified_u_mm", "a certified length needs its "
                               "certificate's expanded uncertainty (> 0 mm)")
    if not any(d.certified for d in program.derived):
        raise ProgramError(src, None, "derived", "no certified length: a calibration from artefacts needs one (a "
                           "ball bar's centre distance: certified_mm on a distance between two spheres); without it "
                           "the machine's scale is unknown")
    if not any("certified" in f.nominal for f in program.features):
        raise ProgramError(src, None, "feature.certified_diameter_mm", "no sphere has a certified diameter: without "
                           "one the ball's effective size cannot be told from the spheres' sizes")


def certificates(program) -> tuple[list, list, list]:
    """``(names, diameters, lengths)`` of an artefact program, as :class:`Touches` takes them."""
    names = [f.name for f in program.features]
    lengths = [(names.index(d.features[0]), names.index(d.features[1]), *d.certified)
               for d in program.derived if d.certified is not None]
    return names, [f.nominal.get("certified") for f in program.features], lengths


def touches(res, machine, sigma_motor: float, sigma_laser: float, sigma_probe: float) -> Touches:
    """The :class:`Touches` of a run of a program :func:`check` accepted (``res``: its ``Results``)."""
    if any(f.readings is None for f in res.features):
        raise ValueError("the prober returned no readings with its points (a daemon older than this host?)")
    R = np.concatenate([f.readings for f in res.features])
    sphere = np.repeat(np.arange(len(res.features)), [len(f.readings) for f in res.features])
    return Touches(R[:, :3], R[:, 3:6], sphere, *certificates(res.program), machine.probe.ball_diameter / 2,
                   sigma_motor, sigma_laser, sigma_probe, R[:, 6:9])


def probe_sigma(probe) -> float:
    """σ (mm) of one touch along the normal from the machine file's probe: its repeatability (2σ) and
    its pre-travel variation taken as the range of a uniform spread."""
    return float(np.hypot(probe.repeatability_2sigma / 2, probe.pretravel_variation / np.sqrt(12)))
