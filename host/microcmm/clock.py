"""The clock model: controller ticks (µs, u32, wrapping) -> host time (s, ``time.monotonic``),
with its uncertainty.

Each clock query brackets one controller tick between the host's send and receive instants
(the tick was read somewhere inside that round trip). The model is the line
``t_host = t0 + (tick − tick0) / rate`` fitted to the midpoints of the recent brackets,
weighted by their width (the narrow ones say most); a tick's host time has the uncertainty of
a bracket (uniform over its half-width: w / √3 for half-width w) and of the fit. A board whose
clock runs fast or slow (the virtual board's time scale, a crystal's ppm) shows as the rate.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

WRAP = 2**32


class ClockModel:
    """``add(t_send, t_recv, tick)`` after each query; ``host_time(tick) -> (t, u)`` in s."""

    def __init__(self, window: int = 64):
        self.brackets: deque = deque(maxlen=window)  # (unwrapped tick, midpoint s, half-width s)
        self._last = None  # last raw tick and its unwrapped value
        self.t0 = self.tick0 = None
        self.rate = None  # ticks per host second (1e6 for a true-µs clock)
        self.u_fit = math.inf

    def unwrap(self, tick: int) -> int:
        """A wrapping u32 tick as a count that keeps growing (ticks within half a wrap of the last)."""
        if self._last is None:
            self._last = (tick, tick)
        raw, full = self._last
        d = (tick - raw + WRAP // 2) % WRAP - WRAP // 2
        self._last = (tick, full + d)
        return full + d

    def add(self, t_send: float, t_recv: float, tick: int) -> None:
        """One clock query answered: ``tick`` was read between ``t_send`` and ``t_recv`` (host s)."""
        self.brackets.append((self.unwrap(tick), 0.5 * (t_send + t_recv), 0.5 * (t_recv - t_send)))
        self._fit()

    def _fit(self) -> None:
        b = np.array(self.brackets, dtype=float)
        if len(b) < 2 or np.ptp(b[:, 0]) == 0:
            return
        T, t, w = b[:, 0] - b[-1, 0], b[:, 1], np.maximum(b[:, 2], 1e-6)
        W = 1.0 / w**2
        A = np.column_stack((np.ones_like(T), T))
        coef, *_ = np.linalg.lstsq(A * np.sqrt(W)[:, None], t * np.sqrt(W), rcond=None)
        self.t0, self.tick0, self.rate = float(coef[0]), float(b[-1, 0]), 1.0 / float(coef[1])
        res = t - A @ coef
        self.u_fit = float(np.sqrt(np.sum(W * res**2) / np.sum(W))) if len(b) > 2 else float(np.min(w))

    @property
    def ready(self) -> bool:
        return self.rate is not None

    def host_time(self, tick: int) -> tuple[float, float]:
        """Host time (s) of controller ``tick`` and its standard uncertainty (s)."""
        if not self.ready:
            raise ValueError("the clock model needs two answered queries first")
        raw, full = self._last  # unwrapped near the newest query's tick, without moving it
        T = full + (tick - raw + WRAP // 2) % WRAP - WRAP // 2
        half = min(b[2] for b in self.brackets)
        return self.t0 + (T - self.tick0) / self.rate, math.hypot(half / math.sqrt(3), self.u_fit)
