"""The edits file: an animator's key-frame edits (the 'after' side of the editing pairs), so a studio session
can be saved and resumed, and `cgp edit --edits` can run the same edits in a batch.

A numpy `.npz` (no pickles). Fields (format version 1):

================  ===========  ================================================================
``format``        str          "cgp.edits"
``version``       int64 ()     1; a file with a newer version is refused (FileVersionError)
``frames``        int64 (K,)   the edited frames, increasing
``markers``       f8 (K,M,3)   their edited markers, in the sequence's units
``marker_names``  str (M,)     the layout's marker names: a file of another layout is refused
================  ===========  ================================================================

A bare npz with just ``frames`` and ``markers`` (the CLI's older edits format) is read too.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..layout import MarkerLayout
from .._arrays import MAX_MAGNITUDE, array
from ..errors import FileFormatError
from ._io import atomic_open, check_npz_format, format_error, fspath, open_npz, verify_npz

FORMAT_NAME = "cgp.edits"
FORMAT_VERSION = 1


def save_edits(path, edits: Mapping[int, np.ndarray], layout: MarkerLayout) -> None:
    """Write `edits` (frame -> edited markers (M, 3), e.g. EditSession.edits) atomically."""
    path = fspath(path)
    if not isinstance(layout, MarkerLayout):
        raise TypeError("layout must be a cgp.MarkerLayout")
    if not isinstance(edits, Mapping):
        raise TypeError("edits must be a mapping frame -> markers (M, 3)")
    frames = sorted(int(f) for f in edits)
    M = len(layout)
    markers = np.zeros((len(frames), M, 3))
    for k, f in enumerate(frames):
        markers[k] = array(edits[f], f"edits[{f}]", (M, 3))
    with atomic_open(path, "wb", verify=verify_npz) as fh:
        np.savez(fh, format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION, dtype=np.int64),
                 frames=np.array(frames, dtype=np.int64), markers=markers,
                 marker_names=np.array(list(layout.names)))


def load_edits(path, layout: MarkerLayout | None = None, n_frames: int | None = None) -> dict[int, np.ndarray]:
    """Read an edits file: frame -> edited markers (M, 3), in frame order.

    layout, n_frames : the sequence the edits are for; with them the marker names (when the file has them),
        the marker count and the frame range are checked. Raises FileFormatError naming the file and the
        field, FileVersionError for a file from a newer libcgp.
    """
    path = fspath(path)
    z = open_npz(path)
    try:
        with z:
            if "frames" not in z.files or "markers" not in z.files:
                raise format_error(path, "an edits file needs 'frames' (K,) and 'markers' (K, M, 3)")
            if "format" in z.files:  # the bare older CLI format has none
                check_npz_format(z, path, FORMAT_NAME, FORMAT_VERSION, "edits file")
            frames, markers = z["frames"], z["markers"]
            names = [str(n) for n in z["marker_names"]] if "marker_names" in z.files else None
    except FileFormatError:
        raise
    except Exception as e:  # noqa: BLE001 - zipfile (a bad CRC), zlib, numpy header errors of a damaged member
        raise format_error(path, f"damaged or truncated .npz file ({type(e).__name__}: {e})") from None
    if frames.ndim != 1 or frames.dtype.kind not in "iu":
        raise format_error(path, f"field 'frames' must be integers (K,), got {frames.dtype} {frames.shape}")
    if markers.ndim != 3 or markers.shape[0] != len(frames) or markers.shape[2] != 3 or \
            markers.dtype.kind not in "fiu":
        raise format_error(path, f"field 'markers' must be numbers ({len(frames)}, M, 3), got {markers.dtype} "
                                 f"{markers.shape}")
    if len(np.unique(frames)) != len(frames):
        raise format_error(path, "field 'frames' lists a frame twice")
    if not np.all(np.isfinite(markers)):
        raise format_error(path, "field 'markers' holds NaN or Inf")
    if markers.size and np.abs(markers).max() >= MAX_MAGNITUDE:
        raise format_error(path, f"field 'markers' holds values of magnitude >= {MAX_MAGNITUDE:g} (their squares "
                                 "would overflow)")
    if names is not None and len(names) != markers.shape[1]:
        raise format_error(path, f"field 'marker_names' has {len(names)} names for {markers.shape[1]} markers")
    if layout is not None:
        if markers.shape[1] != len(layout):
            raise format_error(path, f"the edits have {markers.shape[1]} markers, the sequence {len(layout)}")
        if names is not None and names != list(layout.names):
            diff = next(k for k, (a, b) in enumerate(zip(names, layout.names)) if a != b)
            raise format_error(path, f"the edits are for another marker layout (marker {diff} is "
                                     f"{names[diff]!r} there, {layout.names[diff]!r} here)")
    if n_frames is not None and len(frames) and not (0 <= frames.min() and frames.max() < n_frames):
        bad = int(frames.max() if frames.max() >= n_frames else frames.min())
        raise format_error(path, f"frame {bad} is outside the sequence's {n_frames} frames")
    order = np.argsort(frames, kind="stable")
    return {int(frames[k]): np.array(markers[k], dtype=np.float64) for k in order}
