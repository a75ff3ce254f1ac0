# The controller: one fixed-rate loop that owns time.
#
# Rate: 1 kHz (1 ms tick). The lasers deliver a frame every 1.333 ms (750 Hz), so every
# frame is collected within one tick of its arrival; motion is updated every tick, and a
# probe trigger (latched with its own timestamp by the board's IRQ) stops the motors within
# one tick: at the top probing speed of 1 mm/s that is 1 µm of travel, far below the probe's
# 5.5 mm overtravel. Faster would buy nothing the lasers can see and cost the unix port its
# headroom. Motion exists only as queued segments; a silent host stops it (dead-man).

import gc
import os
from binascii import crc32

from cmmwire import ControllerLink
from cmmwire.codec import BY_NAME
from cmmwire.table import (
    DONE_COMPLETE,
    DONE_EXPIRED,
    DONE_FAULT,
    DONE_PROBE,
    DONE_STOPPED,
    E_BUSY,
    E_FAULT,
    E_LIMITS,
    E_NOT_ARMED,
    E_NOT_CONFIGURED,
    E_PAST,
    E_UNKNOWN,
    E_VALUE,
    FAULT_DEADMAN,
    FAULT_ESTOP,
    FAULT_HOME,
    FAULT_INTERNAL,
    FAULT_LASER,
    FAULT_LIMIT,
    FAULT_PROBE,
    OK,
    SEGMENT_PROBE,
    STATE_ARMED,
    STATE_CONFIGURED,
    STATE_ESTOP,
    STATE_FAULT,
    STATE_HOMED_A,
    STATE_HOMING,
    STATE_MOVING,
    STATE_TRIGGERED,
    TEMPERATURE_NONE,
)

from . import BUILD
from .motion import Limits, MotionQueue, Segment
from .runtime import gc_on_demand, mem_alloc, mem_free, ticks_diff, ticks_us

LOOP_US = 1000
GC_BYTES = 32768  # collect once this much has been allocated (a pass takes ~0.5 ms on the unix port)
# the loop looks at the heap's figure every this many ticks of slack: mem_alloc() walks the whole
# allocation table (50 us for the unix port's 512 kB, a third of an idle tick; longer on a Pico), and a
# tick allocates a few kB at most, so a collection falls due at most a few tens of kB late
HEAP_LOOK_TICKS = 8
WATCHDOG_MS = 2000  # a loop stopped this long is restarted (real time); ticks are 1 ms
HOME_SLACK_US = 30000000  # the back-off and the slow second approach (about 5 s at any speed), and margin
LASER_ERROR_CODE = 16370  # and above: the ILD 13xx's error codes (no target, out of range)
PROBE_WINDOW = 4  # laser frames kept before and after a trigger in the probe event
RESET_TEXT = 150  # characters of the last reset's cause in the identity (its payload has 240 bytes in all)
SETTLE_US = 1000000  # a move's end waits this long at most for motor controllers to report they stand


class Controller:
    def __init__(self, board):
        self.board = board
        self.link = ControllerLink({"tick_hz": 1000000, "loop_hz": 1000000 // LOOP_US,
                                    "step_fm": board.step_fm, "window": 8, "max_payload": 240, "config_crc": 0,
                                    "board": board.name, "build": BUILD,
                                    "boot": int.from_bytes(os.urandom(4), "little"),
                                    "reset": board.reset_cause()[:RESET_TEXT]})
        self.motion = MotionQueue()
        self.soft = Limits(board.travel_min, board.travel_max, board.speed_max, board.accel_max)
        self.limits = self.soft
        self.configured = False
        self.deadman_us = 250000
        self.state_period_us = 20000
        self.laser_batch = 25
        self.fault = 0
        self.estop = False
        self.homed = 0
        self.homing = None
        self.armed_until = None
        self.triggered = None
        self.jog = None
        self.done_pending = None  # (segment id, reason, since us): a move ended, the motors not yet settled
        # a probing segment whose setpoints ended while its motors still move (a serial chain follows some
        # ms behind): its search goes on until they stand, and a contact then is the search's
        self.search_settling = None
        self.last_rx = board.ticks_us()
        self.last_state = 0  # board tick at which the next state is due
        self.last_stats = 0
        self.batch = []  # the batch's samples; cleared, never replaced: its storage is reused
        self.batch_no = 0
        self.batch_first = None
        self.next_frame = None  # the frame index expected next: a gap is frames the board lost
        self.overflow = 0
        self.recent = []  # last laser frames (index, tick, r) for probe events
        self.post_trigger = None
        self.stats = {"loop_sum": 0, "loop_n": 0, "loop_max": 0, "irq_max": 0, "gc_max": 0, "underruns": 0,
                      "heap_free": 0, "heap_low": 0, "gc_count": 0, "laser_lost": 0, "host_gap_max": 0}
        self.running = True

    # ---------------------------------------------------------------- commands
    def handle(self, msg):
        name = msg.name
        if name == "heartbeat":
            self.link.reply_heartbeat(msg, self.board.ticks_us())
            return OK
        if name == "clock_query":
            self.link.send("clock", {"token": msg.token, "tick": self.board.ticks_us() & 0xFFFFFFFF})
            return OK
        if name == "estop":
            self.stop_all(DONE_FAULT)
            self.estop = True
            self.latch(FAULT_ESTOP, msg.reason, "e-stop from host")
            return OK
        if name == "stop":
            self.stop_all(DONE_STOPPED)
            return OK
        if name == "clear_fault":
            if msg.code in (0, self.fault):
                self.fault = 0
                self.estop = False
            return OK
        if name == "configure":
            return self.configure(msg)
        if self.fault:
            return E_FAULT
        if not self.configured:
            return E_NOT_CONFIGURED
        if name == "segment":
            return self.queue_segment(msg)
        if name == "arm_probe":
            self.armed_until = self.board.ticks_us() + msg.expiry_ms * 1000
            self.triggered = None
            return OK
        if name == "extend_probe":
            if self.armed_until is None:
                return E_NOT_ARMED
            self.armed_until = self.board.ticks_us() + msg.expiry_ms * 1000
            return OK
        if name == "jog":
            return self.start_jog(msg)
        if name == "home":
            return self.start_homing(msg)
        return E_UNKNOWN

    def effective_limits(self):
        """The travel that binds: the host's soft travel within the board's hard travel, which is
        where the step counts stand now (it moves when homing sets the zero)."""
        b, s = self.board, self.soft
        lo = [max(s.travel_min[i], b.travel_min[i]) for i in range(3)]
        hi = [min(s.travel_max[i], b.travel_max[i]) for i in range(3)]
        self.limits = Limits(lo, hi, s.speed_max, s.accel_max)

    def configure(self, msg):
        crc = crc32(BY_NAME["configure"].encode(msg.fields)) & 0xFFFFFFFF
        if self.configured and crc == self.link.identity["config_crc"]:
            return OK  # the configuration in force, sent again (a reconnecting host): idempotent
        for axis in range(3):
            lo, hi = msg.travel_min[axis], msg.travel_max[axis]
            # once homed the soft travel must lie within the hard one; before homing the host's
            # limits are in the frame homing will set, and only their overlap with the hard travel
            # binds (effective_limits)
            homed = self.homed >> axis & 1
            if not lo < hi or (homed and not self.board.travel_min[axis] <= lo < hi <= self.board.travel_max[axis]):
                return E_LIMITS
            if msg.speed_max[axis] <= 0 or msg.speed_max[axis] > self.board.speed_max[axis] or msg.accel_max[axis] <= 0:
                return E_VALUE
        if not (0 < msg.laser_batch <= 70) or msg.deadman_ms == 0:
            return E_VALUE
        self.soft = Limits(msg.travel_min, msg.travel_max, msg.speed_max, msg.accel_max)
        self.effective_limits()
        self.deadman_us = msg.deadman_ms * 1000
        self.state_period_us = msg.state_period_ms * 1000
        self.laser_batch = msg.laser_batch
        self.configured = True
        self.link.identity["config_crc"] = crc
        return OK

    def queue_segment(self, msg):
        now = self.board.ticks_us()
        if msg.start_tick and ((msg.start_tick - now) & 0xFFFFFFFF) >= 0x80000000:
            self.stats["underruns"] += 1
            return E_PAST
        if msg.flags & SEGMENT_PROBE and self.armed_until is None:
            return E_NOT_ARMED
        if not msg.flags & SEGMENT_PROBE and self.post_trigger is None:
            self.triggered = None  # the move away from the contact (its event is out): no longer "triggered"
        start = self.extend(msg.start_tick, now) if msg.start_tick else 0
        seg = Segment(msg.segment_id, start, msg.duration_us, msg.accel_us, msg.decel_us, msg.steps, msg.flags)
        return self.motion.push(seg, self.board.step_positions(), self.limits)

    def extend(self, tick32, now):
        """A u32 tick from the host as this board's full tick (nearest to now)."""
        d = (tick32 - now) & 0xFFFFFFFF
        return now + (d - 0x100000000 if d >= 0x80000000 else d)

    def start_jog(self, msg):
        if self.motion.moving():
            return E_BUSY
        for axis in range(3):
            if abs(msg.speed[axis]) > self.limits.speed_max[axis]:
                return E_VALUE
        self.jog = [list(msg.speed), self.board.ticks_us(), msg.duration_ms * 1000, self.board.step_positions()]
        return OK

    def start_homing(self, msg):
        """Homing, bounded: each axis may travel its hard travel and a tenth more towards the
        sensor, and the whole search may take that at ``speed`` plus the slow approaches' time
        (HOME_SLACK_US); past either, FAULT_HOME stops every motor."""
        if self.motion.moving() or self.jog is not None or self.homing is not None:
            return E_BUSY
        b = self.board
        if not 0 < msg.axes <= 7 or msg.speed <= 0:
            return E_VALUE
        span = 0
        for axis in range(3):
            if msg.axes & (1 << axis):
                if msg.speed > b.speed_max[axis]:
                    return E_VALUE
                span = max(span, b.travel_max[axis] - b.travel_min[axis])
        now = b.ticks_us()
        limit = span + span // 10
        # phase -1: the board's motor controllers home themselves; the deadline binds them too
        self.homing = [msg.axes, msg.speed, now, -1 if b.homes_itself else 0, None, list(b.step_positions()), limit,
                       now + limit * 1000000 // msg.speed + HOME_SLACK_US]
        if b.homes_itself:
            b.start_home(msg.axes)
        return OK

    # ------------------------------------------------------------------ safety
    def latch(self, code, detail, text):
        if not self.fault:
            self.fault = code
        self.link.event("fault", {"code": code, "tick": self.board.ticks_us() & 0xFFFFFFFF, "detail": detail,
                                  "text": text})

    def stop_all(self, reason):
        seg = self.motion.head()
        moving = self.motion.moving() or self.jog is not None or self.homing is not None
        self.motion.flush()
        self.jog = None
        self.homing = None
        self.board.hold()
        if moving:
            self.move_done(seg.id if seg else 0, self.board.ticks_us(), reason)

    def move_done(self, segment_id, now, reason):
        """The move's end, once the board's motors stand where they were sent (at once on step
        drivers; a serial motor controller reports its end some ms later)."""
        if self.board.settled():
            self.send_done(segment_id, now, reason)
        else:
            self.done_pending = (segment_id, reason, now)

    def send_done(self, segment_id, now, reason):
        self.done_pending = None
        self.search_settling = None
        self.link.event("move_done", {"segment_id": segment_id, "tick": now & 0xFFFFFFFF,
                                      "steps": self.board.step_positions(), "reason": reason})

    # -------------------------------------------------------------------- loop
    def tick(self, now):
        board = self.board
        data = board.serial_read()
        was_moving = self.motion.moving() or self.jog is not None or self.homing is not None
        if data and self.link.receive_data(data, self.handle):
            if was_moving and now - self.last_rx > self.stats["host_gap_max"]:
                self.stats["host_gap_max"] = now - self.last_rx  # the host's silence the dead-man forgave
            self.last_rx = now
        trig = board.probe_latch()
        if trig is not None:
            self.on_trigger(now, trig)
        for code, detail, text in board.faults():  # a device's own fault: stop, then latch it
            self.stop_all(DONE_FAULT)
            self.latch(code, detail, text)
        if self.done_pending is not None and (board.settled() or now - self.done_pending[2] > SETTLE_US):
            self.send_done(self.done_pending[0], now, self.done_pending[1])
        if self.armed_until is not None and now >= self.armed_until and self.triggered is None:
            self.armed_until = None
            seg = self.motion.head()
            if seg and seg.flags & SEGMENT_PROBE:
                self.stop_all(DONE_EXPIRED)
        moving = self.motion.moving() or self.jog is not None or self.homing is not None
        if moving and now - self.last_rx > self.deadman_us:
            self.stop_all(DONE_FAULT)
            self.latch(FAULT_DEADMAN, (now - self.last_rx) // 1000, "dead-man timeout: host silent")
        self.step_motion(now)
        trig = board.probe_latch()  # an edge during this tick's steps: stop before the next ones
        if trig is not None:
            self.on_trigger(now, trig)
        self.collect_lasers(now)
        if self.state_period_us and now >= self.last_state:  # a schedule, not a gap: jitter loses no sample
            self.last_state = max(self.last_state + self.state_period_us, now - self.state_period_us // 2)
            self.send_state(now)
        if now - self.last_stats >= 1000000:
            self.last_stats = now
            self.send_stats(now)
            self.send_temperature(now)
        self.flush()

    def flush(self):
        """Write what the line takes of the transmit queue now (the rest waits; new frames that do
        not fit the queue are dropped and counted by the link)."""
        n = self.link.pending()
        if n:
            room = min(n, self.board.serial_room())
            if room > 0:
                self.board.serial_write(self.link.output()[:room])
                self.link.sent(room)

    def step_motion(self, now):
        board = self.board
        if self.homing is not None:
            self.step_homing(now)
            return
        if self.jog is not None:
            speed, t0, dur, origin = self.jog
            # the loop's tick was read before the jog message set t0: clamp, or a jog upwards from
            # the bottom of the travel (where homing leaves the carriages) starts below it
            t = max(0, min(now - t0, dur))
            target = [origin[i] + speed[i] * t // 1000000 for i in range(3)]
            lo, hi = self.limits.travel_min, self.limits.travel_max
            # only a motor moving further out faults: homing leaves a carriage at (or, on a built
            # machine, just past) the end of its travel, and the jog off it must run
            if any((target[i] < lo[i] and speed[i] < 0) or (target[i] > hi[i] and speed[i] > 0) for i in range(3)):
                self.stop_all(DONE_FAULT)
                self.latch(FAULT_LIMIT, 0, "jog reached a soft limit")
                return
            board.set_steps(target)
            if t >= dur:
                self.jog = None
                self.move_done(0, now, DONE_COMPLETE)
            return
        target, done = self.motion.update(now, board.step_positions())
        if target is not None:
            board.set_steps(target)
        if done is not None:
            if done.flags & SEGMENT_PROBE:
                # a contact in a search segment's last steps is its own, before its end is told (a starved
                # loop's tick of 200 ms is a third of a search segment; with no segment queued behind, the
                # contact once came after the end and was a fault: "probe trigger outside an armed move")
                trig = board.probe_latch()
                if trig is not None:
                    self.on_trigger(now, trig, done.id)
                    return
            self.search_settling = done.id if done.flags & SEGMENT_PROBE and not self.motion.moving() else None
            self.move_done(done.id, now, DONE_COMPLETE)

    def step_homing(self, now):
        """Homing: fast onto the home sensor, back off, then slowly onto it again (a 20th of the
        speed), so the zero lies within a slow tick's travel of the sensor's edge."""
        axes, speed, last, phase, backoff, origin, limit, deadline = self.homing
        self.homing[2] = now
        board = self.board
        if phase == -1:
            self.step_own_homing(now, axes, deadline)
            return
        pos = board.step_positions()
        for axis in range(3):
            if axes & (1 << axis) and (origin[axis] - pos[axis] > limit or pos[axis] - origin[axis] > limit):
                self.home_failed(axis, "home sensor of motor %s not found within its travel" % "abc"[axis])
                return
        if now > deadline:
            self.home_failed(-1, "homing took longer than its travel allows")
            return
        target = list(pos)
        rate = speed if phase == 0 else max(speed // 20, 1)
        step = max(1, rate * (now - last) // 1000000)
        busy = False
        for axis in range(3):
            if not axes & (1 << axis):
                continue
            if phase == 1:  # back off until the sensor is clear and a margin further
                if board.home_sensor(axis) or pos[axis] < backoff[axis]:
                    target[axis] = pos[axis] + step
                    busy = True
            elif not board.home_sensor(axis):
                target[axis] = pos[axis] - step
                busy = True
        if busy:
            board.set_steps(target)
            return
        if phase == 0:
            margin = max(speed // 4, 1)  # a quarter second of the fast speed
            self.homing[3], self.homing[4] = 1, [pos[i] + margin for i in range(3)]
            return
        if phase == 1:
            self.homing[3] = 2
            return
        for axis in range(3):
            if axes & (1 << axis):
                board.zero(axis)
                self.homed |= 1 << axis
        self.homing = None
        self.effective_limits()  # the hard travel moved with the zero
        self.move_done(0, now, DONE_COMPLETE)

    def step_own_homing(self, now, axes, deadline):
        board = self.board
        waiting = [axis for axis in range(3) if axes & (1 << axis) and not board.home_done(axis)]
        if waiting and now > deadline:
            self.home_failed(waiting[0], "motor %s did not report home within its travel's time" % "abc"[waiting[0]])
            return
        if waiting:
            return
        self.homed |= axes
        self.homing = None
        self.effective_limits()
        self.move_done(0, now, DONE_COMPLETE)

    def home_failed(self, axis, text):
        self.stop_all(DONE_FAULT)
        self.latch(FAULT_HOME, axis, text)

    def crash(self, exc):
        """The loop died of ``exc``: motors held, FAULT_INTERNAL sent as far as the line takes it;
        the watchdog (or the launcher) then restarts the controller, which the host sees."""
        self.board.hold()
        self.latch(FAULT_INTERNAL, 0, ("internal error: %r" % (exc,))[:200])
        self.flush()

    def on_trigger(self, now, trig, ended=None):
        """A contact latched by the board; ``ended``: the probing segment whose last steps this tick's
        were (its end not yet told: the contact's move_done is its own)."""
        tick, steps, frame = trig
        now = self.board.ticks_us()  # the instant the loop takes it over from the IRQ's latch
        self.stats["irq_max"] = max(self.stats["irq_max"], now - tick)
        seg = self.motion.head()  # an armed search is a chain of segments: a contact may fall between two
        settling = seg is None and self.done_pending is not None and self.search_settling is not None
        if ended is not None:
            seg_id = ended
        elif seg is not None and seg.flags & SEGMENT_PROBE:
            seg_id = seg.id
        else:  # the search's setpoints ended, its stages not yet: the contact is still the search's
            seg_id = self.search_settling if settling else None
        if self.armed_until is None or seg_id is None:
            self.stop_all(DONE_FAULT)
            self.latch(FAULT_PROBE, frame, "probe trigger outside an armed move")
            return
        if settling:  # the pending move_done then says probe, as a contact mid-segment does
            self.done_pending = (self.done_pending[0], DONE_PROBE, self.done_pending[2])
        if ended is not None and not self.motion.moving():
            self.move_done(ended, now, DONE_PROBE)  # nothing queued behind it for stop_all to end
        self.stop_all(DONE_PROBE)
        self.armed_until = None
        self.triggered = (tick, now, steps, frame, seg_id)
        self.post_trigger = frame + PROBE_WINDOW  # send once the frames after it have arrived

    def collect_lasers(self, now):
        for frame in self.board.laser_frames():
            index, tick, raw = frame
            if self.next_frame is not None and index != self.next_frame:
                self.lost_frames(index - self.next_frame)
            self.next_frame = index + 1
            seg = self.motion.head()
            if seg is not None and seg.flags & SEGMENT_PROBE and max(raw) >= LASER_ERROR_CODE:
                # a probed point needs the three lengths at its trigger: a lost target ends the move
                self.stop_all(DONE_FAULT)
                self.latch(FAULT_LASER, index, "laser %s reports an error code during a probing move"
                           % "abc"[[v >= LASER_ERROR_CODE for v in raw].index(True)])
            self.recent.append(frame)
            if len(self.recent) > 4 * PROBE_WINDOW:
                self.recent.pop(0)
            if not self.batch:
                self.batch_first = (index, tick)
            self.batch.extend(raw)
            if len(self.batch) >= 3 * self.laser_batch:
                self.send_batch()
                self.flush()  # a late tick brings many batches: the line drains them while the loop works
            # here, frame by frame: a late tick brings many frames, and the ones around the trigger
            # must go out before they leave the ring
            if self.post_trigger is not None and index >= self.post_trigger:
                self.send_probe_event()

    def lost_frames(self, n):
        """``n`` frames the board's FIFO lost before this one: a batch holds consecutive frames, so the
        one collecting ends here, and the next says how many went missing (``overflow``)."""
        if self.batch:
            self.send_batch()
        self.overflow += n
        self.stats["laser_lost"] += n

    def send_batch(self):
        index, tick = self.batch_first
        self.link.send("laser_batch", {"batch": self.batch_no, "first_tick": tick & 0xFFFFFFFF, "first_frame": index,
                                       "period_us": self.board.laser_period_us, "overflow": min(self.overflow, 65535),
                                       "samples": self.batch})
        self.batch_no = (self.batch_no + 1) & 0xFFFFFFFF
        self.batch.clear()
        self.overflow = 0

    def send_probe_event(self):
        tick, latch, steps, frame, seg_id = self.triggered
        frames = [f for f in self.recent if frame - PROBE_WINDOW < f[0] <= frame + PROBE_WINDOW]
        samples = []
        for f in frames:
            samples.extend(f[2])
        first = frames[0] if frames else (frame, tick, ())
        self.link.event("probe_event", {"trigger_tick": tick & 0xFFFFFFFF, "latch_tick": latch & 0xFFFFFFFF,
                                        "steps": steps, "segment_id": seg_id, "frame": first[0],
                                        "before": sum(1 for f in frames if f[0] <= frame),
                                        "frame_tick": first[1] & 0xFFFFFFFF, "samples": samples})
        self.post_trigger = None

    def flags(self):
        f = 0
        if self.motion.moving() or self.jog is not None or self.done_pending is not None:
            f |= STATE_MOVING
        if self.armed_until is not None:
            f |= STATE_ARMED
        if self.triggered is not None:
            f |= STATE_TRIGGERED
        if self.fault:
            f |= STATE_FAULT
        if self.estop:
            f |= STATE_ESTOP
        if self.homing is not None:
            f |= STATE_HOMING
        if self.configured:
            f |= STATE_CONFIGURED
        return f | (self.homed * STATE_HOMED_A)

    def send_state(self, now):
        seg = self.motion.current
        self.link.send("state", {"tick": now & 0xFFFFFFFF, "steps": self.board.step_positions(),
                                 "flags": self.flags(), "queue": self.motion.depth(),
                                 "segment_id": seg.id if seg else self.motion.last_id,
                                 "event_seq": self.link.event_seq})

    def send_stats(self, now):
        s, st = self.stats, self.link.all_stats()
        rejects = (st["bad_stuffing"] + st["short"] + st["bad_crc"] + st["bad_version"] + st["unknown_id"]
                   + st["bad_payload"] + st["wrong_direction"] + st["oversize"])
        cap = 65535
        self.link.send("stats", {
            "tick": now & 0xFFFFFFFF, "loop_avg_us": min(s["loop_sum"] // max(s["loop_n"], 1), cap),
            "loop_max_us": min(s["loop_max"], cap), "irq_latency_max_us": min(s["irq_max"], cap),
            "gc_max_us": min(s["gc_max"], cap), "underruns": s["underruns"] & cap, "queue": self.motion.depth(),
            "rx_frames": st["rx_frames"] & 0xFFFFFFFF, "rx_errors": rejects & cap, "duplicates": st["duplicates"] & cap,
            "out_of_order": st["out_of_order"] & cap, "tx_frames": st["tx_frames"] & 0xFFFFFFFF,
            "tx_dropped": min(st["tx_dropped"], cap), "heap_free": s["heap_free"], "heap_low": s["heap_low"],
            "gc_count": s["gc_count"] & 0xFFFFFFFF, "laser_lost": s["laser_lost"] & 0xFFFFFFFF,
            "host_gap_max_ms": min(s["host_gap_max"] // 1000, cap)})
        s["loop_sum"] = s["loop_n"] = s["loop_max"] = 0

    def send_temperature(self, now):
        # once a second: a temperature changes in minutes, and a one-wire conversion takes 750 ms
        temps = self.board.temperatures()
        if temps:
            self.link.send("temperature", {"tick": now & 0xFFFFFFFF, "milli_c": [
                TEMPERATURE_NONE if t is None else int(round(t * 1000)) for t in temps]})

    def run(self):
        """The loop: one tick every LOOP_US of board time; GC only in a tick's slack, never mid-tick."""
        board = self.board
        # automatic GC stays on, as the safety net only: with no threshold set it runs when an
        # allocation finds the heap full (under load the slack may never come; disabled, a full
        # heap raised MemoryError and killed the controller)
        gc_on_demand()
        gc.collect()
        self.gc_base = mem_alloc()  # what is live: collect again once GC_BYTES more were allocated
        s = self.stats
        s["heap_free"] = s["heap_low"] = mem_free()
        board.watchdog_start(WATCHDOG_MS)
        next_tick = board.ticks_us()
        last_alloc = self.gc_base
        looks = 0
        while self.running:
            now = board.ticks_us()
            t0 = ticks_us()
            self.tick(now)
            took = ticks_diff(ticks_us(), t0)
            s = self.stats
            s["loop_sum"] += took
            s["loop_n"] += 1
            if took > s["loop_max"]:
                s["loop_max"] = took
            next_tick += LOOP_US
            # collect in this tick's slack when a good part of it is left: never inside a tick's work
            looks += 1
            if looks >= HEAP_LOOK_TICKS and ticks_diff(ticks_us(), t0) < LOOP_US // 3:
                looks = 0
                alloc = mem_alloc()
                if alloc < last_alloc:  # the safety net collected (the heap was full): count it
                    s["gc_count"] += 1
                    s["heap_low"] = 0
                if alloc > self.gc_base + GC_BYTES:
                    self.collect()
                    alloc = self.gc_base
                last_alloc = alloc
            board.watchdog_feed(s["heap_free"], s["heap_low"])
            if self.idle():  # the next tick when the board's buffers need it, or the next state is due
                wake = now + board.idle_tick_us
                if self.state_period_us and self.last_state < wake:
                    wake = self.last_state
                if wake > next_tick:
                    next_tick = wake
            board.sleep_until(next_tick)

    def idle(self):
        """Nothing moves, homes, is armed, owed (a done, a probe event) or waits to go out: the loop
        may tick as seldom as the board allows (a command then starts a few ms later, nothing else
        changes: a contact or a fault is latched by the board, the dead-man watches only motion)."""
        return not (self.motion.moving() or self.jog is not None or self.homing is not None
                    or self.done_pending is not None or self.armed_until is not None
                    or self.post_trigger is not None or self.link.pending())

    def collect(self):
        """One collection in the loop's slack, timed; the heap figures (bytes) around it."""
        s = self.stats
        free = mem_free()
        if free < s["heap_low"]:
            s["heap_low"] = free
        g0 = ticks_us()
        gc.collect()
        g = ticks_diff(ticks_us(), g0)
        self.gc_base = mem_alloc()
        s["heap_free"] = mem_free()
        s["gc_count"] += 1
        if g > s["gc_max"]:
            s["gc_max"] = g
