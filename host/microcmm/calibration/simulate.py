"""Synthetic calibration data: a "true" machine perturbed at a budget, and what it would read.

For tests, for the benchmark and for trying the calibration without a machine: the true
machine differs from the nominal one by draws within the prototype budget (pivot paths,
angles, dead distances, motor offsets and scales, laser scales and offsets); reference tips
and readings carry the stated noise.
"""

from __future__ import annotations

import numpy as np

from .kinematic import Observations
from .model import estimate_tips, predict_readings
from .parameters import GROUPS, SIZE, vector

# half-widths of the uniform perturbation of each parameter group (the prototype budget's sizes)
PERTURBATION = {"g": 0.05, "m": 0.05, "h": 50e-3 / 300, "n": 50e-3 / 300, "beta": np.radians(0.05),
                "dead_distance": 0.11, "motor_offset": 0.25, "motor_scale": 90e-3 / 300,
                "laser_scale": 200e-3 / 100, "laser_offset": 0.05,
                # a true machine's stage and laser errors are its devices' faults (faults.Faults: shapes no
                # map has)
                "motor_map2": 0.0, "motor_map3": 0.0, "laser_map2": 0.0, "laser_map3": 0.0, "motor_backlash": 0.0}
NOISE = {"motor": 2.5e-3 / 2, "laser": 10e-3, "ref": 1e-3}  # mm: motor repeatability, averaged laser, master CMM


def true_theta(machine, seed: int = 0) -> np.ndarray:
    """θ of a machine that differs from ``machine`` by uniform draws within PERTURBATION."""
    rng = np.random.default_rng(seed)
    half = np.repeat([PERTURBATION[g] for g in GROUPS], 3)
    return vector(machine) + rng.uniform(-1, 1, SIZE) * half


def observe(machine, theta_true, P, seed: int = 1, noise=None, faults=None) -> tuple[Observations, np.ndarray]:
    """What the true machine (with its devices' ``faults``, :mod:`.faults`) reads at tips ``P (N, 3)``
    and what the reference instrument says.

    Returns ``(observations, true readings (N, 6))``: the faults are in them, the noise is not.
    """
    noise = NOISE if noise is None else noise
    rng = np.random.default_rng(seed)
    start = machine.inverse(P, check=False)[0]
    z, r = predict_readings(theta_true, machine.motor.home, P, start)
    if faults is not None:
        z, r = faults.readings(machine, z, r, rng)
    obs = Observations(z + rng.normal(0, noise["motor"], z.shape), r + rng.normal(0, noise["laser"], r.shape),
                       P + rng.normal(0, noise["ref"], P.shape), noise["motor"], noise["laser"], noise["ref"])
    return obs, np.concatenate((z, r), axis=-1)


def ball_centres(machine, theta_true, motor_mm, n_swivel: int = 8, holder_mm: float = 30.0, seed: int = 2,
                 noise_mm: float = 1e-3):
    """Master-CMM ball centres on the runner-block holders: ``{leg: (motor (k,), [(n_swivel, 3)] * k)}``.

    The ball sits ``holder_mm`` from the pivot; the joint swivels it over a ±40° cone.
    """
    from .parameters import Geometry

    rng = np.random.default_rng(seed)
    g = Geometry(theta_true, machine.motor.home)
    out = {}
    for leg in range(3):
        balls = []
        for mz in motor_mm:
            z = g.pivot_height(np.full(3, float(mz)))[leg]
            pivot = g.origin[leg] + g.slope[leg] * z
            th = rng.uniform(0, np.radians(40), n_swivel)
            ph = np.linspace(0, 2 * np.pi, n_swivel, endpoint=False) + rng.uniform(0, 0.3)
            u = np.stack((np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)), axis=-1)
            balls.append(pivot + holder_mm * u + rng.normal(0, noise_mm, u.shape))
        out[leg] = (np.asarray(motor_mm, dtype=float), balls)
    return out


def leg_points(machine, theta_true, P, n: int = 10, seed: int = 3, noise_mm: float = 1e-3):
    """Points along each leg's axis (mm) with the tetrahedron at tip ``P (3,)``: three ``(n, 3)`` arrays."""
    from ..kinematics.ipkm import pivot_heights
    from ..kinematics.pivots import pivot_positions
    from .parameters import Geometry

    rng = np.random.default_rng(seed)
    g = Geometry(theta_true, machine.motor.home)
    z, _, _ = pivot_heights(P, g.origin, g.slope, g.cos_beta, machine.inverse(P)[0])
    p = pivot_positions(g.origin, g.slope, z)
    out = []
    for leg in range(3):
        u = (p[leg] - P) / np.linalg.norm(p[leg] - P)
        t = np.linspace(60, 300, n)
        out.append(P + t[:, None] * u + rng.normal(0, noise_mm, (n, 3)))
    return out



def program_touches(machine, theta_true, program, ball_radius_mm: float, seed: int = 4, noise=None,
                    placement_mm: float = 0.3, probe_mm: float = 0.3e-3, faults=None):
    """What the true machine reads running an artefact program (every feature a sphere): each sphere
    placed within ``placement_mm`` of its nominal centre, the ball's centre at ``R + r`` along each
    target's normal, each touch off by the probe's noise ``probe_mm`` (σ, along the normal).

    Returns ``(z_read (N, 3), r_read (N, 3), sphere (N,), true ball centres (N, 3), true sphere centres
    (M, 3), directions (N, 3))``; readings carry the motor and laser noise of ``noise`` (default
    :data:`NOISE`) and the devices' ``faults`` (:class:`~microcmm.calibration.faults.Faults`) where given;
    ``directions``: each motor's last direction (±1), the one it ran in along the approach (backlash).
    """
    noise = NOISE if noise is None else noise
    rng = np.random.default_rng(seed)
    centres = np.array([f.nominal["centre"] for f in program.features], dtype=float)
    centres += rng.uniform(-placement_mm, placement_mm, centres.shape)
    P, sphere, normals = [], [], []
    for k, (f, c) in enumerate(zip(program.features, centres, strict=True)):
        rho = f.nominal["diameter"] / 2 + ball_radius_mm + rng.normal(0, probe_mm, len(f.normals))
        P.append(c + rho[:, None] * f.normals)
        normals.append(f.normals)
        sphere += [k] * len(f.normals)
    P, normals = np.concatenate(P), np.concatenate(normals)
    z0 = machine.inverse(P, check=False)[0]
    z, r = predict_readings(theta_true, machine.motor.home, P, z0)
    directions = np.sign(z0 - machine.inverse(P + 0.1 * normals, check=False)[0])
    directions = np.where(directions == 0, 1.0, directions)
    if faults is not None:
        z, r = faults.readings(machine, z, r, rng, directions)
    return (z + rng.normal(0, noise["motor"], z.shape), r + rng.normal(0, noise["laser"], r.shape),
            np.array(sphere), P, centres, directions)


def rigid_fit(A, B):
    """``(R (3, 3), t (3,))`` with ``R A + t`` nearest ``B`` in least squares (``A, B (N, 3)``, mm): Kabsch."""
    a, b = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - a).T @ (B - b))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, b - R @ a


def tip_errors(machine, theta, theta_true, P, faults=None, seed: int = 9, tips=None):
    """Errors ``(N, 3)`` mm of the tips a machine under θ reports at the true tips ``P (N, 3)`` of the
    machine ``theta_true`` (with the devices' ``faults``, as :func:`program_touches` takes them; the
    random ones seeded), in θ's own frame: the rigid motion between the two frames (which no artefact
    fixes) taken out. Each motor comes to each tip in a direction drawn ±1 (its backlash), which the
    reported tips know, as a journaled point's readings do. The tips by trilateration (every reading
    trusted), or by ``tips(θ, z, r, directions) -> (N, 3)`` (an estimator:
    :mod:`microcmm.commissioning.coverage` passes the budget-weighted one). Returns ``(errors, (R,
    t))``: true tips in θ's frame are ``R P + t``."""
    start = machine.inverse(P, check=False)[0]
    z, r = predict_readings(theta_true, machine.motor.home, P, start)
    rng = np.random.default_rng(seed)
    d = rng.choice([-1.0, 1.0], z.shape)
    if faults is not None:
        z, r = faults.readings(machine, z, r, rng, d)
    E = estimate_tips(theta, machine.motor.home, z, r, d) if tips is None else tips(theta, z, r, d)
    R, t = rigid_fit(P, E)
    return E - (P @ R.T + t), (R, t)


def artefact_touches(machine, theta_true, program, noise=None, probe_mm: float = 0.3e-3, seed: int = 4,
                     faults=None):
    """:func:`program_touches` as the calibration takes them: ``(Touches, true sphere centres (M, 3))``,
    the ball artefact's certificate stating the placed spheres' true centre distances, the noise σ as
    stated to the calibration the noise drawn, the ball the machine file's."""
    from .artefacts import Touches, certificates

    noise = NOISE if noise is None else noise
    r_ball = machine.probe.ball_diameter / 2
    z, r, sphere, _, centres, d = program_touches(machine, theta_true, program, r_ball, seed=seed, noise=noise,
                                                  probe_mm=probe_mm, faults=faults)
    names, diameters, lengths = certificates(program)
    lengths = [(i, j, float(np.linalg.norm(centres[i] - centres[j])), u) for i, j, _, u in lengths]
    return Touches(z, r, sphere, names, diameters, lengths, r_ball, noise["motor"], noise["laser"], probe_mm,
                   d), centres
