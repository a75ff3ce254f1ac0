"""``microcmm measure PROGRAM`` (run a measurement program) and ``microcmm demo`` (the whole
chain on a virtual board: flash, daemon, program, results against the artefacts' true values)."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from .. import scene
from ..board import VirtualBoard
from ..board.flash import flash
from ..daemon import Daemon, open_session, zenoh_config
from ..errors import MicroCMMError
from ..estimate import DEFAULT_ESTIMATOR
from ..journal import Journal
from ..link import Link
from ..machine import Machine
from ..measure import LocalProber, ProgramError, acceptance, load, measure, report
from ..measure.remote import DaemonProber
from ..sequencer import Sequencer, ensure_homed
from .output import console

DEMO_PROGRAM = Path(__file__).resolve().parents[1] / "programs" / "demo.toml"
ISO_PROGRAM = DEMO_PROGRAM.with_name("iso10360.toml")
DEMO_TIME_SCALE = 5.0  # the virtual board's clock runs 5x real time: the demo takes about a minute


def register(sub) -> None:
    from . import add_common

    p = sub.add_parser("measure", help="run a measurement program: probe, journal, fit, results table, report")
    p.add_argument("program", help="program file (TOML); see host/docs/measuring.md")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--board", help="pyserial URL of the controller, driven directly")
    how.add_argument("--daemon", metavar="MACHINE_ID", help="drive the machine through its running daemon (zenoh)")
    p.add_argument("--connect", action="append", help="zenoh endpoint of the daemon (default tcp/127.0.0.1:7447)")
    p.add_argument("--journal", default="measure-journal.db", help="SQLite journal (with --board)")
    p.add_argument("--out", help="write the report (Markdown, HTML, PNG, CSV) into this folder")
    p.add_argument("--budget", default="prototype", help="error budget of the reported uncertainty")
    p.add_argument("--check", action="store_true", help="only validate the program against the machine")
    p.add_argument("--home", action="store_true", help="home the machine first if it needs it (with --board)")
    p.add_argument("--deadman-ms", type=int, default=500, help="with --board: the controller stops when the host "
                   "is silent this long, in the board's time (default %(default)s)")
    add_common(p)
    p.set_defaults(run=run_measure, render=render_results)

    p = sub.add_parser("accept", help="acceptance tests: ISO 10360-5 probing error, ISO 10360-2 length errors "
                                      "against the program's MPE statement")
    p.add_argument("program", nargs="?", default=str(ISO_PROGRAM), help="program with an [acceptance] section "
                   "(default: the virtual board's, %(default)s)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--board", help="pyserial URL of the controller, driven directly")
    how.add_argument("--sim", action="store_true", help="on a virtual board carrying the program's artefacts, "
                     "a machine built to the --budget's error sizes")
    p.add_argument("--budget", default="prototype", choices=("prototype", "design"),
                   help="error budget of the uncertainty (and, with --sim, of the virtual machine)")
    p.add_argument("--time-scale", type=float, default=DEMO_TIME_SCALE, help="virtual board time per real time")
    p.add_argument("--home", action="store_true", help="home the machine first if it needs it (with --board)")
    add_common(p)
    p.set_defaults(run=run_accept, render=render_accept)

    p = sub.add_parser("demo", help="the main job: a virtual board with a sphere and a gauge block, flashed, "
                                    "its daemon on zenoh, the demo program measured and reported")
    p.add_argument("--out", default="out/demo", help="report folder (default %(default)s)")
    p.add_argument("--listen", default="tcp/127.0.0.1:7447", help="the daemon's zenoh endpoint (a monitor "
                                                                   "connects here)")
    p.add_argument("--time-scale", type=float, default=DEMO_TIME_SCALE, help="virtual board time per real time")
    add_common(p)
    p.set_defaults(run=run_demo, render=render_results)


def _progress(program, quiet: bool, total: int | None = None):
    """A progress bar on stderr and the runner's per-point callback that advances it."""
    bar = Progress(TextColumn("{task.description:<24}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   console=Console(stderr=True), disable=quiet)
    task = bar.add_task("measuring", total=total or program.n_points)
    return bar, lambda feature, m: bar.update(task, advance=1, description=feature.name + ("" if m.hit else " MISS"))


def run_measure(args) -> dict:
    m = Machine.load(args.machine)
    program = load(args.program, m)  # every refusal here comes before any motion
    if args.check:
        return {"program": program.name, "points": program.n_points, "features": [f.name for f in program.features],
                "valid": True}
    if not (args.board or args.daemon):
        raise MicroCMMError("measure: say where the machine is: --board URL or --daemon MACHINE_ID")
    bar, on_point = _progress(program, args.json)
    with contextlib.ExitStack() as stack:
        if args.board:
            link = stack.enter_context(Link(args.board))
            seq = Sequencer(link, m, budget=args.budget)
            seq.configure(deadman_ms=args.deadman_ms)
            ensure_homed(seq, args.home)
            prober = LocalProber(seq, stack.enter_context(Journal(args.journal)), program.name)
        else:
            s = stack.enter_context(open_session(zenoh_config(connect=args.connect or ["tcp/127.0.0.1:7447"]),
                                                 wait_s=5.0))
            prober = DaemonProber(s, args.daemon, program.name)
            stack.callback(prober.close)
        with bar:
            res = measure(program, prober, m.probe.ball_diameter / 2, on_point,
                          error_model=(m, DEFAULT_ESTIMATOR, args.budget))
    out = res.as_dict()
    if args.out:
        out["report"] = report.write(res, m, args.out, budget=args.budget)
    return out


def run_accept(args) -> dict:
    m = Machine.load(args.machine)
    program = load(args.program, m)
    if program.acceptance is None:
        raise ProgramError(program.source, None, "acceptance", "an acceptance test needs an [acceptance] section")
    n = sum(len(f.points) for f in program.features if f.kind == "sphere") + program.acceptance.length_repeats * sum(
        len(f.points) for d in program.derived for f in program.features if f.name in d.features)
    bar, on_point = _progress(program, args.json, total=n)
    with contextlib.ExitStack() as stack:
        url = args.board
        if args.sim:
            url = stack.enter_context(VirtualBoard(scene.virtual_config(m, args.budget, scene.ISO_WORKPIECES,
                                                                        args.time_scale))).url
        link = stack.enter_context(Link(url))
        seq = Sequencer(link, m, budget=args.budget)
        seq.configure(deadman_ms=int(1000 * args.time_scale) if args.sim else 500)
        ensure_homed(seq, args.sim or args.home)  # a virtual board starts unhomed: home it
        with bar:
            out = acceptance.run(program, LocalProber(seq), m.probe.ball_diameter / 2, on_point)
    out.update(budget=args.budget, board="virtual" if args.sim else args.board)
    return out


def render_accept(r: dict) -> None:
    c = console()
    verdict = lambda ok: "[green]pass[/]" if ok else "[red]FAIL[/]"  # noqa: E731
    c.print(f"[bold]{r['program']}[/] ({r['board']} board, {r['budget']} budget)")
    for p in r["probing"]:
        form = "—" if p["P_FTU_mm"] is None else f"{1e3 * p['P_FTU_mm']:.1f} µm"
        c.print(f"  probing error P_FTU ({p['feature']}, {p['points']} points): {form}, "
                f"MPE {1e3 * p['MPE_mm']:.1f} µm: {verdict(p['pass'])}")
    t = Table(title="length measuring errors (µm)")
    for h in ("length", "repeat", "measured / mm", "error", "U (k=2)", "MPE", "verdict"):
        t.add_column(h, justify="left" if h == "length" else "right")
    for x in r["lengths"]:
        if x["error_mm"] is None:
            t.add_row(x["length"], str(x["repeat"]), "—", "—", "—", "—", verdict(False))
            continue
        t.add_row(x["length"], str(x["repeat"]), f"{x['measured_mm']:.4f}", f"{1e3 * x['error_mm']:+.1f}",
                  f"{1e3 * x['U95_mm']:.1f}", f"±{1e3 * x['MPE_mm']:.1f}", verdict(x["pass"]))
    c.print(t)
    p = r["points"]
    c.print(f"  {p['n']} points against the nominal surfaces: mean |error| {1e3 * p['mean_abs_error_mm']:.1f} µm "
            f"(thesis, 30 points against a master CMM: < {1e3 * p['thesis_mean_error_mm']:.0f} µm), rms "
            f"{1e3 * p['rms_error_mm']:.1f} µm, max {1e3 * p['max_abs_error_mm']:.1f} µm; the error model's mean σ "
            f"{1e3 * p['mean_predicted_sigma_mm']:.1f} µm, {100 * p['within_2_sigma']:.0f} % within 2σ")
    c.print(f"  verdict: {verdict(r['pass'])}")


def run_demo(args) -> dict:
    say = (lambda *a: None) if args.json else console().print
    t0 = time.monotonic()
    m = Machine.load(args.machine)
    program = load(DEMO_PROGRAM, m)
    cfg = scene.virtual_config(m, "prototype", scene.WORKPIECES, args.time_scale)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "journal.db"
    journal.unlink(missing_ok=True)
    say(f"[bold]1[/] virtual board: the firmware on the MicroPython unix port, a simulated machine that differs "
        f"from [italic]{m.name}[/] as a built machine does; its clock runs {args.time_scale:g}x real time")
    with VirtualBoard(cfg, deploy=False) as board:
        say(f"[bold]2[/] flashing {board.url} with mpremote …")
        f = flash(board.url)
        say(f"  {f['files']} files, {f['bytes']} bytes, verified by SHA-256")
        listen = args.listen
        daemon = Daemon(board.url, m, "demo", zenoh_config(listen=[listen]), journal=journal,
                        deadman_ms=int(1000 * args.time_scale), speed_mm_s=3.0, probe_speed_mm_s=1.0)
        stop = threading.Event()
        t = threading.Thread(target=daemon.run, args=(stop,), daemon=True)
        t.start()
        say(f"[bold]3[/] daemon for machine [bold]demo[/] on zenoh {listen}; watch it live from another terminal: "
            f"[bold].venv/bin/microcmm monitor demo[/]")
        try:
            with open_session(zenoh_config(connect=[listen])) as s:
                prober = DaemonProber(s, "demo", program.name)
                _wait_link(prober)
                say("[bold]4[/] homing …")
                prober.home()
                say(f"[bold]5[/] measuring [italic]{program.name}[/]: {program.n_points} points")
                bar, on_point = _progress(program, args.json)
                t_measure = time.monotonic()
                with bar:
                    res = measure(program, prober, m.probe.ball_diameter / 2, on_point,
                                  error_model=(m, DEFAULT_ESTIMATOR, "prototype"))
                t_measure = time.monotonic() - t_measure
                prober.close()
        finally:
            stop.set()
            t.join(timeout=5)
    result = res.as_dict()
    result["report"] = report.write(res, m, out, truth=scene.TRUTH)
    result["truth"] = scene.TRUTH
    result["wall_s"] = time.monotonic() - t0
    result["measure_s"] = t_measure
    result["points_per_minute"] = 60 * program.n_points / t_measure
    result["time_scale"] = args.time_scale
    result["journal"] = str(journal)
    return result


def _wait_link(prober, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(Exception):
            if prober.ask("status", timeout=1)["ok"]["link"] == "up":
                return
        time.sleep(0.2)
    raise SystemExit("the daemon did not reach the virtual board")


def render_results(r: dict) -> None:
    c = console()
    if "valid" in r:
        c.print(f"{r['program']}: valid, {r['points']} points on {len(r['features'])} features")
        return
    truth = r.get("truth")
    t = Table(title=f"{r['program']} (mm)")
    for h in report.headers(truth is not None)[:-1]:  # notes only in the report: the table fits a terminal
        t.add_column(h, justify="left" if h in ("feature", "characteristic") else "right", overflow="fold")
    for cells in report.rows_table(r["rows"], truth):
        t.add_row(*cells[:-1])
    c.print(t)
    for f in r["features"]:
        c.print(f"  {f['name']}: {f['points']} points" + (f", {f['missed']} missed" if f["missed"] else "")
                + (f" — {f['error']}" if f["error"] else f", rms residual {1e3 * f['rms_mm']:.1f} µm"))
    if "report" in r:
        c.print(f"report: {r['report']['markdown']} and {r['report']['html']} (figures, CSV beside)")
    if "wall_s" in r:
        c.print(f"journal: {r['journal']}; demo wall time {r['wall_s']:.0f} s, of it measuring {r['measure_s']:.0f} s "
                f"({r['points_per_minute']:.0f} points per minute, the board's clock at {r['time_scale']:g}x)")
    sys.stdout.flush()

