"""``microcmm status|home|stop|clear-fault|move|jog|where ID``: one machine's daemon, by its client library."""

from __future__ import annotations

import contextlib

from .args import DEFAULT_ENDPOINT, add_json, add_zenoh, count, positive, triple
from .output import console


def register(sub) -> None:
    def command(name, help_text, run):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("machine_id", metavar="ID", help="machine id (as the daemon's --id)")
        add_zenoh(p)
        add_json(p)
        p.set_defaults(run=run, render=_render)
        return p

    command("status", "the daemon's view of a machine: link, position, state, fault, running action",
            lambda a: _with(a, lambda c: c.status()))
    command("where", "the tip now as the machine measures it (mm) and its covariance",
            lambda a: _with(a, lambda c: c.where()))
    command("home", "home the machine and wait until it is homed", lambda a: _with(a, lambda c: c.home()))
    command("stop", "stop the machine now (also ends a running action)", lambda a: _with(a, lambda c: c.stop()))
    p = command("clear-fault", "clear the controller's latched fault",
                lambda a: _with(a, lambda c: c.clear_fault(a.code)))
    p.add_argument("--code", type=int, default=0, help="the fault code to clear (default 0: any)")
    p = command("move", "move the tip to X Y Z (mm) and wait for the result",
                lambda a: _with(a, lambda c: c.move(a.target, a.tol, a.strategy)))
    triple(p, "target", "X Y Z", "target tip x y z (mm)")
    p.add_argument("--tol", type=positive, default=0.005, help="tolerance (mm, default %(default)s)")
    p.add_argument("--strategy", choices=("coordinated", "sequential"), default=None)
    p = command("jog", "run the motors at VA VB VC (mm/s) for --ms milliseconds",
                lambda a: _with(a, lambda c: c.jog(a.speed, a.ms)))
    triple(p, "speed", "VA VB VC", "motor speeds a b c (mm/s)")
    p.add_argument("--ms", type=count, default=200, help="duration (ms, default %(default)s)")


def _with(args, call):
    from ..daemon import open_session, zenoh_config
    from ..daemon.client import DaemonClient
    from ..daemon.session import machine_key

    cfg = zenoh_config(connect=args.connect or (None if args.zenoh_config else [DEFAULT_ENDPOINT]),
                       config_file=args.zenoh_config)
    with open_session(cfg, wait_s=5.0) as s:
        with contextlib.closing(DaemonClient(s, machine_key(args.machine_id))) as client:
            return call(client)


def _render(result) -> None:
    out = console()
    if isinstance(result, dict):
        body = result.get("ok", result)
        if isinstance(body, dict):
            for k, v in body.items():
                out.print(f"{k}: {v}")
            return
        out.print(str(body))
        return
    out.print(str(result))
