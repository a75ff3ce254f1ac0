"""A fault-injecting byte relay for the conformance tests: frames in, damaged frames out.

Each frame gets at most one fault, drawn with the given probabilities, and every fault is
counted, so a test can check that the receiver's counters account for each one.
"""

from __future__ import annotations

import random

FAULTS = ("drop", "flip", "drop_byte", "truncate", "duplicate", "reorder", "garbage", "oversize")


class FaultyPipe:
    """Reassembles the frames of one direction and passes them on, some of them damaged."""

    def __init__(self, seed: int, probabilities: dict[str, float]):
        self.rng = random.Random(seed)
        self.p = probabilities
        self.count = dict.fromkeys(FAULTS, 0)
        self.frames = 0
        self._buf = b""
        self._held = None

    def __call__(self, data: bytes) -> bytes:
        self._buf += data
        *bodies, self._buf = self._buf.split(b"\x00")
        out = bytearray()
        for body in bodies:
            if body:
                self.frames += 1
                out += self._pass(body)
        return bytes(out)

    def flush(self) -> bytes:
        """The frame still held for reordering, at the end: with nothing after it, it was not reordered."""
        if self._held is None:
            return b""
        held, self._held = self._held, None
        self.count["reorder"] -= 1
        return self._wrap(held)

    def _wrap(self, body: bytes) -> bytes:
        return b"\x00" + body + b"\x00"

    def _pass(self, body: bytes) -> bytes:
        if self._held is not None:  # the frame after a held one goes first, undamaged
            held, self._held = self._held, None
            return self._wrap(body) + self._wrap(held)
        fault = self._draw()
        if fault is None:
            return self._wrap(body)
        self.count[fault] += 1
        rng = self.rng
        if fault == "drop":
            return b""
        if fault == "flip":
            i = rng.randrange(len(body))
            return self._wrap(body[:i] + bytes([body[i] ^ (1 << rng.randrange(8))]) + body[i + 1:])
        if fault == "drop_byte":
            i = rng.randrange(len(body))
            return self._wrap(body[:i] + body[i + 1:])
        if fault == "truncate":
            return self._wrap(body[:rng.randrange(1, len(body))])
        if fault == "duplicate":
            return self._wrap(body) * 2
        if fault == "reorder":
            self._held = body
            return b""
        size = rng.randrange(3, 40) if fault == "garbage" else 600
        junk = bytes(rng.randrange(1, 256) for _ in range(size))
        return self._wrap(junk) + self._wrap(body)

    def _draw(self):
        r = self.rng.random()
        for fault in FAULTS:
            r -= self.p.get(fault, 0.0)
            if r < 0:
                return fault
        return None
