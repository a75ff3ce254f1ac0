"""A coordinated move starts where the motors stand, on any machine off its file (issue 33).

The tip is where the true machine puts it; the lasers measure it there, the motors' pose through the
file is elsewhere (mm before calibration). Over 100 machines drawn about 1 mm off their file, the
path's first setpoint is the motors' own position (no jump), and the true tip follows the straight
line to within the path tolerance and the model error's change over the move."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm.calibration.parameters import NAMES, apply, vector
from microcmm.sequencer import path
from tests.conftest import envelope_points

OFF = {"g": 0.5, "m": 0.5, "dead_distance": 0.5, "beta": 2e-3, "h": 1e-3, "n": 1e-3, "motor_scale": 2.5e-3,
       "motor_offset": 0.3, "laser_scale": 0.0, "laser_offset": 0.0,
       "motor_map2": 0.0, "motor_map3": 0.0, "laser_map2": 0.0, "laser_map3": 0.0,
       "motor_backlash": 0.0}  # mm, rad, 1: about 1 mm
# of tip error (no maps)


def off_file(machine, rng):
    """A true machine: ``machine``'s parameters each moved uniformly within ±OFF."""
    half = np.array([OFF[n.split()[0]] for n in NAMES])
    return apply(machine, vector(machine) + rng.uniform(-1, 1, len(NAMES)) * half)


def true_tip(file, true, z_file):
    """Where the true machine's tip is (mm, (..., 3)) when the motors read what the file's pivot
    heights ``z_file`` (mm) ask of them."""
    return true.forward(true.pivot_height(file.motor_reading(z_file)), check=False)[0]


def test_a_move_starts_where_the_motors_stand_on_machines_off_their_file(machine):
    rng = np.random.default_rng(33)
    starts = envelope_points(machine, 100, seed=33)
    jumps, offsets, bends, old = [], [], [], []
    for k in range(100):
        true = off_file(machine, rng)
        z_file = machine.inverse(starts[k])[0]  # where the motors stand, as the file has it
        here = true_tip(machine, true, z_file)  # where the tip is: the lasers measure it there
        target = here + rng.normal(size=3) * 4.0
        try:
            z = path(machine, z_file, here, target, path_tol=0.005)
        except Exception as exc:  # a target shifted out of the file's reach: refused before moving
            assert "unreachable" in str(exc), exc
            continue
        offsets.append(np.linalg.norm(machine.forward(z_file)[0] - here))
        jumps.append(np.linalg.norm(true_tip(machine, true, z[0]) - here))
        # the segments as the motors run them (linear in steps), sampled
        s = np.linspace(0, 1, 9)[:, None, None]
        run = (z[:-1] + s * (z[1:] - z[:-1])).reshape(-1, 3)
        tips = true_tip(machine, true, run)
        end = true_tip(machine, true, z[-1])
        u = (end - here) / np.linalg.norm(end - here)
        off_line = np.linalg.norm((tips - here) - ((tips - here) @ u)[:, None] * u, axis=-1)
        bends.append(off_line.max())
        # before: the path from the file's inverse of the lasers' tip, a jump of the whole model error
        old.append(np.linalg.norm(true_tip(machine, true, machine.inverse(here, check=False)[0]) - here))
    print(f"\n{len(jumps)} machines, model error at the start {np.min(offsets):.3f}…{np.max(offsets):.3f} mm: first "
          f"setpoint's jump ≤ {np.max(jumps) * 1e3:.4f} µm (from the lasers' tip: up to {np.max(old):.3f} mm); "
          f"the true tip off its straight line ≤ {np.max(bends) * 1e3:.1f} µm")
    assert len(jumps) >= 90, f"{100 - len(jumps)} of 100 moves refused"
    assert np.median(offsets) > 0.3, "the drawn machines are not off their file"
    assert np.max(jumps) <= 1e-3, f"the first setpoint jumps the tip {np.max(jumps) * 1e3:.3f} µm"
    assert np.max(bends) <= 0.05, f"the tip leaves its line by {np.max(bends) * 1e3:.1f} µm"


@pytest.mark.parametrize("shift", [0.0, 1.0])
def test_a_path_ends_where_the_target_lies_less_the_model_error(machine, shift):
    z_now = machine.inverse(machine.envelope_centre)[0]
    here = machine.envelope_centre + shift * np.array([0.6, -0.3, 0.5])  # the lasers' tip
    target = here + [3.0, 2.0, -5.0]
    z = path(machine, z_now, here, target)
    np.testing.assert_allclose(z[0], z_now)
    np.testing.assert_allclose(machine.forward(z[-1])[0] - machine.forward(z_now)[0], target - here, atol=1e-9)
