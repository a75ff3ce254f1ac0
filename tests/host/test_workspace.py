"""The workspace: the 100 mm envelope is inside, cubes and face margins name their limits."""

from __future__ import annotations

from microcmm import workspace


def test_envelope_is_inside(machine):
    report = workspace.envelope_report(machine, n=15)
    assert report["inside"] and report["unreachable_points"] == 0
    assert report["jacobian_condition_max"] < 3.2


def test_cube_around_centre_contains_envelope_and_is_tight(machine):
    half, limits = workspace.largest_cube_at(machine, machine.envelope_centre)
    assert half > machine.envelope_size / 2
    assert limits  # a limit stops it, by name
    beyond = workspace.cube_points(machine.envelope_centre, half + 0.01)
    assert not machine.inverse(beyond, check=False).reach.ok.all()
    inside = workspace.cube_points(machine.envelope_centre, half - 0.01, n=21)
    assert machine.inverse(inside, check=False).reach.ok.all()


def test_face_margins_name_the_bounding_limit(machine):
    margins = workspace.face_margins(machine, *machine.envelope_bounds)
    assert set(margins) == {"-x", "+x", "-y", "+y", "-z", "+z"}
    for margin, limits in margins.values():
        assert margin > 0 and limits
    # the top face is stopped by a motor reaching the top of its travel
    assert any(name.startswith("motor") and name.endswith("max") for name in margins["+z"][1])


def test_unreachable_centre_has_no_cube(machine):
    half, limits = workspace.largest_cube_at(machine, machine.envelope_centre + [0, 0, 500.0])
    assert half == 0.0 and limits


def test_motor_space_sample_covers_envelope(machine):
    tips, ok = workspace.motor_space_sample(machine, n=15)
    lo, hi = machine.envelope_bounds
    assert (tips[ok].min(axis=0) < lo).all() and (tips[ok].max(axis=0) > hi).all()
    assert 0 < ok.mean() < 1
