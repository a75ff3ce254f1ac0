#!/usr/bin/env python3
"""Error-model throughput on one core, beside per-point baselines written the way the thesis
did it (App. B-4, B-5), measured in the same run.

    .venv/bin/python tools/bench_errors.py [--points 100000] [--draws 1000000] [--json]

- AM: points/s of the batched complex-step AM (24 sources) for each estimator; baseline:
  sympy's symbolic derivatives of the closed-form DPKM (thesis eq. 12–22) w.r.t. the pivot
  coordinates and leg lengths, substituted point by point.
- MC: estimator evaluations/s of the chunked Monte-Carlo, on the compiled path (numba, where
  the estimator has one) and on the NumPy path; baseline: a Python loop of draws, each through
  the scalar closed-form DPKM.
- Memory: peak traced memory of 10^6 draws at one point.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import random  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from microcmm import Machine  # noqa: E402
from microcmm.kinematics import thesis  # noqa: E402
from microcmm.uncertainty import ESTIMATORS, SourceVector, analytical, pose_at, simulate  # noqa: E402


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def symbolic_baseline(machine, points, sigma_xyz, sigma_l):
    """The thesis's way: symbolic Jacobian of eq. 12–22, evaluated by substitution per point."""
    import sympy as sp

    X = sp.symbols("xa ya za xb yb zb xc yc zc")
    L = sp.symbols("la lb lc")
    (xa, ya, za, xb, yb, zb, xc, yc, zc), (la, lb, lc) = X, L
    ca, cb, cc = la**2 - xa**2 - ya**2 - za**2, lb**2 - xb**2 - yb**2 - zb**2, lc**2 - xc**2 - yc**2 - zc**2
    dab, dca = zb - za, zc - za
    a1, b1, c1 = (xa - xb) / dab, (ya - yb) / dab, -(cb - ca) / (2 * dab)
    a2, b2, c2 = (xa - xc) / dca, (ya - yc) / dca, -(cc - ca) / (2 * dca)
    A, B = (c2 - c1) / (a1 - a2), (b1 - b2) / (a1 - a2)
    F, D = a1 * A + c1, a1 * B - b1
    u, v = 1 + B**2 + D**2, -2 * B * (A - xa) - 2 * ya - 2 * D * (F - za)
    w = (A - xa) ** 2 + ya**2 + (F - za) ** 2 - la**2
    y = (-v - sp.sqrt(v**2 - 4 * u * w)) / (2 * u)
    tip = [A - B * y, y, F - D * y]
    params = list(X) + list(L)
    jac = [[sp.diff(t, q) for q in params] for t in tip]
    sig2 = np.array([sigma_xyz**2] * 9 + [sigma_l**2] * 3)
    out = []
    for z, l in points:
        p = machine.pivots(z)
        values = dict(zip(params, [*p.ravel().tolist(), *l.tolist()], strict=True))
        J = np.array([[float(d.subs(values).evalf()) for d in row] for row in jac])
        out.append(J @ np.diag(sig2) @ J.T)
    return out


def loop_mc_baseline(machine, z, l, eps_xyz, eps_l, n):
    """The thesis's way: a Python loop of draws, each through the scalar closed form."""
    p = machine.pivots(z).tolist()
    rng = random.Random(0)
    out = []
    for _ in range(n):
        q = [[c + (2 * eps_xyz * rng.random() - eps_xyz) for c in pivot] for pivot in p]
        m = [li + (2 * eps_l * rng.random() - eps_l) for li in l]
        out.append(thesis.dpkm_closed_form(q, m))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--draws", type=int, default=1_000_000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    m = Machine.load()
    sv = SourceVector(m.budgets["prototype"])
    lo, hi = m.envelope_bounds
    P = lo + np.random.default_rng(0).random((args.points, 3)) * (hi - lo)
    poses = pose_at(m, P)
    r = {"points": args.points, "draws": args.draws}
    for name in ("trilateration", "reference_a"):
        dt, _ = timed(lambda name=name: analytical(ESTIMATORS[name], m, poses, sv))
        r[f"am_{name}_points_per_s"] = args.points / dt
    centre = pose_at(m, m.envelope_centre + [20.0, 10.0, -30.0])
    for name in ("trilateration", "reference_a"):
        simulate(ESTIMATORS[name], m, centre, sv, 50_000)  # compiles (or loads the cache) first
        dt, _ = timed(lambda name=name: simulate(ESTIMATORS[name], m, centre, sv, args.draws))
        r[f"mc_{name}_evaluations_per_s"] = args.draws / dt
    dt, _ = timed(lambda: simulate(ESTIMATORS["trilateration"], m, centre, sv, args.draws, compiled=False))
    r["mc_trilateration_numpy_evaluations_per_s"] = args.draws / dt
    # baselines (thesis-style, per point), same run; points away from level pivots (the closed form divides there)
    nb = 3
    base_pts = [(poses.z[k], poses.l[k]) for k in range(nb)]
    dt, _ = timed(lambda: symbolic_baseline(m, base_pts, 0.05 / 3, 0.11 / 3))
    r["am_symbolic_baseline_points_per_s"] = nb / dt
    nd = 20_000
    dt, _ = timed(lambda: loop_mc_baseline(m, centre.z, centre.l.tolist(), 0.05, 0.11, nd))
    r["mc_loop_baseline_evaluations_per_s"] = nd / dt
    r["am_ratio"] = r["am_trilateration_points_per_s"] / r["am_symbolic_baseline_points_per_s"]
    r["mc_ratio"] = r["mc_trilateration_evaluations_per_s"] / r["mc_loop_baseline_evaluations_per_s"]
    r["mc_compiled_to_numpy"] = r["mc_trilateration_evaluations_per_s"] / r["mc_trilateration_numpy_evaluations_per_s"]
    tracemalloc.start()
    simulate(ESTIMATORS["trilateration"], m, centre, sv, 1_000_000)
    r["mc_1e6_draws_peak_mib"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    if args.json:
        print(json.dumps(r, indent=2))
        return
    print(f"one core; AM on {args.points:,} envelope points, MC {args.draws:,} draws at one point")
    for name in ("trilateration", "reference_a"):
        print(f"AM {name:14s} {r[f'am_{name}_points_per_s']:10.3e} points/s   "
              f"MC {r[f'mc_{name}_evaluations_per_s']:10.3e} evaluations/s")
    print(f"MC trilateration, NumPy path {r['mc_trilateration_numpy_evaluations_per_s']:10.3e} evaluations/s "
          f"(compiled {r['mc_compiled_to_numpy']:.2f}x faster)")
    print(f"baselines: symbolic AM {r['am_symbolic_baseline_points_per_s']:.3g} points/s (ratio {r['am_ratio']:.3g}x), "
          f"loop MC {r['mc_loop_baseline_evaluations_per_s']:.3g} evaluations/s (ratio {r['mc_ratio']:.0f}x)")
    print(f"MC 10^6 draws at one point: peak {r['mc_1e6_draws_peak_mib']:.1f} MiB traced")


if __name__ == "__main__":
    main()
