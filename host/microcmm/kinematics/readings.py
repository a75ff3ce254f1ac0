"""The reading model, both directions, written once: how the motors' and the lasers' readings
become the geometry the kinematics use, per leg.

    pivot height  z = home + motor_offset + motor_scale · (motor reading − home)
                      + motor_map2 · u² + motor_map3 · u³ − motor_backlash · d / 2     (mm)
    leg length    l = dead_distance + laser_offset + laser_scale · laser reading
                      + laser_map2 · v² + laser_map3 · v³                             (mm)

with ``u = (motor reading − home) / MAP_HALF_TRAVEL_MM − 1`` the reading's place over the stage's
travel (−1 at home, 0 mid-travel, +1 at its end): a stage's error map, the smooth part of its position
error beyond offset and scale (a lead screw's pitch error bends, it does not only stretch); and
``v = laser reading / MAP_HALF_RANGE_MM − 1`` the reading's place over the laser's measuring range: a
laser's map, the smooth part of its non-linearity (a triangulation sensor's is a bow over its range).
``d`` is the motor's direction of approach to the reading (+1 its steps counting up, −1 down, 0 not
known: the reading then stands for the middle of the backlash, half of it either way): a stage's
backlash, how much further a reading runs than the carriage before a reversal takes up the slack.
All identified by a calibration with the geometry (zero on a file no calibration mapped).

A *motor reading* is what a motor reports (its step count times the microstep, mm, zero at its home
sensor plus ``home``); a *pivot height* is where the pivot's centre stands on its path. A *laser
reading* is what a laser reports (mm within its range); a *leg length* is pivot to tip. They are
equal on an uncalibrated machine file (offsets 0, scales 1) and differ once a calibration has
identified each reading's offset and scale. Arrays broadcast ``(..., 3)``; any numeric dtype, complex
included (the calibration's complex-step derivatives). The machine, the estimator, the reach check
and the calibration's parameter vector all call these.
"""

from __future__ import annotations

import numpy as np

MAP_HALF_TRAVEL_MM = 150.0  # half the stage's travel (a T-LSR300A's 300 mm): the map's variable's unit
MAP_HALF_RANGE_MM = 50.0  # half the laser's measuring range (an ILD 1302-100's 100 mm): its map's unit
MAP_ITERATIONS = 6  # the inverse's fixed point: a map's slope is below 2e-2 (a laser's 200 µm over its
# half range), each pass gains almost two digits


def stage_map(motor_mm, home, map2, map3):
    """A stage's mapped error (mm) at motor readings (mm): ``map2 u² + map3 u³``."""
    u = (motor_mm - home) / MAP_HALF_TRAVEL_MM - 1.0
    return map2 * u * u + map3 * u * u * u


def laser_map(laser_mm, map2, map3):
    """A laser's mapped non-linearity (mm) at laser readings (mm): ``map2 v² + map3 v³``."""
    v = laser_mm / MAP_HALF_RANGE_MM - 1.0
    return map2 * v * v + map3 * v * v * v


def pivot_height(motor_mm, home, motor_offset, motor_scale, map2=0.0, map3=0.0, backlash=0.0, direction=0.0):
    """Pivot heights (mm) from motor readings (mm) reached in ``direction`` (±1, 0 unknown)."""
    return (home + motor_offset + motor_scale * (motor_mm - home) + stage_map(motor_mm, home, map2, map3)
            - backlash * direction / 2)


def motor_reading(z_mm, home, motor_offset, motor_scale, map2=0.0, map3=0.0, backlash=0.0, direction=0.0):
    """Motor readings (mm) that put the pivots at heights ``z_mm`` reached in ``direction``:
    :func:`pivot_height`'s inverse (the map's part by fixed-point iteration, exact to rounding for any
    map a stage has)."""
    z_mm = z_mm + backlash * direction / 2
    r = home + (z_mm - home - motor_offset) / motor_scale
    if not (np.any(map2) or np.any(map3)):
        return r
    for _ in range(MAP_ITERATIONS):
        r = home + (z_mm - home - motor_offset - stage_map(r, home, map2, map3)) / motor_scale
    return r


def leg_length(laser_mm, dead_distance, laser_offset, laser_scale, map2=0.0, map3=0.0):
    """Leg lengths (mm) from laser readings (mm)."""
    return dead_distance + laser_offset + laser_scale * laser_mm + laser_map(laser_mm, map2, map3)


def laser_reading(l_mm, dead_distance, laser_offset, laser_scale, map2=0.0, map3=0.0):
    """Laser readings (mm) of legs ``l_mm`` long: :func:`leg_length`'s inverse (the map's part by the
    same fixed point as :func:`motor_reading`'s)."""
    r = (l_mm - dead_distance - laser_offset) / laser_scale
    if not (np.any(map2) or np.any(map3)):
        return r
    for _ in range(MAP_ITERATIONS):
        r = (l_mm - dead_distance - laser_offset - laser_map(r, map2, map3)) / laser_scale
    return r
