"""The devices' error maps (issue 29): each motor's and each laser's u² and u³ terms and each stage's
backlash (by the motor's direction of approach) in the one reading model, both directions exact,
written into and read from the calibrated machine file, and identified by the calibration from
artefacts with their prior, as many as the data carry (Akaike's criterion). On twins whose stages err
by a half sine over their travel, or whose lasers by a sine over their range (shapes the maps' basis is
not), or whose stages have backlash, the tip error over the envelope after calibration falls; without
device errors nothing is lost (tools/bench_maps.py gives the figures over more machines)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from microcmm import Machine, programs
from microcmm.calibration import artefacts, io, planning, simulate
from microcmm.calibration import faults as flt
from microcmm.calibration.parameters import NAMES, apply, vector
from microcmm.kinematics import readings
from microcmm.measure import load

NOISE = {"motor": 0.1e-3 / np.sqrt(12), "laser": 1.5e-3, "ref": 1e-3}  # mm: microstep, the virtual board's laser
MAPS = [NAMES.index(n) for n in NAMES if n.startswith(("motor_map2", "motor_map3"))]
LASER_MAPS = [NAMES.index(n) for n in NAMES if n.startswith(("laser_map2", "laser_map3"))]
BACKLASH = [NAMES.index(n) for n in NAMES if n.startswith("motor_backlash")]


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(150.0, 450.0), min_size=3, max_size=3), st.lists(st.floats(-0.2, 0.2), min_size=6,
                                                                            max_size=6))
def test_the_reading_model_with_maps_is_an_exact_inverse_pair(r, maps):
    r, m2, m3 = np.array(r), np.array(maps[:3]), np.array(maps[3:])
    offset, scale = np.array([0.2, -0.1, 0.05]), np.array([1.0003, 0.9998, 1.0001])
    backlash, came = np.array([0.004, 0.0, 0.002]), np.array([1.0, -1.0, 0.0])
    z = readings.pivot_height(r, 150.0, offset, scale, m2, m3, backlash, came)
    np.testing.assert_allclose(readings.motor_reading(z, 150.0, offset, scale, m2, m3, backlash, came), r, atol=1e-9)
    # a reading reached going up stands half the backlash above the carriage, going down half below
    np.testing.assert_allclose(z - readings.pivot_height(r, 150.0, offset, scale, m2, m3), -backlash * came / 2,
                               atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 100.0), min_size=3, max_size=3), st.lists(st.floats(-0.3, 0.3), min_size=6,
                                                                          max_size=6))
def test_the_laser_reading_model_with_maps_is_an_exact_inverse_pair(r, maps):
    r, m2, m3 = np.array(r), np.array(maps[:3]), np.array(maps[3:])
    dead, offset, scale = np.array([90.0, 91.0, 89.5]), np.array([0.02, -0.01, 0.0]), np.array([1.002, 0.998, 1.0])
    length = readings.leg_length(r, dead, offset, scale, m2, m3)
    np.testing.assert_allclose(readings.laser_reading(length, dead, offset, scale, m2, m3), r, atol=1e-9)


def test_a_mapped_machine_file_round_trips_and_moves_its_pivots(machine, tmp_path):
    theta = vector(machine)
    theta[MAPS] = [0.01, -0.02, 0.005, 0.003, 0.0, -0.004]
    theta[LASER_MAPS] = [0.03, 0.0, -0.01, -0.02, 0.015, 0.004]
    theta[BACKLASH] = [0.004, 0.001, 0.0025]
    mapped = apply(machine, theta)
    path = io.write_machine(mapped, tmp_path / "mapped.toml", "test", [])
    back = Machine.load(path)
    np.testing.assert_allclose(vector(back), theta, atol=1e-12)
    r = np.array([[200.0, 300.0, 420.0]])
    u = (r - machine.motor.home) / readings.MAP_HALF_TRAVEL_MM - 1
    np.testing.assert_allclose(back.pivot_height(r) - machine.pivot_height(r),
                               theta[MAPS[:3]] * u ** 2 + theta[MAPS[3:]] * u ** 3, atol=1e-12)
    np.testing.assert_allclose(back.motor_reading(back.pivot_height(r)), r, atol=1e-9)
    came = np.array([[1.0, -1.0, 0.0]])
    np.testing.assert_allclose(back.pivot_height(r, came) - back.pivot_height(r), -theta[BACKLASH] * came / 2,
                               atol=1e-12)
    np.testing.assert_allclose(back.motor_reading(back.pivot_height(r, came), came), r, atol=1e-9)
    q = np.array([[10.0, 50.0, 95.0]])  # laser readings, mm
    v = q / readings.MAP_HALF_RANGE_MM - 1
    np.testing.assert_allclose(back.leg_length(q) - machine.leg_length(q),
                               theta[LASER_MAPS[:3]] * v ** 2 + theta[LASER_MAPS[3:]] * v ** 3, atol=1e-12)
    np.testing.assert_allclose(back.laser_reading(back.leg_length(q)), q, atol=1e-9)


def _tip_rms_um(machine, program, seed: int, faults, maps, P) -> float:
    truth = simulate.true_theta(machine, seed=seed)
    t, _ = simulate.artefact_touches(machine, truth, program, NOISE, 0.3e-3, seed, faults=faults)
    t.sigma_motor = float(np.hypot(NOISE["motor"], faults.repeatability_mm))  # the noise as it is
    cal = artefacts.calibrate(machine, t, maps=maps).calibration
    if maps is True:
        assert not set(MAPS + LASER_MAPS + BACKLASH) & set(cal.dropped), [NAMES[k] for k in cal.dropped]
    e, _ = simulate.tip_errors(machine, cal.theta, truth, P, faults=faults)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) * 1e3


def test_a_backlash_is_found_from_the_touches_directions(machine):
    """A machine whose stages have backlash alone: the touches' directions of approach tell each
    stage's backlash to within 3σ of the truth, and the data's own choice carries it."""
    program = load(programs.path("artefacts"), machine)
    for seed in (1, 2):
        F = flt.draw(machine, seed).only("backlash")
        t, _ = simulate.artefact_touches(machine, simulate.true_theta(machine, seed=seed), program, NOISE, 0.3e-3,
                                         seed, faults=F)
        cal = artefacts.calibrate(machine, t, maps=("motor_backlash",)).calibration
        sigma = dict(zip(cal.keep.tolist(), cal.sigma, strict=True))
        for leg, k in enumerate(BACKLASH):
            assert abs(cal.theta[k] - F.backlash_mm[leg]) < 3 * sigma[k], (NAMES[k], cal.theta[k], F.backlash_mm)
    chosen = artefacts.calibrate(machine, t, maps="auto").maps  # (eight fits: one machine)
    assert chosen["chosen"] == ["backlash"], chosen


@pytest.mark.timeout(300)
def test_the_maps_take_out_the_devices_errors_and_the_choice_keeps_a_faultless_machine(machine):
    """Calibrated with every map and backlash (maps=True) against none, the mean over four twins: the
    stages' errors fall by a third, their backlash by two fifths, the lasers' by a twentieth, every fault
    together by a twentieth or more; on twins without device faults the data's own choice (maps="auto")
    carries no term, so nothing is lost there."""
    program = load(programs.path("artefacts"), machine)
    P = planning.candidates(machine, 300, seed=11)
    lines, mean = [], {}
    for label, pick in (("stages", lambda F: F.only("position_error")), ("lasers", lambda F: F.only("linearity")),
                        ("backlash", lambda F: F.only("backlash")), ("every fault", lambda F: F)):
        rows = []
        for seed in (1, 2, 3, 4):
            F = pick(flt.draw(machine, seed))
            rows.append([_tip_rms_um(machine, program, seed, F, maps, P) for maps in (False, True)])
            lines.append(f"{label}, machine {seed}: {rows[-1][0]:.2f} µm unmapped, {rows[-1][1]:.2f} µm mapped")
        mean[label] = np.mean(rows, axis=0)  # one machine's errors may lie near the maps' basis, or far from it
    print("\ntip error over the envelope after calibration from artefacts (RMS):\n  " + "\n  ".join(lines))
    for label, share in (("stages", 0.67), ("backlash", 0.6), ("lasers", 0.95), ("every fault", 0.95)):
        assert mean[label][1] < share * mean[label][0], (label, mean[label], lines)
    t, _ = simulate.artefact_touches(machine, simulate.true_theta(machine, seed=1), program, NOISE, 0.3e-3, 1)
    chosen = artefacts.calibrate(machine, t, maps="auto").maps
    assert chosen["chosen"] == [], chosen
