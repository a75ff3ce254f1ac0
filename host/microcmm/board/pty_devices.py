"""The thesis's devices emulated on pseudo-terminals, for the ``linux`` board: the simulated machine
(the firmware's plant) driven by the Zaber chain emulator and read by the three ILD 1302 emulators
(``cmmfw.boards.devices.Emulation``), each device on a pty of its own, the probe's trigger a byte
on a fifth. A pty moves bytes at once; the emulator paces them at the devices' baud rates both ways,
so the drivers see the lines' timing. Ground truth as JSON lines on a TCP port (as the sim board's).

    python -m microcmm.board.pty_devices CONFIG.json   (prints the ptys and the truth port as JSON)

:class:`LinuxRig` starts it and the linux board (the controller under CPython) on it.
"""

from __future__ import annotations

import contextlib
import json
import os
import pty
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import tty
from pathlib import Path

from cmmfw.boards.devices import Emulation, travel_counts
from cmmfw.boards.plant import Plant
from cmmfw.devices import ild, zaber

from .virtual import FIRMWARE, BoardError, ask_truth, free_port

TICK_S = 0.0005


class PtyEnd:
    """The device's end of a pty, paced at ``baud``: what it sends leaves at the bit rate, ``chunk``
    bytes at a time (a packet, a value: a device sends those back to back, and this process may
    pause between two of its writes); what it reads arrived at that rate behind what came before."""

    def __init__(self, baud: int, clock, chunk: int = 1):
        self.chunk = chunk
        self.fd, slave = pty.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self.slave = slave
        os.set_blocking(self.fd, False)
        self.byte_us, self.clock = 1e7 / baud, clock
        self.out: list[tuple[float, int]] = []
        self.tx_free = self.rx_free = 0.0

    def send_at(self, data: bytes, at: float) -> None:
        t = max(self.tx_free, at)
        for b in data:
            t += self.byte_us
            self.out.append((t, b))
        self.tx_free = t

    def flush(self, now: float) -> None:
        k = 0
        while k < len(self.out) and self.out[k][0] <= now:
            k += 1
        k -= k % self.chunk
        if k:
            try:
                n = os.write(self.fd, bytes(b for _, b in self.out[:k]))
            except BlockingIOError:
                n = 0  # the reader is behind: the bytes wait, as in a UART's FIFO
            del self.out[:n]

    def read_timed(self) -> list[tuple[float, int]]:
        try:
            data = os.read(self.fd, 4096)
        except OSError:  # nothing waiting (BlockingIOError), or the other end not open yet
            return []
        out, t = [], max(self.rx_free, self.clock())
        for b in data:
            t += self.byte_us
            out.append((t, b))
        self.rx_free = t
        return out


def serve(cfg: dict) -> None:
    """Run the devices on their ptys until stdin closes; print the ptys and the truth port first."""
    scale = float(cfg.get("time_scale", 1.0))
    t0 = time.monotonic()

    def clock() -> float:
        return (time.monotonic() - t0) * scale * 1e6

    d, m = cfg["devices"], cfg["machine"]
    plant = Plant(cfg, cfg.get("seed", 1))
    zend = PtyEnd(d.get("zaber_baud", zaber.BAUD), clock, chunk=6)
    lasers = [PtyEnd(d.get("ild_baud", ild.BAUD), clock, chunk=2) for _ in range(3)]
    trigger = PtyEnd(9600, clock)
    period = int(cfg["laser"]["period_us"])
    speed, accel = int(m["max_speed"] / m["microstep"]), int(m.get("max_accel", 20.0) / m["microstep"])
    em = Emulation(plant, zend, lasers, speed, accel, travel_counts(m), period, d.get("zaber_latency_us", 500), d)
    truth = socket.create_server(("127.0.0.1", cfg.get("truth_port") or 0))
    truth.setblocking(False)
    print(json.dumps({"zaber": zend.path, "lasers": [e.path for e in lasers], "trigger": trigger.path,
                      "truth_port": truth.getsockname()[1]}), flush=True)
    clients: list[socket.socket] = []
    folder, next_temperature = Path(cfg["temperature_dir"]), 0.0
    em.gap_max_ms, last = 0.0, clock()
    while not select.select([sys.stdin], [], [], 0)[0]:
        time.sleep(TICK_S)
        now = clock()
        em.gap_max_ms, last = max(em.gap_max_ms, (now - last) / 1000), now
        if now >= next_temperature:  # the sensors' files, as Linux's 1-wire driver keeps them
            next_temperature = now + 500000
            plant.warm(now / 1e6)
            for k, t in enumerate(plant.sensors()):
                (folder / f"t{k}.tmp").write_text(str(round(t * 1000)))
                (folder / f"t{k}.tmp").replace(folder / f"t{k}")
        em.run(now)
        if em.trigger is not None:
            os.write(trigger.fd, b"T")
            em.trigger = None
        for end in (zend, *lasers):
            end.flush(now)
        _truth(truth, clients, plant, em, now)


def _truth(server, clients, plant, em, now) -> None:
    with contextlib.suppress(BlockingIOError):
        c, _ = server.accept()
        c.setblocking(False)
        clients.append(c)
    for c in list(clients):
        try:
            line = c.recv(256)
        except BlockingIOError:
            continue
        if not line:
            clients.remove(c)
            c.close()
            continue
        if not line.startswith(b"truth"):
            em.command(line.split())
        doc = {**plant.truth(), "tick": int(now), "max_penetration": em.max_penetration,
               "emulator_gap_max_ms": em.gap_max_ms, **em.truth()}
        c.sendall(json.dumps(doc).encode() + b"\n")


class LinuxRig:
    """``with LinuxRig(config) as rig: serial_for_url(rig.url)``: the linux board (the controller
    under CPython, ``firmware/main.py``) on the devices' emulator through pseudo-terminals.
    ``config``: :func:`microcmm.board.sim_config` with ``devices="zaber-ild"`` (its ``time_scale``
    runs both). ``board=False``: the emulator only, ``board_config`` the settings a linux board needs."""

    def __init__(self, config: dict, board: bool = True):
        if not config.get("devices"):
            raise BoardError("the linux rig needs devices: sim_config(..., devices='zaber-ild')")
        self.config = dict(config)
        self.port = free_port()
        self.folder = Path(tempfile.mkdtemp(prefix="microcmm-linux-"))
        self.procs: list[subprocess.Popen] = []
        self.with_board = board

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def __enter__(self) -> LinuxRig:
        try:
            if self.with_board:
                self._start()
            else:
                self.board_config = self.start_devices()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _start(self) -> None:
        self.board_config = self.start_devices()
        (self.folder / "board.json").write_text(json.dumps(self.board_config))
        with open(self.folder / "board.log", "wb") as blog:
            self.procs.append(subprocess.Popen([sys.executable, str(FIRMWARE / "main.py")], cwd=self.folder,
                                               stdin=subprocess.DEVNULL, stdout=blog, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), timeout=1):
                return  # listening (the board takes this probe as a host that came and went)
            if self.procs[-1].poll() is not None:
                break
            time.sleep(0.1)
        raise BoardError(f"the linux board did not start: {(self.folder / 'board.log').read_text()[-2000:]}")

    def start_devices(self) -> dict:
        """Start the devices' emulator only; the linux board's settings (board.json) for its ptys."""
        self.config["temperature_dir"] = str(self.folder)
        (self.folder / "sim.json").write_text(json.dumps(self.config))
        log = open(self.folder / "devices.log", "wb")  # noqa: SIM115 - the process keeps it
        emu = subprocess.Popen([sys.executable, "-m", "microcmm.board.pty_devices", str(self.folder / "sim.json")],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log)
        self.procs.append(emu)
        ports = json.loads(emu.stdout.readline() or b"null")
        if not ports:
            raise BoardError(f"the devices' emulator did not start: {(self.folder / 'devices.log').read_text()}")
        self.truth_port = ports["truth_port"]
        c = self.config
        return {"board": "linux", "host_port": self.port, "zaber": ports["zaber"], "lasers": ports["lasers"],
                "trigger": {"port": ports["trigger"], "line": "byte"}, "machine": c["machine"],
                "laser": c["laser"], "time_scale": c.get("time_scale", 1.0),
                "zaber_baud": c["devices"].get("zaber_baud", zaber.BAUD),
                "ild_baud": c["devices"].get("ild_baud", ild.BAUD),
                "temperatures": [str(self.folder / f"t{k}") for k in range(len(c["thermal"]["sensors"]))]}

    def truth(self, command: str = "truth") -> dict:
        """The plant's ground truth (as :meth:`VirtualBoard.truth`, device faults included)."""
        return ask_truth(self.truth_port, command)

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                with contextlib.suppress(OSError, ValueError):
                    if p.stdin:
                        p.stdin.close()
                p.terminate()
                try:
                    p.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    p.kill()
        shutil.rmtree(self.folder, ignore_errors=True)


if __name__ == "__main__":
    serve(json.loads(Path(sys.argv[1]).read_text()))
