"""The rp2 board: compiled with mpy-cross and import-tested under the unix port with stand-ins."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import mpy_cross
import pytest

from microcmm.board.virtual import FIRMWARE, PROTOCOL, micropython

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("path", sorted(str(p.relative_to(FIRMWARE)) for p in FIRMWARE.rglob("*.py")))
def test_every_firmware_file_compiles_with_mpy_cross(path, tmp_path):
    r = mpy_cross.run(str(FIRMWARE / path), "-o", str(tmp_path / "out.mpy"), stdout=subprocess.PIPE,
                      stderr=subprocess.PIPE)
    r.wait(timeout=30)
    assert r.returncode == 0, r.stderr.read()


def test_rp2_board_runs_against_stand_ins():
    r = subprocess.run([micropython(), str(HERE / "mp" / "rp2_board.py"), str(HERE / "standins"), str(FIRMWARE),
                        str(PROTOCOL.parent)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["program"] >= 10 and out["board"] == "rp2"
    a, b, c = out["words"]
    assert len(a) == 1 and a[0] & 0xFFFF == 39 and len(b) == 1 and b[0] & 0xFFFF == 9 and c == []  # pulses - 1
    assert (a[0] >> 16) == 2000 // (2 * 40) - 2  # spread over the 1 ms tick at 2 MHz
    assert out["dir"][:2] == [1, 0]
    assert out["latch"][0] == [40, -10, 0]  # the IRQ latched the step counts of that instant
    assert out["frames"] >= 1 and all(0 <= v <= 16383 for v in out["codes"])
    assert out["temperatures"] == [pytest.approx(27.0, abs=0.05)]  # the chip's sensor, by RP2040 datasheet 4.9.5
