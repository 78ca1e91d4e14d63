"""Face files: a rest mesh's precomputed thin-shell basis, for the engine runtime (cgp_face of the C library).

    face = cgp.Face((V, faces), marker_vertices, style=style)   # factorises once (the authoring library)
    face.save("head.cgpf")                                        # what an engine ships beside the style
    face = cgp.load_face("head.cgpf")
    ed = cgp.Editor(style, face=face)                             # the mesh from the face: nothing factorised

The engine runtime (libcgp_runtime, C11 + libm only) cannot factorise a mesh; it loads this file
(cgp_face_load / cgp_face_load_memory) and makes its editor with cgp_editor_create_face. The file records the
style layout's JSON and a fingerprint of the mesh, so a face made for another layout or mesh is refused.
A Face is read-only once made: editors on any thread may share it.
"""

from __future__ import annotations

import numpy as np

from . import _cgp
from .errors import InvalidArgumentError
from .formats._io import fspath, require_file
from .style import StyleModel

__all__ = ["Face", "load_face"]

_PRECISIONS = {"float32": 0, "float64": 1, "float16": 2}


def _mesh_pair(mesh):
    # a bare (n, 3) array also unpacks into three rows: only a 2-sequence is a (V, faces) pair
    if isinstance(mesh, np.ndarray) or not isinstance(mesh, (tuple, list)) or len(mesh) != 2:
        raise TypeError(f"mesh must be a (V, faces) pair, got {type(mesh).__name__}")
    return mesh


def _style_of(style):
    if not isinstance(style, StyleModel):
        raise TypeError(f"style must be a cgp.StyleModel, got {type(style).__name__}")
    return style


class Face:
    """The face of a rest mesh: mesh = (V (n, 3), faces (f, 3)), marker_vertices (M,) the handle vertex of
    each marker, style: a cgp.StyleModel of the marker layout it is for (the layout is recorded and checked: every
    style of that layout, whatever its edited frames or regions, accepts the face; None: not recorded). stretch, bend: the thin shell's k_s, k_b; dtype: the basis precision ("float16" halves the
    file and the frame's memory traffic, within the bound cgp.h states)."""

    def __init__(self, mesh, marker_vertices, *, style=None, stretch: float = 1.0, bend: float = 1.0,
                 dtype: str = "float32"):
        if dtype not in _PRECISIONS:
            raise InvalidArgumentError(f"dtype must be 'float32', 'float64' or 'float16', got {dtype!r}")
        V, F = _mesh_pair(mesh)
        layout = "" if style is None else _style_of(style)._c_style().layout_json
        self._c = _cgp.Face.create(V, F, marker_vertices, layout, float(stretch), float(bend), _PRECISIONS[dtype])

    @classmethod
    def _from_c(cls, c) -> "Face":
        f = cls.__new__(cls)
        f._c = c
        return f

    @property
    def n_vertices(self) -> int:
        return self._c.n_vertices

    @property
    def n_markers(self) -> int:
        return self._c.n_markers

    @property
    def n_faces(self) -> int:
        return self._c.n_faces

    @property
    def dtype(self) -> str:
        return {v: k for k, v in _PRECISIONS.items()}[self._c.precision]

    def save(self, path) -> None:
        """Writes the face file (cgp_face_save: versioned, CRC-checked, verified, atomic)."""
        self._c.save(fspath(path))

    def to_bytes(self) -> bytes:
        return self._c.to_bytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> "Face":
        return cls._from_c(_cgp.Face.from_bytes(bytes(data)))

    def check_mesh(self, mesh, marker_vertices) -> None:
        """Raises cgp.errors.InvalidArgumentError unless the face was made from exactly this mesh."""
        V, F = _mesh_pair(mesh)
        self._c.check_mesh(V, F, marker_vertices)

    def check_style(self, style) -> None:
        """Raises cgp.errors.InvalidArgumentError unless the face was made for this style's layout."""
        self._c.check_style(_style_of(style)._c_style())

    def deform(self, handle_positions) -> np.ndarray:
        """(n, 3) vertices with the handles at handle_positions (M, 3), by the face's basis."""
        return self._c.deform(handle_positions)


def load_face(path) -> Face:
    """Reads a face file; damaged, truncated or newer files raise cgp.errors.FileFormatError /
    FileVersionError."""
    path = fspath(path)
    require_file(path)
    return Face._from_c(_cgp.Face.load(path))
