# The message table: the one definition both sides encode and decode from.
#
# Each entry: (id, name, direction, delivery, fields). Direction H2C (host → controller)
# or C2H. Delivery: RELIABLE (sequenced, acknowledged, retransmitted, delivered exactly
# once in order), URGENT (reliable, and also acted on at once when it arrives out of
# order; must be idempotent), or DATAGRAM (not acknowledged; C2H frames are still counted
# by their sequence numbers). A field is (name, type, unit); types are listed in TYPES and
# VAR_TYPES below. Changing anything here changes TABLE_HASH, which both sides exchange at
# the handshake, and must come with a new PROTOCOL_VERSION (SPEC.md, "Versioning").

from binascii import crc32

PROTOCOL_VERSION = 3  # 2: the temperature message; 3: the heap in stats, the reset cause in identity

H2C = "h2c"
C2H = "c2h"
RELIABLE = "reliable"
URGENT = "urgent"
DATAGRAM = "datagram"

# fixed-size types -> struct code; "T*3" is three of T (one per axis / leg)
TYPES = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i", "f32": "f"}
# variable-length types: a u8 count, then that many elements (bytes for str / bytes)
VAR_TYPES = {"str": "s", "bytes": "s", "u8[]": "B", "u16[]": "H", "i32[]": "i"}

MESSAGES = (
    # -- link: handshake, liveness, clock, acknowledgements
    (0x01, "identify", H2C, DATAGRAM, (
        ("session", "u16", "random id of this host connection"),
        ("version", "u8", "host protocol version"),
        ("table_hash", "u32", "host TABLE_HASH"))),
    (0x02, "identity", C2H, DATAGRAM, (
        ("session", "u16", "echo of identify"),
        ("version", "u8", "controller protocol version"),
        ("table_hash", "u32", "controller TABLE_HASH"),
        ("tick_hz", "u32", "Hz of the tick counter"),
        ("loop_hz", "u16", "Hz of the control loop"),
        ("step_fm", "u32*3", "femtometres per microstep, per motor"),
        ("window", "u8", "reliable frames the controller accepts in flight"),
        ("max_payload", "u16", "bytes"),
        ("config_crc", "u32", "CRC-32 of the last accepted configure payload, 0 = none"),
        ("board", "str", "board name"),
        ("build", "str", "firmware build id"),
        ("boot", "u32", "random at each controller start: another value means it restarted"),
        ("event_seq", "u16", "newest event sent: the host's events are the ones after it"),
        ("reset", "str", "why the controller last restarted (exception or watchdog, heap), empty at power-up"))),
    (0x03, "heartbeat", H2C, DATAGRAM, (
        ("nonce", "u16", "echoed"),)),
    (0x04, "heartbeat_reply", C2H, DATAGRAM, (
        ("nonce", "u16", "echo"),
        ("tick", "u32", "us, controller tick at reply"),
        ("boot", "u32", "the identity's boot: another value means the controller restarted"))),
    (0x05, "clock_query", H2C, DATAGRAM, (
        ("token", "u32", "host's token, echoed (e.g. host send time in us)"),)),
    (0x06, "clock", C2H, DATAGRAM, (
        ("token", "u32", "echo"),
        ("tick", "u32", "us, controller tick when the query was read"))),
    (0x07, "ack", C2H, DATAGRAM, (
        ("last", "u16", "highest host sequence number delivered in order (0xffff: none yet)"),
        ("codes", "u8[]", "result codes (ERRORS) of last-n+1 .. last, oldest first"))),
    # -- configuration and motion (host -> controller, reliable)
    (0x10, "configure", H2C, RELIABLE, (
        ("deadman_ms", "u16", "ms of host silence that stops motion and latches a fault"),
        ("state_period_ms", "u16", "ms between state messages, 0 = off"),
        ("laser_batch", "u8", "laser frames per batch"),
        ("laser_period_us", "u32", "us between laser frames"),
        ("travel_min", "i32*3", "steps, soft limit"),
        ("travel_max", "i32*3", "steps, soft limit"),
        ("speed_max", "u32*3", "steps/s"),
        ("accel_max", "u32*3", "steps/s^2"))),
    (0x11, "segment", H2C, RELIABLE, (
        ("segment_id", "u16", "echoed in move_done"),
        ("start_tick", "u32", "us; 0 = right after the previous segment"),
        ("duration_us", "u32", "us"),
        ("accel_us", "u32", "us of constant acceleration at the start"),
        ("decel_us", "u32", "us of constant deceleration at the end"),
        ("steps", "i32*3", "steps to move, per motor"),
        ("flags", "u8", "SEGMENT_* bits"))),
    (0x12, "jog", H2C, RELIABLE, (
        ("speed", "i32*3", "steps/s, per motor"),
        ("duration_ms", "u16", "ms; the jog ends by itself"))),
    (0x13, "stop", H2C, URGENT, (
        ("flags", "u8", "0 = decelerate and flush the queue"),)),
    (0x14, "estop", H2C, URGENT, (
        ("reason", "u8", "host's reason code"),)),
    (0x15, "home", H2C, RELIABLE, (
        ("axes", "u8", "bit mask of motors a=1, b=2, c=4"),
        ("speed", "u32", "steps/s towards the home sensor"))),
    (0x16, "arm_probe", H2C, RELIABLE, (
        ("expiry_ms", "u16", "ms until the arming lapses"),)),
    (0x17, "extend_probe", H2C, RELIABLE, (
        ("expiry_ms", "u16", "ms from now"),)),
    (0x18, "clear_fault", H2C, RELIABLE, (
        ("code", "u8", "FAULT_* to clear, 0 = all"),)),
    (0x19, "resend_events", H2C, RELIABLE, (
        ("from_event", "u16", "first event sequence number wanted again"),)),
    # -- controller -> host streams and events
    (0x20, "state", C2H, DATAGRAM, (
        ("tick", "u32", "us"),
        ("steps", "i32*3", "steps, motor positions"),
        ("flags", "u16", "STATE_* bits"),
        ("queue", "u8", "segments queued"),
        ("segment_id", "u16", "segment running or last run"),
        ("event_seq", "u16", "sequence number of the last event sent"))),
    (0x21, "laser_batch", C2H, DATAGRAM, (
        ("batch", "u32", "batch sequence number"),
        ("first_tick", "u32", "us, tick of the first frame"),
        ("first_frame", "u32", "laser frame index of the first frame"),
        ("period_us", "u16", "us between frames"),
        ("overflow", "u16", "frames dropped since the last batch"),
        ("samples", "u16[]", "raw readings, n frames x 3 lasers, frame-major"))),
    (0x22, "probe_event", C2H, DATAGRAM, (
        ("event_seq", "u16", "event sequence number"),
        ("trigger_tick", "u32", "us, tick of the trigger edge"),
        ("latch_tick", "u32", "us, tick at which the loop latched it"),
        ("steps", "i32*3", "steps at the trigger"),
        ("segment_id", "u16", "segment that was running"),
        ("frame", "u32", "laser frame index of samples[0]"),
        ("before", "u8", "frames in samples before the trigger"),
        ("frame_tick", "u32", "us, tick of laser frame samples[0]"),
        ("samples", "u16[]", "raw readings around the trigger, frames x 3"))),
    (0x23, "move_done", C2H, DATAGRAM, (
        ("event_seq", "u16", "event sequence number"),
        ("segment_id", "u16", ""),
        ("tick", "u32", "us"),
        ("steps", "i32*3", "steps at the end"),
        ("reason", "u8", "DONE_*"))),
    (0x24, "fault", C2H, DATAGRAM, (
        ("event_seq", "u16", "event sequence number"),
        ("code", "u8", "FAULT_*"),
        ("tick", "u32", "us"),
        ("detail", "i32", "code-specific detail (axis, step count, ...)"),
        ("text", "str", "human-readable"))),
    (0x25, "stats", C2H, DATAGRAM, (
        ("tick", "u32", "us"),
        ("loop_avg_us", "u16", "us"),
        ("loop_max_us", "u16", "us"),
        ("irq_latency_max_us", "u16", "us"),
        ("gc_max_us", "u16", "us"),
        ("underruns", "u16", "motion queue underruns"),
        ("queue", "u8", "segments queued"),
        ("rx_frames", "u32", "good frames received"),
        ("rx_errors", "u16", "bad frames received (stuffing, CRC, length, version, id)"),
        ("duplicates", "u16", "reliable frames received twice (suppressed)"),
        ("out_of_order", "u16", "reliable frames received ahead of sequence (dropped)"),
        ("tx_frames", "u32", "frames sent"),
        ("tx_dropped", "u16", "frames not sent for lack of room (transmit queue full)"),
        ("heap_free", "u32", "bytes free on the heap after the last collection"),
        ("heap_low", "u32", "bytes, the least free before any collection since boot"),
        ("gc_count", "u32", "collections since boot"),
        ("laser_lost", "u32", "laser frames lost since boot (the sensors' FIFO overran)"),
        ("host_gap_max_ms", "u16", "ms, the longest host silence while moving since boot (the dead-man's margin)"))),
    (0x26, "temperature", C2H, DATAGRAM, (
        ("tick", "u32", "us, when the sensors were read"),
        ("milli_c", "i32[]", "milli-degrees Celsius, one per sensor in the board order; INT32_MIN: no reading"))),
)
TEMPERATURE_NONE = -0x80000000  # a sensor that gave no reading (absent, failed CRC)

# result codes in ack (0 = accepted), by name for both ends and the tests
OK = 0
E_UNKNOWN = 1
E_PAYLOAD = 2
E_VALUE = 3
E_QUEUE_FULL = 4
E_LIMITS = 5
E_FAULT = 6
# 7 (not homed) is retired: before homing the controller moves in the frame homing will set
# (the host refuses moves from an unknown position); the number stays free
E_BUSY = 8
E_NOT_ARMED = 9
E_PAST = 10
E_NOT_CONFIGURED = 11
# never on the wire: the host's verdict on an ack that covers a command but carries no code
NO_RESULT = 255
ERRORS = {
    OK: "ok",
    E_UNKNOWN: "unknown message",
    E_PAYLOAD: "bad payload",
    E_VALUE: "bad value",
    E_QUEUE_FULL: "queue full",
    E_LIMITS: "outside soft limits",
    E_FAULT: "fault latched",
    E_BUSY: "busy",
    E_NOT_ARMED: "probe not armed",
    E_PAST: "start tick in the past",
    E_NOT_CONFIGURED: "not configured",
    NO_RESULT: "acknowledged without a result code (taken as failed)",
}

# fault codes (latched until clear_fault)
FAULT_DEADMAN = 1
FAULT_ESTOP = 2
FAULT_LIMIT = 3
FAULT_PROBE = 4
# 5 and 6 (probe overtravel, queue underrun) are retired: the trigger stops the motors within a
# tick, far inside the overtravel, and a late timed segment is refused (E_PAST), not a fault
FAULT_LASER = 7
FAULT_HOME = 8
FAULT_INTERNAL = 9
FAULT_MOTOR = 10  # a motor controller's error reply, or one that stopped answering (detail: its axis)
FAULTS = {
    FAULT_DEADMAN: "dead-man timeout",
    FAULT_ESTOP: "e-stop",
    FAULT_LIMIT: "soft limit",
    FAULT_PROBE: "probe trigger outside an armed move",
    FAULT_LASER: "laser error",
    FAULT_HOME: "home sensor not found",
    FAULT_INTERNAL: "internal error",
    FAULT_MOTOR: "motor controller error",
}

# state flags
STATE_MOVING = 0x0001
STATE_ARMED = 0x0002
STATE_TRIGGERED = 0x0004
STATE_FAULT = 0x0008
STATE_ESTOP = 0x0010
STATE_HOMED_A = 0x0020
STATE_HOMED_B = 0x0040
STATE_HOMED_C = 0x0080
STATE_HOMING = 0x0100
STATE_CONFIGURED = 0x0200
# segment flags
SEGMENT_PROBE = 0x01  # an armed probing move: a trigger stops it and is not a fault
# move_done reasons
DONE_COMPLETE = 0
DONE_PROBE = 1
DONE_STOPPED = 2
DONE_FAULT = 3
DONE_EXPIRED = 4


def table_text():
    """The canonical text of the table that TABLE_HASH is taken over."""
    lines = ["v%d" % PROTOCOL_VERSION]
    for mid, name, direction, delivery, fields in MESSAGES:
        parts = ["%d:%s:%s:%s" % (mid, name, direction, delivery)]
        for fname, ftype, unit in fields:
            parts.append("%s/%s/%s" % (fname, ftype, unit))
        lines.append(",".join(parts))
    return "\n".join(lines)


TABLE_HASH = crc32(table_text().encode())
