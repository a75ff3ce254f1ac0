# The Zaber Binary codec and the chain emulator under the unix port: a scripted session (renumber,
# firmware versions, home, moves, an error, a stop mid-move, a lost byte), printed as JSON.
# Usage: micropython zaber_chain.py FIRMWARE
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.devices import zaber as z  # noqa: E402

chain = z.Chain([z.Stage(0, 3_000_000, speed=40_000, accel=200_000, home_at=-5000 * (k + 1)) for k in range(3)])
host = z.Reader()
now = [0]
out = {}


def send(device, command, data=0):
    now[0] += 7000  # a packet's time on the line at 9600 baud, and a little
    return host.feed(chain.receive(z.packet(device, command, data), now[0]), now[0])


def run_until(n, limit_s=120.0, dt=0.01):
    """Advance until ``n`` replies came; returns them and the time it took (s)."""
    got, t = [], 0.0
    while len(got) < n and t < limit_s:
        now[0] += int(dt * 1e6)
        got += host.feed(chain.advance(dt), now[0])
        t += dt
    return got, round(t, 3)


out["renumber"] = send(0, z.RENUMBER)
out["firmware"] = send(0, z.RETURN_FIRMWARE_VERSION)
out["home_now"] = send(0, z.HOME)
out["homed"], out["home_s"] = run_until(3)
out["positions"] = [send(k, z.RETURN_CURRENT_POSITION)[0] for k in (1, 2, 3)]
out["move_now"] = send(2, z.MOVE_ABSOLUTE, 100_000)
out["moved"], out["move_s"] = run_until(1)
out["too_far"] = send(3, z.MOVE_ABSOLUTE, 4_000_000)
out["unknown"] = send(1, 99, 5)
send(1, z.MOVE_ABSOLUTE, 2_000_000)
run_until(99, limit_s=1.0)
out["stopped"] = send(1, z.STOP)
out["after_stop"], _ = run_until(1, limit_s=2.0)
out["status"] = send(1, z.RETURN_STATUS)
# a byte lost on the line: the partial packet goes at the next silence, the next packet reads whole
wire = z.packet(1, z.RETURN_CURRENT_POSITION, 0)
r = z.Reader()
out["lost"] = r.feed(wire[:5], 0) + r.feed(b"", 6000) + r.feed(wire, 6000)
out["lost_stats"] = r.stats
out["negative"] = z.datum(z.packet(1, z.MOVE_RELATIVE, -12345), 0)
print(json.dumps(out))
