"""The ``microcmm`` command line: one module per command group, each with ``register(sub)``.

Every command that reports results takes ``--json`` and then prints one JSON document on
stdout; errors go to stderr (or, with ``--json``, as ``{"error": ...}``) with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from ..errors import MicroCMMError
from . import board, calibrate, control, daemon, errors, kinematics, measure, proto, workspace

GROUPS = (kinematics, workspace, errors, calibrate, board, daemon, control, measure, proto)


def main(argv=None) -> int:
    """Entry point of the ``microcmm`` console script."""
    parser = argparse.ArgumentParser(prog="microcmm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    args = parser.parse_args(argv)
    try:
        result = args.run(args)
    except MicroCMMError as exc:
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc), "type": type(exc).__name__}))
        else:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    if result is None:  # long-running commands (a board, a daemon) print as they go
        return 0
    if getattr(args, "json", False):
        print(json.dumps(result, indent=2))
    else:
        args.render(result)
    return 0


def add_common(parser: argparse.ArgumentParser) -> None:
    """Options every command has: the machine file and JSON output."""
    parser.add_argument("--machine", metavar="FILE", help="machine file (default: the shipped prototype)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
