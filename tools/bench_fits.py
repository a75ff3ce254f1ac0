#!/usr/bin/env python3
"""Feature-fit time for 10^4 points per feature type, with the points' covariances propagated.

    .venv/bin/python tools/bench_fits.py [--n 10000] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from microcmm.measure.kinds import KINDS


def samples(kind: str, n: int, rng) -> np.ndarray:
    """``(n, 3)`` points (mm) on a feature of each kind, 2 µm noise."""
    a, t = rng.uniform(0, 2 * np.pi, n), rng.uniform(-10, 10, n)
    shapes = {
        "point": np.zeros((n, 3)),
        "line": np.stack((t, 0.5 * t, 0.2 * t), -1),
        "plane": np.stack((t, rng.uniform(-10, 10, n), np.zeros(n)), -1),
        "circle": np.stack((8 * np.cos(a), 8 * np.sin(a), np.zeros(n)), -1),
        "sphere": 8 * rng.normal(size=(n, 3)) / np.linalg.norm(rng.normal(size=(n, 3)), axis=1, keepdims=True),
        "cylinder": np.stack((8 * np.cos(a), 8 * np.sin(a), t), -1),
        "cone": np.stack(((15 + t) * np.tan(0.4) * np.cos(a), (15 + t) * np.tan(0.4) * np.sin(a), t), -1),
    }
    P = shapes[kind]
    if kind == "sphere":
        P = 8 * P / np.linalg.norm(P, axis=1, keepdims=True)
    return P + [20.0, -10.0, 40.0] + rng.normal(0, 2e-3, (n, 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    cov = np.broadcast_to(np.eye(3) * 4e-6, (args.n, 3, 3))
    out = {}
    for kind, fit in ((k, v.fit) for k, v in KINDS.items()):
        P = samples(kind, args.n, rng)
        best = np.inf
        for _ in range(5):
            t = time.perf_counter()
            f = fit(P, cov)
            best = min(best, time.perf_counter() - t)
        out[kind] = {"ms": best * 1e3, "rms_um": f.rms * 1e3}
    if args.json:
        print(json.dumps({"n": args.n, "fits": out}))
        return
    print(f"fit time, {args.n} points each, covariance propagated (best of 5):")
    for kind, r in out.items():
        print(f"  {kind:9s} {r['ms']:8.2f} ms   rms residual {r['rms_um']:.2f} µm")


if __name__ == "__main__":
    main()
