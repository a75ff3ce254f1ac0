"""Bad input: every malformed frame is rejected with a reason and counted; nothing raises."""

from __future__ import annotations

import random
import struct
from binascii import crc32

from hypothesis import given, settings
from hypothesis import strategies as st

import cmmwire
from cmmwire.framing import MAX_STUFFED, whiten
from cmmwire.stuffing import stuff, unstuff

GOOD = cmmwire.encode("heartbeat", 0, {"nonce": 77})


def frame_of(body: bytes) -> bytes:
    return b"\x00" + stuff(whiten(body + struct.pack("<I", crc32(body)))) + b"\x00"


@settings(max_examples=300)
@given(st.binary(max_size=2000))
def test_random_bytes_never_raise_and_resync_at_next_delimiter(junk):
    dec = cmmwire.Decoder()
    msgs = dec.feed(junk)
    msgs += dec.feed(GOOD)
    assert msgs[-1].name == "heartbeat" and msgs[-1].nonce == 77
    assert dec.stats["rx_frames"] == len(msgs)


@settings(max_examples=200)
@given(st.lists(st.binary(max_size=40), max_size=30), st.integers(0, 10_000))
def test_split_feeding_is_equivalent(chunks, seed):
    stream = b"".join(chunks) + GOOD + b"".join(chunks) + GOOD
    whole = cmmwire.Decoder().feed(stream)
    dec = cmmwire.Decoder()
    rng = random.Random(seed)
    parts, pos = [], 0
    while pos < len(stream):
        step = rng.randint(1, 17)
        parts += dec.feed(stream[pos:pos + step])
        pos += step
    assert [m.fields for m in parts] == [m.fields for m in whole]


def test_each_reject_reason_is_counted():
    dec = cmmwire.Decoder(accept=cmmwire.table.H2C)
    hb = struct.pack("<BBH", cmmwire.PROTOCOL_VERSION, 0x03, 0) + struct.pack("<H", 5)
    cases = {
        "bad_stuffing": b"\x00\x05\x03\x00",
        "short": frame_of(b"\x01\x03"),
        "bad_crc": GOOD[:-3] + bytes([GOOD[-3] ^ 0x40]) + GOOD[-2:],
        "bad_version": frame_of(b"\x09" + hb[1:]),
        "unknown_id": frame_of(struct.pack("<BBH", cmmwire.PROTOCOL_VERSION, 0x7A, 0)),
        "bad_payload": frame_of(hb + b"\x01"),
        "wrong_direction": cmmwire.encode("state", 0, {"tick": 0, "steps": [0, 0, 0], "flags": 0, "queue": 0,
                                                       "segment_id": 0, "event_seq": 0}),
        "oversize": b"\x00" + b"\x07" * (MAX_STUFFED + 10) + b"\x00",
    }
    for reason, data in cases.items():
        before = dict(dec.stats)
        assert dec.feed(data) == [], reason
        changed = {k for k in dec.stats if dec.stats[k] != before[k]} - {"rx_bytes", "discarded_bytes"}
        assert changed == {reason}, (reason, changed)
    assert dec.peer_version == 9
    assert dec.feed(GOOD)[0].nonce == 77
    assert dec.rejected() == len(cases)


def test_oversize_input_is_bounded_and_skipped():
    dec = cmmwire.Decoder()
    msgs = dec.feed(b"\x07" * 100_000 + GOOD)
    assert [m.name for m in msgs] == ["heartbeat"]
    assert dec.stats["oversize"] == 1 and len(dec._buf) == 0


def test_handshake_mismatch_names_both_versions():
    host = cmmwire.HostLink(session=5)
    host.connect()
    identity = {"session": 5, "version": 1, "table_hash": 0xDEADBEEF, "tick_hz": 1, "loop_hz": 1,
                "step_fm": [1, 1, 1], "window": 8, "max_payload": 240, "config_crc": 0, "board": "x",
                "build": "y", "boot": 0, "event_seq": 0, "reset": ""}
    host.receive_data(cmmwire.encode("identity", 0, identity), 0)
    assert host.identity is None
    err = host.handshake_error()
    assert "0xdeadbeef" in err and f"0x{cmmwire.TABLE_HASH:08x}" in err and "protocol v1 " in err

    host = cmmwire.HostLink(session=5)
    frame = cmmwire.encode("identity", 0, dict(identity, table_hash=cmmwire.TABLE_HASH))
    body = bytearray(whiten(unstuff(frame[1:-1]))[:-4])
    body[0] = cmmwire.PROTOCOL_VERSION + 1
    host.receive_data(frame_of(bytes(body)), 0)
    assert host.handshake_error() == \
        f"controller speaks protocol v{cmmwire.PROTOCOL_VERSION + 1}, host v{cmmwire.PROTOCOL_VERSION}"
