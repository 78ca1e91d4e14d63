"""File formats: load and save sequences by extension, blendshape rigs and weight tracks, meshes.

==========  ==================================================  =======================================
extension   load_sequence                                      save_sequence
==========  ==================================================  =======================================
``.npz``    native sequence file (npz.py); or a weight track   native sequence file; a take read with
            (``weights``, ``names``, ``fps``) with ``rig=``    ``rig=``: its weight track
``.c3d``    C3D markers via ezc3d (c3d.py)                     C3D markers
``.csv``    marker CSV (markers_csv.py); or a Live Link Face   marker CSV; a take read with ``rig=``:
            / ARKit CSV (``Timecode,...``) with ``rig=``       its weights, a Live Link CSV over the take
``.glb``    --                                                 glTF 2.0 mesh animation (gltf.py); a take
                                                               read with ``rig=``: the rig's morph targets
``.obj``    --                                                 the mesh: one OBJ, or one per frame with a
                                                               ``{}`` / ``%d`` pattern (obj.py)
==========  ==================================================  =======================================

Rig weights (a sequence read through a rig keeps ``seq.rig``, ``seq.weights``, ``seq.weights_path`` and, for a
Live Link CSV, ``seq.take`` and ``seq.timecode``) are written by ``save_weights(path, rig, weights, fps, take=,
base_weights=, timecode=)``: ``.csv`` a Live Link Face CSV over its take (weight_tracks.py), or a new one from
the take's start timecode, ``.npz`` a weight track, ``.glb`` the rig's own morph targets (gltf.save_rig_glb).
save_sequence and save_result (Sequence.save, Result.save, the CLI) write a take read with ``rig=`` that way
(``.npz`` a weight track too), and its markers formats with ``weights=False`` (see writes_weights). A rig with its markers and layout is one ``.npz`` (rig_file.py: ``Rig.save``,
``cgp.load_rig(path)``).

Key-frame edits (frames and their edited markers) have a file of their own, ``*.edits.npz``: load_edits /
save_edits (edits.py; EditSession.save_edits / load_edits, the studio's Save / Load edits, `cgp edit --edits`).

Every write goes to a temporary file in the same folder and is renamed over the target (os.replace), so a
failed write leaves an existing file untouched. Damaged files raise cgp.errors.FileFormatError (a ValueError)
naming the file and the field or line.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InvalidArgumentError
from ..sequence import Sequence
from ._io import np_load, atomic_open, atomic_path, format_error, fspath
from .blendshapes import (ARKIT_POSE_COLUMNS, arkit_csv_name, canonical_shape_name, fps_from_timecodes,
                          is_arkit_csv, load_rig, load_weights, map_weights, mapping_matrix, parse_timecode,
                          read_arkit_csv, read_arkit_rows, read_shapes, read_weights_npz, timecode_start,
                          write_arkit_csv)
from .c3d import load_c3d, save_c3d
from .edits import load_edits, save_edits
from .gltf import load_glb, pca_morph_encoding, save_glb
from .markers_csv import load_markers_csv, save_markers_csv
from .npz import FORMAT_VERSION, is_sequence_npz, load_npz, save_npz, with_layout
from .obj import mesh_sequence_paths, read_obj, save_mesh_sequence, write_obj

SEQUENCE_READ_EXTENSIONS = (".npz", ".c3d", ".csv")
SEQUENCE_WRITE_EXTENSIONS = (".npz", ".c3d", ".csv", ".glb", ".obj")

#: glTF positions are in metres: Sequence.save(".glb") scales by this factor from Sequence.units.
from ..units import METRES_PER_UNIT, canonical_unit  # noqa: E402  (one table of units, in cgp.units)

_WEIGHT_OPTIONS = ("rig", "mapping", "fps", "clip", "strict", "mesh", "neutral", "units")


def _ext(path: str) -> str:
    return os.path.splitext(path)[1].lower()


def _weights_sequence(path: str, options: dict) -> Sequence:
    unknown = set(options) - set(_WEIGHT_OPTIONS)
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)} for a weight track; expected {list(_WEIGHT_OPTIONS)}")
    rig = options.get("rig")
    if rig is None:
        raise InvalidArgumentError(f"{path} is a blendshape weight track: pass rig=cgp.load_rig(...) to turn it "
                                   "into a sequence")
    _, W, fps = load_weights(path, rig.names, options.get("mapping"), options.get("fps"), options.get("clip"),
                             options.get("strict", False))
    try:
        seq = rig.sequence(W, fps, mesh=options.get("mesh", "rest"), neutral=options.get("neutral", 0))
    except InvalidArgumentError as e:
        if not ("markers[" in str(e) or "markers_out[" in str(e)) or not np.isfinite(W).all():
            raise
        # a finite but huge weight (1e300) whose markers overflow: name the file and the weight, not the array
        f, k = (int(i) for i in np.unravel_index(np.argmax(np.abs(W)), W.shape))
        raise format_error(path, f"frame {f}: weight {rig.names[k]} = {W[f, k]:g} is too large for the rig (its "
                                 "markers overflow)") from None
    seq.units = canonical_unit(options.get("units") or getattr(rig, "units", None) or seq.units)
    seq.weights_path = path  # its .csv / .npz / .glb outputs are weights (writes_weights)
    seq.mapping = options.get("mapping")
    if _ext(path) == ".csv":  # kept so edited weights can be written over the take (formats.save_weights)
        seq.take = read_take(path)
        # at the sequence's rate, which fps= gives when the codes do not tell it (one row, or within a second)
        seq.timecode = timecode_start([row[0] for row in seq.take.rows], seq.fps)
    return seq


def _has_weights(path: str) -> bool:
    try:
        with np_load(path) as z:
            return "weights" in z.files and "names" in z.files
    except Exception:
        return False


def load_sequence(path, **options) -> Sequence:
    """Read a sequence, the format chosen by the extension (see the table in the module doc).

    Options by format: ``.npz`` native: layout. ``.c3d``: layout, units, missing, neutral. Marker ``.csv``:
    layout, units, fps, missing, neutral. Weight tracks (ARKit ``.csv``, weights ``.npz``): rig (required),
    mapping, fps, clip, strict, mesh ("rest" | "frames" | None, as Rig.sequence), neutral, units.
    """
    p = fspath(path)
    ext = _ext(p)
    if ext == ".npz":
        if not is_sequence_npz(p) and os.path.isfile(p) and ("rig" in options or _has_weights(p)):
            return _weights_sequence(p, options)
        return load_npz(p, **options)
    if ext == ".c3d":
        return load_c3d(p, **options)
    if ext == ".csv":
        if is_arkit_csv(p):
            return _weights_sequence(p, options)
        return load_markers_csv(p, **options)
    raise InvalidArgumentError(f"{p}: unknown sequence extension '{ext}'; expected one of "
                               f"{list(SEQUENCE_READ_EXTENSIONS)}")


#: the outputs of a rig take that hold its weights (save_weights): a Live Link CSV (over the take it was read
#: from), a weight track .npz, a .glb with the rig's own morph targets
WEIGHT_EXTENSIONS = (".csv", ".npz", ".glb")


def writes_weights(seq: Sequence, path, weights: bool | None = None) -> bool:
    """Whether saving `seq` (or a result of it) to `path` writes rig weights rather than markers / meshes.
    weights=None: when the sequence was read from a weight track with ``rig=`` (seq.weights_path) and the
    extension is a weight output (WEIGHT_EXTENSIONS), as `cgp convert/edit/transfer --rig` write; False:
    never; True: always (needs a rig sequence and a weight output)."""
    if weights not in (None, True, False):
        raise InvalidArgumentError(f"weights must be None, True or False, got {weights!r}")
    ext = _ext(fspath(path))
    if weights is None:
        return seq.weights_path is not None and seq.rig is not None and ext in WEIGHT_EXTENSIONS
    if weights and (seq.rig is None or ext not in WEIGHT_EXTENSIONS):
        raise InvalidArgumentError(f"{fspath(path)}: weights=True needs a sequence made from a rig's weights and a "
                                   f"weight output ({', '.join(WEIGHT_EXTENSIONS)})" if seq.rig is not None
                                   else f"{fspath(path)}: weights=True: the sequence has no rig (seq.rig) to "
                                        "write weights of")
    return bool(weights)


def _save_rig_weights(seq: Sequence, path: str, weights) -> None:
    """Rig weights (F, K) of `seq` (its own, or a result's) by extension (save_weights): a .csv over the take
    it was read from (the cells the edit changed rewritten), else a new CSV stamped with its timecode."""
    save_weights(path, seq.rig, weights, seq.fps, take=seq.take if _ext(path) == ".csv" else None,
                 base_weights=seq.weights, mapping=seq.mapping, timecode=seq.timecode)


def save_sequence(seq: Sequence, path, weights: bool | None = None, **options) -> None:
    """Write a sequence, the format chosen by the extension (see the table in the module doc); atomic.

    weights: None (default) writes a sequence read from a weight track with ``rig=`` as weights to ``.csv``
    (a Live Link Face CSV over its take), ``.npz`` and ``.glb`` (see writes_weights, save_weights); False the
    markers / mesh formats below; True weights of any rig sequence.

    Options: ``.npz`` compress. ``.csv`` precision. ``.glb`` max_targets, tol, name, scale (needs a mesh
    sequence (F, n, 3), e.g. from the deformer; the key times are frame / seq.fps, the rest frame is
    seq.neutral, positions are converted to metres from seq.units unless `scale` is given).
    ``.obj`` start, precision (a rest mesh gives one OBJ; a mesh sequence needs a ``{}``/``%d`` pattern).
    """
    if not isinstance(seq, Sequence):
        raise TypeError("seq must be a cgp.Sequence")
    p = fspath(path)
    ext = _ext(p)
    if writes_weights(seq, p, weights):
        if options:
            raise TypeError(f"options {sorted(options)} do not apply to weights written to {p}; pass weights=False "
                            "to write the markers / mesh format")
        return _save_rig_weights(seq, p, seq.weights)
    if ext == ".npz":
        return save_npz(seq, p, **options)
    if ext == ".c3d":
        return save_c3d(seq, p, **options)
    if ext == ".csv":
        return save_markers_csv(seq, p, **options)
    if ext in (".glb", ".obj"):
        if not seq.has_mesh:
            raise InvalidArgumentError(f"{p}: the sequence has no mesh to write as '{ext}'")
        if ext == ".glb":
            if not seq.is_mesh_sequence:
                raise InvalidArgumentError(f"{p}: the sequence has only a rest mesh; a .glb animation needs one "
                                           "mesh per frame (F, n, 3)")
            opts = dict(options)
            opts.setdefault("scale", METRES_PER_UNIT.get(seq.units, 1.0))
            save_glb(p, seq.mesh_vertices, seq.faces, fps=seq.fps, rest_frame=seq.neutral, units=seq.units,
                     **opts)
            return None
        if seq.is_mesh_sequence:
            if "{" not in p and "%" not in p:
                raise InvalidArgumentError(f"{p}: a mesh sequence writes one OBJ per frame; give a pattern such "
                                           "as 'out/frame_{:04d}.obj'")
            save_mesh_sequence(p, seq.mesh_vertices, seq.faces, units=seq.units, **options)
            return None
        return write_obj(p, seq.mesh_vertices, seq.faces, units=seq.units, **options)
    raise InvalidArgumentError(f"{p}: unknown sequence extension '{ext}'; expected one of "
                               f"{list(SEQUENCE_WRITE_EXTENSIONS)}")


def result_sequence(seq: Sequence, result, compact: bool = False) -> Sequence:
    """The edited sequence of a result of `seq`: the result's markers, with its meshes (F, n, 3) when it has
    them and not `compact`, else the take's rest mesh; the take's layout, rate, neutral frame and units (a cm
    take stays in cm, and its .glb is scaled to metres from cm). compact: each frame's mesh follows from its
    markers (EditSession.mesh_of), so a .npz with the rest mesh stays the size of the input."""
    mesh = None
    if result.mesh is not None and not compact:
        mesh = (result.mesh, seq.faces)
    elif seq.has_mesh:
        mesh = (seq.rest_vertices, seq.faces)
    return Sequence(result.markers, seq.layout, seq.fps, mesh=mesh,
                    marker_vertices=seq.marker_vertices if mesh is not None else None, neutral=seq.neutral,
                    units=seq.units)


def save_result(result, path, sequence: Sequence | None = None, weights: bool | None = None,
                frames_mesh: bool = False, **options) -> None:
    """Write an edit's result (cgp.Result) by extension, as `cgp edit` / `cgp transfer` write it; atomic.

    The result of a sequence read from a weight track with ``rig=`` writes its edited weights (result.weights)
    as save_sequence writes the sequence's: ``.csv`` a Live Link Face CSV over the input take (only the cells
    the edit changed rewritten), ``.npz`` a weight track, ``.glb`` the rig's own morph targets. Otherwise, or
    with weights=False, the edited sequence (result_sequence): ``.npz`` with the rest mesh unless
    `frames_mesh` (then the result's per-frame meshes), ``.glb`` / ``.obj`` pattern the result's meshes,
    ``.c3d`` / ``.csv`` the markers; `options` as save_sequence's. sequence: the sequence the result was made
    from (default result.sequence, which EditSession.apply and StyleModel.apply set)."""
    seq = sequence if sequence is not None else getattr(result, "sequence", None)
    if not isinstance(seq, Sequence):
        raise InvalidArgumentError("save_result: the result does not know its sequence (made elsewhere than "
                                   "EditSession.apply / StyleModel.apply); pass sequence=")
    if len(result.markers) != seq.n_frames or result.markers.shape[1] != seq.n_markers:
        raise InvalidArgumentError(f"save_result: the result has {result.markers.shape[:2]} frames x markers, the "
                                   f"sequence {seq.n_frames} x {seq.n_markers}")
    p = fspath(path)
    if writes_weights(seq, p, weights):
        if options or frames_mesh:
            raise TypeError(f"options {sorted(options) + (['frames_mesh'] if frames_mesh else [])} do not apply "
                            f"to weights written to {p}; pass weights=False to write the markers / mesh format")
        if result.weights is None:
            raise InvalidArgumentError(f"{p}: the result has no weights (its sequence's rig has no markers?); pass "
                                       "weights=False to write its markers")
        return _save_rig_weights(seq, p, result.weights)
    compact = _ext(p) == ".npz" and not frames_mesh
    save_sequence(result_sequence(seq, result, compact), p, weights=False, **options)


__all__ = [
    "load_sequence", "save_sequence", "SEQUENCE_READ_EXTENSIONS", "SEQUENCE_WRITE_EXTENSIONS",
    "save_result", "result_sequence", "writes_weights", "WEIGHT_EXTENSIONS", "timecode_start", "read_arkit_rows",
    "load_npz", "save_npz", "is_sequence_npz", "with_layout", "FORMAT_VERSION",
    "load_c3d", "save_c3d", "load_markers_csv", "save_markers_csv",
    "read_obj", "write_obj", "save_mesh_sequence", "mesh_sequence_paths",
    "save_glb", "load_glb", "pca_morph_encoding", "METRES_PER_UNIT",
    "load_rig", "read_shapes", "read_arkit_csv", "write_arkit_csv", "read_weights_npz", "load_weights", "map_weights",
    "mapping_matrix", "canonical_shape_name", "arkit_csv_name", "parse_timecode", "fps_from_timecodes",
    "is_arkit_csv", "ARKIT_POSE_COLUMNS", "atomic_path", "atomic_open",
    "save_rig_glb", "read_take", "write_take", "write_weights_npz", "save_weights", "LiveLinkTake", "read_rig",
    "write_live_link_csv", "LIVE_LINK_SHAPES",
]
from .gltf import save_rig_glb  # noqa: E402
from .rig_file import read_rig  # noqa: E402
from .weight_tracks import (LIVE_LINK_SHAPES, LiveLinkTake, read_take, save_weights, write_live_link_csv,  # noqa: E402
                            write_take, write_weights_npz)
