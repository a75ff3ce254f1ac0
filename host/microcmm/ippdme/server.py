"""The TCP shell of the I++ DME server: one client at a time, the core does the protocol.

Per client, three parties share one lock around the core: the socket reader (bytes in), the
job runner (machine actions, which take seconds, run outside the lock) and the telemetry
callback (OnMoveReportE). Whatever the core has to send is written under the lock, so lines go
out in the order the core made them. A second client while one is connected gets one
``E0000 ! Error(3, 0008, …)`` line and is closed; when the client goes, a running move is
stopped and the server listens again (§9.3).
"""

from __future__ import annotations

import socket
import threading
import time

from . import grammar
from .core import Core
from .errors import IppError
from .grammar import Response

DEFAULT_PORT = 1294


class Server:
    def __init__(self, core: Core, backend, host: str = "127.0.0.1", port: int = DEFAULT_PORT, say=None):
        self.core, self.backend, self.say = core, backend, say or (lambda text: None)
        self.lock = threading.Lock()
        self.wake = threading.Condition(self.lock)
        self.conn: socket.socket | None = None
        self.listener = socket.create_server((host, port), reuse_port=False)
        self.address = self.listener.getsockname()[:2]
        backend.watch(self._on_state, self._on_fault)

    # ------------------------------------------------------------ accept
    def serve(self, stop: threading.Event) -> None:
        """Accept clients until ``stop``; each is served by its own threads."""
        self.listener.settimeout(0.2)
        runner = threading.Thread(target=self._run_jobs, args=(stop,), daemon=True, name="ipp-jobs")
        runner.start()
        try:
            while not stop.is_set():
                try:
                    conn, peer = self.listener.accept()
                except TimeoutError:
                    continue
                self._let_closed_client_go()
                with self.lock:
                    busy = self.conn is not None
                    if not busy:
                        self.conn = conn
                        self.core.connection_made()
                        self.core.homed = self.backend.homed()
                if busy:
                    self._refuse(conn, peer)
                    continue
                self.say(f"client {peer[0]}:{peer[1]} connected")
                threading.Thread(target=self._read, args=(conn, peer, stop), daemon=True, name="ipp-read").start()
        finally:
            self.listener.close()
            with self.wake:
                self.wake.notify_all()

    def _let_closed_client_go(self, wait_s: float = 1.0) -> None:
        """A client that closed its end just before the next one connected is gone, though its reader
        (which polls every 0.2 s) has not said so yet: wait for it, so the next is not refused."""
        old = self.conn
        if old is None:
            return
        try:
            closed = old.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            closed = False  # open, nothing to read: a live client
        except OSError:
            closed = True
        deadline = time.monotonic() + wait_s
        while closed and self.conn is old and time.monotonic() < deadline:
            time.sleep(0.01)

    def _refuse(self, conn: socket.socket, peer) -> None:
        self.say(f"client {peer[0]}:{peer[1]} refused: another client is connected")
        err = IppError(8, "Connect", "another client is connected: one client at a time")
        line = grammar.format_response(Response("E0000", "!", (err.error(),)))
        try:
            conn.sendall(line.encode("ascii") + b"\r\n")
        except OSError:
            pass
        conn.close()

    # ------------------------------------------------------------ one client
    def _read(self, conn: socket.socket, peer, stop: threading.Event) -> None:
        conn.settimeout(0.2)
        try:
            while not stop.is_set():
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    break
                with self.wake:
                    self.core.receive(data)
                    self._flush()
                    self.wake.notify_all()
        except OSError:
            pass
        finally:
            with self.wake:
                self.core.connection_lost()
                self.conn = None
                stop_now = self.core.take_stop()
            if stop_now:
                self.backend.stop()
            conn.close()
            self.say(f"client {peer[0]}:{peer[1]} gone" + (": the machine was stopped" if stop_now else ""))

    def _flush(self) -> None:
        """Send what the core has to say (under the lock); stop the machine if it asked."""
        data = self.core.data_to_send()
        if data and self.conn is not None:
            try:
                self.conn.sendall(data)
            except OSError:
                pass  # the reader sees the closed socket and cleans up
        if self.core.take_stop():
            threading.Thread(target=self.backend.stop, daemon=True).start()

    def _run_jobs(self, stop: threading.Event) -> None:
        while not stop.is_set():
            with self.wake:
                job = self.core.next_job()
                if job is None:
                    self.wake.wait(0.2)
                    continue
            try:
                result, err = self.backend.run(job), None
            except IppError as exc:
                result, err = None, exc
            except Exception as exc:  # noqa: BLE001 - any bug of one job is that job's error, not the server's end
                result, err = None, IppError(511, job.method, f"{type(exc).__name__}: {exc}")
            if err is not None:
                self.say(f"{job.tag} {job.method}: {err}")
            with self.wake:
                if err is None:
                    self.core.job_done(job, result)
                else:
                    self.core.job_failed(job, err)
                self._flush()

    # ------------------------------------------------------------ the machine's side
    def _on_state(self, tip_mm, homed: bool, now_s: float) -> None:
        with self.lock:
            if self.conn is not None:
                self.core.moved(tip_mm, now_s, homed)
                self._flush()

    def _on_fault(self, err: IppError) -> None:
        with self.lock:
            told = self.conn is not None and self.core.session
            if told:
                self.core.unsolicited(err)
                self._flush()
        self.say(f"E0000 {err}" + ("" if told else " (no session: not sent)"))
