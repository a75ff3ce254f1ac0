"""The terminal output of every command (rich), never wrapping sentences mid-line."""

from __future__ import annotations

import sys

from rich.console import Console

LOG_WIDTH = 140  # into a file or a pipe (CI logs, `make demo > log`), tables get room rather than 80 columns


def console() -> Console:
    """A console on stdout; long lines are left to the terminal so logs stay greppable."""
    return Console(soft_wrap=True, width=None if sys.stdout.isatty() else LOG_WIDTH)
