"""Wavefront OBJ meshes: read a triangle/polygon mesh (positions and faces only), write one mesh or a mesh
sequence (one OBJ per frame)."""

from __future__ import annotations

import math
import os

import numpy as np

from ..errors import FileError, FileFormatError, InvalidArgumentError
from .._arrays import array, check_finite, faces_array, float_array
from ._io import atomic_open, format_error, fspath, require_file


def read_obj(path) -> tuple[np.ndarray, np.ndarray]:
    """Reads the vertices and faces of an OBJ file -> (V float64 (n,3), F int64 (m,3), 0-based).

    Faces may use 1-based or negative (relative) indices and the v, v/vt, v//vn, v/vt/vn forms; polygons
    with k > 3 corners become k - 2 triangles (a fan from the first corner). Texture coordinates, normals,
    groups, materials and lines are ignored. Errors name the file and line (cgp.errors.FileFormatError);
    a file that cannot be opened raises cgp.errors.FileError."""
    path = fspath(path)
    require_file(path)
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            lines = fh.readlines()
    except OSError as e:
        raise FileError(f"{path}: cannot read: {e.strerror or e}") from e
    verts = []
    faces = []
    for lineno, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        tag = parts[0]
        if tag == "v":
            if len(parts) < 4:
                raise FileFormatError(f"{path}:{lineno}: a vertex needs 3 coordinates, got {len(parts) - 1}")
            try:
                xyz = (float(parts[1]), float(parts[2]), float(parts[3]))
            except ValueError:
                raise FileFormatError(f"{path}:{lineno}: bad vertex coordinate in {line!r}") from None
            if not all(math.isfinite(c) for c in xyz):
                raise FileFormatError(f"{path}:{lineno}: non-finite vertex coordinate in {line!r}")
            verts.append(xyz)
        elif tag == "f":
            corners = parts[1:]
            if len(corners) < 3:
                raise FileFormatError(f"{path}:{lineno}: a face needs at least 3 vertices, got {len(corners)}")
            idx = []
            nv = len(verts)
            for c in corners:
                token = c.split("/", 1)[0]
                try:
                    k = int(token)
                except ValueError:
                    raise FileFormatError(f"{path}:{lineno}: bad face index {c!r}") from None
                if k > 0:
                    i = k - 1
                elif k < 0:
                    i = nv + k
                else:
                    raise FileFormatError(f"{path}:{lineno}: face index 0 (OBJ indices start at 1)")
                if i < 0 or i >= nv:
                    raise FileFormatError(
                        f"{path}:{lineno}: face index {k} refers to a vertex not defined yet ({nv} so far)")
                idx.append(i)
            for j in range(1, len(idx) - 1):
                faces.append((idx[0], idx[j], idx[j + 1]))
    if not verts:
        raise FileFormatError(f"{path}: no vertices")
    V = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return V, F


def _check_mesh(V, faces, name="vertices"):
    V = float_array(V, name)
    F = faces_array(faces, "faces", V.shape[-2] if V.ndim >= 2 else 0, min_rows=0)
    return check_finite(V, name), F


def _face_lines(F) -> str:
    return ("f %d %d %d\n" * F.shape[0]) % tuple((F + 1).ravel().tolist())


def _write(f, V, F, precision, face_lines=None):
    fmt = f"v %.{precision}g %.{precision}g %.{precision}g\n"
    f.write((fmt * V.shape[0]) % tuple(V.ravel().tolist()))
    f.write(_face_lines(F) if face_lines is None else face_lines)


def write_obj(path, vertices, faces, precision: int = 17, units: str | None = None) -> None:
    """Write one triangle mesh (n, 3) + faces (m, 3, 0-based) as OBJ, atomically (temp file + rename), so
    readers never see half a file. precision: significant digits; the default 17 reads back as the same
    float64 values."""
    V = array(vertices, "vertices", (None, 3))
    F = np.asarray(faces)
    if F.size == 0:  # a point cloud: no faces, of whatever dtype an empty list gives
        F = np.zeros((0, 3), np.int64)
    F = faces_array(F, "faces", len(V), min_rows=0)
    with atomic_open(fspath(path), "w", encoding="utf-8") as f:
        f.write("# written by libcgp\n")
        if units:
            f.write(f"# units: {units} (OBJ has no unit: the coordinates are written in the sequence's own)\n")
        _write(f, V, F.astype(np.int64), precision)


def mesh_sequence_paths(dir_or_pattern, n_frames: int, start: int = 0) -> list[str]:
    """The file names save_mesh_sequence writes: a pattern with `{}` (str.format, e.g. 'out/f_{:04d}.obj') or
    `%d` (e.g. 'out/f_%04d.obj') gets the frame number; otherwise a folder gets 'frame_0000.obj', ..."""
    p = fspath(dir_or_pattern, "dir_or_pattern")
    if "{" in p:
        try:
            names = [p.format(start + i) for i in range(n_frames)]
        except (IndexError, KeyError, ValueError) as e:
            raise InvalidArgumentError(f"dir_or_pattern {p!r} is not a valid format pattern ({e})") from None
    elif "%" in p:
        try:
            names = [p % (start + i) for i in range(n_frames)]
        except (TypeError, ValueError) as e:
            raise InvalidArgumentError(f"dir_or_pattern {p!r} is not a valid %-pattern ({e})") from None
    else:
        digits = max(4, len(str(start + n_frames - 1)))
        names = [os.path.join(p, f"frame_{start + i:0{digits}d}.obj") for i in range(n_frames)]
    if n_frames > 1 and len(set(names)) != n_frames:
        raise InvalidArgumentError(f"dir_or_pattern {p!r} gives the same file name to several frames")
    return names


def save_mesh_sequence(dir_or_pattern, vertices, faces, start: int = 0, precision: int = 9,
                       units: str | None = None) -> list[str]:
    """Write a mesh sequence V (F, n, 3) with faces (m, 3) as one OBJ per frame; returns the paths.

    dir_or_pattern : a folder (created if missing; files frame_0000.obj, ...) or a file pattern with `{}` or
        `%d` for the frame number. Each file is written atomically.
    """
    V, F = _check_mesh(vertices, faces)
    if V.ndim != 3 or V.shape[2] != 3 or V.shape[0] < 1:
        raise InvalidArgumentError(f"vertices must have shape (F, n, 3), got {V.shape}")
    paths = mesh_sequence_paths(dir_or_pattern, V.shape[0], start)
    p = fspath(dir_or_pattern, "dir_or_pattern")
    if "{" not in p and "%" not in p:
        os.makedirs(p, exist_ok=True)
    faces_text = _face_lines(F)  # the same in every frame
    for path, frame in zip(paths, V):
        with atomic_open(path, "w", encoding="utf-8") as f:
            f.write("# written by libcgp\n")
            if units:
                f.write(f"# units: {units}\n")
            _write(f, frame, F, precision, faces_text)
    return paths
