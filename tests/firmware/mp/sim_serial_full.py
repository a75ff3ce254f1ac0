# The sim board's serial line when nobody drains it: serial_room() goes to 0 instead of the
# write blocking (a blocked write stops the loop, and then the watchdog resets the controller).
# argv: firmware dir, sim.json; stdout is a pty the test never reads. Prints (stderr) JSON.
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.boards.sim import SimBoard  # noqa: E402

cfg = json.load(open(sys.argv[2]))
cfg["truth_port"] = None
board = SimBoard(cfg)
written = 0
while board.serial_room() >= 200:
    board.serial_write(b"x" * 200)
    written += 200
sys.stderr.write(json.dumps({"written": written, "room": board.serial_room()}) + "\n")
