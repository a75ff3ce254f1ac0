# The loop's schedule: a tick every LOOP_US while anything moves, every board.idle_tick_us while idle
# (sooner where a state falls due). argv: firmware dir, protocol dir, sim.json. Prints JSON: the ticks
# the loop asked to sleep until, idle for 40 of them, then with a one-second segment queued.
import json
import sys

sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
sys.path.insert(0, __file__.rsplit("/", 1)[0])
from cmmfw.app import LOOP_US  # noqa: E402
from driven import Msg, driven  # noqa: E402

c, board, now = driven(sys.argv[3])
c.state_period_us = 12000
asked, states, code = [], [], []
send = c.link.send


def on_send(name, fields):
    if name == "state":
        states.append(fields["tick"])
    send(name, fields)


def sleep_until(tick):
    asked.append(tick)
    now[0] = max(now[0], tick)
    if len(asked) == 40:
        code.append(c.handle(Msg("segment", segment_id=1, start_tick=0, duration_us=1000000, accel_us=200000,
                                 decel_us=200000, steps=[2000, 2000, 2000], flags=0)))
    if len(asked) == 80:
        c.running = False


c.link.send = on_send
board.sleep_until = sleep_until
c.run()
print(json.dumps({"asked": asked, "states": states, "code": code, "loop_us": LOOP_US,
                  "idle_tick_us": board.idle_tick_us, "period_us": c.state_period_us}))
