# optoNCDT ILD 13xx/14xx digital output (RS422), binary format of the ILD1401 data protocol
# (optoNCDT 1402 manual, "Serial Interface RS422", 8.1.1: the same family as the ILD 1302): each
# measured value is a 14-bit word in two bytes, the high byte first; the top bit of each byte is a
# flag, 1 for the high byte (D13..D7 below it), 0 for the low byte (D6..D0). Default line: 38400
# baud, 8N1 (ILD1401 protocol), so 750 values/s take 15 kbit/s of it. Codes from the machine file's
# error_code_min (16370) up are the sensor's error codes (no target, out of range): passed on as
# codes, which the host flags, never turned into lengths here.
#
# The format has no checksum: a lost byte is found by the flags (a high byte after a high byte, a
# low byte with no high byte before it) and counted, but garbage that happens to pair up decodes as
# a value. Written by hand: no maintained MicroPython library speaks it.

BAUD = 38400
CODE_MAX = 16383


def encode(code):
    """The two bytes the sensor sends for a 14-bit code (the emulator's side)."""
    return bytes((0x80 | (code >> 7) & 0x7F, code & 0x7F))


class Stream:
    """One sensor's bytes in, its codes out; ``stats``: bytes that did not make a value."""

    def __init__(self):
        self.high = None
        self.stats = {"values": 0, "lost_high": 0, "lost_low": 0}

    def feed(self, data):
        """The codes completed by ``data`` (bytes), in order."""
        out = []
        for b in data:
            if b & 0x80:
                if self.high is not None:
                    self.stats["lost_low"] += 1  # a high byte whose low byte never came
                self.high = b & 0x7F
            elif self.high is None:
                self.stats["lost_high"] += 1  # a low byte whose high byte was lost
            else:
                out.append(self.high << 7 | b)
                self.high = None
        self.stats["values"] += len(out)
        return out
