"""The reachable workspace (thesis 4.4, App. B-3): its extent, the cubes inside it, plots.

The workspace is sampled in motor space: every triple of motor readings inside the travel is
pushed through the reading model and the forward model, and the tips whose legs, laser readings and joints stay
inside their limits make the cloud. Cubes are tested the other way round: points on and in
a cube go through the IPKM, and the cube fits when every one is reachable.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from .errors import ReachError

AXES = "xyz"


def motor_space_sample(machine, n: int = 31):
    """Tips ``(M, 3)`` mm over an ``n³`` grid of the motor travel, with a reachability mask ``(M,)``."""
    t = np.linspace(machine.motor.travel_min, machine.motor.travel_max, n)
    motor = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    sol = machine.forward(machine.pivot_height(motor), check=False)
    return sol[0], sol.reach.ok


def cube_points(centre, half: float, n: int = 11):
    """Points ``(M, 3)`` mm on the surface (``n × n`` per face) and inside (``n/2`` per axis) of a cube."""
    g = np.linspace(-1.0, 1.0, n)
    u, v = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    faces = []
    for axis in range(3):
        for side in (-1.0, 1.0):
            f = np.empty((u.size, 3))
            f[:, axis] = side
            f[:, [k for k in range(3) if k != axis]] = np.stack((u, v), axis=-1)
            faces.append(f)
    gi = np.linspace(-1.0, 1.0, max(n // 2, 2))
    inner = np.stack(np.meshgrid(gi, gi, gi, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.asarray(centre) + half * np.concatenate(faces + [inner])


def _unreachable(machine, P):
    """Names of the limits broken anywhere among the points ``P``; empty when all are reachable."""
    reach = machine.inverse(P, check=False).reach
    return sorted(name for name, where in reach.broken().items() if np.any(where))


def _grow(points_at, machine, tol: float, start: float = 1.0, stop: float = 2000.0):
    """Largest ``t`` (mm) at which ``points_at(t)`` are all reachable, by doubling then bisection.

    Returns ``(t, limits broken just beyond t)``; ``(-inf, limits)`` when ``t = 0`` already fails.
    """
    if _unreachable(machine, points_at(0.0)):
        return -np.inf, _unreachable(machine, points_at(0.0))
    lo, hi = 0.0, start
    while not _unreachable(machine, points_at(hi)):
        lo, hi = hi, 2 * hi
        if hi > stop:
            raise ValueError(f"no limit within {stop:g} mm: check the machine file")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not _unreachable(machine, points_at(mid)) else (lo, mid)
    return lo, _unreachable(machine, points_at(hi))


def largest_cube_at(machine, centre, tol: float = 1e-3, n: int = 11):
    """Largest axis-aligned cube around ``centre`` (mm): ``(half size mm, limits that bound it)``."""
    centre = np.asarray(centre, dtype=float)
    half, limits = _grow(lambda t: cube_points(centre, t, n), machine, tol, start=10.0)
    return max(half, 0.0), limits


def largest_cube(machine, start=None, tol: float = 0.01):
    """Largest axis-aligned cube anywhere (its centre found by Nelder–Mead): ``(centre, half, limits)``."""
    start = machine.envelope_centre if start is None else np.asarray(start, dtype=float)
    res = minimize(lambda c: -largest_cube_at(machine, c, tol, n=7)[0], start, method="Nelder-Mead",
                   options={"xatol": 0.05, "fatol": tol, "maxfev": 120, "initial_simplex":
                            start + np.vstack((np.zeros(3), 10 * np.eye(3)))})
    half, limits = largest_cube_at(machine, res.x, tol)
    return res.x, half, limits


def face_margins(machine, lo, hi, tol: float = 1e-3, n: int = 15):
    """How far each face of the box ``[lo, hi]`` (mm) can move out, and the limits that stop it.

    Returns ``{"-x": (margin mm, [limits]), "+x": ..., ...}``; the face is swept outward as an
    ``n × n`` grid of points until a point on it breaks a limit (margin −inf: the face itself
    is not reachable).
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    g = np.linspace(0.0, 1.0, n)
    u, v = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    out = {}
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        face = np.empty((u.size, 3))
        face[:, others[0]] = lo[others[0]] + u * (hi - lo)[others[0]]
        face[:, others[1]] = lo[others[1]] + v * (hi - lo)[others[1]]
        for sign, base in ((-1.0, lo[axis]), (1.0, hi[axis])):
            out[("-" if sign < 0 else "+") + AXES[axis]] = _grow(
                lambda t, f=face, k=axis, b=base, s=sign: _shifted(f, k, b + s * t), machine, tol)
    return out


def _shifted(face, axis: int, value: float):
    f = face.copy()
    f[:, axis] = value
    return f


def envelope_report(machine, n: int = 21) -> dict:
    """Figures of the work envelope cube on an ``n³`` grid: reach, motor/leg/laser ranges, tilt, Jacobian."""
    lo, hi = machine.envelope_bounds
    g = np.linspace(0.0, 1.0, n)
    P = lo + np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3) * (hi - lo)
    sol = machine.inverse(P, check=False)
    ok = sol.reach.ok
    # the ranges are over the points the IPKM solves where the Jacobian exists (an unreachable
    # point may have no solution, or a singular pose)
    with np.errstate(all="ignore"):
        J = machine.jacobian(np.nan_to_num(sol[0]))
    solved = (np.isfinite(sol[0]).all(axis=-1) & np.isfinite(sol[1]).all(axis=-1)
              & np.isfinite(J).all(axis=(-2, -1)))
    if not solved.any():
        raise ReachError(f"{machine.source}: no point of the work envelope is reachable "
                         f"({lo.tolist()} … {hi.tolist()} mm)", ["envelope"])
    n = len(P)
    z, l, P = sol[0][solved], sol[1][solved], P[solved]
    sv = np.linalg.svd(J[solved], compute_uv=False)
    regular = sv[:, -1] > 0
    motor, reading = machine.motor_reading(z), machine.laser_reading(l)
    return {
        "bounds_mm": [lo.tolist(), hi.tolist()],
        "inside": bool(ok.all()),
        "points": n,
        "no_jacobian_points": int(n - regular.sum()),  # unsolved, or at a singular pose
        "unreachable_points": int((~ok).sum()),
        "motor_mm": [float(motor.min()), float(motor.max())],
        "leg_mm": [float(l.min()), float(l.max())],
        "laser_reading_mm": [float(reading.min()), float(reading.max())],
        "tilt_max_deg": float(np.degrees(machine.tilt(z, P).max())),
        "joint_swing_max_deg": float(np.degrees(sol.reach.swing[solved].max())),
        "jacobian_singular_values": [float(sv.min()), float(sv.max())],
        "jacobian_condition_max": float((sv[regular, 0] / sv[regular, -1]).max()) if regular.any() else None,
        "ipkm_iterations_max": int(sol.reach.iterations[solved].max()),
    }


def summary(machine, optimise: bool = True) -> dict:
    """Everything ``microcmm workspace`` reports, JSON-ready (mm, degrees)."""
    lo, hi = machine.envelope_bounds
    tips, ok = motor_space_sample(machine)
    half, limits = largest_cube_at(machine, machine.envelope_centre)
    out = {
        "machine": machine.name,
        "envelope": envelope_report(machine),
        "workspace_extent_mm": [tips[ok].min(axis=0).tolist(), tips[ok].max(axis=0).tolist()],
        "cube_at_envelope_centre": {"centre_mm": machine.envelope_centre.tolist(), "edge_mm": 2 * half,
                                    "bounded_by": limits},
        "face_margins": {k: {"margin_mm": float(m), "bounded_by": lim}
                         for k, (m, lim) in face_margins(machine, lo, hi).items()},
    }
    if optimise:
        centre, half, limits = largest_cube(machine)
        out["largest_cube"] = {"centre_mm": centre.tolist(), "edge_mm": 2 * half, "bounded_by": limits}
    return out


def plot(machine, out_dir, n: int = 31) -> list[str]:
    """Write the workspace as a 3-D view and top, front and side views (PNG, mm); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tips, ok = motor_space_sample(machine, n)
    cloud = tips[ok]
    lo, hi = machine.envelope_bounds
    corners = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                         lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    paths = []

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*cloud.T, s=2, alpha=0.25, c=cloud[:, 2], cmap="viridis")
    for a, b in edges:
        ax.plot(*corners[[a, b]].T, color="red", lw=1.5)
    ax.set_xlabel("x / mm")
    ax.set_ylabel("y / mm")
    ax.set_zlabel("z / mm")
    ax.set_title(f"Reachable workspace of '{machine.name}' with the {machine.envelope_size:g} mm envelope")
    paths.append(out_dir / "workspace_3d.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    for name, (i, j) in (("top", (0, 1)), ("front", (1, 2)), ("side", (0, 2))):
        fig, ax = plt.subplots(figsize=(6, 5.5))
        ax.scatter(cloud[:, i], cloud[:, j], s=2, alpha=0.15, color="tab:blue", label="reachable tips")
        ax.add_patch(plt.Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False,
                                   color="red", lw=1.5, label="work envelope"))
        ax.set_xlabel(f"{AXES[i]} / mm")
        ax.set_ylabel(f"{AXES[j]} / mm")
        ax.set_aspect("equal")
        ax.set_title(f"Workspace, {name} view ({AXES[i]}{AXES[j]} plane)")
        ax.legend(loc="upper right", markerscale=8)
        paths.append(out_dir / f"workspace_{name}.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return [str(p) for p in paths]
