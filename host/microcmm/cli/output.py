"""The terminal output of every command (rich), never wrapping sentences mid-line.

rich is imported when something is printed, not when the parser is built."""

from __future__ import annotations

import sys

LOG_WIDTH = 140  # into a file or a pipe (CI logs, `make demo > log`), tables get room rather than 80 columns


def console(stderr: bool = False):
    """A rich console on stdout (or stderr); long lines are left to the terminal so logs stay greppable."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    return Console(soft_wrap=True, width=None if stream.isatty() else LOG_WIDTH, stderr=stderr)


def table(*headers: str, **kw):
    """A rich table with these column headers."""
    from rich.table import Table

    return Table(*headers, **kw)
