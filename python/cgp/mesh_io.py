"""Wavefront OBJ triangle meshes: read (polygons are fan-triangulated) and atomic write."""
from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from .errors import FileError, FileFormatError, InvalidArgumentError, NonFiniteError


def read_obj(path):
    """Reads the vertices and faces of an OBJ file -> (V float64 (n,3), F int64 (m,3), 0-based).

    Faces may use 1-based or negative (relative) indices and the v, v/vt, v//vn, v/vt/vn forms; polygons
    with k > 3 corners become k - 2 triangles (a fan from the first corner). Texture coordinates, normals,
    groups, materials and lines are ignored. Errors name the file and line (cgp.errors.FileFormatError);
    a file that cannot be opened raises cgp.errors.FileError."""
    path = os.fspath(path)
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


def write_obj(path, V, F):
    """Writes V (n,3) and triangles F (m,3, 0-based) as OBJ, atomically: a temporary file in the same
    directory is written, flushed and renamed over `path` (os.replace), so readers never see half a file.
    Coordinates are written with 17 significant digits (read_obj gives back the same float64 values)."""
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3 or V.dtype.kind not in "fiu":
        raise InvalidArgumentError(f"V must be a numeric array of shape (n, 3), got {V.dtype} {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or (F.size and F.dtype.kind not in "iu"):
        raise InvalidArgumentError(f"F must be an integer array of shape (m, 3), got {F.dtype} {F.shape}")
    V = V.astype(np.float64, copy=False)
    if not np.isfinite(V).all():
        bad = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
        raise NonFiniteError(f"V[{bad}] is not finite")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        bad = int(np.flatnonzero(((F < 0) | (F >= len(V))).any(axis=1))[0])
        raise InvalidArgumentError(f"F[{bad}] = {F[bad].tolist()} has an index outside [0, {len(V)})")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    lines = ["v %.17g %.17g %.17g\n" % tuple(v) for v in V.tolist()]
    lines += ["f %d %d %d\n" % (a + 1, b + 1, c + 1) for a, b, c in F.tolist()]
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.writelines(lines)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as e:
        raise FileError(f"{path}: cannot write: {e.strerror or e}") from e
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


__all__ = ["read_obj", "write_obj"]
