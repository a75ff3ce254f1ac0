"""``microcmm workspace``: the reachable workspace, the envelope inside it, the plots."""

from __future__ import annotations

from .args import add_common, folder, machine
from .output import console, table


def register(sub) -> None:
    p = sub.add_parser("workspace", help="workspace summary: envelope check, cubes, face margins, plots")
    add_common(p)
    figures = p.add_mutually_exclusive_group()
    figures.add_argument("--out", default="out/workspace", type=folder, help="folder for the PNG plots (default "
                         "%(default)s)")
    figures.add_argument("--no-plots", action="store_true", help="do not write the plots")
    p.add_argument("--no-optimise", action="store_true", help="skip the search for the largest cube")
    p.set_defaults(run=run, render=render)


def run(args) -> dict:
    from .. import workspace

    m = machine(args)
    result = workspace.summary(m, optimise=not args.no_optimise)
    result["plots"] = [] if args.no_plots else workspace.plot(m, args.out)
    return result


def _v(values, fmt="{:.3f}") -> str:
    return "(" + ", ".join(fmt.format(v) for v in values) + ")"


def render(r: dict) -> None:
    c = console()
    e = r["envelope"]
    c.print(f"[bold]Workspace of '{r['machine']}'[/bold]")
    verdict = "[green]inside the workspace[/green]" if e["inside"] else \
        f"[red]NOT inside: {e['unreachable_points']} of {e['points']} points unreachable[/red]"
    lo, hi = (_v(b, "{:.1f}") for b in e["bounds_mm"])
    c.print(f"work envelope {lo} … {hi} mm: {verdict}")
    t = table("over the envelope", "min", "max")
    t.add_row("motor reading mm", f"{e['motor_mm'][0]:.2f}", f"{e['motor_mm'][1]:.2f}")
    t.add_row("leg length mm", f"{e['leg_mm'][0]:.2f}", f"{e['leg_mm'][1]:.2f}")
    t.add_row("laser reading mm", f"{e['laser_reading_mm'][0]:.2f}", f"{e['laser_reading_mm'][1]:.2f}")
    t.add_row("probe tilt °", "", f"{e['tilt_max_deg']:.2f}")
    t.add_row("joint swing °", "", f"{e['joint_swing_max_deg']:.2f}")
    sv = e["jacobian_singular_values"]
    t.add_row("∂P/∂z singular values", f"{sv[0]:.3f}", f"{sv[1]:.3f}")
    t.add_row("∂P/∂z condition number", "", "singular" if e["jacobian_condition_max"] is None
              else f"{e['jacobian_condition_max']:.2f}")
    c.print(t)
    t = table("envelope face", "margin mm", "bounded by")
    for face, v in r["face_margins"].items():
        t.add_row(face, f"{v['margin_mm']:.2f}", ", ".join(v["bounded_by"]))
    c.print(t)
    lo, hi = r["workspace_extent_mm"]
    c.print(f"workspace extent (bounding box) {_v(lo, '{:.1f}')} … {_v(hi, '{:.1f}')} mm")
    cube = r["cube_at_envelope_centre"]
    c.print(f"largest cube around the envelope centre: {cube['edge_mm']:.2f} mm, "
            f"bounded by {', '.join(cube['bounded_by'])}")
    if "largest_cube" in r:
        cube = r["largest_cube"]
        c.print(f"largest cube anywhere: {cube['edge_mm']:.2f} mm at {_v(cube['centre_mm'], '{:.2f}')} mm, "
                f"bounded by {', '.join(cube['bounded_by'])}")
    for p in r["plots"]:
        c.print(f"wrote {p}")
