"""The rig file: a blendshape rig with its markers in one numpy ``.npz`` (no pickles), written by
`cgp.Rig.save` and read by `cgp.load_rig(path)`.

Fields (format version 1):

===================  ===========  ==================================================================
``format``           str          "cgp.rig"
``version``          int64 ()     1; a file with a newer version is refused (FileVersionError)
``neutral``          f8 (n, 3)    the rest mesh, in ``units``
``faces``            int64 (m,3)  its triangles
``names``            str (K,)     shape names
``deltas``           f8 (K,n,3)   shape minus neutral
``marker_vertices``  int64 (M,)   optional: the mesh vertex of each marker
``layout``           str ()       optional: the MarkerLayout as JSON (needs marker_vertices)
``units``            str ()       length unit ("mm", ...)
===================  ===========  ==================================================================
"""

from __future__ import annotations

import numpy as np

from ..errors import FileError, FileFormatError, InvalidArgumentError
from ..layout import MarkerLayout
from ..rig import Rig
from ._io import atomic_path, check_npz_format, format_error, fspath, np_load, npz_scalar, open_npz

FORMAT_NAME = "cgp.rig"
FORMAT_VERSION = 1


def _fields(rig) -> dict:
    f = dict(format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION, dtype=np.int64),
             neutral=np.asarray(rig.neutral), faces=np.asarray(rig.faces, dtype=np.int64),
             names=np.array(list(rig.names), dtype=str), deltas=np.asarray(rig.deltas), units=np.array(rig.units))
    if rig.marker_vertices is not None:
        f["marker_vertices"] = np.asarray(rig.marker_vertices, dtype=np.int64)
    if rig.layout is not None:
        f["layout"] = np.array(rig.layout.to_json())
    return f


def save_rig(rig, path) -> None:
    """Write `rig` (a cgp.Rig) atomically; the temporary file is read back and compared field by field
    before it replaces `path`."""
    if not isinstance(rig, Rig):
        raise TypeError("rig must be a cgp.Rig")
    p = fspath(path)
    if not p.lower().endswith(".npz"):
        raise InvalidArgumentError(f"{p}: a rig file must end in .npz")
    fields = _fields(rig)

    def verify(tmp):  # before publishing; a damaged member (bad CRC) is check_written's FileError too
        with np_load(tmp) as z:
            for k, v in fields.items():
                if k not in z.files or z[k].shape != v.shape or not np.array_equal(z[k], v):
                    raise FileFormatError(f"field '{k}' is not what was written")
    with atomic_path(p, verify=verify) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **fields)


def read_rig(path):
    """Read a rig file -> cgp.Rig. FileFormatError naming the file and field; FileVersionError when newer."""
    p = fspath(path)
    try:
        with open_npz(p) as z:
            if "format" not in z.files:
                raise format_error(p, "field 'format' is missing (not a cgp rig file; write one with Rig.save)")
            check_npz_format(z, p, FORMAT_NAME, FORMAT_VERSION, "rig file")
            for key in ("neutral", "faces", "names", "deltas", "units"):
                if key not in z.files:
                    raise format_error(p, f"field '{key}' is missing")
            neutral, faces, deltas = z["neutral"], z["faces"], z["deltas"]
            names = z["names"]
            units = npz_scalar(z, "units", p, str)
            mv = z["marker_vertices"] if "marker_vertices" in z.files else None
            layout = npz_scalar(z, "layout", p, str) if "layout" in z.files else None
    except (FileError, FileFormatError, InvalidArgumentError):
        raise
    except Exception as e:  # noqa: BLE001 - zipfile (a bad CRC), zlib, numpy header errors of a damaged member
        raise format_error(p, f"damaged .npz member ({type(e).__name__}: {e})") from None
    if neutral.dtype.kind != "f" or neutral.ndim != 2 or neutral.shape[1] != 3:
        raise format_error(p, f"field 'neutral' must be floats (n, 3), got {neutral.dtype} {neutral.shape}")
    if faces.dtype.kind not in "iu" or faces.ndim != 2 or faces.shape[1] != 3:
        raise format_error(p, f"field 'faces' must be integers (m, 3), got {faces.dtype} {faces.shape}")
    if names.dtype.kind != "U" or names.ndim != 1:
        raise format_error(p, f"field 'names' must be strings (K,), got {names.dtype} {names.shape}")
    if deltas.dtype.kind != "f" or deltas.shape != (names.shape[0],) + neutral.shape:
        raise format_error(p, f"field 'deltas' must be floats ({names.shape[0]}, {neutral.shape[0]}, 3), got "
                              f"{deltas.dtype} {deltas.shape}")
    if mv is not None and (mv.dtype.kind not in "iu" or mv.ndim != 1):
        raise format_error(p, f"field 'marker_vertices' must be integers (M,), got {mv.dtype} {mv.shape}")
    try:
        lay = MarkerLayout.from_json(layout) if layout is not None else None
    except Exception as e:  # noqa: BLE001 - any parse failure is a damaged field
        raise format_error(p, f"field 'layout' is not a marker layout ({e})") from None
    try:
        return Rig(neutral, faces, [str(n) for n in names], deltas, marker_vertices=mv, layout=lay, units=units)
    except (InvalidArgumentError, TypeError, ValueError) as e:
        raise format_error(p, str(e)) from None


def is_rig_file(path) -> bool:
    """True when `path` is an .npz whose 'format' field says cgp.rig."""
    try:
        with np_load(fspath(path)) as z:
            return "format" in z.files and str(z["format"][()]) == FORMAT_NAME
    except Exception:  # noqa: BLE001
        return False
