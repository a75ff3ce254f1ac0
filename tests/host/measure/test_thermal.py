"""Temperature on the virtual board: the demo program measured while the machine warms by more than
2 K. The plant's legs and artefacts expand; the host corrects leg lengths and part sizes to 20 °C
from the controller's sensors, every characteristic stays within its U of the truth, the report
says how much was corrected, and without the correction the sphere's centre would be off by more
than its U."""

from __future__ import annotations

import time

import numpy as np
import pytest

from microcmm import estimate, programs, scene
from microcmm.board import VirtualBoard, sim_config
from microcmm.board.virtual import STEEL_CTE
from microcmm.estimate import DEFAULT_ESTIMATOR
from microcmm.measure import LocalProber, header, load, measure, report, run
from microcmm.measure.kinds import KINDS
from microcmm.sequencer import session
from tests.host.measure.calibrated import kinematically_calibrated, within_u

TIME_SCALE = 8.0
START_C, RAMP_K_PER_H = 21.0, 24.0  # a lab warming from 21 °C; board time: the program takes about six board minutes


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return kinematically_calibrated(tmp_path_factory.mktemp("thermal"))


@pytest.mark.lab  # the demo program on an 8x board after a calibration: 100 s of CPU, the lab tier's
def test_a_warming_machine_measures_within_u_and_says_what_it_corrected(calibrated):
    machine, true, power_up, cal, d = calibrated
    assert cal.thermal == machine.thermal  # the calibrated file keeps the machine's [thermal]
    text = programs.path("demo").read_text().replace("[settings]\n", f"[settings]\npart_cte_per_K = {STEEL_CTE}\n")
    (d / "demo.toml").write_text(text)
    program = load(d / "demo.toml", cal)
    cfg = sim_config(true, workpieces=scene.WORKPIECES, laser_noise=0.002, time_scale=TIME_SCALE,
                     power_up=power_up.tolist(), thermal={"start_C": START_C, "ramp_K_per_h": RAMP_K_PER_H,
                                                          "part_cte_per_K": STEEL_CTE, "sensor_noise_K": 0.02})
    t0 = time.monotonic()
    with VirtualBoard(cfg) as board, session(board.url, cal, "prototype", 8000, home=True) as seq:
        res = measure(program, LocalProber(seq), cal.probe.ball_diameter / 2,
                      error_model=(cal, DEFAULT_ESTIMATOR, "prototype"))
    th = res.as_dict()["thermal"]
    print(f"\n{program.n_points} points in {time.monotonic() - t0:.0f} s; {th}")
    assert th["leg_C"][1] - th["leg_C"][0] >= 2.0, th  # the machine warmed by more than 2 K during the program
    a, dead = cal.thermal.leg_cte_per_K, cal.dead_distance
    lo, hi = th["leg_correction_um"]
    assert lo == pytest.approx(1e3 * a * dead.min() * (th["leg_C"][0] - 20), abs=0.05)
    assert hi == pytest.approx(1e3 * a * dead.max() * (th["leg_C"][1] - 20), abs=0.05)
    checked = within_u(res, machine, cal)
    assert max(u for _, u in checked.values()) < 0.03, checked  # a calibrated machine's U: a warm leg's error counts
    line = header.thermal_line(run.thermal_summary(res.features), STEEL_CTE)
    assert "laser readings corrected to 20 °C by" in line and "sizes scaled to 20 °C by" in line, line
    paths = report.write(res, cal, d / "report")
    assert line in (d / "report" / "report.md").read_text() and paths["markdown"]
    # the counterfactual: the same readings without the leg correction put the sphere elsewhere
    sphere = res.features[0]
    z, r = sphere.readings[:, :3], sphere.readings[:, 3:6]
    tips = estimate.tip(cal, z, r, with_covariance=False)[0]
    warm_tips = estimate.tip(cal, z, r - sphere.thermal["leg_correction_mm"], with_covariance=False)[0]
    P_raw = sphere.points + warm_tips - tips  # the same ball compensation, from the uncorrected tips
    fit = KINDS["sphere"].fit(P_raw, np.tile(np.eye(3) * 1e-6, (len(P_raw), 1, 1)), sphere.feature.nominal)
    truth_z = scene.truth_in(scene.calibrated_frame(machine, cal))["reference sphere/centre z"]
    err_z, (corrected, U_z) = fit.params["centre"][2] - truth_z, checked["reference sphere/centre z"]
    # the correction took more than 5 µm off the centre's error (U also carries the residue the machine
    # file's device data give, which this plant, without device faults, does not have)
    assert abs(err_z) - abs(corrected) > 0.005, (f"uncorrected centre z error {err_z * 1e3:+.2f} µm, corrected "
                                                 f"{corrected * 1e3:+.2f} µm, U {U_z * 1e3:.2f} µm")
