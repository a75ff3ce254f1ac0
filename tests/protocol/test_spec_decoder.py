"""SPEC.md is enough to write a host: a decoder built from it alone (spec_decoder.py, which
imports nothing of cmmwire) decodes every golden vector and a live board's stream exactly as
cmmwire does, and the table hash it computes from the spec's tables is the one the spec states."""

from __future__ import annotations

import json
import time

import cmmwire
from tests.protocol.conftest import PROTOCOL_DIR, VECTORS
from tests.protocol.spec_decoder import decode_stream, parse_spec, table_hash

SPEC = parse_spec((PROTOCOL_DIR / "SPEC.md").read_text())


def test_the_spec_table_hashes_to_the_stated_hash_and_the_code():
    table, version, stated = SPEC
    assert len(table) == len(cmmwire.MESSAGES)
    assert table_hash(table, version) == stated == cmmwire.TABLE_HASH


def approx_equal(a, b):
    if isinstance(a, float) or isinstance(b, float):
        return abs(a - b) <= 1e-6 * max(1.0, abs(b))
    if isinstance(a, list):
        return len(a) == len(b) and all(approx_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_every_vector_decodes_from_the_spec_alone():
    table, version, _ = SPEC
    for v in json.loads(VECTORS.read_text())["vectors"]:
        got = decode_stream(bytes.fromhex(v["frame"]), table, version)
        assert len(got) == 1, v["name"]
        name, seq, fields = got[0]
        assert (name, seq) == (v["name"], v["seq"])
        want = {k: (bytes.fromhex(x) if isinstance(x, str) and k == "data" else x) for k, x in v["fields"].items()}
        assert set(fields) == set(want) and all(approx_equal(fields[k], want[k]) for k in want), (name, fields)


def test_the_spec_decoder_refuses_what_the_spec_forbids():
    table, version, _ = SPEC
    for r in json.loads(VECTORS.read_text())["refused"]:
        assert decode_stream(bytes.fromhex(r["frame"]), table, version) == [], r["what"]


def test_a_live_boards_stream_decodes_byte_exact(tmp_path):
    from microcmm.board import VirtualBoard, sim_config
    from microcmm.link import Link
    from microcmm.machine import Machine

    table, version, _ = SPEC
    with VirtualBoard(sim_config(Machine.load(), time_scale=1.0)) as board, Link(board.url) as link:
        captured = bytearray()
        read = link.port.read
        link.port.read = lambda n: captured.extend(data := read(n)) or data  # tap the bytes as they come
        link.command("configure", **{"deadman_ms": 500, "state_period_ms": 10, "laser_batch": 25,
                                     "laser_period_us": 1333, "travel_min": [-10**6] * 3, "travel_max": [10**6] * 3,
                                     "speed_max": [40000] * 3, "accel_max": [200000] * 3})
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            link.poll(0.002)
    ours = cmmwire.framing.Decoder().feed(bytes(captured))
    theirs = decode_stream(bytes(captured), table, version)
    assert len(ours) > 100 and {m.name for m in ours} >= {"state", "laser_batch", "ack", "heartbeat_reply"}
    assert [(m.name, m.seq) for m in ours] == [(n, s) for n, s, _ in theirs]
    assert all(approx_equal(f, m.fields) for m, (_, _, f) in zip(ours, theirs, strict=True))
