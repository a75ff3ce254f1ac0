# The sim plant's own kinematics and workpieces, under the unix port (usage: micropython
# plant_checks.py FIRMWARE CONFIG_JSON); prints JSON for the CPython test to compare.
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.boards.plant import Plant, Workpiece  # noqa: E402

with open(sys.argv[2]) as f:
    cfg = json.load(f)
plant = Plant(cfg)
out = {"poses": []}
for steps in ([0, 0, 0], [1511811, 1511811, 1511811], [1000000, 2000000, 500000], [2500000, 300000, 1800000]):
    plant.move(steps)
    out["poses"].append({"steps": steps, "tip": plant.P, "legs": plant.l, "codes": plant.laser_codes(),
                          "pivots": plant.p})
# the home sensors: carriages 1 µm below and above where each switches (home + the motor offset)
out["home"] = []
for dz in (-1e-3, 1e-3):
    for k in range(3):
        z = plant.home + plant.motor_offset[k] + dz
        plant.steps[k] = round((z - plant.home - plant.power_up[k]) / (plant.microstep * plant.motor_scale[k]))
    plant.update()
    out["home"].append([plant.at_home(k) for k in range(3)])
w = {"sphere": Workpiece({"kind": "sphere", "centre": [0, 0, 0], "radius": 10}),
     "plane": Workpiece({"kind": "plane", "point": [0, 0, 5], "normal": [0, 0, 2]}),
     "block": Workpiece({"kind": "block", "lo": [0, 0, 0], "hi": [10, 20, 30]}),
     "turned": Workpiece({"kind": "block", "lo": [0, 0, 0], "hi": [10, 20, 30], "turn_deg": 90}),
     "ring": Workpiece({"kind": "ring", "centre": [0, 0, 0], "radius": 25, "z0": -5, "z1": 5}),
     "gauge": Workpiece({"kind": "ring", "centre": [0, 0, 0], "radius": 10, "z0": -5, "z1": 5, "outer": 15}),
     "cone": Workpiece({"kind": "cone", "apex": [0, 0, 20], "axis": [0, 0, -2], "half_angle": 0.7853981633974483,
                        "t0": 0, "t1": 30})}
pts = [[0, 0, 15], [3, 4, 12], [5, 10, 35], [5, 10, 15], [20, 0, 0], [0, 0, 10]]
out["clearance"] = {k: [v.clearance(p, 2.0) for p in pts] for k, v in w.items()}
# temperature: the same pose at board time 0 and an hour later; a sphere on the table at both
plant.workpieces, plant.T = [w["sphere"]], None  # a new workpiece: warm it from scratch
out["thermal"] = []
for t_s in (0.0, 3600.0):
    plant.warm(t_s)
    plant.update()
    out["thermal"].append({"T": plant.T, "sensors": plant.sensors(), "legs": plant.l, "codes": plant.laser_codes(),
                           "dead": plant.dead, "clearance": w["sphere"].clearance([0, 0, 15], 2.0)})
# the operator's artefact: off the table at first, then at its first position, then off again
out["placed"] = []
for k in (-1, 0, -1) if cfg["placements"] else ():
    plant.place_artefact(k)
    out["placed"].append([[wp.clearance(p, 2.0) for p in cfg.get("probe_points", [])] for wp in plant.workpieces])
# the lasers' noise: draws from the table of normal deviates (their moments, the shares within 1-3 σ)
draws = [plant.rng.normal() for _ in range(20000)]
mean = sum(draws) / len(draws)
out["normal"] = {"mean": mean, "var": sum((d - mean) * (d - mean) for d in draws) / len(draws),
                 "within": [sum(1 for d in draws if abs(d) <= k) / len(draws) for k in (1, 2, 3)],
                 "distinct": len(set(draws)), "table": [sum(plant.rng.table) / len(plant.rng.table),
                                                        sum(v * v for v in plant.rng.table) / len(plant.rng.table)]}
print(json.dumps(out))
