"""The machine's parameters as one vector θ (45,), in the units named in UNITS.

Per leg a, b, c: pivot path g, m (mm), h, n (slopes); per pair ab, bc, ca: β (rad); per leg:
dead distance (mm), laser scale and offset (mm), motor scale and offset (mm), the stage's error
map and the laser's (their u² and u³ terms, mm: :mod:`kinematics.readings`), held unless a calibration
maps the devices; and each stage's backlash (mm: :mod:`kinematics.readings`), held the same way. ``SCALES`` are
the parameters' typical uncertainties before calibration (the prototype budget), which make
the Jacobian's columns comparable for the rank test and the optimiser.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import readings
from ..machine import Readings

GROUPS = ("g", "m", "h", "n", "beta", "dead_distance", "motor_offset", "motor_scale", "laser_scale",
          "laser_offset", "motor_map2", "motor_map3", "laser_map2", "laser_map3", "motor_backlash")
UNIT = {"g": "mm", "m": "mm", "h": "1", "n": "1", "beta": "rad", "dead_distance": "mm", "motor_offset": "mm",
        "motor_scale": "1", "laser_scale": "1", "laser_offset": "mm", "motor_map2": "mm", "motor_map3": "mm",
        "laser_map2": "mm", "laser_map3": "mm", "motor_backlash": "mm"}
# the maps' scales: a stage's position error (a T-LSR300A's 90 µm over its travel) at the travel's ends, a
# laser's non-linearity (the prototype budget's 50 µm reading error) at its range's ends
SCALE = {"g": 0.05, "m": 0.05, "h": 2e-4, "n": 2e-4, "beta": 1e-3, "dead_distance": 0.11, "motor_offset": 0.25,
         "motor_scale": 3e-4, "laser_scale": 2e-3, "laser_offset": 0.05, "motor_map2": 0.09, "motor_map3": 0.09,
         "laser_map2": 0.05, "laser_map3": 0.05, "motor_backlash": 0.005}
# the devices' maps and the stages' backlash: identified only where a calibration maps (Readings' order)
MAPS = ("motor_map2", "motor_map3", "laser_map2", "laser_map3", "motor_backlash")
NAMES = tuple(f"{g} {part}" for g in GROUPS for part in (("ab", "bc", "ca") if g == "beta" else ("a", "b", "c")))
UNITS = tuple(UNIT[n.split()[0]] for n in NAMES)
SCALES = np.repeat([SCALE[g] for g in GROUPS], 3)
SIZE = len(NAMES)  # 45: 30 of the geometry, 6 of the stages' maps, 6 of the lasers', 3 backlashes


def _slice(group: str) -> slice:
    k = GROUPS.index(group)
    return slice(3 * k, 3 * k + 3)


def vector(machine) -> np.ndarray:
    """θ of a machine."""
    rd = machine.readings
    parts = {"g": machine.origin[:, 0], "m": machine.origin[:, 1], "h": machine.slope[:, 0],
             "n": machine.slope[:, 1], "beta": machine.beta, "dead_distance": machine.dead_distance,
             "motor_offset": rd.motor_offset, "motor_scale": rd.motor_scale, "laser_scale": rd.laser_scale,
             "laser_offset": rd.laser_offset, "motor_map2": rd.motor_map2, "motor_map3": rd.motor_map3,
             "laser_map2": rd.laser_map2, "laser_map3": rd.laser_map3, "motor_backlash": rd.motor_backlash}
    return np.concatenate([np.asarray(parts[g], dtype=float) for g in GROUPS])


class Geometry:
    """θ unpacked into the arrays the kinematics use (real or complex, for complex step)."""

    def __init__(self, theta, home: float):
        t = {g: theta[..., _slice(g)] for g in GROUPS}
        zeros, ones = np.zeros_like(t["g"]), np.ones_like(t["g"])
        self.origin = np.stack((t["g"], t["m"], zeros), axis=-1)
        self.slope = np.stack((t["h"], t["n"], ones), axis=-1)
        self.cos_beta = np.cos(t["beta"])
        self.dead_distance = t["dead_distance"]
        self.motor_offset, self.motor_scale = t["motor_offset"], t["motor_scale"]
        self.laser_scale, self.laser_offset = t["laser_scale"], t["laser_offset"]
        self.motor_map = (t["motor_map2"], t["motor_map3"])
        self.laser_map = (t["laser_map2"], t["laser_map3"])
        self.backlash = t["motor_backlash"]
        self.home = home

    def pivot_height(self, motor_mm, direction=0.0):
        """Pivot heights (mm) from motor readings (mm) reached in ``direction`` (±1, 0 unknown):
        :func:`kinematics.readings.pivot_height`."""
        return readings.pivot_height(motor_mm, self.home, self.motor_offset, self.motor_scale, *self.motor_map,
                                     self.backlash, direction)

    def motor_reading(self, z, direction=0.0):
        """Motor readings (mm) for pivot heights ``z`` (mm) reached in ``direction``."""
        return readings.motor_reading(z, self.home, self.motor_offset, self.motor_scale, *self.motor_map,
                                      self.backlash, direction)

    def leg_length(self, laser_mm):
        """Leg lengths (mm) from laser readings (mm)."""
        return readings.leg_length(laser_mm, self.dead_distance, self.laser_offset, self.laser_scale, *self.laser_map)

    def laser_reading(self, l):
        """Laser readings (mm) of legs ``l`` (mm) long."""
        return readings.laser_reading(l, self.dead_distance, self.laser_offset, self.laser_scale, *self.laser_map)


def apply(machine, theta):
    """A copy of ``machine`` with the parameters θ."""
    t = {g: np.asarray(theta[_slice(g)], dtype=float) for g in GROUPS}
    origin = np.stack((t["g"], t["m"], np.zeros(3)), axis=-1)
    slope = np.stack((t["h"], t["n"], np.ones(3)), axis=-1)
    readings = Readings(tuple(t["motor_scale"]), tuple(t["motor_offset"]), tuple(t["laser_scale"]),
                        tuple(t["laser_offset"]), *(tuple(t[k]) for k in MAPS))
    return machine.copy_with(origin=origin, slope=slope, beta=t["beta"], dead_distance=t["dead_distance"],
                             readings=readings)


def moved(theta, home: float, R, t):
    """θ of the same machine moved rigidly by ``x → R x + t`` (``R (3, 3)``, ``t (3,)`` mm): it reads
    the same at every pose. Each pivot path is parameterised again by its new height, so the motor's
    offset and scale take up how far along the path a reading now lands. Real or complex."""
    g = Geometry(theta, home)
    o = np.einsum("ij,kj->ki", R, g.origin) + t  # (3 legs, 3)
    s = np.einsum("ij,kj->ki", R, g.slope)
    slope = s / s[:, 2:3]
    origin = o - slope * o[:, 2:3]
    out = np.array(theta, dtype=np.result_type(theta, R, t))
    for group, value in (("g", origin[:, 0]), ("m", origin[:, 1]), ("h", slope[:, 0]), ("n", slope[:, 1]),
                         ("motor_scale", s[:, 2] * g.motor_scale),
                         ("motor_offset", o[:, 2] + s[:, 2] * (home + g.motor_offset) - home),
                         ("motor_map2", s[:, 2] * g.motor_map[0]), ("motor_map3", s[:, 2] * g.motor_map[1]),
                         ("motor_backlash", s[:, 2] * g.backlash)):
        out[_slice(group)] = value
    return out
