"""The studio's web app (Starlette): the page's static files and one WebSocket per page.

Each WebSocket connection owns one StudioSession (one cgp.EditSession); it is dropped when the page closes.
Requests are handled one at a time per page, on the page's own worker thread (always the same one, so
libcgp's OpenMP threads are made once per page), so a long "learn and apply" never blocks other pages; its
progress messages are sent while it runs. A malformed or failing request gets an error reply
naming the problem; the connection stays open.

The page's messages are read while a request runs, so a page that closes is noticed at once: its session
leaves the registry (the health endpoint), its queued requests are dropped, and the running one is cancelled
at its next progress report (cgp.errors.CancelledError), which the C editor asks for between blocks of 256
frames while it applies a style (cgp_editor_set_progress), so even a long take stops within a block. Page workers are daemon threads: a request that never returns cannot keep the
server process alive once it is told to stop (SIGTERM, Ctrl-C).
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import threading
from concurrent.futures import Future
from pathlib import Path
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from .. import _json
from ..errors import CancelledError
from .protocol import pack
from .session import Folders, StudioSession

STATIC = Path(__file__).with_name("static")
MAX_MESSAGE = 1 << 20  # bytes of one request
MAX_PENDING = 64       # requests read ahead while one runs; past it the page waits (TCP back-pressure)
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


class PageWorker:
    """One daemon thread running a page's calls in order (always the same thread, so libcgp's OpenMP threads
    are made once per page). Unlike a ThreadPoolExecutor's, the thread is not joined at interpreter exit, so
    a call that never returns cannot keep the server from stopping."""

    def __init__(self):
        self._calls = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="cgp-studio-page", daemon=True)
        self._thread.start()

    def submit(self, fn, *args) -> Future:
        f = Future()
        self._calls.put((f, fn, args))
        return f

    def shutdown(self) -> None:
        """Stop after the calls already submitted (a pending one is cancelled if not started)."""
        self._calls.put(None)

    def _run(self):
        while True:
            call = self._calls.get()
            if call is None:
                return
            f, fn, args = call
            if not f.set_running_or_notify_cancel():
                continue
            try:
                f.set_result(fn(*args))
            except BaseException as e:  # noqa: BLE001 - handed to the awaiting coroutine
                f.set_exception(e)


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
        worker = PageWorker()
        try:
            session = await asyncio.wrap_future(worker.submit(StudioSession, sequence(), folders, name))
        except Exception as e:  # noqa: BLE001 - reported to the page
            worker.shutdown()
            await ws.send_bytes(pack({"id": None, "error": f"cannot open the sequence: {e}"}))
            await ws.close()
            return
        closed = threading.Event()  # read by the worker thread (progress reports)
        gone = asyncio.Event()
        inbox: asyncio.Queue = asyncio.Queue(MAX_PENDING)
        registry.add(key, session)

        async def read():
            """Read the page's messages ahead, so that a page that closes is noticed while a request runs."""
            try:
                while True:
                    msg = await ws.receive()
                    if msg["type"] == "websocket.disconnect":
                        break
                    await inbox.put(msg)
            except Exception:  # noqa: BLE001 - the connection broke: the page has gone
                pass
            finally:
                closed.set()
                gone.set()
                registry.remove(key)

        async def unless_gone(aw):
            """(True, the awaitable's result), or (False, None) when the page went first."""
            fut = asyncio.ensure_future(aw)
            waiter = asyncio.ensure_future(gone.wait())
            try:
                await asyncio.wait({fut, waiter}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                waiter.cancel()
            if fut.done():
                return True, fut.result()
            fut.cancel()  # inbox.get is dropped; a running request stops at its next progress report
            return False, None

        reader = asyncio.create_task(read())
        try:
            while True:
                ok, msg = await unless_gone(inbox.get())
                if not ok:
                    break
                text = msg.get("text")
                rid = None
                try:
                    if text is None:
                        raise ValueError("requests must be JSON text messages")
                    if len(text) > MAX_MESSAGE:
                        raise ValueError(f"request too large ({len(text)} bytes)")
                    try:
                        req = _json.loads(text)
                    except json.JSONDecodeError as e:
                        raise ValueError(f"malformed JSON: {e}") from None
                    if not isinstance(req, dict):
                        raise ValueError("a request must be a JSON object {id, op, ...}")
                    rid = req.get("id")
                    try:  # the id is echoed in every reply, whose JSON allows no NaN or Infinity
                        json.dumps(rid, allow_nan=False)
                    except ValueError:
                        rid = None
                        raise ValueError("id must be a number, a string or null (NaN and Infinity are not "
                                         "JSON)") from None

                    def progress(stage, fraction, rid=rid):
                        if closed.is_set():
                            raise CancelledError("the page closed")
                        asyncio.run_coroutine_threadsafe(
                            ws.send_bytes(pack({"id": rid, "progress": {"stage": stage, "fraction": fraction}})),
                            loop)

                    ok, reply = await unless_gone(asyncio.wrap_future(worker.submit(session.handle, req, progress)))
                    if not ok:
                        break
                    header, bufs = reply
                    header["id"] = rid
                    await ws.send_bytes(pack(header, bufs))
                except WebSocketDisconnect:
                    break
                except Exception as e:  # noqa: BLE001 - every failure becomes an error reply
                    if not await _send_error(ws, rid, e):
                        break
        finally:
            closed.set()
            reader.cancel()
            registry.remove(key)
            worker.shutdown()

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
