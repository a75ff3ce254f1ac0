"""The main job, as a library call: a virtual board carrying the demo's artefacts, flashed with
mpremote, its daemon on zenoh, the demo program measured through the daemon, and the report
with the results against the artefacts' true values (:mod:`microcmm.scene`).

``run(machine, out)`` returns the results (``MeasurementResult.as_dict()`` plus the report's
paths, the truth and the timings); ``say(text)`` hears each step, ``progress(n_points)`` returns
``(context manager, on_point)`` for a progress display."""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

from . import programs, scene
from .board import VirtualBoard
from .board.flash import flash
from .daemon import Daemon, open_session, zenoh_config
from .errors import MicroCMMError
from .estimate import DEFAULT_ESTIMATOR
from .measure import load, measure, report
from .measure.remote import DaemonProber

TIME_SCALE = 5.0  # the virtual board's clock runs 5x real time: the demo takes about a minute
LISTEN = "tcp/127.0.0.1:7447"
MACHINE_ID = "demo"


def run(machine, out, listen: str = LISTEN, time_scale: float = TIME_SCALE, say=None, progress=None) -> dict:
    """The whole chain on a virtual board (``out``: the report's folder, made if missing)."""
    say = say or (lambda text: None)
    t0 = time.monotonic()
    program = load(programs.path("demo"), machine)
    cfg = scene.virtual_config(machine, "prototype", scene.WORKPIECES, time_scale)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "journal.db"
    journal.unlink(missing_ok=True)
    say(f"1 virtual board: the firmware on the MicroPython unix port, a simulated machine that differs from "
        f"{machine.name} as a built machine does; its clock runs {time_scale:g}x real time")
    with VirtualBoard(cfg, deploy=False) as board:
        say(f"2 flashing {board.url} with mpremote …")
        f = flash(board.url)
        say(f"  {f['files']} files, {f['bytes']} bytes, verified by SHA-256")
        daemon = Daemon(board.url, machine, MACHINE_ID, zenoh_config(listen=[listen]), journal=journal,
                        deadman_ms=int(1000 * time_scale), speed_mm_s=3.0, probe_speed_mm_s=1.0)
        stop = threading.Event()
        t = threading.Thread(target=daemon.run, args=(stop,), daemon=True)
        t.start()
        say(f"3 daemon for machine {MACHINE_ID} on zenoh {listen}; watch it live from another terminal: "
            f".venv/bin/microcmm monitor {MACHINE_ID}")
        try:
            with open_session(zenoh_config(connect=[listen])) as s:
                prober = DaemonProber(s, MACHINE_ID, program.name)
                _wait_link(prober)
                say("4 homing …")
                prober.home()
                say(f"5 measuring {program.name}: {program.n_points} points")
                bar, on_point = progress(program.n_points) if progress else (contextlib.nullcontext(), None)
                t_measure = time.monotonic()
                with bar:
                    res = measure(program, prober, machine.probe.ball_diameter / 2, on_point,
                                  error_model=(machine, DEFAULT_ESTIMATOR, "prototype"))
                t_measure = time.monotonic() - t_measure
                prober.close()
        finally:
            stop.set()
            t.join(timeout=5)
    result = res.as_dict()
    result["report"] = report.write(res, machine, out, truth=scene.TRUTH)
    result.update(truth=scene.TRUTH, wall_s=time.monotonic() - t0, measure_s=t_measure,
                  points_per_minute=60 * program.n_points / t_measure, time_scale=time_scale, journal=str(journal))
    return result


def _wait_link(prober, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(Exception):
            if prober.ask("status", timeout=1)["ok"]["link"] == "up":
                return
        time.sleep(0.2)
    raise MicroCMMError(f"the daemon did not reach the virtual board within {timeout_s:g} s")
