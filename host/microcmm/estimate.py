"""Tips from the machine's readings, with covariance, by the selected estimator.

The readings (motor readings from step counts, laser readings, mm) go through the machine
file's reading model (motor and laser scale and offset, identity until calibrated), then the
estimator; the covariance is the error model's AM at that pose under the chosen budget,
plus the calibration's parameter covariance where the machine file has one, through the same
estimator.
"""

from __future__ import annotations

import numpy as np

from .errors import UnknownNameError
from .uncertainty import ESTIMATORS, Pose, analytical
from .uncertainty.report import calibration_covariance, sources
from .uncertainty.sources import zeros

DEFAULT_ESTIMATOR = "fused"  # never worse than trilateration (error-model test), far better than reference-motor


def geometry_from_readings(machine, motor_mm, laser_mm, direction=0.0):
    """Pivot heights and leg lengths (mm) from motor and laser readings ``(..., 3)`` (mm), the motors
    having come in ``direction`` (±1 each, 0 not known: their backlash, where the file has one)."""
    r = np.asarray(laser_mm, dtype=float)
    return machine.pivot_height(np.asarray(motor_mm, dtype=float), direction), machine.leg_length(r), r


def tip(machine, motor_mm, laser_mm, estimator: str = DEFAULT_ESTIMATOR, budget: str = "prototype",
        with_covariance: bool = True, leg_thermal_mm: float = 0.0, direction=0.0):
    """``(P (..., 3) mm, cov (..., 3, 3) mm² or None)`` from readings ``(..., 3)`` mm (laser readings
    corrected to the reference temperature; ``leg_thermal_mm``: what that correction leaves, σ mm;
    ``direction``: each motor's direction of approach, ±1, 0 where not known)."""
    if estimator not in ESTIMATORS:
        raise UnknownNameError(f"unknown estimator {estimator!r} (known: {', '.join(ESTIMATORS)})")
    if budget not in machine.budgets:
        raise UnknownNameError(f"unknown budget {budget!r} (known: {', '.join(machine.budgets)})")
    z, l, r = geometry_from_readings(machine, motor_mm, laser_mm, direction)
    sv = sources(machine, budget, leg_thermal_mm)  # as the machine's calibration leaves the budget
    f = ESTIMATORS[estimator]
    pose = Pose(np.full(z.shape, np.nan), z, l, r)  # the estimators read z, l, r only
    if not with_covariance:
        return f(machine, pose, zeros(z.shape[:-1]), sv), None
    am = analytical(f, machine, pose, sv)  # evaluates the estimator itself: its P is the tip
    cal = calibration_covariance(machine, Pose(am.P, z, l, r), estimator, sv)
    return am.P, am.cov if cal is None else am.cov + cal
