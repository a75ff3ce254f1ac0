"""The clock model: controller ticks to host time, with the uncertainty of the brackets."""

from __future__ import annotations

import numpy as np
import pytest

from microcmm.clock import WRAP, ClockModel


def test_the_model_recovers_rate_and_offset_across_a_wrap():
    rng = np.random.default_rng(3)
    rate, start = 5e6, WRAP - 3_000_000  # a board clock 5x real time, wrapping within a second
    c = ClockModel()
    for k in range(40):
        t_true = 10.0 + 0.05 * k
        tick = int(start + rate * (t_true - 10.0)) % WRAP
        before, after = rng.uniform(0, 2e-3, 2)  # the query's way out and the reply's way back
        c.add(t_true - before, t_true + after, tick)
    assert c.rate == pytest.approx(rate, rel=1e-3)
    t, u = c.host_time(int(start + rate * 1.0) % WRAP)
    assert abs(t - 11.0) < 3 * u and u < 2e-3
    t_old, _ = c.host_time(int(start + rate * 0.5) % WRAP)  # a tick from before the newest query
    assert t_old == pytest.approx(10.5, abs=3e-3)


def test_the_model_needs_two_queries():
    c = ClockModel()
    c.add(0.0, 0.001, 100)
    with pytest.raises(ValueError, match="two"):
        c.host_time(100)
