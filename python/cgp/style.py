"""A learnt editing style: the region model it lives in, the GP from before to after features, and what is
needed to apply it to another sequence of the same face or of another face with the same layout.

Applying goes through the C editor (cgp_editor, see cgp.h and `cgp.Editor`): per frame, retarget to the style's
source face (the C editor's; cgp.retarget documents it and is the tests' reference), encode, GP mean and
variance, the guard, the constrained solve, the delta decode J (y - x) and the edit carried back to the target
face; result meshes through cgp.pipeline.result_meshes with the face's deformer kept. Files are written
and read by the C library (cgp_style_save / cgp_style_load: container kind 'STYL', sections RMOD, GPRC, META),
so an engine loads them without Python.

The guard (shrinking the predicted edit on frames unlike the edited ones, see cgp_editor step 4) has ONE
default for every path to an edit -- `StyleModel.apply`, `EditSession.apply`, the studio's "apply" and "apply
style", `cgp edit` / `cgp transfer` and an engine's cgp_editor: `guard=None` everywhere means "the style's own
flag", which is saved in the style file and defaults to on (cgp_style_opts_default in cgp.h). Pass
guard=True/False to override it for one call, or `EditSession.learn(guard=...)` to change the saved flag.

Key frames: a style keeps the edited frames it was learnt from (indices and edited markers, the file's KEYS
section). `apply(..., key_frames=True)` on the style's own face (e.g. its own sequence) returns those frames'
edits exactly, as `EditSession.apply` does: the C editor's cgp_editor_set_key_frames, which an engine calls
with cgp_style_key_frames / cgp_style_key_markers.

Rig sequences (issue 15): a style learnt on one keeps a weight-space model (the file's WSPC section) and the
space its edited weights are made in; `apply` to a rig sequence runs the C editor's weights path in that space
(cgp.weight_space documents the spaces and the one default)."""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from . import _cgp, _json
from ._handle_lock import HandleLock
from .constraints import Constraint, build_c_list, in_units, warn_unmet
from .deformer import ThinShellDeformer
from .errors import FileFormatError, InvalidArgumentError, StateError
from .formats._io import fspath, require_file
from .gp import GaussianProcess
from .layout import MarkerLayout
from .region_model import RegionModel
from .results import Result, attach_rig_weights, result_meshes
from .sequence import Sequence
from .solver import _reports
from .units import canonical_unit, unit_factor
from .weight_space import (GAIN_FLOOR, MODEL_CODES, PRIOR_WEIGHT, SPACE_CODES, check_space, is_rig_sequence,
                           resolve)


class StyleModel:
    """Made by `EditSession.learn`, or `StyleModel.load(path)`.

    `region_model` and `gp` are read-only views of the C style's own models (cgp_style_region_model /
    cgp_style_gp, borrowed, not copied): what apply, save and an engine use, read in place. Each view keeps the
    C style alive as long as it is referenced; its mutators (RegionModel.set_labels, the labels setter) raise
    StateError: a style does not change once made. GaussianProcess.fit on the view fits a new GP of its own.

    Threads: `apply` and `save` may be called from many threads at once: the C style is read-only once made
    and the C editors it keeps (one per target face) are used under this object's lock, one call after
    another (each call threaded inside C over frames). The views' reads (encode, decode, predict, ...) are
    const in C and safe from any thread.
    """

    def __init__(self, region_model, gp, layout: MarkerLayout, source_neutral, *, fps: float = 30.0,
                 edited_frames=(), timings=None, source_features=None, units: str | None = None,
                 key_markers=None, guard: bool | None = None, weight_gp=None, weight_space: str = "markers",
                 weight_shapes=None, weight_selection=None, weight_model: str = "additive",
                 weight_prior: float = PRIOR_WEIGHT, weight_inputs=None, weight_loadings=None, _c_style=None):
        self.region_model = region_model
        self.gp = gp
        self.layout = layout
        self.source_neutral = np.asarray(source_neutral, dtype=np.float64)
        self.fps = float(fps)
        self.edited_frames = np.asarray(edited_frames, dtype=np.int64)
        # the edited markers of those frames (K, M, 3), kept exactly by apply(key_frames=True); None: unknown
        self.key_markers = None if key_markers is None else np.asarray(key_markers, dtype=np.float64)
        if guard not in (None, True, False):
            raise InvalidArgumentError(f"guard must be None (the library's default), True or False, got {guard!r}")
        self._guard = guard     # the saved guard flag (None: cgp_style_opts_default's)
        # the features of the sequence learnt on (F, d): the guard's novelty reference (cgp_style_opts)
        self.source_features = None if source_features is None else np.asarray(source_features, np.float64)
        self.timings = dict(timings or {})
        # the weight-space model (cgp.weight_space): GP from input to edited rig weights, the space chosen, the
        # rig's shape names it maps, and how it was chosen (leave-one-out errors); saved with the style
        self.weight_gp = weight_gp
        self.weight_space = weight_space
        self.weight_model = weight_model
        self.weight_prior = float(weight_prior)  # mu of the "both" space (cgp.weight_space.PRIOR_WEIGHTS)
        # the low-rank models (cgp.weight_space): the GP's input shapes (d,) and the loadings (K, rank); else None
        self.weight_inputs = None if weight_inputs is None else np.asarray(weight_inputs, dtype=np.int64)
        self.weight_loadings = None if weight_loadings is None else np.asarray(weight_loadings, dtype=np.float64)
        self.weight_shapes = None if weight_shapes is None else [str(n) for n in weight_shapes]
        self.weight_selection = dict(weight_selection or {})
        # the length unit of the source face (None: a file from before units were kept; no conversion)
        self.units = None if units is None else canonical_unit(units)
        self._c = _c_style      # the cgp._cgp.Style: the loaded one, or made here from region_model and gp
        self._editors = {}      # (target neutral bytes or None, guard) -> cgp._cgp.Editor
        self._deformers = {}    # digest of (rest mesh, faces, marker vertices) -> its marker ThinShellDeformer
        self._lock = HandleLock("StyleModel")  # a C editor is used by one thread at a time
        if _c_style is None:  # the C style copies the given models once (cgp_style_create); then the views
            threads = getattr(gp, "threads", 0)
            c = self._c_style()
            self.region_model = RegionModel._from_handle(c.region_model_view(), "the style")
            self.gp = GaussianProcess._from_handle(c.gp_view())
            self.gp.threads = threads

    @property
    def guard(self) -> bool:
        """The style's guard flag: what `apply(guard=None)` and an engine's cgp_editor use (saved in the file)."""
        return bool(self._c_style().guard_enabled)

    def _set_weight_space(self, gp, space: str, shapes, selection: dict, model: str = "additive",
                          prior: float = PRIOR_WEIGHT, inputs=None, loadings=None) -> None:
        """The weight-space model (cgp.weight_space.learn; `inputs` and `loadings` for the low-rank models); the C
        style is remade on next use."""
        if space not in SPACE_CODES or model not in MODEL_CODES:
            raise InvalidArgumentError(f"weight space must be one of {list(SPACE_CODES)} and model one of "
                                       f"{list(MODEL_CODES)}, got {space!r}, {model!r}")
        if not (np.isfinite(prior) and prior > 0):
            raise InvalidArgumentError(f"prior (the 'both' space's weight) must be finite and > 0, got {prior!r}")
        with self._lock:
            self.weight_gp, self.weight_space, self.weight_model = gp, space, model
            self.weight_prior = float(prior)
            self.weight_inputs = None if inputs is None else np.asarray(inputs, dtype=np.int64)
            self.weight_loadings = None if loadings is None else np.asarray(loadings, dtype=np.float64)
            self.weight_shapes = None if gp is None else [str(n) for n in shapes]
            self.weight_selection = dict(selection)
            self._c = None
            self._editors.clear()

    @property
    def n_edits(self) -> int:
        return int(self.gp.n_train)

    # ---------------------------------------------------------------- applying

    def _check_layout(self, sequence) -> None:
        """Refuses a sequence of another layout (apply, and the studio's style_bytes for the in-page apply)."""
        if sequence.layout.names != self.layout.names:
            raise InvalidArgumentError(
                f"the style was learnt on a layout of {len(self.layout)} markers "
                f"({', '.join(self.layout.names[:3])}, ...); the sequence's layout differs "
                f"({len(sequence.layout)} markers: {', '.join(sequence.layout.names[:3])}, ...)")

    def apply(self, sequence: Sequence, constraints=(), *, guard: bool | None = None, threads: int | None = None,
              mesh: bool = True, progress=None, key_frames: bool = False, space: str | None = None):
        """Apply the style to another sequence (of this face or of another face with the same layout).
        Motion is carried to the source face relative to the neutral frames (see cgp.retarget), edited there
        and the edit re-expressed on the target face. A sequence in another declared unit than the style's is
        converted to the style's unit first and the result back (markers and mesh). `mesh=False` skips the
        deformed meshes (result.mesh is None): on a rest-mesh take they cost ~30x the edit itself. progress:
        None or a callable taking the share of frames edited (see cgp.Editor.edit_sequence): a true return or an
        exception it raises stops the C editor between blocks of frames. guard: None (the style's flag, see the
        module's docstring), True or False. key_frames=True: the style's edited frames return their edits
        exactly (the sequence must be on the style's own face: its neutral equal to the style's source neutral),
        so applying a style to the sequence it was learnt on equals `EditSession.apply`. space (rig sequences:
        how result.weights are made): None, the style's saved space, or "markers" / "weights" / "both" / "auto"
        for this call (see cgp.weight_space); result.report["weight_space"] says which was used."""
        if not isinstance(sequence, Sequence):
            raise TypeError("sequence must be a cgp.Sequence")
        check_space(space)
        self._check_layout(sequence)
        back, original = 1.0, sequence
        if self.units is not None and sequence.units != self.units:
            back = unit_factor(self.units, sequence.units)
            sequence = sequence.to_units(self.units)  # its rig too, so the weights path applies as is
        # The retarget (similarity fit, per-region scales) is the C editor's, made once per target face and
        # cached with it; here only whether the face is the style's own (the editor's identity test).
        neutral = np.ascontiguousarray(sequence.markers[sequence.neutral], dtype=np.float64)
        target = None if np.array_equal(neutral, self.source_neutral) else neutral
        if key_frames and target is not None:
            raise InvalidArgumentError("key_frames=True keeps the style's edited frames, which are on its own face: "
                                       "the sequence's neutral frame differs from the style's source neutral")
        mesher = self._mesher(sequence) if mesh and sequence.has_mesh else (lambda markers: None)
        result = self._apply_features(sequence, constraints, guard=guard, threads=threads, target_neutral=target,
                                      mesh_fn=mesher, progress=progress, key_frames=bool(key_frames),
                                      space=space, lengths=back, units=original.units)
        if back != 1.0:
            result.markers = result.markers * back
            if "rig_residual" in result.report:  # a length, as attach_rig_weights gives it: the take's unit
                result.report["rig_residual"] = result.report["rig_residual"] * back
            if result.mesh is not None:
                result.mesh = (result.mesh * back).astype(result.mesh.dtype, copy=False)
        result.sequence = original  # what result.save writes it with (layout, rate, take, rig)
        if result.weights is not None:
            return result
        return attach_rig_weights(result, original, threads)  # in the take's own unit, the rig's

    def _apply_features(self, sequence: Sequence, constraints, *, guard, threads, mesh_fn, target_neutral=None,
                        progress=None, key_frames: bool = False, retarget=None, space=False, lengths=1.0,
                        units=None):
        """The C editor over the sequence. space: False, the markers alone; else (a rig sequence in the style's
        unit) the weights path in that space (None: the style's; see cgp.weight_space), result.weights set.
        lengths: the take's unit per style unit (apply's `back`): the constraints' absolute lengths are in the
        take's unit (`units`) and are solved in the style's, and the reports' lengths come back in the take's."""
        if isinstance(constraints, Constraint):
            constraints = [constraints]
        constraints = tuple(constraints or ())
        solved = in_units(constraints, 1.0 / lengths) if lengths != 1.0 else constraints
        if threads is None:
            threads = 0
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
            raise InvalidArgumentError(f"threads must be None or an int >= 0, got {threads!r}")
        if guard not in (None, True, False):
            raise InvalidArgumentError(f"guard must be None (the style's flag), True or False, got {guard!r}")
        _check_frame_ranges(constraints, sequence.n_frames)
        keys = self._key_frames_in(sequence.n_frames) if key_frames else None
        timings = {}
        t0 = time.perf_counter()
        target = target_neutral
        if retarget is not None and not retarget.is_identity:  # a cgp.retarget.Retarget (the tests' reference)
            target = retarget.target_neutral
        clist = build_c_list(solved, self.region_model, self.gp.mean_edit()) if constraints else None
        weights, ws_info = None, None
        if space is not False and is_rig_sequence(sequence):
            used, note = resolve(self, sequence, space)
            ws_info = {"space": used, "requested": space, **self.weight_selection}
            ws_info["requested"] = space
            if note:
                ws_info["note"] = note
            inv = sequence.rig._inverse()
        with self._lock:
            editor = self._editor(target, guard)
            editor.set_constraints(clist)
            editor.set_key_frames(*keys) if keys is not None else editor.set_key_frames(None)
            if ws_info is None:
                markers, _, confidence, d = editor.edit_sequence(sequence.markers, 0, False, int(threads), progress)
            else:  # the weights path: weights -> the rig's markers (C) -> the edit -> weights in the chosen space
                editor.set_weight_space(SPACE_CODES[ws_info["space"]])  # before the rig: it checks the shapes
                editor.set_rig(inv)
                try:
                    weights, markers, _, confidence, d = editor.edit_sequence_weights(
                        np.ascontiguousarray(sequence.weights, dtype=np.float64), 0, False, int(threads), progress)
                finally:
                    editor.set_rig(None)
        if constraints and lengths != 1.0:
            for k in ("residual", "requested", "tolerance"):
                d[k] = d[k] * lengths
        reports = _reports(constraints, d, sequence.n_frames) if constraints else None
        warn_unmet(constraints, reports, units or sequence.units)
        t1 = time.perf_counter()
        timings["edit"] = t1 - t0  # retarget, encode, GP, guard, solve, delta decode (C editor)
        mesh = mesh_fn(markers)
        timings["mesh"] = time.perf_counter() - t1
        # guard_factor: how much of the predicted edit each frame kept; novelty: 1 on frames like the sequence
        # the style was learnt on, toward 0 on unlike ones (1 with the guard off)
        report = {"frames": reports, "timings": timings, "guard_factor": d["guard_factor"], "novelty": d["novelty"]}
        if ws_info is not None:
            report["rig_residual"] = d["rig_residual"]
            report["weight_space"] = ws_info
        result = Result(markers, mesh, confidence, report)
        result.weights = weights
        return result

    def _mesher(self, sequence: Sequence):
        """markers (F, M, 3) -> result meshes of `sequence` (cgp.pipeline.result_meshes, as EditSession.apply),
        with the face's marker deformer factorised once and kept (up to 8 faces) rather than per apply."""
        rest, faces, mv = (np.ascontiguousarray(a) for a in (sequence.rest_vertices, sequence.faces,
                                                             sequence.marker_vertices))
        key = hashlib.blake2b(b"".join(a.tobytes() + str(a.shape).encode() for a in (rest, faces, mv)),
                              digest_size=16).digest()
        with self._lock:
            d = self._deformers.get(key)
            if d is None:
                if len(self._deformers) >= 8:
                    self._deformers.clear()
                d = self._deformers[key] = ThinShellDeformer(rest, faces, mv)
        return lambda markers: result_meshes(sequence, d, markers)

    def _key_frames_in(self, n_frames: int):
        """(frames, markers) of the style's key frames inside a sequence of n_frames (for cgp_editor_set_key_frames)."""
        if self.key_markers is None or len(self.key_markers) != len(self.edited_frames):
            raise StateError("this style does not hold its key frames' edited markers (made without them, or "
                             "loaded from a file written before they were saved): key_frames=True is not possible")
        inside = self.edited_frames < n_frames
        return (np.ascontiguousarray(self.edited_frames[inside]),
                np.ascontiguousarray(self.key_markers[inside]))

    # ---------------------------------------------------------------- the C side

    def _layout_json(self) -> str:
        meta = {"layout": self.layout.to_dict(), "edited_frames": [int(f) for f in self.edited_frames],
                # the region model's regions in feature order: what a Regions constraint names, for the engine
                # wrappers (C#, WebAssembly), which read this JSON and not the Python layout
                "region_names": list(self.region_model.region_names)}
        if self.units is not None:
            meta["units"] = self.units
        if self.weight_gp is not None:  # the rig shapes the WSPC section's GP maps, and how its space was chosen
            meta["weight_shapes"] = self.weight_shapes
            meta["weight_selection"] = self.weight_selection
        return json.dumps(meta)

    def _c_style(self):
        """The C style (cgp_style) of this model, made once (by __init__: a copy of the given region model and GP)."""
        if self._c is None:
            keys = None, None
            if self.key_markers is not None and len(self.edited_frames):
                order = np.argsort(self.edited_frames, kind="stable")
                self.edited_frames, self.key_markers = self.edited_frames[order], self.key_markers[order]
                keys = self.edited_frames, self.key_markers
            wgp = None if self.weight_gp is None else self.weight_gp._fitted()
            self._c = _cgp.Style.create(self.region_model._h, self.gp._fitted(), self.source_neutral,
                                        self._layout_json(), self.fps, self._guard, self.source_features, *keys,
                                        weight_gp=wgp, weight_space=SPACE_CODES[self.weight_space],
                                        weight_prior=self.weight_prior, weight_model=MODEL_CODES[self.weight_model],
                                        weight_gain_floor=GAIN_FLOOR, weight_inputs=self.weight_inputs,
                                        weight_loadings=self.weight_loadings)
        return self._c

    def _editor(self, target_neutral, guard):
        key = (None if target_neutral is None else np.ascontiguousarray(target_neutral, np.float64).tobytes(),
               guard)
        ed = self._editors.get(key)
        if ed is None:
            if len(self._editors) >= 8:
                self._editors.clear()
            ed = _cgp.Editor(self._c_style(), target_neutral=target_neutral, guard=-1 if guard is None else int(guard))
            self._editors[key] = ed
        return ed

    # ---------------------------------------------------------------- files

    def save(self, path) -> None:
        """Writes the style with the C library (cgp_style_save: versioned, checksummed, atomic)."""
        self._c_style().save(fspath(path))

    def to_bytes(self) -> bytes:
        """The file image `save` writes (cgp_style_save_memory)."""
        return self._c_style().to_bytes()

    @classmethod
    def load(cls, path) -> "StyleModel":
        """Reads a file written by `save` (or by any libcgp cgp_style_save); damaged, truncated or newer files
        raise cgp.errors.FileFormatError / FileVersionError."""
        path = fspath(path)
        require_file(path)  # before the C loader opens it: a FIFO would block, a device never end
        return cls._from_c(_cgp.Style.load(path), path)

    @classmethod
    def from_bytes(cls, data: bytes) -> "StyleModel":
        return cls._from_c(_cgp.Style.from_bytes(bytes(data)), "style bytes")

    @classmethod
    def _from_c(cls, c, where: str) -> "StyleModel":
        try:
            meta = _json.loads(c.layout_json)
            layout = MarkerLayout.from_dict(meta["layout"])
            edited = meta.get("edited_frames", [])
            units = meta.get("units")
            if units is not None:
                units = canonical_unit(units, f"{where}: units")
            weight_shapes = meta.get("weight_shapes")
            weight_selection = meta.get("weight_selection") or {}
            if not isinstance(weight_selection, dict) or (weight_shapes is not None and not isinstance(weight_shapes, list)):
                raise TypeError("weight_shapes must be a list and weight_selection an object")
        except (ValueError, KeyError, TypeError) as e:
            raise FileFormatError(f"{where}: the style's layout JSON is damaged ({e})") from None
        # read-only views of the style's own models (cgp_style_region_model / cgp_style_gp, borrowed, not
        # copied): each keeps the C style alive; the editors read the same memory
        model = RegionModel._from_handle(c.region_model_view(), where)
        if len(c.key_frames):  # the KEYS section: frames and their edited markers (files before it: the JSON's)
            edited, key_markers = c.key_frames, c.key_markers
        else:
            key_markers = None
        wgp = c.weight_gp_view()
        loadings = c.weight_loadings  # (K, rank) for the low-rank models, else None
        n_mapped = None if wgp is None else (wgp.d_in if loadings is None else len(loadings))
        if wgp is not None and (weight_shapes is None or len(weight_shapes) != n_mapped):
            raise FileFormatError(f"{where}: the weight-space model maps {n_mapped} weights but the style names "
                                  f"{'no' if weight_shapes is None else len(weight_shapes)} rig shapes")
        return cls(model, GaussianProcess._from_handle(c.gp_view()), layout, c.source_neutral, fps=c.fps,
                   edited_frames=edited, units=units, key_markers=key_markers, guard=bool(c.guard_enabled),
                   weight_gp=None if wgp is None else GaussianProcess._from_handle(wgp),
                   weight_space={v: k for k, v in SPACE_CODES.items()}[c.weight_space],
                   weight_shapes=weight_shapes if wgp is not None else None, weight_selection=weight_selection,
                   weight_model={v: k for k, v in MODEL_CODES.items()}[c.weight_model],
                   weight_prior=float(c.weight_prior), weight_inputs=c.weight_inputs, weight_loadings=loadings,
                   _c_style=c)

    def __repr__(self) -> str:
        return (f"StyleModel({self.n_edits} edits, {self.region_model.n_features} features, "
                f"{len(self.layout)} markers)")


def _check_frame_ranges(constraints, n_frames: int) -> None:
    """As cgp_solver_solve_sequence: a constraint's frame range must lie inside the sequence."""
    for i, c in enumerate(constraints):
        frames = getattr(c, "frames", None)
        rng = None
        if frames is not None:
            rng = (int(frames[0]), int(frames[1]))
        elif hasattr(c, "start") and hasattr(c, "end"):
            rng = (int(c.start), int(c.end))
        if rng is not None and rng[1] > n_frames:
            raise InvalidArgumentError(f"constraints[{i}] ({type(c).__name__}) covers frames {rng[0]}..{rng[1]} "
                                       f"but the sequence has {n_frames} frames")
