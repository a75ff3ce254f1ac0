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
SET_CURRENT_POSITION = 45
SET_TARGET_SPEED = 42
SET_ACCELERATION = 43
RETURN_DEVICE_ID = 50
RETURN_FIRMWARE_VERSION = 51
RETURN_SETTING = 53  # datum: the number of the setting's set command (42 speed, 43 acceleration)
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
        """The packets ``data`` (bytes read at ``now_us``) completes. Silence ends a partial packet only
        when a read found none: bytes that come after a late read may have been waiting in the FIFO."""
        if not data and self.buf and self.last_us is not None and now_us - self.last_us > PACKET_GAP_US:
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
        self.rebases = []  # (counts before, counts after) each time homing or a set position renumbered
        self.fail = 0  # an emulated fault: every move answered with this error number
        self.gone = False  # an emulated fault: a stage that neither answers nor moves
        # a stop reached it (for the emulator's trigger-to-stop figure): moving, or standing between two
        # setpoints' moves, which a probing search on a starved controller meets (the figure then still
        # says when the stage would have stopped)
        self.stopped = False

    def handle(self, command, data):
        """The reply ``(command, datum)`` now, or None where the reply comes when the move ends."""
        if self.fail and command in (MOVE_ABSOLUTE, MOVE_RELATIVE, HOME):
            return ERROR, self.fail
        if command == SET_CURRENT_POSITION:
            self.rebases.append((int(self.position), data))
            self.position = float(data)
            return command, data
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
            self.stopped = True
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
        if command == RETURN_SETTING:
            settings = {SET_TARGET_SPEED: self.speed, SET_ACCELERATION: self.accel}
            if data not in settings:
                return ERROR, E_COMMAND
            return data, settings[data]  # the reply carries the setting's own command number
        if command == RETURN_FIRMWARE_VERSION:
            return command, self.firmware
        if command == RETURN_DEVICE_ID:
            return command, self.device_id
        if command == ECHO_DATA:
            return command, data
        return ERROR, E_COMMAND

    def advance(self, dt_s):
        """Run for ``dt_s`` seconds; the reply ``(command, datum)`` of a move that ended, or None.
        In steps of at most 1 ms: the same motion however the time is cut."""
        out = None
        while dt_s > 0:
            dt = min(dt_s, 0.001)
            dt_s -= dt
            out = self._advance(dt) or out
        return out

    def _advance(self, dt_s):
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
                self.rebases.append((int(goal), 0))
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
                for k, s in enumerate([s for s in self.stages if not s.gone]):
                    s.number = k + 1
                    out += packet(s.number, RENUMBER, s.number)
                continue
            for s in self.stages:
                if device in (0, s.number) and not s.gone:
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


REPLY_US = 200000  # a stage that owes a reply this long after its move should have ended: not answering


class Driver:
    """The controller's side of the chain: setpoints streamed as moves at the line's pace, and a model
    of each stage (the same physics as ``Stage``, fed each command at the instant it has reached
    the stage) that gives positions between replies; every final reply (a move's end, a stop, a
    home) sets the model to what the stage says. ``port``: a UART-like object (write, read), ``clock``:
    the board's ticks (us); ``travel``: the stages' length (microsteps). ``faults``: (axis, text) to latch."""

    def __init__(self, port, clock, travel, speed, accel, n=3, baud=BAUD):
        self.port, self.clock, self.n = port, clock, n
        self.packet_us = 60000000 // baud  # six bytes of ten bits
        self.model = [Stage(k + 1, travel, speed, accel) for k in range(n)]
        self.speed, self.accel = speed, accel
        self.reader = Reader()
        self.t = clock()
        self.tx_free = self.t
        self.pending = []  # (arrival us, device, command, datum): sent, not yet at the stages
        self.targets = None  # the controller's newest setpoint (microsteps, one per stage)
        self.sent = [None] * n  # the last move target sent to each stage
        self.awaiting = [None] * n  # (what, us by which it must have answered) per stage, or None
        self.homing = [False] * n
        self.turn = 0
        self.answered = None  # stages that answered the renumbering (None: not asked yet)
        self.faults = []
        self.stats = {"moves": 0, "replies": 0, "errors": 0, "stray": 0}

    # sending -----------------------------------------------------------------
    def send(self, device, command, data=0):
        """One packet out; the model takes it when the stage has it (its last byte in)."""
        now = self.clock()
        self.tx_free = max(self.tx_free, now) + self.packet_us
        self.port.write(packet(device, command, data))
        self.pending.append((self.tx_free, device, command, data))

    def start(self):
        """Number the chain, then give every stage the speed and acceleration the model has."""
        self.answered = []
        self.send(0, RENUMBER)
        self.send(0, SET_TARGET_SPEED, self.speed)
        self.send(0, SET_ACCELERATION, self.accel)
        self.roll_call = self.tx_free + self.n * self.packet_us + REPLY_US

    def setpoint(self, targets):
        """Where the controller wants the stages now (microsteps); sent as the line allows."""
        self.targets = list(targets)

    def stop(self):
        """All stages at once (a broadcast), and no setpoint after it."""
        self.targets = None
        self.send(0, STOP)
        for k in range(self.n):
            self.awaiting[k] = ("stop", self.tx_free + self.n * self.packet_us + REPLY_US)

    def home(self, axes):
        """Home the stages in ``axes`` (a bit mask); ``homed(k)`` says when each has found its sensor."""
        self.targets = None
        for k in range(self.n):
            if axes >> k & 1:
                self.homing[k] = True
                self.sent[k] = None
                self.send(k + 1, HOME)

    # receiving ---------------------------------------------------------------
    def poll(self):
        """Run the model to now, take the replies, send the setpoints the line has room for."""
        now = self.clock()
        self.advance(now)
        data = self.port.read()
        for device, command, value in self.reader.feed(data or b"", now):
            self.reply(device, command, value)
        self.check(now)
        # one packet at a time, the stages in turn: a stop then waits behind one packet at most
        if self.targets is not None and self.tx_free <= now:
            for j in range(self.n):
                k = (self.turn + j) % self.n
                if self.targets[k] != self.sent[k] and not self.homing[k]:
                    self.sent[k] = self.targets[k]
                    self.send(k + 1, MOVE_ABSOLUTE, self.targets[k])
                    self.stats["moves"] += 1
                    self.turn = k + 1
                    break

    def advance(self, now):
        while self.pending and self.pending[0][0] <= now:
            t, device, command, data = self.pending.pop(0)
            self.run_model(t)
            for k, s in enumerate(self.model):
                if device in (0, k + 1) and command not in (HOME, RENUMBER):
                    s.handle(command, data)
                    if command in (MOVE_ABSOLUTE, MOVE_RELATIVE) and s.target is not None:
                        self.awaiting[k] = ("move", None)
        self.run_model(now)

    def run_model(self, t):
        if t > self.t:
            for s in self.model:
                if not self.homing[s.number - 1]:
                    s.advance((t - self.t) / 1e6)
            self.t = t

    def reply(self, device, command, value):
        k = device - 1
        self.stats["replies"] += 1
        if command == RENUMBER:
            if self.answered is not None and value not in self.answered:
                self.answered.append(value)
            return
        if not 0 <= k < self.n:
            self.stats["stray"] += 1
            return
        if command == ERROR:
            self.stats["errors"] += 1
            self.faults.append((k, "zaber stage %d: %s (error %d)" % (device, ERRORS.get(value, "error"), value)))
            return
        s = self.model[k]
        if command == HOME:
            self.homing[k] = False
            s.position, s.status, s.velocity, s.target = 0.0, IDLE, 0.0, None
        elif command in (MOVE_ABSOLUTE, MOVE_RELATIVE, STOP) or (command == RETURN_CURRENT_POSITION
                                                                  and s.status == IDLE):
            # a final position: the stage has stopped there (the model agrees to a rounding)
            s.position, s.status, s.velocity, s.target = float(value), IDLE, 0.0, None
        else:
            return
        if command != RETURN_CURRENT_POSITION:
            self.awaiting[k] = None

    def check(self, now):
        """A stage that did not answer in time: a fault naming it, once."""
        if self.answered is not None and self.roll_call is not None and now > self.roll_call:
            self.roll_call = None
            missing = [k + 1 for k in range(self.n) if k + 1 not in self.answered]
            if missing:
                self.faults.append((missing[0] - 1, "zaber chain: %d of %d stages answer (stage %s missing)"
                                    % (len(self.answered), self.n, ", ".join(str(m) for m in missing))))
        for k, s in enumerate(self.model):
            w = self.awaiting[k]
            if w is None:
                continue
            if w[1] is None and s.status == IDLE:  # the model's move ended: the stage's reply is due
                self.awaiting[k] = w = (w[0], now + REPLY_US)
            if w[1] is not None and now > w[1]:
                self.awaiting[k] = None
                self.faults.append((k, "zaber stage %d: no reply to a %s" % (k + 1, w[0])))

    # state -------------------------------------------------------------------
    def positions(self):
        """The stages' positions now (microsteps, the model's between replies)."""
        return [int(round(s.position)) for s in self.model]

    def position_at(self, t, before, after):
        """Positions at tick ``t`` between two (tick, positions) samples of the model."""
        (t0, p0), (t1, p1) = before, after
        f = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        return [int(round(p0[k] + (p1[k] - p0[k]) * f)) for k in range(self.n)]

    def settled(self):
        """Every stage where it was sent, its reply in, nothing left to send."""
        for k, s in enumerate(self.model):
            if self.awaiting[k] is not None or self.homing[k] or s.status != IDLE:
                return False
            if self.targets is not None and self.targets[k] != self.sent[k]:
                return False
        return not self.pending

    def zero(self, k):
        """Stage ``k``'s count becomes 0 where it stands (set current position), in the model at once."""
        self.send(k + 1, SET_CURRENT_POSITION, 0)
        self.model[k].position = 0.0

    def homed(self, k):
        return not self.homing[k]
