"""A drawing's geometric tolerances measured on the virtual board against the truth the plant knows
(tests/host/measure/programs/gdt_board.toml): the datum block A|B|C tilted 5 mrad about x, a ring
gauge's bore standing truly vertical (leaning 5 mrad to A) off its basic position by (12, −8) µm, a
step tilted 3 mrad about y. Every evaluated value lies within its U of the truth (a zone's value above
it by no more than U and the width the points' noise alone gives a zone, its noise floor), the verdicts
fall on both sides of their limits (the bore's 30 µm lean in a Ø 10 µm zone fails, the rest pass), and
the run's QIF document is valid. The plant's ball has no pre-travel (a qualified probe's effective
diameter is the file's; sizes against a qualified probe are test_qualify's), and the plant is the
machine file itself with the design budget's laser noise and U, less the lasers' resolution: the
plant's lasers read the ILD's 14-bit codes (6.2 µm), which the budget then states (the side's
perpendicularity to A, true 0, read 6.3 µm against a U of 3 µm while it did not). The top's
flatness, tolerated, is a zone with its U like the others (true 0: the plant's faces are planes). What a machine's
own errors do to U is the calibration's business, not this test's."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from microcmm import Machine, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.machine import ErrorSource
from microcmm.measure import LocalProber, header, load, measure, report
from microcmm.measure.kinds import KINDS
from microcmm.measure.results import noise_floor
from microcmm.sequencer import laser_mm, session
from tests.host.measure.qifcheck import missing, schemas, validate

PROGRAM = Path(__file__).with_name("programs") / "gdt_board.toml"
ALPHA, BETA = 5e-3, 3e-3  # rad: the block's tilt about x, the step's about y
BLOCK_LO, BLOCK_HI = np.array(scene.BLOCK_LO), np.array(scene.BLOCK_HI)
STEP_LO, STEP_HI = np.array([42.0, -222.0, -40.0]), np.array([48.0, -214.0, -34.0])
RING_XY = np.array([12.0, -235.0]) + [0.012, -0.008]  # mm: its basic place, and 12, −8 µm off it
RING_DIAMETER = 8.02  # mm: MMC 8.00, so a position bonus of 0.02
LEVELS = (-42.0, -36.0)  # machine z (mm) of the bore's two rings: the program's ±3 about part −8

pytestmark = [pytest.mark.lab, pytest.mark.timeout(400)]  # a board run of 46 points


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def workpieces() -> list[dict]:
    Rb, Rs = _rot(0, ALPHA), _rot(1, BETA)
    return [{"kind": "block", "lo": BLOCK_LO.tolist(), "hi": BLOCK_HI.tolist(), "axes": Rb.T.ravel().tolist()},
            {"kind": "block", "lo": STEP_LO.tolist(), "hi": STEP_HI.tolist(), "axes": Rs.T.ravel().tolist()},
            {"kind": "ring", "centre": [*RING_XY, -40.0], "radius": RING_DIAMETER / 2, "z0": -45.0, "z1": -33.0,
             "outer": 9.0}]


def truth(program) -> dict:
    """Each characteristic's true value (mm) from the plant's geometry, in closed form: the DRF A|B|C is
    the tilted block's own corner frame; the bore's axis element is its vertical segment between the
    rings; the step's points lie on its tilted top below their targets."""
    Rb, Rs = _rot(0, ALPHA), _rot(1, BETA)
    centre = 0.5 * (BLOCK_LO + BLOCK_HI)
    origin = centre + Rb @ (BLOCK_HI - centre)  # the corner at +x, +y, top
    n_a = Rb[:, 2]
    ends = np.array([[*RING_XY, z] for z in LEVELS])
    in_part = (ends - origin) @ Rb  # the DRF's coordinates: p = Rbᵀ (x − origin)
    bore = next(f for f in program.features if f.name == "bore")
    rho = np.linalg.norm(in_part[:, :2] - bore.part_nominal["centre"][:2], axis=1)
    seg = ends[1] - ends[0]
    step = next(f for f in program.features if f.name == "step").points  # machine targets
    s_centre = 0.5 * (STEP_LO + STEP_HI)
    n_s, top = Rs[:, 2], s_centre + Rs @ np.array([0.0, 0.0, 0.5 * (STEP_HI - STEP_LO)[2]])
    on_step = step - (((step - top) @ n_s) / n_s[2])[:, None] * [0, 0, 1.0]  # straight down onto it
    return {("bore", "perpendicularity A"): float(np.linalg.norm(seg - (seg @ n_a) * n_a)),
            ("bore", "position A|B|C"): 2 * float(rho.max()),
            ("step", "parallelism A"): float(np.ptp(on_step @ n_a)),
            ("side", "perpendicularity A"): 0.0,  # a face of the block: square to its top
            ("top", "flatness"): 0.0}  # the plant's faces are planes


def with_the_twins_lasers(machine: Machine) -> Machine:
    """The machine with its design budget's laser reading the twin's own: the plant's lasers read the
    ILD 1302's 14-bit codes (one code 6.2 µm, as the host decodes them), a resolution that the design
    budget's laser (ε 0.02 µm) does not have, rectangular within ±half a code (GUM F.2.2.1)."""
    budget = machine.budgets["design"]
    code_mm = float(np.diff(laser_mm([[0] * 3, [1] * 3], machine.laser)[:, 0])[0])  # the decoder's one code
    sources = {**budget.sources, "laser_reading": ErrorSource("laser_reading", code_mm / 2, "uniform")}
    return machine.copy_with(budgets={**machine.budgets, "design": replace(budget, sources=sources)})


def test_geometric_tolerances_on_the_virtual_board_lie_within_u_of_the_plants_truth(tmp_path):
    machine = with_the_twins_lasers(Machine.load())
    program = load(PROGRAM, machine)
    # the machine as its file states it, its lasers' noise the design budget's: the evaluation is tested,
    # not the machine's own errors, whose spatial correlation U does not carry yet (issue 33)
    cfg = sim_config(machine, workpieces=workpieces(), laser_noise=0.002 * scene.SCALE["design"], time_scale=8.0,
                     pretravel=0.0)
    with VirtualBoard(cfg) as board, session(board.url, machine, "design", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), machine.probe.ball_diameter / 2,
                      error_model=(machine, DEFAULT_ESTIMATOR, "design"))
    assert all(f.missed == 0 and f.fit is not None for f in res.features), [(f.feature.name, f.error)
                                                                            for f in res.features]
    rows = {(r.feature, r.characteristic): r for r in res.rows}
    true = truth(program)
    lines = []
    for key, t in true.items():
        r = rows[key]
        lines.append(f"{key[0]} {key[1]}: {r.measured:.4f} mm, true {t:.4f}, U {r.U95:.4f}, {r.verdict}")
    print("\n" + "\n".join(lines))
    by_name = {f.feature.name: f for f in res.features}
    for key, t in true.items():
        r, f = rows[key], by_name[key[0]]
        floor = noise_floor(f.covs, KINDS[f.feature.kind].normals(f.feature.nominal, f.points)) if r.zone else 0.0
        assert r.U95 is not None and -r.U95 <= r.measured - t <= r.U95 + floor, (key, r, t, floor, lines)
    assert true[("bore", "perpendicularity A")] == pytest.approx(6 * np.sin(ALPHA), rel=1e-6)
    verdicts = {k: rows[k].verdict for k in [*true, ("bore", "diameter")]}
    assert verdicts[("bore", "perpendicularity A")] == "fail", lines  # 30 µm in a Ø 10 µm zone
    for k in (("bore", "position A|B|C"), ("step", "parallelism A"), ("side", "perpendicularity A"),
              ("top", "flatness"), ("bore", "diameter")):
        assert verdicts[k] == "pass", (k, lines)
    pos = rows[("bore", "position A|B|C")]
    # the bonus: the mating (largest inscribed) cylinder over the MMC 8.00, which the points' noise takes a
    # few µm under the true 0.02
    bonus = pos.tolerance[1] - 0.15
    assert 0.01 < bonus <= RING_DIAMETER - 8.0 + 0.001 and "mating envelope" in pos.note, pos
    res.header = header.make(program, machine, 1.8e9, 1.8e9 + 60, operator="test")
    report.write(res, machine, tmp_path, budget="prototype")
    assert "⌖ Ø0.15 Ⓜ A B C" in (tmp_path / "report.md").read_text()
    root = ET.parse(tmp_path / "results.qif").getroot()
    assert root.find(".//{*}PositionCharacteristicDefinition/{*}DatumReferenceFrameId") is not None
    if missing():
        print(f"QIF not validated: {missing()}")
        return
    r = validate(schemas(tmp_path), tmp_path / "results.qif")
    assert r.returncode == 0, r.stdout + r.stderr
