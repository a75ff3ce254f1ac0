"""The daemon's states, as small machines that refuse what cannot happen (h11's ``_state.py``).

Three of them, each changed only by its transition methods, each a pure object (no I/O, no
zenoh), so every path is unit-tested on its own:

- ``LinkState``: ``down`` → ``up`` → ``down``;
- ``PositionState``: what the machine's position is worth. ``unknown`` (needs homing) until
  homing ends or a reconnection re-establishes it from the lasers; ``homing`` while the
  controller homes (its own state: the position is not known yet); ``homed``;
  ``re-established``; ``lost`` (the lasers disagree with the step counts);
- ``ActionSlot``: at most one action (home, move, probe, jog) accepted at a time; a command
  that finds it taken is refused as busy, never queued where nobody can see it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from ..errors import MicroCMMError


class StateError(MicroCMMError, RuntimeError):
    """An event that the current state does not allow (the caller's bug, or a refused command)."""


class _Machine:
    """A named state and a table of (state, event) -> new state; anything else is refused."""

    TRANSITIONS: dict[tuple[str, str], str] = {}
    INITIAL = ""

    def __init__(self):
        self.state = self.INITIAL

    def _go(self, event: str) -> str:
        new = self.TRANSITIONS.get((self.state, event)) or self.TRANSITIONS.get(("*", event))
        if new is None:
            raise StateError(f"{type(self).__name__}: {event!r} is not possible while {self.state!r}")
        self.state = new
        return new

    def allows(self, event: str) -> bool:
        return (self.state, event) in self.TRANSITIONS or ("*", event) in self.TRANSITIONS


class LinkState(_Machine):
    INITIAL = "down"
    TRANSITIONS = {("down", "connected"): "up", ("*", "disconnected"): "down"}

    def connected(self) -> str:
        return self._go("connected")

    def disconnected(self) -> str:
        return self._go("disconnected")

    @property
    def up(self) -> bool:
        return self.state == "up"


# what a (re)connection found: the controller not homed, its lasers disagreeing with its steps,
# or both agreeing
RESTORED = {"needs homing": "unknown", "lost": "lost", "re-established": "re-established"}
KNOWN = ("homed", "re-established")


class PositionState(_Machine):
    INITIAL = "unknown"
    TRANSITIONS = {
        **{("*", f"connected:{verdict}"): state for verdict, state in RESTORED.items()},
        ("*", "disconnected"): "unknown",
        **{(s, "home_started"): "homing" for s in ("unknown", "lost", "homed", "re-established")},
        ("homing", "home_done"): "homed",
        ("homing", "home_failed"): "unknown",
        **{(s, "unhomed"): "unknown" for s in ("unknown", "lost", "homed", "re-established")},
    }

    def connected(self, verdict: str) -> str:
        """After a (re)connection: ``verdict`` is "needs homing", "lost" or "re-established"."""
        if verdict not in RESTORED:
            raise StateError(f"PositionState: unknown verdict {verdict!r}")
        return self._go(f"connected:{verdict}")

    def disconnected(self) -> str:
        return self._go("disconnected")

    def home_started(self) -> str:
        return self._go("home_started")

    def home_done(self) -> str:
        return self._go("home_done")

    def home_failed(self) -> str:
        return self._go("home_failed")

    def unhomed(self) -> str:
        """The controller says an axis is not homed (it restarted, or a fault cleared its zero)."""
        return self._go("unhomed")

    @property
    def known(self) -> bool:
        return self.state in KNOWN

    @property
    def words(self) -> str:
        """The state as a person reads it."""
        return {"unknown": "needs homing"}.get(self.state, self.state)


@dataclass
class Action:
    """One accepted action: its number, verb and checked arguments (wire-free units: mm, mm/s, ms)."""

    n: int
    verb: str
    args: dict
    cancelled: threading.Event = field(default_factory=threading.Event)

    def summary(self) -> dict:
        return {"action": self.n, "verb": self.verb}


class ActionSlot:
    """At most one action at a time, thread-safe: ``take`` on the zenoh side, ``release`` when it ends."""

    def __init__(self):
        self._lock = threading.Lock()
        self.current: Action | None = None
        self.count = 0

    def take(self, verb: str, args: dict) -> Action:
        """The new action, numbered; StateError (busy) while another one is accepted or running."""
        with self._lock:
            if self.current is not None:
                raise StateError(f"busy: action {self.current.n} ({self.current.verb}) is running; "
                                 f"stop it or wait for its report")
            self.count += 1
            self.current = Action(self.count, verb, args)
            return self.current

    def release(self, action: Action) -> None:
        with self._lock:
            if self.current is not action:
                raise StateError(f"ActionSlot: action {action.n} is not the current one")
            self.current = None

    def cancel(self) -> Action | None:
        """Mark the current action cancelled (stop): it ends at its next step; returns it."""
        with self._lock:
            if self.current is not None:
                self.current.cancelled.set()
            return self.current
