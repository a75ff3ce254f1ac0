"""Flashing: deploy the firmware and the protocol package to a board with mpremote.

Works on a real board (``/dev/ttyACM0``) and on the virtual board (``socket://...``), where
mpremote talks to the unix port's REPL through the launcher's pty relay (``resume``: no soft
reset, which the unix port cannot do). Copies skip unchanged files (mpremote compares
hashes), every file is then verified by its SHA-256 on the board, and the board is refused
if the firmware would not fit or if the protocol table it then runs differs from the host's.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cmmwire

from ..errors import MicroCMMError
from .virtual import firmware_files


class FlashError(MicroCMMError, RuntimeError):
    """The board could not be flashed, or what it holds afterwards is not what was sent."""


def mpremote_cmd() -> list[str]:
    here = Path(sys.executable).parent / "mpremote"
    return [str(here)] if here.exists() else [shutil.which("mpremote") or "mpremote"]


def _run(url: str, what: str, *args: str, cwd=None, timeout: float = 60.0, check: bool = True) -> str:
    """mpremote ``args`` on the board; a failure says ``what`` was being done, in words."""
    cmd = mpremote_cmd() + ["connect", url, "resume", *args]
    try:
        r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise FlashError(f"{url}: no answer within {timeout:g} s while trying to {what}") from exc
    if check and r.returncode != 0:
        why = (r.stderr or r.stdout).strip().splitlines() or ["mpremote gave no reason"]
        raise FlashError(f"{url}: could not {what}: {why[-1][-300:]}")
    return r.stdout


def _eval(url: str, what: str, expr: str) -> str:
    out = _run(url, what, "exec", f"print('<<' + str({expr}) + '>>')")
    if "<<" not in out:
        raise FlashError(f"{url}: could not {what}: the board gave no answer ({out.strip()[-200:]!r})")
    return out.split("<<", 1)[1].split(">>", 1)[0]


HASH_SCRIPT = """import hashlib, binascii
for p in %r:
    try:
        h = hashlib.sha256()
        with open(p, 'rb') as f:
            while True:
                b = f.read(512)
                if not b:
                    break
                h.update(b)
        print('##', p, binascii.hexlify(h.digest()).decode())
    except OSError:
        print('##', p, 'missing')
"""


def _remote_hashes(url: str, paths: list[str]) -> dict[str, str]:
    """SHA-256 of each file as the board reads it back (one exec for all of them)."""
    out = _run(url, "read back the files' SHA-256", "exec", HASH_SCRIPT % (paths,))
    return {parts[1]: parts[2] for parts in (ln.split() for ln in out.splitlines()) if len(parts) == 3
            and parts[0] == "##"}


def flash(url: str, restart: bool = True) -> dict:
    """Deploy to the board at ``url``; returns what was copied and verified."""
    files = firmware_files()
    size = sum(src.stat().st_size for src, _ in files)
    free = int(_eval(url, "read the board's free space", "(lambda s: s[0] * s[3])(__import__('os').statvfs('/'))"))
    if size > free:
        raise FlashError(f"{url}: the firmware needs {size} bytes, the board has {free} free")
    with tempfile.TemporaryDirectory() as stage:
        for src, dst in files:
            (Path(stage) / dst).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, Path(stage) / dst)
        tops = sorted({dst.split("/")[0] for _, dst in files})
        _run(url, "copy the firmware", "fs", "-r", "cp", *tops, ":./", cwd=stage, timeout=120)
    remote = _remote_hashes(url, [dst for _, dst in files])
    for src, dst in files:
        want = hashlib.sha256(src.read_bytes()).hexdigest()
        if remote.get(dst) != want:
            raise FlashError(f"{url}: {dst} on the board does not match (sha256 {remote.get(dst)} != {want})")
    table = int(_eval(url, "read the board's protocol table", "__import__('cmmwire').TABLE_HASH"))
    if table != cmmwire.TABLE_HASH:
        raise FlashError(f"{url}: the board's protocol table 0x{table:08x} differs from the host's "
                         f"0x{cmmwire.TABLE_HASH:08x}")
    if restart:
        if url.startswith("socket://"):
            _run(url, "restart", "exec", "import sys; sys.exit()", check=False)  # the launcher boots it again
        else:
            _run(url, "restart", "reset", check=False)
    return {"url": url, "files": len(files), "bytes": size, "free_bytes": free, "verified": True,
            "table_hash": f"0x{table:08x}"}
