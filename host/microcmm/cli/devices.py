"""``microcmm devices zaber URL``: commission a Zaber chain (list, renumber, home, move one stage)."""

from __future__ import annotations

import argparse

from .args import add_common, count, finite
from .output import console, table


def stage(text: str) -> int:
    """A stage number on the chain (0: every stage)."""
    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= 254:
        raise argparse.ArgumentTypeError(f"a stage number 0…254 (0: all), got {text!r}")
    return n


def register(sub) -> None:
    p = sub.add_parser("devices", help="the machine's own devices, before the controller drives them")
    dsub = p.add_subparsers(dest="devices_command", required=True, metavar="DEVICE")
    q = dsub.add_parser("zaber", help="a Zaber T-LSR chain on a serial port: renumber it and list its stages "
                        "(device id, firmware, position, status); home or move one stage")
    q.add_argument("url", help="the chain's serial port: /dev/ttyUSB0, or socket://HOST:PORT "
                   "(microcmm board zaber serves an emulated chain)")
    q.add_argument("--home", type=stage, metavar="N", help="home stage N (0: all) after listing")
    q.add_argument("--move", nargs=2, metavar=("N", "MM"), help="move stage N to MM above its home (mm) after listing")
    q.add_argument("--baud", type=count, default=9600, help="baud rate (default 9600, the T-series' own)")
    add_common(q)
    q.set_defaults(run=run_zaber, render=render_zaber)


def run_zaber(args) -> dict:
    from ..devices.zaber import Chain, DeviceError
    from .args import machine

    with Chain(args.url, baud=args.baud) as chain:
        out = {"url": args.url, "stages": [s.as_dict() for s in chain.survey()]}
        numbers = [s["number"] for s in out["stages"]]
        if args.home is not None:
            targets = numbers if args.home == 0 else [args.home]
            out["homed"] = {n: chain.home(n) for n in targets}
        if args.move is not None:
            n, mm = int(args.move[0]), finite(args.move[1])
            if n not in numbers:
                raise DeviceError(f"--move: stage {n} is not on the chain (stages {numbers})")
            microstep = machine(args).motor.microstep
            out["moved"] = {"stage": n, "target_mm": mm, "position": chain.move(n, round(mm / microstep)),
                            "microstep_mm": microstep}
        return out


def render_zaber(r: dict) -> None:
    t = table("stage", "device id", "firmware", "position (microsteps)", "status", "speed (data)",
              "acceleration (data)", title=f"Zaber chain on {r['url']}")
    for s in r["stages"]:
        t.add_row(str(s["number"]), str(s["device_id"]), s["firmware"], str(s["position"]), s["status"],
                  str(s["speed"]), str(s["acceleration"]))
    c = console()
    c.print(t)
    for n, pos in r.get("homed", {}).items():
        c.print(f"stage {n} homed: position {pos}")
    if "moved" in r:
        m = r["moved"]
        c.print(f"stage {m['stage']} moved to {m['position']} microsteps ({m['position'] * m['microstep_mm']:.4f} mm)")
