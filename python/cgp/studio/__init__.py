"""cgp studio: the interactive editor in the browser (pick and drag markers, learn and apply a style).

    cgp studio [SEQ] [--mesh face.obj] [--port 8765]

`serve(...)` starts the server on 127.0.0.1 (uvicorn + Starlette, WebSockets); `create_app(...)` gives the
ASGI app. The page is built from web/ into static/ by `make setup` (npm ci && npm run build).
"""

from __future__ import annotations

import os

from .. import sample
from .._extras import require
from .._threads import one_blas_thread
from ..formats import load_sequence
from .session import Folders, StudioSession, attach_mesh

__all__ = ["serve", "create_app", "StudioSession", "Folders", "attach_mesh", "sequence_factory"]


def create_app(*args, **kwargs):
    require("starlette", "cgp.studio")
    from .app import create_app as _create
    return _create(*args, **kwargs)


def sequence_factory(path=None, mesh=None, frames: int = 500, rig=None, load_options=None):
    """A function returning the studio's sequence: the file at `path` (with `mesh` attached if given), or the
    built-in sample (`frames` frames) without a path; a weight track (Live Link Face CSV, weights .npz) is
    read through `rig` (a cgp.Rig). `load_options` go to load_sequence (e.g. missing="interpolate",
    units="mm" for a .c3d / .csv take). Loaded when the first page opens."""
    def make():
        if path is None:
            seq = sample.sequence(0, frames)
        else:
            seq = load_sequence(path, **dict(load_options or {}, **({"rig": rig} if rig is not None else {})))
        if mesh is not None:
            seq = attach_mesh(seq, mesh)
        return seq
    return make


def serve(path=None, *, mesh=None, port: int = 8765, host: str = "127.0.0.1", folders=None, frames: int = 500,
          log_level: str = "warning", ready=None, rig=None, load_options=None) -> None:
    """Run the studio until interrupted. folders: where the page may read and write files (default: the
    sequence's folder, else the current folder). `ready(url)` is called once the server listens."""
    for module in ("starlette", "websockets"):
        require(module, "cgp studio")
    uvicorn = require("uvicorn", "cgp studio")
    one_blas_thread()  # see cgp._threads
    if folders is None:
        folders = [os.path.dirname(os.path.abspath(path)) if path else os.getcwd()]
    name = os.path.basename(path) if path else "built-in sample"
    app = create_app(sequence_factory(path, mesh, frames, rig, load_options), folders, name, hosts=(host, "127.0.0.1", "localhost"))
    # no permessage-deflate: the replies are float arrays, which barely compress, and deflating a 118 KB mesh
    # took 6 ms of the server path's round trip (bench_studio)
    # timeout_graceful_shutdown: on SIGTERM / Ctrl-C, pages still busy are cut off after 0.5 s (their workers
    # are daemon threads, see app.PageWorker), so the server stops within a second
    config = uvicorn.Config(app, host=host, port=port, log_level=log_level, ws_max_size=1 << 20,
                            ws_per_message_deflate=False, timeout_graceful_shutdown=0.5)
    server = uvicorn.Server(config)
    if ready is not None:
        orig = server.startup

        async def startup(sockets=None):
            await orig(sockets)
            ready(f"http://{host}:{port}/")
        server.startup = startup
    server.run()
