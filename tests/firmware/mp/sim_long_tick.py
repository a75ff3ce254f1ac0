# A long tick on the sim board (its loop ran late): the probe latch holds the step counts of the
# crossing, and the laser frames inside the tick see the machine where it was at their ticks.
# argv: firmware dir, sim.json (a plane just above the tip, laser noise and lag 0). Prints JSON.
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.boards.sim import SimBoard  # noqa: E402

cfg = json.load(open(sys.argv[2]))
cfg["truth_port"] = None
board = SimBoard(cfg)
fifo = board.laser_fifo
board.laser_fifo = 2000  # the tick's every frame: where each one saw the machine
now = [1000]
board.ticks_us = lambda: now[0]
board.next_frame_tick = 1000
mm = 1 / cfg["machine"]["microstep"]
target = [int(3 * mm), int(1.5 * mm), int(2.4 * mm)]  # the tip rises about 2.6 mm, through the plane; legs change
board.set_steps([0, 0, 0])
list(board.laser_frames())
now[0] = 1000 + 1000000  # one tick of a second of board time
board.set_steps(target)
latch = board.probe_latch()
frames = list(board.laser_frames())
now[0] += 1000000  # a second tick as long, with the FIFO the board has: only its newest frames
board.laser_fifo = fifo
newest = list(board.laser_frames())
plant = board.plant
tick, steps, frame = latch
plant.place(steps)
pen_at_latch = plant.penetration()
# the codes each frame should have: the machine placed at the frame's share of the way (wrong: the
# largest difference, in codes)
wrong, lo, hi, ticks = 0, 1 << 30, -1, {}
for f, t, codes in frames:
    plant.place([int(round(x * (t - 1000) / 1000000)) for x in target])
    want = plant.laser_codes()
    wrong = max(wrong, max(abs(want[k] - codes[k]) for k in range(3)))
    lo, hi = min(lo, codes[0]), max(hi, codes[0])
    if f in (frame, frame + 1):
        ticks[f] = t
plant.place(target)
print(json.dumps({"latch": [tick, steps, frame], "pen_at_latch": pen_at_latch, "pretravel": plant.pretravel,
                  "penetration_now": plant.penetration(), "frames": len(frames), "wrong": wrong,
                  "code_spread": hi - lo, "latch_frame_tick": ticks[frame], "next_frame_tick": ticks[frame + 1],
                  "fifo": fifo, "newest": [newest[0][0], newest[-1][0], len(newest)], "last": frames[-1][0]}))
