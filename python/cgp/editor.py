"""The engine-facing editor (cgp_editor of the C library) from Python: a style applied frame by frame.

    style = cgp.StyleModel.load("walk.cgps")
    ed = cgp.Editor(style, mesh=(V, faces), marker_vertices=mv, target_neutral=seq.markers[seq.neutral])
    ed.set_constraints([cgp.KeepSpeech()])
    markers, verts, confidence = ed.edit_frame(f, frame_markers, mesh=True)
    markers, verts, confidence, reports = ed.edit_sequence(seq.markers, mesh=True)

Per frame: retarget to the style's source face (see cgp.retarget), encode, GP mean and variance (Eq. 3), the
guard (the edit scaled by a smoothstep of the confidence 1 - V/theta2), the constrained solve (Eq. 6 with
Eq. 7 weights), the delta decode J (y - x), the edit carried back to the target face, and the rest mesh
deformed with its handle vertices at the edited markers (linear thin shell, basis mode). Nothing is allocated
per frame in C. `StyleModel.apply` and `EditSession.apply` run this same C code.
"""

from __future__ import annotations

import numpy as np

from . import _cgp
from ._handle_lock import HandleLock
from ._arrays import number
from .constraints import Constraint, build_c_list
from .errors import InvalidArgumentError
from .face import Face
from .rig import Rig
from .solver import _reports
from .weight_space import SPACE_CODES
from .style import StyleModel

__all__ = ["Editor"]

_PRECISIONS = {"float32": 0, "float64": 1, "float16": 2}


class Editor:
    """cgp_editor over a `cgp.StyleModel`.

    mesh: None or (V (n, 3), faces (f, 3)) rest mesh; marker_vertices (M,) its handle vertex per marker.
    target_neutral: (M, 3) neutral frame of the face being edited (None: the style's own face).
    guard: None (the style's default, on), True or False. dtype: the deformer basis precision;
    float32_output: vertices come back as float32 (the engine path, cgp_deformer_deform_f32).
    face: a cgp.Face instead of mesh and marker_vertices (cgp_editor_create_face: the mesh's precomputed basis,
    nothing factorised; its stretch, bend and dtype are the face's), as the engine runtime makes editors.

    Threads: the C editor owns per-frame scratch and is used by one thread at a time (cgp.h); this class
    enforces that with a lock around every call, so one Editor shared by several threads gives the serial
    results, one call after another. For parallel work make one Editor per thread, or give edit_sequence
    the whole sequence (threaded inside C, bit-identical for any thread count).
    """

    def __init__(self, style, mesh=None, marker_vertices=None, target_neutral=None, *, guard=None,
                 stretch: float = 1.0, bend: float = 1.0, dtype: str = "float32", float32_output: bool = False,
                 threads: int = 0, method: str = "lm", face=None):
        if not isinstance(style, StyleModel):
            raise TypeError(f"style must be a cgp.StyleModel, got {type(style).__name__}")
        if dtype not in _PRECISIONS:
            raise InvalidArgumentError(f"dtype must be 'float32', 'float64' or 'float16', got {dtype!r}")
        if guard not in (None, True, False):
            raise InvalidArgumentError(f"guard must be None, True or False, got {guard!r}")
        if (mesh is None) != (marker_vertices is None):
            raise InvalidArgumentError("mesh and marker_vertices must be given together")
        if face is not None:
            if not isinstance(face, Face):
                raise TypeError(f"face must be a cgp.Face, got {type(face).__name__}")
            if mesh is not None:
                raise InvalidArgumentError("give either mesh and marker_vertices or face, not both")
        V = F = None
        if mesh is not None:
            try:
                V, F = mesh
            except (TypeError, ValueError):
                raise TypeError("mesh must be a (V, faces) pair") from None
        self.style = style
        self._model = style.region_model
        self._c = _cgp.Editor(style._c_style(), V, F, marker_vertices, target_neutral,
                              -1 if guard is None else int(guard), float(stretch), float(bend),
                              _PRECISIONS[dtype], bool(float32_output), int(threads), method,
                              None if face is None else face._c)
        self._constraints = ()
        self._lock = HandleLock("Editor")  # the C editor is one thread at a time; the binding releases the GIL

    @property
    def n_markers(self) -> int:
        return self._c.n_markers

    @property
    def n_vertices(self) -> int:
        return self._c.n_vertices

    @property
    def guard(self) -> bool:
        return self._c.guard

    @property
    def retarget(self):
        """(R (3, 3) target -> source, s, k (M,)) as in cgp.retarget.Retarget."""
        return self._c.retarget

    def set_constraints(self, constraints=()) -> None:
        if isinstance(constraints, Constraint):
            constraints = [constraints]
        constraints = tuple(constraints or ())
        clist = build_c_list(constraints, self._model, self.style.gp.mean_edit()) if constraints else None
        with self._lock:
            self._c.set_constraints(clist)
            self._constraints = constraints

    def set_rig(self, rig, bounds=(0.0, 1.0), sparsity: float = 0.0, smooth: float = 0.0) -> None:
        """Drive the editor by a cgp.Rig's weights (cgp_editor_set_rig): see edit_weights. None removes it.
        The rig's markers must be the style's layout; create the editor with target_neutral = the rig's
        neutral markers when the rig is another face. sparsity and smooth (>= 0, unit-free) as in
        Rig.solve_weights: edit_weights couples the frames of a sequence with smooth, edit_frame_weights pulls
        toward the `prev` weights it is given."""
        if rig is None:
            with self._lock:
                self._c.set_rig(None)
                self._rig = None
            return
        if not isinstance(rig, Rig):
            raise TypeError(f"rig must be a cgp.Rig, got {type(rig).__name__}")
        if rig.layout is not None and rig.layout.names != self.style.layout.names:
            raise InvalidArgumentError("rig: its marker layout differs from the style's")
        sparsity, smooth = number(sparsity, "sparsity", minimum=0), number(smooth, "smooth", minimum=0)
        if self.weight_space != "markers" and self.style.weight_shapes is not None \
                and list(rig.names) != self.style.weight_shapes:
            raise InvalidArgumentError(f"rig: the style edits weights in space {self.weight_space!r} with a model "
                                       "for another rig's shapes; call set_weight_space('markers') first")
        with self._lock:
            self._c.set_rig(rig._inverse(bounds), float(sparsity), float(smooth))
        self._rig = rig

    def set_key_frames(self, frames=None, markers=None) -> None:
        """Frames whose edits are returned exactly (cgp_editor_set_key_frames): frame indices (K,) strictly
        increasing and their edited markers (K, M, 3), e.g. a style's own (`style.edited_frames`,
        `style.key_markers`) on its own face; None removes them."""
        with self._lock:
            if frames is None:
                self._c.set_key_frames(None)
            else:
                self._c.set_key_frames(np.ascontiguousarray(frames, dtype=np.int64),
                                       np.ascontiguousarray(markers, dtype=np.float64))

    def set_weight_space(self, space: str | None = None) -> None:
        """The space the weights path edits in (cgp_editor_set_weight_space; see cgp.weight_space): None, the
        style's saved one (the default), or "markers" / "weights" / "both" ("weights" and "both" need the
        style's weight-space model, for the rig's shapes)."""
        if space is not None and space not in SPACE_CODES:
            raise InvalidArgumentError(f"space must be None or one of {list(SPACE_CODES)}, got {space!r}")
        rig = getattr(self, "_rig", None)
        if space not in (None, "markers") and rig is not None and self.style.weight_shapes is not None \
                and list(rig.names) != self.style.weight_shapes:
            raise InvalidArgumentError("set_weight_space: the style's weight-space model is for another rig's shapes")
        with self._lock:
            self._c.set_weight_space(-1 if space is None else SPACE_CODES[space])

    @property
    def weight_space(self) -> str:
        """The space the weights path edits in now ("markers", "weights" or "both")."""
        return {v: k for k, v in SPACE_CODES.items()}[self._c.weight_space]

    def edit_weights(self, weights, first_frame: int = 0, mesh: bool = False, threads: int = 0):
        """Weights (F, K) in -> (edited weights (F, K), edited markers (F, M, 3), vertices or None,
        confidence (F,), report dict with per-frame rig_residual, guard_factor, ...): the weights through the
        rig to markers, the edit, and back to weights (cgp_editor_edit_sequence_weights): the weights equal
        ``rig.solve_weights(edited markers)`` bit for bit (warm starts in chunks of frames), for any threads."""
        if getattr(self, "_rig", None) is None:
            raise InvalidArgumentError("edit_weights needs a rig: call set_rig(rig) first")
        with self._lock:
            return self._c.edit_sequence_weights(weights, int(first_frame), bool(mesh), int(threads))

    def edit_frame_weights(self, frame: int, weights, prev=None):
        """One frame of a weight-driven face (cgp_editor_edit_frame_weights_from): weights (K,) -> (edited
        weights (K,), edited markers (M, 3), confidence, report dict with rig_residual, rig_iterations).
        prev: the weights this call returned for the previous frame (warm start; with set_rig(smooth > 0)
        also the smoothness target), or None for an independent frame (a cold start: the sequence call's
        answer within the solver's KKT tolerance)."""
        if getattr(self, "_rig", None) is None:
            raise InvalidArgumentError("edit_frame_weights needs a rig: call set_rig(rig) first")
        with self._lock:
            return self._c.edit_frame_weights(int(frame), weights, prev)

    def edit_frame(self, frame: int, markers, mesh: bool = False):
        """(edited markers (M, 3), vertices (n, 3) or None, confidence) for one frame."""
        with self._lock:
            return self._c.edit_frame(int(frame), markers, bool(mesh))

    def edit_sequence(self, markers, first_frame: int = 0, mesh: bool = False, threads: int = 0, progress=None):
        """(markers (F, M, 3), vertices (F, n, 3) or None, confidence (F,), SolveReports (a SolveReport per
        frame, made when read) or None).

        progress: None, or a callable taking the share of frames done (called between blocks of 256 frames,
        cgp_editor_set_progress); a true return raises cgp.errors.CancelledError, an exception it raises stops
        the C call and is re-raised."""
        with self._lock:
            out, verts, conf, d = self._c.edit_sequence(markers, int(first_frame), bool(mesh), int(threads),
                                                        progress)
            constraints = self._constraints
        reports = _reports(constraints, d, len(out)) if constraints else None
        return out, verts, conf, reports


def similarity_fit(source, target):
    """(R, s, t) minimising |s R source_i + t - target_i|^2, computed in C (cgp_similarity_fit)."""
    return _cgp.similarity_fit(np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64))


def rigid_fit(source, target):
    """(R, t) minimising |R source_i + t - target_i|^2 (Kabsch; R a proper rotation), computed in C
    (cgp_rigid_fit: the similarity fit's rotation with s = 1)."""
    return _cgp.rigid_fit(np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64))
