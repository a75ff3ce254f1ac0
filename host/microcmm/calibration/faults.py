"""A machine as built beyond its geometry: the faults of its devices, drawn per machine from their
data, and what they do to its readings. The same faults drive the virtual board's plant
(:meth:`Faults.plant`) and the host's simulations (:meth:`Faults.readings`), so a calibration
and its stated uncertainty are tried against a machine with all its faults.

Each fault and where its size comes from (the machine file, from the devices' data):
- laser linearity: one sine period over the range per laser, amplitude uniform in ± the budget's
  ``laser_reading`` ε (the prototype's 50 µm; the ILD 1302's datasheet allows ±200 µm, ``[laser]
  linearity``: a machine with that errs beyond its budget before calibration), phase uniform;
- motor position error: a half sine over the travel per motor, amplitude uniform in ±``[motor]
  accuracy`` (Zaber T-LSR300A: 90 µm unidirectional);
- backlash: uniform in 0…``[motor] backlash`` per motor (the T-LSR's < 5 µm; the thesis measured
  45 µm on its prototype), the sign from the motor's last direction;
- motor repeatability: normal, 2σ = ``[motor] repeatability`` (< 2.5 µm), drawn at every move;
- joint run-out: the pivot centre wandering with the joint's angle, amplitude uniform in
  0…``[joint] runout`` (the plant only: :meth:`readings` leaves it out, a second-order effect).
Geometry (pivot paths, angles, dead distances, motor scales and offsets) is drawn separately
(:func:`simulate.true_theta`); the lasers' cosine and Abbé errors of the budget (sub-µm at the
prototype's ε) are not drawn.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

SOURCES = ("linearity", "position_error", "backlash", "repeatability", "runout")
TRAVEL_MM = 300.0  # the position error's half period: the T-LSR300A's travel


@dataclass(frozen=True)
class Faults:
    """Per laser: linearity amplitude (mm) and phase (rad); per motor: position error amplitude,
    backlash (mm), repeatability σ (mm, one for all); per joint: run-out amplitude (mm). All ``(3,)``."""

    linearity_mm: np.ndarray
    linearity_phase: np.ndarray
    position_error_mm: np.ndarray
    backlash_mm: np.ndarray
    repeatability_mm: float
    runout_mm: np.ndarray

    def only(self, *sources: str) -> Faults:
        """These faults with every source but ``sources`` (names of :data:`SOURCES`) at zero."""
        zero = {"linearity": {"linearity_mm": np.zeros(3)}, "position_error": {"position_error_mm": np.zeros(3)},
                "backlash": {"backlash_mm": np.zeros(3)}, "repeatability": {"repeatability_mm": 0.0},
                "runout": {"runout_mm": np.zeros(3)}}
        out = self
        for s in set(SOURCES) - set(sources):
            out = replace(out, **zero[s])
        return out

    def readings(self, machine, z_mm, r_mm, rng, directions=None):
        """What the machine reads ``(z_read, r_read) (N, 3)`` mm where a faultless one reads ``z_mm,
        r_mm``: each motor's reading misses its position error, backlash (``directions`` ±1 ``(N, 3)``,
        the motors' last directions; drawn where not given) and repeatability; each laser adds its
        linearity error."""
        z, r = np.asarray(z_mm, dtype=float), np.asarray(r_mm, dtype=float)
        if directions is None:
            directions = rng.choice([-1.0, 1.0], z.shape)
        home = machine.motor.home
        z_read = (z - self.position_error_mm * np.sin((z - home) / TRAVEL_MM * np.pi)
                  + directions * self.backlash_mm / 2 + rng.normal(0.0, self.repeatability_mm, z.shape))
        r_read = r + self.linearity_mm * np.sin(2 * np.pi * r / machine.laser.range + self.linearity_phase)
        return z_read, r_read

    def plant(self) -> dict:
        """The virtual board's settings for these faults (:func:`~microcmm.board.virtual.sim_config`)."""
        return {"laser_linearity": self.linearity_mm.tolist(), "linearity_phase": self.linearity_phase.tolist(),
                "position_error": self.position_error_mm.tolist(), "backlash": self.backlash_mm.tolist(),
                "motor_repeatability": self.repeatability_mm, "runout": self.runout_mm.tolist()}


def draw(machine, seed: int, scale: float = 1.0, budget: str = "prototype") -> Faults:
    """One machine's faults (seeded), ``scale`` times the sizes the machine file gives its devices (the
    lasers': its ``budget``'s laser_reading)."""
    rng = np.random.default_rng(seed)
    m = machine.motor
    linearity = machine.budgets[budget].sources["laser_reading"].epsilon
    return Faults(linearity_mm=scale * linearity * rng.uniform(-1, 1, 3),
                  linearity_phase=rng.uniform(0, 2 * np.pi, 3),
                  position_error_mm=scale * m.accuracy * rng.uniform(-1, 1, 3),
                  backlash_mm=scale * m.backlash * rng.uniform(0, 1, 3), repeatability_mm=scale * m.repeatability / 2,
                  runout_mm=scale * machine.joint_runout * rng.uniform(0, 1, 3))


def none() -> Faults:
    """A machine without device faults (its geometry aside)."""
    z = np.zeros(3)
    return Faults(z, z, z, z, 0.0, z)
