"""The reading model, both directions, written once: how the motors' and the lasers' readings
become the geometry the kinematics use, per leg.

    pivot height  z = home + motor_offset + motor_scale · (motor reading − home)      (mm)
    leg length    l = dead_distance + laser_offset + laser_scale · laser reading      (mm)

A *motor reading* is what a motor reports (its step count times the microstep, mm, zero at its home
sensor plus ``home``); a *pivot height* is where the pivot's centre stands on its path. A *laser
reading* is what a laser reports (mm within its range); a *leg length* is pivot to tip. They are
equal on an uncalibrated machine file (offsets 0, scales 1) and differ once a calibration has
identified each reading's offset and scale. Arrays broadcast ``(..., 3)``; any numeric dtype, complex
included (the calibration's complex-step derivatives). The machine, the estimator, the reach check
and the calibration's parameter vector all call these.
"""

from __future__ import annotations


def pivot_height(motor_mm, home, motor_offset, motor_scale):
    """Pivot heights (mm) from motor readings (mm)."""
    return home + motor_offset + motor_scale * (motor_mm - home)


def motor_reading(z_mm, home, motor_offset, motor_scale):
    """Motor readings (mm) that put the pivots at heights ``z_mm``: :func:`pivot_height`'s inverse."""
    return home + (z_mm - home - motor_offset) / motor_scale


def leg_length(laser_mm, dead_distance, laser_offset, laser_scale):
    """Leg lengths (mm) from laser readings (mm)."""
    return dead_distance + laser_offset + laser_scale * laser_mm


def laser_reading(l_mm, dead_distance, laser_offset, laser_scale):
    """Laser readings (mm) of legs ``l_mm`` long: :func:`leg_length`'s inverse."""
    return (l_mm - dead_distance - laser_offset) / laser_scale
