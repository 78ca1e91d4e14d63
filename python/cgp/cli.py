"""The `cgp` command: libcgp for animators and pipeline TDs who never write code.

Exit codes: 0 success, 1 a user error (one line naming the file and field), 2 bad usage.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from . import __version__, _json, batch, render
from ._extras import MissingExtraError, require, require_for_path, require_render
from ._threads import one_blas_thread
from .constraints import constraints_from_json
from .deformer import ThinShellDeformer
from .demo import run_demo
from .errors import Error, FileFormatError, InvalidArgumentError
from .formats import (ARKIT_POSE_COLUMNS, SEQUENCE_READ_EXTENSIONS, SEQUENCE_WRITE_EXTENSIONS, _has_weights,
                      is_arkit_csv, is_sequence_npz, load_rig, load_sequence, mapping_matrix, save_result,
                      writes_weights)
from .formats._io import fspath, read_text
from .formats.blendshapes import UnmatchedChannelsWarning, read_arkit_csv, read_weights_npz
from .formats.rig_file import is_rig_file
from .formats.weight_tracks import read_take
from .pipeline import EditSession
from .progress import fraction_to_bar, progress_bar
from .results import result_meshes
from .studio import serve
from .studio.session import attach_mesh
from .style import StyleModel
from .units import canonical_unit

EXAMPLES = {
    "demo": "cgp demo --out demo-out",
    "edit": "cgp edit talk.npz --edits edits.json --constraints keep_speech.json -o edited.npz\n"
            "  cgp edit take.csv --rig rig.npz --edits take.edits.npz -o edited.csv",
    "transfer": "cgp transfer sadder.cgp other_take.c3d -o other_take_sadder.npz\n"
                "  cgp transfer sadder.cgp take.csv --rig rig.npz -o take_sadder.csv",
    "recommend": "cgp recommend talk.npz -k 6",
    "render": "cgp render edited.npz --compare talk.npz -o compare.mp4",
    "convert": "cgp convert take.c3d take.npz --layout layout.json\n  cgp convert take.csv take.glb --rig rig.npz",
    "info": "cgp info sadder.cgp\n  cgp info take.csv --rig rig.npz",
    "studio": "cgp studio talk.npz --port 8765",
    "batch": "cgp batch sadder.cgp takes/*.c3d --layout layout.json --out sadder/ --workers 8",
}


class UserError(Exception):
    """A problem with the user's files or arguments: printed as one line, exit code 1."""


def _say(args, *parts):
    if not getattr(args, "quiet", False):
        print(*parts)


# ------------------------------------------------------------------------------------------------ helpers

def _load_sequence(path, layout=None, rig=None, clip=False, args=None):
    """The sequence file, with its layout replaced by a layout JSON file when one is given (cgp.formats
    reorders the markers to it and checks that the names agree). A weight track (Live Link Face .csv,
    weights .npz) is read through `rig` (--rig). `args` brings the take options (--missing, --input-units,
    --mesh: _take_options)."""
    if not Path(path).exists():
        raise UserError(f"{path}: no such file")
    if layout and not Path(layout).exists():
        raise UserError(f"{layout}: no such layout file")
    track = _is_weight_track(path)
    options = _load_options(path, track, args)
    mesh = getattr(args, "mesh", None)
    if rig is None:
        if track:
            raise UserError(f"{path}: a blendshape weight track; pass --rig RIG (a rig .npz written by Rig.save)")
        seq = _read(load_sequence, path, **options, **({"layout": layout} if layout else {}))
        return _attach_mesh(seq, mesh) if mesh else seq
    if not track:
        raise UserError(f"{path}: --rig reads a weight track (Live Link Face .csv or weights .npz with 'weights' "
                        "and 'names'); this file is a marker sequence")
    if layout:
        raise UserError("--layout does not apply to a weight track: the rig file holds the layout")
    if mesh:
        raise UserError("--mesh does not apply to a weight track: the rig holds the mesh")
    units = options.get("units")
    if units is not None and units != canonical_unit(rig.units):
        # the markers are the rig's, in its unit: another unit would relabel them without scaling them
        raise UserError(f"{path}: --input-units {units} disagrees with the rig {getattr(args, 'rig', '')}, whose "
                        f"shapes are in {rig.units} (a weight track has no unit of its own: drop --input-units, or "
                        "save the rig with Rig(..., units=) when its unit is wrong)")
    with warnings.catch_warnings():  # the command line prints its own note on them (below)
        warnings.simplefilter("ignore", UnmatchedChannelsWarning)
        seq = _read(load_sequence, path, rig=rig, **options, **({"clip": True} if clip else {}))
    _note_unmatched(path, rig)
    _note_out_of_bounds(path, seq, clip)
    return seq


def _note_out_of_bounds(path, seq, clip):
    """Input weights outside the rig's [0, 1], read as recorded unless --clip: said once, with the first."""
    out = (seq.weights < 0) | (seq.weights > 1)
    if clip or not out.any():
        return
    f, k = (int(i) for i in np.argwhere(out)[0])
    print(f"cgp: note: {int(out.sum())} weight(s) of {path} are outside [0, 1] (first: frame {f}, "
          f"{seq.rig.names[k]} = {seq.weights[f, k]:g}): read as recorded (--clip clips them); edited weights "
          "are solved within [0, 1]", file=sys.stderr)


#: the library's advice (keyword arguments) as the command line's options
_CLI_ADVICE = (("pass missing='interpolate'", "pass --missing interpolate"),
               ("pass units='mm' (or the right unit)", "pass --input-units mm (or the right unit)"),
               ("pass fps=", "pass --fps RATE"))


def _read(load, path, **options):
    """load(path, **options), its one-line errors speaking of the command line's options."""
    try:
        return load(Path(path), **options)
    except (FileFormatError, InvalidArgumentError) as e:
        msg = str(e)
        for python, cli in _CLI_ADVICE:
            msg = msg.replace(python, cli)
        raise UserError(msg) from None


def _load_options(path, track: bool, args) -> dict:
    """load_sequence options from --missing and --input-units: gaps and units are properties of a .c3d / marker
    .csv take (a native .npz records its units and has no gaps); a weight track takes units only."""
    options = {}
    ext = Path(path).suffix.lower()
    missing = getattr(args, "missing", None)
    units = getattr(args, "input_units", None)
    takes = ext in (".c3d", ".csv") and not track
    if missing and missing != "error":
        if not takes:
            raise UserError(f"{path}: --missing applies to .c3d and marker .csv takes (this file has no gaps)")
        options["missing"] = missing
    fps = getattr(args, "fps", None)
    if fps is not None:
        if not track:
            raise UserError(f"{path}: --fps applies to weight tracks (a Live Link Face .csv or weights .npz "
                            "read with --rig); a marker take records its rate")
        if not (np.isfinite(fps) and fps > 0):
            raise UserError(f"--fps must be a positive frame rate, got {fps:g}")
        options["fps"] = float(fps)
    if units:
        if not (takes or track):
            raise UserError(f"{path}: --input-units applies to .c3d / .csv takes and weight tracks; a native .npz "
                            "records its units (use --units on convert/render to change them)")
        try:
            options["units"] = canonical_unit(units, "--input-units")
        except ValueError as e:
            raise UserError(str(e)) from None
    return options


def _attach_mesh(seq, mesh):
    """--mesh face.obj: the studio's attach_mesh (each marker on its nearest vertex in the neutral frame)."""
    if not Path(mesh).exists():
        raise UserError(f"{mesh}: no such mesh file")
    if Path(mesh).suffix.lower() != ".obj":
        raise UserError(f"{mesh}: --mesh reads a Wavefront .obj")
    try:
        return attach_mesh(seq, mesh)
    except ValueError as e:
        raise UserError(str(e)) from None


def _needs(reads=(), writes=(), render=None):
    """The optional modules (extras) the files of a command need, checked before anything is read or written:
    MissingExtraError names the extra in one line (main prints it)."""
    for p in reads:
        if p:
            require_for_path(p, reading=True)
    for p in writes:
        if p:
            require_for_path(p, reading=False)
    if render:
        require_render(f"rendering {Path(render).suffix.lower() or render}",
                       mp4=Path(render).suffix.lower() == ".mp4")


def _is_weight_track(path) -> bool:
    ext = Path(path).suffix.lower()
    if ext == ".csv":
        return is_arkit_csv(path)
    if ext == ".npz" and not is_sequence_npz(path):
        return _has_weights(str(path))
    return False


def _note_unmatched(path, rig):
    """The channels of a weight track that drive no shape of the rig, reported once (they pass through a
    Live Link CSV unchanged); the head and eye pose columns are not shapes and are not listed."""
    names = (read_arkit_csv if Path(path).suffix.lower() == ".csv" else read_weights_npz)(path)[0]
    G = mapping_matrix(names, rig.names)
    left = [n for n, row in zip(names, G) if not row.any() and n not in ARKIT_POSE_COLUMNS]
    if left:
        print(f"cgp: note: {len(left)} channel(s) of {path} match no shape of the rig and pass through unchanged: "
              f"{', '.join(left)}", file=sys.stderr)


def _load_rig(path):
    if not path:
        return None
    if not Path(path).exists():
        raise UserError(f"{path}: no such rig file")
    if Path(path).suffix.lower() != ".npz":
        raise UserError(f"{path}: a rig file is a .npz written by Rig.save")
    rig = _read(load_rig, path)
    if rig.marker_vertices is None or rig.layout is None:
        raise UserError(f"{path}: the rig has no markers (fields 'marker_vertices' and 'layout'); save it from "
                        "Rig(..., marker_vertices=, layout=) to edit takes through it")
    return rig


def _save_result(seq, result, out, frames_mesh=False):
    """A result as `edit` / `transfer` write it: cgp.formats.save_result (Result.save), weights of a rig take
    (.csv over the input take, .npz, .glb), else the edited sequence (a .npz with the rest mesh unless
    `frames_mesh`: --frames-mesh)."""
    # --frames-mesh is about meshes: a weights output (a rig take's .npz) has none, and ignores it as before
    save_result(result, out, sequence=seq, frames_mesh=frames_mesh and not writes_weights(seq, out))


def _check_outputs(*outputs, inputs=()):
    """The output files of a command, checked before anything is read or computed: each (option, path) names a
    file in an existing folder, not a folder; so a command that writes two files (edit -o and --style) does not
    write the first and then fail on the second. No output may be one of the command's `inputs` (the take, its
    edits, rig, ... would be replaced by the result) or another output (the second would replace the first)."""
    seen = {}
    for option, path in outputs:
        if not path:
            continue
        p = fspath(path, option)  # a NUL byte refused by name, before os.path sees it
        if os.path.isdir(p):
            raise UserError(f"{p}: {option} is a folder; give a file name")
        folder = os.path.dirname(os.path.abspath(p))
        if not os.path.isdir(folder):
            raise UserError(f"{p}: the folder {folder} of {option} does not exist")
        real = os.path.realpath(p)
        if real in seen:
            raise UserError(f"{p}: {option} and {seen[real]} name the same file; give each its own")
        seen[real] = option
        for what, src in inputs:
            if src and os.path.exists(src) and os.path.exists(p) and os.path.samefile(src, p):
                raise UserError(f"{p}: {option} is the {what} file; write the result to another file")


def _inputs_of(args):
    """(what, path) of every file a take command reads, for _check_outputs."""
    return [(what, getattr(args, dest, None)) for what, dest in (
        ("input", "sequence"), ("input", "input"), ("edits", "edits"),
        ("constraints", "constraints"), ("layout", "layout"), ("--rig", "rig"), ("--mesh", "mesh"))]


def _load_constraints(path):
    if not path:
        return []
    p = Path(path)
    if not p.exists():
        raise UserError(f"{path}: no such constraints file")
    try:
        return constraints_from_json(read_text(os.fspath(p)))
    except ValueError as e:
        raise UserError(f"{path}: {e}") from None


def _apply_edits_file(session, path):
    """EDITS: a JSON file {frame: {marker: [dx, dy, dz], ...}, ...} of drags (optionally
    {"follow": "region", "drags": {...}}), or an edits .npz (frames, markers: cgp.formats.edits; the studio's
    "Save edits" writes one)."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{path}: no such edits file")
    if p.suffix.lower() == ".json":
        try:
            doc = _json.loads(read_text(os.fspath(p)), object_pairs_hook=_unique_keys)
        except json.JSONDecodeError as e:
            raise UserError(f"{path}: malformed JSON ({e})") from None
        except _DuplicateKey as e:
            raise UserError(f"{path}: {e}") from None
        follow = None
        drags = doc
        if isinstance(doc, dict) and ("drags" in doc or "weights" in doc):
            follow = doc.get("follow")
            drags = doc.get("drags", {})
            if "weights" in doc:
                _apply_weight_edits(session, path, doc["weights"])
                if not drags:
                    return
        if not isinstance(drags, dict) or not drags:
            raise UserError(f"{path}: expected an object {{frame: {{marker: [dx, dy, dz]}}}} or "
                            "{\"weights\": {frame: {shape: weight}}}")
        seen = {}
        for frame, offsets in drags.items():
            f = _frame_of(session.sequence, path, frame, "frame key")
            _once(seen, f, frame, path, "drags")
            try:
                session.drag(f, offsets, follow=follow)
            except (ValueError, TypeError) as e:
                raise UserError(f"{path}: frame {f}: {e}") from None
        return
    try:
        session.load_edits(p, replace=False)  # an edits file (cgp.formats.edits), e.g. saved by the studio
    except ValueError as e:
        raise UserError(str(e)) from None


class _DuplicateKey(ValueError):
    pass


def _unique_keys(pairs):
    """object_pairs_hook of an edits .json: a key given twice in one object is refused (json keeps the last,
    silently dropping the other frame's or marker's edit)."""
    keys = [k for k, _ in pairs]
    for k in keys:
        if keys.count(k) > 1:
            raise _DuplicateKey(f"key {k!r} appears twice in one object; give each frame, marker or shape once")
    return dict(pairs)


def _once(seen, f, key, path, what):
    """A frame named by two keys of one object ("5" and "05", a row and its Timecode) is refused too."""
    if f in seen:
        raise UserError(f"{path}: {what}: frame {f} is given twice ({seen[f]!r} and {key!r}); give it once")
    seen[f] = key


def _frame_of(seq, path, key, what) -> int:
    """An edits .json's frame key: the take's row from 0, or for a Live Link take one of its Timecode cells
    as written (e.g. "14:23:10:56.484", as the TD finds the frame in Sequencer or the app)."""
    try:
        return int(key)
    except ValueError:
        pass
    take = getattr(seq, "take", None)
    if take is not None and ":" in str(key):
        rows = [i for i, r in enumerate(take.rows) if r[0].strip() == str(key).strip()]
        if len(rows) == 1:
            return rows[0]
        if rows:
            raise UserError(f"{path}: {what} {key!r}: {len(rows)} rows of {take.path} have this timecode; "
                            "give the row number")
        raise UserError(f"{path}: {what} {key!r} is no Timecode of {take.path} (from {take.rows[0][0]} to "
                        f"{take.rows[-1][0]})")
    raise UserError(f"{path}: {what} {key!r} is not an integer" + (" or a Timecode of the take" if take else ""))


def _apply_weight_edits(session, path, frames):
    """"weights": {frame: {shape: weight}} of an edits .json, for a take read through --rig: each frame's weights
    are the take's with the named shapes (a rig shape or a Live Link channel name, e.g. "BrowInnerUp" or
    "browInnerUp") set, and its edit is the rig's markers at those weights (as the Blender add-on reads keyed
    shape keys): an edit made in weights, as a TD thinks of it, learnt like any other."""
    seq = session.sequence
    if seq.rig is None:
        raise UserError(f"{path}: 'weights' edits need a take read through --rig RIG")
    if not isinstance(frames, dict) or not frames:
        raise UserError(f"{path}: 'weights' must be an object {{frame: {{shape: weight}}}}")
    rig = seq.rig
    seen = {}
    for frame, shapes in frames.items():
        f = _frame_of(seq, path, frame, "weights: frame key")
        _once(seen, f, frame, path, "weights")
        if not 0 <= f < seq.n_frames:
            raise UserError(f"{path}: weights: frame {f} is outside the take's {seq.n_frames} frames")
        if not isinstance(shapes, dict) or not shapes:
            raise UserError(f"{path}: weights: frame {f}: expected an object {{shape: weight}}")
        w = np.array(seq.weights[f], dtype=np.float64)
        for name, value in shapes.items():
            gains = mapping_matrix([str(name)], rig.names)[0]
            if not gains.any():
                raise UserError(f"{path}: weights: frame {f}: '{name}' matches no shape of the rig "
                                f"(cgp info RIG lists its {rig.n_shapes} shapes)")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise UserError(f"{path}: weights: frame {f}: '{name}' = {value!r} is not a finite number")
            if not 0.0 <= value <= 1.0:
                raise UserError(f"{path}: weights: frame {f}: '{name}' = {value:g} is outside the rig's bounds "
                                "[0, 1]")
            w[gains != 0] = value * gains[gains != 0]
        try:
            session.edit(f, rig.markers(w))
        except (ValueError, TypeError) as e:
            raise UserError(f"{path}: weights: frame {f}: {e}") from None


# ------------------------------------------------------------------------------------------------ commands

def cmd_demo(args):
    summary = run_demo(Path(args.out), seed=args.seed, frames=args.frames, quiet=args.quiet,
                       render=not args.no_render)
    _say(args, summary.text())
    return 0


def cmd_edit(args):
    _needs(reads=[args.sequence], writes=[args.output])
    _check_outputs(("-o", args.output), ("--style", args.style), inputs=_inputs_of(args))
    seq = _load_sequence(args.sequence, args.layout, _load_rig(args.rig), args.clip, args)
    constraints = _load_constraints(args.constraints)
    session = EditSession(seq)
    _apply_edits_file(session, args.edits)
    t0 = time.perf_counter()
    # the flag the saved style keeps; apply uses the style's
    style = session.learn(guard=args.guard, progress=fraction_to_bar(progress_bar("learn", args.quiet, "%"), 100))
    result = session.apply(constraints,
                           progress=fraction_to_bar(progress_bar("edit", args.quiet), seq.n_frames))
    t1 = time.perf_counter()
    _save_result(seq, result, args.output, args.frames_mesh)
    if args.style:
        style.save(args.style)
    _say(args, f"edited {seq.n_frames} frames from {len(session.edits)} edits in {1000 * (t1 - t0):.1f} ms "
               f"-> {args.output}" + (f", style -> {args.style}" if args.style else ""))
    return 0


def cmd_transfer(args):
    if not Path(args.style).exists():
        raise UserError(f"{args.style}: no such style file")
    _needs(reads=[args.sequence], writes=[args.output])
    _check_outputs(("-o", args.output), inputs=[("style", args.style)] + _inputs_of(args))
    style = StyleModel.load(args.style)
    seq = _load_sequence(args.sequence, args.layout, _load_rig(args.rig), args.clip, args)
    if seq.layout.names != style.layout.names:
        via = f" read through {args.rig}" if seq.rig is not None else ""
        raise UserError(f"{args.style}: the style was learnt on a layout of {len(style.layout)} markers; "
                        f"{args.sequence}{via} has {seq.n_markers}"
                        + ("" if seq.n_markers != len(style.layout) else " with other names or in another order"))
    constraints = _load_constraints(args.constraints)
    t0 = time.perf_counter()
    result = style.apply(seq, constraints, guard=args.guard,
                         progress=fraction_to_bar(progress_bar("transfer", args.quiet), seq.n_frames))
    t1 = time.perf_counter()
    _save_result(seq, result, args.output, args.frames_mesh)
    low = int(np.sum(result.confidence < 0.2))
    novel = int(np.sum(result.report["novelty"] < 0.5))
    _say(args, f"transferred {args.style} to {seq.n_frames} frames in {1000 * (t1 - t0):.1f} ms -> {args.output}"
               f" ({low} frames with confidence < 0.2, {novel} unlike the style's own sequence: edit shrunk)")
    return 0


def cmd_recommend(args):
    _needs(reads=[args.sequence])
    seq = _load_sequence(args.sequence, args.layout, _load_rig(args.rig), args.clip, args)
    frames = EditSession(seq).recommend_keyframes(args.k)
    print(" ".join(str(int(f)) for f in frames))
    return 0


def cmd_render(args):
    _needs(reads=[args.sequence, args.compare], render=args.output)
    seq = _in_units(_load_sequence(args.sequence, args=args), args.units)
    if not seq.has_mesh:
        raise UserError(f"{args.sequence}: rendering needs a sequence with a mesh (or --mesh face.obj)")
    compare = None
    if args.compare:
        other = _in_units(_load_sequence(args.compare, args=args), args.units)
        if not other.has_mesh or other.n_frames != seq.n_frames:
            raise UserError(f"{args.compare}: --compare needs a mesh sequence with {seq.n_frames} frames")
        compare = (_frames_mesh(other), other.markers)
    render.render_frames(_frames_mesh(seq), seq.faces, seq.markers, compare=compare,
                         regions=_region_ids(seq), fps=seq.fps, out=args.output,
                         labels=("edited", "original") if compare is not None else ("",),
                         progress=progress_bar("render", args.quiet))
    _say(args, f"rendered {seq.n_frames} frames -> {args.output}")
    return 0


def _frames_mesh(seq, quiet=True):
    """Per-frame meshes of a take: its own, or the rest mesh deformed by the markers (the one mesh path of
    results, pipeline.result_meshes, with the face's marker deformer; no throwaway EditSession), with a
    "deform" bar unless quiet."""
    if seq.is_mesh_sequence:
        return seq.mesh_vertices
    return result_meshes(seq, ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices), seq.markers,
                         progress=fraction_to_bar(progress_bar("deform", quiet), seq.n_frames))


def _region_ids(seq):
    names = seq.layout.region_names
    return np.array([names.index(r) if r in names else -1 for r in seq.layout.regions])


def _in_units(seq, units):
    """The take expressed in --units (markers and mesh converted), or as it is."""
    if not units:
        return seq
    try:
        return seq.to_units(canonical_unit(units, "--units"))
    except ValueError as e:
        raise UserError(str(e)) from None


def cmd_convert(args):
    for path, exts, what in ((args.input, SEQUENCE_READ_EXTENSIONS, "input"),
                             (args.output, SEQUENCE_WRITE_EXTENSIONS, "output")):
        if Path(path).suffix.lower() not in exts:
            raise UserError(f"{path}: unknown {what} format '{Path(path).suffix}'; expected one of {' '.join(exts)}")
    _needs(reads=[args.input], writes=[args.output])
    _check_outputs(("the output", args.output), inputs=_inputs_of(args))
    seq = _in_units(_load_sequence(args.input, args.layout, _load_rig(args.rig), args.clip, args), args.units)
    if writes_weights(seq, args.output):
        seq.save(args.output)  # the weights: a .csv over the take, as Sequence.save
    else:
        _animated(seq, args.output, args.frames_mesh, quiet=args.quiet).save(args.output)
    _say(args, f"{args.input} ({seq.n_frames} frames, {seq.n_markers} markers) -> {args.output}")
    return 0


def _animated(seq, out, frames_mesh=False, quiet=True):
    """The sequence to write to `out`: with one mesh per frame, deformed from its rest mesh by the markers
    (EditSession.mesh_of), when the output is an animation (.glb, an .obj pattern) or --frames-mesh asks for
    it; a per-frame-mesh take to .npz with its rest mesh only unless --frames-mesh; else as it is."""
    ext = Path(out).suffix.lower()
    pattern = ext == ".obj" and ("{" in str(out) or "%" in str(out))
    if ext in (".glb", ".obj") and not seq.has_mesh:
        raise UserError(f"{out}: the take has no mesh to write as '{ext}'; give one with --mesh face.obj")
    if ext == ".npz" and seq.is_mesh_sequence and not frames_mesh:  # compact, as every .npz result
        print(f"cgp: note: {out} gets the rest mesh (frame {seq.neutral}) and the markers; --frames-mesh keeps "
              "the take's per-frame meshes", file=sys.stderr)
        out_seq = copy.copy(seq)
        out_seq.mesh_vertices = seq.rest_vertices
        return out_seq
    if not (ext == ".glb" or pattern or frames_mesh) or not seq.has_mesh or seq.is_mesh_sequence:
        return seq
    out_seq = copy.copy(seq)
    out_seq.mesh_vertices = _frames_mesh(seq, quiet)
    return out_seq


def cmd_info(args):
    p = Path(args.file)
    if not p.exists():
        raise UserError(f"{args.file}: no such file")
    if p.suffix.lower() == ".cgp":
        style = StyleModel.load(p)
        rm = style.region_model
        print(f"{p}: style model, {style.n_edits} editing pairs, {len(style.layout)} markers")
        print(f"  region features: {rm.n_features} ({', '.join(f'{r} {n}' for r, n in rm.n_components.items())})")
        print(f"  GP: theta {np.array2string(np.asarray(style.gp.theta), precision=4)}, noise {style.gp.noise:g}")
        return 0
    if p.suffix.lower() == ".npz" and not args.rig:
        if is_rig_file(p):
            rig = load_rig(p)
            print(f"{p}: rig, {rig.n_shapes} shapes on {rig.n_vertices} vertices ({rig.units}), "
                  f"{0 if rig.marker_vertices is None else len(rig.marker_vertices)} markers")
            print(f"  shapes: {', '.join(rig.names)}")
            if rig.marker_vertices is not None and rig.dependent_shapes:
                print(f"  dependent at the markers: {', '.join(rig.dependent_shapes)}")
            return 0
    _needs(reads=[args.file])
    if not args.rig and _is_weight_track(p):
        return _info_weight_track(p)
    seq = _load_sequence(p, rig=_load_rig(args.rig), clip=args.clip, args=args)
    lay = seq.layout
    print(f"{p}: {seq.n_frames} frames x {seq.n_markers} markers at {seq.fps:g} fps"
          f" ({seq.n_frames / seq.fps:.2f} s), neutral frame {seq.neutral}, lengths in {seq.units}")
    print(f"  regions: {', '.join(f'{r} {len(lay.region_indices(r))}' for r in lay.region_names) or 'unassigned'}")
    # the names an edits .json drags by ({"drags": {frame: {marker: [dx, dy, dz]}}})
    groups = [(r, [lay.names[i] for i in lay.region_indices(r)]) for r in lay.region_names] or [("", lay.names)]
    print("  markers: " + "; ".join(f"{r}: {', '.join(n)}" if r else ", ".join(n) for r, n in groups))
    if seq.has_mesh:
        kind = "per-frame mesh" if seq.is_mesh_sequence else "rest mesh"
        print(f"  {kind}: {seq.mesh_vertices.shape[-2]} vertices, {len(seq.faces)} triangles")
    if seq.rig is not None:
        W = seq.weights
        print(f"  weights: {W.shape[1]} rig shapes, range [{W.min():.3g}, {W.max():.3g}]"
              + (f"; Live Link take, {len(seq.take.names)} columns, timecode from {seq.take.rows[0][0]}"
                 if seq.take is not None else ""))
    return 0


def _info_weight_track(p):
    """A weight track on its own (no --rig): what a TD checks before choosing a rig (frames, rate, timecode,
    channels and their range); reading it through a rig is what edits it."""
    csv = p.suffix.lower() == ".csv"
    names, W, fps = _read(read_arkit_csv if csv else read_weights_npz, p)
    pose = [n for n in names if n in ARKIT_POSE_COLUMNS]
    shapes = [n for n in names if n not in ARKIT_POSE_COLUMNS]
    rate = f"at {fps:g} fps ({len(W) / fps:.2f} s)" if fps else "(frame rate not recorded: --fps RATE)"
    kind = "Live Link Face CSV" if csv else "weight track .npz"
    print(f"{p}: {kind}, {len(W)} frames {rate}, {len(shapes)} shape channels"
          + (f" + {len(pose)} head/eye pose columns" if pose else ""))
    if csv:
        rows = read_take(p).rows
        print(f"  timecode: {rows[0][0]} to {rows[-1][0]}")
    S = W[:, [names.index(n) for n in shapes]]
    print(f"  shape weights: range [{S.min():.3g}, {S.max():.3g}]"
          + (f", {int(np.sum((S < 0) | (S > 1)))} values outside [0, 1]" if np.any((S < 0) | (S > 1)) else ""))
    print(f"  channels: {', '.join(shapes)}")
    print("  to edit it: --rig RIG (a rig .npz written by Rig.save; `cgp demo` writes the sample's as rig.npz)")
    return 0


def cmd_studio(args):
    for mod in ("starlette", "uvicorn", "websockets"):
        require(mod, "cgp studio")
    _needs(reads=[args.sequence])
    if args.sequence and not Path(args.sequence).exists():
        raise UserError(f"{args.sequence}: no such file")
    if args.mesh and not Path(args.mesh).exists():
        raise UserError(f"{args.mesh}: no such mesh file")
    folders = args.folder or None
    for f in folders or ():
        if not Path(f).is_dir():
            raise UserError(f"{f}: no such folder")

    def ready(url):
        print(f"cgp studio: {url} (Ctrl-C to stop)", flush=True)
    rig = _load_rig(args.rig)
    if args.sequence and rig is None and _is_weight_track(args.sequence):
        raise UserError(f"{args.sequence}: a blendshape weight track; pass --rig RIG (a rig .npz written by Rig.save)")
    options = _load_options(args.sequence, _is_weight_track(args.sequence), args) if args.sequence else {}
    if options.get("missing") or options.get("units"):  # a wrong option is refused now, not when a page opens
        _load_sequence(args.sequence, rig=rig, args=args)
    serve(args.sequence, mesh=args.mesh, port=args.port, folders=folders, ready=ready, load_options=options,
          **({"rig": rig} if rig is not None else {}))
    return 0


def cmd_batch(args):
    try:
        batch._require_dask()
    except ImportError as e:
        raise UserError(str(e)) from None
    if args.workers is not None and args.scheduler:
        raise UserError("give --workers (a local cluster) or --scheduler (an existing one), not both")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.rig and not Path(args.rig).exists():
        raise UserError(f"{args.rig}: no such rig file")
    if "://" not in args.style and not Path(args.style).exists():  # before starting a cluster
        raise UserError(f"{args.style}: no such style file")
    constraints = _load_constraints(args.constraints)
    with contextlib.ExitStack() as stack:
        if args.scheduler:
            from distributed import Client
            try:
                client = stack.enter_context(Client(args.scheduler, timeout="10s"))
            except (OSError, TimeoutError, ValueError) as e:
                raise UserError(f"--scheduler {args.scheduler}: cannot connect ({str(e).splitlines()[0]})") from None
        else:
            client = stack.enter_context(batch.local_client(args.workers))
        link = batch.dashboard_link(client)
        if link:
            _say(args, f"dashboard: {link}")
        report = batch.transfer(args.style, args.inputs, args.out, client=client, rig=args.rig,
                                layout=args.layout, constraints=constraints, output_format=args.format,
                                overwrite=args.overwrite, progress=not args.quiet)
    for t in report.takes:
        if t.status == "failed":  # one line per failed take, naming it once
            print(f"cgp batch: {t.error if t.input in t.error else f'{t.input}: {t.error}'}", file=sys.stderr)
    _say(args, f"{report.summary()} -> {args.out} (manifest {report.manifest})")
    return 0 if report.ok else 1


# ------------------------------------------------------------------------------------------------ parser

def _take_options(p, mesh: bool = True):
    """The options of every command that reads takes: gaps, the unit of a file without one, a face mesh."""
    p.add_argument("--missing", choices=["error", "interpolate"], default="error",
                   help="gaps in a .c3d / marker .csv take: 'error' (default) refuses the file naming the marker "
                        "and frame, 'interpolate' fills each gap linearly in time, e.g. --missing interpolate")
    p.add_argument("--input-units", metavar="UNIT",
                   help="the length unit of an input .c3d / .csv take that does not record one (m, cm, mm, in, "
                        "ft; a marker .csv without '# units:' is otherwise read as mm), e.g. --input-units cm")
    if mesh:
        p.add_argument("--mesh", metavar="OBJ",
                       help="rest mesh (.obj) for a marker-only take, in the markers' space and units; each marker "
                            "is attached to its nearest vertex in the neutral frame (as cgp studio --mesh), so "
                            "region drags and mesh outputs work, e.g. --mesh face.obj")


def _fps_option(p):
    p.add_argument("--fps", type=float, metavar="RATE",
                   help="with --rig: the frame rate of a weight track whose timecodes do not tell it (one row, or "
                        "HH:MM:SS:FF codes within one second) or that has none (a weights .npz without 'fps'); "
                        "overrides the file's, e.g. --fps 60")


def _frames_mesh_option(p):
    p.add_argument("--frames-mesh", action="store_true",
                   help="write one mesh per frame into a .npz output (default: the rest mesh and the markers, "
                        "from which every frame's mesh follows; a few MB instead of ~100 MB; a per-frame-mesh "
                        "take keeps its own per-frame detail only with this flag), e.g. "
                        "-o edited.npz --frames-mesh")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cgp", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="examples:\n" + "\n".join(f"  {e}" for e in EXAMPLES.values()))
    parser.add_argument("--version", action="version", version=f"cgp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_text, fn):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=f"example:\n  {EXAMPLES[name]}",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("-q", "--quiet", action="store_true", help="no progress bars or summary")
        p.set_defaults(fn=fn)
        return p

    p = add("demo", "the main job on the built-in sample: edit four key frames, learn, propagate, transfer",
            cmd_demo)
    p.add_argument("--out", default="cgp-demo", help="output folder (default: cgp-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=500)
    p.add_argument("--no-render", action="store_true", help="skip the video and images")

    p = add("edit", "learn a style from edited frames of a sequence and apply it to the whole sequence", cmd_edit)
    p.add_argument("sequence")
    p.add_argument("--edits", required=True,
                   help="key frames: a .json of drags {\"drags\": {frame: {marker: [dx, dy, dz]}}} (cgp info lists "
                        "the markers) and/or, with --rig, of weights {\"weights\": {frame: {shape: weight}}} (frame: "
                        "the row from 0 or a Live Link Timecode), or an edits file (.edits.npz, e.g. saved by the "
                        "studio)")
    p.add_argument("--constraints", help="constraints (.json, see cgp.constraints_to_json)")
    p.add_argument("--layout", help="marker layout (.json) when the sequence file has no regions")
    p.add_argument("--style", help="also save the learnt style model (.cgp)")
    p.add_argument("--clip", action="store_true", help="with --rig: clip input weights into [0, 1] (default: "
                   "kept as recorded)")
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save): read a Live Link Face .csv / weights .npz through it" + "; .csv/.npz/.glb outputs are then edited weights")
    _fps_option(p)
    p.add_argument("--guard", action=argparse.BooleanOptionalAction, default=None,
                   help="shrink edits on frames unlike every edited one (default: on, the library's default; "
                        "saved in --style)")
    _take_options(p)
    _frames_mesh_option(p)
    p.add_argument("-o", "--output", required=True)

    p = add("transfer", "apply a saved style to another sequence (same face or another face)", cmd_transfer)
    p.add_argument("style")
    p.add_argument("sequence")
    p.add_argument("--constraints")
    p.add_argument("--layout")
    p.add_argument("--guard", action=argparse.BooleanOptionalAction, default=None,
                   help="--no-guard keeps full edits even on unfamiliar frames (default: the style's saved flag)")
    p.add_argument("--clip", action="store_true", help="with --rig: clip input weights into [0, 1] (default: "
                   "kept as recorded)")
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save): read a Live Link Face .csv / weights .npz through it" + "; .csv/.npz/.glb outputs are then edited weights")
    _fps_option(p)
    _take_options(p)
    _frames_mesh_option(p)
    p.add_argument("-o", "--output", required=True)

    p = add("recommend", "the frames whose editing would most help", cmd_recommend)
    p.add_argument("sequence")
    p.add_argument("-k", type=int, default=6)
    p.add_argument("--layout")
    p.add_argument("--clip", action="store_true", help="with --rig: clip input weights into [0, 1] (default: "
                   "kept as recorded)")
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save): read a Live Link Face .csv / weights .npz through it")
    _fps_option(p)
    _take_options(p)

    p = add("render", "render a mesh sequence (optionally side by side with another) to .mp4 or .png", cmd_render)
    p.add_argument("sequence")
    p.add_argument("--compare")
    p.add_argument("--units", help="express the take in this length unit before rendering (m, cm, mm, in, ft), "
                                   "e.g. --units m")
    _take_options(p)
    p.add_argument("-o", "--output", required=True)

    p = add("convert", f"convert a sequence between formats: reads {' '.join(SEQUENCE_READ_EXTENSIONS)}, writes "
            f"{' '.join(SEQUENCE_WRITE_EXTENSIONS)} (a rest-mesh take becomes a .glb / .obj animation deformed "
            "frame by frame from its markers)", cmd_convert)
    p.add_argument("input", help=f"input take ({' '.join(SEQUENCE_READ_EXTENSIONS)}; with --rig a Live Link "
                                 "Face .csv or weights .npz)")
    p.add_argument("output", help=f"output file ({' '.join(SEQUENCE_WRITE_EXTENSIONS)}; .obj: one rest mesh, or "
                                  "one per frame with a pattern such as 'out/frame_{:04d}.obj')")
    p.add_argument("--layout")
    p.add_argument("--units", help="write the take in this length unit (m, cm, mm, in, ft; .glb is always "
                                   "metres; the input's own unit is --input-units), e.g. --units m")
    _take_options(p)
    _frames_mesh_option(p)
    p.add_argument("--clip", action="store_true", help="with --rig: clip input weights into [0, 1] (default: "
                   "kept as recorded)")
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save): read a Live Link Face .csv / weights .npz through it" + "; .csv/.npz/.glb outputs are then weights")
    _fps_option(p)

    p = add("info", "describe a sequence, style or rig file", cmd_info)
    p.add_argument("file")
    p.add_argument("--clip", action="store_true", help="with --rig: clip input weights into [0, 1] (default: "
                   "kept as recorded)")
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save): read a Live Link Face .csv / weights .npz through it")
    _fps_option(p)
    _take_options(p)

    p = add("studio", "the interactive editor in the browser, on 127.0.0.1 (the built-in sample without SEQ)",
            cmd_studio)
    p.add_argument("sequence", nargs="?", help="sequence file (.npz .c3d .csv); default: the built-in sample")
    _take_options(p, mesh=False)
    p.add_argument("--mesh", help="rest mesh (.obj) for a marker-only sequence; markers attach to the nearest "
                                  "vertex, e.g. --mesh face.obj")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--rig", help="blendshape rig (.npz from Rig.save) for a Live Link Face .csv / weights .npz: "
                   "the page then shows weight curves and exports edited weights (.csv)")
    p.add_argument("--folder", action="append", help="a folder the page may open and save files in "
                   "(repeatable; default: the sequence's folder, else the current folder)")

    p = add("batch", "apply a saved style to many takes on Dask, one output per take, resumable", cmd_batch)
    p.add_argument("style")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="files, globs, folders or fsspec URLs of takes")
    p.add_argument("--out", required=True, help="output folder (gets manifest.json)")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (e.g. tcp://head:8786)")
    p.add_argument("--rig", help="rig file for weight-track takes")
    p.add_argument("--layout", help="marker layout (.json) for takes whose files have no regions")
    p.add_argument("--constraints", help="constraints (.json) applied on every take")
    p.add_argument("--format", choices=["npz", "c3d", "csv", "glb"], help="output format (default: the input's)")
    p.add_argument("--overwrite", action="store_true", help="redo every take and replace existing outputs")
    _add_option_examples(sub)
    return parser


# What an option's --help lacks: (command or "*", option dest) -> (help if it has none, example). Every
# argument of every command ends its help with "e.g. ..." (tests/python/test_cli_help.py checks it).
OPTION_HELP = {
    ("*", "layout"): ("marker layout (.json) when the take's file has no regions", "--layout layout.json"),
    ("*", "constraints"): ("constraints (.json, see cgp.constraints_to_json)", "--constraints keep_speech.json"),
    ("*", "rig"): (None, "--rig rig.npz"),
    ("*", "clip"): (None, "--rig rig.npz --clip"),
    ("*", "output"): ("output file; its extension picks the format", "-o edited.npz"),
    ("*", "sequence"): ("the take (.npz .c3d .csv)", "talk.npz"),
    ("*", "style"): ("a saved style (.cgp, from cgp edit --style or StyleModel.save)", "sadder.cgp"),
    ("demo", "out"): (None, "--out demo-out"),
    ("demo", "seed"): ("seed of the built-in sample (default: 0)", "--seed 3"),
    ("demo", "frames"): ("frames of the built-in sample (default: 500)", "--frames 200"),
    ("demo", "no_render"): (None, "cgp demo --no-render (no OpenGL or ffmpeg needed)"),
    ("edit", "style"): (None, "--style sadder.cgp"),
    ("edit", "guard"): (None, "--guard"),
    ("transfer", "guard"): (None, "--no-guard"),
    ("transfer", "sequence"): ("the take to apply the style to (.npz .c3d .csv; same or another face)",
                               "other_take.c3d"),
    ("recommend", "k"): ("how many frames to recommend (default: 6)", "-k 4"),
    ("render", "sequence"): ("the take to render (with a mesh: .npz, or --mesh for a marker-only take)",
                             "edited.npz"),
    ("render", "compare"): ("a second take shown beside it (same face and frame count)", "--compare talk.npz"),
    ("render", "output"): ("output video (.mp4) or image sequence (.png)", "-o compare.mp4"),
    ("convert", "input"): (None, "take.c3d"),
    ("convert", "output"): (None, "take.glb"),
    ("info", "file"): ("a take, style (.cgp) or rig (.npz) file", "sadder.cgp"),
    ("studio", "sequence"): (None, "talk.npz"),
    ("studio", "port"): ("port on 127.0.0.1 (default: 8765)", "--port 9000"),
    ("studio", "folder"): (None, "--folder takes/ --folder edits/"),
    ("batch", "inputs"): (None, "'takes/*.c3d' s3://studio/day2/"),
    ("batch", "out"): (None, "--out sadder/"),
    ("batch", "workers"): (None, "--workers 8"),
    ("batch", "scheduler"): (None, "--scheduler tcp://head:8786"),
    ("batch", "layout"): ("marker layout (.json) for takes whose files have no regions", "--layout layout.json"),
    ("batch", "constraints"): ("constraints (.json) applied on every take", "--constraints keep_speech.json"),
    ("batch", "format"): (None, "--format glb"),
    ("batch", "overwrite"): (None, "--overwrite"),
}


def _add_option_examples(sub):
    """Give each argument of each command a help text ending in an example, from OPTION_HELP."""
    for name, p in sub.choices.items():
        for a in p._actions:
            if a.dest in ("help", "quiet", "fn") or (a.help and "e.g." in a.help):
                continue
            text, example = OPTION_HELP.get((name, a.dest)) or OPTION_HELP.get(("*", a.dest), (None, None))
            if example is None:
                continue
            a.help = f"{a.help or text}, e.g. {example}"


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse: 2 on bad usage, 0 for --help
        return int(e.code or 0)
    if not getattr(args, "fn", None):
        parser.print_help()
        return 2
    one_blas_thread()  # cgp's own process: libcgp's threads, not the BLAS pools (see cgp._threads)
    try:
        return args.fn(args)
    except UserError as e:
        print(f"cgp {args.command}: {e}", file=sys.stderr)
        return 1
    except MissingExtraError as e:
        msg = str(e).removeprefix(f"cgp {args.command}: ")  # the demo's own check names the command
        print(f"cgp {args.command}: {msg}", file=sys.stderr)
        return 1
    except (Error, ValueError, TypeError, OSError, KeyError) as e:
        if os.environ.get("CGP_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"cgp {args.command}: {msg}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"cgp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
