"""Whether a calibration's stated uncertainty is honest: over many simulated machines, each
calibrated from the same artefact program, the tips' true errors at held-out poses against the
covariance the calibrated machine file states for them (``estimate.tip``).

Honest means the stated 95 % region holds about 95 % of the true errors (neither padded nor too
small) and the stated volumetric σ is about the true RMS error. The true errors are taken in
each calibrated machine's own frame (:func:`simulate.tip_errors`): no artefact fixes the frame.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .. import estimate
from ..machine import Machine
from . import artefacts, io, planning, simulate, steps
from .model import predict_readings
from .parameters import apply, vector

CHI2_3DOF_95 = 7.815  # the 95 % quantile of χ² with 3 degrees of freedom


def artefact_study(machine, program, machines: int = 100, points: int = 20, noise=None, probe_mm: float = 0.3e-3,
                   first_seed: int = 1000) -> dict:
    """Calibrate ``machines`` simulated machines (seeds from ``first_seed``) from ``program`` (an
    artefact program, every sphere placed off its nominal by up to 0.3 mm) and compare, at
    ``points`` held-out tips each, the true errors with the stated covariance.

    Returns ``inside`` (the share of errors inside their stated 95 % region), ``sigma_ratio`` (stated
    volumetric σ over the true RMS error), the true RMS error per machine (µm) before and after,
    and the calibration time per machine (s).
    """
    noise = simulate.NOISE if noise is None else noise
    m2, stated, true, before, after, seconds = [], [], [], [], [], []
    grid = planning.candidates(machine, 200, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(machines):
            truth = simulate.true_theta(machine, seed=first_seed + k)
            t, _ = simulate.artefact_touches(machine, truth, program, noise, probe_mm, first_seed + k)
            t0 = time.perf_counter()
            cal = artefacts.calibrate(machine, t).calibration
            seconds.append(time.perf_counter() - t0)
            path = Path(tmp) / f"machine-{k}.toml"
            io.write_machine(apply(machine, cal.theta), path, "simulated calibration from artefacts", [],
                             steps.record(cal, {"motor": noise["motor"], "laser": noise["laser"], "probe": probe_mm}))
            calibrated = Machine.load(path)
            P = planning.candidates(machine, points, seed=first_seed + k)
            rng = np.random.default_rng(first_seed + k)
            zt, rt = predict_readings(truth, machine.motor.home, P, machine.inverse(P, check=False)[0])
            P_est, cov = estimate.tip(calibrated, zt + rng.normal(0, noise["motor"], zt.shape),
                                      rt + rng.normal(0, noise["laser"], rt.shape))
            e0, _ = simulate.tip_errors(machine, vector(machine), truth, grid)
            e1, (R, tr) = simulate.tip_errors(machine, cal.theta, truth, grid)
            err = P_est - (P @ R.T + tr)
            m2.append(np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err))
            stated.append(np.trace(cov, axis1=-2, axis2=-1))
            true.append(np.sum(err * err, axis=-1))
            before.append(np.sqrt(np.mean(np.sum(e0 * e0, axis=-1))) * 1e3)
            after.append(np.sqrt(np.mean(np.sum(e1 * e1, axis=-1))) * 1e3)
    m2, stated, true = (np.concatenate(a) for a in (m2, stated, true))
    return {"machines": machines, "points": int(m2.size), "inside": float(np.mean(m2 <= CHI2_3DOF_95)),
            "sigma_ratio": float(np.sqrt(np.mean(stated) / np.mean(true))),
            "stated_sigma_vol_um": float(np.sqrt(np.mean(stated)) * 1e3),
            "true_rms_um": float(np.sqrt(np.mean(true)) * 1e3),
            "rms_before_um": np.array(before).tolist(), "rms_after_um": np.array(after).tolist(),
            "seconds_per_calibration": float(np.mean(seconds))}


def linearity_study(machine, program, amplitudes_mm, machines: int = 8, noise=None, probe_mm: float = 0.3e-3,
                    first_seed: int = 2000) -> list[dict]:
    """What a calibration from artefacts cannot remove: the tip error over the envelope (µm RMS, frame
    taken out) of machines whose lasers have a linearity error of each amplitude (one sine period over
    the range, phases drawn), before and after the calibration, mean over ``machines``."""
    grid = planning.candidates(machine, 200, seed=0)
    out = []
    for a in amplitudes_mm:
        before, after = [], []
        for k in range(machines):
            truth = simulate.true_theta(machine, seed=first_seed + k)
            lin = (a, np.random.default_rng(first_seed + k).uniform(0, 2 * np.pi, 3))
            t, _ = simulate.artefact_touches(machine, truth, program, noise, probe_mm, first_seed + k, lin)
            cal = artefacts.calibrate(machine, t).calibration
            for theta, acc in ((vector(machine), before), (cal.theta, after)):
                e, _ = simulate.tip_errors(machine, theta, truth, grid, lin)
                acc.append(np.sqrt(np.mean(np.sum(e * e, axis=-1))) * 1e3)
        out.append({"linearity_um": a * 1e3, "rms_before_um": float(np.mean(before)),
                    "rms_after_um": float(np.mean(after))})
    return out
