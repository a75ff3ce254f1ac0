"""Stuffing, framing and the message table under CPython; golden vectors on both runtimes."""

from __future__ import annotations

import json
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cmmwire
from cmmwire.stuffing import max_stuffed, stuff, unstuff
from tests.protocol.conftest import MP_DIR, PROTOCOL_DIR, VECTORS


@settings(max_examples=500)
@given(st.binary(max_size=600))
def test_stuffing_round_trip_without_delimiter_or_ctrl_c(data):
    enc = stuff(data)
    assert 0 not in enc and 3 not in enc
    assert len(enc) <= max_stuffed(len(data))
    assert unstuff(enc) == data


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x03", b"\x00" * 300, b"\x03" * 300, bytes(range(256)) * 2,
                                  b"\x01" * 125, b"\x01" * 126, b"\x01" * 250])
def test_stuffing_edge_cases(data):
    assert unstuff(stuff(data)) == data


FULL_BLOCK = bytes([cmmwire.stuffing.ALPHABET[252]]) + b"a" * 125
assert FULL_BLOCK[0] == 0xFE  # as SPEC.md says; 0xFF is reserved


@pytest.mark.parametrize("enc, reason", [(b"\x03\x01", "0x03"), (b"\x01\x04a\x03b", "0x03"),
                                         (b"\xff" + b"a" * 126, "reserved byte 0xff"), (b"\x10ab", "truncated"),
                                         (FULL_BLOCK, "terminator")])
def test_unstuff_refuses_malformed(enc, reason):
    with pytest.raises(ValueError, match=reason):
        unstuff(enc)


def test_golden_vectors_cpython():
    doc = json.loads(VECTORS.read_text())
    assert doc["table_hash"] == cmmwire.TABLE_HASH and doc["protocol_version"] == cmmwire.PROTOCOL_VERSION
    assert {v["name"] for v in doc["vectors"]} == {m[1] for m in cmmwire.MESSAGES}
    for v in doc["vectors"]:
        frame = cmmwire.encode(v["name"], v["seq"], v["fields"])
        assert frame.hex() == v["frame"], v["name"]
        (msg,) = cmmwire.Decoder().feed(frame)
        assert (msg.name, msg.seq, msg.fields) == (v["name"], v["seq"], v["fields"])


def test_refused_vectors_are_refused_and_counted():
    doc = json.loads(VECTORS.read_text())
    assert {r["reject"] for r in doc["refused"]} >= {"bad_stuffing", "bad_crc", "short", "oversize", "bad_version",
                                                    "unknown_id", "bad_payload"}
    for r in doc["refused"]:
        dec = cmmwire.Decoder()
        assert dec.feed(bytes.fromhex(r["frame"])) == [] and dec.stats[r["reject"]] == 1, r["what"]
    longest = max(len(v["frame"]) // 2 for v in doc["vectors"])
    assert longest - 2 <= cmmwire.framing.MAX_STUFFED and any(  # the largest payload is among the vectors
        len(cmmwire.BY_NAME[v["name"]].encode(v["fields"])) == cmmwire.framing.MAX_PAYLOAD for v in doc["vectors"])


def test_golden_vectors_and_unit_checks_under_micropython(micropython):
    r = subprocess.run([micropython, str(MP_DIR / "unit.py"), str(PROTOCOL_DIR), str(VECTORS)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    last = r.stdout.strip().splitlines()[-1]
    passed, failed = (int(x.split()[0]) for x in last.split(", "))
    assert failed == 0 and passed > 100, r.stdout


def test_every_protocol_file_compiles_with_mpy_cross(tmp_path):
    mpy_cross = pytest.importorskip("mpy_cross")
    files = sorted((PROTOCOL_DIR / "cmmwire").glob("*.py"))
    assert len(files) >= 6
    for f in files:
        r = mpy_cross.run(str(f), "-o", str(tmp_path / (f.stem + ".mpy")), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE)
        r.wait(timeout=30)
        assert r.returncode == 0, (f, r.stderr.read())


def test_table_ids_and_names_are_unique_and_fit():
    ids = [m[0] for m in cmmwire.MESSAGES]
    names = [m[1] for m in cmmwire.MESSAGES]
    assert len(set(ids)) == len(ids) and len(set(names)) == len(names)
    assert all(0 < i < 256 for i in ids)


def test_bad_field_values_are_refused_at_encode():
    with pytest.raises(ValueError, match="needs 3 values"):
        cmmwire.encode("jog", 0, {"speed": [1, 2], "duration_ms": 10})
    with pytest.raises(ValueError, match="at most 255"):
        cmmwire.encode("ack", 0, {"last": 0, "codes": [0] * 256})
    with pytest.raises(ValueError, match="payload is"):
        cmmwire.encode("fault", 0, {"event_seq": 0, "code": 1, "tick": 0, "detail": 0, "text": "x" * 250})


def test_spec_documents_every_message():
    spec = (PROTOCOL_DIR / "SPEC.md").read_text()
    for mid, name, _direction, _delivery, fields in cmmwire.MESSAGES:
        assert f"`0x{mid:02x}` {name}" in spec, name
        for fname, ftype, _ in fields:
            assert f"| {fname} | {ftype} |" in spec, (name, fname)
    assert f"0x{cmmwire.TABLE_HASH:08x}" in spec
