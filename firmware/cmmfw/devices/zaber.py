# Zaber Binary protocol (the T-LSR stages' integrated controllers, RS-232, daisy-chained): every
# command and reply is six bytes, the device number (0: all on the chain), the command number and
# a signed 32-bit little-endian datum. Command and error numbers as Zaber's Binary Protocol Manual
# gives them (and zaber_motion's binary.CommandCode). A binary packet has no delimiter: a reader
# that loses a byte realigns by the silence between packets (PACKET_GAP_US), as the devices do.
# Default line: 9600 baud 8N1, so one packet takes 6.25 ms and a move command to each of three
# stages about 19 ms: the chain takes setpoints at about 50 Hz, not the 1 kHz the step drivers
# take, and a coordinated path is cut into segments no shorter than that.
#
# ``Chain`` is the devices' side, for the emulators the driver is tested against: stages with
# their own speed and acceleration, microstep positions, a home sensor, and error replies.
# Written by hand: zaber_motion needs CPython and a desktop OS; this runs on the controller too.

RESET = 0
HOME = 1
RENUMBER = 2
MOVE_ABSOLUTE = 20
MOVE_RELATIVE = 21
MOVE_AT_CONSTANT_SPEED = 22
STOP = 23
SET_TARGET_SPEED = 42
SET_ACCELERATION = 43
RETURN_DEVICE_ID = 50
RETURN_FIRMWARE_VERSION = 51
RETURN_STATUS = 54
ECHO_DATA = 55
RETURN_CURRENT_POSITION = 60
ERROR = 255

# error numbers (the datum of an ERROR reply)
E_CANNOT_HOME = 1
E_ABSOLUTE_POSITION = 20
E_RELATIVE_POSITION = 21
E_VELOCITY = 22
E_SPEED = 42
E_ACCELERATION = 43
E_COMMAND = 64
ERRORS = {E_CANNOT_HOME: "cannot home", E_ABSOLUTE_POSITION: "target position out of range",
          E_RELATIVE_POSITION: "target position out of range", E_VELOCITY: "velocity invalid",
          E_SPEED: "target speed out of range", E_ACCELERATION: "acceleration out of range",
          E_COMMAND: "command invalid"}

# status numbers (RETURN_STATUS)
IDLE, HOMING, MOVING_AT_SPEED, MOVING_ABSOLUTE, MOVING_RELATIVE = 0, 1, 22, 20, 21

BAUD = 9600
PACKET_GAP_US = 5000  # a packet's bytes come back to back; this much silence ends a partial one


def packet(device, command, data=0):
    """The six bytes of one command or reply."""
    d = data & 0xFFFFFFFF
    return bytes((device & 0xFF, command & 0xFF, d & 0xFF, d >> 8 & 0xFF, d >> 16 & 0xFF, d >> 24 & 0xFF))


def datum(b, k):
    """The signed 32-bit datum of the packet at ``b[k:k + 6]``."""
    d = b[k + 2] | b[k + 3] << 8 | b[k + 4] << 16 | b[k + 5] << 24
    return d - 0x100000000 if d & 0x80000000 else d


class Reader:
    """Bytes in, ``(device, command, datum)`` packets out; ``stats`` counts bytes dropped."""

    def __init__(self):
        self.buf = b""
        self.last_us = None
        self.stats = {"packets": 0, "dropped_bytes": 0}

    def feed(self, data, now_us):
        if self.buf and self.last_us is not None and now_us - self.last_us > PACKET_GAP_US:
            self.stats["dropped_bytes"] += len(self.buf)  # a partial packet, then silence: it lost a byte
            self.buf = b""
        if data:
            self.last_us = now_us
        self.buf += data
        out = []
        n = len(self.buf) // 6
        for k in range(n):
            b = self.buf
            out.append((b[6 * k], b[6 * k + 1], datum(b, 6 * k)))
        self.buf = self.buf[6 * n:]
        self.stats["packets"] += n
        return out


class Stage:
    """One T-LSR stage as its controller runs it (positions in microsteps, speeds in microsteps/s,
    acceleration in microsteps/s²); ``home_at``: where its home sensor is, in its own counts."""

    def __init__(self, number, max_position, speed, accel, home_at=0, firmware=623, device_id=6320):
        self.number, self.max_position, self.speed, self.accel = number, max_position, speed, accel
        self.position, self.home_at, self.homed = 0.0, home_at, False
        self.firmware, self.device_id = firmware, device_id
        self.target, self.velocity, self.status, self.command = None, 0.0, IDLE, 0

    def handle(self, command, data):
        """The reply ``(command, datum)`` now, or None where the reply comes when the move ends."""
        if command in (MOVE_ABSOLUTE, MOVE_RELATIVE):
            target = data if command == MOVE_ABSOLUTE else int(self.position) + data
            if not 0 <= target <= self.max_position:
                return ERROR, E_ABSOLUTE_POSITION if command == MOVE_ABSOLUTE else E_RELATIVE_POSITION
            self.target, self.status, self.command = target, command, command
            return None
        if command == HOME:
            self.target, self.status, self.command = None, HOMING, HOME
            return None
        if command == MOVE_AT_CONSTANT_SPEED:
            if abs(data) > self.speed:
                return ERROR, E_VELOCITY
            self.target, self.status, self.command, self.velocity = None, MOVING_AT_SPEED, command, float(data)
            return None
        if command == STOP:
            self.target, self.status, self.velocity = None, IDLE, 0.0  # held at once: a stop is a stop
            return STOP, int(self.position)
        if command == SET_TARGET_SPEED:
            if data <= 0:
                return ERROR, E_SPEED
            self.speed = data
            return command, data
        if command == SET_ACCELERATION:
            if data <= 0:
                return ERROR, E_ACCELERATION
            self.accel = data
            return command, data
        if command == RETURN_CURRENT_POSITION:
            return command, int(self.position)
        if command == RETURN_STATUS:
            return command, self.status
        if command == RETURN_FIRMWARE_VERSION:
            return command, self.firmware
        if command == RETURN_DEVICE_ID:
            return command, self.device_id
        if command == ECHO_DATA:
            return command, data
        return ERROR, E_COMMAND

    def advance(self, dt_s):
        """Run for ``dt_s`` seconds; the reply ``(command, datum)`` of a move that ended, or None."""
        if self.status == IDLE:
            return None
        if self.status == MOVING_AT_SPEED:
            self.position = min(max(self.position + self.velocity * dt_s, 0.0), float(self.max_position))
            return None
        goal = self.home_at if self.status == HOMING else self.target
        gap = goal - self.position
        stopping = self.velocity * self.velocity / (2 * self.accel)  # trapezoid: brake in time
        direction = 1.0 if gap > 0 else -1.0
        if abs(gap) <= stopping or self.velocity * direction < 0:
            self.velocity -= direction * self.accel * dt_s if abs(self.velocity) > 0 else 0.0
        else:
            self.velocity = direction * min(abs(self.velocity) + self.accel * dt_s, self.speed)
        step = self.velocity * dt_s
        if abs(step) >= abs(gap) or abs(gap) < 0.5:
            self.position, self.velocity = float(goal), 0.0
            if self.status == HOMING:  # the sensor found: counts start at 0 here
                self.position, self.home_at, self.homed = 0.0, self.home_at - goal, True
            self.status = IDLE
            return self.command, int(self.position)
        self.position += step
        return None


class Chain:
    """Stages daisy-chained on one line: commands in (bytes), replies out (bytes), in chain order."""

    def __init__(self, stages):
        self.stages = list(stages)
        self.reader = Reader()

    def receive(self, data, now_us):
        out = b""
        for device, command, data_ in self.reader.feed(data, now_us):
            if command == RENUMBER and device == 0:  # each takes its place on the chain as its number
                for k, s in enumerate(self.stages):
                    s.number = k + 1
                    out += packet(s.number, RENUMBER, s.number)
                continue
            for s in self.stages:
                if device in (0, s.number):
                    r = s.handle(command, data_)
                    if r is not None:
                        out += packet(s.number, r[0], r[1])
        return out

    def advance(self, dt_s):
        """Every stage runs for ``dt_s``; the replies of the moves that ended."""
        out = b""
        for s in self.stages:
            r = s.advance(dt_s)
            if r is not None:
                out += packet(s.number, r[0], r[1])
        return out
