"""``microcmm machine``, ``forward`` and ``inverse``: the machine file and single poses."""

from __future__ import annotations

from .args import add_common, machine, triple
from .output import console, table


def register(sub) -> None:
    p = sub.add_parser("machine", help="validate a machine file and show its parameters")
    add_common(p)
    p.set_defaults(run=run_machine, render=render_machine)

    p = sub.add_parser("forward", help="motor readings (mm) -> pivot heights, tip, leg lengths, laser readings")
    triple(p, "z", "ZA ZB ZC", "motor readings a b c (mm, as the motors report them; a calibrated machine "
           "file's motor offset and scale make them pivot heights)")
    add_common(p)
    p.set_defaults(run=run_forward, render=render_pose)

    p = sub.add_parser("inverse", help="tip (mm) -> pivot heights and the motor readings to command (IPKM); "
                                       "refuses unreachable targets")
    triple(p, "P", "X Y Z", "tip x y z (mm)")
    add_common(p)
    p.set_defaults(run=run_inverse, render=render_pose)


def run_machine(args) -> dict:
    import numpy as np

    m = machine(args)
    deg = np.degrees
    return {
        "name": m.name, "description": m.description, "source": m.source, "sha256": m.sha256,
        "pivot_origin_mm": m.origin.tolist(), "pivot_slope": m.slope.tolist(),
        "angles_deg": deg(m.beta).tolist(), "dead_distance_mm": m.dead_distance.tolist(),
        "leg_limits_mm": [m.leg_min, m.leg_max],
        "motor_travel_mm": [m.motor.travel_min, m.motor.travel_max],
        "laser_range_mm": m.laser.range, "swing_limit_deg": float(deg(m.swing_limit)),
        "envelope_centre_mm": m.envelope_centre.tolist(), "envelope_size_mm": m.envelope_size,
        "budgets": {b.name: {s.name: {"epsilon": s.epsilon, "distribution": s.distribution}
                             for s in b.sources.values()} for b in m.budgets.values()},
    }


def _pose(m, z, P, l, reach) -> dict:
    """A pose; ``z`` pivot heights (mm), reported with the motor readings that give them."""
    import numpy as np

    return {
        "machine": m.name, "motor_mm": m.motor_reading(z).tolist(), "pivot_height_mm": np.asarray(z).tolist(),
        "tip_mm": np.asarray(P).tolist(),
        "leg_mm": np.asarray(l).tolist(), "laser_reading_mm": m.laser_reading(l).tolist(),
        "tilt_deg": float(np.degrees(m.tilt(z, P))),
        "joint_swing_deg": np.degrees(reach.swing).tolist(),
        "iterations": int(reach.iterations), "reachable": bool(reach.ok),
        "violations": reach.violations(),
    }


def run_forward(args) -> dict:
    m = machine(args)
    z = m.pivot_height(args.z)
    sol = m.forward(z, check=False)
    return _pose(m, z, sol[0], sol[1], sol.reach)


def run_inverse(args) -> dict:
    m = machine(args)
    sol = m.inverse(args.P)
    return _pose(m, sol[0], args.P, sol[1], sol.reach)


def render_machine(r: dict) -> None:
    c = console()
    c.print(f"[bold]{r['name']}[/bold] — {r['description']}\n{r['source']}  sha256 {r['sha256'][:16]}…")
    t = table("leg", "pivot origin (g, m) mm", "slope (h, n)", "dead distance mm", "angle to next °")
    for i, leg in enumerate("abc"):
        o, s = r["pivot_origin_mm"][i], r["pivot_slope"][i]
        t.add_row(leg, f"{o[0]:.4f}, {o[1]:.4f}", f"{s[0]:.4f}, {s[1]:.4f}",
                  f"{r['dead_distance_mm'][i]:.3f}", f"{r['angles_deg'][i]:.3f}")
    c.print(t)
    c.print(f"motor travel {r['motor_travel_mm']} mm, legs {r['leg_limits_mm']} mm, laser range "
            f"{r['laser_range_mm']:g} mm, joint swing ≤ {r['swing_limit_deg']:g}°")
    ctr = ", ".join(f"{v:.3f}" for v in r["envelope_centre_mm"])
    c.print(f"envelope {r['envelope_size_mm']:g} mm cube centred at ({ctr}) mm")
    c.print(f"error budgets: {', '.join(r['budgets'])}")


def render_pose(r: dict) -> None:
    c = console()
    t = table("leg", "motor mm", "pivot height mm", "leg mm", "laser mm", "joint swing °")
    for i, leg in enumerate("abc"):
        t.add_row(leg, f"{r['motor_mm'][i]:.6f}", f"{r['pivot_height_mm'][i]:.6f}", f"{r['leg_mm'][i]:.6f}",
                  f"{r['laser_reading_mm'][i]:.6f}", f"{r['joint_swing_deg'][i]:.3f}")
    c.print(t)
    c.print("tip (" + ", ".join(f"{v:.6f}" for v in r["tip_mm"]) + f") mm, tilt {r['tilt_deg']:.3f}°")
    for v in r["violations"]:
        c.print(f"[red]limit: {v}[/red]")
