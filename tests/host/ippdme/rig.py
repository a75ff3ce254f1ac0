"""The I++ rig: a virtual board, its daemon and ``microcmm ippd`` in front of it, on loopback.

The NIST files are written for a machine whose origin is near the middle of its volume, so the
rig's machine file puts the I++ origin at the envelope centre (``ipp_origin_mm``), as the suite's
PCSmover would move the files. Their PtMeas commands need a surface where they probe: ``sites``
runs the files through a ``Core`` on paper (the server's own rules for axes left out and for a
missing IJK) and puts a small sphere behind each nominal point, its surface through the point
with the probing direction as its normal: the artefact each file assumes is in place.
A ring (the bore of the lab session) sits above the region the files use.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from microcmm import Machine
from microcmm.ippdme.core import Core
from microcmm.ippdme.prg import read_entries

SHARED = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "nist-ippdme" / "tests"
SITE_RADIUS = 1.0  # mm: a sphere behind each nominal point (on the material side)
RING = {"centre": (25.0, 25.0), "radius": 8.0, "z0": 42.0, "z1": 48.0}  # I++ mm (origin at the centre)


def machine_file(tmp: Path) -> Path:
    """The shipped machine with the I++ origin at the envelope centre."""
    m = Machine.load()
    text = Path(m.source).read_text()
    c = m.envelope_centre
    text = text.replace("# ipp_origin_mm = [x, y, z]", "ipp_origin_mm = [{}, {}, {}]".format(*(float(v) for v in c)))
    path = tmp / "ipp-machine.toml"
    path.write_text(text)
    return path


def programs() -> list[Path]:
    return sorted(SHARED.glob("*.prg"))


def sites(machine: Machine, files) -> list[list[float]]:
    """Machine mm of the sphere centres for the files' PtMeas, replayed on paper in order.

    A site that a travel move of the files would pass through (the ball would strike it outside
    a probing move: a fault) is left out: that PtMeas finds no surface (1006). PtMeas.prg is a
    syntax file, not a physical program: its later points lie on its own earlier paths."""
    core = Core(machine)
    ball = machine.probe.ball_diameter / 2
    home = machine.forward(np.full(3, machine.motor.home))[0]
    tip, candidates, travel = home, [], []
    for f in files:
        core.connection_made()
        for line in read_entries(f):
            core.receive(line.encode("ascii") + b"\r\n")
            while (job := core.next_job()) is not None:
                a = job.args
                if job.kind == "home":
                    core.job_done(job, {"tip_mm": home.tolist()})
                    tip = home
                elif job.kind == "goto":
                    travel.append((tip, np.asarray(a["target_mm"])))
                    core.job_done(job, {"tip_mm": a["target_mm"]})
                    tip = travel[-1][1]
                elif job.kind == "ptmeas":
                    N, ijk = np.asarray(a["point_mm"]), np.asarray(a["ijk_machine"])
                    start = np.asarray(a["approach_point_mm"])
                    travel.append((tip, start))
                    candidates.append(N - SITE_RADIUS * ijk)
                    core.job_done(job, {"centre_mm": (N + ball * ijk).tolist(), "end_mm": start.tolist(),
                                        "tip_mm": start.tolist()})
                    tip = start
                else:
                    core.job_done(job, {"tip_mm": tip.tolist()})
            core.data_to_send()
    t = np.linspace(0.0, 1.0, 400)[:, None]
    paths = np.concatenate([p0 + (p1 - p0) * t for p0, p1 in travel]) if travel else np.zeros((0, 3))
    keep = SITE_RADIUS + ball + 0.2
    return [c.tolist() for c in candidates if not len(paths) or np.linalg.norm(paths - c, axis=1).min() > keep]


def workpieces(machine: Machine, files) -> list[dict]:
    o = machine.ipp_origin_mm
    ring = {"kind": "ring", "centre": [o[0] + RING["centre"][0], o[1] + RING["centre"][1], 0.0],
            "radius": RING["radius"], "z0": o[2] + RING["z0"], "z1": o[2] + RING["z1"]}
    spheres = {tuple(round(v, 6) for v in p) for p in sites(machine, files)}
    return [ring] + [{"kind": "sphere", "centre": list(p), "radius": SITE_RADIUS} for p in sorted(spheres)]


def spawn_ippd(machine_id: str, zenoh_port: int, ipp_port: int, machine_path: Path, *extra) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "microcmm", "ippd", machine_id, "--connect",
                          f"tcp/127.0.0.1:{zenoh_port}", "--bind", f"127.0.0.1:{ipp_port}",
                          "--machine", str(machine_path), *extra], stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert line, f"ippd exited with {p.wait()} before binding"
    assert json.loads(line)["ippdme"] == f"127.0.0.1:{ipp_port}", line
    return p
