"""Chunked evaluation of batched kinematics.

A kinematic function on a million points allocates dozens of temporaries of 8–72 MB;
each is fresh memory whose page faults cost more than the arithmetic. Cut into chunks of
16 384 points, the temporaries stay in the CPU cache and the allocator reuses them, which
makes the batched functions two to three times faster.
"""

from __future__ import annotations

import math

import numpy as np

CHUNK = 16384


def chunked(fn, *arrays, chunk: int = CHUNK):
    """Apply ``fn`` to slices of ``arrays`` (each ``(..., k)`` or None) along their leading axes.

    The leading shapes broadcast together; ``fn`` gets 2-D slices ``(n, k)`` and returns a
    tuple of arrays whose first axis is ``n``; the results come back with the batch shape.
    """
    shape = np.broadcast_shapes(*(np.shape(a)[:-1] for a in arrays if a is not None))
    flat = [None if a is None else
            np.broadcast_to(a, shape + np.shape(a)[-1:]).reshape(-1, np.shape(a)[-1]) for a in arrays]
    n = math.prod(shape)
    outs = None
    for start in range(0, max(n, 1), chunk):
        part = fn(*(None if a is None else a[start:start + chunk] for a in flat))
        if outs is None:
            outs = [np.empty((n,) + np.shape(x)[1:], dtype=np.asarray(x).dtype) for x in part]
        for out, x in zip(outs, part, strict=True):
            out[start:start + chunk] = x
    return tuple(out.reshape(shape + out.shape[1:]) for out in outs)
