# The linux board: the same controller loop under CPython on a PC, the thesis's own arrangement:
# USB-serial adapters to the Zaber chain and to the three ILD 1302 digital outputs, the probe's
# trigger on a serial modem-status line. Run it as `python main.py` in a folder whose board.json
# names it; the host connects to socket://127.0.0.1:host_port.
#
# board.json: {"board": "linux", "host_port": PORT, "zaber": URL, "lasers": [URL, URL, URL],
#   "trigger": {"port": URL, "line": "cts" | "dsr" | "cd" | "ri" | "byte"},
#   "machine": {microstep, travel_min, travel_max, max_speed, max_accel (mm, mm/s, mm/s²)},
#   "laser": {"period_us", "range" (mm)}, optional "zaber_baud", "ild_baud", "spin_us", and
#   "laser_silent_ms" (250: a sensor without a value this long is lost), "time_scale" (board time
#   per real time: for tests on the devices' emulator, which runs as fast),
#   "temperatures": [PATH, ...] (files in millidegrees Celsius, as Linux's 1-wire driver gives a
#   DS18B20's: /sys/bus/w1/devices/28-*/temperature)}
# URLs are pyserial's (/dev/ttyUSB0, a pty's path). "byte": the trigger arrives as a byte on its
# port (a pseudo-terminal has no modem lines: the emulator's way). The trigger is polled every tick,
# so it is stamped up to a tick late; a modem line read through the kernel costs a system call.
#
# Timing: Linux is not a real-time OS. The loop sleeps to within spin_us of its tick and spins the
# rest (tools/bench_devices.py states the jitter it reaches, idle and loaded); a PREEMPT_RT kernel and
# an isolated core do better. The host link is a TCP socket on the same PC.

import socket
import time

import serial

from ..devices import ild, zaber
from .base import Board
from .devices import Devices, WithDevices, travel_counts

SPIN_US = 200
# a USB-serial adapter hands bytes over in bursts (an FTDI's latency timer: 16 ms by default) and a PC
# schedules its processes as it likes: a sensor is lost after this long without a value, not 20 ms
LASER_SILENT_MS = 250


class Port:
    """A pyserial port as the drivers take a UART: write, and read() -> bytes or None, never blocking."""

    def __init__(self, url, baud):
        self.s = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=0)

    def write(self, data):
        return self.s.write(data)

    def read(self):
        n = self.s.in_waiting
        return self.s.read(n) if n else None


class LinuxBoard(WithDevices, Board):
    name = "linux"

    def __init__(self, cfg):
        m, las = cfg["machine"], cfg["laser"]
        self.t0 = time.monotonic_ns()
        self.scale = float(cfg.get("time_scale", 1.0))
        self.spin_us = cfg.get("spin_us", SPIN_US)
        self.step_fm = [int(round(m["microstep"] * 1e12))] * 3
        self.speed_max = [int(m["max_speed"] / m["microstep"])] * 3
        self.accel_max = [int(m.get("max_accel", 20.0) / m["microstep"])] * 3
        self.laser_period_us = int(las["period_us"])
        self.counts = travel_counts(m)
        zbaud, ibaud = cfg.get("zaber_baud", zaber.BAUD), cfg.get("ild_baud", ild.BAUD)
        lasers = [Port(url, ibaud) for url in cfg["lasers"]]
        self.dev = Devices(Port(cfg["zaber"], zbaud), lasers, self.ticks_us, self.counts, self.speed_max[0],
                           self.accel_max[0], self.laser_period_us, las["range"] / 16368 * 1.02, zbaud, ibaud,
                           1000 * cfg.get("laser_silent_ms", LASER_SILENT_MS))
        trig = cfg["trigger"]
        self.trigger_line = trig.get("line", "cts")
        self.trigger = serial.serial_for_url(trig["port"], timeout=0)
        self.trigger_was = self._trigger_level()
        self.latched = None
        self.server = socket.create_server(("127.0.0.1", cfg["host_port"]))
        self.server.setblocking(False)
        self.client = None
        self.temperature_files = cfg.get("temperatures", [])

    # time --------------------------------------------------------------------
    def ticks_us(self):
        return int((time.monotonic_ns() - self.t0) * self.scale) // 1000

    def sleep_until(self, tick):
        wait = (tick - self.ticks_us()) / self.scale - self.spin_us
        if wait > 0:
            time.sleep(wait / 1e6)
        while self.ticks_us() < tick:
            pass

    # travel: the stages' own, 0 at their home sensors ---------------------------
    @property
    def travel_min(self):
        return [0, 0, 0]

    @property
    def travel_max(self):
        return [self.counts] * 3

    # the host link -----------------------------------------------------------------
    def _client(self):
        if self.client is None:
            try:
                self.client, _ = self.server.accept()
                self.client.setblocking(False)
            except BlockingIOError:
                return None
        return self.client

    def serial_read(self):
        c = self._client()
        if c is None:
            return b""
        try:
            data = c.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:  # the host went: wait for the next one, as a USB board does
            c.close()
            self.client = None
        return data

    def serial_write(self, data):
        c = self._client()
        if c is not None:
            try:
                c.send(data)
            except OSError:
                pass  # full or gone: the frame is lost, as on a UART with a full FIFO

    def serial_room(self):
        return 4096  # with no host connected a write goes nowhere, as a USB port's with no host

    # the devices -------------------------------------------------------------------
    def _trigger_level(self):
        if self.trigger_line == "byte":
            return False
        return bool(getattr(self.trigger, self.trigger_line))

    def _poll(self):
        now = self.ticks_us()
        self.dev.poll(now)
        if self.trigger_line == "byte":
            edge = bool(self.trigger.read(self.trigger.in_waiting or 1))
        else:
            level = self._trigger_level()
            edge, self.trigger_was = level and not self.trigger_was, level
        if edge and self.latched is None:
            self.latched = self.dev.latch(now)
        return now

    def probe_latch(self):
        self._poll()
        out, self.latched = self.latched, None
        return out

    def temperatures(self):
        """Each file's reading (°C); None for one that cannot be read (a sensor unplugged)."""
        out = []
        for path in self.temperature_files:
            try:
                with open(path) as f:
                    out.append(int(f.read().strip()) / 1000.0)
            except (OSError, ValueError):
                out.append(None)
        return out
