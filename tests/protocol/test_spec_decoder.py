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


def test_the_board_holds_to_the_specs_session_rules(tmp_path):
    """Driven frame by frame over a raw socket, from the spec's rules: an unknown message id is a
    command refused by its number (code 1), and the commands after it are delivered; a configure
    identical to the one in force is accepted after homing; a repeated identify is current
    (config_crc, event_seq of that moment)."""
    import socket
    from binascii import crc32

    from cmmwire.framing import whiten
    from cmmwire.stuffing import stuff
    from cmmwire.table import C2H, E_LIMITS, E_UNKNOWN, OK
    from microcmm.board import VirtualBoard, sim_config
    from microcmm.machine import Machine

    def frame(mid: int, seq: int, payload: bytes = b"") -> bytes:
        body = bytes([cmmwire.PROTOCOL_VERSION, mid]) + seq.to_bytes(2, "little") + payload
        return b"\x00" + stuff(whiten(body + crc32(body).to_bytes(4, "little"))) + b"\x00"

    def until(sock, dec, want, what: str, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            sock.sendall(cmmwire.encode("heartbeat", 0, {"nonce": 1}))  # the dead-man's food while homing
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            for m in dec.feed(data):
                if want(m):
                    return m
        raise AssertionError(f"no {what} within {timeout_s} s")

    session = {"session": 4242, "version": cmmwire.PROTOCOL_VERSION, "table_hash": cmmwire.TABLE_HASH}
    # the soft travel the sequencer sends for this machine: inside the hard travel once homed
    config = {"deadman_ms": 2000, "state_period_ms": 20, "laser_batch": 25, "laser_period_us": 1333,
              "travel_min": [-10**6] * 3, "travel_max": [10**6] * 3, "speed_max": [40000] * 3,
              "accel_max": [200000] * 3}
    with VirtualBoard(sim_config(Machine.load(), time_scale=4.0)) as board, \
            socket.create_connection(("127.0.0.1", board.port), timeout=0.2) as sock:
        dec = cmmwire.Decoder(accept=C2H)
        sock.sendall(cmmwire.encode("identify", 0, session))
        until(sock, dec, lambda m: m.name == "identity", "identity")
        sock.sendall(frame(0x7E, 0, b"\x01\x02"))  # an id the table does not have, as command 0
        sock.sendall(cmmwire.encode("clear_fault", 1, {"code": 0}))
        ack = until(sock, dec, lambda m: m.name == "ack" and m.last == 1, "ack of command 1")
        assert ack.codes[-2:] == [E_UNKNOWN, OK], ack
        assert dec.stats["rx_frames"] > 0
        sock.sendall(cmmwire.encode("configure", 2, config))
        ack = until(sock, dec, lambda m: m.name == "ack" and m.last == 2, "ack of configure")
        assert ack.codes[-1] == OK, ack
        crc = crc32(cmmwire.BY_NAME["configure"].encode(config)) & 0xFFFFFFFF
        sock.sendall(cmmwire.encode("identify", 0, session))  # the same session: only repeated, but current
        ident = until(sock, dec, lambda m: m.name == "identity", "the repeated identity")
        assert ident.config_crc == crc, (hex(ident.config_crc), hex(crc))
        sock.sendall(cmmwire.encode("home", 3, {"axes": 7, "speed": 40000}))
        ack = until(sock, dec, lambda m: m.name == "ack" and m.last == 3, "ack of home")
        assert ack.codes[-1] == OK, ack
        done = until(sock, dec, lambda m: m.name == "move_done", "homing's end", timeout_s=60.0)
        state = until(sock, dec, lambda m: m.name == "state", "a state")
        assert state.event_seq == done.event_seq
        sock.sendall(cmmwire.encode("configure", 4, config))  # wide soft travel, but the one in force
        ack = until(sock, dec, lambda m: m.name == "ack" and m.last == 4, "ack of the repeated configure")
        assert ack.codes[-1] == OK, ack
        sock.sendall(cmmwire.encode("configure", 5, {**config, "deadman_ms": 1500}))  # another: refused now
        ack = until(sock, dec, lambda m: m.name == "ack" and m.last == 5, "ack of another configure")
        assert ack.codes[-1] == E_LIMITS, ack
        sock.sendall(cmmwire.encode("identify", 0, session))
        ident = until(sock, dec, lambda m: m.name == "identity", "the identity after homing")
        assert ident.config_crc == crc and ident.event_seq == done.event_seq, ident
