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
from ..calibration import artefacts, io, kinematic, planning, simulate
from ..calibration import faults as faults_mod
from ..calibration.model import predict_readings
from ..calibration.parameters import apply, vector
from ..calibration.record import record
from ..machine import Machine

CHI2_3DOF_95 = 7.815  # the 95 % quantile of χ² with 3 degrees of freedom


def artefact_study(machine, program, machines: int = 100, points: int = 20, noise=None, probe_mm: float = 0.3e-3,
                   first_seed: int = 1000, faults_scale: float | None = None) -> dict:
    """Calibrate ``machines`` simulated machines (seeds from ``first_seed``) from ``program`` (an
    artefact program, every sphere placed off its nominal by up to 0.3 mm) and compare, at
    ``points`` held-out tips each, the true errors with the stated covariance.

    With ``faults_scale`` every machine also has its devices' faults (:func:`faults.draw`, that many
    times the machine file's sizes), in the artefact touches and the held-out readings alike.

    Returns ``inside`` (the share of errors inside their stated 95 % region), ``sigma_ratio`` (stated
    volumetric σ over the true RMS error), the true RMS error per machine (µm) before and after,
    and the calibration time per machine (s).
    """
    noise = simulate.NOISE if noise is None else noise
    residue = None if faults_scale is None else calibration_residue(machine, program, noise, probe_mm,
                                                                    scale=faults_scale)

    def calibrate(truth, f, seed):
        t, _ = simulate.artefact_touches(machine, truth, program, noise, probe_mm, seed, f)
        t0 = time.perf_counter()
        cal = artefacts.calibrate(machine, t).calibration
        return cal, record(cal, {"motor": noise["motor"], "laser": noise["laser"], "probe": probe_mm},
                                 residue), time.perf_counter() - t0

    return _study(machine, calibrate, machines, points, noise, first_seed, faults_scale)


def kinematic_study(machine, poses_mm, machines: int = 20, points: int = 20, noise=None, first_seed: int = 1000,
                    faults_scale: float | None = None) -> dict:
    """:func:`artefact_study` for the master-CMM path: each machine read at the reference poses
    ``(N, 3)`` mm (with its faults where ``faults_scale`` is given) and calibrated kinematically, its
    record stating the residue (:func:`kinematic_residue`) where the machine has faults."""
    noise = simulate.NOISE if noise is None else noise
    poses = np.asarray(poses_mm, dtype=float)
    residue = None if faults_scale is None else kinematic_residue(machine, poses, noise, scale=faults_scale)

    def calibrate(truth, f, seed):
        obs, _ = simulate.observe(machine, truth, poses, seed, noise, f)
        t0 = time.perf_counter()
        cal = kinematic.calibrate(machine, obs)
        return cal, record(cal, noise, residue), time.perf_counter() - t0

    return _study(machine, calibrate, machines, points, noise, first_seed, faults_scale)


def _study(machine, calibrate, machines: int, points: int, noise, first_seed: int, faults_scale) -> dict:
    """The coverage arithmetic: ``calibrate(θ true, faults, seed) -> (Calibration, record, seconds it
    took)`` for each machine; its file's stated covariance against the true errors at held-out tips."""
    m2, stated, true, before, after, seconds = [], [], [], [], [], []
    grid = planning.candidates(machine, 200, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(machines):
            truth = simulate.true_theta(machine, seed=first_seed + k)
            f = None if faults_scale is None else faults_mod.draw(machine, first_seed + k, faults_scale)
            cal, rec, dt = calibrate(truth, f, first_seed + k)
            seconds.append(dt)
            path = Path(tmp) / f"machine-{k}.toml"
            io.write_machine(apply(machine, cal.theta), path, "simulated calibration", [], rec)
            calibrated = Machine.load(path)
            P = planning.candidates(machine, points, seed=first_seed + k)
            rng = np.random.default_rng(first_seed + k)
            zt, rt = predict_readings(truth, machine.motor.home, P, machine.inverse(P, check=False)[0])
            if f is not None:
                zt, rt = f.readings(machine, zt, rt, rng)
            P_est, cov = estimate.tip(calibrated, zt + rng.normal(0, noise["motor"], zt.shape),
                                      rt + rng.normal(0, noise["laser"], rt.shape))
            e0, _ = simulate.tip_errors(machine, vector(machine), truth, grid, f)
            e1, (R, tr) = simulate.tip_errors(machine, cal.theta, truth, grid, f)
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


def _tips(machine, estimator: str):
    """The tips ``(N, 3)`` mm that ``estimator`` reports from readings ``z, r (N, 3)`` mm reached in
    directions ``d (N, 3)`` on the machine under θ (the budget's weights), as :func:`simulate.tip_errors`
    takes them."""
    return lambda theta, z, r, d: estimate.tip(apply(machine, theta), z, r, estimator, with_covariance=False,
                                               direction=d)[0]


def _calibrated_errors(machine, program, truth, faults, noise, probe_mm: float, seed: int, grid, estimator: str,
                       maps: bool = False):
    """One simulated machine (θ ``truth``, its ``faults``) calibrated from ``program`` (``maps``: with the
    stages' maps): ``(touches, ArtefactCalibration, tip errors (N, 3) mm over ``grid``, frame taken out)``."""
    t, _ = simulate.artefact_touches(machine, truth, program, noise, probe_mm, seed, faults)
    fit = artefacts.calibrate(machine, t, maps=maps)
    e, _ = simulate.tip_errors(machine, fit.calibration.theta, truth, grid, faults, tips=_tips(machine, estimator))
    return t, fit, e


def device_noise(machine) -> dict:
    """The readings' noise (σ, mm) as the devices' data give it: a motor's repeatability (2σ) with its
    microstep's quantisation, a laser's resolution read as ±3σ (the plant's noise)."""
    return {"motor": float(np.hypot(machine.motor.repeatability / 2, machine.motor.microstep / np.sqrt(12))),
            "laser": machine.laser.resolution / 3}


def fault_study(machine, program, machines: int = 8, noise=None, probe_mm: float = 0.3e-3, scale: float = 1.0,
                first_seed: int = 2000, estimator: str = estimate.DEFAULT_ESTIMATOR) -> dict:
    """What a calibration from artefacts cannot remove: the tip error over the envelope (µm RMS, frame
    taken out, tips by ``estimator``) of machines as built (geometry and every device fault of
    :mod:`faults`, ``scale`` times the machine file's sizes, the readings' ``noise``: default
    :func:`device_noise`, as stated to the calibration too), before and after calibrating each from
    ``program``; and after, with one source at a time (its share) and with every source but each
    (what removing it would give). Means over ``machines``."""
    noise = device_noise(machine) if noise is None else noise
    grid = planning.candidates(machine, 200, seed=0)
    cases = {"all": faults_mod.SOURCES, "none": (), **{f"only {s}": (s,) for s in faults_mod.SOURCES},
             **{f"without {s}": tuple(x for x in faults_mod.SOURCES if x != s) for s in faults_mod.SOURCES}}
    out = {k: [] for k in cases}
    before = []
    for k in range(machines):
        truth = simulate.true_theta(machine, seed=first_seed + k)
        drawn = faults_mod.draw(machine, first_seed + k, scale)
        for name, sources in cases.items():
            f = drawn.only(*sources)
            _, _, e = _calibrated_errors(machine, program, truth, f, noise, probe_mm, first_seed + k, grid, estimator)
            out[name].append(np.sqrt(np.mean(np.sum(e * e, axis=-1))) * 1e3)
            if name == "all":
                e0, _ = simulate.tip_errors(machine, vector(machine), truth, grid, f, tips=_tips(machine, estimator))
                before.append(np.sqrt(np.mean(np.sum(e0 * e0, axis=-1))) * 1e3)
    return {"machines": machines, "scale": scale, "noise_mm": noise, "rms_before_um": float(np.mean(before)),
            "rms_after_um": {k: float(np.mean(v)) for k, v in out.items()}}


# the sources simulated readings carry (a joint's run-out moves the pivots: the plant's alone)
RESIDUE_GROUPS = {"motors": ("position_error", "backlash", "repeatability"), "lasers": ("linearity",)}


def calibration_residue(machine, program, noise, probe_mm: float = 0.3e-3, machines: int = 3, first_seed: int = 7000,
                        estimator: str = estimate.DEFAULT_ESTIMATOR, scale: float = 1.0, maps: bool = False) -> dict:
    """What a calibration from ``program`` leaves of the devices' faults, by simulating it (a Type B
    evaluation from the machine file's device data): ``machines`` machines as built, each calibrated
    with and without its faults; the tip error over the envelope that the faults add, per axis
    (``sigma_mm``, the root of the difference of mean squares over three axes), and by group of
    sources (µm, same measure), and what they add to the effective ball's diameter
    (``ball_diameter_sigma_mm``). The readings' ``noise`` (σ mm) as the calibration states it; ``maps``:
    the calibration maps the stages, as the one simulated does."""
    grid = planning.candidates(machine, 200, seed=0)

    def calibrated(truth, f, seed):
        t, fit, e = _calibrated_errors(machine, program, truth, f, noise, probe_mm, seed, grid, estimator, maps)
        return e, 2 * (fit.ball_radius - t.ball_radius_mm), fit.calibration.chi2_dof

    return _residue(machine, calibrated, machines, first_seed, scale)


def kinematic_residue(machine, poses_mm, noise, machines: int = 3, first_seed: int = 7000,
                      estimator: str = estimate.DEFAULT_ESTIMATOR, scale: float = 1.0) -> dict:
    """:func:`calibration_residue` for a kinematic calibration from a reference instrument's poses
    ``(N, 3)`` mm (a master CMM): the same machines, each read at those poses with and without its
    faults, calibrated, its tip error over the envelope (no ball: ``ball_diameter_sigma_mm`` is 0)."""
    grid = planning.candidates(machine, 200, seed=0)

    def calibrated(truth, f, seed):
        obs, _ = simulate.observe(machine, truth, np.asarray(poses_mm, dtype=float), seed, noise, f)
        cal = kinematic.calibrate(machine, obs)
        e, _ = simulate.tip_errors(machine, cal.theta, truth, grid, f, tips=_tips(machine, estimator))
        return e, 0.0, cal.chi2_dof

    return _residue(machine, calibrated, machines, first_seed, scale)


def _residue(machine, calibrated, machines: int, first_seed: int, scale: float) -> dict:
    """The residue's arithmetic: ``calibrated(θ true, faults, seed) -> (tip errors (N, 3) mm, ball
    diameter error mm, χ²/dof)`` with no faults, all, and each group, over ``machines`` machines.
    ``chi2_per_dof``: what the fit's χ²/dof is with every fault (they misfit beyond the noise)."""
    ms = {g: [] for g in ("none", "all", *RESIDUE_GROUPS)}
    ball = {"none": [], "all": []}  # squared errors (mm²) of the effective ball's diameter
    chi2 = []
    for k in range(machines):
        truth = simulate.true_theta(machine, seed=first_seed + k)
        drawn = faults_mod.draw(machine, first_seed + k, scale)
        for g, sources in {"none": (), "all": faults_mod.SOURCES, **RESIDUE_GROUPS}.items():
            e, d_ball, chi2_dof = calibrated(truth, drawn.only(*sources), first_seed + k)
            ms[g].append(np.mean(np.sum(e * e, axis=-1)))
            if g in ball:
                ball[g].append(d_ball ** 2)
            if g == "all":
                chi2.append(chi2_dof)
    base = np.mean(ms["none"])
    added = {g: float(np.sqrt(max(np.mean(v) - base, 0.0) / 3)) for g, v in ms.items() if g != "none"}
    return {"sigma_mm": added["all"], "by_group_um": {g: 1e3 * added[g] for g in RESIDUE_GROUPS},
            "ball_diameter_sigma_mm": float(np.sqrt(max(np.mean(ball["all"]) - np.mean(ball["none"]), 0.0))),
            "chi2_per_dof": float(np.mean(chi2)), "machines": machines}
