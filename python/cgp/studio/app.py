"""The studio's web app (Starlette): the page's static files and one WebSocket per page.

Each WebSocket connection owns one StudioSession (one cgp.EditSession); it is dropped when the page closes.
Requests are handled one at a time per page, on the page's own worker thread (always the same one, so
libcgp's OpenMP threads are made once per page), so a long "learn and apply" never blocks other pages; its
progress messages are sent while it runs. A malformed or failing request gets an error reply
naming the problem; the connection stays open.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from .protocol import pack
from .session import Folders, StudioSession

STATIC = Path(__file__).with_name("static")
MAX_MESSAGE = 1 << 20  # bytes of one request
log = logging.getLogger("cgp.studio")


class Registry:
    """The live sessions, by connection (for the health endpoint and the tests)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.sessions: dict[int, StudioSession] = {}

    def add(self, key: int, s: StudioSession):
        with self._lock:
            self.sessions[key] = s

    def remove(self, key: int):
        with self._lock:
            self.sessions.pop(key, None)

    def __len__(self):
        with self._lock:
            return len(self.sessions)


def _local_origin(headers, hosts) -> bool:
    """The request comes to one of our host names (no DNS rebinding) and, from a browser, from our own page:
    another site open in the user's browser may not drive the studio (WebSockets are not covered by CORS)."""
    host = headers.get("host", "")
    hostname = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
    if hostname not in hosts:
        return False
    origin = headers.get("origin")
    return origin is None or urlsplit(origin).netloc == host


def create_app(make_sequence, folders, name: str = "sequence", hosts=("127.0.0.1", "localhost")) -> Starlette:
    """make_sequence(): the cgp.Sequence a new page opens (called once; shared read-only by the pages).
    folders: the folders files may be read from and written to. hosts: the host names the server answers to
    (requests with another Host header, or WebSockets opened from another origin, are refused)."""
    folders = Folders(folders)
    hosts = set(hosts)
    registry = Registry()
    lock = threading.Lock()
    cache = {}

    def sequence():
        with lock:
            if "seq" not in cache:
                cache["seq"] = make_sequence()
            return cache["seq"]

    async def index(request):
        if not _local_origin(request.headers, hosts):
            return PlainTextResponse("forbidden host", status_code=403)
        page = STATIC / "index.html"
        if not page.is_file():
            return PlainTextResponse("the studio page is not built: run `make setup` (npm ci && npm run build in "
                                     "web/)", status_code=500)
        return FileResponse(page, headers={"Cache-Control": "no-store"})

    async def health(request):
        if not _local_origin(request.headers, hosts):
            return PlainTextResponse("forbidden host", status_code=403)
        return JSONResponse({"sessions": len(registry)})

    async def ws_endpoint(ws: WebSocket):
        if not _local_origin(ws.headers, hosts):
            await ws.close(code=1008)  # before accept: the handshake is refused (HTTP 403)
            return
        await ws.accept()
        key = id(ws)
        loop = asyncio.get_running_loop()
        worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cgp-studio-page")
        try:
            session = await loop.run_in_executor(worker, StudioSession, sequence(), folders, name)
        except Exception as e:  # noqa: BLE001 - reported to the page
            worker.shutdown(wait=False)
            await ws.send_bytes(pack({"id": None, "error": f"cannot open the sequence: {e}"}))
            await ws.close()
            return
        registry.add(key, session)
        try:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                text = msg.get("text")
                rid = None
                try:
                    if text is None:
                        raise ValueError("requests must be JSON text messages")
                    if len(text) > MAX_MESSAGE:
                        raise ValueError(f"request too large ({len(text)} bytes)")
                    try:
                        req = json.loads(text)
                    except json.JSONDecodeError as e:
                        raise ValueError(f"malformed JSON: {e}") from None
                    if not isinstance(req, dict):
                        raise ValueError("a request must be a JSON object {id, op, ...}")
                    rid = req.get("id")

                    def progress(stage, fraction, rid=rid):
                        asyncio.run_coroutine_threadsafe(
                            ws.send_bytes(pack({"id": rid, "progress": {"stage": stage, "fraction": fraction}})),
                            loop)

                    header, bufs = await loop.run_in_executor(worker, session.handle, req, progress)
                    header["id"] = rid
                    await ws.send_bytes(pack(header, bufs))
                except WebSocketDisconnect:
                    break
                except Exception as e:  # noqa: BLE001 - every failure becomes an error reply
                    if not await _send_error(ws, rid, e):
                        break
        except WebSocketDisconnect:
            pass
        finally:
            registry.remove(key)
            worker.shutdown(wait=False)

    routes = [Route("/", index), Route("/api/health", health), WebSocketRoute("/ws", ws_endpoint)]
    if STATIC.is_dir():
        routes.append(Mount("/static", StaticFiles(directory=STATIC), name="static"))
    app = Starlette(routes=routes)
    app.state.registry = registry
    app.state.folders = folders
    return app


async def _send_error(ws, rid, e: Exception) -> bool:
    kind = type(e).__name__
    message = str(e).splitlines()[0] if str(e) else kind
    if not isinstance(e, (ValueError, TypeError, PermissionError, OSError, KeyError)) and \
            not type(e).__module__.startswith("cgp"):
        log.exception("studio request failed")
    try:
        await ws.send_bytes(pack({"id": rid, "error": message, "kind": kind}))
        return True
    except Exception:  # noqa: BLE001 - the page has gone
        return False
