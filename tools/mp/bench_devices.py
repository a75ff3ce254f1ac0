# The device drivers' figures under the unix port, on their emulators and lines in simulated time
# (a 1 kHz loop whose polls come up to JITTER_US late, as a loaded controller's do). Prints JSON.
# Usage: micropython bench_devices.py FIRMWARE
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.boards.plant import Noise  # noqa: E402
from cmmfw.devices import ild, zaber  # noqa: E402
from cmmfw.devices.line import Line  # noqa: E402

JITTER_US = 300
WINDOW_KEEP = 16  # sent instants kept per sensor: the driver stamps a value within a few polls
SPEED = 40000  # microsteps/s: the T-LSR300A at 4 mm/s
PROBE = 5000  # microsteps/s: 0.5 mm/s, the probing speed
rng = Noise(7)
now = [0]


def clock():
    return now[0]


def chain_run(baud, seconds, stops):
    """Stream a 0.5 mm/s ramp to three stages for ``seconds``, stopping ``stops`` times at random
    instants; the setpoint rate per stage (Hz) and each stop's latency (ms) to the last stage standing."""
    now[0] = 0
    line = Line(baud, clock)
    stages = [zaber.Stage(0, 3000000, SPEED, 200000) for _ in range(3)]
    chain = zaber.Chain(stages)
    drv = zaber.Driver(line.a, clock, 3000000, SPEED, 200000, baud=baud)
    drv.start()
    backlog, t_dev, latencies, origin = [], 0.0, [], 100000
    period = seconds * 1000000 // (stops + 1)
    next_stop, stop_at = period + int(rng.uniform() * 20000), None
    start = None
    while now[0] < seconds * 1000000:
        now[0] += 1000 + int(rng.uniform() * JITTER_US)
        backlog.extend(line.b.read_timed())
        while backlog and backlog[0][0] <= now[0]:
            t, b = backlog.pop(0)
            line.b.send_at(chain.advance((t - t_dev) / 1e6), t)
            t_dev = t
            line.b.send_at(chain.receive(bytes([b]), t), t)
            if stop_at is not None and all(s.status == zaber.IDLE for s in stages):
                latencies.append((t - stop_at) / 1000)
                stop_at, origin, start = None, int(stages[0].position) + 1000, None
        line.b.send_at(chain.advance((now[0] - t_dev) / 1e6), now[0])
        t_dev = now[0]
        drv.poll()
        if now[0] > 300000 and stop_at is None:
            if start is None:
                start = now[0]
            p = origin + PROBE * (now[0] - start) // 1000000
            drv.setpoint([p, p, p])
            if now[0] >= next_stop:
                stop_at = now[0]
                drv.stop()
                next_stop += period
    moves = drv.stats["moves"] / 3 / (seconds - 0.3)
    return {"baud": baud, "setpoints_per_stage_hz": round(moves, 1), "stops": len(latencies),
            "stop_ms_p50": sorted(latencies)[len(latencies) // 2], "stop_ms_max": max(latencies),
            "faults": drv.faults}


def laser_run(seconds, baud=ild.BAUD, period=1333):
    """Three sensors on their own clocks; the stamps the driver gives against when each value left."""
    now[0] = 0
    lines = [Line(baud, clock) for _ in range(3)]
    sensors = [ild.Sensor(lines[i].b, period, (30.0, -20.0, 45.0)[i], (100.0, 700.0, 1200.0)[i]) for i in range(3)]
    rxs = [ild.Receiver("abc"[i], period, 16, 20000, baud) for i in range(3)]
    sent = [[] for _ in range(3)]  # the last instants each sensor sent at, indexed from the end
    n_sent = [0, 0, 0]
    errors = []
    while now[0] < seconds * 1000000:
        now[0] += 1000 + int(rng.uniform() * JITTER_US)
        for i in range(3):
            for at in sensors[i].due(now[0]):
                sent[i].append(at)
                sensors[i].send(8000 + n_sent[i] % 5, at)
                n_sent[i] += 1
            k0 = rxs[i].k
            rxs[i].poll(lines[i].a.read(), now[0])
            for k in range(k0, rxs[i].k):
                t = rxs[i].values[k - rxs[i].k][0]
                if k >= ild.WINDOW:  # once the clock's window is full
                    errors.append(int(abs(t - sent[i][k - n_sent[i]]) * 10))  # 0.1 µs
            del rxs[i].values[:-2]
            del sent[i][:-WINDOW_KEEP]
    errors.sort()
    errors = [e / 10 for e in (errors[len(errors) // 2], errors[len(errors) * 99 // 100], errors[-1])]
    return {"baud": baud, "values_per_s": round(sum(r.k for r in rxs) / 3 / seconds, 1),
            "stamp_error_us_p50": errors[0], "stamp_error_us_p99": errors[1], "stamp_error_us_max": errors[2],
            "poll_jitter_us": JITTER_US}


out = {"chain": [chain_run(b, 6, 20) for b in (9600, 19200, 38400, 115200)], "lasers": laser_run(10)}
print(json.dumps(out))
