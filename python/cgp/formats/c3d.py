"""C3D marker files (the motion-capture standard), through the optional `ezc3d` package.

Reading keeps the marker names (POINT:LABELS, continued in LABELS2, LABELS3, ... when there are more than 255
markers), the units (POINT:UNITS, kept in Sequence.units) and the frame rate (POINT:RATE). Writing stores the
same fields; the regions of the layout, when assigned, go into POINT:DESCRIPTIONS (one region name per marker)
and are read back only when every description is one of cgp.REGIONS. Roles, stabilisers and a mesh are not
stored in a C3D file (use the native .npz for a lossless copy). C3D stores 32-bit floats: values come back to
about 6e-8 relative precision.
"""

from __future__ import annotations

import numpy as np

from .._extras import require
from ..errors import InvalidArgumentError
from ..layout import REGIONS, MarkerLayout
from ..sequence import Sequence
from ._io import atomic_path, check_float32, format_error, fspath, require_file
from .npz import with_layout


def _ezc3d():
    return require("ezc3d", "reading and writing .c3d")


def _param(group: dict, name: str):
    p = group.get(name)
    if p is None:
        return None
    return p.get("value")


def _strings(group: dict, stem: str, count: int) -> list[str] | None:
    """stem, stem2, stem3, ... concatenated (C3D's continuation of string arrays past 255 entries)."""
    out: list[str] = []
    k = 1
    while len(out) < count:
        v = _param(group, stem if k == 1 else f"{stem}{k}")
        if v is None:
            break
        out += [str(s).strip() for s in v]
        k += 1
    if len(out) < count:
        return None
    return out[:count]


_MAX_PARAMETERS = 1 << 16  # entries walked in a parameter section (each advances: the walk is bounded anyway)


def _check_structure(path: str, size: int) -> None:
    """Check a C3D file's layout before ezc3d parses it (ezc3d trusts it and crashes, SIGSEGV, on a truncated
    or shifted file): the 512-byte header, the parameter section inside the file, every parameter entry
    inside the section with its data inside the entry and each entry advancing, the data section after the
    parameters, and the file holding all the frames the header promises (ezc3d silently reads a truncated
    file as fewer frames). C3D's layout: header block, parameter blocks, data blocks, 512 bytes each."""
    import struct
    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 512:
            raise format_error(path, f"truncated C3D header ({len(head)} of 512 bytes)")
        if head[1] != 0x50:
            raise format_error(path, f"not a C3D file (byte 2 is {head[1]:#x}, expected 0x50)")
        first_block = head[0]
        if first_block < 2 or (first_block - 1) * 512 + 4 > size:
            raise format_error(path, f"the parameter section (block {first_block}) is outside the "
                                     f"{size}-byte file")
        f.seek((first_block - 1) * 512)
        phead = f.read(4)
        n_blocks = phead[2]
        start = (first_block - 1) * 512
        end = start + n_blocks * 512
        if n_blocks < 1 or end > size:
            raise format_error(path, f"the parameter section ({n_blocks} blocks at block {first_block}) runs past "
                                     f"the {size}-byte file")
        f.seek(start)
        params = f.read(n_blocks * 512)
    big = phead[3] == 86  # 84 Intel, 85 DEC (little-endian words), 86 MIPS (big-endian)
    order = ">" if big else "<"
    scale = _walk_parameters(path, params, order, dec=phead[3] == 85)
    words = struct.unpack(order + "256H", head)
    n_points, n_analog, first, last, data_start = words[1], words[2], words[3], words[4], words[8]
    if data_start and data_start < first_block + n_blocks:
        raise format_error(path, f"the data section (block {data_start}) starts inside the parameter section "
                                 f"(blocks {first_block}..{first_block + n_blocks - 1})")
    if last == 0xFFFF or data_start == 0:  # frame count overflows the 16-bit header field: nothing to check
        return
    if last < first:
        raise format_error(path, f"the header's last frame {last} is before its first {first}")
    n_frames = last - first + 1
    word = 4 if scale is None or scale < 0 else 2
    need = (data_start - 1) * 512 + n_frames * (4 * n_points + n_analog) * word
    if size < need:
        raise format_error(path, f"truncated: the header promises {n_frames} frames of {n_points} markers "
                                 f"({need} bytes) but the file has {size} bytes")


def _walk_parameters(path: str, params: bytes, order: str, dec: bool = False):
    """Walk the parameter entries of a C3D parameter section (`params`, its 4-byte header first); each entry
    must lie inside the section and its offset advance. Returns POINT:SCALE (None when absent)."""
    import struct
    pos, n = 4, len(params)
    groups, scale = {}, None
    for _ in range(_MAX_PARAMETERS):
        if pos + 2 > n:
            raise format_error(path, f"parameter entry at byte {pos} of the section runs past its end")
        nchars = abs(struct.unpack_from("b", params, pos)[0])
        gid = struct.unpack_from("b", params, pos + 1)[0]
        if nchars == 0:
            return scale
        name_end = pos + 2 + nchars
        if name_end + 2 > n:
            raise format_error(path, f"parameter entry at byte {pos} of the section runs past its end")
        name = params[pos + 2:name_end].decode("latin-1").strip().upper()
        (offset,) = struct.unpack_from(order + "h", params, name_end)
        nxt = name_end + offset if offset else n
        if offset < 0 or (offset and nxt <= name_end) or nxt > n:
            raise format_error(path, f"parameter '{name}': its link to the next entry ({offset}) points outside "
                                     "the parameter section")
        body = name_end + 2
        if gid < 0:
            groups[-gid] = name
            desc = body
        else:
            if body + 2 > nxt:
                raise format_error(path, f"parameter '{name}' is cut short")
            kind = struct.unpack_from("b", params, body)[0]
            ndims = params[body + 1]
            if kind not in (-1, 1, 2, 4) or ndims > 7 or body + 2 + ndims > nxt:
                raise format_error(path, f"parameter '{name}': type {kind} with {ndims} dimensions is invalid")
            count = 1
            for d in params[body + 2:body + 2 + ndims]:
                count *= d
            data = body + 2 + ndims
            desc = data + count * abs(kind)
            if desc > nxt:
                raise format_error(path, f"parameter '{name}' holds {count} values of {abs(kind)} bytes, more "
                                         "than its entry")
            if groups.get(gid) == "POINT" and name == "SCALE" and kind == 4 and count >= 1:
                if dec:  # DEC F-float: the sign is the top bit of the second byte (only the sign is used)
                    scale = -1.0 if params[data + 1] & 0x80 else 1.0
                else:
                    (scale,) = struct.unpack_from(order + "f", params, data)
        if desc >= nxt or desc + 1 + params[desc] > nxt:  # the description: a length byte, then the text
            raise format_error(path, f"parameter '{name}': its description runs past its entry")
        if not offset:
            return scale
        pos = nxt
    raise format_error(path, f"more than {_MAX_PARAMETERS} parameters")


def load_c3d(path, layout: MarkerLayout | None = None, units: str | None = None, missing: str = "error",
             neutral: int = 0) -> Sequence:
    """Read the markers of a C3D file into a Sequence (regions unassigned unless stored by libcgp or given).

    layout : optional MarkerLayout with the same marker names (markers reordered to it), to assign regions.
    units : used only when the file has no POINT:UNITS; a file without units and no `units` is refused.
    missing : "error" (default) refuses a file with gaps (residual < 0 / NaN), naming the marker and frame;
        "interpolate" fills gaps linearly in time per marker (held constant at the ends).
    neutral : index of the neutral frame.
    """
    path = fspath(path)
    if missing not in ("error", "interpolate"):
        raise InvalidArgumentError(f"missing must be 'error' or 'interpolate', got {missing!r}")
    size = require_file(path)
    ezc3d = _ezc3d()
    _check_structure(path, size)
    try:
        c = ezc3d.c3d(path, extract_forceplat_data=False)
    except Exception as e:
        raise format_error(path, f"not a readable C3D file ({e})") from None
    try:
        point = c["parameters"]["POINT"]
        pts = np.asarray(c["data"]["points"], dtype=np.float64)
    except (KeyError, TypeError):
        raise format_error(path, "C3D file has no POINT group / point data") from None
    if pts.ndim != 3 or pts.shape[0] < 3:
        raise format_error(path, f"point data has shape {pts.shape}, expected (4, markers, frames)")
    n_markers, n_frames = pts.shape[1], pts.shape[2]
    if n_markers == 0 or n_frames == 0:
        raise format_error(path, f"C3D file has {n_markers} markers and {n_frames} frames; need at least one each")
    names = _strings(point, "LABELS", n_markers)
    if names is None:
        raise format_error(path, f"POINT:LABELS (with LABELS2, ...) names fewer than the {n_markers} markers")
    rate = _param(point, "RATE")
    try:
        fps = float(np.asarray(rate, dtype=np.float64).ravel()[0])
    except (TypeError, ValueError, IndexError):
        raise format_error(path, "POINT:RATE (the frame rate) is missing") from None
    if not np.isfinite(fps) or fps <= 0:
        raise format_error(path, f"POINT:RATE = {fps} is not a positive frame rate")
    u = _param(point, "UNITS")
    file_units = str(u[0]).strip() if u is not None and len(u) and str(u[0]).strip() else None
    if file_units is None:
        if units is None:
            raise format_error(path, "POINT:UNITS is missing; pass units='mm' (or the right unit) to load it")
        file_units = units
    X = np.ascontiguousarray(np.transpose(pts[:3], (2, 1, 0)))  # (F, M, 3)
    bad = ~np.all(np.isfinite(X), axis=2)
    try:
        res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)  # (1, M, F)
        if res.shape == (1, n_markers, n_frames):
            bad |= (res[0].T < 0)
    except (KeyError, TypeError):
        pass
    if bad.any():
        if missing == "error":
            f, m = np.argwhere(bad)[0]
            raise format_error(path, f"marker '{names[m]}' is missing at frame {f} ({int(bad.sum())} gaps in "
                                     "all); pass missing='interpolate' to fill gaps")
        t = np.arange(n_frames, dtype=np.float64)
        for m in np.flatnonzero(bad.any(axis=0)):
            ok = ~bad[:, m]
            if not ok.any():
                raise format_error(path, f"marker '{names[m]}' is missing in every frame")
            for d in range(3):
                X[:, m, d] = np.interp(t, t[ok], X[ok, m, d])
    regions = None
    desc = _strings(point, "DESCRIPTIONS", n_markers)
    if desc is not None and all(d in REGIONS for d in desc):
        regions = desc
    try:
        lay = MarkerLayout(names, regions)
        seq = Sequence(X, lay, fps, neutral=neutral, units=file_units)
    except (InvalidArgumentError, TypeError) as e:
        raise format_error(path, f"POINT:LABELS: {e}") from None
    if layout is not None:
        seq = with_layout(seq, layout, path)
    return seq


def save_c3d(seq: Sequence, path) -> None:
    """Write the markers of `seq` as a C3D file (float storage), atomically: POINT:LABELS (+LABELS2... past
    255 markers), POINT:UNITS, POINT:RATE, and the regions in POINT:DESCRIPTIONS when assigned."""
    if not isinstance(seq, Sequence):
        raise TypeError("seq must be a cgp.Sequence")
    path = fspath(path)
    check_float32(path, seq.markers, "markers", "C3D")
    ezc3d = _ezc3d()
    c = ezc3d.c3d()
    point = c["parameters"]["POINT"]
    point["RATE"]["value"] = np.array([seq.fps], dtype=np.float64)
    point["LABELS"]["value"] = list(seq.layout.names)
    if seq.layout.has_regions:
        point["DESCRIPTIONS"]["value"] = list(seq.layout.regions)
    F, M, _ = seq.markers.shape
    pts = np.ones((4, M, F), dtype=np.float64)
    pts[:3] = np.transpose(seq.markers, (2, 1, 0))
    c["data"]["points"] = pts
    c.add_parameter("POINT", "UNITS", [seq.units])
    with atomic_path(path, verify=lambda tmp: _verify_written(tmp, M, F)) as tmp:
        try:
            c.write(tmp)
        except Exception as e:
            raise format_error(path, f"ezc3d could not write the file ({e})") from None


def _verify_written(path: str, n_markers: int, n_frames: int) -> None:
    """The read-back of a C3D file save_c3d wrote (ezc3d's write does not report a full disk): the header
    names the C3D format and the markers and frames written, and the file holds all the data it promises."""
    import os
    import struct
    with open(path, "rb") as f:
        head = f.read(512)
    if len(head) < 512 or head[1] != 0x50:
        raise format_error(path, f"no C3D header ({len(head)} bytes)")
    words = struct.unpack("<256H", head)  # ezc3d writes Intel (little-endian) files
    first, last = words[3], words[4]
    if words[1] != n_markers or (n_frames < 0xFFFF and last - first + 1 != n_frames):
        raise format_error(path, f"the header has {words[1]} markers and {last - first + 1} frames, "
                                 f"{n_markers} and {n_frames} were written")
    _check_structure(path, os.path.getsize(path))
