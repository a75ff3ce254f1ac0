# The sim board with the thesis's devices: the simulated machine driven through a Zaber T-LSR
# chain and read by three ILD 1302 on their digital outputs, each device a byte-level emulator
# on a serial line of its own (cmmfw.devices.line, at the devices' baud rates). The controller's
# side is the real driver code (devices.zaber.Driver, devices.ild.Receiver): it sees bytes on a
# UART, nothing of the plant. Time, the host's serial link, ground truth and the watchdog are the
# sim board's.
#
# Settings (sim.json "devices"): zaber_baud (9600), ild_baud (38400), zaber_latency_us (a stage's
# command processing, which the driver's model does not know: 500), ild_drift_ppm and ild_phase_us
# (each sensor's own clock against the board's). Faults on the truth port, for tests:
# "zaber N error E" (stage N answers moves with error E), "zaber N gone" (stage N answers nothing),
# "laser I garbage" (noise bytes before its next value), "laser I silent" (it sends nothing more);
# "missing_stages" in the settings: a chain built without those stages.

from cmmwire.table import FAULT_LASER, FAULT_MOTOR

from ..devices import ild, zaber
from ..devices.line import Line
from .sim import SimBoard

MAX_JUMP_MM = 0.1  # between two values (1.33 ms): 75 mm/s, several times any leg's speed; garbage jumps further
SILENT_US = 20000  # 15 values missed: the sensor is lost


class DeviceSimBoard(SimBoard):
    name = "sim-zaber-ild"
    homes_itself = True

    def __init__(self, cfg):
        SimBoard.__init__(self, cfg)
        d = cfg.get("devices") or {}
        self.now = 0
        clock = self.clock
        p, m = self.plant, cfg["machine"]
        counts = int((m["travel_max"] - m["travel_min"]) / m["microstep"])
        self.latency = d.get("zaber_latency_us", 500)
        zline = Line(d.get("zaber_baud", zaber.BAUD), clock)
        self.zaber_in = zline.b
        self.stages = [zaber.Stage(0, counts, self.speed_max[k], self.accel_max[k],
                                   home_at=-p.power_up[k] / (p.microstep * p.motor_scale[k])) for k in range(3)]
        self.chain = zaber.Chain(self.stages)
        self.backlog = []  # (us, byte) arrived at the chain, not yet taken (its processing latency)
        self.driver = zaber.Driver(zline.a, clock, counts, self.speed_max[0], self.accel_max[0],
                                   baud=d.get("zaber_baud", zaber.BAUD))
        baud = d.get("ild_baud", ild.BAUD)
        drift = d.get("ild_drift_ppm", [30.0, -20.0, 45.0])
        phase = d.get("ild_phase_us", [100.0, 700.0, 1200.0])
        code_mm = p.range / 16368 * 1.02
        self.ild_lines = [Line(baud, clock) for _ in range(3)]
        self.sensors = [ild.Sensor(self.ild_lines[i].b, self.laser_period_us, drift[i], phase[i]) for i in range(3)]
        self.receivers = [ild.Receiver("abc"[i], self.laser_period_us, int(MAX_JUMP_MM / code_mm), SILENT_US, baud)
                          for i in range(3)]
        for rx in self.receivers:
            rx.last_read = 0  # listening from the start: a sensor that never sends is lost too
        self.lag = [[] for _ in range(3)]  # each sensor's pipeline: the lengths it measured, newest last
        self.t_emul = 0
        self.legs_now = list(p.l)
        self.trigger_at = None
        self.model = [(0, self.driver.positions()), (0, self.driver.positions())]
        self.device_faults = []
        self.last_trigger, self.stopped_at, self.stop_sent = None, [None] * 3, None
        for k in d.get("missing_stages", []):  # a chain built without them (stages from 1)
            self.stages[k - 1].gone = True
        self.driver.start()

    def clock(self):
        return self.now

    # the devices, run to the board's time ------------------------------------------
    def run(self):
        """Everything below the drivers up to now, then the drivers (they see what arrived)."""
        now = self.ticks_us()
        if now <= self.now:
            return
        self.now = now
        self.backlog.extend(self.zaber_in.read_timed())
        while self.backlog and self.backlog[0][0] + self.latency <= now:
            t, byte = self.backlog.pop(0)
            self.emulate(t + self.latency)
            self.send_replies(self.chain.receive(bytes([byte]), t), t + self.latency)
            for k, s in enumerate(self.stages):
                if s.stopped:  # a stop reached a moving stage: when, for the trigger-to-stop figure
                    s.stopped = False
                    self.stopped_at[k] = int(t + self.latency)
        self.emulate(now)
        self.driver.poll()
        self.model = [self.model[1], (now, self.driver.positions())]
        if self.trigger_at is not None:
            tick, frame = self.trigger_at
            self.trigger_at = None
            self.latched = (tick, self.driver.position_at(tick, self.model[0], self.model[1]), frame)
        for i in range(3):
            rx = self.receivers[i]
            rx.poll(self.ild_lines[i].a.read(), now)
            for text in rx.events:
                self.device_faults.append((FAULT_LASER, i, text))
            rx.events = []
        for axis, text in self.driver.faults:
            self.device_faults.append((FAULT_MOTOR, axis, text))
        self.driver.faults = []

    def send_replies(self, data, at):
        if data:
            self.zaber_in.send_at(data, at)

    def emulate(self, t):
        """The stages, the machine, the probe and the sensors from the last instant to ``t`` (us)."""
        if t <= self.t_emul:
            return
        t0 = self.t_emul
        self.send_replies(self.chain.advance((t - t0) / 1e6), t)
        p = self.plant
        p.warm(t / 1e6)
        before, legs0 = p.penetration(), list(p.l)
        for k, s in enumerate(self.stages):
            for old, new in s.rebases:  # homing or a set position renumbered the counts
                p.move([old if j == k else p.steps[j] for j in range(3)])
                p.rebase(k, new)
            s.rebases = []
        targets = [int(round(s.position)) for s in self.stages]
        p.move(targets)
        pen = p.penetration()
        if pen > self.max_penetration:
            self.max_penetration = pen
        if self.latched is None and self.trigger_at is None and pen >= p.pretravel > before:
            f = (p.pretravel - before) / (pen - before)
            tick = int(t0 + (t - t0) * f)
            self.trigger_at = (tick, tick // self.laser_period_us)
            self.last_trigger, self.stopped_at, self.stop_sent = tick, [None] * 3, None
        legs1 = list(p.l)
        for i, sensor in enumerate(self.sensors):
            for at in sensor.due(t):
                f = (at - t0) / (t - t0)
                self.lag[i].append(legs0[i] + (legs1[i] - legs0[i]) * f)
                if len(self.lag[i]) > p.lag + 1:
                    self.lag[i].pop(0)
                sensor.send(p.code(i, self.lag[i][0]), at)
        self.t_emul = t

    # the contract ---------------------------------------------------------------------
    def set_steps(self, targets):
        self.driver.setpoint(targets)
        self.run()

    def step_positions(self):
        return self.driver.positions()

    def hold(self):
        if self.last_trigger is not None and self.stop_sent is None:
            self.stop_sent = self.ticks_us()  # the controller's reaction to the trigger, for the latency figure
        self.driver.stop()

    def settled(self):
        self.run()
        return self.driver.settled()

    def zero(self, axis):
        self.driver.send(axis + 1, zaber.SET_CURRENT_POSITION, 0)
        self.driver.model[axis].position = 0.0

    def start_home(self, axes):
        self.driver.home(axes)

    def home_done(self, axis):
        self.run()
        return self.driver.homed(axis)

    def home_sensor(self, axis):
        return self.driver.homed(axis) and self.driver.positions()[axis] == 0

    def laser_frames(self):
        """The board's frames, every laser period of its own clock: each sensor's values interpolated
        to the frame's tick (the sensors' clocks are their own), once all three have a value past it."""
        self.run()
        out = []
        while self.next_frame_tick <= self.now:
            t = self.next_frame_tick
            codes = [rx.at(t) for rx in self.receivers]
            if None in codes:
                break
            out.append((self.frame, t, codes))
            self.frame += 1
            self.next_frame_tick += self.laser_period_us
        return out

    def faults(self):
        out, self.device_faults = self.device_faults, []
        return out

    # ground truth and faults for tests, on the truth port ------------------------------
    def extra_truth(self):
        return {"trigger_tick": self.last_trigger, "stop_sent_tick": self.stop_sent, "stopped_ticks": self.stopped_at,
                "stage_positions": [s.position for s in self.stages], "driver": self.driver.stats,
                "lasers": [[rx.stats, rx.stream.stats] for rx in self.receivers]}

    def command(self, words):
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
