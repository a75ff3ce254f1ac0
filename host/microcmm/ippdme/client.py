"""A small I++ DME client: send commands one transaction at a time, collect every response line.

``microcmm ipp FILE.prg`` replays a NIST command file through it and writes what the server said
as a ``.res`` file. Each line that comes back is checked against the grammar (``grammar``); a
line that breaks it is kept and named in ``faults``.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field

from ..errors import MicroCMMError
from . import grammar
from .grammar import Response, SyntaxFault


class ClientError(MicroCMMError, RuntimeError):
    """No server there, not an I++ one, a transaction not completed in time, or the connection closed."""


# an I++ server acknowledges any line at once (its '&' or an error): one that has said nothing in this
# long, or whose first words are not I++, is not an I++ server (a web server, a daemon's zenoh port)
FIRST_REPLY_S = 10.0


@dataclass
class Exchange:
    command: str
    lines: list[str] = field(default_factory=list)  # every line received while it ran, in order
    seconds: float = 0.0


class Client:
    def __init__(self, host: str = "127.0.0.1", port: int = 1294, timeout_s: float = 120.0,
                 first_reply_s: float = FIRST_REPLY_S):
        try:
            self.sock = socket.create_connection((host, port), timeout=10)
        except OSError as exc:
            raise ClientError(f"cannot connect to the I++ server at {host}:{port}: {exc.strerror or exc}") from None
        self.address, self.timeout, self.first_reply_s = f"{host}:{port}", timeout_s, first_reply_s
        self.heard = False  # a line of the I++ grammar has come from this server
        self.buf = b""
        self.faults: list[tuple[str, str]] = []  # (line, why) of replies that break the grammar
        self._left: list[str] = []  # lines read with a transaction's end, not yet handed out

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def lines(self, wait_s: float) -> list[str]:
        """Response lines that arrive within ``wait_s`` (at least one read), after any a transaction's
        end left unread (lines that came in the same read as its ``%``)."""
        if self._left:
            out, self._left = self._left, []
            return out
        self.sock.settimeout(max(wait_s, 0.001))
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            data = None
        if data == b"":
            raise ClientError("the server closed the connection")
        self.buf += data or b""
        *done, self.buf = self.buf.split(b"\r\n")
        return [d.decode("ascii", errors="replace") for d in done]

    def parse(self, line: str) -> Response | None:
        try:
            return grammar.parse_response(line)
        except SyntaxFault as exc:
            self.faults.append((line, str(exc)))
            return None

    def transact(self, command: str) -> Exchange:
        """Send one command line; return once its ``%`` (or, for a refused tag, its E0000 error) came."""
        ex, t0 = Exchange(command), time.monotonic()
        self.sock.sendall(command.encode("ascii", errors="replace") + b"\r\n")
        tag = command[:5]
        while True:
            left = t0 + self.timeout - time.monotonic()
            if left <= 0:
                raise ClientError(f"{command!r}: no '%' within {self.timeout:g} s")
            if not self.heard and time.monotonic() - t0 > self.first_reply_s:
                raise ClientError(f"{self.address} said nothing to {command!r} in {self.first_reply_s:g} s: is it "
                                  "an I++ DME server?")
            batch = self.lines(min(left, 0.5))
            for k, line in enumerate(batch):
                ex.lines.append(line)
                r = self.parse(line)
                if r is None and not self.heard:
                    raise ClientError(f"{self.address} answered {line[:60]!r}, which is not I++ DME: is it an I++ "
                                      "server?")
                self.heard = self.heard or r is not None
                done = r is not None and r.tag == tag and r.kind == "%"
                # a line the server could not tag: no transaction
                done = done or (r is not None and r.tag == "E0000" and r.kind == "!" and r.items[0].code in (1, 2, 7, 8)
                                and not any(x.startswith(tag + " ") for x in ex.lines))
                if done:
                    self._left = batch[k + 1:]  # what came with it (an event, the next reply) is the next read's
                    ex.seconds = time.monotonic() - t0
                    return ex

    def replay(self, commands, linger_s: float = 0.3) -> list[Exchange]:
        """Each command in turn, waiting for its transaction; late lines (daemons) join the last."""
        out = [self.transact(c) for c in commands]
        if out:
            out[-1].lines += self.lines(linger_s)
        return out
