"""Reports of a measurement: a Markdown and an HTML page with the results table and figures
(PNG: the points coloured by residual; each feature's deviations with U; the error budget at
the measured positions), and CSV files of the points and of the results."""

from __future__ import annotations

import base64
import csv
import html
from pathlib import Path

import numpy as np

from ..estimate import DEFAULT_ESTIMATOR
from ..uncertainty import analytical
from ..uncertainty.estimators import ESTIMATORS, pose_at
from ..uncertainty.report import pyplot, save_figure, sources
from . import header, qif
from .run import thermal_summary

UM = 1e3
COLUMNS = ("feature", "characteristic", "unit", "nominal", "measured", "deviation", "U95", "tolerance_lower",
           "tolerance_upper", "verdict", "note")


def rows_table(rows: list[dict], truth: dict | None = None) -> list[list[str]]:
    """Result rows (``Row.as_dict()``) as text cells; ``truth`` (``"feature/characteristic"`` -> true
    value, mm) adds the error against it and whether U covers it."""
    out = []
    for r in rows:
        label = r["characteristic"] if r["unit"] == "mm" else f"{r['characteristic']} ({r['unit']})"
        cells = [r["feature"], label, _num(r["nominal"]), _num(r["measured"]), _num(r["deviation"], sign=True),
                 _num(r["U95"]), tolerance_text(r["tolerance"], r.get("zone", False)), r["verdict"] or ""]
        if truth is not None:
            t = truth.get(f"{r['feature']}/{r['characteristic']}")
            err = None if t is None or r["measured"] is None else r["measured"] - t
            ok = "" if err is None or r["U95"] is None else ("yes" if abs(err) <= r["U95"] else "NO")
            cells += [_num(t), _num(err, sign=True), ok]
        out.append(cells + [r["note"]])
    return out


def headers(truth: bool) -> list[str]:
    """Column titles of ``rows_table`` (values in mm, angles in the degrees their characteristic says)."""
    h = ["feature", "characteristic", "nominal", "measured", "deviation", "U (k=2)", "tolerance", "verdict"]
    return h + (["true", "error", "|error| ≤ U"] if truth else []) + ["note"]


def comparison(rows: list[dict], truth: dict | None, before: list[dict], before_truth: dict | None):
    """``(head, cells)``: each characteristic measured before and after calibration, with U (k = 2) and,
    where a true value is known, the error (each against the truth in its own machine's frame)."""
    was = {(r["feature"], r["characteristic"]): r for r in before}
    head = ["feature", "characteristic", "before", "U before", "after", "U after"]
    if truth is not None:
        head += ["error before", "error after"]
    out = []
    for r in rows:
        b = was.get((r["feature"], r["characteristic"]))
        if b is None or r["measured"] is None:
            continue
        cells = [r["feature"], r["characteristic"], _num(b["measured"]), _num(b["U95"]), _num(r["measured"]),
                 _num(r["U95"])]
        if truth is not None:
            key = f"{r['feature']}/{r['characteristic']}"
            errors = [None if t is None or x["measured"] is None else x["measured"] - t
                      for x, t in ((b, (before_truth or {}).get(key)), (r, truth.get(key)))]
            cells += [_num(e, sign=True) for e in errors]
        out.append(cells)
    return head, out


def _md_table(head, body) -> list[str]:
    return [md_row(head), "|" + "---|" * len(head), *(md_row(c) for c in body)]


def md_row(cells) -> str:
    """A Markdown table row; a ``|`` inside a cell (``|error| ≤ U``) is escaped, or the row breaks."""
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def tolerance_text(tol, zone: bool = False) -> str:
    """``(lower, upper)`` mm as ``±0.0500`` when symmetric, else ``-0.0100 … +0.0500``; a zone's as
    ``≤ 0.0200``; "" for none."""
    if tol is None:
        return ""
    lo, hi = tol
    if zone:
        return f"≤ {hi:.4f}"
    return f"±{hi:.4f}" if abs(lo + hi) < 1e-12 else f"{lo:+.4f} … {hi:+.4f}"


DECISION_RULE = ("Verdicts follow ISO 14253-1: *pass* when the deviation ± U lies inside the tolerance "
                 "(conformance proven), *fail* when it lies wholly outside (nonconformance proven), "
                 "*inconclusive* otherwise; a form with no stated U is judged on its value; a geometric "
                 "tolerance's zone, and a tolerated form's, is one-sided: *pass* when value + U is within "
                 "it, *fail* when value − U is beyond it.")


def _num(v, sign=False) -> str:
    if v is None:
        return "—"
    return f"{v:+.4f}" if sign else f"{v:.4f}"


def budget_at_points(machine, points, budget: str = "prototype", estimator: str = DEFAULT_ESTIMATOR) -> dict:
    """The error model at the measured tips ``(n, 3)``: each source kind's mean share of the
    volumetric variance, and the volumetric σ (µm) per point (thesis Fig. 59, at the part)."""
    am = analytical(ESTIMATORS[estimator], machine, pose_at(machine, np.asarray(points)), sources(machine, budget))
    shares = {k: float(np.mean(v)) for k, v in am.grouped_shares().items()}
    sigma = np.sqrt(np.trace(am.cov, axis1=-2, axis2=-1)) * UM
    return {"budget": budget, "estimator": estimator, "shares": shares, "sigma_vol_um": sigma.tolist()}


def plot_points(res, out: Path) -> str:
    plt = pyplot()
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    P = [f.points for f in res.features if f.fit is not None]
    r = [f.fit.residuals * UM for f in res.features if f.fit is not None]
    if P:
        P, r = np.concatenate(P), np.concatenate(r)
        lim = max(float(np.max(np.abs(r))), 1e-3)
        sc = ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=r, cmap="coolwarm", vmin=-lim, vmax=lim, s=30)
        ax.set_box_aspect(np.maximum(np.ptp(P, axis=0), 1.0))  # true proportions
        fig.colorbar(sc, ax=ax, shrink=0.7, label="residual / µm")
    ax.set_xlabel("x / mm")
    ax.set_ylabel("y / mm")
    ax.set_zlabel("z / mm")
    ax.set_title(f"{res.program.name}: measured points")
    return save_figure(fig, out)


def plot_deviations(res, out: Path) -> str:
    plt = pyplot()
    rows = [r for r in res.rows if r.deviation is not None and r.U95 is not None and r.unit == "mm"]
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(rows) + 1.5))
    y = np.arange(len(rows))
    banded = [(k, r.tolerance) for k, r in enumerate(rows) if r.tolerance is not None]
    for n, (k, (lo, hi)) in enumerate(banded):  # each deviation before its tolerance, as ISO 14253-1 reads them
        ax.barh(k, (hi - lo) * UM, left=lo * UM, height=0.6, color="#cfe8cf", edgecolor="#5a9a5a",
                label="tolerance" if n == 0 else None)
    ax.errorbar([r.deviation * UM for r in rows], y, xerr=[r.U95 * UM for r in rows], fmt="o", capsize=4,
                label="deviation ± U")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y, [f"{r.feature}: {r.characteristic}" for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel("deviation from nominal / µm (bars: U, k = 2; green: the tolerance)")
    ax.set_title("Deviations with their expanded uncertainty and tolerance")
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, out)


def plot_budget(budget: dict, out: Path) -> str:
    plt = pyplot()
    names = list(budget["shares"])
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.barh(names, [100 * budget["shares"][k] for k in names])
    ax.invert_yaxis()
    ax.set_xlabel("mean share of the volumetric variance at the measured points / %")
    s = budget["sigma_vol_um"]
    ax.set_title(f"Error budget ({budget['budget']}, {budget['estimator']}): σ_vol {min(s):.0f}–{max(s):.0f} µm")
    return save_figure(fig, out)


def write_points_csv(res, path) -> str:
    """The measured points (mm) with their σ per axis, their residual from the fitted feature, and
    the journal's run they belong to with its state (an incomplete run says so on every row)."""
    h = res.header
    run = ("" if h is None or h.run is None else h.run, "" if h is None else h.run_state)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["feature", "x_mm", "y_mm", "z_mm", "sigma_x_mm", "sigma_y_mm", "sigma_z_mm", "residual_mm",
                    "run", "run_state"])
        for fr in res.features:
            resid = fr.fit.residuals if fr.fit is not None else [None] * len(fr.points)
            for p, c, e in zip(fr.points, fr.covs, resid, strict=True):
                w.writerow([fr.feature.name, *(f"{v:.6f}" for v in p), *(f"{v:.6f}" for v in np.sqrt(np.diag(c))),
                            "" if e is None else f"{e:.6f}", *run])
    return str(path)


def write_csv(res, out_dir: Path) -> tuple[str, str]:
    pts = write_points_csv(res, out_dir / "points.csv")
    table = out_dir / "results.csv"
    with open(table, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in res.rows:
            lo, hi = r.tolerance or (None, None)
            w.writerow([r.feature, r.characteristic, r.unit, r.nominal, r.measured, r.deviation, r.U95, lo, hi,
                        r.verdict or "", r.note])
    return pts, str(table)


def write(res, machine, out_dir, budget: str = "prototype", estimator: str = DEFAULT_ESTIMATOR,
          truth: dict | None = None, before: tuple | None = None) -> dict:
    """Write report.md, report.html, the PNGs and the CSVs into ``out_dir``, and where the results
    carry their header (who, when, on what) ``results.qif`` (QIF 3.0) and ``points.xyz``; returns
    their paths. ``before``: ``(Results, truth)`` of the same program measured before the machine was
    calibrated, for a table of both."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hits = np.concatenate([f.points for f in res.features]) if res.features else np.zeros((0, 3))
    bud = budget_at_points(machine, hits, budget, estimator) if len(hits) else None
    figs = {"points": plot_points(res, out / "points.png"), "deviations": plot_deviations(res, out / "deviations.png")}
    if bud:
        figs["budget"] = plot_budget(bud, out / "budget.png")
    pts_csv, res_csv = write_csv(res, out)
    paths = {"points_csv": pts_csv, "results_csv": res_csv}
    if res.header is not None:
        paths["qif"] = qif.write(res, machine, out / "results.qif")
        paths["points_xyz"] = qif.points_text(res, out / "points.xyz")
    head, body = headers(truth is not None), rows_table([r.as_dict() for r in res.rows], truth)
    rule = any(r.tolerance is not None for r in res.rows)
    summary = [f"{f.feature.name}: {len(f.points)} points" + (f", {f.missed} missed" if f.missed else "")
               + (f", rms residual {f.fit.rms * UM:.1f} µm" if f.fit is not None else f" — {f.error}")
               for f in res.features]
    warm = header.thermal_line(thermal_summary(res.features), res.program.settings.part_cte_per_K)
    if warm and res.header is None:  # else the header's temperature line says it
        summary.append(warm)
    facts = res.header.lines() if res.header is not None else []
    files = "Points: [points.csv](points.csv), results: [results.csv](results.csv)" + (
        ", QIF 3.0: [results.qif](results.qif), x y z i j k: [points.xyz](points.xyz)" if res.header else "")
    both = None if before is None else comparison([r.as_dict() for r in res.rows], truth,
                                                  [r.as_dict() for r in before[0].rows], before[1])
    compared = [] if both is None else [
        "## Before and after calibration", "", f"The same program measured with the machine file as built "
        f"(`{before[0].header.machine if before[0].header else 'uncalibrated'}`) and calibrated (`{machine.name}`). "
        "Values and U (k = 2) in mm; each error against the true value in its machine's own frame.", "",
        *_md_table(*both), ""]
    md = [f"# {res.program.name}", "", f"Machine `{machine.name}` (file sha256 `{machine.sha256[:12]}…`), "
          f"estimator `{estimator}`, uncertainty from the `{budget}` error budget. Values in mm; angles in deg.", "",
          *([md_row(["", ""]), "|---|---|", *(md_row([f"**{k}**", v]) for k, v in facts), ""] if facts else []),
          *(f"- {s}" for s in summary), "", *_md_table(head, body), "",
          *([DECISION_RULE, ""] if rule else []), *compared,
          *(f"![{k}]({Path(p).name})" for k, p in figs.items()), "", files]
    (out / "report.md").write_text("\n".join(md) + "\n")
    cells = lambda tag, row: "".join(f"<{tag}>{html.escape(c)}</{tag}>" for c in row)  # noqa: E731
    table = lambda h, b: ("<table><tr>" + cells("th", h) + "</tr>"  # noqa: E731
                          + "".join("<tr>" + cells("td", c) + "</tr>" for c in b) + "</table>")
    page = ["<!doctype html><meta charset='utf-8'>", f"<title>{html.escape(res.program.name)}</title>",
            "<style>body{font-family:sans-serif;max-width:70em;margin:auto}td,th{padding:2px 8px;"
            "border-bottom:1px solid #ddd;text-align:right}td:first-child,td:nth-child(2){text-align:left}"
            ".facts td{text-align:left}</style>",
            f"<h1>{html.escape(res.program.name)}</h1>", f"<p>{html.escape(md[2])}</p>",
            *(["<table class='facts'>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                                                  for k, v in facts) + "</table>"] if facts else []),
            "<ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in summary) + "</ul>",
            table(head, body), *([f"<p>{DECISION_RULE.replace('*', '')}</p>"] if rule else []),
            *([f"<h2>{html.escape(compared[0][3:])}</h2>", f"<p>{html.escape(compared[2])}</p>",
               table(*both)] if both else []),
            *(f"<p><img src='data:image/png;base64,{base64.b64encode(Path(p).read_bytes()).decode()}' alt='{k}'></p>"
              for k, p in figs.items())]  # the figures inside: one file to file, mail or serve
    (out / "report.html").write_text("\n".join(page) + "\n")
    return {"markdown": str(out / "report.md"), "html": str(out / "report.html"), "figures": figs, **paths,
            "budget": bud}
