"""``microcmm export qif|points|report JOURNAL --program PROGRAM``: a program's newest run again
from the journal (:mod:`microcmm.measure.replay`), as a QIF 3.0 document, as points (``x y z i j
k`` text or CSV) or as the whole report: results leave the lab in the format the next tool reads,
made from the record rather than only while measuring."""

from __future__ import annotations

from .args import add_common, machine
from .output import console

FORMATS = ("qif", "points", "report")


def register(sub) -> None:
    p = sub.add_parser("export", help="a program's newest run from the journal as QIF 3.0, points or a report")
    p.add_argument("format", choices=FORMATS, help="qif: a QIF 3.0 results document; points: x y z i j k text "
                   "(.xyz) or CSV (.csv) by the file's suffix; report: Markdown, HTML, figures, CSV, QIF")
    p.add_argument("journal", help="the SQLite journal the points were recorded in")
    p.add_argument("--program", required=True, help="the program file (TOML) the run measured")
    p.add_argument("--out", required=True, help="the file to write (qif, points) or the folder (report)")
    p.add_argument("--operator", help="who measured, for the header (default: the login name)")
    p.add_argument("--serial", default="", help="the part's serial number, for the header")
    p.add_argument("--budget", default="prototype", help="error budget of the reported uncertainty")
    add_common(p)
    p.set_defaults(run=run_export, render=render_export)


def run_export(args) -> dict:
    from pathlib import Path

    from ..errors import MicroCMMError
    from ..measure import load, qif, replay, report

    m = machine(args)
    program = load(args.program, m)
    res = replay.from_file(args.journal, program, m, args.budget, args.operator, args.serial)
    out = {"program": program.name, "points": sum(len(f.points) for f in res.features),
           "header": res.header.as_dict()}
    if args.format == "qif":
        out["qif"] = qif.write(res, m, args.out)
    elif args.format == "points":
        out["points_file"] = (report.write_points_csv(res, args.out) if args.out.endswith(".csv")
                              else qif.points_text(res, args.out))
    else:
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise MicroCMMError(f"{args.out}: is a file, not a folder for the report")
        out["report"] = report.write(res, m, args.out, budget=args.budget, estimator=res.header.estimator)
    return out


def render_export(r: dict) -> None:
    written = r.get("qif") or r.get("points_file") or r["report"]["markdown"]
    console().print(f"{r['program']}: {r['points']} points of the run {r['header']['started']} to "
                    f"{r['header']['ended']} -> {written}")
