# The devices behind the stand-in UARTs and PIO receivers (machine.UART, rp2.StateMachine with an
# in_base): the plant, the Zaber chain and the three sensors (cmmfw.boards.devices.Emulation) on
# emulated lines, run to the time of every read. Settings: standin_devices.json in the working
# folder (a sim_config with devices).
import json
import time

_bench = None
# us the world runs on between two runs at most once: each of a tick's reads (the chain, three sensors)
# ran it anew, 110 us each, more than the board itself; a byte at 38400 baud takes 260 us
RUN_QUANTUM_US = 250


class _RunFirst:
    """A line's controller end that runs the devices to now before each read."""

    def __init__(self, bench, end):
        self.bench, self.end = bench, end

    def write(self, data):
        return self.end.write(data)

    def any(self):
        self.bench.run()
        return self.end.any()

    def read(self, n=-1):
        self.bench.run()
        return self.end.read(n)


class Bench:
    def __init__(self, cfg):
        from cmmfw.boards.devices import Emulation, travel_counts
        from cmmfw.boards.plant import Plant
        from cmmfw.devices.line import Line

        self.t0 = time.ticks_us()
        self.ran = -RUN_QUANTUM_US
        d, m = cfg["devices"], cfg["machine"]
        self.zaber = Line(d.get("zaber_baud", 9600), self.clock)
        self.lasers = [Line(d.get("ild_baud", 38400), self.clock) for _ in range(3)]
        speed, accel = int(m["max_speed"] / m["microstep"]), int(m.get("max_accel", 20.0) / m["microstep"])
        self.em = Emulation(Plant(cfg), self.zaber.b, [line.b for line in self.lasers], speed, accel,
                            travel_counts(m), int(cfg["laser"]["period_us"]), d.get("zaber_latency_us", 500), d)

    def clock(self):
        return time.ticks_diff(time.ticks_us(), self.t0)

    def overruns(self):
        """Bytes each sensor's line lost to a full buffer (a, b, c): a process starved that long."""
        return [line.fifos[1].overruns for line in self.lasers]

    def run(self):
        now = self.clock()
        if now - self.ran >= RUN_QUANTUM_US:
            self.ran = now
            self.em.run(now)


def bench():
    global _bench
    if _bench is None:
        with open("standin_devices.json") as f:
            _bench = Bench(json.load(f))
    return _bench


def uart(n):
    b = bench()
    return _RunFirst(b, b.zaber.a if n == 0 else b.lasers[0].a)


def receiver(n):
    b = bench()
    return _RunFirst(b, b.lasers[1 + n].a)
