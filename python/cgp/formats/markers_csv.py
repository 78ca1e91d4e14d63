"""CSV marker files: one row per frame, columns ``name_x,name_y,name_z`` per marker.

Written as::

    # cgp markers
    # units: mm
    # fps: 30
    frame,brow_inner_L_x,brow_inner_L_y,brow_inner_L_z,...
    0,12.5,40.25,88.0,...

Reading accepts the header with or without a leading ``frame`` or ``time`` column (a time column in seconds
gives the frame rate), comment lines (``#``) anywhere before the header, of which ``# units: U`` and
``# fps: R`` are understood (and ``# frames: F``, which libcgp writes to detect a truncated file), and the options `units=` / `fps=` for files without them. Names are kept; regions
are not stored (give a `layout=` to assign them).
"""

from __future__ import annotations

import csv
import io

import numpy as np

from ..errors import InvalidArgumentError
from ..layout import MarkerLayout
from ..sequence import Sequence
from ._io import atomic_open, format_error, fspath, read_text
from .npz import with_layout

_LEAD = {"frame": "frame", "frames": "frame", "index": "frame", "time": "time", "t": "time", "time_s": "time",
         "seconds": "time", "timestamp": "time"}


def save_markers_csv(seq: Sequence, path, precision: int = 17) -> None:
    """Write the markers of `seq` as CSV (with units and fps comment lines and a frame column), atomically.
    precision : significant digits (17 keeps float64 values exactly)."""
    if not isinstance(seq, Sequence):
        raise TypeError("seq must be a cgp.Sequence")
    path = fspath(path)
    if not isinstance(precision, int) or not 1 <= precision <= 17:
        raise InvalidArgumentError(f"precision must be an int in [1, 17], got {precision!r}")
    for n in seq.layout.names:
        if any(ch in n for ch in "\r\n"):
            raise InvalidArgumentError(f"marker name {n!r} holds a line break and cannot be written to CSV")
    fmt = f"%.{precision}g"
    with atomic_open(path, "w", newline="", encoding="utf-8") as f:
        f.write("# cgp markers\n")
        f.write(f"# units: {seq.units}\n")
        f.write(f"# fps: {seq.fps!r}\n")
        f.write(f"# frames: {seq.n_frames}\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["frame"] + [f"{n}_{a}" for n in seq.layout.names for a in "xyz"])
        flat = seq.markers.reshape(seq.n_frames, -1)
        row_fmt = "%d," + ",".join([fmt] * flat.shape[1]) + "\n"
        for i, row in enumerate(flat):
            f.write(row_fmt % ((i,) + tuple(row.tolist())))


def _comment(line: str, meta: dict) -> None:
    body = line.lstrip("#").strip()
    if ":" in body:
        k, v = body.split(":", 1)
        k = k.strip().lower()
        if k in ("units", "unit", "fps", "rate", "frame_rate", "frames"):
            meta[{"unit": "units", "rate": "fps", "frame_rate": "fps"}.get(k, k)] = v.strip()


def _parse_cells(path, lineno, cells, cols, first_col):
    vals = np.empty(len(cells))
    for j, cell in enumerate(cells):
        cell = cell.strip()
        if cell == "" or cell.lower() in ("nan", "na"):
            vals[j] = np.nan
            continue
        try:
            if "_" in cell:  # float() reads "0_5" as 5: not a CSV number
                raise ValueError
            vals[j] = float(cell)
        except ValueError:
            raise format_error(path, f"line {lineno}, column {j + first_col} ({cols[j]}): {cell!r} is not a "
                                     "number") from None
        if not np.isfinite(vals[j]):
            raise format_error(path, f"line {lineno}, column {j + first_col} ({cols[j]}): {cell!r} is not finite")
    return vals


def _records(reader, path, first_line: int):
    """The rows of a csv.reader, its csv.Error (a field over csv.field_size_limit(), 128 KiB) a FileFormatError
    naming the line."""
    while True:
        try:
            rec = next(reader)
        except StopIteration:
            return
        except csv.Error as e:
            raise format_error(path, f"line {first_line + reader.line_num - 1}: {e}") from None
        yield rec


def load_markers_csv(path, layout: MarkerLayout | None = None, units: str | None = None,
                     fps: float | None = None, missing: str = "error", neutral: int = 0) -> Sequence:
    """Read a CSV marker file into a Sequence (regions unassigned unless `layout` is given).

    units : the unit when the file has no ``# units:`` line (default "mm"); a different value from the file's
        is refused. fps : the frame rate when the file has no ``# fps:`` line (a different value is refused);
        without either, a time column (seconds) gives it.
    missing : "error" refuses empty/NaN cells naming line and column; "interpolate" fills them linearly.
    """
    path = fspath(path)
    if missing not in ("error", "interpolate"):
        raise InvalidArgumentError(f"missing must be 'error' or 'interpolate', got {missing!r}")
    text = read_text(path)
    lines = text.splitlines()
    meta: dict = {}
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith("#")):
        if lines[k].lstrip().startswith("#"):
            before = dict(meta)
            _comment(lines[k], meta)
            for key, value in meta.items():  # the last of two would win silently ('# units: m' after 'mm')
                if key in before and before[key] != value:
                    raise format_error(path, f"line {k + 1}: '# {key}: {value}' contradicts '# {key}: "
                                             f"{before[key]}' above it")
        k += 1
    if k == len(lines):
        raise format_error(path, "no header line (expected 'frame,name_x,name_y,name_z,...')")
    header_line = k + 1
    try:
        header = [h.strip() for h in next(csv.reader([lines[k]]))]
    except csv.Error as e:  # e.g. a field over csv.field_size_limit() (128 KiB)
        raise format_error(path, f"line {header_line}: {e}") from None
    lead = _LEAD.get(header[0].lower()) if header else None
    cols = header[1:] if lead else header
    if len(cols) == 0 or len(cols) % 3:
        raise format_error(path, f"line {header_line}: header has {len(cols)} coordinate columns; expected "
                                 "three per marker (name_x,name_y,name_z)")
    names = []
    for j in range(0, len(cols), 3):
        trio = cols[j:j + 3]
        stems = [c[:-2] for c in trio]
        sfx = [c[-2:].lower() for c in trio]
        if sfx != ["_x", "_y", "_z"] or len(set(stems)) != 1 or not stems[0]:
            col = j + (2 if lead else 1)
            raise format_error(path, f"line {header_line}, column {col}: expected 'name_x,name_y,name_z', "
                                     f"got {','.join(trio)}")
        names.append(stems[0])
    ncol = len(header)
    rows, times, leads = [], [], []  # leads: (line, frame number or time) of each row, checked for order below
    reader = csv.reader(io.StringIO("\n".join(lines[k + 1:])))
    for i, rec in enumerate(_records(reader, path, header_line + 1)):
        lineno = header_line + 1 + i
        if not rec or (len(rec) == 1 and not rec[0].strip()):
            continue
        if rec[0].lstrip().startswith("#"):
            continue
        if len(rec) != ncol:
            raise format_error(path, f"line {lineno}: {len(rec)} fields, the header has {ncol} "
                                     "(truncated or malformed row)")
        cells = rec[1:] if lead else rec
        try:
            vals = np.array(cells, dtype=np.float64)  # fast path; the loop below explains a failure
            if not np.all(np.isfinite(vals)):
                raise ValueError
        except ValueError:
            vals = _parse_cells(path, lineno, cells, cols, 2 if lead else 1)
        if lead == "time":
            try:
                times.append(float(rec[0]))
            except ValueError:
                raise format_error(path, f"line {lineno}, column 1 (time): {rec[0]!r} is not a number") from None
            leads.append((lineno, times[-1]))
        elif lead == "frame":
            try:
                number = float(rec[0])
                if not number.is_integer():
                    raise ValueError
            except ValueError:
                raise format_error(path, f"line {lineno}, column 1 (frame): {rec[0]!r} is not a frame "
                                         "number") from None
            leads.append((lineno, number))
        rows.append(vals)
    if not rows:
        raise format_error(path, "no data rows after the header")
    for (_, a), (line, b) in zip(leads, leads[1:]):
        if not b > a:  # rows are read in file order: one out of order or repeated would move a frame in time
            raise format_error(path, f"line {line}, column 1 ({lead}): {b:g} does not follow {a:g} on the row "
                                     "before it (rows out of order or repeated)")
    if "frames" in meta:
        try:
            expected = int(meta["frames"])
        except ValueError:
            raise format_error(path, f"'# frames: {meta['frames']}' is not an integer") from None
        if expected != len(rows) or not text.endswith(("\n", "\r")):
            raise format_error(path, f"truncated: '# frames: {expected}' but {len(rows)} data rows"
                                     + ("" if expected != len(rows) else ", the last one incomplete"))
    X = np.array(rows).reshape(len(rows), len(names), 3)
    bad = np.isnan(X).any(axis=2)
    if bad.any():
        if missing == "error":
            f_, m = np.argwhere(bad)[0]
            raise format_error(path, f"marker '{names[m]}' has an empty or NaN value in data row {f_} "
                                     f"({int(bad.sum())} gaps in all); pass missing='interpolate' to fill gaps")
        t = np.arange(X.shape[0], dtype=np.float64)
        for m in np.flatnonzero(bad.any(axis=0)):
            ok = ~bad[:, m]
            if not ok.any():
                raise format_error(path, f"marker '{names[m]}' is empty in every row")
            for d in range(3):
                X[:, m, d] = np.interp(t, t[ok], X[ok, m, d])
    file_units = meta.get("units") or None
    if file_units and units is not None and units != file_units:
        raise InvalidArgumentError(f"{path}: the file says '# units: {file_units}' but units={units!r} was given")
    file_units = file_units or units or "mm"
    rate = None
    if "fps" in meta:
        try:
            rate = float(meta["fps"])
        except ValueError:
            raise format_error(path, f"'# fps: {meta['fps']}' is not a number") from None
        if fps is not None and float(fps) != rate:
            raise InvalidArgumentError(f"{path}: the file says '# fps: {meta['fps']}' but fps={fps!r} was given")
    elif fps is not None:
        rate = fps
    elif len(times) >= 2:
        dt = np.diff(times)
        if not np.all(dt > 0):
            raise format_error(path, "the time column does not increase")
        rate = 1.0 / float(np.median(dt))
    if rate is None:
        raise InvalidArgumentError(f"{path}: no frame rate in the file (no '# fps:' line or time column); "
                                   "pass fps=")
    try:
        seq = Sequence(X, MarkerLayout(names), rate, neutral=neutral, units=file_units)
    except (InvalidArgumentError, TypeError) as e:
        raise format_error(path, f"line {header_line}: {e}") from None
    if layout is not None:
        seq = with_layout(seq, layout, path)
    return seq


def is_markers_csv_header(first_line: str) -> bool:
    """True when a CSV header line looks like a marker file (coordinate triples), not an ARKit weight file."""
    cells = [c.strip() for c in first_line.split(",")]
    return len(cells) >= 3 and cells[-1].lower().endswith("_z")
