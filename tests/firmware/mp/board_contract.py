# The board contract (cmmfw/boards/base.py) exercised on one board under the unix port, in the
# folder that holds its board.json or sim.json; hardware modules from the stand-ins. Usage:
# micropython board_contract.py STANDINS FIRMWARE PROTOCOL FOLDER. Prints JSON: what each part of
# the contract returned, for the CPython test to judge.
import json
import os
import sys

sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
sys.path.insert(0, sys.argv[3])
os.chdir(sys.argv[4])
from cmmfw import boards  # noqa: E402
from cmmfw.boards.base import Board  # noqa: E402

b = boards.load()
out = {"name": b.name, "is_board": isinstance(b, Board)}
missing = [k for k in dir(Board) if not k.startswith("_") and not hasattr(b, k)]
out["missing"] = missing
out["step_fm"], out["travel_min"], out["travel_max"] = b.step_fm, b.travel_min, b.travel_max
out["speed_max"], out["accel_max"], out["laser_period_us"] = b.speed_max, b.accel_max, b.laser_period_us
out["idle_tick_us"] = b.idle_tick_us
t0 = b.ticks_us()
b.sleep_until(t0 + 3000)
out["slept_us"] = b.ticks_us() - t0
out["home"] = [b.home_sensor(k) for k in range(3)]
b.set_steps([120, 40, 7])
t = b.ticks_us()
while not b.settled() and b.ticks_us() < t + 2000000:  # motor controllers on a line take some ms
    b.sleep_until(b.ticks_us() + 1000)
    b.set_steps([120, 40, 7])
out["settled_us"] = b.ticks_us() - t
out["steps"] = b.step_positions()
b.hold()
b.zero(1)
out["zeroed"] = b.step_positions()
out["homes_itself"] = b.homes_itself
if b.homes_itself:
    b.start_home(7)
    t = b.ticks_us()
    while not all(b.home_done(k) for k in range(3)) and b.ticks_us() < t + 5000000:
        b.sleep_until(b.ticks_us() + 1000)
    out["homed"] = [b.home_done(k) for k in range(3)]
out["faults"] = b.faults()
if "bench" in sys.modules:  # the stand-ins' devices: bytes their lines lost while this process was starved
    out["overruns"] = sys.modules["bench"].bench().overruns()
frames = list(b.laser_frames())
if b.homes_itself:  # frames from sensors on lines of their own come when all three have a value
    for _ in range(200):  # within 200 ms, a millisecond at a time: a loaded PC delays the emulators' bytes
        b.sleep_until(b.ticks_us() + 1000)
        frames = list(b.laser_frames())
        if frames:
            break
out["frames"] = [[f[0], f[1], list(f[2])] for f in frames]
out["latch"] = b.probe_latch()
out["room"] = b.serial_room()
out["read"] = len(b.serial_read())
out["temperatures"] = b.temperatures()
b.watchdog_start(5000)
b.watchdog_feed()
b.watchdog_stop()
print(json.dumps(out))
