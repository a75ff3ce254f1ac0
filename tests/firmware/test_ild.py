"""The ILD 13xx digital output (RS422, the ILD1401 binary protocol) under the MicroPython unix port:
codes split anywhere across reads come back whole; a lost byte loses its value only, counted;
the encoder (the emulators' side) writes what the manual shows."""

from __future__ import annotations

import json
import random
import subprocess

from microcmm.board.virtual import FIRMWARE, micropython
from tests.firmware.test_rp2 import HERE


def run(chunks: list[bytes], encode=()) -> dict:
    job = json.dumps({"chunks": [c.hex() for c in chunks], "encode": list(encode)})
    r = subprocess.run([micropython(), str(HERE / "mp" / "ild_stream.py"), str(FIRMWARE)], input=job,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def encoded(code: int) -> bytes:
    """The manual's layout, written here independently: H = 1 D13..D7, L = 0 D6..D0."""
    return bytes([0x80 | (code >> 7), code & 0x7F])


def test_codes_split_anywhere_come_back_whole_and_the_encoder_agrees():
    rng = random.Random(3)
    codes = [0, 1, 127, 128, 8191, 16368, 16370, 16383] + [rng.randrange(16384) for _ in range(500)]
    stream = b"".join(encoded(c) for c in codes)
    cuts = sorted(rng.sample(range(1, len(stream)), 120))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    out = run(chunks, encode=codes[:8])
    assert out["codes"] == codes
    assert out["stats"] == {"values": len(codes), "lost_high": 0, "lost_low": 0}
    assert out["encoded"] == [encoded(c).hex() for c in codes[:8]]  # e.g. 16370 -> "ff72"


def test_a_lost_byte_loses_its_value_only_and_is_counted():
    codes = list(range(1000, 1020))
    stream = bytearray(b"".join(encoded(c) for c in codes))
    del stream[2 * 5]  # the high byte of the sixth value
    del stream[2 * 12]  # now the low byte of the 13th value (the stream is one byte shorter before it)
    out = run([bytes(stream)])
    assert out["stats"]["lost_high"] == 1 and out["stats"]["lost_low"] == 1, out["stats"]
    assert out["codes"] == [c for k, c in enumerate(codes) if k not in (5, 12)]  # nothing wrong, two missing
