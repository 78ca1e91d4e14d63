"""One page's editing state on the server: a cgp.EditSession plus undo/redo, the last result and the folders
the user opened. `StudioSession.handle(request)` is synchronous and raises cgp errors (ValueError subclasses)
on bad input; the web app turns those into error replies. Nothing here touches the network.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .._arrays import array
from ..constraints import constraints_from_json, JSON_FORMAT, JSON_VERSION
from ..deformer import ThinShellDeformer
from ..errors import InvalidArgumentError, StateError
from ..face import Face
from ..formats import load_sequence, read_obj, save_weights
from ..pipeline import EditSession, follow_offsets, read_edits_file
from ..sequence import Sequence
from ..style import StyleModel
from ..weight_space import is_rig_sequence, resolve as resolve_weight_space

FOLLOW = (None, "region", "face")
SEQUENCE_EXTENSIONS = (".npz", ".c3d", ".csv")
EDITS_SUFFIX = ".edits.npz"  # edits files (cgp.formats.edits): told apart from sequence .npz files by name
STYLE_EXTENSIONS = (".cgp",)
EXPORT_EXTENSIONS = (".npz", ".glb", ".csv")  # .csv: a rig take's edited weights (Live Link Face)
MAX_UNDO = 200


class Folders:
    """The folders the user opened: every file the page reads or writes must resolve (symlinks followed)
    inside one of them. Relative paths are taken relative to the first."""

    def __init__(self, folders):
        roots = [Path(os.path.realpath(os.fspath(f))) for f in folders]
        for r in roots:
            if not r.is_dir():
                raise InvalidArgumentError(f"folder {r} does not exist")
        if not roots:
            raise InvalidArgumentError("at least one folder is needed")
        self.roots = roots

    def resolve(self, path, extensions, *, must_exist: bool) -> Path:
        if not isinstance(path, str) or not path.strip():
            raise InvalidArgumentError("path must be a non-empty string")
        p = Path(path)
        if not p.is_absolute():
            p = self.roots[0] / p
        real = Path(os.path.realpath(p))
        if not self._inside(real):
            raise PermissionError(f"path {path!r} is outside the folders opened in the studio "
                                  f"({', '.join(str(r) for r in self.roots)})")
        if real.suffix.lower() not in extensions:
            raise InvalidArgumentError(f"path {path!r}: expected one of {', '.join(extensions)}")
        if must_exist and not real.is_file():
            raise InvalidArgumentError(f"path {path!r}: no such file")
        if not must_exist and not real.parent.is_dir():
            raise InvalidArgumentError(f"path {path!r}: folder {real.parent} does not exist")
        return real

    def _inside(self, real: Path) -> bool:
        return any(real == r or r in real.parents for r in self.roots)

    def listing(self, extensions) -> list[str]:
        """The files of the folders with these extensions, as `resolve` would open them (a symlink to a file
        outside the folders is not listed: the page could not open it)."""
        out = []
        for r in self.roots:
            for entry in sorted(r.iterdir()):
                if entry.is_file() and entry.suffix.lower() in extensions and \
                        self._inside(Path(os.path.realpath(entry))):
                    out.append(str(entry))
        return out


# ------------------------------------------------------------------------------------------- argument checks

def _int(msg: dict, key: str, lo: int, hi: int) -> int:
    v = msg.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise InvalidArgumentError(f"{key} must be an integer, got {type(v).__name__}")
    if not lo <= v < hi:
        raise InvalidArgumentError(f"{key} = {v} is outside [{lo}, {hi})")
    return v


def _vec3(msg: dict, key: str) -> np.ndarray:
    v = msg.get(key)
    if not isinstance(v, list) or len(v) != 3 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise InvalidArgumentError(f"{key} must be a list of 3 numbers")
    return array(v, key, (3,))


def _follow(msg: dict):
    f = msg.get("follow")
    if f not in FOLLOW:
        raise InvalidArgumentError(f"follow must be null, 'region' or 'face', got {f!r}")
    return f


def _constraints(msg: dict):
    items = msg.get("constraints", [])
    if not isinstance(items, list):
        raise InvalidArgumentError("constraints must be a list of constraint objects")
    return constraints_from_json(json.dumps({"format": JSON_FORMAT, "version": JSON_VERSION,
                                             "constraints": items}))


class StudioSession:
    """The state behind one page. `sequence` is not modified (two sessions may share it)."""

    def __init__(self, sequence: Sequence, folders: Folders, name: str = "sequence"):
        self.folders = folders
        self.style = None           # the last learnt (or loaded) style, kept across `load`
        self._open(sequence, name)

    def _open(self, sequence: Sequence, name: str):
        if not isinstance(sequence, Sequence):
            raise TypeError("sequence must be a cgp.Sequence")
        self.sequence = sequence
        self.name = name
        self.edit_session = EditSession(sequence)
        self.undo_stack: list[tuple[int, np.ndarray | None, np.ndarray | None]] = []
        self.redo_stack: list[tuple[int, np.ndarray | None, np.ndarray | None]] = []
        self.result = None          # (edit version, cgp.Result) of the last learn-and-apply
        self.version = 0
        self._coeffs: dict[tuple, np.ndarray] = {}
        self._face_file = None      # the open rest mesh's face file bytes (op_face_bytes), made once

    # ------------------------------------------------------------------ dispatch

    def handle(self, msg: dict, progress=None) -> tuple[dict, dict]:
        """One request -> (reply header, {name: array}). Raises on bad input (state unchanged)."""
        if not isinstance(msg, dict):
            raise InvalidArgumentError("a request must be a JSON object")
        op = msg.get("op")
        fn = getattr(self, f"op_{op}", None) if isinstance(op, str) and op.isidentifier() else None
        if fn is None:
            raise InvalidArgumentError(f"op: unknown operation {op!r}")
        return fn(msg, progress) if op in ("apply", "apply_style") else fn(msg)

    # ------------------------------------------------------------------ scene

    @property
    def has_basis(self) -> bool:
        return self.sequence.has_mesh and self.edit_session.marker_deformer.mode == "basis"

    def op_scene(self, msg=None):
        seq, lay = self.sequence, self.sequence.layout
        names = list(lay.region_names)
        header = {
            "op": "scene", "name": self.name, "n_frames": seq.n_frames, "n_markers": seq.n_markers,
            "fps": seq.fps, "neutral": seq.neutral, "units": seq.units, "marker_names": list(lay.names),
            "region_names": names, "roles": lay.roles, "has_mesh": seq.has_mesh,
            "mesh_sequence": seq.is_mesh_sequence, "has_style": self.style is not None,
        }
        bufs = {"markers": seq.markers.astype(np.float32),
                "marker_regions": np.array([names.index(r) if r in names else -1 for r in lay.regions],
                                           dtype=np.int32)}
        if seq.has_mesh:
            bufs["rest"] = seq.rest_vertices.astype(np.float32)
            bufs["faces"] = seq.faces.astype(np.uint32)
            bufs["marker_vertices"] = seq.marker_vertices.astype(np.int32)
            d = self.edit_session.marker_deformer
            header["basis"] = d.mode == "basis"
            if d.mode == "basis":
                bufs["basis"] = np.asarray(d.basis, dtype=np.float32)
        if seq.rig is not None:  # a rig take: its shape names and input weights (the weight curves)
            header["shape_names"] = list(seq.rig.names)
            bufs["weights"] = np.asarray(seq.weights, dtype=np.float32)
        header.update(self._state())
        bufs["edit_markers"] = self._edit_markers()
        return header, bufs

    def _edit_markers(self) -> np.ndarray:
        """The edited frames' markers (K, M, 3) float32, in the order of _state()'s "edited"."""
        ef = self.edit_session.edited_frames
        return (np.stack([self.edit_session.edit_of(f) for f in ef]).astype(np.float32) if ef
                else np.zeros((0, self.sequence.n_markers, 3), np.float32))

    def _state(self) -> dict:
        return {"edited": list(self.edit_session.edited_frames), "can_undo": bool(self.undo_stack),
                "can_redo": bool(self.redo_stack), "version": self.version}

    def op_frame_mesh(self, msg):
        """A mesh sequence's own mesh of one frame (the page adds the marker edit through the basis:
        vertices = mesh[f] + W (markers - markers[f]), as EditSession does)."""
        seq = self.sequence
        if not seq.is_mesh_sequence:
            raise InvalidArgumentError("frame_mesh: the sequence has no per-frame mesh")
        f = _int(msg, "frame", 0, seq.n_frames)
        return {"op": "frame_mesh", "frame": f}, {"vertices": seq.mesh_vertices[f].astype(np.float32)}

    def op_state(self, msg):
        return {"op": "state", **self._state()}, {}

    # ------------------------------------------------------------------ dragging

    def _current(self, f: int) -> np.ndarray:
        return self.edit_session.edit_of(f, self.sequence.markers[f])

    def _drag_args(self, msg):
        seq = self.sequence
        f = _int(msg, "frame", 0, seq.n_frames)
        i = _int(msg, "marker", 0, seq.n_markers)
        follow = _follow(msg)
        if follow is not None and not seq.has_mesh:
            raise InvalidArgumentError(f"follow={follow!r} needs a sequence with a mesh")
        return f, i, follow

    def coefficients(self, i: int, follow) -> np.ndarray:
        """How much every marker moves (M,) per unit of drag of marker i: the drag is linear in the offset
        and the thin-shell model is isotropic, so one column of the follow map is exact for any offset.

        The handles are EditSession.drag's (follow="region": the dragged marker and every marker of the other
        regions; "face": the dragged marker and the stabilisers); the solve uses a solve-mode deformer that
        is dropped afterwards, so a session that grabs many markers keeps 90 numbers per marker, not one
        n x h basis each (tests check the result equals EditSession.drag)."""
        key = (i, follow)
        c = self._coeffs.get(key)
        if c is None:
            seq, es = self.sequence, self.edit_session
            if follow is None:
                c = np.zeros(seq.n_markers)
                c[i] = 1.0
            else:  # the session's own follow rule, with a solve-mode deformer dropped afterwards
                def solve_deformer(handle_vertices):
                    return ThinShellDeformer(seq.rest_vertices, seq.faces, handle_vertices, stretch=es._stretch,
                                             bend=es._bend, mode="solve")
                c = follow_offsets(seq, {i: np.array([1.0, 0.0, 0.0])}, follow, solve_deformer)[:, 0]
            self._coeffs[key] = c
        return c

    def op_follow(self, msg):
        """For the page's local path: the follow coefficients of a marker (one call when a drag starts)."""
        f, i, follow = self._drag_args(msg)
        return {"op": "follow", "frame": f, "marker": i}, {"coeffs": self.coefficients(i, follow)}

    def preview(self, f: int, i: int, follow, offset: np.ndarray, out: np.ndarray | None = None):
        """Markers and mesh of frame f with marker i dragged by offset (nothing recorded)."""
        markers = self._current(f) + self.coefficients(i, follow)[:, None] * offset[None, :]
        if not self.sequence.has_mesh:
            return markers, None
        d = self.edit_session.marker_deformer
        return markers, d.deform(markers, out)

    def op_preview(self, msg):
        """The server path: the dragged frame's vertices for one pointer move."""
        f, i, follow = self._drag_args(msg)
        off = _vec3(msg, "offset")
        out = getattr(self, "_preview_out", None)
        if self.sequence.has_mesh and (out is None or out.shape[0] != self.sequence.rest_vertices.shape[0]):
            out = self._preview_out = np.empty((self.sequence.rest_vertices.shape[0], 3), np.float32)
        markers, verts = self.preview(f, i, follow, off, out if self.sequence.has_mesh else None)
        bufs = {"markers": markers.astype(np.float32)}
        if verts is not None:
            bufs["vertices"] = verts
        return {"op": "preview", "frame": f, "marker": i}, bufs

    def _set(self, f: int, markers: np.ndarray | None):
        if markers is None:
            if f in self.edit_session.edited_frames:
                self.edit_session.remove(f)
        else:
            self.edit_session.edit(f, markers)
        self.version += 1

    def _record(self, f: int, after: np.ndarray | None):
        before = self.edit_session.edit_of(f)
        before = None if before is None else before.copy()
        self._set(f, after)
        self.undo_stack.append((f, before, None if after is None else np.array(after)))
        del self.undo_stack[:-MAX_UNDO]
        self.redo_stack.clear()

    def _frame_reply(self, op: str, f: int):
        return ({"op": op, "frame": f, **self._state()},
                {"markers": np.asarray(self._current(f), dtype=np.float32)})

    def op_drag(self, msg):
        """Commit a drag: an editing pair on the server (the markers of EditSession.drag), undoable."""
        f, i, follow = self._drag_args(msg)
        off = _vec3(msg, "offset")
        self._record(f, self._current(f) + self.coefficients(i, follow)[:, None] * off[None, :])
        return self._frame_reply("drag", f)

    def op_reset(self, msg):
        f = _int(msg, "frame", 0, self.sequence.n_frames)
        if f not in self.edit_session.edited_frames:
            raise InvalidArgumentError(f"frame {f} has no edit to reset")
        self._record(f, None)
        return self._frame_reply("reset", f)

    def op_undo(self, msg):
        if not self.undo_stack:
            raise StateError("nothing to undo")
        f, before, after = self.undo_stack.pop()
        self._set(f, before)
        self.redo_stack.append((f, before, after))
        return self._frame_reply("undo", f)

    def op_redo(self, msg):
        if not self.redo_stack:
            raise StateError("nothing to redo")
        f, before, after = self.redo_stack.pop()
        self._set(f, after)
        self.undo_stack.append((f, before, after))
        return self._frame_reply("redo", f)

    # ------------------------------------------------------------------ learning

    def op_recommend(self, msg):
        k = _int(msg, "k", 1, 101)
        frames = self.edit_session.recommend_keyframes(min(k, self.sequence.n_frames))
        return {"op": "recommend", "frames": [int(f) for f in frames]}, {}

    def op_apply(self, msg, progress=None):
        """Learn and apply: region model + GP on the editing pairs, then every frame solved with the
        constraints. Progress is reported by stage (learn, apply, done) and within each: while learning, from the
        C fits (each region's PCA and the ICA, then every likelihood evaluation of the GP: EditSession.learn's
        progress), while applying, per block of 256 frames from the C editor; a closed page stops either at its
        next report (cgp_region_model_opts.progress, cgp_gp_set_progress, cgp_editor_set_progress)."""
        constraints = _constraints(msg)
        if not self.edit_session.edited_frames:
            raise StateError("edit at least one frame before learning (drag a marker)")
        progress = progress or (lambda *a: None)
        t0 = time.perf_counter()
        progress("learning the style", 0.05)
        style = self.edit_session.learn(progress=lambda f: progress("learning the style", 0.05 + 0.45 * f))
        t1 = time.perf_counter()
        progress("applying to every frame", 0.5)
        result = self.edit_session.apply(constraints, progress=lambda f: progress("applying to every frame",
                                                                                   0.5 + 0.45 * f))
        t2 = time.perf_counter()
        self.style = style
        self.result = (self.version, result)
        progress("done", 1.0)
        rec = self.edit_session.recommend_keyframes(min(4, self.sequence.n_frames - len(self.edit_session.edited_frames))) \
            if len(self.edit_session.edited_frames) < self.sequence.n_frames else []
        header = {"op": "apply", "seconds": {"learn": t1 - t0, "apply": t2 - t1},
                  "recommended": [int(f) for f in rec], **self._state()}
        return header, {"result": result.markers.astype(np.float32),
                        "confidence": np.asarray(result.confidence, dtype=np.float32), **_weights_bufs(result)}

    def op_apply_style(self, msg, progress=None):
        """Apply a saved style (path) or the last learnt one (no path) to the open sequence."""
        constraints = _constraints(msg)
        progress = progress or (lambda *a: None)
        style = self._style_at(msg.get("path"))
        progress("applying the style", 0.3)
        # the style learnt here, on this sequence, keeps its key frames (as "apply" does); another take's does not
        own = style is self.edit_session.style
        result = style.apply(self.sequence, constraints, key_frames=own,
                             progress=lambda f: progress("applying the style", 0.3 + 0.65 * f))
        self.style = style
        self.result = (self.version, result)
        progress("done", 1.0)
        # the editor's own confidence (cgp_editor_report.confidence), as "apply" sends it
        return ({"op": "apply", "recommended": [], **self._state()},
                {"result": result.markers.astype(np.float32),
                 "confidence": np.asarray(result.confidence, dtype=np.float32),
                 **_weights_bufs(result)})

    def _style_at(self, path):
        """A saved style (path) or the last learnt / loaded one (None)."""
        if path is None:
            if self.style is None:
                raise StateError("no style yet: learn one, or give the path of a saved style")
            return self.style
        try:
            return StyleModel.load(self.folders.resolve(path, STYLE_EXTENSIONS, must_exist=True))
        except ImportError:
            raise StateError("loading a style needs StyleModel.load, which this build of cgp does not have "
                             "yet") from None

    def op_style_bytes(self, msg):
        """What the page needs to apply a style itself with the WebAssembly runtime (bindings/wasm), with no
        server round trip per apply: the style file's bytes (a saved style at path, or the last learnt one),
        and the open sequence's markers and neutral-frame markers as float64 (sent as their bytes: the wire's
        arrays are float32), so that the page's result equals the server's `apply_style` (the page applies its own
        constraint list, the one it sends with apply_style, and the style's key frames when key_frames says so)."""
        style = self._style_at(msg.get("path"))
        seq = self.sequence
        style._check_layout(seq)  # as apply_style refuses it: the page must not preview what Apply refuses
        if style.units is not None and seq.units != style.units:
            raise StateError(f"the in-page preview needs the sequence in the style's unit ({style.units}, the "
                             f"sequence is in {seq.units}): use Apply style")
        f64 = lambda a: np.ascontiguousarray(a, "<f8").reshape(-1).view(np.uint8)  # noqa: E731
        # key_frames: the style learnt here keeps its edited frames exactly, as op_apply_style applies it
        own = style is self.edit_session.style
        header = {"op": "style_bytes", "n_frames": seq.n_frames, "n_markers": seq.n_markers, "key_frames": own,
                  **self._state()}
        arrays = {"style": np.frombuffer(style.to_bytes(), np.uint8), "markers_f64": f64(seq.markers),
                  "neutral_f64": f64(seq.markers[seq.neutral])}
        if is_rig_sequence(seq):  # a rig take: the page runs the weights path as StyleModel.apply does
            header["weight_space"] = resolve_weight_space(style, seq, None)[0]
            arrays.update(_rig_at_markers_f64(seq))
        return header, arrays

    def op_face_bytes(self, msg):
        """The open rest mesh's face file (cgp.Face: its thin-shell basis, float32 as the server's result
        meshes), for the page's in-page preview to deform the mesh itself with the WebAssembly runtime. Made
        once per opened sequence (the factorisation is the cost) and not tied to a style's layout JSON, so
        every style of this layout uses it. A mesh sequence (its own mesh per frame) has no single face."""
        seq = self.sequence
        if not seq.has_mesh:
            raise StateError("the open sequence has no mesh: the in-page preview shows its markers")
        if seq.is_mesh_sequence:
            raise StateError("a mesh sequence has its own mesh per frame, which one face file cannot carry: the "
                             "in-page preview shows its markers (Apply style computes the meshes)")
        if self._face_file is None:
            self._face_file = Face((seq.rest_vertices, seq.faces), seq.marker_vertices).to_bytes()
        return ({"op": "face_bytes", "n_vertices": int(len(seq.rest_vertices))},
                {"face": np.frombuffer(self._face_file, np.uint8)})

    # ------------------------------------------------------------------ files

    def op_files(self, msg):
        npz = self.folders.listing(SEQUENCE_EXTENSIONS)
        return {"op": "files", "folders": [str(r) for r in self.folders.roots],
                "sequences": [p for p in npz if not p.lower().endswith(EDITS_SUFFIX)],
                "edits": [p for p in npz if p.lower().endswith(EDITS_SUFFIX)],
                "styles": self.folders.listing(STYLE_EXTENSIONS)}, {}

    def _edits_path(self, msg, must_exist: bool) -> Path:
        p = self.folders.resolve(msg.get("path"), (".npz",), must_exist=must_exist)
        if not p.name.lower().endswith(EDITS_SUFFIX):
            raise InvalidArgumentError(f"path {msg.get('path')!r}: edits files are named *{EDITS_SUFFIX}")
        return p

    def _edits_reply(self, op: str, path: Path, frames: list[int]):
        return ({"op": op, "path": str(path), "frames": frames, **self._state()},
                {"edit_markers": self._edit_markers()})

    def op_save_edits(self, msg):
        """The edited frames to an edits file (resume later with load_edits, or batch with `cgp edit`)."""
        p = self._edits_path(msg, must_exist=False)
        self.edit_session.save_edits(p)
        return self._edits_reply("save_edits", p, list(self.edit_session.edited_frames))

    def op_load_edits(self, msg):
        """The edits of an edits file, each frame's as one undoable edit; other edited frames are kept.
        The whole file is checked (layout, frames) before anything changes."""
        p = self._edits_path(msg, must_exist=True)
        edits = read_edits_file(p, self.sequence)  # every edit checked (layout, frames, reach) before any
        for f, m in edits.items():
            self._record(f, m)
        return self._edits_reply("load_edits", p, list(edits))

    def op_save_style(self, msg):
        if self.style is None:
            raise StateError("no style to save yet: press 'learn and apply' first")
        p = self.folders.resolve(msg.get("path"), STYLE_EXTENSIONS, must_exist=False)
        self.style.save(p)
        return {"op": "save_style", "path": str(p)}, {}

    def edited_markers(self) -> np.ndarray:
        """The last result when it is up to date with the edits, else the sequence with its edited frames."""
        if self.result is not None and self.result[0] == self.version:
            return self.result[1].markers
        m = self.sequence.markers.copy()
        for f, e in ((f, self.edit_session.edit_of(f)) for f in self.edit_session.edited_frames):
            m[f] = e
        return m

    def op_export(self, msg):
        """Write the edited sequence: .npz (markers with the rest mesh) or .glb (mesh animation)."""
        seq = self.sequence
        p = self.folders.resolve(msg.get("path"), EXPORT_EXTENSIONS, must_exist=False)
        markers = self.edited_markers()
        if p.suffix.lower() == ".csv":  # edited rig weights as a Live Link Face CSV (over the input take)
            if seq.rig is None:
                raise InvalidArgumentError("a .csv export writes rig weights: open a weight track with a rig")
            fresh = self.result is not None and self.result[0] == self.version and self.result[1].weights is not None
            W = self.result[1].weights if fresh else seq.rig.solve_weights(markers)
            save_weights(p, seq.rig, W, seq.fps, take=seq.take, base_weights=seq.weights, mapping=seq.mapping,
                         timecode=seq.timecode)
            return {"op": "export", "path": str(p)}, {}
        if p.suffix.lower() == ".npz":
            mesh = (seq.mesh_vertices, seq.faces) if seq.has_mesh and not seq.is_mesh_sequence else None
            if seq.is_mesh_sequence:
                mesh = (self.edit_session.mesh_of(markers), seq.faces)
            out = Sequence(markers, seq.layout, seq.fps, mesh=mesh,
                           marker_vertices=seq.marker_vertices if mesh is not None else None,
                           neutral=seq.neutral, units=seq.units)
        else:
            if not seq.has_mesh:
                raise InvalidArgumentError("a .glb export needs a sequence with a mesh")
            out = Sequence(markers, seq.layout, seq.fps, mesh=(self.edit_session.mesh_of(markers), seq.faces),
                           marker_vertices=seq.marker_vertices, neutral=seq.neutral, units=seq.units)
        out.save(p)
        return {"op": "export", "path": str(p)}, {}

    def op_load(self, msg):
        """Open another sequence (its edits start empty; the last style is kept for 'apply style')."""
        p = self.folders.resolve(msg.get("path"), SEQUENCE_EXTENSIONS, must_exist=True)
        seq = load_sequence(p)
        before = dict(self.__dict__)
        try:  # the scene reply builds the new take's deformer, which may refuse its mesh: then nothing changed
            self._open(seq, p.name)
            return self.op_scene()
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(before)
            raise


def attach_mesh(sequence: Sequence, mesh_path) -> Sequence:
    """`cgp studio --mesh face.obj`: put a rest mesh under a marker sequence; each marker is attached to the
    mesh vertex nearest to it in the neutral frame (so the mesh must be in the markers' space and units)."""
    V, F = read_obj(mesh_path)[:2]
    V = np.asarray(V, dtype=np.float64)
    m0 = sequence.markers[sequence.neutral]
    d2 = ((m0[:, None, :] - V[None, :, :]) ** 2).sum(-1)
    mv = np.argmin(d2, axis=1)
    if len(np.unique(mv)) != len(mv):
        raise InvalidArgumentError(f"{mesh_path}: two markers attach to the same mesh vertex; is the mesh in "
                                   "the markers' space and units?")
    return Sequence(sequence.markers, sequence.layout, sequence.fps, mesh=(V, np.asarray(F, dtype=np.int64)),
                    marker_vertices=mv, neutral=sequence.neutral, units=sequence.units)


def _rig_at_markers_f64(seq) -> dict:
    """A rig take's rig at the markers and its input weights, as float64 bytes for the page's runtime
    (createRig({neutral, deltas, lower, upper}), editSequenceWeights): what StyleModel.apply's weights path gives
    the C inverse rig (Rig._inverse(): the default bounds [0, 1])."""
    rig, mv = seq.rig, seq.rig.marker_vertices
    lower, upper = rig._bounds((0.0, 1.0))
    f64 = lambda a: np.ascontiguousarray(a, "<f8").reshape(-1).view(np.uint8)  # noqa: E731
    return {"rig_neutral_f64": f64(rig.neutral[mv]), "rig_deltas_f64": f64(rig.deltas[:, mv]),
            "rig_lower_f64": f64(lower), "rig_upper_f64": f64(upper), "weights_f64": f64(seq.weights)}


def _weights_bufs(result) -> dict:
    """The edited rig weights of a result (F, K) float32 when the sequence is a rig take, else nothing."""
    W = getattr(result, "weights", None)
    return {} if W is None else {"result_weights": np.asarray(W, dtype=np.float32)}
