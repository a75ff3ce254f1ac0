"""The machine: its description (loaded from a machine file) and its kinematics.

Units: millimetres and radians inside; every array of points has shape ``(..., 3)``; per
leg arrays are in leg order a, b, c. See ``docs/api.md`` for the whole API.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from . import machinefile
from .batch import chunked
from .errors import MachineFileError
from .kinematics import readings
from .kinematics.ipkm import pivot_heights
from .kinematics.limits import Reach, joint_swing
from .kinematics.pivots import pivot_positions
from .kinematics.reference_motor import tip_from_reference
from .kinematics.rigid import constraint_jacobians, leg_lengths
from .kinematics.trilateration import trilaterate
from .thermal import Thermal
from .vec3 import inv3, norm

# name -> kind of its epsilon; thesis Table 6 / 7 symbols in the comments
ERROR_SOURCES = {
    "pivot_x": "length",  # x_i: joint run-out + runner-block parallelism
    "pivot_y": "length",  # y_i
    "pivot_z": "length",  # z_i: motor position / backlash, run-out
    "laser_reading": "length",  # r_i
    "dead_distance": "length",  # d_i
    "abbe_angle": "angle",  # alpha_i: laser beam angle to the ball centre (times abbe_offset)
    "cosine_angle": "angle",  # theta_i: cosine error r (cos theta - 1)
    "leg_angle": "angle",  # beta_i: deformation of the angles between legs
}
DISTRIBUTIONS = ("uniform", "normal")
# [readings]' maps and backlashes, mm (a calibration's)
MAP_KEYS = ("motor_map2", "motor_map3", "laser_map2", "laser_map3", "motor_backlash")


@dataclass(frozen=True)
class Motor:
    """Linear motor (mm, mm/s, mm/s²): travel, home and neutral heights, microstep, top speed and
    acceleration."""

    travel_min: float
    travel_max: float
    home: float
    neutral: float
    microstep: float
    max_speed: float
    max_accel: float
    accuracy: float = 0.0  # mm: position error over the travel (the datasheet's unidirectional accuracy)
    backlash: float = 0.0  # mm
    repeatability: float = 0.0  # mm (2σ)


@dataclass(frozen=True)
class Laser:
    """Laser distance sensor (mm, Hz): measuring range, start of range, rate, resolution, linearity;
    its pipeline lag (frames: a reading describes the length that many frames earlier) and the
    lowest of its raw codes that is an error code (no target, out of range), never a length."""

    model: str
    range: float
    start_of_range: float
    rate: float
    resolution: float
    linearity: float
    lag_frames: int
    error_code_min: int


@dataclass(frozen=True)
class Probe:
    """Touch-trigger probe (mm, rad): ball, stylus, repeatability (2σ), pre-travel, overtravel."""

    model: str
    ball_diameter: float  # the effective diameter every probing compensates: the qualified one where known
    stylus_length: float
    repeatability_2sigma: float
    pretravel_variation: float
    overtravel_xy: float
    overtravel_z: float
    nominal_ball_diameter: float | None = None  # the ball as specified, where a qualification replaced it
    qualification: dict | None = None  # how the effective diameter was found (date, sphere, U, form, ...)


@dataclass(frozen=True)
class ErrorSource:
    """One error source's budget ``epsilon`` (mm or rad) and how it is distributed.

    ``uniform``: drawn in ±epsilon (thesis 4.5.2); ``normal``: epsilon is 3σ (thesis eq. 35).
    """

    name: str
    epsilon: float
    distribution: str

    @property
    def sigma(self) -> float:
        """Standard deviation (mm or rad) of the distribution: ε/√3 (uniform) or ε/3 (normal)."""
        return self.epsilon / (math.sqrt(3.0) if self.distribution == "uniform" else 3.0)


@dataclass(frozen=True)
class Budget:
    """A named set of error budgets (e.g. "prototype", "design") and the Abbé offset (mm)."""

    name: str
    description: str
    sources: dict[str, ErrorSource]
    abbe_offset: float


@dataclass(frozen=True)
class Readings:
    """How raw readings become geometry, per leg (identity until a calibration says otherwise).

    Pivot height ``z = home + motor_offset + motor_scale · (motor reading − home) + motor_map2 · u²
    + motor_map3 · u³ − motor_backlash · d / 2`` (mm; ``u`` the reading's place over the travel, ``d`` the
    motor's direction of approach, :mod:`kinematics.readings`);
    leg length ``l = dead_distance + laser_offset + laser_scale · laser reading + laser_map2 · v² +
    laser_map3 · v³`` (mm; ``v`` the reading's place over the laser's range).
    """

    motor_scale: tuple = (1.0, 1.0, 1.0)
    motor_offset: tuple = (0.0, 0.0, 0.0)
    laser_scale: tuple = (1.0, 1.0, 1.0)
    laser_offset: tuple = (0.0, 0.0, 0.0)
    motor_map2: tuple = (0.0, 0.0, 0.0)  # mm: each stage's error map (a calibration's; zero unmapped)
    motor_map3: tuple = (0.0, 0.0, 0.0)
    laser_map2: tuple = (0.0, 0.0, 0.0)  # mm: each laser's non-linearity map (a calibration's)
    laser_map3: tuple = (0.0, 0.0, 0.0)
    motor_backlash: tuple = (0.0, 0.0, 0.0)  # mm: each stage's backlash (a calibration's)

    @property
    def motor_map(self) -> tuple:
        """The reading model's motor arguments after offset and scale: ``(map2 (3,), map3 (3,))`` mm."""
        return np.asarray(self.motor_map2), np.asarray(self.motor_map3)

    @property
    def laser_map(self) -> tuple:
        """The reading model's laser arguments after offset and scale: ``(map2 (3,), map3 (3,))`` mm."""
        return np.asarray(self.laser_map2), np.asarray(self.laser_map3)


class Solution(tuple):
    """A pair of arrays that unpacks like a tuple, with its :class:`Reach` report attached."""

    def __new__(cls, first, second, reach: Reach):
        self = super().__new__(cls, (first, second))
        self.reach = reach
        return self


class Machine:
    """One tetrahedron micro-CMM. Build with :meth:`Machine.load`."""

    def __init__(self, *, name, description, origin, slope, beta, dead_distance, leg_min,
                 leg_max, motor, laser, probe, swing_limit, envelope_size, budgets,
                 readings=Readings(), calibration=None, ipp_origin=None, thermal=None, joint_runout=0.0,
                 source="<memory>", sha256=""):
        self.name, self.description = name, description
        self.origin = np.asarray(origin, dtype=float)  # (3, 3): (g_i, m_i, 0)
        self.slope = np.asarray(slope, dtype=float)  # (3, 3): (h_i, n_i, 1)
        self.beta = np.asarray(beta, dtype=float)  # (3,) rad: ab, bc, ca
        self.cos_beta = np.cos(self.beta)
        self.dead_distance = np.asarray(dead_distance, dtype=float)  # (3,) mm
        self.leg_min, self.leg_max = leg_min, leg_max
        self.motor, self.laser, self.probe = motor, laser, probe
        self.swing_limit = swing_limit
        self.joint_runout = joint_runout  # mm: how far a joint's centre wanders with its angle
        self.envelope_size = envelope_size
        self.budgets: dict[str, Budget] = budgets
        self.readings: Readings = readings
        self.calibration: dict | None = calibration  # identified parameters, covariance, provenance
        self.ipp_origin = None if ipp_origin is None else np.asarray(ipp_origin, dtype=float)  # (3,) mm or None
        self.thermal: Thermal | None = thermal  # temperature correction to 20 °C; None: none made
        self.source, self.sha256 = source, sha256

    def copy_with(self, **changes) -> Machine:
        """A new machine with some description fields replaced (e.g. identified parameters)."""
        args = {name: getattr(self, name) for name in (
            "name", "description", "origin", "slope", "beta", "dead_distance", "leg_min", "leg_max", "motor",
            "laser", "probe", "swing_limit", "envelope_size", "budgets", "readings", "calibration", "ipp_origin",
            "thermal", "joint_runout", "source", "sha256")}
        args.update(changes)
        return Machine(**args)

    # ----------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | Path | None = None) -> Machine:
        """Load and validate a machine file; ``None`` loads the shipped default (prototype)."""
        if path is None:
            path = resources.files("microcmm") / "machines" / "prototype.toml"
        root, raw = machinefile.read(Path(str(path)))
        machine = cls(**_parse(root), source=str(path), sha256=hashlib.sha256(raw).hexdigest())
        machine._check_geometry()
        return machine

    def _check_geometry(self) -> None:
        """Refuse a description whose neutral pose is not a valid rigid pose."""
        z = np.full(3, self.motor.neutral)
        l, ok, _ = leg_lengths(self.pivots(z), self.cos_beta)
        P, h2 = trilaterate(self.pivots(z), l)
        if not ok or h2 <= 0 or np.any(l <= 0):
            raise MachineFileError(self.source, "pivots / tetrahedron.angles_deg",
                                   "no rigid tetrahedron hangs from the pivots at the neutral height")
        for leg in range(3):
            if not self.leg_min <= l[leg] <= self.leg_max:
                raise MachineFileError(
                    self.source, "tetrahedron.leg_min_mm / leg_max_mm",
                    f"leg {'abc'[leg]} is {l[leg]:.3f} mm at the neutral pose, outside "
                    f"{self.leg_min:g}…{self.leg_max:g} mm: the pivots cannot be reached")
            r = l[leg] - self.dead_distance[leg]
            if not 0 <= r <= self.laser.range:
                raise MachineFileError(
                    self.source, f"tetrahedron.dead_distance_mm[{leg}]",
                    f"laser {'abc'[leg]} would read {r:.3f} mm at the neutral pose, outside its "
                    f"range 0…{self.laser.range:g} mm")

    # --------------------------------------------------------------- kinematics
    def pivot_height(self, motor_mm, direction=0.0):
        """Pivot heights ``z (..., 3)`` mm from motor readings (mm, what the motors report) reached in
        ``direction`` (each motor's ±1; 0 where not known) through the reading model
        (:mod:`kinematics.readings`): identity until a calibration identifies each motor's offset and
        scale (and maps, and backlash)."""
        rd = self.readings
        return readings.pivot_height(np.asarray(motor_mm), self.motor.home, np.asarray(rd.motor_offset),
                                     np.asarray(rd.motor_scale), *rd.motor_map, np.asarray(rd.motor_backlash),
                                     direction)

    def motor_reading(self, z, direction=0.0):
        """Motor readings (mm) that put the pivots at heights ``z (..., 3)`` mm reached in ``direction``:
        :meth:`pivot_height`'s inverse."""
        rd = self.readings
        return readings.motor_reading(np.asarray(z), self.motor.home, np.asarray(rd.motor_offset),
                                      np.asarray(rd.motor_scale), *rd.motor_map, np.asarray(rd.motor_backlash),
                                      direction)

    def leg_length(self, laser_mm):
        """Leg lengths ``l (..., 3)`` mm from laser readings (mm, what the lasers report) through the
        reading model: ``dead_distance + laser_offset + laser_scale · reading`` and the laser's map."""
        rd = self.readings
        return readings.leg_length(np.asarray(laser_mm), self.dead_distance, np.asarray(rd.laser_offset),
                                   np.asarray(rd.laser_scale), *rd.laser_map)

    def laser_reading(self, l):
        """Laser readings (mm) of legs ``l (..., 3)`` mm long: :meth:`leg_length`'s inverse (with the
        calibrated laser offset and scale, so a calibrated machine checks its lasers' range right)."""
        rd = self.readings
        return readings.laser_reading(np.asarray(l), self.dead_distance, np.asarray(rd.laser_offset),
                                      np.asarray(rd.laser_scale), *rd.laser_map)

    def pivots(self, z):
        """Pivot centres ``(..., 3, 3)`` mm (leg, xyz) for pivot heights ``z (..., 3)`` mm."""
        return pivot_positions(self.origin, self.slope, np.asarray(z))

    def forward(self, z, l0=None, check=None) -> Solution:
        """Rigid-machine truth model: pivot heights ``z (..., 3)`` mm -> ``(P, l)`` mm.

        ``l0`` warm-starts the cosine-rule Newton. The result carries ``.reach``; a single
        pose that breaks a limit raises :class:`ReachError` (``check`` forces either way).
        """
        z = np.asarray(z, dtype=float)
        P, l, converged, iters, swing = chunked(self._forward, z, l0)
        reach = Reach(self, z, l, swing, converged, iters)
        self._maybe_check(reach, check, "motor position")
        return Solution(P, l, reach)

    def _forward(self, z, l0):
        p = self.pivots(z)
        l, converged, iters = leg_lengths(p, self.cos_beta, l0)
        P, h2 = trilaterate(p, l)
        return P, l, converged & (h2 > 0), iters, self._swing(p, P, l)

    def inverse(self, P, z0=None, check=None) -> Solution:
        """IPKM: tips ``P (..., 3)`` mm -> ``(z, l)`` mm, by Newton from ``z0`` or the neutral linearisation.

        The result carries ``.reach`` (per point: converged, which limits are broken); a
        single target that is unreachable raises :class:`ReachError` before anything moves.
        """
        P = np.asarray(P, dtype=float)
        if z0 is None:
            z0 = self.neutral_z + np.einsum("ij,...j->...i", self._neutral["idkm"],
                                            P - self._neutral["P"])
        z, l, converged, iters, swing = chunked(self._inverse, P, z0)
        reach = Reach(self, z, l, swing, converged, iters)
        self._maybe_check(reach, check, f"target {np.round(P, 4).tolist()} mm" if P.ndim == 1 else "target")
        return Solution(z, l, reach)

    def _inverse(self, P, z0):
        z, converged, iters = pivot_heights(P, self.origin, self.slope, self.cos_beta, z0)
        p = self.pivots(z)
        l = norm(p - P[..., None, :])
        return z, l, converged, iters, self._swing(p, P, l)

    def dpkm(self, z, l):
        """DPKM: tip ``(..., 3)`` mm from pivot heights ``z (..., 3)`` and leg lengths ``l (..., 3)`` mm.

        Trilateration in the pivots' own frame, defined for level pivots too. Raises
        :class:`ValueError` where the legs cannot meet (no real solution).
        """
        P, h2 = chunked(lambda zc, lc: trilaterate(self.pivots(zc), lc),
                        np.asarray(z, dtype=float), np.asarray(l, dtype=float))
        if np.any(h2 < 0):
            bad = np.argwhere(np.atleast_1d(h2 < 0))[0]
            raise ValueError(f"leg lengths do not meet at one tip (point {tuple(bad.tolist())}): "
                             "the spheres around the pivots do not intersect")
        return P

    def dpkm_reference(self, z_ref, ref_leg: int, l, z_hint):
        """The thesis's reference-motor method: ``(z_all (..., 3), P (..., 3))`` in mm.

        ``z_ref (...)`` is the trusted height of motor ``ref_leg`` (0, 1, 2 for a, b, c); the
        other heights come from the cosine rule, choosing the root nearer ``z_hint (..., 3)``.
        """
        return tip_from_reference(np.asarray(z_ref, dtype=float), ref_leg, np.asarray(l, dtype=float),
                                  self.origin, self.slope, self.cos_beta, np.asarray(z_hint, dtype=float))

    def jacobian(self, z):
        """DDKM ``∂P/∂z (..., 3, 3)`` (row: tip axis, column: motor) at pivot heights ``z``."""
        E_P, E_z = self._constraint_jacobians(z)
        return -(inv3(E_P) @ E_z)

    def inverse_jacobian(self, z):
        """IDKM ``∂z/∂P (..., 3, 3)`` at pivot heights ``z``: the inverse of :meth:`jacobian`."""
        E_P, E_z = self._constraint_jacobians(z)
        return -(inv3(E_z) @ E_P)

    def _constraint_jacobians(self, z):
        z = np.asarray(z, dtype=float)
        P, _ = self.forward(z, check=False)
        return constraint_jacobians(P, self.pivots(z), self.slope, self.cos_beta)

    # ------------------------------------------------------------ poses, limits
    @property
    def neutral_z(self):
        """Pivot heights ``(3,)`` mm of the neutral pose (pivots level, envelope centre)."""
        return np.full(3, self.motor.neutral)

    @cached_property
    def _neutral(self):
        z = self.neutral_z
        p = self.pivots(z)
        l, _, _ = leg_lengths(p, self.cos_beta)
        P, _ = trilaterate(p, l)
        u = p - P[None, :]
        E_P, E_z = constraint_jacobians(P, p, self.slope, self.cos_beta)
        return {"P": P, "l": l, "u": u / norm(u)[:, None], "idkm": -(inv3(E_z) @ E_P)}

    @property
    def envelope_centre(self):
        """Centre ``(3,)`` mm of the work envelope: the tip at the neutral pose."""
        return self._neutral["P"].copy()

    @property
    def envelope_bounds(self):
        """``(lo (3,), hi (3,))`` mm of the work envelope cube."""
        c, h = self.envelope_centre, self.envelope_size / 2
        return c - h, c + h

    @property
    def ipp_origin_mm(self):
        """Origin ``(3,)`` mm (machine coordinates) of the I++ DME MachineCsy: the machine file's
        ``[envelope] ipp_origin_mm``, else the envelope's minimum corner."""
        return self.envelope_bounds[0] if self.ipp_origin is None else self.ipp_origin.copy()

    def leg_directions(self, z, P):
        """Unit vectors tip→pivot ``(..., 3, 3)`` for pivot heights ``z`` and tips ``P``."""
        u = self.pivots(z) - np.asarray(P)[..., None, :]
        return u / norm(u)[..., None]

    def tilt(self, z, P):
        """Probe tilt (rad): the tetrahedron's axis (sum of the unit legs) against the vertical.

        The stylus hangs along that axis, which is vertical within 0.01° at the neutral pose.
        """
        axis = np.sum(self.leg_directions(z, P), axis=-2)
        return np.arccos(np.clip(axis[..., 2] / norm(axis), -1.0, 1.0))

    def _swing(self, p, P, l):
        """Joint swing angles (rad) ``(..., 3)`` of pivots ``p`` holding legs ``l`` to tip ``P``."""
        return joint_swing((p - P[..., None, :]) / l[..., None], self._neutral["u"])

    @staticmethod
    def _maybe_check(reach: Reach, check, what: str) -> None:
        if check is None:
            check = np.ndim(reach.ok) == 0
        if check:
            reach.check(what)


def _parse(root: machinefile.Table) -> dict:
    """Machine constructor arguments from a machine file's root table."""
    fmt = root.text("format")
    if fmt != "microcmm-machine/1":
        root.fail("format", f"unsupported format {fmt!r}, this version reads 'microcmm-machine/1'")
    piv, tet, mot = root.table("pivots"), root.table("tetrahedron"), root.table("motor")
    las, prb, jnt, env = root.table("laser"), root.table("probe"), root.table("joint"), root.table("envelope")
    g, m = piv.quantities("g", "length"), piv.quantities("m", "length")
    h, n = piv.numbers("h", lo=-0.5, hi=0.5), piv.numbers("n", lo=-0.5, hi=0.5)
    motor = Motor(
        travel_min=mot.quantity("travel_min", "length"),
        travel_max=mot.quantity("travel_max", "length"),
        home=mot.quantity("home", "length"),
        neutral=mot.quantity("neutral", "length"),
        microstep=mot.quantity("microstep", "length", positive=True),
        max_speed=mot.quantity("max_speed", "speed", positive=True),
        max_accel=mot.quantity("max_accel", "acceleration", positive=True),
        **{k: mot.quantity(k, "length", lo=0.0) for k in ("accuracy", "backlash", "repeatability")
           if mot.has_quantity(k)},
    )
    if not motor.travel_min < motor.travel_max:
        mot.fail("travel_max_mm", "must be above travel_min")
    for field in ("home", "neutral"):
        if not motor.travel_min <= getattr(motor, field) <= motor.travel_max:
            mot.fail(f"{field}_mm", "must lie inside the motor travel")
    leg_min = tet.quantity("leg_min", "length", positive=True)
    leg_max = tet.quantity("leg_max", "length", positive=True)
    if not leg_min < leg_max:
        tet.fail("leg_max_mm", "must be above leg_min")
    args = dict(
        name=root.text("name"),
        description=root.text("description", default=""),
        origin=[[g[i], m[i], 0.0] for i in range(3)],
        slope=[[h[i], n[i], 1.0] for i in range(3)],
        beta=tet.quantities("angles", "angle", positive=True, hi=math.pi * 2 / 3),
        dead_distance=tet.quantities("dead_distance", "length", positive=True),
        leg_min=leg_min,
        leg_max=leg_max,
        motor=motor,
        laser=Laser(
            model=las.text("model"),
            range=las.quantity("range", "length", positive=True),
            start_of_range=las.quantity("start_of_range", "length", lo=0.0),
            rate=las.quantity("rate", "rate", positive=True),
            resolution=las.quantity("resolution", "length", positive=True),
            linearity=las.quantity("linearity", "length", lo=0.0),
            lag_frames=int(las.number("lag_frames", lo=0, hi=64)),
            error_code_min=int(las.number("error_code_min", lo=1, hi=65535)),
        ),
        probe=_probe(prb),
        swing_limit=jnt.quantity("swing_limit", "angle", positive=True, hi=math.pi / 2),
        joint_runout=jnt.quantity("runout", "length", lo=0.0) if jnt.has_quantity("runout") else 0.0,
        envelope_size=env.quantity("size", "length", positive=True),
        budgets=_budgets(root.table("budget")),
    )
    if any(key.startswith("ipp_origin_") for key in env.data):
        args["ipp_origin"] = env.quantities("ipp_origin", "length")
    if "readings" in root.data:
        rd = root.table("readings")
        args["readings"] = Readings(
            motor_scale=tuple(rd.numbers("motor_scale", positive=True)),
            motor_offset=tuple(rd.quantities("motor_offset", "length")),
            laser_scale=tuple(rd.numbers("laser_scale", positive=True)),
            laser_offset=tuple(rd.quantities("laser_offset", "length")),
            **{k: tuple(rd.quantities(k, "length")) for k in MAP_KEYS if rd.has_quantity(k)},
        )
        rd.finish()
    if "calibration" in root.data:
        args["calibration"] = _calibration(root.table("calibration"))
    if "thermal" in root.data:
        args["thermal"] = _thermal(root.table("thermal"))
    for table in (piv, tet, mot, las, prb, jnt, env):
        table.finish()
    root.finish()
    return args


def _calibration(table: machinefile.Table) -> dict:
    """The provenance and parameter covariance a calibration wrote (names, SI-internal values); a
    record of provenance alone (a synthetic machine's) has no parameters."""
    if "parameters" not in table.data:
        return {key: table.raw(key) for key in list(table.data)}
    names = table.raw("parameters")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        table.fail("parameters", "must be a list of parameter names")
    values = table.numbers("values", count=len(names))
    cov = table.raw("covariance")
    if (not isinstance(cov, list) or len(cov) != len(names)
            or any(not isinstance(r, list) or len(r) != len(names) for r in cov)):
        table.fail("covariance", f"must be a {len(names)} × {len(names)} matrix")
    C = np.array([[table.check_number(f"covariance[{i}][{j}]", v, False, None, None) for j, v in enumerate(r)]
                  for i, r in enumerate(cov)])
    if not np.allclose(C, C.T) or np.any(np.linalg.eigvalsh(C) < -1e-12 * max(np.abs(C).max(), 1e-300)):
        table.fail("covariance", "must be symmetric and positive semi-definite")
    out = {"parameters": names, "values": np.array(values), "covariance": C}
    if "replaces" in table.data:  # the budget entries whose systematic part the parameters now carry
        replaced = table.raw("replaces")
        if not isinstance(replaced, list) or not all(r in ERROR_SOURCES for r in replaced):
            table.fail("replaces", f"must list error sources (of {', '.join(ERROR_SOURCES)}), got {replaced!r}")
        residual = table.table("residual") if "residual" in table.data else None
        out["replaces"], out["residual"] = list(replaced), {}
        for k in [] if residual is None else list(residual.data):
            if k not in replaced:
                residual.fail(k, f"a residual is for a replaced error source only ({', '.join(replaced)})")
            out["residual"][k] = _error_source(residual.table(k), k)
        if residual is not None:
            residual.finish()
    for key in list(table.data):
        if key not in out:
            out[key] = table.raw(key)
    return out


def _thermal(th: machinefile.Table) -> Thermal:
    """``[thermal]``: the legs' expansion coefficient and the sensor channels that read them."""
    leg = int(th.number("leg_sensor", lo=0, hi=254))
    out = Thermal(leg_cte_per_K=th.number("leg_cte_per_K", lo=0.0, hi=1e-3),
                  leg_cte_u_per_K=th.number("leg_cte_u_per_K", lo=0.0, hi=1e-3), leg_sensor=leg,
                  part_sensor=int(th.number("part_sensor", lo=0, hi=254)) if "part_sensor" in th.data else leg,
                  sensor_u_K=th.number("sensor_u_K", lo=0.0, hi=50.0),
                  reference_C=th.number("reference_C", lo=-50.0, hi=100.0) if "reference_C" in th.data else 20.0)
    th.finish()
    return out


def _probe(prb: machinefile.Table) -> Probe:
    """``[probe]``, with its qualification (``[probe.qualification]``) where one measured the ball."""
    ball = prb.quantity("ball_diameter", "length", positive=True)
    nominal, qualification = None, None
    if "qualification" in prb.data:
        q = prb.table("qualification")
        nominal, ball = ball, q.quantity("effective_ball_diameter", "length", positive=True)
        qualification = {"effective_ball_diameter": ball, "u": q.quantity("u", "length", lo=0.0),
                         **{k: q.raw(k) for k in list(q.data) if not k.startswith(("effective_ball_diameter", "u_"))}}
    return Probe(
        model=prb.text("model"),
        ball_diameter=ball,
        stylus_length=prb.quantity("stylus_length", "length", positive=True),
        repeatability_2sigma=prb.quantity("repeatability_2sigma", "length", lo=0.0),
        pretravel_variation=prb.quantity("pretravel_variation", "length", lo=0.0),
        overtravel_xy=prb.quantity("overtravel_xy", "angle", positive=True),
        overtravel_z=prb.quantity("overtravel_z", "length", positive=True),
        nominal_ball_diameter=nominal,
        qualification=qualification,
    )


def _error_source(st: machinefile.Table, key: str) -> ErrorSource:
    """One budget entry: ``{epsilon_<unit> = …, distribution = "uniform" | "normal"}``."""
    dist = st.text("distribution", default="uniform")
    if dist not in DISTRIBUTIONS:
        st.fail("distribution", f"must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    source = ErrorSource(key, st.quantity("epsilon", ERROR_SOURCES[key], lo=0.0), dist)
    st.finish()
    return source


def _budgets(table: machinefile.Table) -> dict[str, Budget]:
    budgets = {}
    for name, bt in table.tables().items():
        sources = {}
        for key in bt.data:
            if key == "description" or key.startswith("abbe_offset_"):
                continue
            if key not in ERROR_SOURCES:
                bt.fail(key, f"unknown error source (known: {', '.join(ERROR_SOURCES)})")
            sources[key] = _error_source(bt.table(key), key)
        for key in ERROR_SOURCES:
            if key not in sources:
                bt.fail(key, "missing error source")
        budgets[name] = Budget(name, bt.text("description", default=""), sources,
                               bt.quantity("abbe_offset", "length", lo=0.0))
        bt.finish()
    if not budgets:
        table.fail("<name>", "at least one budget is needed")
    table.finish()
    return budgets
