"""``microcmm calibrate``: the thesis's identification and the full kinematic calibration
(the steps themselves are :mod:`microcmm.commissioning.steps`)."""

from __future__ import annotations

from .args import add_common, count, folder, machine, positive, writable
from .measure import add_machine_options, machine_for
from .output import console, table

# the inputs' headers (microcmm.calibration.io, which loads numpy): for the help text only
BALLS = "leg,motor_mm,swivel,x_mm,y_mm,z_mm"
POSES = "pose,motor_a_mm,motor_b_mm,motor_c_mm,laser_a_mm,laser_b_mm,laser_c_mm,x_mm,y_mm,z_mm"
LEG_POINTS = "leg,x_mm,y_mm,z_mm"


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="parameter identification and kinematic calibration")
    csub = p.add_subparsers(dest="calibrate_command", required=True, metavar="STEP")

    def step(name, help_text, columns, run, render):
        q = csub.add_parser(name, help=help_text)
        q.add_argument("file", help=f"CSV: {columns}")
        q.add_argument("--out", metavar="FILE", help="write the calibrated machine file here")
        add_common(q)
        q.set_defaults(run=run, render=render)
        return q

    step("pivots", "pivot paths from master-CMM ball centres (thesis 6.2.2)", BALLS,
         lambda a: _steps().pivots(machine(a), a.file, a.out), render_pivots)
    step("dead-distances", "dead distances from reference tips (thesis 6.2.4)", POSES,
         lambda a: _steps().dead_distances(machine(a), a.file, a.out), render_dead)
    step("angles", "angles between legs from points along them (thesis 6.2.3)", LEG_POINTS,
         lambda a: _steps().angles(machine(a), a.file, a.out), render_angles)
    q = step("kinematic", "all parameters at once by Levenberg–Marquardt from reference poses", POSES,
             lambda a: _steps().kinematic_fit(machine(a), a.file, a.sigma_motor, a.sigma_laser, a.sigma_ref, a.out),
             render_kinematic)
    noise_options(q)

    q = csub.add_parser("probe", help="qualify the probe: the effective ball diameter from a certified sphere "
                                      "(ISO 10360-5), written into a new machine file")
    q.add_argument("program", help="program (TOML) with a sphere that has certified_diameter_mm")
    q.add_argument("--out", required=True, metavar="FILE", help="write the qualified machine file here")
    add_machine_options(q)
    add_common(q)
    q.set_defaults(run=run_probe, render=render_probe)

    q = csub.add_parser("artefacts", help="calibrate from artefacts on the table (spheres of certified diameter, "
                                          "a ball bar's certified length) and the machine's own redundancy, "
                                          "without a master CMM; the probe is qualified in the same fit")
    q.add_argument("program", help="program (TOML) of spheres, with certified_diameter_mm on at least one and "
                                   "certified_mm on a distance between two")
    q.add_argument("--out", metavar="FILE", help="write the calibrated, qualified machine file here")
    q.add_argument("--from-journal", metavar="JOURNAL", help="fit the program's newest run in this journal again "
                   "(another noise statement, say) instead of measuring")
    q.add_argument("--maps", nargs="?", const="all", choices=("all", "auto"), help="map the devices' errors too "
                   "(each motor's u² and u³ terms over its travel, each laser's over its range, each stage's "
                   "backlash), written into --out; 'auto': only the devices' terms Akaike's criterion says the "
                   "touches carry (default with --maps: all)")
    noise_options(q, ("motor", "laser", "probe"))
    add_machine_options(q)
    add_common(q)
    q.set_defaults(run=run_artefacts, render=render_artefacts)

    q = csub.add_parser("plan", help="propose reference poses that identify every parameter")
    q.add_argument("--poses", type=count, default=30, help="how many (default %(default)s)")
    q.add_argument("--out", metavar="FILE", help="write the poses as CSV (x_mm, y_mm, z_mm)")
    noise_options(q)
    add_common(q)
    q.set_defaults(run=lambda a: _steps().plan(machine(a), a.poses, a.out, a.sigma_motor, a.sigma_laser, a.sigma_ref),
                   render=render_plan)

    q = csub.add_parser("simulate", help="synthetic inputs from a perturbed 'true' machine, to try the steps")
    q.add_argument("--out", default="out/calibration", type=folder, help="folder (default %(default)s)")
    q.add_argument("--seed", type=int, default=0, help="seed of the perturbation and the noise")
    add_common(q)
    q.set_defaults(run=lambda a: _steps().synthetic_inputs(machine(a), a.out, a.seed), render=render_simulate)


def _steps():
    from ..commissioning import steps

    return steps


def run_probe(args) -> dict:
    import time

    from ..calibration import io
    from ..measure import load, qualify
    from .measure import run_program

    m = machine_for(args)
    program = load(args.program, m)
    qualify.check(program)  # before any motor moves
    writable(args.out)
    res = run_program(args, m, program)
    q = qualify.probe(res, m, time.time())
    q["written"] = io.write_probe(m, args.out, q)
    return q


def run_artefacts(args) -> dict:
    from ..calibration import artefacts
    from ..measure import load
    from .measure import run_program

    m = machine_for(args)
    program = load(args.program, m)
    artefacts.check(program)  # before any motor moves
    writable(args.out)
    if args.from_journal:
        from ..errors import MicroCMMError
        from ..measure import replay

        if args.board or args.daemon:
            raise MicroCMMError("--from-journal fits a run measured before: give it without --board or --daemon")
        res = replay.from_file(args.from_journal, program, m, args.budget)
    else:
        res = run_program(args, m, program)
    return _steps().artefact_fit(m, res, args.sigma_motor, args.sigma_laser, args.sigma_probe, args.out,
                                 {None: False, "all": True, "auto": "auto"}[args.maps])


def render_artefacts(r: dict) -> None:
    c = console()
    render_kinematic_table(r["parameters"])
    t = table("sphere", "touches", "diameter mm", "U mm (k=2)", "certified mm", "form µm")
    for s in r["spheres"]:
        cert = "" if s["certified_diameter_mm"] is None else f"{s['certified_diameter_mm']:.5f}"
        t.add_row(s["name"], str(s["touches"]), f"{s['diameter_mm']:.5f}", f"{s['U_mm']:.5f}", cert,
                  f"{1e3 * s['form_mm']:.2f}")
    c.print(t)
    for L in r["lengths"]:
        c.print(f"length {L['between'][0]} – {L['between'][1]}: {L['measured_mm']:.5f} mm, certified "
                f"{L['certified_mm']:.5f} mm")
    b, a = r["residual_rms_before_um"], r["residual_rms_after_um"]
    c.print(f"{r['touches']} touches; residual rms motor {b['motor']:.2f} → {a['motor']:.2f} µm, laser "
            f"{b['laser']:.1f} → {a['laser']:.2f} µm, touches {r['touch_rms_um']:.2f} µm; χ²/dof "
            f"{r['chi2_per_dof']:.3f} ({r['dof']} dof); effective ball {r['ball_diameter_mm']:.5f} mm "
            f"(U {1e3 * r['ball_U_mm']:.2f} µm)")
    if "maps" in r:
        models = "; ".join(f"{' + '.join(m['devices']) or 'none'}: {m['aic']:.1f}" for m in r["maps"]["models"])
        c.print(f"device terms carried: {' + '.join(r['maps']['chosen']) or 'none'} (the least AIC of {models})")
    _render_tail(r)


def render_probe(r: dict) -> None:
    console().print(f"effective ball {r['effective_ball_diameter_mm']:.5f} mm (U {r['U_mm']:.5f} mm, k = 2; stated "
                    f"{r['stated_ball_diameter_mm']:g} mm) from {r['sphere']}: measured "
                    f"{r['measured_diameter_mm']:.5f} against certified {r['certified_diameter_mm']:.5f} mm, probing "
                    f"form {r['probing_form_mm']:.5f} mm; wrote {r['written']}")


NOISE = {"motor": "the motor readings (mm; default: the simulated machine's; for artefacts the motors' data: "
                  "repeatability and microstep)",
         "laser": "the laser readings (mm; default: the simulated machine's; for artefacts the laser's resolution "
                  "/ 3, as a virtual board of the file reads a single frame)",
         "ref": "the reference tips (mm; default: the simulated machine's master CMM)",
         "probe": "one touch along the surface normal (mm; default: from the machine file's probe repeatability "
                  "and pre-travel variation)"}


def noise_options(q, sources=("motor", "laser", "ref")) -> None:
    """The reading noise a calibration (or its plan) assumes."""
    for source in sources:
        q.add_argument(f"--sigma-{source}", type=positive, metavar="MM", help=f"noise σ of {NOISE[source]}")


def render_pivots(r: dict) -> None:
    c = console()
    t = table("leg", "g mm", "h", "m mm", "n", "residual σ x, y µm", "motor offset µm", "motor scale")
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


def render_dead(r: dict) -> None:
    c = console()
    t = table("leg", "dead distance mm", "σ one pose µm", "σ of the mean µm")
    for k in range(3):
        t.add_row("abc"[k], f"{r['dead_distance_mm'][k]:.4f}", f"{1e3 * r['sigma_single_mm'][k]:.1f}",
                  f"{1e3 * r['sigma_mean_mm'][k]:.1f}")
    c.print(t)
    c.print(f"from {r['poses']} reference tips")
    if "written" in r:
        c.print(f"wrote {r['written']}")


def render_angles(r: dict) -> None:
    c = console()
    t = table("pair", "angle °", "σ °")
    for k, pair in enumerate(("ab", "bc", "ca")):
        t.add_row(pair, f"{r['angles_deg'][k]:.4f}", f"{r['sigma_deg'][k]:.4f}")
    c.print(t)
    if "written" in r:
        c.print(f"wrote {r['written']}")


def render_kinematic_table(parameters: list) -> None:
    t = table("parameter", "unit", "before", "after", "σ")
    for p in parameters:
        t.add_row(p["name"], p["unit"], f"{p['before']:.7g}", f"{p['after']:.7g}", f"{p['sigma']:.2g}")
    console().print(t)


def render_kinematic(r: dict) -> None:
    render_kinematic_table(r["parameters"])
    b, a = r["residual_rms_before_um"], r["residual_rms_after_um"]
    console().print(f"{r['poses']} poses; residual rms motor {b['motor']:.1f} → {a['motor']:.2f} µm, laser "
                    f"{b['laser']:.1f} → {a['laser']:.2f} µm; χ²/dof {r['chi2_per_dof']:.3f}; condition "
                    f"{r['condition']:.3g}; largest |correlation| {r['max_abs_correlation']:.3f}")
    _render_tail(r)


def _render_tail(r: dict) -> None:
    c = console()
    for line in r["not_identifiable"]:
        c.print(f"[yellow]not identifiable: {line}[/yellow]")
    for line in r.get("warnings", []):
        c.print(f"[red]warning: {line}[/red]")
    if "written" in r:
        c.print(f"wrote {r['written']}")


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


def render_simulate(r: dict) -> None:
    console().print(f"wrote {', '.join(r['files'])} to {r['folder']}")
