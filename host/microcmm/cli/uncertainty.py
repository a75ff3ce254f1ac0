"""``microcmm errors``: what a measured point is worth (AM and MC), Table 8, maps, shares."""

from __future__ import annotations

from .args import DEFAULT_ESTIMATOR, ESTIMATOR_NAMES, add_common, count, folder, machine, triple
from .output import console, table


def register(sub) -> None:
    p = sub.add_parser("errors", help="error model: AM and MC at points, Table 8, error maps, contributions")
    esub = p.add_subparsers(dest="errors_command", required=True, metavar="REPORT")

    def common(q, estimator=True, plots=True):
        add_common(q)
        q.add_argument("--budget", default="prototype", help="budget in the machine file (default %(default)s)")
        if estimator:
            q.add_argument("--estimator", default=DEFAULT_ESTIMATOR, choices=ESTIMATOR_NAMES,
                           help="how tips are computed from the readings (default %(default)s, as measurements do)")
        figures = q.add_mutually_exclusive_group() if plots == "optional" else q
        if plots:
            figures.add_argument("--out", default="out/errors", type=folder,
                                 help="folder for PNG figures (default %(default)s)")
        if plots == "optional":
            figures.add_argument("--no-plots", action="store_true", help="write no figures")

    q = esub.add_parser("point", help="AM and MC side by side at one point (mm)")
    triple(q, "P", "X Y Z", "the point x y z (mm)")
    draws = q.add_mutually_exclusive_group()
    draws.add_argument("--n", type=count, default=20_000, help="Monte-Carlo draws (default %(default)s)")
    draws.add_argument("--adaptive", action="store_true", help="JCGM 101 adaptive Monte-Carlo instead of a fixed n")
    common(q, plots="optional")
    q.set_defaults(run=run_point, render=render_points)

    q = esub.add_parser("points", help="AM and MC at every point of a CSV file (columns x_mm, y_mm, z_mm)")
    q.add_argument("file")
    q.add_argument("--n", type=count, default=20_000, help="Monte-Carlo draws (default %(default)s)")
    common(q, plots=False)
    q.set_defaults(run=run_points, render=render_points)

    q = esub.add_parser("agreement", help="AM against MC at points spread over the envelope (Table C-3)")
    q.add_argument("--points", type=count, default=30, help="points over the envelope (default %(default)s)")
    q.add_argument("--n", type=count, default=20_000, help="Monte-Carlo draws (default %(default)s)")
    common(q, plots="optional")
    q.set_defaults(run=run_agreement, render=render_agreement)

    q = esub.add_parser("table8", help="prototype against design budget, the thesis's Table 8 beside")
    add_common(q)
    q.add_argument("--estimator", default="trilateration", choices=ESTIMATOR_NAMES,
                   help="default %(default)s: the thesis's Table 8 is for all three heights trusted")
    q.set_defaults(run=run_table8, render=render_table8)

    q = esub.add_parser("map", help="error maps over the envelope for each estimator (PNG slices)")
    q.add_argument("--grid", type=count, default=41, help="points per side of a slice (default %(default)s)")
    common(q, estimator=False)
    q.set_defaults(run=run_map, render=render_map)

    q = esub.add_parser("contributions", help="each source's share of the variance (thesis Fig. 59)")
    triple(q, "--at", "X Y Z", "the point x y z (mm; default: the envelope centre)")
    common(q, plots="optional")
    q.set_defaults(run=run_contributions, render=render_contributions)


def _machine_and_report(args):
    """The machine file and the error model's report module (loaded when a command runs)."""
    from ..uncertainty import report

    return machine(args), report


def _plots(args):
    """The figures' folder, or None with --no-plots."""
    from pathlib import Path

    if getattr(args, "no_plots", False):
        return None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_point(args) -> dict:
    m, report = _machine_and_report(args)
    r = report.point(m, args.P, args.budget, args.estimator, args.n, args.adaptive)
    mc = r.pop("_mc")
    out = _plots(args)
    where = ", ".join(f"{v:.2f}" for v in args.P)
    r["plots"] = [] if out is None else [report.plot_histograms(
        mc, out / "histograms.png", f"MC at [{where}] mm, {args.estimator}, {args.budget}")]
    return {"points": [r]}


def run_points(args) -> dict:
    from ..csvtable import read_points
    from ..errors import MicroCMMError

    m, report = _machine_and_report(args)
    rows = []
    for line, P in enumerate(read_points(args.file), start=2):
        try:
            r = report.point(m, P, args.budget, args.estimator, args.n)
        except MicroCMMError as exc:
            raise MicroCMMError(f"{args.file}:{line}: {exc}") from exc
        r.pop("_mc")
        rows.append(r)
    return {"points": rows}


def render_points(r: dict) -> None:
    c = console()
    t = table("point mm", "estimator", "AM σ x y z µm", "MC σ x y z µm", "AM 3σ vol µm", "MC 3σ vol µm", "agree")
    for p in r["points"]:
        t.add_row(", ".join(f"{v:.2f}" for v in p["point_mm"]), p["estimator"],
                  " ".join(f"{v:.3f}" for v in p["am_sigma_um"]), " ".join(f"{v:.3f}" for v in p["mc_sigma_um"]),
                  f"{p['am_3sigma_vol_um']:.3f}", f"{p['mc_3sigma_vol_um']:.3f}", "yes" if p["agree"] else "NO")
    c.print(t)
    for p in r["points"]:
        cov = p["coverage_95"]
        top = sorted(p["shares"].items(), key=lambda kv: -kv[1])[:3]
        semi = ", ".join(f"{v:.2f}" for v in cov["semi_axes_um"])
        c.print(f"MC {p['mc_draws']:,} draws; 95 % region: ellipsoid k = {cov['k']:.3f}, semi-axes {semi} µm, "
                f"holding {100 * cov['fraction_inside']:.1f} % of the draws; largest shares: "
                + ", ".join(f"{k} {100 * v:.1f} %" for k, v in top))
        if p.get("calibration_sigma_um"):
            c.print("from the calibration's parameter covariance: σ " + " ".join(
                f"{v:.3f}" for v in p["calibration_sigma_um"]) + " µm; AM with it: σ " + " ".join(
                f"{v:.3f}" for v in p["am_with_calibration_sigma_um"]) + " µm")
    for path in r["points"][0].get("plots", []):
        c.print(f"wrote {path}")


def run_agreement(args) -> dict:
    m, report = _machine_and_report(args)
    r = report.agreement(m, args.budget, args.estimator, args.points, args.n)
    out = _plots(args)
    r["plots"] = [] if out is None else [report.plot_agreement(r, out / f"agreement_{args.estimator}.png")]
    return r


def render_agreement(r: dict) -> None:
    c = console()
    t = table("#", "point mm", "AM 3σ vol µm", "MC 3σ vol µm", "σ ratio AM/MC x y z", "agree")
    for k, p in enumerate(r["points"], start=1):
        t.add_row(str(k), ", ".join(f"{v:.1f}" for v in p["point_mm"]), f"{p['am_3sigma_vol_um']:.1f}",
                  f"{p['mc_3sigma_vol_um']:.1f}", " ".join(f"{v:.3f}" for v in p["ratio"]),
                  "yes" if p["agree"] else "NO")
    c.print(t)
    c.print(f"{r['estimator']}, {r['budget']} budget, MC n = {r['draws']:,}: largest relative difference "
            f"{100 * r['max_relative_difference']:.2f} %. {r['why']}")
    for path in r["plots"]:
        c.print(f"wrote {path}")


def run_table8(args) -> dict:
    m, report = _machine_and_report(args)
    return report.table8(m, args.estimator)


def render_table8(r: dict) -> None:
    c = console()
    t = table("budget", "", "σx µm", "σy µm", "σz µm", "σ vol µm", "e vol = 3σ vol µm")
    for budget, row in r["rows"].items():
        t.add_row(budget, "ours", *(f"{v:.3f}" for v in row["ours_um"]))
        t.add_row("", "thesis", *(f"{v:.3f}" for v in row["thesis_um"]))
        t.add_row("", "ours / thesis", *(f"{v:.3f}" for v in row["ratio"]))
    c.print(t)
    c.print(f"at the envelope centre {', '.join(f'{v:.2f}' for v in r['point_mm'])} mm, {r['estimator']}. {r['why']}")


def run_map(args) -> dict:
    m, report = _machine_and_report(args)
    return report.error_map(m, args.out, args.budget, ESTIMATOR_NAMES, n=args.grid)


def render_map(r: dict) -> None:
    c = console()
    t = table("estimator", "min 3σ vol µm", "median µm", "max µm")
    for est, v in r["estimators"].items():
        t.add_row(est, f"{v['min_um']:.1f}", f"{v['median_um']:.1f}", f"{v['max_um']:.3g}")
    c.print(t)
    c.print("slices at z = " + ", ".join(f"{z:.1f}" for z in r["slices_mm"]) + f" mm, {r['budget']} budget")
    for path in r["plots"]:
        c.print(f"wrote {path}")


def run_contributions(args) -> dict:
    m, report = _machine_and_report(args)
    r = report.contributions(m, args.budget, args.estimator, args.at)
    out = _plots(args)
    r["plots"] = [] if out is None else [report.plot_contributions(r, out / f"contributions_{args.estimator}.png")]
    return r


def render_contributions(r: dict) -> None:
    c = console()
    t = table("source", "share at the point %", "share over the envelope %")
    for k, v in r["at_point"].items():
        t.add_row(k, f"{100 * v:.2f}", f"{100 * r['over_envelope'][k]:.2f}")
    c.print(t)
    for path in r["plots"]:
        c.print(f"wrote {path}")
