# The Pico board for the thesis's own devices: the Zaber T-LSR chain on UART0 (through an RS-232
# level shifter), the three ILD 1302 RS422 digital outputs through RS422 receivers, laser a on
# UART1's receiver and lasers b and c on PIO receivers (the RP2040 has two UARTs; a PIO state
# machine samples a line at 8x its baud rate, the program of the RP2040's own UART example), the
# TP8 trigger on a pin IRQ that stamps the tick (the stages' positions at that tick come from the
# chain driver's model). Time, USB serial, watchdog and the chip's temperature as on rp2.
#
# board.json: {"board": "rp2-zaber-ild", "machine": {microstep, home, travel_max, max_speed,
#   max_accel}, "laser": {"range" (mm)}, "pins": {"zaber_tx": 0, "zaber_rx": 1, "laser_rx": [5, 6, 7],
#   "probe": 15}, optional "zaber_baud", "ild_baud"}. UART0's TX/RX pins: GPIO 0/1, 12/13 or 16/17;
# UART1's RX: GPIO 5, 9, 21 or 25 (its TX pin, one below, is left unused); PIO receivers on any pin.
#
# A PIO receiver's FIFO holds 8 bytes (joined): 2 ms of a sensor at 38400 baud, so the loop must
# read it within two ticks; a longer stall loses bytes, which the receiver finds by their flags
# and latches (FAULT_LASER), never as values.

import machine
import rp2

from ..devices import ild, zaber
from .devices import Devices, WithDevices
from .rp2 import Rp2Base

UART1_TX_FOR_RX = {5: 4, 9: 8, 21: 20, 25: 24}


@rp2.asm_pio(in_shiftdir=rp2.PIO.SHIFT_RIGHT, fifo_join=rp2.PIO.JOIN_RX)
def uart_rx():
    # 8N1 at 8 PIO cycles per bit: wait for the start bit, sample each data bit mid-way, push the
    # byte if the stop bit is high, else wait for the line to go idle (a framing error: dropped)
    label("start")
    wait(0, pin, 0)
    set(x, 7)[10]
    label("bitloop")
    in_(pins, 1)
    jmp(x_dec, "bitloop")[6]
    jmp(pin, "good_stop")
    wait(1, pin, 0)
    jmp("start")
    label("good_stop")
    push(block)


class PioRx:
    """A PIO receiver read like a UART: read() -> the bytes in its FIFO, or None."""

    def __init__(self, n, pin, baud):
        self.sm = rp2.StateMachine(n, uart_rx, freq=8 * baud, in_base=machine.Pin(pin, machine.Pin.IN,
                                   machine.Pin.PULL_UP), jmp_pin=machine.Pin(pin))
        self.sm.active(1)

    def read(self):
        n = self.sm.rx_fifo()
        if not n:
            return None
        return bytes([self.sm.get() >> 24 for _ in range(n)])  # the byte sits in the word's top 8 bits


class Rp2DevicesBoard(WithDevices, Rp2Base):
    name = "rp2-zaber-ild"

    def __init__(self, cfg):
        self.trigger_tick = 0
        Rp2Base.__init__(self, cfg)
        pins = cfg["pins"]
        zbaud, ibaud = cfg.get("zaber_baud", zaber.BAUD), cfg.get("ild_baud", ild.BAUD)
        chain = machine.UART(0, baudrate=zbaud, tx=machine.Pin(pins["zaber_tx"]), rx=machine.Pin(pins["zaber_rx"]))
        rx = pins["laser_rx"]
        lasers = [machine.UART(1, baudrate=ibaud, tx=machine.Pin(UART1_TX_FOR_RX[rx[0]]), rx=machine.Pin(rx[0])),
                  PioRx(0, rx[1], ibaud), PioRx(1, rx[2], ibaud)]
        self.dev = Devices(chain, lasers, self.ticks_us, self.travel_max[0], self.speed_max[0], self.accel_max[0],
                           self.laser_period_us, cfg["laser"]["range"] / 16368 * 1.02, zbaud, ibaud)

    def _trigger(self, pin):
        if not self.latched:  # the tick only: no allocation in a hard IRQ
            self.trigger_tick = self.ticks_us()
            self.latched = True

    def _poll(self):
        now = self.ticks_us()
        self.dev.poll(now)
        return now

    def probe_latch(self):
        self._poll()
        if not self.latched:
            return None
        self.latched = False
        return self.dev.latch(self.trigger_tick)
