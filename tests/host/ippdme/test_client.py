"""The I++ client (``microcmm ipp FILE --server``) against servers that are not I++: it says so within
seconds instead of waiting out its transaction timeout with no output."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from microcmm.cli import main
from microcmm.ippdme.client import Client, ClientError


def listener(answer: bytes | None):
    """A TCP server on a free loopback port that accepts one client and sends ``answer`` (or nothing)."""
    srv = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        conn, _ = srv.accept()
        held.append(conn)
        if answer is not None:
            conn.recv(1024)
            conn.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    return srv, held


def test_a_silent_server_is_named_within_the_first_reply_limit():
    srv, held = listener(None)
    t0 = time.monotonic()
    with pytest.raises(ClientError, match="said nothing to '00001 StartSession\\(\\)' in 1 s: is it an I\\+\\+"):
        with Client(*srv.getsockname()[:2], timeout_s=120.0, first_reply_s=1.0) as c:
            c.transact("00001 StartSession()")
    assert time.monotonic() - t0 < 5.0
    srv.close()


def test_a_server_that_speaks_something_else_is_named_at_once(capsys, tmp_path):
    srv, held = listener(b"HTTP/1.1 400 Bad Request\r\n\r\n")
    prg = tmp_path / "s.prg"
    prg.write_text("00001 StartSession()\n00002 EndSession()\n")
    host, port = srv.getsockname()[:2]
    t0 = time.monotonic()
    assert main(["ipp", str(prg), "--server", f"{host}:{port}"]) == 2
    assert time.monotonic() - t0 < 5.0
    err = capsys.readouterr().err
    assert "answered 'HTTP/1.1 400 Bad Request', which is not I++ DME" in err, err
    srv.close()


def test_no_server_at_all_is_one_line(capsys, tmp_path):
    prg = tmp_path / "s.prg"
    prg.write_text("00001 StartSession()\n")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["ipp", str(prg), "--server", f"127.0.0.1:{port}"]) == 2
    assert "cannot connect to the I++ server at 127.0.0.1:" in capsys.readouterr().err
