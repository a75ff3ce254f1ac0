# The sim board: the controller under the MicroPython unix port, on a simulated machine.
#
# Serial: the process's stdin/stdout, which the launcher connects to a pty and relays to
# socket://127.0.0.1:PORT, so the host, pyserial and mpremote talk to it as to a USB board.
# mpremote's interrupt (CR, Ctrl-C after a quiet line; cmmfw.console) raises KeyboardInterrupt,
# so mpremote can interrupt the controller into the REPL; any other 0x03 is data. Time runs at `time_scale`
# times real time. Ground truth (the true tip, for tests only) is served as JSON lines on
# 127.0.0.1:truth_port; the line "hang" there stops the loop for good (to test the watchdog), "crash"
# raises in it (to test the record a reset leaves).
# Watchdog: the same contract as rp2's, kept by the launcher: start, feeds (UDP datagrams to
# 127.0.0.1:watchdog_port, at most every FEED_US of real time) and stop; a board that stops
# feeding is killed and booted again.

import json
import select
import socket
import sys
import time

from ..console import Interrupt
from .base import Board, fifo_skip
from .plant import Plant

CHUNK = 512
LINEAR_STEPS = 1000  # steps (0.1 mm) in one tick: the trigger's crossing is interpolated linearly below
SERIAL_ROOM = 4096  # bytes a write may take when the pty reports room (POLLOUT): a frame is far smaller
FEED_US = 50000
# board us the clock moves at most between two looks at it: a longer gap is this process starved by the
# PC it runs on (a real controller never is), and the twin's whole world waits rather than running the
# gap in one tick (at 10x a 1 s stall was 7500 laser frames at once: the heap ran out, the watchdog fired)
MAX_GAP_US = 200000


class SimBoard(Board):
    name = "sim"
    # its FIFOs hold a laser_fifo of frames and a pty's kilobytes: an idle loop ticks every 5 ms (an idle
    # 5x board took half a core at 1 ms, and the suite's boards idle most of the time)
    idle_tick_us = 5000

    def __init__(self, cfg):
        self.cfg = cfg
        m = cfg["machine"]
        self.scale = float(cfg.get("time_scale", 1.0))
        self.plant = Plant(cfg, cfg.get("seed", 1))
        self.step_fm = [int(round(m["microstep"] * 1e12))] * 3
        self.travel_mm = (m["travel_min"], m["travel_max"])
        self.speed_max = [int(m["max_speed"] / m["microstep"])] * 3
        self.accel_max = [int(m.get("max_accel", 20.0) / m["microstep"])] * 3
        self.laser_period_us = int(cfg["laser"]["period_us"])
        self.t0 = time.ticks_us()
        self.elapsed = 0  # real us, accumulated across ticks_us wraps (less the gaps the process was starved)
        self.max_gap = MAX_GAP_US / self.scale  # real us
        self.last_raw = self.t0
        self.next_frame_tick = 0
        self.frame = 0
        self.latched = None
        self.last_tick = 0
        self.span = (0, None, 0, None)  # the last tick's (tick, leg lengths mm) at its start and its end
        self.last_pen = self.plant.penetration()
        self.max_penetration = self.last_pen
        self.poll = select.poll()
        self.poll.register(sys.stdin.buffer, select.POLLIN)
        self.out_poll = select.poll()
        self.out_poll.register(1, select.POLLOUT)
        self.stdin, self.stdout = sys.stdin.buffer, sys.stdout.buffer
        self.interrupt = Interrupt()
        self.truth = None
        self.truth_clients = []
        self.wdt_sock, self.last_feed = None, time.ticks_us()
        port = cfg.get("truth_port")
        if port:
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(socket.getaddrinfo("127.0.0.1", port)[0][-1])
            s.listen(2)
            s.setblocking(False)
            self.truth = s

    def _travel(self, end):
        """Hard travel limit in steps from where the step count is zero now (moves with homing)."""
        p, out = self.plant, []
        for axis in range(3):
            zero_at = p.home + p.power_up[axis]
            out.append(int((self.travel_mm[end] - zero_at) / (p.microstep * p.motor_scale[axis])))
        return out

    @property
    def travel_min(self):
        return self._travel(0)

    @property
    def travel_max(self):
        return self._travel(1)

    # watchdog ----------------------------------------------------------------
    def _wdt(self, msg):
        port = self.cfg.get("watchdog_port")
        if port:
            if self.wdt_sock is None:
                self.wdt_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.wdt_addr = socket.getaddrinfo("127.0.0.1", port)[0][-1]
            self.wdt_sock.sendto(msg, self.wdt_addr)

    def watchdog_start(self, ms):
        self._wdt(b"start %d" % ms)

    def watchdog_feed(self, heap_free=0, heap_low=0):
        now = time.ticks_us()
        if time.ticks_diff(now, self.last_feed) >= FEED_US:
            self.last_feed = now
            self._wdt(b"feed %d %d" % (heap_free, heap_low))  # the launcher's record of a reset names them

    def watchdog_stop(self):
        self._wdt(b"stop")

    # time --------------------------------------------------------------------
    def ticks_us(self):
        raw = time.ticks_us()
        self.elapsed += min(time.ticks_diff(raw, self.last_raw), self.max_gap)
        self.last_raw = raw
        return int(self.elapsed * self.scale)

    def sleep_until(self, tick):
        self.serve_truth()
        wait = (tick - self.ticks_us()) / self.scale
        if wait > 0:
            time.sleep_us(int(wait))

    # serial ------------------------------------------------------------------
    def serial_read(self):
        out = bytearray()
        while len(out) < CHUNK and self.poll.poll(0):
            b = self.stdin.read(1)
            if not b:
                raise SystemExit  # the relay went away: like unplugging the board
            if self.interrupt.byte(b[0], time.ticks_us()):
                raise KeyboardInterrupt  # mpremote asks for the REPL
            out.extend(b)
        return bytes(out)

    def serial_write(self, data):
        self.stdout.write(data)

    def serial_room(self):
        # a pty nobody drains (a starved relay) would block the write, the loop and the watchdog
        # feed: with no room the controller drops the frame (tx_dropped), as a UART with a full FIFO
        return SERIAL_ROOM if self.out_poll.poll(0) else 0

    # motors ------------------------------------------------------------------
    def step_positions(self):
        return list(self.plant.steps)

    def set_steps(self, targets):
        """Apply the tick's steps; a trigger edge on the way is latched at its interpolated instant,
        with the step counts of that instant (an IRQ's), however long the tick was."""
        before, now = self.last_pen, self.ticks_us()
        self.plant.warm(now / 1e6)
        start, legs = list(self.plant.steps), list(self.plant.l)
        self.plant.move(targets)
        pen = self.plant.penetration()
        if pen > self.max_penetration:
            self.max_penetration = pen
        if self.latched is None and pen >= self.plant.pretravel > before:
            f = (self.plant.pretravel - before) / (pen - before)
            if max(abs(targets[k] - start[k]) for k in range(3)) > LINEAR_STEPS:
                f = self._crossing(start, targets)  # a long tick: the penetration is not linear in it
            tick = self.last_tick + int((now - self.last_tick) * f)
            # the newest frame at that instant (frames up to now are made after this tick's steps)
            late = (tick - self.next_frame_tick) // self.laser_period_us + 1 if tick >= self.next_frame_tick else 0
            self.latched = (tick, _between(start, targets, f), self.frame - 1 + late)
        self.span = (self.last_tick, legs, now, list(self.plant.l))
        self.last_pen, self.last_tick = pen, now

    def _crossing(self, start, targets):
        """The share of this tick's steps at which the probe's pretravel was reached (bisection on
        the plant: a linear guess is off by about a µm per mm moved in the tick)."""
        p, lo, hi = self.plant, 0.0, 1.0
        for _ in range(16):
            mid = (lo + hi) / 2
            p.place(_between(start, targets, mid))
            if p.penetration() >= p.pretravel:
                hi = mid
            else:
                lo = mid
        p.place(targets)
        return hi

    def hold(self):
        pass  # steps are applied at once here: nothing in flight to abort

    def zero(self, axis):
        self.plant.zero(axis)

    def home_sensor(self, axis):
        return self.plant.at_home(axis)

    def probe_latch(self):
        out, self.latched = self.latched, None
        return out

    # lasers ------------------------------------------------------------------
    def laser_frames(self):
        """Frames up to now, each measuring the legs at its own tick: a frame inside the last tick
        gets the lengths interpolated along the tick's move (a loop that ran late, a starved
        process, jumps far in one tick; the sensors do not wait for it)."""
        now = self.ticks_us()
        self.plant.warm(now / 1e6)
        lost = fifo_skip(self.next_frame_tick, now, self.laser_period_us, self.laser_fifo)
        self.frame += lost
        self.next_frame_tick += lost * self.laser_period_us
        t0, l0, t1, l1 = self.span
        moved = l0 is not None and l0 != l1
        while self.next_frame_tick <= now:
            t = self.next_frame_tick
            legs = None
            if moved and t0 <= t < t1:
                f = (t - t0) / (t1 - t0)
                legs = [l0[k] + (l1[k] - l0[k]) * f for k in range(3)]
            yield self.frame, t, self.plant.laser_codes(legs)
            self.frame += 1
            self.next_frame_tick += self.laser_period_us

    def temperatures(self):
        return self.plant.sensors()

    # ground truth ---------------------------------------------------------------
    def command(self, words):
        """A command on the truth port (other than "hang" and "crash"): "place K", the operator putting the
        artefact at its K-th position (``placements``; "place -1": taking it off the table)."""
        if words and words[0] == b"place":
            self.plant.place_artefact(int(words[1]))

    def extra_truth(self):
        """What a board adds to the ground truth: nothing here."""
        return {}

    def serve_truth(self):
        if self.truth is None:
            return
        try:
            c, _ = self.truth.accept()
            c.setblocking(False)
            self.truth_clients.append(c)
        except OSError:
            pass
        for c in list(self.truth_clients):
            try:
                line = c.recv(64)
            except OSError:
                continue
            if not line:
                self.truth_clients.remove(c)
                c.close()
                continue
            if line.startswith(b"hang"):
                while True:  # a controller stuck in a loop: only the watchdog gets it out
                    pass
            if line.startswith(b"crash"):  # a bug in the loop: main.py keeps its record, the watchdog resets
                raise RuntimeError("crash asked for on the truth port")
            if not line.startswith(b"truth"):
                self.command(line.split())
            p = self.plant
            truth = p.truth()
            truth.update({"tick": self.ticks_us(), "max_penetration": self.max_penetration, "frame": self.frame})
            truth.update(self.extra_truth())
            c.send(json.dumps(truth).encode() + b"\n")


def _between(a, b, f):
    """Step counts a fraction ``f`` of the way from ``a`` to ``b``."""
    return [a[k] + int(round((b[k] - a[k]) * f)) for k in range(3)]
