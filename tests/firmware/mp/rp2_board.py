# Runs under the MicroPython unix port with the stand-in machine and rp2 modules: imports the
# rp2 board, runs the controller on it for a few ticks, and prints what it did as JSON.
import json
import sys

sys.path.insert(0, sys.argv[1])  # stand-ins
sys.path.insert(0, sys.argv[2])  # firmware
sys.path.insert(0, sys.argv[3])  # protocol
import machine  # noqa: E402
import rp2  # noqa: E402
from cmmfw.app import Controller  # noqa: E402
from cmmfw.boards.rp2 import Rp2Board, stepper  # noqa: E402

cfg = {"machine": {"microstep": 0.09921875e-3, "home": 150.0, "travel_max": 450.0, "max_speed": 4.0},
       "pins": {"step": [2, 4, 6], "dir": [3, 5, 7], "home": [10, 11, 12], "probe": 15}}
board = Rp2Board(cfg)
ctl = Controller(board)
board.set_steps([40, -10, 0])
board.next_frame = board.ticks_us() - 1
frames = list(board.laser_frames())
machine.Pin.pins[15].fire()
board.chip_sensor.u16 = round(0.706 / 3.3 * 65535)  # 27 °C by the datasheet's line
latch = board.probe_latch()
print(json.dumps({"program": len(stepper), "words": [rp2.StateMachine.machines[k].words for k in range(3)],
                  "dir": [machine.Pin.pins[p].v for p in (3, 5, 7)], "latch": [latch[1], latch[2]],
                  "frames": len(frames), "codes": frames[0][2] if frames else None,
                  "board": ctl.link.identity["board"], "temperatures": board.temperatures()}))
