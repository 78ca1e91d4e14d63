"""The optional extras of the cgp package and the one check that names the extra a missing module belongs to.

``pip install 'cgp[files]'`` (ezc3d, pygltflib: .c3d and .glb), ``cgp[render]`` (moderngl, Pillow, imageio,
imageio-ffmpeg: ``cgp render``, the demo's video and images), ``cgp[studio]`` (starlette, uvicorn, websockets),
``cgp[batch]`` (dask[distributed], fsspec), ``cgp[all]``. The lists are in pyproject.toml; this table only maps
an importable module to its extra so that a missing one is reported in one line naming what to install.
"""

from __future__ import annotations

import importlib

#: importable module -> the extra that installs it (pyproject.toml [project.optional-dependencies])
MODULE_EXTRA = {
    "ezc3d": "files", "pygltflib": "files",
    "moderngl": "render", "PIL": "render", "imageio": "render", "imageio_ffmpeg": "render",
    "starlette": "studio", "uvicorn": "studio", "websockets": "studio",
    "dask": "batch", "distributed": "batch", "fsspec": "batch",
}


class MissingExtraError(ImportError):
    """An optional module is not installed; the message names the extra (`extra`) to install."""

    def __init__(self, message: str, module: str, extra: str):
        super().__init__(message)
        self.module, self.extra = module, extra


def require(module: str, what: str, extra: str | None = None):
    """The imported `module`, or MissingExtraError "<what> needs the '<extra>' extra: pip install 'cgp[<extra>]'
    (no module <module>)". `what` says what needed it, e.g. "writing .c3d"."""
    extra = extra or MODULE_EXTRA[module]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(f"{what} needs the '{extra}' extra: pip install 'cgp[{extra}]' "
                                f"(no module {module!r})", module, extra) from None


#: file extension -> the modules reading or writing it needs
EXTENSION_MODULES = {".c3d": ("ezc3d",), ".glb": ("pygltflib",)}


def require_for_path(path, reading: bool) -> None:
    """Check up front that the modules a file of this extension needs are installed (MissingExtraError)."""
    import os
    ext = os.path.splitext(os.fspath(path))[1].lower()
    for module in EXTENSION_MODULES.get(ext, ()):
        require(module, f"{'reading' if reading else 'writing'} {ext}")


def require_render(what: str, mp4: bool = True) -> None:
    """The modules of a rendering (moderngl, Pillow and, for MP4, imageio-ffmpeg) or MissingExtraError."""
    for module in ("moderngl", "PIL") + (("imageio_ffmpeg",) if mp4 else ()):
        require(module, what)
