# The sim board with the thesis's devices: the simulated machine driven through a Zaber T-LSR
# chain and read by three ILD 1302 on their digital outputs, each device a byte-level emulator
# on a serial line of its own (cmmfw.devices.line, at the devices' baud rates). The controller's
# side is the real driver code (boards.devices.Devices): it sees bytes on a UART, nothing of the
# plant. Time, the host's serial link, ground truth and the watchdog are the sim board's.
#
# Settings (sim.json "devices"): zaber_baud (9600), ild_baud (38400), zaber_latency_us (a stage's
# command processing, which the driver's model does not know: 500), ild_drift_ppm and ild_phase_us
# (each sensor's own clock against the board's), missing_stages (a chain built without them).
# Faults on the truth port, for tests: "zaber N error E" (stage N answers moves with error E),
# "zaber N gone" (stage N answers nothing), "laser I garbage" (noise bytes before its next value),
# "laser I silent" (it sends nothing more).

from ..devices import ild, zaber
from ..devices.line import Line
from .devices import Devices, Emulation, WithDevices, travel_counts
from .sim import SimBoard


class DeviceSimBoard(WithDevices, SimBoard):
    name = "sim-zaber-ild"

    def __init__(self, cfg):
        SimBoard.__init__(self, cfg)
        d = cfg.get("devices") or {}
        self.now = 0
        p, counts = self.plant, travel_counts(cfg["machine"])
        zbaud, ibaud = d.get("zaber_baud", zaber.BAUD), d.get("ild_baud", ild.BAUD)
        zline = Line(zbaud, self.clock)
        lasers = [Line(ibaud, self.clock) for _ in range(3)]
        self.emulation = Emulation(p, zline.b, [line.b for line in lasers], self.speed_max[0], self.accel_max[0],
                                   counts, self.laser_period_us, d.get("zaber_latency_us", 500), d)
        self.dev = Devices(zline.a, [line.a for line in lasers], self.clock, counts, self.speed_max[0],
                           self.accel_max[0], self.laser_period_us, p.range / 16368 * 1.02, zbaud, ibaud)
        self.stop_sent = None

    def clock(self):
        return self.now

    def _poll(self):
        """Everything below the drivers up to now, then the drivers (they see what arrived); now (us)."""
        now = self.ticks_us()
        if now <= self.now:
            return self.now
        self.now = now
        em = self.emulation
        em.run(now)
        if em.max_penetration > self.max_penetration:
            self.max_penetration = em.max_penetration
        self.dev.poll(now)
        if em.trigger is not None:
            if self.latched is None:
                self.latched = self.dev.latch(em.trigger)
            em.trigger, self.stop_sent = None, None
        return now

    def hold(self):
        if self.emulation.last_trigger is not None and self.stop_sent is None:
            # the controller's reaction to the trigger, for the latency figure: on the lines' clock (the
            # stop goes out stamped with it), not a fresh ticks_us, which a starved process has moved on
            self.stop_sent = self.now
        self.dev.driver.stop()

    # ground truth and faults for tests, on the truth port ------------------------------
    def extra_truth(self):
        out = self.emulation.truth()
        out["stop_sent_tick"] = self.stop_sent
        out["driver"] = self.dev.driver.stats
        out["lasers"] = [[rx.stats, rx.stream.stats] for rx in self.dev.receivers]
        out["laser_rates_hz"] = [rx.rate_hz() for rx in self.dev.receivers]
        return out

    def command(self, words):
        SimBoard.command(self, words)
        self.emulation.command(words)
