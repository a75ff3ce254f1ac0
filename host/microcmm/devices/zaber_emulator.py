"""A Zaber T-LSR chain emulator on a TCP port (``socket://127.0.0.1:PORT``), for commissioning
without the hardware: the firmware's chain emulator (``cmmfw.devices.zaber.Chain``) run in real
time under CPython, one client at a time."""

from __future__ import annotations

import socket
import threading
import time

from cmmfw.devices import zaber as z

TICK_S = 0.001


def chain_for(machine, power_up_mm=(0.0, 0.0, 0.0), stages: int = 3) -> z.Chain:
    """Stages as the machine file has them: the travel, top speed and acceleration (microsteps),
    standing ``power_up_mm`` above their home sensors."""
    mo = machine.motor
    counts = int((mo.travel_max - mo.travel_min) / mo.microstep)
    return z.Chain([z.Stage(0, counts, int(mo.max_speed / mo.microstep), int(mo.max_accel / mo.microstep),
                            home_at=-power_up_mm[k] / mo.microstep) for k in range(stages)])


class Emulator:
    """``with Emulator(chain) as e: e.url``."""

    def __init__(self, chain: z.Chain, port: int = 0):
        self.chain = chain
        self.server = socket.create_server(("127.0.0.1", port))
        self.port = self.server.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def __enter__(self) -> Emulator:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.server.close()

    def _serve(self) -> None:
        self.server.settimeout(0.1)
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except TimeoutError:
                continue
            with client:
                self._talk(client)

    def _talk(self, client: socket.socket) -> None:
        client.setblocking(False)
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(TICK_S)
            now = time.monotonic()
            out = self.chain.advance(now - last)
            last = now
            try:
                data = client.recv(4096)
                if not data:
                    return
            except BlockingIOError:
                data = b""
            except OSError:
                return
            out += self.chain.receive(data, int(now * 1e6))
            if out:
                client.sendall(out)
