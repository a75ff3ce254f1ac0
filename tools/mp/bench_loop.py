# The controller's loop timing under the unix port (run by tools/bench_firmware.py):
# a sim board with its serial detached, N ticks, the lateness of each tick's start.
# usage: micropython bench_loop.py FIRMWARE PROTOCOL SIM_JSON N
import json
import sys
import time

sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
import gc  # noqa: E402

from cmmfw.app import LOOP_US, Controller  # noqa: E402
from cmmfw.boards import sim  # noqa: E402


class Detached(sim.SimBoard):
    def serial_read(self):
        return b""

    def serial_write(self, data):
        self.sent += len(data)


with open(sys.argv[3]) as f:
    cfg = json.load(f)
cfg["truth_port"] = None
Detached.sent = 0
board = Detached(cfg)
ctl = Controller(board)
ctl.configured = True
n = int(sys.argv[4])
late, work = [], []
gc.disable()
next_tick = board.ticks_us()
start = time.ticks_us()
for _ in range(n):
    now = board.ticks_us()
    late.append(now - next_tick)
    t0 = time.ticks_us()
    ctl.tick(now)
    work.append(time.ticks_diff(time.ticks_us(), t0))
    gc.collect()
    next_tick += LOOP_US
    board.sleep_until(next_tick)
elapsed = time.ticks_diff(time.ticks_us(), start)
late.sort()
work.sort()
print(json.dumps({"ticks": n, "rate_hz": n * 1e6 / elapsed, "late_max_us": late[-1],
                  "late_p999_us": late[int(0.999 * (n - 1))], "work_avg_us": sum(work) / n, "work_max_us": work[-1],
                  "work_p999_us": work[int(0.999 * (n - 1))], "batches": ctl.batch_no, "bytes_sent": Detached.sent}))
