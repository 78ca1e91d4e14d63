"""Blendshape rigs and weight tracks: rig shapes from OBJ files or an npz of deltas, weights from a Live Link
Face / ARKit CSV or an npz, and the mapping of weight channels onto a rig's shape names.

Shape-name conventions. Live Link Face writes ``EyeBlinkLeft``, ``BrowInnerUp``, ``JawOpen``; Apple's ARKit
and most rigs (ICT-FaceKit, the three.js Face Cap head) use ``eyeBlink_L``, ``browInnerUp``, ``jawOpen``.
`canonical_shape_name` brings any of them to the second form (``_l``/``_r`` become ``_L``/``_R``; ``jawLeft``,
``jawRight``, ``mouthLeft`` and ``mouthRight`` are shapes, not sides). When a channel has no shape of the
same name but the rig has both sides (ICT's ``browInnerUp_L``/``_R``, ``cheekPuff_L``/``_R``), the channel
drives both; when the channel is sided and the rig has only the unsided shape, the shape gets the mean of the
two sides.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from typing import Mapping

import numpy as np

from .._arrays import array, positive_number
from .. import _json
from ..errors import InvalidArgumentError
from ..rig import Rig
from ._io import atomic_open, format_error, fspath, np_load, read_text, require_file
from .obj import read_obj
from .rig_file import read_rig

#: ARKit shapes whose names end in Left/Right without being the left/right half of a pair.
_NOT_SIDES = {"jawLeft", "jawRight", "mouthLeft", "mouthRight"}

#: Live Link Face columns after the blendshapes: head and eye rotations (not shapes; they match no rig shape).
ARKIT_POSE_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                      "RightEyeYaw", "RightEyePitch", "RightEyeRoll")


def canonical_shape_name(name: str) -> str:
    """ARKit / Live Link Face / rig spellings -> ``lowerCamel`` with ``_L``/``_R`` (the subject's side).

    ``EyeBlinkLeft``, ``eyeBlinkLeft``, ``eyeBlink_L``, ``eyeBlink_l`` -> ``eyeBlink_L``;
    ``BrowInnerUp`` -> ``browInnerUp``; ``MouthLeft`` -> ``mouthLeft`` (a shape, not a side).
    """
    n = str(name).strip()
    if not n:
        return n
    side = ""
    m = re.fullmatch(r"(.+?)[_.]([LlRr])", n)
    if m:
        n, side = m.group(1), m.group(2).upper()
    n = n[0].lower() + n[1:]
    if not side:
        for word, s in (("Left", "L"), ("Right", "R")):
            if n.endswith(word) and len(n) > len(word) and n not in _NOT_SIDES:
                n, side = n[: -len(word)], s
                break
    return f"{n}_{side}" if side else n


def arkit_csv_name(name: str) -> str:
    """The Live Link Face column spelling of a shape name: ``eyeBlink_L`` -> ``EyeBlinkLeft``."""
    c = canonical_shape_name(name)
    m = re.fullmatch(r"(.+)_([LR])", c)
    stem, side = (m.group(1), {"L": "Left", "R": "Right"}[m.group(2)]) if m else (c, "")
    return stem[0].upper() + stem[1:] + side


class _Resolver:
    """Finds the target shape(s) a source channel name drives: [(target index, factor)]."""

    def __init__(self, target_names):
        self.names = [str(t) for t in target_names]
        self.exact = {t: i for i, t in enumerate(self.names)}
        self.canon: dict[str, int] = {}
        for i, t in enumerate(self.names):
            self.canon.setdefault(canonical_shape_name(t), i)

    def __call__(self, name: str) -> list[tuple[int, float]]:
        if name in self.exact:
            return [(self.exact[name], 1.0)]
        c = canonical_shape_name(name)
        if c in self.canon:
            return [(self.canon[c], 1.0)]
        m = re.fullmatch(r"(.+)_([LR])", c)
        if m:  # sided channel, unsided shape: mean of the two sides
            if m.group(1) in self.canon:
                return [(self.canon[m.group(1)], 0.5)]
            return []
        if f"{c}_L" in self.canon and f"{c}_R" in self.canon:  # unsided channel, sided shapes: both
            return [(self.canon[f"{c}_L"], 1.0), (self.canon[f"{c}_R"], 1.0)]
        return []


def _load_mapping(mapping) -> dict:
    if isinstance(mapping, (str, os.PathLike)):
        p = fspath(mapping, "mapping")
        try:
            mapping = _json.loads(read_text(p))
        except json.JSONDecodeError as e:
            raise format_error(p, f"malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
        src = p
    else:
        src = "mapping"
    if not isinstance(mapping, Mapping):
        raise InvalidArgumentError(f"{src}: a mapping must be a JSON object {{channel: [[shape, gain], ...]}}")
    out = {}
    unmapped = mapping.get("_unmapped", []) or []
    if not isinstance(unmapped, (list, tuple)):
        raise InvalidArgumentError(f"{src}: '_unmapped' must be a list of channel names")
    for k, v in mapping.items():
        if str(k).startswith("_"):
            continue
        if not isinstance(v, (list, tuple)):
            raise InvalidArgumentError(f"{src}: entry '{k}' must be a list of [shape, gain] pairs")
        pairs = []
        for j, e in enumerate(v):
            if isinstance(e, str):
                e = (e, 1.0)
            if not isinstance(e, (list, tuple)) or len(e) != 2 or not isinstance(e[0], str):
                raise InvalidArgumentError(f"{src}: entry '{k}'[{j}] must be a pair [shape, gain], got {e!r}")
            try:
                g = float(e[1])
            except (TypeError, ValueError):
                raise InvalidArgumentError(f"{src}: entry '{k}'[{j}] has a non-numeric gain {e[1]!r}") from None
            if not np.isfinite(g):
                raise InvalidArgumentError(f"{src}: entry '{k}'[{j}] has a non-finite gain")
            pairs.append((e[0], g))
        out[str(k)] = pairs
    return out, {str(u) for u in unmapped}


def mapping_matrix(source_names, target_names, mapping=None, strict: bool = False) -> np.ndarray:
    """The gain matrix G (S, T) with target weights = source weights @ G.

    Without `mapping`, each source channel drives the target of the same canonical name (see the module
    doc: ARKit <-> ``_L``/``_R``, one channel -> both sides, two sides -> mean). Channels that match nothing
    (such as the head-pose columns of a Live Link CSV) are ignored, or refused when `strict`.
    With `mapping` (a dict or the path of a JSON file ``{channel: [[shape, gain], ...], "_unmapped": [...]}``,
    keys starting with ``_`` ignored), each listed channel drives the listed shapes with the gains; shape
    names are resolved with the same conventions and an unknown shape is refused. Channels of the track that
    the mapping does not list are ignored, or refused when `strict` (unless listed in ``_unmapped``).
    """
    src = [str(s) for s in source_names]
    res = _Resolver(target_names)
    G = np.zeros((len(src), len(res.names)))
    if mapping is None:
        for i, s in enumerate(src):
            hits = res(s)
            if not hits and strict:
                raise InvalidArgumentError(f"weight channel '{s}' matches no rig shape (strict=True)")
            for t, g in hits:
                G[i, t] += g
        return G
    m, unmapped = _load_mapping(mapping)
    index = {s: i for i, s in enumerate(src)}
    for ch, pairs in m.items():
        if ch not in index:
            continue
        for shape, gain in pairs:
            hits = res(shape)
            if not hits:
                raise InvalidArgumentError(f"mapping: channel '{ch}' maps to shape '{shape}', which the rig does "
                                           f"not have (it has {len(res.names)} shapes, e.g. {res.names[:4]})")
            for t, g in hits:
                G[index[ch], t] += gain * g
    if strict:
        left = [s for s in src if s not in m and s not in unmapped]
        if left:
            raise InvalidArgumentError(f"mapping lists no entry for channel(s) {left[:5]} (strict=True)")
    return G


def map_weights(source_names, weights, target_names, mapping=None, clip: bool | None = None,
                strict: bool = False) -> np.ndarray:
    """Weights (F, S) over `source_names` -> (F, T) over `target_names`: ``W @ G`` with G from
    `mapping_matrix`; clipped to [0, 1] when `clip` (default: clip when a mapping is given, as in
    ``ICT weight = clip(sum gain * w, 0, 1)``)."""
    src = [str(s) for s in source_names]
    W = array(weights, "weights", (None, len(src)))
    out = W @ mapping_matrix(src, target_names, mapping, strict)
    if clip is None:
        clip = mapping is not None
    return np.clip(out, 0.0, 1.0) if clip else out


# ---------------------------------------------------------------- ARKit / Live Link Face CSV

_TC3 = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2}(?:\.\d*)?)\s*$")


def parse_timecode(tc: str):
    """``HH:MM:SS:FF.fff`` (SMPTE with sub-frame) -> (whole seconds, frame number float);
    ``HH:MM:SS.sss`` -> (seconds float, None). None when it is not a timecode."""
    m = re.fullmatch(r"\s*(\d+):(\d{1,2}):(\d{1,2}):(\d+(?:\.\d*)?)\s*", tc)
    if m:
        h, mi, s = int(m.group(1)), int(m.group(2)), int(m.group(3))
        return h * 3600 + mi * 60 + s, float(m.group(4))
    m = _TC3.fullmatch(tc)
    if m:
        return int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3)), None
    return None


def _across_midnight(seconds: np.ndarray) -> np.ndarray:
    """Seconds of the day made to run on past midnight (a take recorded across it: 23:59:59 -> 00:00:00)."""
    back = np.diff(seconds) < -12 * 3600
    return seconds + 24 * 3600 * np.concatenate([[0], np.cumsum(back)])


def _parsed(codes) -> list:
    return [c if isinstance(c, tuple) else parse_timecode(c) for c in codes]


def _timecode_rate(parsed) -> int | None:
    """The timecode rate R of ``HH:MM:SS:FF`` codes (parse_timecode's pairs): from a second boundary, where
    the frame number wraps (R = last + step - first); None when no boundary tells it (or the codes mix forms,
    or a frame number reaches R)."""
    if len(parsed) < 2 or any(p is None or p[1] is None for p in parsed):
        return None
    s = _across_midnight(np.array([p[0] for p in parsed], dtype=np.float64))
    f = np.array([p[1] for p in parsed], dtype=np.float64)
    if not np.all(np.isfinite(f)):  # a frame number of 400 digits: no rate (and no inf - inf below)
        return None
    step = np.diff(f)[np.diff(s) == 0]
    step = step[step > 0]
    wraps = np.flatnonzero(np.diff(s) == 1)
    if step.size == 0 or wraps.size == 0:
        return None
    R = round(float(np.median(f[wraps] + float(np.median(step)) - f[wraps + 1])))
    if R < 1 or np.any(f >= R + 1e-6):
        return None
    return int(R)


def timecode_start(codes, fps: float | None = None) -> tuple[float, int | None]:
    """(start, rate) of rows stamped with timecodes: the first row's time in seconds of the day and, for
    ``HH:MM:SS:FF`` codes, the timecode rate (frames per timecode second, see fps_from_timecodes; when the
    codes do not tell it, round(fps)). rate is None for ``HH:MM:SS.sss`` codes (and when neither tells it).
    A writer given them (save_weights' `timecode`) stamps its rows from the same time at the same rate."""
    parsed = _parsed(codes)
    if not parsed or parsed[0] is None:
        raise InvalidArgumentError("timecode_start: the first row has no timecode")
    whole, frame = parsed[0]
    if frame is None:
        return float(whole), None
    rate = _timecode_rate(parsed)
    if rate is None and fps is not None:
        rate = max(1, round(fps))
    return float(whole) + (frame / rate if rate else 0.0), rate


def fps_from_timecodes(codes) -> float | None:
    """The frame rate of rows stamped with timecodes, or None when they do not tell (fewer than two rows or,
    for ``HH:MM:SS:FF`` codes, no second boundary to reveal the timecode rate).

    With ``HH:MM:SS:FF(.fff)`` the timecode rate R follows from a second boundary (the frame number wraps:
    ``R = last + step - first``); the times are then ``seconds + frame / R`` and the fps is one over their
    median step (or of their whole span when no row is dropped or repeated), snapped to an integer when
    within 0.01 %.
    """
    parsed = _parsed(codes)
    if len(parsed) < 2 or any(p is None for p in parsed):
        return None
    if all(p[1] is None for p in parsed):
        t = _across_midnight(np.array([p[0] for p in parsed], dtype=np.float64))
    else:
        R = _timecode_rate(parsed)
        if R is None:
            return None
        s = _across_midnight(np.array([p[0] for p in parsed], dtype=np.float64))
        t = s + np.array([p[1] for p in parsed], dtype=np.float64) / R
    dt = np.diff(t)
    if not np.any(dt > 0):
        return None
    med = float(np.median(dt[dt > 0]))
    if np.all(np.abs(dt - med) < 0.5 * med):  # no dropped or repeated rows: the whole span is more precise
        med = float(t[-1] - t[0]) / (t.size - 1)
    fps = 1.0 / med
    if abs(fps - round(fps)) <= 1e-4 * fps:
        fps = float(round(fps))
    return fps


def _earlier(tc, prev) -> bool:
    """True when timecode `tc` comes before `prev` (parse_timecode's pairs), a take crossing midnight aside
    (23:59:59 -> 00:00:00 runs on). Equal codes are not earlier: a repeated row is the recorder's, kept."""
    if (tc[1] is None) != (prev[1] is None):
        return False  # two timecode forms: the rate check (fps_from_timecodes) decides
    if prev[0] >= 23 * 3600 and tc[0] < 3600:
        return False
    return (tc[0], tc[1] or 0.0) < (prev[0], prev[1] or 0.0)


def read_arkit_csv(path) -> tuple[list[str], np.ndarray, float | None]:
    """Read a Live Link Face / ARKit CSV -> (names, weights (F, K), fps); see read_arkit_rows."""
    names, W, fps, _ = read_arkit_rows(path)
    return names, W, fps


def read_arkit_rows(path) -> tuple[list[str], np.ndarray, float | None, list]:
    """Read a Live Link Face / ARKit CSV -> (names, weights (F, K), fps, timecodes (F,) as parse_timecode's
    pairs, for timecode_start).

    The header is ``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,...,RightEyeRoll``: the
    names are every column after Timecode (and BlendShapeCount, when present), in file order, spelt as in
    the file (the last nine are head and eye rotations; see ARKIT_POSE_COLUMNS). fps is derived from the
    timecodes (see fps_from_timecodes), None when they do not tell.

    BlendShapeCount, when the header has it, is checked on every row: the app writes the number of value
    columns after it (61: the 52 shapes and the nine rotations), so a row whose count differs (a column added
    or dropped by a tool that did not update it, a value pasted in the wrong column) is refused, naming the
    line and the field.
    """
    path = fspath(path)
    require_file(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            lines = f.read().splitlines()
    except UnicodeDecodeError as e:
        raise format_error(path, f"not a UTF-8 text file ({e})") from None
    k = 0
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k == len(lines):
        raise format_error(path, "empty file (expected a 'Timecode,BlendShapeCount,...' header)")
    header = [h.strip() for h in lines[k].split(",")]
    if header[0].lower() != "timecode":
        raise format_error(path, f"line {k + 1}: the first column is '{header[0]}', expected 'Timecode' "
                                 "(a Live Link Face / ARKit CSV)")
    first = 2 if len(header) > 1 and header[1].lower() == "blendshapecount" else 1
    names = header[first:]
    if not names or any(not n for n in names):
        raise format_error(path, f"line {k + 1}: the header has an empty or no weight column name")
    dup = [n for n in names if names.count(n) > 1]
    if dup:
        raise format_error(path, f"line {k + 1}: column '{dup[0]}' appears twice")
    count = str(len(names))  # the BlendShapeCount every row must carry (when the header has the column)
    codes, rows = [], []
    for lineno in range(k + 2, len(lines) + 1):
        line = lines[lineno - 1]
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise format_error(path, f"line {lineno}: {len(cells)} fields, the header has {len(header)} "
                                     "(truncated or malformed row)")
        tc = parse_timecode(cells[0])
        if tc is None:
            raise format_error(path, f"line {lineno}, column 1 (Timecode): {cells[0]!r} is not a timecode "
                                     "like 01:02:03:04.567")
        if codes and _earlier(tc, codes[-1]):
            raise format_error(path, f"line {lineno}, column 1 (Timecode): {cells[0].strip()!r} is earlier than "
                                     "the row before it (rows out of order)")
        try:
            vals = np.array(cells[first:], dtype=np.float64)  # fast path; the loop below explains a failure
            if not np.all(np.isfinite(vals)) or "_" in line:  # float() reads "0_5" as 5: not a CSV number
                raise ValueError
        except ValueError:
            vals = np.empty(len(names))
            for j, cell in enumerate(cells[first:]):
                try:
                    if "_" in cell:
                        raise ValueError
                    vals[j] = float(cell)
                except ValueError:
                    raise format_error(path, f"line {lineno}, column {first + j + 1} ({names[j]}): {cell!r} "
                                             "is not a number") from None
                if not np.isfinite(vals[j]):
                    raise format_error(path, f"line {lineno}, column {first + j + 1} ({names[j]}): not finite")
        if first == 2 and cells[1] != count:  # the exact text is the fast path; the check explains the rest
            _check_blend_shape_count(path, lineno, cells[1], len(names))
        codes.append(tc)
        rows.append(vals)
    if not rows:
        raise format_error(path, "no data rows after the header")
    return names, np.array(rows), fps_from_timecodes(codes), codes


def _check_blend_shape_count(path, lineno: int, cell: str, n_values: int) -> None:
    """A row's BlendShapeCount cell must be the integer n_values (the columns after it), as the app writes."""
    text = cell.strip()
    if not re.fullmatch(r"[+]?\d+", text):
        raise format_error(path, f"line {lineno}, column 2 (BlendShapeCount): {cell!r} is not a count of blend "
                                 "shapes")
    if int(text) != n_values:
        raise format_error(path, f"line {lineno}, column 2 (BlendShapeCount): {int(text)} blend shapes, but the "
                                 f"header has {n_values} value columns after it (a column added or dropped?)")


def write_arkit_csv(path, names, weights, fps: float, start: float = 0.0, precision: int = 9,
                    decimals: int | None = None, rate: int | None = None) -> None:
    """Write a weight track (F, K) as a Live Link Face style CSV (atomically): header
    ``Timecode,BlendShapeCount,<names in Live Link spelling>`` (see arkit_csv_name), one row per frame with a
    ``HH:MM:SS:FF.fff`` timecode at `rate` timecode frames per second (default round(fps)), starting `start`
    seconds into the day (timecode_start gives both for a take read from a file). Cells have `precision`
    significant digits, or with `decimals` that many fixed decimals (as the app writes)."""
    p = fspath(path)
    names = [str(n) for n in names]
    W = array(weights, "weights", (None, len(names)))
    fps = positive_number(fps, "fps")
    cols = [arkit_csv_name(n) if n not in ARKIT_POSE_COLUMNS else n for n in names]
    if len(set(cols)) != len(cols):
        raise InvalidArgumentError("names: two shapes have the same Live Link spelling")
    if rate is None:
        rate = max(1, round(fps))
    elif isinstance(rate, bool) or not isinstance(rate, (int, np.integer)) or rate < 1:
        raise InvalidArgumentError(f"rate must be a whole number of timecode frames per second >= 1, got {rate!r}")
    start = float(start)
    if not np.isfinite(start) or start < 0:
        raise InvalidArgumentError(f"start must be a time of day in seconds >= 0, got {start!r}")
    if decimals is not None:
        W = np.where(np.abs(W) < 0.5 * 10.0 ** -decimals, 0.0, W)  # no "-0.00000000"
    fmt = ",".join([f"%.{precision}g" if decimals is None else f"%.{decimals}f"] * len(names))
    with atomic_open(p, "w", encoding="utf-8", newline="") as f:
        f.write("Timecode,BlendShapeCount," + ",".join(cols) + "\n")
        for i, row in enumerate(W):
            # in thousandths of a timecode frame (the .fff written), so a time a rounding error below a whole
            # second is written as that second's frame 0, never as frame -0.000 or 60.000 of the one before
            ticks = round((start + i / fps) * rate * 1000)
            whole, milli = divmod(ticks, rate * 1000)
            h, rem = divmod(whole, 3600)
            m, sec = divmod(rem, 60)
            f.write(f"{h:02d}:{m:02d}:{sec:02d}:{milli / 1000:06.3f},{len(names)}," + fmt % tuple(row.tolist())
                    + "\n")


def read_weights_npz(path) -> tuple[list[str], np.ndarray, float | None]:
    """Read a weight track npz (``weights`` (F, K), ``names`` (K,), optional ``fps``) -> (names, W, fps)."""
    path = fspath(path)
    require_file(path)
    try:
        with np_load(path) as z:
            for key in ("weights", "names"):
                if key not in z.files:
                    raise format_error(path, f"field '{key}' is missing (a weight track needs 'weights' and "
                                             "'names')")
            W = z["weights"]
            names = [str(n) for n in z["names"]]
            fps = float(z["fps"]) if "fps" in z.files else None
    except Exception as e:
        if isinstance(e, InvalidArgumentError):
            raise
        raise format_error(path, f"not a readable weight-track .npz ({e})") from None
    if W.dtype.kind not in "biuf":  # complex (the imaginary parts were dropped), strings: not weights
        raise format_error(path, f"field 'weights' must be numbers, got {W.dtype}")
    W = np.asarray(W, dtype=np.float64)
    if W.ndim != 2 or W.shape[1] != len(names) or W.shape[0] == 0:
        raise format_error(path, f"field 'weights' has shape {W.shape}; expected (F >= 1, {len(names)}) to match "
                                 "'names'")
    dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if dup is not None:  # two columns for one channel: which one drives the shape?
        raise format_error(path, f"field 'names': channel '{dup}' appears twice")
    if not np.all(np.isfinite(W)):
        raise format_error(path, f"field 'weights'{[int(i) for i in np.argwhere(~np.isfinite(W))[0]]} is not "
                                 "finite")
    if fps is not None and (not np.isfinite(fps) or fps <= 0):
        raise format_error(path, f"field 'fps' = {fps} is not a positive frame rate")
    return names, W, fps


def is_arkit_csv(path) -> bool:
    """True when the first non-empty line of a CSV starts with 'Timecode'."""
    try:
        p = fspath(path)
        require_file(p)  # before open: a FIFO named .csv would block here
        with open(p, encoding="utf-8-sig") as f:
            for line in f:
                if line.strip():
                    return line.split(",", 1)[0].strip().lower() == "timecode"
    except (OSError, UnicodeDecodeError):
        return False
    return False


def load_weights(path, target_names=None, mapping=None, fps: float | None = None, clip: bool | None = None,
                 strict: bool = False) -> tuple[list[str], np.ndarray, float]:
    """Read a weight track (Live Link Face / ARKit ``.csv`` or ``.npz``) -> (names, weights (F, K), fps),
    mapped onto `target_names` (a rig's shape names) when given (see map_weights); `fps` overrides the
    file's rate and is required when the file has none."""
    p = fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if ext == ".npz":
        names, W, rate = read_weights_npz(p)
    elif ext in (".csv", ".txt"):
        names, W, rate = read_arkit_csv(p)
    else:
        raise InvalidArgumentError(f"{p}: unknown weight-track extension '{ext}' (expected .csv or .npz)")
    if fps is not None:
        rate = float(fps)
    if rate is None:
        field = ("Timecode: the frame rate cannot be derived from the timecodes (one time only, or HH:MM:SS:FF "
                 "codes within one second)" if ext != ".npz" else "field 'fps' is missing")
        raise InvalidArgumentError(f"{p}: {field}; pass fps=")
    if target_names is not None:
        _warn_unmatched(p, names, target_names, mapping, strict)
        W = map_weights(names, W, target_names, mapping, clip, strict)
        names = [str(t) for t in target_names]
    return names, W, rate


class UnmatchedChannelsWarning(UserWarning):
    """Channels of a weight track that drive no shape of the rig (issued once per file, with the list)."""


def unmatched_channels(source_names, target_names, mapping=None) -> list[str]:
    """The channels of `source_names` that drive no shape of `target_names` (see mapping_matrix), leaving out
    the head and eye pose columns of a Live Link CSV (not shapes: they pass through it untouched) and the
    channels a mapping lists under ``_unmapped``."""
    G = mapping_matrix(source_names, target_names, mapping)
    skip = set(ARKIT_POSE_COLUMNS) | (_load_mapping(mapping)[1] if mapping is not None else set())
    return [str(n) for n, row in zip(source_names, G) if not row.any() and str(n) not in skip]


def _warn_unmatched(path, names, target_names, mapping, strict) -> None:
    if strict:
        return  # mapping_matrix refuses them instead
    left = unmatched_channels(names, target_names, mapping)
    if left:
        warnings.warn(f"{path}: {len(left)} channel(s) match no shape of the rig and are ignored: "
                      f"{', '.join(left)}", UnmatchedChannelsWarning, stacklevel=3)


# ---------------------------------------------------------------- rig shapes


def read_shapes(neutral_obj=None, shapes=None) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """Read a blendshape rig -> (neutral (n, 3), faces (m, 3) int64, names (K,), deltas (K, n, 3)).

    neutral_obj : the neutral mesh OBJ (its faces are the rig's faces). May be None when `shapes` is an npz
        with ``neutral`` and ``faces``.
    shapes : a dict name -> OBJ path (deltas = shape - neutral); a folder of OBJs named by shape (``*.obj``,
        sorted by name, the neutral OBJ itself left out); or an ``.npz`` with ``names`` (K,) and ``deltas``
        (K, n, 3) and optionally ``neutral``/``faces`` (like ICT's blendshapes.npz; with `neutral_obj` the
        OBJ's positions and faces are used).
    """
    if shapes is None:
        raise InvalidArgumentError("shapes is required: a dict name -> OBJ path, a folder of OBJs or an .npz")
    neutral = faces = None
    npath = None
    if neutral_obj is not None:
        npath = fspath(neutral_obj, "neutral_obj")
        neutral, faces = read_obj(npath)
    if isinstance(shapes, Mapping):
        items = [(str(k), fspath(v, f"shapes['{k}']")) for k, v in shapes.items()]
        if not items:
            raise InvalidArgumentError("shapes is an empty mapping")
        return _from_objs(npath, neutral, faces, items)
    sp = fspath(shapes, "shapes")
    if os.path.isdir(sp):
        skip = os.path.realpath(npath) if npath else None
        files = sorted(f for f in os.listdir(sp) if f.lower().endswith(".obj")
                       and os.path.realpath(os.path.join(sp, f)) != skip)
        if not files:
            raise InvalidArgumentError(f"shapes: the folder {sp} holds no .obj files")
        return _from_objs(npath, neutral, faces, [(os.path.splitext(f)[0], os.path.join(sp, f)) for f in files])
    if sp.lower().endswith(".npz"):
        require_file(sp)
        try:
            with np_load(sp) as z:
                for key in ("names", "deltas"):
                    if key not in z.files:
                        raise format_error(sp, f"field '{key}' is missing (a shape npz needs 'names' and 'deltas')")
                names = [str(n) for n in z["names"]]
                D = np.asarray(z["deltas"], dtype=np.float64)
                zn = np.asarray(z["neutral"], dtype=np.float64) if "neutral" in z.files else None
                zf = np.asarray(z["faces"]) if "faces" in z.files else None
        except Exception as e:
            if isinstance(e, InvalidArgumentError):
                raise
            raise format_error(sp, f"not a readable shape .npz ({e})") from None
        if D.ndim != 3 or D.shape[0] != len(names) or D.shape[2] != 3:
            raise format_error(sp, f"field 'deltas' has shape {D.shape}; expected (K={len(names)}, n, 3)")
        if not np.all(np.isfinite(D)):
            raise format_error(sp, f"field 'deltas'{list(np.argwhere(~np.isfinite(D))[0])} is not finite")
        if neutral is None:
            if zn is None or zf is None:
                raise InvalidArgumentError(f"{sp} has no 'neutral'/'faces' fields: pass neutral_obj")
            if zn.shape != D.shape[1:]:
                raise format_error(sp, f"field 'neutral' has shape {zn.shape}, deltas are {D.shape}")
            if zf.ndim != 2 or zf.shape[1] != 3 or not np.issubdtype(zf.dtype, np.integer):
                raise format_error(sp, f"field 'faces' must be integer (m, 3), got {zf.dtype} {zf.shape}")
            if zf.size and (zf.min() < 0 or zf.max() >= zn.shape[0]):
                raise format_error(sp, f"field 'faces' indexes vertices outside [0, {zn.shape[0]})")
            neutral, faces = zn, zf.astype(np.int64)
        elif neutral.shape != D.shape[1:]:
            raise InvalidArgumentError(f"{npath} has {neutral.shape[0]} vertices but the deltas of {sp} have "
                                       f"{D.shape[1]}")
        return neutral, faces, names, D
    raise InvalidArgumentError(f"shapes: {sp} is neither a folder of OBJs nor an .npz file")


def _from_objs(npath, neutral, faces, items):
    if neutral is None:
        raise InvalidArgumentError("neutral_obj is required with OBJ shapes")
    names, deltas = [], []
    for name, p in items:
        V, _ = read_obj(p)
        if V.shape != neutral.shape:
            raise InvalidArgumentError(f"{p}: shape '{name}' has {V.shape[0]} vertices, the neutral {npath} "
                                       f"has {neutral.shape[0]}")
        names.append(name)
        deltas.append(V - neutral)
    return neutral, faces, names, np.stack(deltas)


def load_rig(neutral_obj=None, shapes=None, marker_vertices=None, layout=None):
    """A cgp.Rig from a rig file (``load_rig("rig.npz")``, written by Rig.save), or from a neutral OBJ plus
    shapes (see read_shapes for the accepted forms)."""
    if shapes is None and neutral_obj is not None and str(fspath(neutral_obj, "path")).lower().endswith(".npz"):
        if marker_vertices is not None or layout is not None:
            raise InvalidArgumentError("load_rig(path.npz) reads the markers and layout from the file; "
                                       "marker_vertices and layout must not be given")
        return read_rig(neutral_obj)
    neutral, faces, names, deltas = read_shapes(neutral_obj, shapes)
    return Rig(neutral, faces, names, deltas, marker_vertices=marker_vertices, layout=layout)
