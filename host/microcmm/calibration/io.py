"""Calibration files: the CSV inputs (documented headers) and the calibrated machine file.

Inputs, one row per observation, a header naming the columns (any order, extra columns kept
out of the way):

- ball centres (pivot paths): ``leg,motor_mm,swivel,x_mm,y_mm,z_mm``
- reference poses (dead distances, kinematic calibration):
  ``pose,motor_a_mm,motor_b_mm,motor_c_mm,laser_a_mm,laser_b_mm,laser_c_mm,x_mm,y_mm,z_mm``
- points along the legs (angles between legs): ``leg,x_mm,y_mm,z_mm``

A malformed file is refused with its name, the line and the field (``microcmm.csvtable``). The output is a new
machine file: the base file's content with the identified values, a ``[readings]`` section
(motor and laser scale and offset), and a ``[calibration]`` section with the parameters'
covariance and the provenance (method, date, the inputs' SHA-256).
"""

from __future__ import annotations

import csv
import datetime
import hashlib
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from .. import csvtable
from ..csvtable import TableFileError
from ..machine import MAP_KEYS

BALLS = ("leg", "motor_mm", "swivel", "x_mm", "y_mm", "z_mm")
POSES = ("pose", "motor_a_mm", "motor_b_mm", "motor_c_mm", "laser_a_mm", "laser_b_mm", "laser_c_mm", "x_mm", "y_mm",
         "z_mm")
LEG_POINTS = ("leg", "x_mm", "y_mm", "z_mm")


def sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_rows(path, columns) -> list[dict]:
    """Rows of a calibration CSV (``pose`` and ``swivel`` are names, ``leg`` is a, b or c)."""
    return csvtable.read_rows(path, columns, text=("pose", "swivel"))


def read_balls(path):
    """``{leg: (motor positions (k,), [ball centres (s, 3) per position])}``."""
    out = {}
    for r in read_rows(path, BALLS):
        per_leg = out.setdefault(r["leg"], {})
        per_leg.setdefault(r["motor_mm"], []).append([r["x_mm"], r["y_mm"], r["z_mm"]])
    return {leg: (np.array(sorted(d)), [np.array(d[k]) for k in sorted(d)]) for leg, d in out.items()}


def read_poses(path):
    """``(pose ids, motor readings (N, 3), laser readings (N, 3), reference tips (N, 3))`` in mm."""
    rows = read_rows(path, POSES)
    z = np.array([[r[f"motor_{k}_mm"] for k in "abc"] for r in rows])
    r_ = np.array([[r[f"laser_{k}_mm"] for k in "abc"] for r in rows])
    P = np.array([[r["x_mm"], r["y_mm"], r["z_mm"]] for r in rows])
    return [r["pose"] for r in rows], z, r_, P


def read_leg_points(path):
    """Three ``(k, 3)`` arrays of points along legs a, b, c (mm)."""
    pts = {0: [], 1: [], 2: []}
    for r in read_rows(path, LEG_POINTS):
        pts[r["leg"]].append([r["x_mm"], r["y_mm"], r["z_mm"]])
    for leg, p in pts.items():
        if len(p) < 3:
            raise TableFileError(f"{path}: leg {'abc'[leg]} has {len(p)} points, a line needs ≥ 3")
    return [np.array(pts[k]) for k in range(3)]


def write_rows(path, columns, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in row])


def write_poses(path, ids, z, r, P) -> None:
    write_rows(path, POSES, [[i, *map(float, zz), *map(float, rr), *map(float, pp)]
                             for i, zz, rr, pp in zip(ids, z, r, P, strict=True)])


def write_machine(machine, path, method: str, inputs: list, calibration: dict | None = None) -> str:
    """Write ``machine`` as a new machine file derived from its source file; returns the path."""
    base = tomllib.loads(Path(machine.source).read_text())
    base["name"] = f"{machine.name}-calibrated"
    base["description"] = f"{machine.description} — {method}, {_today()}"
    piv = base["pivots"]
    piv["g_mm"] = machine.origin[:, 0].tolist()
    piv["m_mm"] = machine.origin[:, 1].tolist()
    piv["h"], piv["n"] = machine.slope[:, 0].tolist(), machine.slope[:, 1].tolist()
    for key in [k for k in piv if k.startswith(("g_", "m_")) and k not in ("g_mm", "m_mm")]:
        del piv[key]
    tet = base["tetrahedron"]
    for key in [k for k in tet if k.startswith(("angles_", "dead_distance_"))]:
        del tet[key]
    tet["angles_deg"] = np.degrees(machine.beta).tolist()
    tet["dead_distance_mm"] = machine.dead_distance.tolist()
    rd = machine.readings
    base["readings"] = {"motor_scale": list(rd.motor_scale), "motor_offset_mm": list(rd.motor_offset),
                        "laser_scale": list(rd.laser_scale), "laser_offset_mm": list(rd.laser_offset)}
    # the stages' and the lasers' maps, where a calibration mapped them
    base["readings"].update({f"{k}_mm": list(getattr(rd, k)) for k in MAP_KEYS if any(getattr(rd, k))})
    cal = {"method": method, "date": _today(), "base": str(machine.source), "base_sha256": machine.sha256,
           "inputs": [{"file": str(p), "sha256": sha256(p)} for p in inputs]}
    if calibration:
        cal.update(calibration)
    base["calibration"] = cal
    Path(path).write_text(tomli_w.dumps(_plain(base)))
    return str(path)


def write_probe(machine, path, qualification: dict) -> str:
    """``machine``'s file again with ``[probe.qualification]`` (the effective ball, its standard
    uncertainty, how it was found): every later probing compensates that ball. Returns the path."""
    base = tomllib.loads(Path(machine.source).read_text())
    q = qualification
    base["probe"]["qualification"] = {
        "effective_ball_diameter_mm": q["effective_ball_diameter_mm"], "u_um": 1e3 * q["U_mm"] / 2,
        "date": q["date"], "sphere": q["sphere"], "certified_diameter_mm": q["certified_diameter_mm"],
        "measured_diameter_mm": q["measured_diameter_mm"], "probing_form_mm": q["probing_form_mm"],
        "points": q["points"], "program_sha256": q["program_sha256"], "base_sha256": machine.sha256}
    Path(path).write_text(tomli_w.dumps(_plain(base)))
    return str(path)


def _plain(value):
    """numpy scalars and arrays to plain Python for the TOML writer."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


def _today() -> str:
    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
