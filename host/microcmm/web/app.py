"""The ASGI app: the page, its WebSocket, exports and reports (Starlette, served by uvicorn).

Starlette and uvicorn because the page needs one long-lived WebSocket per browser beside plain
HTTP, on asyncio, with no framework of its own to learn: routes are functions. The WebSocket
(``/ws?token=…``) carries everything live, as JSON: the server sends ``{"batch": [msg, ...]}``
at most ``1 / FRAME_S`` times a second per page (what a screen can show), with the latest
``state``, ``where``, ``stats`` and ``machines`` message of each machine coalesced and every
other message (points, events, replies, progress) in order and never dropped; a page that cannot
keep up with those is closed (``4429``) and reconnects from a fresh snapshot. The page sends
commands (``commands``). HTTP: ``/`` (the page), ``/static/*`` (its JavaScript and CSS, written
here), ``/vendor/plotly.min.js`` (from the installed plotly package), ``/api/machines``,
``/export/<machine>/points.csv`` and ``/reports/<machine>/<run>/<file>``; each data route needs
the token as the WebSocket does (``?token=`` or ``Authorization: Bearer``).
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import math
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from importlib import resources
from pathlib import Path

from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import __version__, programs
from . import commands
from .tokens import Tokens

FRAME_S = 1 / 30
MAX_PENDING = 20_000  # messages waiting for one page (points, events): past this the page is too slow
COALESCED = ("state", "where", "stats", "machines")


class Page:
    """One connected page: what waits to be sent to it, filled from any thread."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.lock = threading.Lock()
        self.pending: deque = deque()
        self.latest: dict = {}
        self.wake = asyncio.Event()
        self.armed = False
        self.overflow = False

    def offer(self, msg: dict) -> None:
        with self.lock:
            if msg["t"] in COALESCED:
                self.latest[(msg["t"], msg.get("machine"))] = msg
            elif len(self.pending) < MAX_PENDING:
                self.pending.append(msg)
            else:
                self.overflow = True
            if self.armed:
                return
            self.armed = True
        self.loop.call_soon_threadsafe(self.wake.set)

    def take(self) -> list[dict]:
        with self.lock:
            batch = list(self.pending) + list(self.latest.values())
            self.pending.clear()
            self.latest.clear()
            self.armed = False
        return batch



def finite(obj):
    """``obj`` with every non-finite float as None: JSON has no Infinity or NaN, and a page's
    JSON.parse refuses the whole message over one (a 1e308 destination overflowed to inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def page_json(obj) -> str:
    """The text a page is sent: strict JSON (non-finite numbers as null)."""
    return json.dumps(finite(obj), allow_nan=False)

def create_app(hub, runs, tokens: Tokens, out_dir) -> Starlette:
    """The app for ``hub`` (the zenoh side), ``runs`` (programs) and ``tokens`` (who may do what)."""
    out_dir = Path(out_dir)
    static = resources.files("microcmm.web") / "static"
    stop_pool = ThreadPoolExecutor(4, "web-stop")  # a stop never queues behind a slow command
    pool = ThreadPoolExecutor(8, "web-cmd")

    def role_of(request) -> str | None:
        token = request.query_params.get("token") or request.headers.get("authorization", "").removeprefix("Bearer ")
        return tokens.role(token)

    def denied() -> Response:
        return PlainTextResponse("this server needs a token: open the address it printed (…/?token=…)", 401)

    async def page(request):
        return FileResponse(str(static / "index.html"), headers={"Cache-Control": "no-store"})

    async def plotly_js(request):
        import plotly

        return FileResponse(str(Path(plotly.__file__).parent / "package_data" / "plotly.min.js"),
                            media_type="text/javascript")

    async def machines(request):
        if role_of(request) is None:
            return denied()
        return JSONResponse(hub.machines_msg()["machines"])

    async def points_csv(request):
        if role_of(request) is None:
            return denied()
        mid = request.path_params["machine"]
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["id", "time_s", "x_mm", "y_mm", "z_mm", "sigma_x_um", "sigma_y_um", "sigma_z_um", "feature",
                    "program", "estimator"])
        for p in hub.points_of(mid):
            w.writerow([p["id"], p.get("time_s"), *p["point_mm"], *p["sigma_um"], p.get("feature", ""),
                        p.get("program", ""), p.get("estimator", "")])
        return Response(buf.getvalue(), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{mid}-points.csv"'})

    async def report_file(request):
        if role_of(request) is None:
            return denied()
        p = request.path_params
        base = (out_dir / p["machine"] / p["run"]).resolve()
        path = (base / p["file"]).resolve()
        inside = base.parent.parent == out_dir.resolve() and path.parent == base
        if not p["run"].isdigit() or not inside or not path.is_file():
            return PlainTextResponse(f"no report file {p['machine']}/{p['run']}/{p['file']}", 404)
        return FileResponse(str(path))

    async def ws_endpoint(ws: WebSocket):
        await ws.accept()
        role = tokens.role(ws.query_params.get("token"))
        if role is None:
            await ws.send_text(page_json({"batch": [{"t": "denied", "error": "this server needs a token: open "
                                                      "the address it printed (…/?token=…)"}]}))
            await ws.close(4401)
            return
        loop = asyncio.get_running_loop()
        p = Page(loop)
        first = hub.listen(p.offer)
        hello = {"t": "hello", "role": role, "version": __version__, "machine_file": hub.machine.name,
                 "machine_sha256": hub.machine.sha256, "programs": list(programs.NAMES),
                 "envelope_mm": [hub.machine.envelope_centre.tolist(), float(hub.machine.envelope_size / 2)],
                 "motor": {"travel_min": hub.machine.motor.travel_min, "travel_max": hub.machine.motor.travel_max}}
        await ws.send_text(page_json({"batch": [hello, *first]}))
        pump = asyncio.create_task(_pump(ws, p))
        running: set[asyncio.Task] = set()  # held here: the loop keeps only weak references to tasks
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                if msg.get("text") is None:
                    p.offer({"t": "reply", "req": None, "error": "a command is a JSON text message, not binary",
                             "code": "bad_json"})
                    continue
                task = asyncio.create_task(_command(p, msg["text"], role))
                running.add(task)
                task.add_done_callback(running.discard)
        except WebSocketDisconnect:
            pass
        finally:
            hub.unlisten(p.offer)
            pump.cancel()

    async def _pump(ws: WebSocket, p: Page):
        try:
            while True:
                await p.wake.wait()
                p.wake.clear()
                if p.overflow:
                    await ws.close(4429, "too slow: reconnect for a fresh snapshot")
                    return
                batch = p.take()
                if batch:
                    await ws.send_text(page_json({"batch": batch}))
                await asyncio.sleep(FRAME_S)
        except (WebSocketDisconnect, RuntimeError):
            return  # the page went while a batch was on its way: the receive loop ends it

    async def _command(p: Page, text: str, role: str):
        req = None
        try:
            msg = commands.parse(text)
            req = msg.get("req")
            executor = stop_pool if msg["cmd"] == "stop" else pool
            body = await asyncio.get_running_loop().run_in_executor(executor, commands.run, hub, runs, msg, role)
        except Exception as exc:  # noqa: BLE001 - every refusal goes back to the page that asked, with its reason
            body = commands.error_reply(exc)
        p.offer({"t": "reply", "req": req, **body})

    routes = [Route("/", page), Route("/favicon.ico", lambda request: Response(status_code=204)),
              Route("/vendor/plotly.min.js", plotly_js), Route("/api/machines", machines),
              Route("/export/{machine}/points.csv", points_csv),
              Route("/reports/{machine}/{run}/{file}", report_file), WebSocketRoute("/ws", ws_endpoint),
              Mount("/static", StaticFiles(directory=str(static)), name="static")]
    app = Starlette(routes=routes)
    app.state.pools = (stop_pool, pool)
    return app
