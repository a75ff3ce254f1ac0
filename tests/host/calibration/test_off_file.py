"""Artefact calibration of a machine as built, not only one near its file (issues 29 and 33).

Before, a machine whose pivot paths and dead distances were 0.5–1 mm off its file and whose motor
scales were 0.2–0.3 % off aborted after 3 touches ("probe trigger outside an armed move"): every
move's first segment jumped the tip by the model error. The shipped artefact program on the virtual
board carrying such a machine now runs to its last touch, and the calibrated file puts the tip within
a few µm of the true machine's over the envelope (after the rigid motion the artefacts leave free)."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm import Machine, programs, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.calibration.parameters import NAMES, apply, vector
from microcmm.cli import main
from tests.conftest import envelope_points


def off_file(machine, off_mm: float, scale_off: float, seed: int):
    """``machine`` with its pivot paths and dead distances off by ``off_mm`` × 0.5…1 and its motor
    scales by ``scale_off`` × 0.6…1, each with a random sign."""
    rng = np.random.default_rng(seed)
    theta = vector(machine)
    for k, name in enumerate(NAMES):
        group = name.split()[0]
        if group in ("g", "m", "dead_distance"):
            theta[k] += rng.choice([-1, 1]) * rng.uniform(0.5, 1.0) * off_mm
        elif group == "motor_scale":
            theta[k] *= 1 + rng.choice([-1, 1]) * rng.uniform(0.6, 1.0) * scale_off
    return apply(machine, theta)


def tip_rms_um(true, model, nominal) -> float:
    """RMS (µm) over 400 envelope tips of where ``model`` puts the tip for the true machine's motor
    readings, after the best rigid motion between the two sets."""
    r = true.motor_reading(true.inverse(envelope_points(nominal, 400, seed=2), check=False)[0])
    a, b = (m.forward(m.pivot_height(r), check=False)[0] for m in (true, model))
    a, b = a - a.mean(0), b - b.mean(0)
    U, _, Vt = np.linalg.svd(b.T @ a)
    R = (U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt).T
    return float(np.sqrt(np.mean(np.sum((a - b @ R.T) ** 2, axis=1))) * 1e3)


@pytest.mark.lab  # the whole artefact program on the virtual board: about three minutes each
@pytest.mark.timeout(600)
@pytest.mark.parametrize("off_mm, scale_off, seed", [(0.45, 0.0025, 1), (1.0, 0.003, 2)], ids=["0.5mm", "1mm"])
def test_a_machine_off_its_file_calibrates_from_artefacts_to_the_end(tmp_path, capsys, off_mm, scale_off, seed):
    nominal = Machine.load()
    true = off_file(nominal, off_mm, scale_off, seed)
    cfg = sim_config(true, workpieces=scene.ARTEFACT_WORKPIECES, time_scale=5.0)
    out = tmp_path / "calibrated.toml"
    with VirtualBoard(cfg) as board:
        # a 2.5 s dead-man of board time is 0.5 s of real time at 5x (the shipped 500 ms would be 100 ms)
        rc = main(["calibrate", "artefacts", str(programs.path("artefacts")), "--board", board.url, "--home",
                   "--deadman-ms", "2500", "--journal", str(tmp_path / "j.db"), "--out", str(out), "--json"])
    said = capsys.readouterr()
    assert rc == 0, said.err[-2000:]
    before, after = tip_rms_um(true, nominal, nominal), tip_rms_um(true, Machine.load(out), nominal)
    print(f"\n{off_mm} mm / {scale_off:.2%} off: the file {before:.1f} µm RMS from the true machine, the calibrated "
          f"file {after:.2f} µm (400 tips, after the best rigid motion)")
    assert before > 30, before  # the machine is really off its file
    assert after < 6.0, f"calibrated to {after:.2f} µm RMS"
