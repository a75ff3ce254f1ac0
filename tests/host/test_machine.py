"""The machine file: the default loads with MACHINE.md's numbers; bad files are refused by field."""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pytest

from microcmm import Machine, MachineFileError, ReachError

DEFAULT = (resources.files("microcmm") / "machines" / "prototype.toml").read_text()


def test_default_machine_parameters(machine):
    assert machine.name == "prototype"
    np.testing.assert_allclose(machine.origin[:, 0], [148.59, -253.75, 140.74])
    np.testing.assert_allclose(machine.slope[:, 1], [0.0201, 0.0192, 0.0153])
    np.testing.assert_allclose(np.degrees(machine.beta), [68.746, 68.545, 68.638])
    np.testing.assert_allclose(machine.dead_distance, [384.047, 379.906, 379.402])
    assert machine.motor.microstep == pytest.approx(0.09921875e-3)
    assert machine.laser.resolution == pytest.approx(0.05)
    assert machine.probe.overtravel_xy == pytest.approx(math.radians(22))
    assert len(machine.sha256) == 64


def test_budgets_both_presets(machine):
    proto, design = machine.budgets["prototype"], machine.budgets["design"]
    assert proto.sources["pivot_z"].epsilon == pytest.approx(0.250)
    assert proto.sources["pivot_z"].sigma == pytest.approx(0.250 / math.sqrt(3))  # uniform in ±ε
    assert proto.abbe_offset == pytest.approx(0.2) and design.abbe_offset == pytest.approx(0.5e-3)
    assert proto.sources["leg_angle"].epsilon == pytest.approx(math.radians(0.05))
    assert design.sources["dead_distance"].epsilon == pytest.approx(1e-5)
    assert {s.distribution for s in proto.sources.values()} == {"uniform"}
    assert set(proto.sources) == set(design.sources)


def load_text(tmp_path, text):
    path = tmp_path / "m.toml"
    path.write_text(text)
    return Machine.load(path)


def test_edited_copy_loads_and_hashes_differently(tmp_path, machine):
    m = load_text(tmp_path, DEFAULT.replace("name = \"prototype\"", "name = \"copy\""))
    assert m.name == "copy" and m.sha256 != machine.sha256


def test_units_are_converted(tmp_path, machine):
    m = load_text(tmp_path, DEFAULT.replace("microstep_um = 0.09921875", "microstep_nm = 99.21875"))
    assert m.motor.microstep == pytest.approx(machine.motor.microstep)


@pytest.mark.parametrize("old, new, field, reason", [
    ("leg_min_mm = 330.0\n", "", "tetrahedron.leg_min_<unit>", "missing"),
    ("dead_distance_mm =", "dead_distance_deg =", "tetrahedron.dead_distance_deg", "wrong unit"),
    ("range_mm = 100.0", "range_furlong = 100.0", "laser.range_furlong", "unknown unit"),
    ("rate_hz = 750.0", "rate_hz = \"fast\"", "laser.rate_hz", "must be a number"),
    ("rate_hz = 750.0", "rate_hz = nan", "laser.rate_hz", "finite"),
    ("max_speed_mm_s = 4.0", "max_speed_mm_s = inf", "motor.max_speed_mm_s", "finite"),
    ("max_accel_mm_s2 = 20.0", "max_accel_mm_s2 = -1", "motor.max_accel_mm_s2", "> 0"),
    ("max_accel_mm_s2 = 20.0", "max_accel_mm_s = 20.0", "motor.max_accel_mm_s", "wrong unit"),
    ("lag_frames = 4 ", "lag_frames = 100 ", "laser.lag_frames", "≤ 64"),
    ("error_code_min = 16370", "error_code_min = 'high'", "laser.error_code_min", "must be a number"),
    ("h = [0.0075, 0.0082, 0.0069]", "h = [0.0075, 0.0082]", "pivots.h", "list of 3"),
    ("swing_limit_deg = 40.0", "swing_limit_deg = -4", "joint.swing_limit_deg", "> 0"),
    ("home_mm = 150.0", "home_mm = 10.0", "motor.home_mm", "inside the motor travel"),
    ("size_mm = 100.0", "size_inch = 4", "envelope.size_inch", "unknown unit"),
    ("[envelope]", "[envelope]\nsize_um = 4", "envelope.size_mm", "given twice"),
    ("[probe]", "[probe]\ncolour = \"red\"", "probe.colour", "unknown field"),
    ("format = \"microcmm-machine/1\"", "format = \"microcmm-machine/9\"", "format", "unsupported"),
    ("pivot_z = { epsilon_um = 250.0, distribution = \"uniform\" }",
     "pivot_z = { epsilon_um = -250.0, distribution = \"uniform\" }",
     "budget.prototype.pivot_z.epsilon_um", "must be ≥ 0, got -250"),  # in the µm the file wrote, not mm
    ("swing_limit_deg = 40.0", "swing_limit_deg = 400.0", "joint.swing_limit_deg", "must be ≤ 90, got 400"),
    ("pivot_z = { epsilon_um = 250.0, distribution = \"uniform\" }", "pivot_q = { epsilon_um = 1 }",
     "budget.prototype.pivot_q", "unknown error source"),
    ("pivot_z = { epsilon_um = 250.0, distribution = \"uniform\" }", "",
     "budget.prototype.pivot_z", "missing error source"),
    ("pivot_z = { epsilon_um = 250.0, distribution = \"uniform\" }",
     "pivot_z = { epsilon_um = 250.0, distribution = \"cauchy\" }", "budget.prototype.pivot_z.distribution",
     "must be one of"),
    ("dead_distance_mm = [384.047, 379.906, 379.402]", "dead_distance_mm = [384.047, 379.906, 300.0]",
     "tetrahedron.dead_distance_mm[2]", "outside its range"),
    ("leg_max_mm = 500.0", "leg_max_mm = 400.0", "tetrahedron.leg_min_mm / leg_max_mm", "cannot be reached"),
])
def test_bad_file_names_field_and_reason(tmp_path, old, new, field, reason):
    assert old in DEFAULT
    with pytest.raises(MachineFileError) as err:
        load_text(tmp_path, DEFAULT.replace(old, new, 1))
    assert err.value.field == field
    assert reason in err.value.reason
    assert str(tmp_path / "m.toml") in str(err.value)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(MachineFileError, match="cannot read"):
        Machine.load(tmp_path / "absent.toml")
    with pytest.raises(MachineFileError, match="not valid TOML"):
        load_text(tmp_path, "name = [unclosed")


def test_normal_source_reads_epsilon_as_three_sigma(tmp_path):
    m = load_text(tmp_path, DEFAULT.replace('pivot_z = { epsilon_um = 250.0, distribution = "uniform" }',
                                            'pivot_z = { epsilon_um = 250.0, distribution = "normal" }'))
    assert m.budgets["prototype"].sources["pivot_z"].sigma == pytest.approx(0.250 / 3)


def test_calibrated_motor_readings_reach_the_motors():
    """A calibration's motor offsets and scales are applied wherever heights become step counts and
    back (the sequencer's open-loop moves) and in ``forward``/``inverse`` (the CLI), not only in the tip."""
    from microcmm.machine import Readings
    from microcmm.sequencer import Sequencer

    m = Machine.load()
    cal = m.copy_with(readings=Readings(motor_scale=(1.0003, 0.9999, 0.9998), motor_offset=(0.10, -0.10, -0.23)))
    z = np.array([250.0, 260.0, 270.0])
    np.testing.assert_allclose(cal.pivot_height(cal.motor_reading(z)), z, atol=1e-12)
    plain, seq = Sequencer(None, m), Sequencer(None, cal)
    np.testing.assert_allclose(seq.heights(seq.steps_for(z)), z, atol=m.motor.microstep)
    moved = (plain.steps_for(z) - seq.steps_for(z)) * m.motor.microstep  # what the uncalibrated sequencer missed
    assert np.all(np.abs(moved) > 0.05), moved
    P = m.envelope_centre
    with_cal, without = cal.inverse(P)[0], m.inverse(P)[0]
    np.testing.assert_allclose(with_cal, without, atol=1e-9)  # the geometry is the same here: only the readings
    assert np.all(np.abs(cal.motor_reading(with_cal) - with_cal) > 0.05)  # the readings to command differ


def test_a_calibrated_laser_offset_moves_the_range_check():
    """The lasers' range bounds what they read, not leg minus dead distance: a calibrated laser offset
    (or scale) changes the reading of one leg length, so the reach check and the estimator see it."""
    from microcmm.estimate import geometry_from_readings
    from microcmm.machine import Readings

    m = Machine.load()
    P = m.envelope_centre
    z, l = m.inverse(P)
    plain = m.laser_reading(l)
    # an offset (as if the laser were mounted that much further out) that puts laser a's reading
    # 50 µm below the start of its range at this pose
    cal = m.copy_with(readings=Readings(laser_offset=(float(plain[0]) + 0.05, 0.0, 0.0),
                                        laser_scale=(1.0, 1.002, 0.998)))
    np.testing.assert_allclose(cal.leg_length(cal.laser_reading(l)), l, atol=1e-12)
    assert cal.laser_reading(l)[0] == pytest.approx(-0.05), cal.laser_reading(l)
    np.testing.assert_allclose(cal.laser_reading(l)[1:], (l[1:] - m.dead_distance[1:]) / [1.002, 0.998])
    assert m.inverse(P).reach.ok
    reach = cal.inverse(P, check=False).reach
    assert not reach.ok and reach.broken()["laser reading a min"], reach.violations()
    with pytest.raises(ReachError, match="laser reading a"):
        cal.inverse(P)
    z_back, l_back, _ = geometry_from_readings(cal, cal.motor_reading(z), cal.laser_reading(l))
    np.testing.assert_allclose(l_back, l, atol=1e-12)  # the estimator's path runs the same model
    np.testing.assert_allclose(z_back, z, atol=1e-12)
