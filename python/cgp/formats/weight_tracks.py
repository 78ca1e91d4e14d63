"""Writing edited weight tracks: a Live Link Face CSV written over its input take (everything the edit did
not change kept byte for byte), ``.npz`` weight tracks, and `save_weights`, which picks the writer by
extension (``.csv``, ``.npz``, ``.glb`` with the rig's own morph targets).

A Live Link Face CSV (what the iPhone app records and Unreal's importer reads) is
``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,...,RightEyeRoll`` with one row per frame.
`write_take` keeps the input's bytes: its BOM, line endings, header, the Timecode column (start and rate),
BlendShapeCount, the head and eye pose columns and every cell whose weight the edit left unchanged. An edited
cell is written with the most decimals any cell of the input uses. Edited rig weights reach the file's channels
through the pseudo-inverse of the channel -> shape gain matrix (`mapping_matrix`): a channel that drives one
shape takes that shape's change, one that drives both sides (``BrowInnerUp`` -> ``browInnerUp_L/_R``) takes
their mean change.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

from .._arrays import array, positive_number
from ..errors import FileFormatError, InvalidArgumentError
from ._io import atomic_open, atomic_path, format_error, fspath, np_load
from .blendshapes import ARKIT_POSE_COLUMNS, mapping_matrix, read_arkit_rows, timecode_start, write_arkit_csv
from .gltf import save_rig_glb


#: The 52 blendshape columns of a Live Link Face CSV, in the app's order (the nine ARKIT_POSE_COLUMNS follow).
LIVE_LINK_SHAPES = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft", "EyeSquintLeft",
    "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight", "EyeLookOutRight", "EyeLookUpRight",
    "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel",
    "MouthPucker", "MouthRight", "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft",
    "MouthFrownRight", "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight",
    "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft",
    "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut")


def write_live_link_csv(path, names, weights, fps: float, start: float = 0.0, rate: int | None = None) -> None:
    """A new Live Link Face CSV in the app's full layout (Timecode, BlendShapeCount, the 52 shapes, the nine
    head and eye pose columns) from rig weights (F, K) over `names`: each channel gets its shapes' weights
    through the pseudo-inverse of the channel -> shape gains (as write_take), channels the rig does not have
    and the pose columns 0; timecodes from `start` seconds at `rate` timecode frames per second (default
    round(fps)); cells with the app's fixed 8 decimals. Atomic."""
    W = np.asarray(weights, dtype=np.float64)
    names = [str(n) for n in names]
    if W.ndim != 2 or W.shape[1] != len(names):
        raise InvalidArgumentError(f"weights must have shape (F, K={len(names)}), got {W.shape}")
    G = mapping_matrix(LIVE_LINK_SHAPES, names)
    C = W @ np.linalg.pinv(G)
    C[:, ~np.any(G != 0, axis=1)] = 0.0
    full = np.concatenate([C, np.zeros((W.shape[0], len(ARKIT_POSE_COLUMNS)))], axis=1)
    write_arkit_csv(path, list(LIVE_LINK_SHAPES) + list(ARKIT_POSE_COLUMNS), full, fps, start=start,
                    decimals=_APP_DECIMALS, rate=rate)  # the app's fixed 8 decimals, never exponents


@dataclass
class LiveLinkTake:
    """The text of a Live Link Face CSV: enough to write it back unchanged except for edited cells."""

    path: str
    bom: bool
    newline: str
    trailing_newline: bool
    header_lines: list       # every line up to and including the header, verbatim
    rows: list               # per data row: its cells (str), verbatim
    first: int               # index of the first channel column (2 with BlendShapeCount, else 1)
    names: list              # channel names (the columns from `first` on)
    weights: np.ndarray      # (F, C) the channel values
    fps: float | None
    decimals: int            # decimals of the input's channel cells (the most any cell uses: _cell_decimals)
    start: float = 0.0       # the first row's time of day in seconds, and
    rate: int | None = None  # the timecode rate (timecode_start): a new file written from the take keeps both

    @property
    def timecode(self) -> tuple[float, int | None]:
        """(start, rate): save_weights' `timecode` for a new CSV stamped as this take was."""
        return self.start, self.rate


def read_take(path) -> LiveLinkTake:
    """Read a Live Link Face / ARKit CSV keeping its text (validated as read_arkit_csv does)."""
    p = fspath(path)
    names, W, fps, codes = read_arkit_rows(p)  # the checks and messages naming file, line and column
    with open(p, "rb") as f:
        raw = f.read()
    bom = raw.startswith(b"\xef\xbb\xbf")
    text = raw[3:].decode("utf-8") if bom else raw.decode("utf-8")
    newline = "\r\n" if "\r\n" in text else "\r" if "\r" in text and "\n" not in text else "\n"
    lines = text.split(newline)
    trailing = lines[-1] == ""
    if trailing:
        lines = lines[:-1]
    if lines != text.splitlines():  # the rows read_arkit_csv parsed, or the text written back would differ
        raise format_error(p, "mixed or unusual line endings (cannot be written back unchanged); save the file "
                              "with one kind of line ending")
    k = 0
    while not lines[k].strip():
        k += 1
    header = [h.strip() for h in lines[k].split(",")]
    first = 2 if len(header) > 1 and header[1].lower() == "blendshapecount" else 1
    rows = [ln.split(",") for ln in lines[k + 1:]]
    if any(not "".join(r).strip() for r in rows):
        raise format_error(p, "blank lines between the data rows (cannot be written back unchanged)")
    start, rate = timecode_start(codes, fps)
    return LiveLinkTake(p, bom, newline, trailing, lines[:k + 1], rows, first, names, W, fps,
                        _cell_decimals(rows, first), start, rate)


#: decimals of edited cells when the input's cells tell none (all integers): the app's own 8
_APP_DECIMALS = 8
#: at most this many decimals (beyond it a float64 weight in [0, 1] has no more digits)
_MAX_DECIMALS = 16


_DECIMALS = re.compile(r"\.(\d+)")
_EXPONENT = re.compile(r"\d(?:\.(\d*))?[eE]([-+]?\d+)")


def _cell_decimals(rows, first: int) -> int:
    """The decimals to write edited cells with: the most any channel cell of the take uses, so that an edit
    is written at least as precisely as the input was recorded. The app writes a fixed 8; other tools trim
    trailing zeros ("0", "0.5", "0.12345678") or use exponents ("1.5e-05"): the most decimals, not the most
    common count, keeps their precision (a near-neutral take is mostly "0" cells). An exponent cell needs
    its mantissa's decimals plus the exponent's."""
    text = ",".join(",".join(r[first:]) for r in rows)  # the channel cells only (the Timecode has decimals too)
    most = max(map(len, _DECIMALS.findall(text)), default=0)  # one regex pass: a long take costs ~ its parse
    if "e" in text or "E" in text:  # exponent cells (rare): their mantissa's decimals plus the exponent's
        for mant, exp in _EXPONENT.findall(text):
            most = max(most, len(mant) - int(exp))
    return min(most, _MAX_DECIMALS) if most > 0 else _APP_DECIMALS


def _cell(v: float, decimals: int) -> str:
    s = f"{v:.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def write_take(path, take: LiveLinkTake, names, weights, base_weights=None, mapping=None) -> int:
    """Write `take` with the rig weights (F, K) over `names` in place of `base_weights` (the weights the
    take was read as; default take.weights mapped onto names). Atomic; returns the number of cells changed."""
    p = fspath(path)
    names = [str(n) for n in names]
    W = array(weights, "weights", (len(take.rows), len(names)))
    G = mapping_matrix(take.names, names, mapping)
    base = take.weights @ G if base_weights is None else array(base_weights, "base_weights", W.shape)
    delta = (W - base) @ np.linalg.pinv(G)  # channel changes (F, C); zero for channels that drive nothing
    driven = np.any(G != 0, axis=1)
    delta[:, ~driven] = 0.0
    out_rows, changed = [], 0
    for f, cells in enumerate(take.rows):
        row = list(cells)
        for j in np.flatnonzero(delta[f]):
            row[take.first + j] = _cell(take.weights[f, j] + delta[f, j], take.decimals)
            changed += 1
        out_rows.append(",".join(row))
    text = take.newline.join(take.header_lines + out_rows) + (take.newline if take.trailing_newline else "")
    data = (b"\xef\xbb\xbf" if take.bom else b"") + text.encode("utf-8")
    with atomic_open(p, "wb") as fh:
        fh.write(data)
    return changed


def write_weights_npz(path, names, weights, fps: float) -> None:
    """Write a weight track .npz (``weights`` (F, K), ``names`` (K,), ``fps``; read by read_weights_npz and
    cgp.load_sequence(..., rig=)), atomically and verified."""
    p = fspath(path)
    names = [str(n) for n in names]
    W = array(weights, "weights", (None, len(names)), min_rows=1)
    fps = positive_number(fps, "fps")
    # no 'format' field: that marks a native sequence .npz (formats.is_sequence_npz)
    fields = dict(weights=W, names=np.array(names, dtype=str), fps=np.array(fps))

    def verify(tmp):  # before publishing; a damaged member (bad CRC) is check_written's FileError too
        with np_load(tmp) as z:
            if not all(np.array_equal(z[k], v) for k, v in fields.items()):
                raise FileFormatError("the weights, names or fps are not what was written")
    with atomic_path(p, verify=verify) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **fields)


def save_weights(path, rig, weights, fps: float, take: LiveLinkTake | None = None, base_weights=None,
                 mapping=None, timecode=None) -> None:
    """Write edited rig weights (F, K) by extension: ``.csv`` a Live Link Face CSV (over `take` when given,
    see write_take, so its timecodes are the take's own bytes; else a new one, in the app's full layout when
    every shape of the rig is an ARKit shape, see write_live_link_csv), ``.npz`` a weight track, ``.glb`` the
    rig's mesh with its own morph targets and the weights as the animation at `fps`.

    timecode: (start seconds, timecode rate) of a new CSV's first row (without `take`, whose rows keep their
    own codes); default (0, None): 00:00:00:00 at round(fps). A sequence read from a Live Link CSV has its
    take's as ``seq.timecode`` (LiveLinkTake.timecode); Sequence.save and Result.save pass it, so a new file
    keeps the take's start and rate."""
    p = fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if ext == ".csv":
        start, rate = timecode if timecode is not None else (0.0, None)
        if take is not None:
            write_take(p, take, rig.names, weights, base_weights, mapping)  # the take's rows keep their codes
        elif mapping_matrix(LIVE_LINK_SHAPES, rig.names).any(axis=0).all():  # every shape an ARKit one
            write_live_link_csv(p, rig.names, weights, fps, start=start, rate=rate)  # the app's layout
        else:
            write_arkit_csv(p, rig.names, weights, fps, start=start, rate=rate)
    elif ext == ".npz":
        write_weights_npz(p, rig.names, weights, fps)
    elif ext == ".glb":
        save_rig_glb(p, rig, weights, fps)
    else:
        raise InvalidArgumentError(f"{p}: unknown weight-track extension '{ext}' (expected .csv, .npz or .glb)")
