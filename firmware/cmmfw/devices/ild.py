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


ERROR_MIN = 16370  # from here up: the sensor's error codes
IMPLAUSIBLE = 16383  # a value the driver refuses: a jump no leg makes between two of the sensor's values
WINDOW = 64  # values over which the driver finds the sensor's clock (the earliest-read of them)
SYNC_VALUES = 2  # values read before the stream counts as in step (a start mid-value is not an error)
# values kept for at(): the board's laser FIFO reaches 256 frames back, the sensor's values come about as
# often; while nobody asks (homing) the oldest go, so a long wait never grows the list (it asked 64 kB)
VALUES_KEEP = 512


class Receiver:
    """One sensor's stream on a UART: codes with the instant the sensor sent each (board us).

    A UART hands bytes over without times: a value read at tick ``now`` left the sensor at most one
    poll earlier. The sensor's own clock is steady, so value ``k`` left at ``t0 + k·period``; the
    earliest-read value of the last WINDOW fixes ``t0`` to within the poll's spread (the clock's drift
    over a window, 64 × 1.33 ms at 50 ppm, is 4 µs). ``max_jump``: codes one value may differ from the
    last before it is refused (a leg at full speed moves far less in 1.33 ms); ``silent_us``: no value
    this long and the sensor is lost. ``events``: (kind, text) for the board to latch."""

    def __init__(self, name, period_us, max_jump, silent_us, baud=BAUD):
        self.name, self.period, self.max_jump, self.silent_us = name, period_us, max_jump, silent_us
        self.value_us = 20000000 / baud  # two bytes of ten bits: the value was complete this long after it left
        self.stream = Stream()
        self.k = 0
        self.offsets = []
        self.values = []  # (sent us, code), oldest first
        self.last = None
        self.last_read = None
        self.lost = False
        self.first = None  # (tick, value count) of the first read that brought values: the sensor's rate
        self.events = []
        self.stats = {"implausible": 0, "lost": 0}

    def poll(self, data, now):
        """Take ``data`` (bytes read at tick ``now``, or None)."""
        framing = self.stream.stats["lost_high"] + self.stream.stats["lost_low"]
        codes = self.stream.feed(data or b"")
        if self.k >= SYNC_VALUES and self.stream.stats["lost_high"] + self.stream.stats["lost_low"] > framing:
            self.events.append("laser %s: stream garbled (a byte out of place)" % self.name)
        for code in codes:
            self.offsets.append(now - self.value_us - self.k * self.period)
            if len(self.offsets) > WINDOW:
                self.offsets.pop(0)
            t = min(self.offsets) + self.k * self.period
            self.k += 1
            last = self.last
            if code < ERROR_MIN and last is not None and last < ERROR_MIN and abs(code - last) > self.max_jump:
                self.stats["implausible"] += 1
                if self.k > SYNC_VALUES:
                    self.events.append("laser %s: implausible value (a jump of %d codes)" % (self.name, code - last))
                self.last = code
                code = IMPLAUSIBLE
            else:
                self.last = code
            self.values.append((t, code))
            if len(self.values) > VALUES_KEEP:
                self.values.pop(0)
        if codes:
            self.last_read, self.lost = now, False
            if self.first is None:
                self.first = (now, self.k)
        elif self.last_read is not None and now - self.last_read > self.silent_us and not self.lost:
            self.lost = True
            self.stats["lost"] += 1
            self.events.append("laser %s: no data for %d ms" % (self.name, (now - self.last_read) // 1000))

    def rate_hz(self):
        """The sensor's own value rate as read so far (Hz; its clock is not the board's), or None."""
        if self.first is None or self.last_read == self.first[0]:
            return None
        return (self.k - self.first[1]) * 1e6 / (self.last_read - self.first[0])

    def at(self, t):
        """The code at tick ``t``, interpolated between the values either side (an error code if
        either is one); None while no value after ``t`` has come (or ever will: a lost sensor)."""
        v = self.values
        while len(v) > 2 and v[1][0] <= t:
            v.pop(0)
        if self.lost:
            return IMPLAUSIBLE
        if len(v) < 2 or v[-1][0] < t:
            return None
        (t0, c0), (t1, c1) = v[0], v[1]
        if c0 >= ERROR_MIN or c1 >= ERROR_MIN:
            return max(c0, c1)
        if t <= t0:
            return c0
        return int(c0 + (c1 - c0) * (t - t0) / (t1 - t0) + 0.5)


class Sensor:
    """The emulator's side: one sensor sending its code every ``period_us`` of its own clock
    (``drift_ppm`` off the board's, starting at ``phase_us``), each as two bytes on its line."""

    def __init__(self, port, period_us, drift_ppm=0.0, phase_us=0.0):
        self.port = port
        self.period = period_us * (1.0 + drift_ppm * 1e-6)
        self.next = phase_us
        self.garbage = 0  # bytes of noise to send before the next value (a test's fault)
        self.silent = False

    def due(self, now):
        """The instants (us) of the values due by ``now``."""
        out = []
        while self.next <= now:
            out.append(self.next)
            self.next += self.period
        return out

    def send(self, code, at):
        if self.silent:
            return
        if self.garbage:
            self.port.send_at(bytes([0x5A, 0xC3, 0x11][:self.garbage]), at)
            self.garbage = 0
        self.port.send_at(encode(code), at)
