#!/usr/bin/env python3
"""The devices' error maps (issue 29): what mapping buys. Machines drawn with their own geometry and
device faults (each its own seed), calibrated from an artefact program (the shipped one by default)
four ways: unmapped, the stages' maps alone, every map and backlash, and the model the data choose
(``maps="auto"``, Akaike's criterion); the tip error over the envelope (300 poses, RMS, frame taken
out) per fault set: the stages' half-sine position errors alone, the lasers' non-linearity alone,
the stages' backlash alone, no device faults, every fault. Each calibration is told the motors' noise
as it is (the microstep's and the stages' repeatability). Prints each set's mean RMS each way, the
ratio of the chosen model to none, and how many machines the choice made worse.

    .venv/bin/python tools/bench_maps.py [--machines 10] [--program FILE] [--json]

``--program tools/artefacts-two-heights.toml``: the same artefacts measured again 50 mm higher.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from microcmm import Machine, programs
from microcmm.calibration import artefacts, planning, simulate
from microcmm.calibration import faults as flt
from microcmm.measure import load

NOISE = {"motor": 0.1e-3 / np.sqrt(12), "laser": 1.5e-3, "ref": 1e-3}  # mm: microstep, the virtual board's laser
SETS = {"stages": lambda F: F.only("position_error"), "lasers": lambda F: F.only("linearity"),
        "backlash": lambda F: F.only("backlash"), "none": lambda F: flt.none(), "every fault": lambda F: F}
WAYS = {"unmapped": False, "stages": ("motor_map2", "motor_map3"), "all": True, "chosen": "auto"}  # maps=…


def tip_rms_um(machine, program, seed: int, faults, maps, P) -> float:
    truth = simulate.true_theta(machine, seed=seed)
    t, _ = simulate.artefact_touches(machine, truth, program, NOISE, 0.3e-3, seed, faults=faults)
    t.sigma_motor = float(np.hypot(NOISE["motor"], faults.repeatability_mm))  # the noise as it is
    theta = artefacts.calibrate(machine, t, maps=maps).calibration.theta
    e, _ = simulate.tip_errors(machine, theta, truth, P, faults=faults)
    return float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=10)
    ap.add_argument("--program", help="an artefact program (TOML; default: the shipped artefacts program)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    machine = Machine.load()
    program = load(args.program or programs.path("artefacts"), machine)
    P = planning.candidates(machine, 300, seed=11)
    out = {}
    for name, pick in SETS.items():
        rows = []
        for seed in range(100, 100 + args.machines):
            F = pick(flt.draw(machine, seed))
            rows.append([tip_rms_um(machine, program, seed, F, maps, P) for maps in WAYS.values()])
        a = np.array(rows)
        out[name] = {**{f"{way}_um": float(a[:, k].mean()) for k, way in enumerate(WAYS)},
                     "ratio": float(a[:, 3].mean() / a[:, 0].mean()), "worse": int(np.sum(a[:, 3] > a[:, 0])),
                     "machines": args.machines}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"tip error over the envelope after calibration from artefacts ({len(program.features)} spheres), mean RMS "
          f"over {args.machines} machines:")
    for name, r in out.items():
        print(f"  {name:12s} unmapped {r['unmapped_um']:5.2f} µm, stages mapped {r['stages_um']:5.2f} µm, all "
              f"{r['all_um']:5.2f} µm, chosen {r['chosen_um']:5.2f} µm: ratio {r['ratio']:.2f}; the choice made "
              f"{r['worse']} of {r['machines']} worse")


if __name__ == "__main__":
    main()
