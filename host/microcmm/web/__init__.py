"""The operator's web UI: a browser page served by the host, a client of the daemons over zenoh.

- ``hub``: the zenoh side (every machine's tokens, telemetry, events, points; their clients);
- ``commands``: what a page may ask, checked before anything reaches a daemon (the IPKM verdict);
- ``runs``: measurement programs run from the page, their progress, results and reports;
- ``tokens``: the operator's and the watcher's tokens;
- ``app``: the ASGI app (Starlette): the page, its WebSocket, exports, reports;
- ``static/``: the page itself (HTML, CSS, JavaScript written here; plotly.js from its package).

``serve(machine, zenoh_cfg, host, port, tokens, out_dir, stop)`` runs it with uvicorn.
"""

from __future__ import annotations

import threading


def serve(machine, zenoh_cfg, host: str = "127.0.0.1", port: int = 8080, tokens=None, out_dir="out/web",
          stop: threading.Event | None = None, ready=None, waiting=None) -> None:
    """Serve the UI on ``host:port`` until ``stop`` is set; ``ready((host, port))`` once listening.
    The port is bound first; zenoh is waited for (``waiting(exc)`` once) for as long as it takes:
    a web server may start before the router or the daemon it connects to."""
    import asyncio
    import socket

    import uvicorn

    from ..daemon import open_session
    from ..daemon.session import NoZenoh
    from ..errors import MicroCMMError
    from .app import create_app
    from .hub import Hub
    from .runs import Runs
    from .tokens import Tokens

    stop = stop or threading.Event()
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:  # bound here, not by uvicorn: a port in use is a clear error, not a logged exit
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise MicroCMMError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    try:
        session = open_session(zenoh_cfg, None, stop, waiting)
    except NoZenoh:
        sock.close()
        if stop.is_set():
            return  # stopped while waiting: nothing was served, nothing to say
        raise
    with sock, session:
        hub = Hub(session, machine)
        app = create_app(hub, Runs(hub, out_dir), tokens or Tokens(None), out_dir)
        server = uvicorn.Server(uvicorn.Config(app, log_level="warning", ws_max_size=4 * 1024 * 1024,
                                               lifespan="off"))

        async def main():
            task = asyncio.create_task(server.serve(sockets=[sock]))
            while not server.started and not task.done():
                await asyncio.sleep(0.05)
            if ready is not None and server.started:
                ready(sock.getsockname()[:2])
            while not stop.is_set() and not task.done():
                await asyncio.sleep(0.1)
            server.should_exit = True
            await task

        try:
            asyncio.run(main())
        finally:
            for pool in app.state.pools:
                pool.shutdown(wait=False, cancel_futures=True)
            hub.close()
