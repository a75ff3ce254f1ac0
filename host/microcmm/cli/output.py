"""The terminal output of every command (rich), never wrapping sentences mid-line."""

from __future__ import annotations

from rich.console import Console


def console() -> Console:
    """A console on stdout; long lines are left to the terminal so logs stay greppable."""
    return Console(soft_wrap=True)
