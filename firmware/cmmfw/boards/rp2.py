# The Raspberry Pi Pico board (RP2040).
#
# Steps: one PIO state machine per motor turns (count, half-period) words into pulses, so
# Python is never in the step path: each 1 ms tick the controller's target becomes one word
# per motor, spread evenly over the next tick. Direction pins are set before the word goes.
# Lasers: the ILD 1302's 4-20 mA outputs through shunts on the three ADC inputs (GPIO 26-28),
# sampled at the laser rate in the tick and scaled to the sensors' 14-bit code space (the
# RS422 digital output needs three UARTs, one more than the RP2040 has).
# Probe: a hard Pin IRQ on the TP8's trigger output latches (tick, steps, laser frame) into
# preallocated storage; the loop reports it. Home sensors: one input per motor (low = home).
# Serial: the USB CDC REPL port, read without blocking; 0x03 is data (kbd_intr(-1)): only
# mpremote's interrupt sequence (cmmfw.console) reaches the REPL. Watchdog: machine.WDT,
# stopped for that REPL through the RP2040's WATCHDOG_CTRL (MicroPython's rp2 WDT has no
# deinit). Temperature: the RP2040's own sensor (ADC 4; datasheet 4.9.5: 27 °C at 0.706 V,
# -1.721 mV/K, about ±2 K without a one-point calibration: it says how warm the controller's box
# is, not the legs, which need sensors on the machine). Configuration: board.json on the flash.

import select
import sys
import time

import machine
import micropython
import rp2

from ..console import Interrupt
from .base import Board, fifo_skip

SYS_HZ = 125_000_000
PIO_HZ = 2_000_000  # 0.5 us per PIO cycle


@rp2.asm_pio(set_init=rp2.PIO.OUT_LOW, out_shiftdir=rp2.PIO.SHIFT_RIGHT)
def stepper():
    # word: bits 0-15 pulses - 1, bits 16-31 half-period in PIO cycles - 2 (the instruction names
    # are provided by the assembler while it runs this function)
    label("idle")
    pull(block)
    out(x, 16)
    out(isr, 16)
    label("pulse")
    set(pins, 1)
    mov(y, isr)
    label("high")
    jmp(y_dec, "high")
    set(pins, 0)
    mov(y, isr)
    label("low")
    jmp(y_dec, "low")
    jmp(x_dec, "pulse")
    jmp("idle")


WATCHDOG_CTRL = 0x40058000  # RP2040 datasheet 4.7: WATCHDOG_BASE + CTRL
WATCHDOG_ENABLE = 1 << 30


class Rp2Base(Board):
    """What every Pico board has: time, the USB serial link, the watchdog, the chip's temperature
    sensor and the probe pin; a board adds its motors and lasers."""

    def __init__(self, cfg):
        m = cfg["machine"]
        self.step_fm = [int(round(m["microstep"] * 1e12))] * 3
        self.travel_min = [0] * 3
        self.travel_max = [int((m["travel_max"] - m["home"]) / m["microstep"])] * 3
        self.speed_max = [int(m["max_speed"] / m["microstep"])] * 3
        self.accel_max = [int(m.get("max_accel", 20.0) / m["microstep"])] * 3
        self.laser_period_us = int(cfg.get("laser_period_us", 1333))
        self.loop_us = int(cfg.get("loop_us", 1000))
        self.chip_sensor = machine.ADC(4)
        self.chip_offset_K = float(cfg.get("chip_temperature_offset_K", 0.0))  # a one-point calibration
        self.latched = False
        self.elapsed, self.last_raw = 0, time.ticks_us()
        self.probe = machine.Pin(cfg["pins"]["probe"], machine.Pin.IN, machine.Pin.PULL_UP)
        self.probe.irq(self._trigger, machine.Pin.IRQ_FALLING, hard=True)
        micropython.kbd_intr(-1)  # 0x03 is data; only mpremote's sequence interrupts (cmmfw.console)
        self.interrupt = Interrupt()
        self.poll = select.poll()
        self.poll.register(sys.stdin, select.POLLIN)

    def ticks_us(self):
        raw = time.ticks_us()
        self.elapsed += time.ticks_diff(raw, self.last_raw)
        self.last_raw = raw
        return self.elapsed

    def sleep_until(self, tick):
        wait = tick - self.ticks_us()
        if wait > 0:
            time.sleep_us(wait)

    def serial_read(self):
        out = bytearray()
        while len(out) < 256 and self.poll.poll(0):
            b = sys.stdin.buffer.read(1)
            if not b:
                break  # nothing after all (a USB reconnect): the next tick reads again
            if self.interrupt.byte(b[0], time.ticks_us()):
                raise KeyboardInterrupt  # mpremote asks for the REPL (cmmfw.console)
            out.extend(b)
        return bytes(out)

    def serial_write(self, data):
        sys.stdout.buffer.write(data)

    def serial_room(self):
        return 4096  # a full CDC buffer blocks the write for up to 500 ms: the host reads continuously

    def watchdog_start(self, ms):
        self.wdt = machine.WDT(timeout=min(ms, 8388))  # the RP2040's longest

    def watchdog_feed(self, heap_free=0, heap_low=0):
        self.wdt.feed()

    def reset_cause(self):
        text = Board.reset_cause(self)
        if not text and machine.reset_cause() == machine.WDT_RESET:
            text = "watchdog: the loop stopped feeding it"
        return text

    def watchdog_stop(self):
        machine.mem32[WATCHDOG_CTRL] &= ~WATCHDOG_ENABLE

    def temperatures(self):
        volts = self.chip_sensor.read_u16() * 3.3 / 65535
        t = 27.0 - (volts - 0.706) / 0.001721 + self.chip_offset_K
        return [t if -40.0 <= t <= 85.0 else None]  # outside the chip's rated range: a broken reading, no number


class Rp2Board(Rp2Base):
    name = "rp2"

    def __init__(self, cfg):
        pins = cfg["pins"]
        self.positions = [0, 0, 0]
        self.frame = 0
        self.next_frame = 0
        self.latch = [0, 0, 0, 0, 0]  # tick, steps a, b, c, frame: written by the IRQ, no allocation
        Rp2Base.__init__(self, cfg)
        self.dir = [machine.Pin(p, machine.Pin.OUT) for p in pins["dir"]]
        self.sm = []
        for k, p in enumerate(pins["step"]):
            sm = rp2.StateMachine(k, stepper, freq=PIO_HZ, set_base=machine.Pin(p))
            sm.active(1)
            self.sm.append(sm)
        self.home = [machine.Pin(p, machine.Pin.IN, machine.Pin.PULL_UP) for p in pins["home"]]
        self.adc = [machine.ADC(ch) for ch in pins.get("adc", (0, 1, 2))]

    def _trigger(self, pin):
        if not self.latched:
            lt = self.latch
            lt[0] = self.ticks_us()
            lt[1], lt[2], lt[3] = self.positions[0], self.positions[1], self.positions[2]
            lt[4] = self.frame - 1
            self.latched = True

    def step_positions(self):
        return list(self.positions)

    def set_steps(self, targets):
        for k in range(3):
            d = targets[k] - self.positions[k]
            if not d:
                continue
            self.dir[k].value(1 if d > 0 else 0)
            n = abs(d)
            half = max(PIO_HZ * self.loop_us // 1_000_000 // (2 * n) - 2, 1)
            self.sm[k].put(((half & 0xFFFF) << 16) | ((n - 1) & 0xFFFF))
            self.positions[k] = targets[k]

    def hold(self):
        for sm in self.sm:
            sm.restart()  # drop the word in flight: the carriage stops within a tick's steps

    def zero(self, axis):
        self.positions[axis] = 0

    def home_sensor(self, axis):
        return self.home[axis].value() == 0

    def probe_latch(self):
        if not self.latched:
            return None
        lt = self.latch
        out = (lt[0], [lt[1], lt[2], lt[3]], lt[4])
        self.latched = False
        return out

    def laser_frames(self):
        now = self.ticks_us()
        lost = fifo_skip(self.next_frame, now, self.laser_period_us, self.laser_fifo)
        self.frame += lost
        self.next_frame += lost * self.laser_period_us
        while self.next_frame <= now:
            # 4-20 mA over the 16-bit ADC reading -> the 14-bit code space of the digital output
            codes = [max(0, min(16383, (a.read_u16() * 16383 // 65535 - 3277) * 16383 // 13106)) for a in self.adc]
            yield self.frame, self.next_frame, codes
            self.frame += 1
            self.next_frame += self.laser_period_us
