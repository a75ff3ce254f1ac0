"""Part alignment: a program places its nominals in part coordinates, measures its 3-2-1 alignment,
and every result is in part coordinates with the alignment's uncertainty in its U; checked on
exact geometry, against the scatter of repeated noisy measurements, and on the virtual board
with the block turned by 3° on the table."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pytest

from microcmm import Machine, programs, scene
from microcmm.board import VirtualBoard
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.measure import LocalProber, ProgramError, evaluate, load, measure, qif
from microcmm.measure.kinds import KINDS
from microcmm.measure.run import FeatureResult, _rows
from microcmm.sequencer import session
from tests.host.measure.qifcheck import missing, schemas, validate

NS = {"q": qif.NS}

ALIGNED = programs.path("aligned")


@pytest.fixture(scope="module")
def machine():
    return Machine.load()


def on_turned_block(program, rng, sigma):
    """Features probed on the truly turned block: the part-coordinate targets through the true frame, noise σ mm."""
    truth = scene.aligned_truth()
    out = []
    for f in program.features:
        part = (f.points - program.placement.t) @ program.placement.R
        P = part @ truth["R"].T + truth["origin"] + rng.normal(0, sigma, part.shape)
        C = np.broadcast_to(np.eye(3) * sigma**2, (len(P), 3, 3)).copy()
        out.append(FeatureResult(f, P, C, 0, KINDS[f.kind].fit(P, C, f.nominal)))
    return out


def by(rows):
    return {(r.feature, r.characteristic): r for r in rows}


def test_the_alignment_finds_the_turned_part_and_results_are_in_part_coordinates(machine):
    program = load(ALIGNED, machine)
    res = evaluate(program, on_turned_block(program, np.random.default_rng(1), 1e-6))
    rows, truth = by(res.rows), scene.aligned_truth()
    assert rows[("alignment", "rotation")].measured == pytest.approx(scene.ALIGNED_TURN_DEG, abs=1e-4)
    for k, a in enumerate("xyz"):
        assert rows[("alignment", f"origin {a}")].measured == pytest.approx(truth["origin"][k], abs=1e-5)
    assert rows[("far corner", "x")].measured == pytest.approx(-10.0, abs=1e-5)  # in part coordinates
    assert rows[("far corner", "y")].measured == pytest.approx(-7.5, abs=1e-5)
    assert rows[("far face", "position along the normal")].measured == pytest.approx(0.0, abs=1e-5)
    assert rows[("far corner", "x")].verdict == "pass"
    # the same points through the nominal placement alone: the 3° turn shows as errors
    unaligned = by(evaluate(replace(program, alignment=None), res.features).rows)
    assert abs(unaligned[("far corner", "x")].measured + 10.0) > 0.1


def test_the_alignments_uncertainty_matches_the_scatter_of_repeated_measurements(machine):
    """U of the rotation, the origin and a far point (whose part x depends on the alignment's tilt
    and origin as much as on its own point) against 200 noisy repetitions."""
    program = load(ALIGNED, machine)
    sigma = 0.002
    keys = [("alignment", "rotation"), ("alignment", "origin x"), ("far corner", "x"), ("far corner", "y")]
    u = by(evaluate(program, on_turned_block(program, np.random.default_rng(2), sigma)).rows)
    rng = np.random.default_rng(3)
    samples = np.array([[by(_rows(program, on_turned_block(program, rng, sigma)))[k].measured for k in keys]
                        for _ in range(200)])
    for k, spread in zip(keys, samples.std(axis=0), strict=True):
        assert spread == pytest.approx(u[k].U95 / 2, rel=0.2), (k, spread, u[k].U95)


def write(tmp_path, text):
    p = tmp_path / "prog.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(("old", "new", "field", "why"), [
    ('primary = "top"', 'primary = "topp"', "alignment.primary", "no feature called 'topp'"),
    ('primary = "top"', 'primary = "end face"', "alignment.primary", "a point has no direction"),
    ('origin = ["top", "front edge", "end face"]', 'origin = ["top", "far face"]', "alignment.origin",
     "fix 2 of the origin's 3 coordinates"),
    ("z_axis = [0, 0, 1]", "z_axis = [1, 0, 0]", "placement.x_axis", "parallel to z_axis"),
])
def test_a_bad_alignment_is_refused_with_its_line(tmp_path, machine, old, new, field, why):
    text = ALIGNED.read_text()
    assert old in text
    text = text.replace(old, new, 1)
    with pytest.raises(ProgramError) as exc:
        load(write(tmp_path, text), machine)
    assert exc.value.field == field and why in exc.value.reason, exc.value
    key = field.split(".")[1]
    line = next(k + 1 for k, ln in enumerate(text.split("\n")) if ln.startswith(f"{key} ="))
    assert exc.value.line == line, exc.value


def test_an_alignment_needs_a_placement(tmp_path, machine):
    text = ALIGNED.read_text()
    start, end = text.index("[placement]"), text.index("# the part frame")
    with pytest.raises(ProgramError, match="an alignment needs a \\[placement\\]"):
        load(write(tmp_path, text[:start] + text[end:]), machine)
    parallel = text.replace('secondary = "front edge"', 'secondary = "top"')
    with pytest.raises(ProgramError, match="parallel to the primary"):
        load(write(tmp_path, parallel), machine)


def test_a_turned_part_on_the_virtual_board_is_measured_in_its_own_coordinates(machine, tmp_path):
    """The block turned 3° on a virtual machine built to the design values (its errors are
    micrometres): the alignment finds the turn and the corner to 0.02 mm, and the far corner's
    part x is within 0.02 mm of -10 and within its U, where the nominal placement alone is 0.15 mm off.
    The QIF document has its nominals and measured features in part coordinates, and the frame."""
    program = load(ALIGNED, machine)
    cfg = scene.virtual_config(machine, "design", scene.ALIGNED_WORKPIECES, time_scale=8.0)
    with VirtualBoard(cfg) as board, session(board.url, machine, "prototype", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), machine.probe.ball_diameter / 2,
                      error_model=(machine, DEFAULT_ESTIMATOR, "prototype"))
    assert all(f.missed == 0 and f.fit is not None for f in res.features), [(f.feature.name, f.error)
                                                                            for f in res.features]
    rows, truth = by(res.rows), scene.aligned_truth()
    rot = rows[("alignment", "rotation")]
    assert rot.measured == pytest.approx(scene.ALIGNED_TURN_DEG, abs=0.05) and rot.U95 > 0, rot
    errors = [rows[("alignment", f"origin {a}")].measured - truth["origin"][k] for k, a in enumerate("xyz")]
    print(f"\norigin errors (µm): {np.round(np.array(errors) * 1e3, 1)}")
    for k, a in enumerate("xyz"):
        row = rows[("alignment", f"origin {a}")]
        assert abs(row.measured - truth["origin"][k]) < min(0.02, row.U95), row
    far = rows[("far corner", "x")]
    assert abs(far.measured + 10.0) < min(0.02, far.U95), far
    unaligned = by(evaluate(replace(program, alignment=None), res.features).rows)[("far corner", "x")]
    assert abs(unaligned.measured + 10.0) > 0.1, unaligned
    err = [rows[("alignment", f"origin {a}")].measured - truth["origin"][k] for k, a in enumerate("xyz")]
    print(f"\nturn {rot.measured:.4f}° (true {scene.ALIGNED_TURN_DEG}°, U {rot.U95:.4f}°); origin error "
          f"{np.round(np.array(err) * 1e3, 1)} µm; far corner x {far.measured + 10:+.4f} mm (U {far.U95:.4f}), "
          f"through the nominal placement alone {unaligned.measured + 10:+.4f} mm")
    root = ET.parse(qif.write(res, machine, tmp_path / "aligned.qif")).getroot()
    locations = [np.array(e.text.split(), dtype=float) for e in root.findall(".//q:PointFeatureMeasurement/q:Location",
                                                                             NS)]
    assert min(abs(v[0] + 10.0) for v in locations) < 0.02  # part coordinates: the far corner's x
    trace = {a.get("name"): a.get("value") for a in root.findall(".//q:MeasurementResults/q:Attributes/*", NS)}
    assert trace["coordinates"].startswith("part, aligned") and "part frame on the machine" in " ".join(trace)
    if missing():  # the alignment is checked whatever; the document's validity where it can be
        print(f"QIF not validated: {missing()}")
        return
    r = validate(schemas(tmp_path), tmp_path / "aligned.qif")
    assert r.returncode == 0, r.stdout + r.stderr
