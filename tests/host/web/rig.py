"""The web rig: ``microcmm web`` as a user starts it, beside a virtual board and its daemon, and a
WebSocket client that speaks the page's protocol."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from websockets.sync.client import connect


def spawn_web(zenoh_port: int, out_dir, *extra, host: str = "127.0.0.1") -> tuple[subprocess.Popen, str]:
    """``microcmm web`` on a free port of ``host``, once it printed its address."""
    p = subprocess.Popen([sys.executable, "-m", "microcmm", "web", "--connect", f"tcp/127.0.0.1:{zenoh_port}",
                          "--bind", f"{host}:0", "--out", str(out_dir), *extra], stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert line, f"microcmm web exited with {p.wait()} before listening"
    return p, json.loads(line)["web"]


class Page:
    """A WebSocket client as the page is one: ``ask(cmd, args)`` waits for its reply; every other
    message is kept in ``seen`` (oldest first) for ``wait_for``."""

    def __init__(self, url: str, token: str | None = None):
        ws_url = url.replace("http://", "ws://") + "ws" + (f"?token={token}" if token else "")
        self.ws = connect(ws_url, max_size=None, open_timeout=10).__enter__()
        self.seen: list[dict] = []
        self.n = 0
        self.closed = None

    def _pull(self, timeout: float) -> bool:
        try:
            text = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        self.seen.extend(json.loads(text)["batch"])
        return True

    def ask(self, cmd: str, args: dict | None = None, machine: str | None = "lab-1", raw: str | None = None,
            timeout: float = 15.0) -> dict:
        self.n += 1
        self.ws.send(raw if raw is not None else json.dumps({"req": self.n, "cmd": cmd, "machine": machine,
                                                             "args": args or {}}))
        return self.wait_for(lambda m: m["t"] == "reply" and m.get("req") == (None if raw is not None else self.n),
                             timeout, f"the reply to {cmd}")

    def wait_for(self, pred, timeout: float = 30.0, what: str = "a message") -> dict:
        deadline = time.monotonic() + timeout
        k = 0
        while True:
            for msg in self.seen[k:]:
                k += 1
                if pred(msg):
                    self.seen.remove(msg)
                    return msg
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {what} within {timeout:g} s; last messages: "
                                     f"{[m.get('t') for m in self.seen[-10:]]}")
            self._pull(min(left, 0.5))

    def latest(self, kind: str, timeout: float = 5.0) -> dict:
        """The newest ``kind`` message after draining what has arrived (a fresh one if none)."""
        while self._pull(0.05):
            pass
        for msg in reversed(self.seen):
            if msg["t"] == kind:
                return msg
        return self.wait_for(lambda m: m["t"] == kind, timeout, kind)

    def action_end(self, n: int, timeout: float = 60.0) -> dict:
        """The final events/action report of action ``n``."""
        e = self.wait_for(lambda m: m["t"] == "event" and m["kind"] == "action" and m["data"].get("action") == n
                          and m["data"]["state"] in ("done", "failed"), timeout, f"the end of action {n}")
        return e["data"]

    def close(self) -> None:
        self.ws.close()
