# Motion: queued, time-stamped segments with a trapezoidal velocity profile, in integers.
#
# All three motors follow one normalised profile, so they start and end together. With
# total time T, acceleration time ta and deceleration time td (us), twice the normalised
# distance covered after t us is
#     t*t/ta                       while accelerating,
#     2t - ta                      while cruising,
#     W - (T-t)*(T-t)/td           while decelerating, with W = 2T - ta - td,
# and motor i stands at start_i + steps_i * that / W. Integer arithmetic: the RP2040's floats
# are single precision, too coarse for 3e6 steps of travel.

QUEUE_DEPTH = 32


class Segment:
    def __init__(self, segment_id, start_tick, duration, accel, decel, steps, flags):
        self.id, self.start_tick, self.flags = segment_id, start_tick, flags
        self.T, self.ta, self.td = duration, accel, decel
        self.W = 2 * duration - accel - decel
        self.steps = steps
        self.origin = None  # step positions at the start, set when it begins

    def progress2(self, t):
        """Twice the normalised distance (0 .. W) after t us."""
        T, ta, td = self.T, self.ta, self.td
        if t <= 0:
            return 0
        if t >= T:
            return self.W
        if t < ta:
            return t * t // ta
        if t <= T - td:
            return 2 * t - ta
        u = T - t
        return self.W - u * u // td

    def position(self, t):
        """Commanded step positions (3 ints) t us after the start."""
        p, W, o, s = self.progress2(t), self.W, self.origin, self.steps
        return [o[0] + s[0] * p // W, o[1] + s[1] * p // W, o[2] + s[2] * p // W]

    def peak_rate(self, axis):
        """Peak speed of one motor in steps/s."""
        return abs(self.steps[axis]) * 2000000 // max(self.W, 1)


def check_segment(seg, end_positions, limits):
    """0 if the segment is acceptable, else an error code (table.ERRORS)."""
    if seg.T <= 0 or seg.ta < 0 or seg.td < 0 or seg.ta + seg.td > seg.T:
        return 3
    if (seg.ta == 0 or seg.td == 0) and (seg.steps[0] or seg.steps[1] or seg.steps[2]):
        return 3  # a profile must ramp: an instant speed step is an infinite acceleration
    for axis in range(3):
        if not limits.travel_min[axis] <= end_positions[axis] <= limits.travel_max[axis]:
            return 5
        rate = seg.peak_rate(axis)
        if rate > limits.speed_max[axis]:
            return 3
        if seg.steps[axis]:
            # acceleration in steps/s^2: peak rate over the shorter ramp
            ramp = min(seg.ta, seg.td)
            if rate * 1000000 // ramp > limits.accel_max[axis]:
                return 3
    return 0


class Limits:
    def __init__(self, travel_min, travel_max, speed_max, accel_max):
        self.travel_min, self.travel_max = travel_min, travel_max
        self.speed_max, self.accel_max = speed_max, accel_max


class MotionQueue:
    """Segments waiting and the one running; ``update(now)`` gives the commanded steps."""

    def __init__(self):
        self.queue = []
        self.current = None
        self.last_id = 0
        self.underruns = 0
        self.end = None  # step positions at the end of everything queued
        self.follow = None  # the commanded end of a segment another followed at once (its origin)

    def depth(self):
        return len(self.queue) + (1 if self.current else 0)

    def push(self, seg, positions, limits):
        """Queue a segment after the others; returns an error code (0 = queued)."""
        if len(self.queue) >= QUEUE_DEPTH:
            return 4
        start = self.end if self.end is not None else positions
        end = [start[0] + seg.steps[0], start[1] + seg.steps[1], start[2] + seg.steps[2]]
        code = check_segment(seg, end, limits)
        if code:
            return code
        self.queue.append(seg)
        self.end = end
        return 0

    def flush(self):
        self.queue = []
        self.current = None
        self.end = None
        self.follow = None

    def moving(self):
        return self.current is not None or bool(self.queue)

    def head(self):
        """The segment running, or, in the tick between two, the one that starts next (or None)."""
        return self.current or (self.queue[0] if self.queue else None)

    def update(self, now, positions):
        """Commanded step positions at tick ``now`` and the segment finished in this tick (or None)."""
        done = None
        if self.current is None and self.queue:
            seg = self.queue[0]
            if seg.start_tick and now < seg.start_tick:
                return None, None
            self.queue.pop(0)
            # a segment straight after another starts where that one was sent, not where the motors
            # are: a motor controller on a serial line follows some ms behind its setpoints
            seg.origin = self.follow or list(positions)
            self.follow = None
            seg.begin = now if not seg.start_tick else seg.start_tick
            self.current = seg
        seg = self.current
        if seg is None:
            return None, None
        t = now - seg.begin
        target = seg.position(t)
        if t >= seg.T:
            done = seg
            self.last_id = seg.id
            self.current = None
            if self.queue:
                self.follow = target
            else:
                self.end = None
        return target, done
