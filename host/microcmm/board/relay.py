"""A fault-injecting TCP relay between a host and a board: the link as a bad cable makes it.

``FaultyRelay(board_url)`` listens on its own ``socket://127.0.0.1:PORT``; every byte either
way passes through, except that each byte is dropped with probability ``drop`` and flipped
(one bit) with probability ``corrupt``; ``cut()`` closes the current connection (the cable
pulled: the board keeps running). For tests and for trying a host against a bad link.
"""

from __future__ import annotations

import random
import select
import socket
import threading

from .virtual import free_port


class FaultyRelay:
    def __init__(self, board_url: str, drop: float = 0.0, corrupt: float = 0.0, seed: int = 1, port: int = 0):
        host, _, port_s = board_url.removeprefix("socket://").rpartition(":")
        self.target = (host, int(port_s))
        self.drop, self.corrupt = drop, corrupt
        self.rng = random.Random(seed)
        self.port = port or free_port()
        self.server = socket.create_server(("127.0.0.1", self.port))
        self.stats = {"bytes": 0, "dropped": 0, "corrupted": 0, "connections": 0, "cuts": 0}
        self._stop = threading.Event()
        self._cut = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def start(self) -> FaultyRelay:
        self._thread.start()
        return self

    def cut(self) -> None:
        """Close the current connection; the next client is relayed again."""
        self._cut.set()

    def _mangle(self, data: bytes) -> bytes:
        out = bytearray()
        for b in data:
            r = self.rng.random()
            if r < self.drop:
                self.stats["dropped"] += 1
                continue
            if r < self.drop + self.corrupt:
                b ^= 1 << self.rng.randrange(8)
                self.stats["corrupted"] += 1
            out.append(b)
        self.stats["bytes"] += len(data)
        return bytes(out)

    def _serve(self) -> None:
        self.server.settimeout(0.1)
        while not self._stop.is_set():
            try:
                client, _ = self.server.accept()
            except OSError:
                continue
            self.stats["connections"] += 1
            try:
                board = socket.create_connection(self.target, timeout=2)
            except OSError:
                client.close()
                continue
            for s in (client, board):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._pump(client, board)
            client.close()
            board.close()

    def _pump(self, client, board) -> None:
        peer = {client: board, board: client}
        self._cut.clear()
        while not self._stop.is_set():
            if self._cut.is_set():
                self.stats["cuts"] += 1
                return
            r, _, _ = select.select([client, board], [], [], 0.05)
            for s in r:
                try:
                    data = s.recv(65536)
                except OSError:
                    return
                if not data:
                    return
                try:
                    peer[s].sendall(self._mangle(data))
                except OSError:
                    return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.server.close()

    def __enter__(self) -> FaultyRelay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
