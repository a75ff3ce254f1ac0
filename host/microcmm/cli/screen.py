"""The monitor's status screen on a terminal: one row per machine, the latest events below.

Used by ``microcmm monitor`` when stdout is a terminal (and neither ``--json`` nor ``--count``):
a pipe or a log gets the same facts as lines.
"""

from __future__ import annotations

import time
from collections import deque

from rich.console import Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from ..daemon.schema import state_words

LOG_LINES = 12


class Screen:
    """``with Screen(where) as screen: screen.update(kind, machine, payload, words)``."""

    def __init__(self, where: str):
        self.where = where
        self.rows: dict[str, dict] = {}
        self.log: deque[str] = deque(maxlen=LOG_LINES)
        self.t0 = time.monotonic()
        self.live = Live(self._render(), auto_refresh=True, refresh_per_second=4, transient=False)

    def __enter__(self) -> Screen:
        self.live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.live.__exit__(*exc)

    def update(self, kind: str, machine: str, payload: dict, words: str) -> None:
        row = self.rows.setdefault(machine, {"alive": "?", "state": "", "point": "", "fault": "", "stats": ""})
        if kind in ("appeared", "vanished"):
            row["alive"] = "up" if kind == "appeared" else "gone"
        elif kind == "state":
            row["state"] = state_words(payload)
        elif kind == "point":
            row["point"] = words
        elif kind == "fault":
            row["fault"] = words
        elif kind == "stats":
            row["stats"] = words
        if kind not in ("state", "stats"):
            self.log.append(f"{time.strftime('%H:%M:%S')} {machine}: {words}")
        self.live.update(self._render())

    def _render(self):
        if not self.rows:
            wait = time.monotonic() - self.t0
            return Text(f"connecting to {self.where} … no machine seen" + (f" ({wait:.0f} s)" if wait > 1 else ""))
        table = Table(title=f"microcmm machines on {self.where}", expand=True)
        for col in ("machine", "link", "state", "last point", "controller", "fault"):
            table.add_column(col)
        for mid, row in sorted(self.rows.items()):
            table.add_row(mid, row["alive"], row["state"], row["point"], row["stats"],
                          Text(row["fault"], style="bold red"))
        return Group(table, Text("\n".join(self.log)))

    def tick(self) -> None:
        """Refresh what changes with time alone (the connecting line)."""
        if not self.rows:
            self.live.update(self._render())
