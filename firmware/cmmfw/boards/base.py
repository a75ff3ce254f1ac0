# The board contract: everything the controller asks of hardware. A board subclasses Board and
# provides each method not given here; the board conformance test (tests/firmware/test_boards.py)
# runs every board against it on the unix port, hardware modules stood in.
#
# Units: steps (microsteps), us (ticks), raw 14-bit laser codes (the ILD 13xx's code space; codes
# from 16370 are the sensors' error codes), °C, bytes (heap).

import os

from ..runtime import print_exception

RESET_FILE = "reset.txt"  # on the board's flash: why the controller last restarted, for the next identity
LASER_FIFO = 256  # frames a board keeps for a late loop (0.34 s at 750 Hz); older ones are lost, and counted


def fifo_skip(next_tick, now, period_us, depth):
    """How many of the frames due from ``next_tick`` to ``now`` (us) a FIFO of ``depth`` frames has
    lost: a loop that comes late finds only the newest, as with a sensor's UART FIFO."""
    due = (now - next_tick) // period_us + 1 if now >= next_tick else 0
    return due - depth if due > depth else 0


class Board:
    name = "?"
    # a board whose motor controllers home themselves (start_home, home_done); else the controller
    # searches for the home sensors with set_steps
    homes_itself = False
    # set by the board's __init__: femtometres per microstep (3 ints), hard travel in steps (3 ints
    # each, min < max, 0 at the home sensor once homed), top speed (steps/s) and acceleration
    # (steps/s^2), and the lasers' frame period (us)
    step_fm = travel_min = travel_max = speed_max = accel_max = None
    laser_period_us = 0
    laser_fifo = LASER_FIFO  # frames laser_frames keeps for a late loop
    # us an idle loop (nothing moving, armed or owed) may leave between its ticks without the board
    # losing input: a tick's, where a receiver's FIFO holds two ms of a sensor (a PIO's 8 bytes)
    idle_tick_us = 1000

    # time
    def ticks_us(self):
        """A monotonic integer count of microseconds (never wraps in practice)."""
        raise NotImplementedError

    def sleep_until(self, tick):
        """Wait until ticks_us() reaches tick (return at once if it has)."""
        raise NotImplementedError

    # serial: the host link
    def serial_read(self):
        """The bytes that have arrived, without blocking (b"" for none)."""
        raise NotImplementedError

    def serial_write(self, data):
        raise NotImplementedError

    def serial_room(self):
        """How many bytes serial_write takes now without blocking."""
        raise NotImplementedError

    # motors
    def step_positions(self):
        """The three step counts now (a list of 3 ints)."""
        raise NotImplementedError

    def set_steps(self, targets):
        """Go to these step counts within this tick (the controller's profile keeps each step small)."""
        raise NotImplementedError

    def hold(self):
        """Stop every motor where it is now (steps in flight abandoned)."""
        raise NotImplementedError

    def settled(self):
        """Whether every motor stands where set_steps last sent it (step drivers: at once; motor
        controllers on a serial line: once they report so). A move is done only when it is."""
        return True

    def start_home(self, axes):
        """A board that homes itself: home the motors in the bit mask ``axes``."""
        raise NotImplementedError

    def home_done(self, axis):
        """A board that homes itself: whether motor axis has found its sensor (its count 0 there)."""
        raise NotImplementedError

    def zero(self, axis):
        """Homing found the home sensor of motor axis (0 = a): its step count becomes 0 here."""
        raise NotImplementedError

    def home_sensor(self, axis):
        """Whether motor axis's home sensor is active."""
        raise NotImplementedError

    # lasers and probe
    def laser_frames(self):
        """The laser frames since the last call, oldest first: (frame index, tick, [3 raw codes]); at most
        LASER_FIFO of them (the newest: the gap in the indices says how many were lost), and made one at
        a time (a generator) where the board can, so that a late loop never holds them all at once."""
        raise NotImplementedError

    def probe_latch(self):
        """The probe's trigger since the last call, latched at its edge: (tick, [3 step counts], the
        newest laser frame index at that tick), or None."""
        raise NotImplementedError

    def faults(self):
        """Faults the devices raised since the last call: (FAULT_* code, detail, text naming the
        device), for the controller to latch; none on a board without devices of its own."""
        return []

    def temperatures(self):
        """The temperature sensors' readings (°C, None for one without a reading): none here."""
        return []

    # watchdog: the controller starts it, feeds it every tick, stops it for the REPL
    def watchdog_start(self, ms):
        pass

    def watchdog_feed(self, heap_free=0, heap_low=0):
        """Feed the watchdog; the heap figures (bytes) go with it where the board can keep them for a
        reset's record (the virtual board's launcher)."""

    def watchdog_stop(self):
        pass

    # resets: the cause of the last one, for the identity
    def reset_cause(self):
        """Why the controller last restarted: the record a crash (``record_reset``) or the watchdog left
        on the flash, read once and removed; "" at power-up."""
        try:
            with open(RESET_FILE) as f:
                text = f.readline()  # the cause; the traceback after it is for whoever reads the flash
            os.remove(RESET_FILE)
        except OSError:
            return ""
        return text.strip()

    def record_reset(self, text, exc=None):
        """Leave ``text`` (one line) and the traceback of ``exc`` on the flash for the next boot's
        identity (the loop died of an exception)."""
        try:
            with open(RESET_FILE, "w") as f:
                f.write(text + "\n")
                if exc is not None:
                    print_exception(exc, f)
        except OSError:
            pass  # a full or read-only flash: the fault event said it already
