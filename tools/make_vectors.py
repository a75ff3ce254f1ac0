#!/usr/bin/env python3
"""Write the protocol's golden vectors: one or more sample frames for every message (one of them
the largest payload, one whose stuffing needs the 0x03 escape), and frames that a decoder must
refuse, each with the counter that refuses it.

    .venv/bin/python tools/make_vectors.py   # rewrites protocol/vectors.json

Run it only when the message table changes on purpose (with a new protocol version);
the tests check both implementations, CPython and MicroPython, against the file.
"""

from __future__ import annotations

import json
import struct
from binascii import crc32
from pathlib import Path

import cmmwire
from cmmwire.framing import HEADER, MAX_PAYLOAD, whiten
from cmmwire.stuffing import stuff

SAMPLES = [
    ("identify", 0, {"session": 0xBEEF, "version": cmmwire.PROTOCOL_VERSION, "table_hash": cmmwire.TABLE_HASH}),
    ("identity", 0, {"session": 0xBEEF, "version": cmmwire.PROTOCOL_VERSION, "table_hash": cmmwire.TABLE_HASH,
                     "tick_hz": 1_000_000, "loop_hz": 1000, "step_fm": [99_218_750] * 3, "window": 8,
                     "max_payload": 240, "config_crc": 0x12345678, "board": "sim", "build": "0.1.0+dev",
                     "boot": 0x0EC0FFEE, "event_seq": 3,
                     "reset": "watchdog: not fed for 2.1 s; heap 281344 bytes free at the last collection"}),
    ("heartbeat", 0, {"nonce": 3}),  # a 0x03 in the payload must be stuffed away
    ("heartbeat_reply", 17, {"nonce": 3, "tick": 0x03030303, "boot": 0x0EC0FFEE}),
    ("clock_query", 0, {"token": 0}),
    ("clock", 65535, {"token": 0xFFFFFFFF, "tick": 0}),
    ("ack", 9, {"last": 0xFFFF, "codes": []}),
    ("ack", 10, {"last": 41, "codes": [0, 0, 4, 0, 3, 0, 0, 0]}),
    ("configure", 0, {"deadman_ms": 250, "state_period_ms": 20, "laser_batch": 25, "laser_period_us": 1333,
                      "travel_min": [0, 0, 0], "travel_max": [3_023_622] * 3, "speed_max": [40_315] * 3,
                      "accel_max": [100_787] * 3}),
    ("segment", 1, {"segment_id": 7, "start_tick": 0, "duration_us": 2_500_000, "accel_us": 250_000,
                    "decel_us": 250_000, "steps": [-10_000, 0, 123_456], "flags": 1}),
    ("jog", 2, {"speed": [100, -100, 0], "duration_ms": 500}),
    ("stop", 3, {"flags": 0}),
    ("estop", 4, {"reason": 3}),
    ("home", 5, {"axes": 7, "speed": 20_000}),
    ("arm_probe", 6, {"expiry_ms": 5000}),
    ("extend_probe", 7, {"expiry_ms": 1000}),
    ("clear_fault", 8, {"code": 0}),
    ("resend_events", 9, {"from_event": 12}),
    ("state", 100, {"tick": 123_456_789, "steps": [1_511_811, 1_511_811, -3], "flags": 0x0203, "queue": 2,
                    "segment_id": 7, "event_seq": 3}),
    ("laser_batch", 101, {"batch": 42, "first_tick": 1_000_000, "first_frame": 1050, "period_us": 1333,
                          "overflow": 0, "samples": [(i * 661) % 16384 for i in range(75)]}),
    ("probe_event", 102, {"event_seq": 4, "trigger_tick": 2_000_000,
                          "latch_tick": 2_000_180, "steps": [10, 20, 30], "segment_id": 8, "frame": 2990,
                          "before": 4, "frame_tick": 1_994_668, "samples": list(range(16370, 16370 + 24))}),
    ("move_done", 103, {"event_seq": 5, "segment_id": 8, "tick": 2_000_500, "steps": [10, 20, 30],
                        "reason": 1}),
    ("fault", 104, {"event_seq": 6, "code": 1, "tick": 3_000_000, "detail": -1,
                    "text": "dead-man timeout: host silent 250 ms"}),
    ("stats", 105, {"tick": 4_000_000, "loop_avg_us": 180, "loop_max_us": 950, "irq_latency_max_us": 22,
                    "gc_max_us": 400, "underruns": 0, "queue": 1, "rx_frames": 1000, "rx_errors": 3,
                    "duplicates": 2, "out_of_order": 1, "tx_frames": 5000, "tx_dropped": 0,
                    "heap_free": 281_344, "heap_low": 96_512, "gc_count": 1200, "laser_lost": 0,
                    "host_gap_max_ms": 120}),
    ("temperature", 107, {"tick": 6_000_000, "milli_c": [20_125, -1_500, -0x80000000]}),
]


# the largest payload: a fault whose text fills the frame
LONGEST = ("fault", 106, {"event_seq": 7, "code": 9, "tick": 5, "detail": 0, "text": "x" * (MAX_PAYLOAD - 12)})


def escaped() -> tuple:
    """A heartbeat whose whitened body holds 0x03 and 0x00: its stuffing uses both escapes."""
    for seq in range(1, 65536):
        body = struct.pack(HEADER, cmmwire.PROTOCOL_VERSION, 0x04, seq) + struct.pack("<HII", 3, 0, 0x0EC0FFEE)
        white = whiten(body + struct.pack("<I", crc32(body)))
        if 3 in white and 0 in white:
            return "heartbeat_reply", seq, {"nonce": 3, "tick": 0, "boot": 0x0EC0FFEE}
    raise SystemExit("no escaped sample found")


def raw_frame(body: bytes) -> bytes:
    """A frame from a body (header + payload) as the encoder would frame it, right or wrong."""
    return b"\x00" + stuff(whiten(body + struct.pack("<I", crc32(body)))) + b"\x00"


def refusals() -> list[dict]:
    """Frames every decoder must refuse, each with the reject counter it lands in."""
    good = cmmwire.encode("heartbeat", 0, {"nonce": 9})
    hb = struct.pack(HEADER, cmmwire.PROTOCOL_VERSION, 0x03, 0) + struct.pack("<H", 9)
    literal = 2  # a literal byte of the first block (the good frame is one block)
    flipped = bytes([good[literal] ^ 0x40 if good[literal] ^ 0x40 not in (0, 3) else good[literal] ^ 0x20])
    out = [
        ("bad_stuffing", good[:literal] + b"\x03" + good[literal + 1:], "a 0x03 literal"),
        ("bad_stuffing", good[:1] + b"\xff" + good[2:], "the reserved code 0xFF"),
        ("bad_crc", good[:literal] + flipped + good[literal + 1:], "one bit of the body changed"),
        ("short", b"\x00" + stuff(b"\x01\x03\x00") + b"\x00", "fewer bytes than header and CRC"),
        ("oversize", b"\x00" + b"\x01" * 300 + b"\x00", "longer than the longest stuffed frame"),
        ("bad_version", raw_frame(struct.pack(HEADER, cmmwire.PROTOCOL_VERSION + 1, 0x03, 0) + b"\x09\x00"),
         "another protocol version"),
        ("unknown_id", raw_frame(struct.pack(HEADER, cmmwire.PROTOCOL_VERSION, 0x7F, 0)), "an id not in the table"),
        ("bad_payload", raw_frame(hb + b"\x00"), "one byte more than the fields"),
    ]
    return [{"reject": why, "what": what, "frame": frame.hex()} for why, frame, what in out]


def main() -> None:
    vectors = []
    for name, seq, fields in [*SAMPLES, LONGEST, escaped()]:
        frame = cmmwire.encode(name, seq, fields)
        vectors.append({"name": name, "seq": seq, "fields": fields, "frame": frame.hex()})
    missing = {m[1] for m in cmmwire.MESSAGES} - {v["name"] for v in vectors}
    if missing:
        raise SystemExit(f"no vector for {sorted(missing)}")
    doc = {"protocol_version": cmmwire.PROTOCOL_VERSION, "table_hash": cmmwire.TABLE_HASH, "vectors": vectors,
           "refused": refusals()}
    path = Path(__file__).resolve().parent.parent / "protocol" / "vectors.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {len(vectors)} vectors to {path}")


if __name__ == "__main__":
    main()
