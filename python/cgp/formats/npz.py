"""The native sequence file: a numpy `.npz` (uncompressed zip of .npy arrays, no pickles).

Fields (format version 1):

==================  ===========  =========================================================
``format``          str          "cgp.sequence"
``version``         int64 ()     1; a file with a newer version is refused (FileVersionError)
``markers``         f8 (F,M,3)   marker positions in `units`
``layout``          str          MarkerLayout.to_json() (names, regions or null, roles, stabilizers)
``fps``             f8 ()        frames per second
``units``           str          length unit, e.g. "mm"
``neutral``         int64 ()     neutral frame index
``mesh_vertices``   f8           optional: rest mesh (n,3) or mesh sequence (F,n,3)
``faces``           int64 (m,3)  with mesh_vertices
``marker_vertices`` int64 (M,)   with mesh_vertices
==================  ===========  =========================================================
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import FileFormatError, InvalidArgumentError
from ..layout import MarkerLayout
from ..sequence import Sequence
from ._io import (atomic_open, check_npz_format, format_error, fspath, np_load, npz_scalar, open_npz, read_text,
                  verify_npz)

FORMAT_NAME = "cgp.sequence"
FORMAT_VERSION = 1
_REQUIRED = ("format", "version", "markers", "layout", "fps", "units", "neutral")


def save_npz(seq: Sequence, path, compress: bool = False) -> None:
    """Write `seq` as a native `.npz` sequence file, atomically. `compress` uses zip deflate."""
    if not isinstance(seq, Sequence):
        raise TypeError("seq must be a cgp.Sequence")
    path = fspath(path)
    fields = {
        "format": np.array(FORMAT_NAME), "version": np.array(FORMAT_VERSION, dtype=np.int64),
        "markers": np.asarray(seq.markers, dtype=np.float64), "layout": np.array(seq.layout.to_json()),
        "fps": np.array(seq.fps, dtype=np.float64), "units": np.array(getattr(seq, "units", "mm")),
        "neutral": np.array(seq.neutral, dtype=np.int64),
    }
    if seq.has_mesh:
        fields["mesh_vertices"] = np.asarray(seq.mesh_vertices, dtype=np.float64)
        fields["faces"] = np.asarray(seq.faces, dtype=np.int64)
        fields["marker_vertices"] = np.asarray(seq.marker_vertices, dtype=np.int64)
    with atomic_open(path, "wb", verify=verify_npz) as f:
        (np.savez_compressed if compress else np.savez)(f, **fields)


def is_sequence_npz(path) -> bool:
    """True when `path` is an npz with a 'format' field (a native sequence file, maybe of another version)."""
    try:
        with np_load(fspath(path)) as z:
            return "format" in z.files
    except Exception:
        return False


def load_npz(path, layout: MarkerLayout | None = None, max_member_bytes: int | None = None) -> Sequence:
    """Read a native `.npz` sequence file.

    layout : optional MarkerLayout replacing the stored one (same marker names; markers are reordered to its
        order), e.g. to assign regions to a sequence converted from C3D/CSV.
    max_member_bytes : the decompressed-size cap of a deflated member (default cgp.formats._io's
        NPZ_MAX_MEMBER_BYTES or $CGP_NPZ_MAX_MEMBER_BYTES).
    Raises FileFormatError naming the file and field for a damaged file or a missing field, FileVersionError
    for a file written by a newer libcgp.
    """
    path = fspath(path)
    z = open_npz(path, max_member_bytes)
    try:
        with z:
            missing = [k for k in _REQUIRED if k not in z.files]
            if "format" in missing:
                raise format_error(path, "field 'format' is missing: not a cgp sequence file "
                                         f"(it holds {sorted(z.files)[:8]})")
            check_npz_format(z, path, FORMAT_NAME, FORMAT_VERSION, "sequence file")
            if missing:
                raise format_error(path, f"field '{missing[0]}' is missing")
            markers = z["markers"]
            try:
                lay = MarkerLayout.from_json(npz_scalar(z, "layout", path, str))
            except InvalidArgumentError as e:
                raise format_error(path, f"field 'layout': {e}") from None
            fps = npz_scalar(z, "fps", path, float)
            units = npz_scalar(z, "units", path, str)
            neutral = npz_scalar(z, "neutral", path, int)
            mesh = mv = None
            if "mesh_vertices" in z.files:
                for k in ("faces", "marker_vertices"):
                    if k not in z.files:
                        raise format_error(path, f"field '{k}' is missing (required with 'mesh_vertices')")
                mesh = (z["mesh_vertices"], z["faces"])
                mv = z["marker_vertices"]
    except FileFormatError:
        raise
    except Exception as e:  # zipfile, zlib, numpy header errors of a damaged member
        raise format_error(path, f"damaged or truncated .npz file ({e})") from None
    try:
        seq = Sequence(markers, lay, fps, mesh=mesh, marker_vertices=mv, neutral=neutral, units=units)
    except (InvalidArgumentError, TypeError) as e:
        raise format_error(path, f"inconsistent fields: {e}") from None
    if layout is not None:
        seq = with_layout(seq, layout)
    return seq


def as_layout(layout) -> MarkerLayout:
    """A MarkerLayout from a MarkerLayout, a dict (MarkerLayout.to_dict) or the path of a layout JSON file
    (FileFormatError naming the file when it is not one)."""
    if isinstance(layout, dict):
        layout = MarkerLayout.from_dict(layout)
    elif isinstance(layout, (str, os.PathLike)):
        lp = fspath(layout, "layout")
        try:
            layout = MarkerLayout.from_json(read_text(lp))
        except InvalidArgumentError as e:
            raise format_error(lp, str(e)) from None
    if not isinstance(layout, MarkerLayout):
        raise TypeError("layout must be a cgp.MarkerLayout, a dict or the path of a layout JSON file")
    return layout


def with_layout(seq: Sequence, layout: MarkerLayout, source: str = "") -> Sequence:
    """`seq` with its layout replaced by `layout` (the same marker names, possibly in another order; the
    markers are reordered to `layout`). Used to assign regions to a sequence read from C3D or CSV."""
    layout = as_layout(layout)
    names = seq.layout.names
    missing = [n for n in layout.names if n not in names]
    extra = [n for n in names if n not in layout.names]
    where = f"{source}: " if source else ""
    if missing or extra:
        raise InvalidArgumentError(
            f"{where}layout does not match the file's markers: missing in the file {missing[:5]}, "
            f"not in the layout {extra[:5]}")
    order = seq.layout.indices(layout.names)
    mv = None if seq.marker_vertices is None else seq.marker_vertices[order]
    return Sequence(seq.markers[:, order], layout, seq.fps, mesh=seq.mesh, marker_vertices=mv,
                    neutral=seq.neutral, units=seq.units)
