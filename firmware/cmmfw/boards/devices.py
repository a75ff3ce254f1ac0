# The thesis's devices on a board, both sides of their serial lines.
#
# Devices: the controller's side, shared by every board with a Zaber chain and ILD 1302 digital
# outputs (the virtual one, the linux one): the chain's driver, the lasers' receivers, the board's
# laser frames from the sensors' own clocks, and the devices' faults for the controller to latch.
# Emulation: the devices' side, coupled to the plant: the chain's stages move the carriages, the
# sensors measure the legs, the probe triggers; for the virtual board and the linux board's
# emulator process. Both run to a time given by the caller (us); ports are UART-like (write, read)
# on the controller's side and timed (send_at, read_timed) on the devices'.

from cmmwire.table import FAULT_LASER, FAULT_MOTOR

from ..devices import ild, zaber
from .base import LASER_FIFO, fifo_skip

MAX_JUMP_MM = 0.1  # between two values (1.33 ms): 75 mm/s, several times any leg's speed; garbage jumps further
SILENT_US = 20000  # 15 values missed: the sensor is lost (on a board that reads its UARTs itself)
DRIFT_PPM = [30.0, -20.0, 45.0]  # the emulated sensors' clocks against the board's
PHASE_US = [100.0, 700.0, 1200.0]


def travel_counts(m):
    """The stages' length in microsteps, from the machine settings (mm)."""
    return int((m["travel_max"] - m["travel_min"]) / m["microstep"])


class Devices:
    """``zaber_port``: the chain's UART; ``laser_ports``: the three sensors' (a, b, c); ``clock``: the
    board's ticks (us); ``speed``, ``accel``: the stages' (microsteps/s, /s²); ``code_mm``: a laser code's
    size (mm); ``silent_us``: no value this long and a sensor is lost."""

    def __init__(self, zaber_port, laser_ports, clock, counts, speed, accel, period_us, code_mm,
                 zaber_baud=zaber.BAUD, ild_baud=ild.BAUD, silent_us=SILENT_US):
        self.driver = zaber.Driver(zaber_port, clock, counts, speed, accel, baud=zaber_baud)
        self.laser_ports = laser_ports
        self.period = period_us
        self.receivers = [ild.Receiver("abc"[i], period_us, int(MAX_JUMP_MM / code_mm), silent_us, ild_baud)
                          for i in range(3)]
        for rx in self.receivers:
            rx.last_read = clock()  # listening from the start: a sensor that never sends is lost too
        now = clock()
        self.model = [(now, self.driver.positions()), (now, self.driver.positions())]
        self.next_frame_tick = now - now % period_us + period_us
        self.frame = self.next_frame_tick // period_us
        self.pending = []
        self.driver.start()

    def poll(self, now):
        """The drivers take what arrived by ``now`` (us) and send what the lines have room for."""
        self.driver.poll()
        self.model = [self.model[1], (now, self.driver.positions())]
        for i in range(3):
            rx = self.receivers[i]
            rx.poll(self.laser_ports[i].read(), now)
            for text in rx.events:
                self.pending.append((FAULT_LASER, i, text))
            rx.events = []
        for axis, text in self.driver.faults:
            self.pending.append((FAULT_MOTOR, axis, text))
        self.driver.faults = []

    def latch(self, tick):
        """A trigger at ``tick`` as the board's latch: (tick, the stages' positions then, the newest
        frame index then), the positions from the driver's model between its last two polls."""
        return tick, self.driver.position_at(tick, self.model[0], self.model[1]), tick // self.period

    def frames(self, now):
        """The board's frames, every laser period of its own clock: each sensor's values interpolated
        to the frame's tick (the sensors' clocks are their own), once all three have a value past it."""
        lost = fifo_skip(self.next_frame_tick, now, self.period, LASER_FIFO)
        self.frame += lost
        self.next_frame_tick += lost * self.period
        while self.next_frame_tick <= now:
            t = self.next_frame_tick
            codes = [rx.at(t) for rx in self.receivers]
            if None in codes:
                break
            yield self.frame, t, codes
            self.frame += 1
            self.next_frame_tick += self.period

    def faults(self):
        out, self.pending = self.pending, []
        return out

    def home_sensor(self, axis):
        return self.driver.homed(axis) and self.driver.positions()[axis] == 0

    def zero(self, axis):
        self.driver.zero(axis)


class Emulation:
    """The chain's stages and the three sensors on the plant. ``zaber_end``, ``laser_ends``: the
    devices' ends of the lines (send_at, read_timed); ``latency_us``: a stage's command processing,
    which the driver's model does not know; ``settings``: sim.json's "devices"."""

    def __init__(self, plant, zaber_end, laser_ends, speed, accel, counts, period_us, latency_us=500, settings=None):
        d = settings or {}
        p = self.plant = plant
        self.zaber_end, self.latency = zaber_end, latency_us
        # each stage's home sensor in its counts from where it powered up: where the plant's switches
        home_at = [(p.motor_offset[k] - p.power_up[k]) / (p.microstep * p.motor_scale[k]) for k in range(3)]
        self.stages = [zaber.Stage(0, counts, speed, accel, home_at=home_at[k]) for k in range(3)]
        for k in d.get("missing_stages", []):  # a chain built without them (stages from 1)
            self.stages[k - 1].gone = True
        self.chain = zaber.Chain(self.stages)
        drift, phase = d.get("ild_drift_ppm", DRIFT_PPM), d.get("ild_phase_us", PHASE_US)
        self.sensors = [ild.Sensor(laser_ends[i], period_us, drift[i], phase[i]) for i in range(3)]
        self.backlog = []  # (us, byte) arrived at the chain, not yet taken (its processing latency)
        self.lag = [[] for _ in range(3)]  # each sensor's pipeline: the lengths it measured, newest last
        self.t = 0
        self.trigger = None  # the tick of a probe trigger not yet taken by the board
        self.max_penetration = p.penetration()
        self.last_trigger, self.stopped_at = None, [None] * 3

    def run(self, now):
        """The chain takes the bytes that have reached it (after its latency), then everything runs to ``now``."""
        self.backlog.extend(self.zaber_end.read_timed())
        while self.backlog and self.backlog[0][0] + self.latency <= now:
            t, byte = self.backlog.pop(0)
            self.emulate(t + self.latency)
            self.reply(self.chain.receive(bytes([byte]), t), t + self.latency)
            for k, s in enumerate(self.stages):
                if s.stopped:  # the first stop to reach the stage after a trigger: the trigger-to-stop figure
                    s.stopped = False
                    if self.stopped_at[k] is None:
                        self.stopped_at[k] = int(t + self.latency)
        self.emulate(now)

    def reply(self, data, at):
        if data:
            self.zaber_end.send_at(data, at)

    def emulate(self, t):
        """The stages, the machine, the probe and the sensors from the last instant to ``t`` (us)."""
        if t <= self.t:
            return
        t0 = self.t
        self.reply(self.chain.advance((t - t0) / 1e6), t)
        p = self.plant
        p.warm(t / 1e6)
        before, legs0 = p.penetration(), list(p.l)
        for k, s in enumerate(self.stages):
            for old, new in s.rebases:  # homing or a set position renumbered the counts
                p.move([old if j == k else p.steps[j] for j in range(3)])
                p.rebase(k, new)
            s.rebases = []
        p.move([int(round(s.position)) for s in self.stages])
        pen = p.penetration()
        if pen > self.max_penetration:
            self.max_penetration = pen
        if self.trigger is None and pen >= p.pretravel > before:
            tick = int(t0 + (t - t0) * (p.pretravel - before) / (pen - before))
            self.trigger = self.last_trigger = tick
            self.stopped_at = [None] * 3
        legs1 = list(p.l)
        for i, sensor in enumerate(self.sensors):
            for at in sensor.due(t):
                f = (at - t0) / (t - t0)
                self.lag[i].append(legs0[i] + (legs1[i] - legs0[i]) * f)
                if len(self.lag[i]) > p.lag + 1:
                    self.lag[i].pop(0)
                sensor.send(p.code(i, self.lag[i][0]), at)
        self.t = t

    def truth(self):
        return {"trigger_tick": self.last_trigger, "stopped_ticks": self.stopped_at,
                "stage_positions": [s.position for s in self.stages]}

    def command(self, words):
        """A test's fault: "zaber N error E", "zaber N gone", "laser I garbage", "laser I silent"."""
        if words[0] == b"zaber":
            s = self.stages[int(words[1]) - 1]
            if words[2] == b"error":
                s.fail = int(words[3])
            elif words[2] == b"gone":
                s.gone = True
        elif words[0] == b"laser":
            sensor = self.sensors[int(words[1])]
            if words[2] == b"garbage":
                sensor.garbage = 3
            elif words[2] == b"silent":
                sensor.silent = True


class WithDevices:
    """The board contract's motor and laser half for a board whose motors and lasers are the
    devices (``self.dev``, a Devices): a board mixes it in before its own base and provides
    ``_poll()``, which runs what it must to now and returns now (us)."""

    homes_itself = True

    def step_positions(self):
        return self.dev.driver.positions()

    def set_steps(self, targets):
        self.dev.driver.setpoint(targets)
        self._poll()

    def hold(self):
        self.dev.driver.stop()

    def settled(self):
        self._poll()
        return self.dev.driver.settled()

    def zero(self, axis):
        self.dev.zero(axis)

    def start_home(self, axes):
        self.dev.driver.home(axes)

    def home_done(self, axis):
        self._poll()
        return self.dev.driver.homed(axis)

    def home_sensor(self, axis):
        return self.dev.home_sensor(axis)

    def laser_frames(self):
        return self.dev.frames(self._poll())

    def faults(self):
        return self.dev.faults()
