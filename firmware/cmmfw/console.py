# The console interrupt, kept for mpremote alone.
#
# A USB CDC driver (and the sim board's reader, before this) turns every 0x03 byte into
# KeyboardInterrupt: one byte of line noise in any kilobyte dropped the controller to the
# REPL. A frame never holds 0x03 (the stuffing removes it), so the controller reads 0x03 as
# data (micropython.kbd_intr(-1) on the boards that interrupt by themselves) and interrupts
# only on what mpremote sends to enter the REPL: CR then Ctrl-C, after the line was quiet
# for QUIET_US. A connected host is never quiet that long (its heartbeats are 50 ms apart), so
# noise and a live link cannot stop the controller; mpremote, which talks to a board nobody
# else holds, can.

QUIET_US = 200000  # real time, whatever the board's clock scale


class Interrupt:
    """Feed each received byte with the real time (us); ``byte`` says when to interrupt."""

    def __init__(self):
        self.last_us = None
        self.armed = False  # a CR after a quiet line: a Ctrl-C now is mpremote's

    def byte(self, b, now_us):
        quiet = self.last_us is None or now_us - self.last_us >= QUIET_US
        self.last_us = now_us
        if b == 3 and self.armed:
            self.armed = False
            return True
        self.armed = b == 13 and quiet
        return False
