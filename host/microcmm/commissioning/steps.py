"""The calibration steps as a lab runs them: read the input file, identify, and (given ``out``)
write the calibrated machine file with its record (values, covariance, provenance).

Each step returns a JSON-ready dict (what the CLI prints); an input the identification cannot
use is refused with the file's name (:class:`~microcmm.errors.MicroCMMError`).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..calibration import artefacts, identify, io, kinematic, planning, simulate
from ..calibration.parameters import NAMES, UNITS, apply, vector
from ..calibration.record import diagonal_record, expected_chi2, has_device_faults, noise_warnings, record
from ..errors import MicroCMMError
from ..machine import Machine, Readings
from ..measure.header import iso_utc
from . import coverage

PIVOT_FIELDS = ("g", "m", "h", "n", "motor_offset", "motor_scale")
UM = 1e3


@contextmanager
def _named(path):
    """An input the identification refuses (ValueError, ArithmeticError) is named by its file."""
    try:
        yield
    except MicroCMMError:
        raise
    except (ValueError, ArithmeticError) as exc:
        raise MicroCMMError(f"{path}: {exc}") from exc


def pivots(machine, path, out=None) -> dict:
    """Pivot paths and motor offset/scale from master-CMM ball centres (thesis 6.2.2)."""
    data = io.read_balls(path)
    if sorted(data) != [0, 1, 2]:
        raise MicroCMMError(f"{path}: needs ball centres for legs a, b and c")
    paths = {}
    for leg, (motor, balls) in data.items():
        with _named(f"{path}: leg {'abc'[leg]}"):
            paths[leg] = identify.pivot_path(motor, balls, machine.motor.home)
    result = {"legs": {"abc"[leg]: {"g_mm": pp.g, "h": pp.h, "m_mm": pp.m, "n": pp.n, "sigma": pp.sigma,
                                    "residual_sigma_mm": list(pp.residual_sigma), "motor_offset_mm": pp.motor_offset,
                                    "motor_scale": pp.motor_scale, "motor_sigma": pp.motor_sigma}
                       for leg, pp in sorted(paths.items())}}
    if out:
        o = np.array([[paths[k].g, paths[k].m, 0.0] for k in range(3)])
        s = np.array([[paths[k].h, paths[k].n, 1.0] for k in range(3)])
        rd = Readings(tuple(paths[k].motor_scale for k in range(3)), tuple(paths[k].motor_offset for k in range(3)),
                      machine.readings.laser_scale, machine.readings.laser_offset)
        new = machine.copy_with(origin=o, slope=s, readings=rd)
        names = [f"{p} {'abc'[k]}" for p in PIVOT_FIELDS for k in range(3)]
        values = [getattr(paths[k], p) for p in PIVOT_FIELDS for k in range(3)]
        sigma = [paths[k].sigma[p] if p in paths[k].sigma else paths[k].motor_sigma[p]
                 for p in PIVOT_FIELDS for k in range(3)]
        result["written"] = io.write_machine(new, out, "pivot paths from ball centres (thesis 6.2.2)", [path],
                                             diagonal_record(names, values, sigma))
    return result


def dead_distances(machine, path, out=None) -> dict:
    """Dead distances from reference tips and their laser readings (thesis 6.2.4)."""
    _, _, r_read, P = io.read_poses(path)
    with _named(path):
        res = identify.dead_distances(machine, P, r_read)
    result = {"dead_distance_mm": res["dead_distance"].tolist(), "sigma_single_mm": res["sigma_single"].tolist(),
              "sigma_mean_mm": res["sigma_mean"].tolist(), "poses": len(P)}
    if out:
        new = machine.copy_with(dead_distance=res["dead_distance"])
        result["written"] = io.write_machine(new, out, "dead distances from reference tips (thesis 6.2.4)", [path],
                                             diagonal_record([f"dead_distance {k}" for k in "abc"],
                                                             res["dead_distance"], res["sigma_mean"]))
    return result


def angles(machine, path, out=None) -> dict:
    """Angles between the legs from points measured along them (thesis 6.2.3)."""
    legs = io.read_leg_points(path)
    with _named(path):
        res = identify.leg_angles(legs)
    result = {"angles_deg": np.degrees(res["beta"]).tolist(), "sigma_deg": np.degrees(res["sigma"]).tolist()}
    if out:
        new = machine.copy_with(beta=res["beta"])
        result["written"] = io.write_machine(new, out, "angles between legs from line fits (thesis 6.2.3)", [path],
                                             diagonal_record([f"beta {k}" for k in ("ab", "bc", "ca")],
                                                             res["beta"], res["sigma"]))
    return result


def _rms_um(residuals) -> dict:
    return {"motor": float(np.sqrt(np.mean(residuals[:, :3] ** 2)) * UM),
            "laser": float(np.sqrt(np.mean(residuals[:, 3:] ** 2)) * UM)}


def kinematic_fit(machine, path, sigma_motor=None, sigma_laser=None, sigma_ref=None, out=None) -> dict:
    """Every parameter at once (Levenberg–Marquardt) from reference poses; reading noise σ in mm
    (None: the simulated machine's, :data:`simulate.NOISE`)."""
    noise = {"motor": sigma_motor, "laser": sigma_laser, "ref": sigma_ref}
    noise = {k: simulate.NOISE[k] if v is None else v for k, v in noise.items()}
    ids, z, r_read, P = io.read_poses(path)
    with _named(path):
        obs = kinematic.Observations(z, r_read, P, noise["motor"], noise["laser"], noise["ref"], ids)
        cal = kinematic.calibrate(machine, obs)
    result = {
        "poses": obs.n, "chi2_per_dof": cal.chi2_dof, "condition": cal.condition,
        "noise_mm": noise,
        "residual_rms_before_um": _rms_um(cal.residuals_before), "residual_rms_after_um": _rms_um(cal.residuals_after),
        "parameters": _parameters(cal),
        "not_identifiable": cal.not_identifiable(),
        "max_abs_correlation": float(np.max(np.abs(cal.correlations - np.eye(len(cal.keep))))),
    }
    residue = None
    if has_device_faults(machine):  # a Type B term, as for artefacts: the calibration simulated at these poses
        residue = coverage.kinematic_residue(machine, P, noise)
        result["residue"] = residue
    result["warnings"] = noise_warnings(cal.chi2_dof, 6 * obs.n - len(cal.keep), noise, expected_chi2(residue))
    if out:
        result["written"] = io.write_machine(apply(machine, cal.theta), out, "kinematic calibration "
                                             "(Levenberg–Marquardt)", [path], record(cal, noise, residue))
    return result


def _parameters(cal) -> list[dict]:
    return [{"name": NAMES[k], "unit": UNITS[k], "before": float(cal.theta0[k]), "after": float(cal.theta[k]),
             "sigma": float(s)} for k, s in zip(cal.keep, cal.sigma, strict=True)]


def artefact_fit(machine, res, sigma_motor=None, sigma_laser=None, sigma_probe=None, out=None, maps=False) -> dict:
    """Every parameter the artefacts and the redundancy identify (``maps``: the devices' maps and backlash
    too, as :func:`artefacts.calibrate` takes it; "auto": as many as the data carry),
    from a run ``res`` of an artefact program (:func:`artefacts.check`), and the effective ball; noise σ
    in mm (None: the devices' own,
    :func:`coverage.device_noise` of the machine file, the noise a virtual board of that file makes by
    default: a touch reads single laser frames; :func:`artefacts.probe_sigma` of its probe)."""
    devices = coverage.device_noise(machine)
    noise = {"motor": devices["motor"] if sigma_motor is None else sigma_motor,
             "laser": devices["laser"] if sigma_laser is None else sigma_laser,
             "probe": artefacts.probe_sigma(machine.probe) if sigma_probe is None else sigma_probe}
    source = res.program.source
    with _named(source):
        t = artefacts.touches(res, machine, noise["motor"], noise["laser"], noise["probe"])
        fit = artefacts.calibrate(machine, t, maps=maps)
    cal = fit.calibration
    spheres = [{"name": n, "centre_mm": fit.centres[k].tolist(), "diameter_mm": 2 * fit.radii[k],
                "U_mm": 4 * fit.radii_sigma[k], "form_mm": float(fit.form_mm[k]),
                "touches": int(np.sum(t.sphere == k)), "certified_diameter_mm": None if d is None else d[0]}
               for k, (n, d) in enumerate(zip(t.names, t.diameters, strict=True))]
    lengths = [{"between": [t.names[i], t.names[j]], "certified_mm": L,
                "measured_mm": float(np.linalg.norm(fit.centres[i] - fit.centres[j]))} for i, j, L, _ in t.lengths]
    result = {"touches": t.n, "spheres": spheres, "lengths": lengths, "chi2_per_dof": cal.chi2_dof, "dof": fit.dof,
              "condition": cal.condition, "noise_mm": noise, "residual_rms_before_um": _rms_um(cal.residuals_before),
              "residual_rms_after_um": _rms_um(cal.residuals_after), "touch_rms_um": fit.touch_rms_um,
              "parameters": _parameters(cal), "not_identifiable": cal.not_identifiable(),
              "ball_diameter_mm": 2 * fit.ball_radius, "ball_U_mm": 4 * fit.ball_sigma}
    if fit.maps is not None:
        result["maps"] = fit.maps
    residue = None
    if has_device_faults(machine):  # a Type B term: the calibration simulated with the devices' data
        residue = coverage.calibration_residue(machine, res.program, noise, noise["probe"], maps=maps)
        result["residue"] = residue
        result["ball_U_mm"] = 2 * float(np.hypot(result["ball_U_mm"] / 2, residue["ball_diameter_sigma_mm"]))
    result["warnings"] = noise_warnings(cal.chi2_dof, fit.dof, noise, expected_chi2(residue))
    if out:
        carried = fit.maps["terms"] if fit.maps is not None else list(artefacts.map_groups(maps))
        method = "kinematic calibration from artefacts" + (f", mapped: {', '.join(carried)}" if carried else "")
        written = io.write_machine(apply(machine, cal.theta), out, method, [source],
                                   record(cal, noise, residue))
        ref = next(s for s in spheres if s["certified_diameter_mm"] is not None)
        result["written"] = io.write_probe(Machine.load(written), written, {
            "effective_ball_diameter_mm": result["ball_diameter_mm"], "U_mm": result["ball_U_mm"],
            "date": iso_utc(time.time()), "sphere": ref["name"], "certified_diameter_mm": ref["certified_diameter_mm"],
            "measured_diameter_mm": ref["diameter_mm"], "probing_form_mm": ref["form_mm"], "points": ref["touches"],
            "program_sha256": res.program.sha256})
    return result


def plan(machine, poses: int, out=None, sigma_motor=None, sigma_laser=None, sigma_ref=None) -> dict:
    """Reference poses that identify every parameter, with the accuracy they would give at the reading
    noise σ (mm; None: the simulated machine's, :data:`simulate.NOISE`)."""
    noise = {k: simulate.NOISE[k] if v is None else v
             for k, v in {"motor": sigma_motor, "laser": sigma_laser, "ref": sigma_ref}.items()}
    with _named(f"--poses {poses}"):
        pl = planning.plan(machine, poses, noise["motor"], noise["laser"], noise["ref"])
    result = {"poses_mm": pl["poses_mm"].tolist(), "identifiable": pl["keep"], "noise_mm": noise,
              "not_identifiable": pl["not_identifiable"], "indices": pl["indices"], "predicted": pl["predicted"]}
    if out:
        io.write_rows(out, ("x_mm", "y_mm", "z_mm"), pl["poses_mm"].tolist())
        result["written"] = str(out)
    return result


def synthetic_inputs(machine, out, seed: int = 0) -> dict:
    """Every step's input from a perturbed 'true' machine (seeded), written into the folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    theta = simulate.true_theta(machine, seed)
    io.write_machine(apply(machine, theta), out / "true_machine.toml", "synthetic true machine", [])
    balls = simulate.ball_centres(machine, theta, np.linspace(180, 420, 6), seed=seed + 1)
    io.write_rows(out / "balls.csv", io.BALLS, [["abc"[leg], float(mz), s, *map(float, b)]
                                                for leg, (mzs, bs) in balls.items()
                                                for mz, bb in zip(mzs, bs, strict=True)
                                                for s, b in enumerate(bb)])
    legs = simulate.leg_points(machine, theta, machine.envelope_centre, seed=seed + 2)
    io.write_rows(out / "legs.csv", io.LEG_POINTS, [["abc"[k], *map(float, p)] for k in range(3) for p in legs[k]])
    for name, P in (("tips.csv", planning.candidates(machine, 10, seed=seed + 3)),
                    ("poses.csv", planning.plan(machine, 30)["poses_mm"])):
        obs, _ = simulate.observe(machine, theta, P, seed=seed + 4)
        io.write_poses(out / name, [str(k) for k in range(obs.n)], obs.z_read, obs.r_read, obs.P_ref)
    return {"folder": str(out), "files": sorted(p.name for p in out.iterdir()),
            "true_parameters": dict(zip(NAMES, theta.tolist(), strict=True)),
            "nominal_parameters": dict(zip(NAMES, vector(machine).tolist(), strict=True))}
