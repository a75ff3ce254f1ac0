# A contact in a probing segment's last tick (here a 300 ms tick, as a starved loop's), with no segment
# queued behind it: the contact must be the search's. argv: firmware dir, protocol dir, sim.json (an
# empty table). Prints JSON: what the controller told the host, in order.
import json
import sys

sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
sys.path.insert(0, __file__.rsplit("/", 1)[0])
from cmmfw.boards.plant import Workpiece  # noqa: E402
from cmmfw.motion import Segment  # noqa: E402
from driven import Msg, driven  # noqa: E402

c, board, now = driven(sys.argv[3])
told = []
send = c.link.send


def on_send(name, fields):  # events go out through send too
    if name != "state":
        told.append([name, fields.get("reason"), fields.get("segment_id"), fields.get("text")])
    send(name, fields)


c.link.send = on_send
mm = 1 / board.cfg["machine"]["microstep"]
T, ramp, down = 1000000, 200000, [-int(1.0 * mm)] * 3  # the tip 1 mm down in a second
seg = Segment(7, 0, T, ramp, ramp, down, 1)
seg.origin = [0, 0, 0]
plant = board.plant
plant.place(seg.position(T - 100000))  # the surface where the tip is 100 ms before the end
z = plant.P[2] - plant.ball_r + plant.pretravel
plant.place([0, 0, 0])
plant.workpieces = plant.fixed = [Workpiece({"kind": "plane", "point": [0.0, 0.0, z], "normal": [0.0, 0.0, 1.0]})]
codes = [c.handle(Msg("arm_probe", expiry_ms=20000)),
         c.handle(Msg("segment", segment_id=7, start_tick=0, duration_us=T, accel_us=ramp, decel_us=ramp, steps=down,
                      flags=1))]
begin = now[0]
while now[0] < begin + T - 300000:
    c.tick(now[0])
    now[0] += 1000
now[0] = begin + T  # one tick to the segment's end: the crossing lies in it
c.tick(now[0])
for _ in range(20):  # the frames after the contact, for its event
    now[0] += 1000
    c.tick(now[0])
print(json.dumps({"codes": codes, "told": told, "fault": c.fault, "penetration": plant.penetration()}))
