"""A decoder written from protocol/SPEC.md alone: it imports nothing of cmmwire and takes the
message table from the spec's own tables, as a second implementer would. Used by
test_spec_decoder.py to hold the spec to what the code puts on the wire."""

from __future__ import annotations

import re
import struct
from binascii import crc32

FIXED = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i", "f32": "f"}
VARIABLE = {"str": None, "bytes": None, "u8[]": "B", "u16[]": "H", "i32[]": "i"}
DIRECTIONS = {"host → controller": "h2c", "controller → host": "c2h"}


def parse_spec(text: str):
    """{id: (name, direction, delivery, [(field, type, unit)])}, the version and the stated hash."""
    version = int(re.search(r"^# .*version (\d+)", text, re.M).group(1))
    stated = int(re.search(r"table hash\s+\*\*0x([0-9a-f]{8})\*\*", text).group(1), 16)
    table = {}
    for m in re.finditer(r"^### `0x([0-9a-f]{2})` (\w+)\n\n(.+?), (\w+);.*?\n\n\| field.*?\n\|---.*?\n((?:\|.*\n)*)",
                         text, re.M):
        fields = [tuple(c.strip() for c in row.strip().strip("|").split("|")) for row in m.group(5).splitlines()]
        table[int(m.group(1), 16)] = (m.group(2), DIRECTIONS[m.group(3)], m.group(4), fields)
    return table, version, stated


def table_hash(table, version: int) -> int:
    lines = [f"v{version}"] + [",".join([f"{mid}:{n}:{d}:{dl}"] + [f"{f}/{t}/{u}" for f, t, u in fields])
                               for mid, (n, d, dl, fields) in sorted(table.items())]
    return crc32("\n".join(lines).encode())


def whitening(n: int) -> bytes:
    x, out = 0x9E3779B9, bytearray()
    for _ in range(n):
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        out.append(x & 0xFF)
    return bytes(out)


ALPHABET = [v for v in range(1, 0xFF) if v != 3]  # A = 0x01 … 0xFE without 0x03


def unstuff(enc: bytes) -> bytes:
    if 3 in enc:
        raise ValueError("0x03 in a frame")  # and 0xFF, not in the alphabet, fails ALPHABET.index
    out, pos, special = bytearray(), 0, None
    while pos < len(enc):
        q = ALPHABET.index(enc[pos])
        n, special = (125, None) if q == 252 else (q >> 1, 3 if q & 1 else 0)
        out += enc[pos + 1:pos + 1 + n]
        if pos + 1 + n > len(enc):
            raise ValueError("truncated")
        pos += 1 + n
        if special is not None and pos < len(enc):
            out.append(special)
    if special != 0:
        raise ValueError("no terminator")
    return bytes(out)


def decode_payload(fields, payload: bytes) -> dict:
    out, pos = {}, 0
    for name, ftype, _ in fields:
        if ftype in VARIABLE:
            continue
        base, count = (ftype[:-2], 3) if ftype.endswith("*3") else (ftype, 1)
        fmt = f"<{count}{FIXED[base]}"
        vals = struct.unpack_from(fmt, payload, pos)
        pos += struct.calcsize(fmt)
        out[name] = list(vals) if count == 3 else vals[0]
    for name, ftype, _ in fields:
        if ftype not in VARIABLE:
            continue
        n = payload[pos]
        pos += 1
        if VARIABLE[ftype] is None:
            raw = payload[pos:pos + n]
            pos += n
            out[name] = raw.decode() if ftype == "str" else raw
        else:
            size = struct.calcsize("<" + VARIABLE[ftype])
            out[name] = list(struct.unpack_from(f"<{n}{VARIABLE[ftype]}", payload, pos))
            pos += n * size
    if pos != len(payload):
        raise ValueError("payload length does not match its fields")
    return out


def decode_stream(data: bytes, table, version: int):
    """Every good frame in ``data``: (name, seq, fields)."""
    out = []
    for raw in data.split(b"\x00"):
        if not raw:
            continue
        try:
            body = unstuff(raw)
        except ValueError:
            continue
        if len(body) < 8:
            continue
        body = bytes(a ^ b for a, b in zip(body, whitening(len(body)), strict=True))
        if crc32(body[:-4]) != struct.unpack("<I", body[-4:])[0]:
            continue
        ver, mid, seq = struct.unpack_from("<BBH", body)
        if ver != version or mid not in table:
            continue
        name, _, _, fields = table[mid]
        try:
            out.append((name, seq, decode_payload(fields, body[4:-4])))
        except (ValueError, struct.error, IndexError):
            continue
    return out
