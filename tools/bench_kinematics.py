#!/usr/bin/env python3
"""Kinematics throughput on one core: vectorised batch against the thesis's per-point way.

Prints points/s for the DPKM, the forward model and the IPKM on a batch of 10^6 envelope
points, beside per-point baselines measured in the same run: the thesis's closed-form DPKM
(eq. 12–22) and ``scipy.optimize.fsolve`` per point for the IPKM (App. B-2).

    .venv/bin/python tools/bench_kinematics.py [--n 1000000] [--json]
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"  # one core, as the figures are quoted

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from microcmm import Machine  # noqa: E402
from microcmm.kinematics import thesis  # noqa: E402


def rate(fn, n: int, repeat: int = 3) -> float:
    """Best of ``repeat`` runs of ``fn()``, as items per second."""
    best = min(_timed(fn) for _ in range(repeat))
    return n / best


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="batch size (points)")
    ap.add_argument("--baseline-n", type=int, default=2000, help="points for the per-point baselines")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    m = Machine.load()
    lo, hi = m.envelope_bounds
    P = lo + np.random.default_rng(0).random((args.n, 3)) * (hi - lo)
    z, l = m.inverse(P)
    pv = m.pivots(z)
    nb = args.baseline_n
    pb, lb = pv[:nb].tolist(), l[:nb].tolist()

    r = {
        "n": args.n,
        "dpkm_per_s": rate(lambda: m.dpkm(z, l), args.n),
        "forward_per_s": rate(lambda: m.forward(z), args.n),
        "ipkm_per_s": rate(lambda: m.inverse(P), args.n),
        "dpkm_closed_form_per_point_per_s": rate(
            lambda: [thesis.dpkm_closed_form(pb[k], lb[k]) for k in range(nb)], nb),
        "ipkm_fsolve_per_point_per_s": rate(lambda: [thesis.ipkm_fsolve(m, P[k]) for k in range(nb // 10)],
                                            nb // 10, repeat=1),
    }
    r["dpkm_ratio"] = r["dpkm_per_s"] / r["dpkm_closed_form_per_point_per_s"]
    r["ipkm_ratio"] = r["ipkm_per_s"] / r["ipkm_fsolve_per_point_per_s"]
    if args.json:
        print(json.dumps(r, indent=2))
        return
    print(f"batch of {args.n:,} envelope points, one core")
    print(f"DPKM     {r['dpkm_per_s']:12.3e} points/s   closed form per point "
          f"{r['dpkm_closed_form_per_point_per_s']:.3e}/s   ratio {r['dpkm_ratio']:.0f}x")
    print(f"forward  {r['forward_per_s']:12.3e} points/s")
    print(f"IPKM     {r['ipkm_per_s']:12.3e} points/s   fsolve per point "
          f"{r['ipkm_fsolve_per_point_per_s']:.3e}/s   ratio {r['ipkm_ratio']:.0f}x")


if __name__ == "__main__":
    main()
