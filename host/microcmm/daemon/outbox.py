"""What the daemon says that must arrive: events and points, in order, never on the serial thread.

zenoh's default for a ``put`` is congestion control DROP at priority DATA: the same queue as the
telemetry, so under load (a busy 2-core machine) a fault event or an action's "done" could be
dropped while state samples got through, and a client waited for a report that never came.
These puts block instead (BLOCK) at a priority above the telemetry (zenoh keeps a queue per
priority), and ``express`` (not batched: they are rare and someone waits for each). BLOCK may
stall behind a slow subscriber, so the puts happen on the outbox's own thread; the link thread
only queues them (its reads never wait on zenoh).
"""

from __future__ import annotations

import queue
import threading

import zenoh

DRAIN_S = 2.0  # at close, what is queued still goes out for this long


class Outbox:
    """``put(key, text)`` returns at once; one thread publishes, in the order queued."""

    def __init__(self, session: zenoh.Session, say=None):
        self.session, self.say = session, say or (lambda text: None)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="outbox", daemon=True)
        self._thread.start()

    def put(self, key: str, payload: str) -> None:
        self._queue.put((key, payload))

    def close(self) -> None:
        """Publish what is queued (at most ``DRAIN_S``), then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout=DRAIN_S)

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            key, payload = item
            try:
                self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK,
                                 priority=zenoh.Priority.INTERACTIVE_HIGH, express=True)
            except zenoh.ZError as exc:  # a closing session: nothing more can be said
                self.say(f"could not publish on {key}: {exc}")
