"""``microcmm calibrate``: the thesis's identification and the full kinematic calibration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.table import Table

from ..calibration import identify, io, kinematic, planning, simulate
from ..calibration.parameters import NAMES, UNITS, apply, vector
from ..errors import MicroCMMError
from ..machine import Machine, Readings
from .output import console


def register(sub) -> None:
    from . import add_common

    p = sub.add_parser("calibrate", help="parameter identification and kinematic calibration")
    csub = p.add_subparsers(dest="calibrate_command", required=True, metavar="STEP")

    q = csub.add_parser("pivots", help="pivot paths from master-CMM ball centres (thesis 6.2.2)")
    q.add_argument("file", help="CSV: " + ",".join(io.BALLS))
    q.add_argument("--out", help="write the machine with the identified paths here")
    add_common(q)
    q.set_defaults(run=run_pivots, render=render_pivots)

    q = csub.add_parser("dead-distances", help="dead distances from reference tips (thesis 6.2.4)")
    q.add_argument("file", help="CSV: " + ",".join(io.POSES))
    q.add_argument("--out")
    add_common(q)
    q.set_defaults(run=run_dead, render=render_dead)

    q = csub.add_parser("angles", help="angles between legs from points along them (thesis 6.2.3)")
    q.add_argument("file", help="CSV: " + ",".join(io.LEG_POINTS))
    q.add_argument("--out")
    add_common(q)
    q.set_defaults(run=run_angles, render=render_angles)

    q = csub.add_parser("kinematic", help="all parameters at once by Levenberg–Marquardt from reference poses")
    q.add_argument("file", help="CSV: " + ",".join(io.POSES))
    q.add_argument("--sigma-motor", type=float, default=simulate.NOISE["motor"], help="mm (default %(default)s)")
    q.add_argument("--sigma-laser", type=float, default=simulate.NOISE["laser"], help="mm (default %(default)s)")
    q.add_argument("--sigma-ref", type=float, default=simulate.NOISE["ref"], help="mm (default %(default)s)")
    q.add_argument("--out")
    add_common(q)
    q.set_defaults(run=run_kinematic, render=render_kinematic)

    q = csub.add_parser("plan", help="propose reference poses that identify every parameter")
    q.add_argument("--poses", type=int, default=30)
    q.add_argument("--out", help="write the poses as CSV (x_mm, y_mm, z_mm)")
    add_common(q)
    q.set_defaults(run=run_plan, render=render_plan)

    q = csub.add_parser("simulate", help="synthetic inputs from a perturbed 'true' machine, to try the steps")
    q.add_argument("--out", default="out/calibration")
    q.add_argument("--seed", type=int, default=0)
    add_common(q)
    q.set_defaults(run=run_simulate, render=render_simulate)


def _diag_calibration(names, values, sigma) -> dict:
    return {"parameters": list(names), "units": [UNITS[NAMES.index(n)] for n in names],
            "values": [float(v) for v in values], "covariance": np.diag(np.square(sigma)).tolist()}


def run_pivots(args) -> dict:
    m = Machine.load(args.machine)
    data = io.read_balls(args.file)
    if sorted(data) != [0, 1, 2]:
        raise MicroCMMError(f"{args.file}: needs ball centres for legs a, b and c")
    paths = {}
    try:
        for leg, (motor, balls) in data.items():
            paths[leg] = identify.pivot_path(motor, balls, m.motor.home)
    except ValueError as exc:
        raise MicroCMMError(f"{args.file}: leg {'abc'[leg]}: {exc}") from exc
    out = {"legs": {}}
    for leg, pp in sorted(paths.items()):
        out["legs"]["abc"[leg]] = {"g_mm": pp.g, "h": pp.h, "m_mm": pp.m, "n": pp.n, "sigma": pp.sigma,
                                   "residual_sigma_mm": list(pp.residual_sigma), "motor_offset_mm": pp.motor_offset,
                                   "motor_scale": pp.motor_scale, "motor_sigma": pp.motor_sigma}
    if args.out:
        o = np.array([[paths[k].g, paths[k].m, 0.0] for k in range(3)])
        s = np.array([[paths[k].h, paths[k].n, 1.0] for k in range(3)])
        rd = Readings(tuple(paths[k].motor_scale for k in range(3)), tuple(paths[k].motor_offset for k in range(3)),
                      m.readings.laser_scale, m.readings.laser_offset)
        new = m.copy_with(origin=o, slope=s, readings=rd)
        names = [f"{p} {'abc'[k]}" for p in ("g", "m", "h", "n", "motor_offset", "motor_scale") for k in range(3)]
        vals = [getattr(paths[k], p) for p in ("g", "m", "h", "n", "motor_offset", "motor_scale") for k in range(3)]
        sig = [paths[k].sigma[p] if p in paths[k].sigma else paths[k].motor_sigma[p]
               for p in ("g", "m", "h", "n", "motor_offset", "motor_scale") for k in range(3)]
        out["written"] = io.write_machine(new, args.out, "pivot paths from ball centres (thesis 6.2.2)",
                                          [args.file], _diag_calibration(names, vals, sig))
    return out


def render_pivots(r: dict) -> None:
    c = console()
    t = Table("leg", "g mm", "h", "m mm", "n", "residual σ x, y µm", "motor offset µm", "motor scale")
    for leg, v in r["legs"].items():
        s = v["sigma"]
        t.add_row(leg, f"{v['g_mm']:.4f} ± {s['g']:.4f}", f"{v['h']:.6f} ± {s['h']:.6f}",
                  f"{v['m_mm']:.4f} ± {s['m']:.4f}", f"{v['n']:.6f} ± {s['n']:.6f}",
                  ", ".join(f"{1e3 * x:.1f}" for x in v["residual_sigma_mm"]),
                  f"{1e3 * v['motor_offset_mm']:.1f} ± {1e3 * v['motor_sigma']['motor_offset']:.1f}",
                  f"{v['motor_scale']:.6f} ± {v['motor_sigma']['motor_scale']:.6f}")
    c.print(t)
    if "written" in r:
        c.print(f"wrote {r['written']}")


def run_dead(args) -> dict:
    m = Machine.load(args.machine)
    _, _, r_read, P = io.read_poses(args.file)
    res = identify.dead_distances(m, P, r_read)
    out = {"dead_distance_mm": res["dead_distance"].tolist(), "sigma_single_mm": res["sigma_single"].tolist(),
           "sigma_mean_mm": res["sigma_mean"].tolist(), "poses": len(P)}
    if args.out:
        new = m.copy_with(dead_distance=res["dead_distance"])
        out["written"] = io.write_machine(new, args.out, "dead distances from reference tips (thesis 6.2.4)",
                                          [args.file], _diag_calibration(
                                              [f"dead_distance {k}" for k in "abc"], res["dead_distance"],
                                              res["sigma_mean"]))
    return out


def render_dead(r: dict) -> None:
    c = console()
    t = Table("leg", "dead distance mm", "σ one pose µm", "σ of the mean µm")
    for k in range(3):
        t.add_row("abc"[k], f"{r['dead_distance_mm'][k]:.4f}", f"{1e3 * r['sigma_single_mm'][k]:.1f}",
                  f"{1e3 * r['sigma_mean_mm'][k]:.1f}")
    c.print(t)
    c.print(f"from {r['poses']} reference tips")
    if "written" in r:
        c.print(f"wrote {r['written']}")


def run_angles(args) -> dict:
    m = Machine.load(args.machine)
    res = identify.leg_angles(io.read_leg_points(args.file))
    out = {"angles_deg": np.degrees(res["beta"]).tolist(), "sigma_deg": np.degrees(res["sigma"]).tolist()}
    if args.out:
        new = m.copy_with(beta=res["beta"])
        out["written"] = io.write_machine(new, args.out, "angles between legs from line fits (thesis 6.2.3)",
                                          [args.file], _diag_calibration([f"beta {k}" for k in ("ab", "bc", "ca")],
                                                                         res["beta"], res["sigma"]))
    return out


def render_angles(r: dict) -> None:
    c = console()
    t = Table("pair", "angle °", "σ °")
    for k, pair in enumerate(("ab", "bc", "ca")):
        t.add_row(pair, f"{r['angles_deg'][k]:.4f}", f"{r['sigma_deg'][k]:.4f}")
    c.print(t)
    if "written" in r:
        c.print(f"wrote {r['written']}")


def run_kinematic(args) -> dict:
    m = Machine.load(args.machine)
    ids, z, r_read, P = io.read_poses(args.file)
    try:
        obs = kinematic.Observations(z, r_read, P, args.sigma_motor, args.sigma_laser, args.sigma_ref, ids)
        cal = kinematic.calibrate(m, obs)
    except (ValueError, ArithmeticError) as exc:
        raise MicroCMMError(f"{args.file}: {exc}") from exc
    um = 1e3
    out = {
        "poses": obs.n, "chi2_per_dof": cal.chi2_dof, "condition": cal.condition,
        "residual_rms_before_um": {"motor": float(np.sqrt(np.mean(cal.residuals_before[:, :3] ** 2)) * um),
                                   "laser": float(np.sqrt(np.mean(cal.residuals_before[:, 3:] ** 2)) * um)},
        "residual_rms_after_um": {"motor": float(np.sqrt(np.mean(cal.residuals_after[:, :3] ** 2)) * um),
                                  "laser": float(np.sqrt(np.mean(cal.residuals_after[:, 3:] ** 2)) * um)},
        "parameters": [{"name": NAMES[k], "unit": UNITS[k], "before": float(cal.theta0[k]),
                        "after": float(cal.theta[k]), "sigma": float(s)} for k, s in zip(cal.keep, cal.sigma,
                                                                                       strict=True)],
        "not_identifiable": cal.not_identifiable(),
        "max_abs_correlation": float(np.max(np.abs(cal.correlations - np.eye(len(cal.keep))))),
    }
    if args.out:
        new = apply(m, cal.theta)
        out["written"] = io.write_machine(new, args.out, "kinematic calibration (Levenberg–Marquardt)", [args.file], {
            "parameters": list(NAMES), "units": list(UNITS), "values": cal.theta.tolist(),
            "covariance": cal.full_covariance().tolist(), "not_identifiable": cal.not_identifiable(),
            "chi2_per_dof": cal.chi2_dof, "sigma_motor_mm": args.sigma_motor, "sigma_laser_mm": args.sigma_laser,
            "sigma_ref_mm": args.sigma_ref})
    return out


def render_kinematic(r: dict) -> None:
    c = console()
    t = Table("parameter", "unit", "before", "after", "σ")
    for p in r["parameters"]:
        t.add_row(p["name"], p["unit"], f"{p['before']:.7g}", f"{p['after']:.7g}", f"{p['sigma']:.2g}")
    c.print(t)
    b, a = r["residual_rms_before_um"], r["residual_rms_after_um"]
    c.print(f"{r['poses']} poses; residual rms motor {b['motor']:.1f} → {a['motor']:.2f} µm, laser "
            f"{b['laser']:.1f} → {a['laser']:.2f} µm; χ²/dof {r['chi2_per_dof']:.3f}; condition {r['condition']:.3g}; "
            f"largest |correlation| {r['max_abs_correlation']:.3f}")
    for line in r["not_identifiable"]:
        c.print(f"[yellow]not identifiable: {line}[/yellow]")
    if "written" in r:
        c.print(f"wrote {r['written']}")


def run_plan(args) -> dict:
    m = Machine.load(args.machine)
    pl = planning.plan(m, args.poses)
    out = {"poses_mm": pl["poses_mm"].tolist(), "identifiable": pl["keep"], "not_identifiable": pl["not_identifiable"],
           "indices": pl["indices"], "predicted": pl["predicted"]}
    if args.out:
        io.write_rows(args.out, ("x_mm", "y_mm", "z_mm"), pl["poses_mm"].tolist())
        out["written"] = args.out
    return out


def render_plan(r: dict) -> None:
    c = console()
    i, p = r["indices"], r["predicted"]
    c.print(f"{len(r['poses_mm'])} poses identify {len(r['identifiable'])} parameters; observability O1 "
            f"{i['O1']:.3g}, smallest singular value {i['sigma_min']:.3g}, condition {i['condition']:.3g}")
    c.print(f"predicted tip σ after calibration: {1e3 * p['sigma_vol_mean_mm']:.1f} µm volumetric (mean), "
            f"{1e3 * p['sigma_vol_max_mm']:.1f} µm (max)")
    if r["not_identifiable"]:
        c.print("not identifiable from any pose: " + ", ".join(r["not_identifiable"]))
    if "written" in r:
        c.print(f"wrote {r['written']}")


def run_simulate(args) -> dict:
    m = Machine.load(args.machine)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    theta = simulate.true_theta(m, args.seed)
    io.write_machine(apply(m, theta), out / "true_machine.toml", "synthetic true machine", [])
    balls = simulate.ball_centres(m, theta, np.linspace(180, 420, 6), seed=args.seed + 1)
    io.write_rows(out / "balls.csv", io.BALLS, [["abc"[leg], float(mz), s, *map(float, b)]
                                                for leg, (mzs, bs) in balls.items()
                                                for mz, bb in zip(mzs, bs, strict=True)
                                                for s, b in enumerate(bb)])
    legs = simulate.leg_points(m, theta, m.envelope_centre, seed=args.seed + 2)
    io.write_rows(out / "legs.csv", io.LEG_POINTS, [["abc"[k], *map(float, p)] for k in range(3) for p in legs[k]])
    for name, P in (("tips.csv", planning.candidates(m, 10, seed=args.seed + 3)),
                    ("poses.csv", planning.plan(m, 30)["poses_mm"])):
        obs, _ = simulate.observe(m, theta, P, seed=args.seed + 4)
        io.write_poses(out / name, [str(k) for k in range(obs.n)], obs.z_read, obs.r_read, obs.P_ref)
    return {"folder": str(out), "files": sorted(p.name for p in out.iterdir()),
            "true_parameters": dict(zip(NAMES, theta.tolist(), strict=True)),
            "nominal_parameters": dict(zip(NAMES, vector(m).tolist(), strict=True))}


def render_simulate(r: dict) -> None:
    console().print(f"wrote {', '.join(r['files'])} to {r['folder']}")
