"""Wavefront OBJ meshes: read a triangle/polygon mesh (positions and faces only), write one mesh or a mesh
sequence (one OBJ per frame)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InvalidArgumentError, NonFiniteError
from ._io import atomic_open, format_error, fspath, require_file


def read_obj(path) -> tuple[np.ndarray, np.ndarray]:
    """Read the `v` and `f` lines of an OBJ file -> (vertices (n, 3) float64, faces (m, 3) int64, 0-based).

    Polygons are fan-triangulated; `f` entries may be `i`, `i/t`, `i//n`, `i/t/n` and negative (relative).
    Other lines (vt, vn, g, o, s, usemtl, ...) are ignored. Errors name the file and the line.
    """
    path = fspath(path)
    require_file(path)
    verts: list = []
    faces: list = []
    try:
        f = open(path, encoding="utf-8", errors="strict")
        with f:
            for lineno, line in enumerate(f, 1):
                s = line.strip()
                if not s or s[0] == "#":
                    continue
                parts = s.split()
                tag = parts[0]
                if tag == "v":
                    if len(parts) < 4:
                        raise format_error(path, f"line {lineno}: a 'v' line needs 3 coordinates: {s[:60]!r}")
                    try:
                        xyz = (float(parts[1]), float(parts[2]), float(parts[3]))
                    except ValueError:
                        raise format_error(path, f"line {lineno}: bad vertex coordinates {s[:60]!r}") from None
                    verts.append(xyz)
                elif tag == "f":
                    if len(parts) < 4:
                        raise format_error(path, f"line {lineno}: a face needs at least 3 vertices: {s[:60]!r}")
                    idx = []
                    for p in parts[1:]:
                        try:
                            i = int(p.split("/", 1)[0])
                        except ValueError:
                            raise format_error(path, f"line {lineno}: bad face index {p!r}") from None
                        if i == 0:
                            raise format_error(path, f"line {lineno}: face index 0 (OBJ indices start at 1)")
                        i = i - 1 if i > 0 else len(verts) + i
                        if not 0 <= i < len(verts):
                            raise format_error(path, f"line {lineno}: face index {p} refers to a vertex not "
                                                     f"defined before it ({len(verts)} so far)")
                        idx.append(i)
                    for j in range(1, len(idx) - 1):
                        faces.append((idx[0], idx[j], idx[j + 1]))
    except UnicodeDecodeError as e:
        raise format_error(path, f"not a text OBJ file ({e})") from None
    if not verts:
        raise format_error(path, "no vertices ('v' lines)")
    V = np.array(verts, dtype=np.float64)
    if not np.all(np.isfinite(V)):
        bad = int(np.argwhere(~np.isfinite(V))[0][0])
        raise format_error(path, f"vertex {bad} is not finite")
    F = np.array(faces, dtype=np.int64).reshape(-1, 3)
    return V, F


def _check_mesh(V, faces, name="vertices"):
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InvalidArgumentError(f"faces must be an integer array (m, 3), got {F.dtype} {F.shape}")
    n = V.shape[-2] if V.ndim >= 2 else 0
    if F.size and (F.min() < 0 or F.max() >= n):
        raise InvalidArgumentError(f"faces index vertices outside [0, {n})")
    if not np.all(np.isfinite(V)):
        raise NonFiniteError(f"{name}{list(np.argwhere(~np.isfinite(V))[0])} is not finite")
    return V, F.astype(np.int64)


def _face_lines(F) -> str:
    return ("f %d %d %d\n" * F.shape[0]) % tuple((F + 1).ravel().tolist())


def _write(f, V, F, precision, face_lines=None):
    fmt = f"v %.{precision}g %.{precision}g %.{precision}g\n"
    f.write((fmt * V.shape[0]) % tuple(V.ravel().tolist()))
    f.write(_face_lines(F) if face_lines is None else face_lines)


def write_obj(path, vertices, faces, precision: int = 9) -> None:
    """Write one triangle mesh (n, 3) + faces (m, 3) as OBJ, atomically. precision: significant digits."""
    path = fspath(path)
    V, F = _check_mesh(vertices, faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InvalidArgumentError(f"vertices must have shape (n, 3), got {V.shape}")
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write("# written by libcgp\n")
        _write(f, V, F, precision)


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


def save_mesh_sequence(dir_or_pattern, vertices, faces, start: int = 0, precision: int = 9) -> list[str]:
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
            _write(f, frame, F, precision, faces_text)
    return paths
