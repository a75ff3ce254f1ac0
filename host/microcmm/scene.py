"""The demo's artefacts on the virtual board's table, with their true values, and the simulated
machine: one that differs from its machine file within the calibration's perturbation (a
machine as built), its home sensors off by as much."""

from __future__ import annotations

import numpy as np

from .calibration.parameters import NAMES, apply
from .calibration.simulate import true_theta

SPHERE_CENTRE = [-10.0, -217.7315, -30.0]  # mm: off the column above the home pose, which the tip rises through
SPHERE_DIAMETER = 20.0
BLOCK_LO, BLOCK_HI = [25.0, -222.2315, -40.0], [35.0, -213.2315, -31.0]  # a 10 mm gauge block along x

WORKPIECES = [{"kind": "sphere", "centre": SPHERE_CENTRE, "radius": SPHERE_DIAMETER / 2},
              {"kind": "block", "lo": BLOCK_LO, "hi": BLOCK_HI}]

# "feature/characteristic" -> true value (mm), for the program microcmm/programs/demo.toml
TRUTH = {"reference sphere/diameter": SPHERE_DIAMETER, "reference sphere/form": 0.0,
         **{f"reference sphere/centre {a}": v for a, v in zip("xyz", SPHERE_CENTRE, strict=True)},
         "block face A/position along the normal": 0.0, "block face A/flatness": 0.0,
         "block face B/position along the normal": 0.0, "block face B/flatness": 0.0,
         "gauge block length/distance": BLOCK_HI[0] - BLOCK_LO[0]}


def true_machine(machine, seed: int = 5):
    """``(true machine, power-up heights (3,) mm)``: the plant's geometry, and where its carriages
    stand above the home sensors at power-up (2 mm and the home-sensor errors).

    The plant's lasers have no scale or offset error, so those parameters stay nominal.
    """
    theta = true_theta(machine, seed=seed)
    for k in range(3):
        theta[NAMES.index(f"laser_scale {'abc'[k]}")] = 1.0
        theta[NAMES.index(f"laser_offset {'abc'[k]}")] = 0.0
    offset = np.array([theta[NAMES.index(f"motor_offset {k}")] for k in "abc"])
    return apply(machine, theta), 2.0 + offset
