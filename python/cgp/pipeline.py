"""The paper's whole pipeline (Fig. 1): key-frame edits -> region features -> GP style -> constrained solve.

    seq = cgp.Sequence(markers, layout, fps, mesh=(V, faces), marker_vertices=mv)
    session = cgp.EditSession(seq)
    session.drag(120, {"mouth_corner_L": (0, -2, 0)}, follow="region")
    ...
    style = session.learn()
    result = session.apply([cgp.KeepSpeech()])
    result.markers, result.mesh, result.confidence

Choices that differ from the paper's literal model, each measured on real face tracks (see the issues):
- the GP learns the edit (identity mean), so a frame unlike every edited one keeps its own pose;
- the prediction is decoded as a delta on the original markers, so what the basis does not represent is kept;
- the region basis is augmented with the edited frames, so an edit the sequence never shows is representable;
- `guard` shrinks the predicted edit as the GP variance rises: on by default, the same default for every path to
  an edit (the style's saved flag; see cgp.style).
"""

from __future__ import annotations

import re
import sys
import time
from typing import Mapping

import numpy as np

from . import _cgp
from ._arrays import array, check_magnitude
from .deformer import ThinShellDeformer
from .errors import CancelledError, InvalidArgumentError, NonFiniteError, StateError
from .formats import edits as edits_file
from .gp import GaussianProcess, kernel_matrix, median_distance
from .progress import sub_progress
from .region_model import RegionModel
from .results import EditResult, Result, _has_rig, attach_rig_weights, result_meshes  # noqa: F401 (re-exported)
from .sequence import Sequence
from .style import StyleModel
from . import weight_space
from .weight_space import check_space



def _frame_index(frame, n_frames: int, name: str = "frame") -> int:
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)):
        raise TypeError(f"{name} must be an integer frame index, got {type(frame).__name__}")
    f = int(frame)
    if not 0 <= f < n_frames:
        raise InvalidArgumentError(f"{name} = {f} is outside the sequence's {n_frames} frames")
    return f


def _markers_array(markers, n_markers: int, name: str) -> np.ndarray:
    return array(markers, name, (n_markers, 3))


def check_edit_reach(seq: Sequence, frame: int, markers: np.ndarray) -> None:
    """Refuse an edit of `frame` whose markers lie absurdly far from the face (cgp_check_edits: more than 100
    times the face's size, the diagonal of the frame's own markers' bounding box, from that box; a drag of
    3e9 mm, say), naming the frame and the marker. The C editor and the style make the same check of their
    key frames; here it runs before an edit is recorded, so the session never holds one."""
    try:
        _cgp.check_edits(seq.markers[frame], np.array([frame], dtype=np.int64), markers[None])
    except InvalidArgumentError as e:
        i = re.search(r"marker (\d+) is", str(e))
        if i is None:
            raise
        k = int(i.group(1))
        raise InvalidArgumentError(str(e).replace(f"marker {k} is", f"marker {k} ({seq.layout.names[k]!r}) is",
                                                  1)) from None


def read_edits_file(path, seq: Sequence) -> dict[int, np.ndarray]:
    """The edits of an edits file for `seq` (cgp.formats.edits: its layout and frames checked), each also
    checked for its reach (check_edit_reach, the message naming the file), all before any is recorded."""
    edits = edits_file.load_edits(path, seq.layout, seq.n_frames)
    for f, m in edits.items():
        try:
            check_edit_reach(seq, f, m)
        except InvalidArgumentError as e:
            raise InvalidArgumentError(f"{path}: {e}") from None
    return edits


class EditSession:
    """Key-frame editing of one sequence, and learning its editing style.

    Parameters
    ----------
    sequence : cgp.Sequence
    region_model : cgp.RegionModel, optional
        A model fitted elsewhere (e.g. on more of the same actor's data); by default one is fitted on the
        sequence by `learn`. It is never modified: learning augments a copy.
    stretch, bend : thin-shell stiffness of the mesh deformation (drags and mesh output).
    mesh_dtype : "float32" (default) or "float64", the dtype of result and edited-frame meshes.
    """

    def __init__(self, sequence: Sequence, region_model=None, *, stretch: float = 1.0, bend: float = 1.0,
                 mesh_dtype: str = "float32"):
        if not isinstance(sequence, Sequence):
            raise TypeError("sequence must be a cgp.Sequence")
        self.sequence = sequence
        self._base_model = region_model
        self._edits: dict[int, np.ndarray] = {}
        self._deformers: dict[tuple, object] = {}
        self._stretch, self._bend = float(stretch), float(bend)
        if mesh_dtype not in ("float32", "float64"):
            raise InvalidArgumentError(f"mesh_dtype must be 'float32' or 'float64', got {mesh_dtype!r}")
        self.mesh_dtype = mesh_dtype  # of result meshes: float32 halves the memory traffic of a sequence
        self._style = None
        self._features = None  # cache: (model id, X) of the unedited sequence
        self._last_meshes = None  # the last whole-sequence meshes, written over by the next when nobody kept them

    # ---------------------------------------------------------------- editing

    @property
    def edits(self) -> dict[int, np.ndarray]:
        """The editing pairs' 'after' side: frame -> edited markers (M, 3), in frame order (copies)."""
        return {f: self._edits[f].copy() for f in sorted(self._edits)}

    @property
    def edited_frames(self) -> list[int]:
        """The edited frames, in order."""
        return sorted(self._edits)

    def edit_of(self, frame: int, default=None):
        """The edited markers (M, 3) of a frame (read-only), or `default` when it has no edit."""
        m = self._edits.get(int(frame))
        if m is None:
            return default
        view = m.view()
        view.flags.writeable = False
        return view

    def edit(self, frame: int, markers) -> EditResult:
        """Record frame `frame` edited to `markers` (M, 3); the 'before' side is the sequence's own frame.
        Everything is checked and the mesh computed before the edit is recorded: a refused edit (an error)
        leaves the session unchanged. A marker more than 100 times the face's size away from the face (a drag
        in the wrong units, a typo) is refused, naming the frame and marker (check_edit_reach); so are drags
        and edits files that put one there."""
        f = _frame_index(frame, self.sequence.n_frames)
        m = _markers_array(markers, self.sequence.n_markers, "markers")
        return self._record(f, m)

    def _record(self, f: int, m: np.ndarray) -> EditResult:
        """Store the edit of frame f once its magnitude and reach are checked and its mesh computed (any may
        raise)."""
        check_magnitude(m, "markers")
        check_edit_reach(self.sequence, f, m)
        mesh = self._frame_mesh(f, m)
        self._edits[f] = m.copy()
        self._style = None
        return EditResult(f, m.copy(), mesh)

    def drag(self, frame: int, offsets: Mapping, follow: str | None = None) -> EditResult:
        """Drag markers of a frame by offsets {marker name or index: (dx, dy, dz)}, on top of that frame's
        current edit. follow=None moves only the dragged markers; "region" lets the other markers of the
        dragged markers' regions follow the thin-shell deformation of the mesh (markers of other regions stay
        as handles); "face" lets every marker follow except the layout's stabilisers (which anchor the head).
        """
        seq = self.sequence
        f = _frame_index(frame, seq.n_frames)
        if not isinstance(offsets, Mapping) or not offsets:
            raise InvalidArgumentError("offsets must be a non-empty mapping {marker: (dx, dy, dz)}")
        if follow not in (None, "region", "face"):
            raise InvalidArgumentError(f"follow must be None, 'region' or 'face', got {follow!r}")
        dragged = {}
        for key, off in offsets.items():
            i = seq.layout.index(key)
            dragged[i] = array(off, f"offsets[{key!r}]", (3,))
        current = self._edits.get(f, seq.markers[f]).copy()
        if follow is None:
            for i, o in dragged.items():
                current[i] += o
        else:
            if not seq.has_mesh:
                raise InvalidArgumentError(f"follow={follow!r} needs a sequence with a mesh (the markers follow "
                                           "its thin-shell deformation)")
            current += self._follow_offsets(dragged, follow)
        return self._record(f, current)

    def remove(self, frame: int) -> None:
        f = _frame_index(frame, self.sequence.n_frames)
        if f not in self._edits:
            raise InvalidArgumentError(f"frame {f} has no edit to remove")
        del self._edits[f]
        self._style = None

    def save_edits(self, path) -> None:
        """Write the edits to an edits file (cgp.formats.edits, atomically): `load_edits`, the studio's
        "Load edits" and `cgp edit --edits` read it back."""
        if not self._edits:
            raise StateError("no edits to save: edit or drag a frame first")
        edits_file.save_edits(path, self._edits, self.sequence.layout)

    def load_edits(self, path, replace: bool = True) -> list[int]:
        """Record the edits of an edits file (checked against this sequence's layout, frames and the reach of
        each edit before any is recorded: read_edits_file); replace=True first drops the current edits, False keeps those of other frames. Returns
        the frames read."""
        edits = read_edits_file(path, self.sequence)
        if replace:
            self._edits.clear()
        self._edits.update(edits)
        self._style = None
        return list(edits)

    # ---------------------------------------------------------------- deformation helpers

    def _deformer(self, handles: np.ndarray):
        key = tuple(int(h) for h in handles)
        d = self._deformers.get(key)
        if d is None:
            d = ThinShellDeformer(self.sequence.rest_vertices, self.sequence.faces, np.asarray(key),
                                  stretch=self._stretch, bend=self._bend)
            self._deformers[key] = d
        return d

    def _follow_offsets(self, dragged: dict[int, np.ndarray], follow: str) -> np.ndarray:
        """Marker offsets (M, 3) when the dragged markers move and the others follow the mesh (follow_offsets,
        with this session's cached deformer of each handle set)."""
        return follow_offsets(self.sequence, dragged, follow, self._deformer)

    @property
    def marker_deformer(self):
        """The thin-shell deformer of the rest mesh with every marker as a handle (made once, on first use)."""
        return self._deformer(self.sequence.marker_vertices)

    def _frame_mesh(self, f: int, markers: np.ndarray):
        """The mesh of frame f with `markers` (None without a mesh); NonFiniteError when the deformation
        overflows the mesh dtype (e.g. float32 past 3.4e38)."""
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported below, as an error
            mesh = self._meshes(markers[None], np.array([f]))
        if mesh is None:
            return None
        if not np.all(np.isfinite(mesh)):
            raise NonFiniteError(f"the mesh of frame {f} with these markers is not finite (in {mesh.dtype})")
        return mesh[0]

    # ---------------------------------------------------------------- learning and applying

    def _fit_region_model(self, progress=None):
        """The region model of the unedited sequence: the one given, else fitted once and kept."""
        seq = self.sequence
        if not seq.layout.has_regions:
            raise InvalidArgumentError("the sequence's marker layout has no regions assigned: give a layout "
                                       "with regions (e.g. MarkerLayout.with_regions or --layout)")
        if self._base_model is None:
            self._base_model = RegionModel.fit(seq.markers, seq.layout, fps=seq.fps, progress=progress)
        return self._base_model

    def learn(self, max_iter: int = 100, *, noise: float | None = None, mean: str = "identity", ard="auto",
              augment_threshold: float | None = None, guard: bool | None = None, space: str | None = None,
              progress=None, **gp_options):
        """Fit the style: the region model (or reuse the given one), augmented with the edited frames so it
        spans the edits, then the GP (Eq. 1-3) from the before to the after features of the editing pairs.

        ard: False is the paper's isotropic kernel (Eq. 2); True one length-scale per feature; "auto" (the
        default) fits both and keeps the one with the lower leave-one-out prediction error of the edits, which
        only the held-out frame itself can tell apart. Measured on the built-in sample with a context-dependent
        edit, ARD halved the held-out error with 8-20 recommended key frames, but lost with 4 evenly spaced
        ones; the leave-one-out error picked the better of the two in those cases.

        gp_options: further cgp.GaussianProcess options for every fit, e.g. kernel="matern52" (a less smooth
        prior than Eq. 2's, for edits that switch on sharply; see GaussianProcess) or n_starts.

        Units: the GP's noise (relative, see GaussianProcess) and the augment threshold (default None:
        8e-4 of the region model's length scale) are relative to the face size (RegionModel.length_scale), so
        the same edit learnt in mm, cm, m or inches gives the same result in its unit.

        guard: the style's saved guard flag (None: the library's default, on; see cgp.style), which
        `apply(guard=None)` here, StyleModel.apply and an engine's cgp_editor use.

        space (a sequence made from a rig's weights): the space the style's edited weights are made in, saved
        with it with the weight-space model (None: cgp.weight_space.DEFAULT_SPACE, "auto"; see cgp.weight_space,
        the one place the default is documented).

        progress: None, or a callable taking the share of the learning done, by stage: the region model fit
        (to 0.2, when not already made), then the GP fit(s) (to 0.9, split between the ARD choices, each by its
        likelihood evaluations), then the weight-space model (1.0). A true return raises
        cgp.errors.CancelledError and an exception it raises propagates; either way the session keeps the
        style it had."""
        if progress is not None and not callable(progress):
            raise InvalidArgumentError(f"progress must be None or callable, got {type(progress).__name__}")
        if not self._edits:
            raise StateError("the session has no edits to learn from: edit or drag at least one frame")
        if guard not in (None, True, False):
            raise InvalidArgumentError(f"guard must be None, True or False, got {guard!r}")
        if ard not in (True, False, "auto"):
            raise InvalidArgumentError(f"ard must be True, False or 'auto', got {ard!r}")
        check_space(space)
        seq = self.sequence
        t0 = time.perf_counter()
        base = self._fit_region_model(sub_progress(progress, 0.0, 0.2))
        frames = np.array(sorted(self._edits))
        after = np.stack([self._edits[f] for f in frames])
        model = base.augment(after, threshold=augment_threshold)
        gp_options.setdefault("length_scale", model.length_scale)
        t1 = time.perf_counter()
        S = model.encode(seq.markers[frames])
        T = model.encode(after)
        choices = (False, True) if ard == "auto" else (ard,)
        fits = []
        for i, a in enumerate(choices):
            share = 0.7 / len(choices)
            gp = GaussianProcess(noise=noise, mean=mean, ard=a, **gp_options).fit(
                S, T, max_iter=max_iter, progress=sub_progress(progress, 0.2 + i * share, 0.2 + (i + 1) * share))
            fits.append((loo_error(gp) if len(choices) > 1 else 0.0, a, gp))
        # ARD only when it predicts the held-out edits measurably better: on a tie (e.g. both at the constant
        # edit) the isotropic kernel of Eq. 2 is kept, so rounding cannot flip the choice between units
        loo, chosen_ard, gp = fits[0]
        if len(fits) > 1 and fits[1][0] < fits[0][0] * (1.0 - 1e-6):
            loo, chosen_ard, gp = fits[1]
        t2 = time.perf_counter()
        style = StyleModel(model, gp, seq.layout, seq.markers[seq.neutral], fps=seq.fps,
                                 edited_frames=frames, source_features=model.encode(seq.markers), units=seq.units,
                                 key_markers=after, guard=guard,
                                 timings={"region_model": t1 - t0, "gp": t2 - t1})
        style.selection = {"ard": chosen_ard, "loo_error": {str(a): f for f, a, _ in fits}}
        weight_space.learn(style, seq, frames, after, space)
        style.timings["weight_space"] = time.perf_counter() - t2
        if progress is not None and progress(1.0):
            raise CancelledError("learn: cancelled by the progress callback at the end")
        self._style = style
        return self._style

    @property
    def style(self):
        """The style learnt by the last `learn` (None before, or after a later edit)."""
        return self._style

    def apply(self, constraints=(), *, guard: bool | None = None, threads: int | None = None,
              progress=None, space: str | None = None) -> Result:
        """Predict and solve every frame with the constraints; edited frames reproduce their edits exactly (the
        C editor's key frames: the same as `self.style.apply(self.sequence, key_frames=True)`). guard: None (the
        style's flag: on unless learnt with guard=False; see cgp.style), True or False. progress: None or a
        callable taking the share of frames edited; a true return or an exception it raises stops the C editor
        between blocks of frames (cgp.errors.CancelledError, or that exception).

        space (a sequence made from a rig's weights only): how result.weights are made, None (the style's
        saved space, chosen by `learn(space=...)`), "markers", "weights", "both" or "auto" for this call; all
        through the C editor's weights path, as StyleModel.apply and an engine's cgp_editor, so they give the
        same weights (see cgp.weight_space). result.report["weight_space"] says which was used and why.
        Markers, confidence and meshes do not depend on it.

        result.mesh (F, n, 3) may be the previous apply's mesh array written over, when nothing outside the
        session still refers to it (the previous result dropped, as in a drag); a result or view you keep is
        never written into."""
        check_space(space)
        style = self._style if self._style is not None else self.learn()
        t0 = time.perf_counter()
        result = style._apply_features(self.sequence, constraints, guard=guard, threads=threads,
                                       mesh_fn=lambda markers: None, progress=progress,
                                       key_frames=True, space=space)
        # The mesh once, from the editor's markers (one batch: no per-frame start-up).
        t1 = time.perf_counter()
        result.mesh = self.mesh_of(result.markers)
        timings = result.report.setdefault("timings", {})
        timings["mesh"] = time.perf_counter() - t1
        timings["total"] = time.perf_counter() - t0
        result.sequence = self.sequence  # what result.save writes it with (layout, rate, take, rig)
        if result.weights is not None:
            return result
        return attach_rig_weights(result, self.sequence, threads)

    def mesh_of(self, markers: np.ndarray) -> np.ndarray | None:
        """The meshes (F, n, 3) of markers (F, M, 3) for the whole sequence (None without a mesh)."""
        return self._meshes(markers, slice(None))

    def _meshes(self, markers: np.ndarray, frames) -> np.ndarray | None:
        """Meshes (K, n, 3) for edited markers (K, M, 3) of the given frames (see result_meshes)."""
        if not self.sequence.has_mesh:
            return None
        whole = isinstance(frames, slice) and frames == slice(None) and not self.sequence.is_mesh_sequence
        out = self._spare_meshes(len(markers)) if whole else None
        meshes = result_meshes(self.sequence, self.marker_deformer, markers, frames, self.mesh_dtype, out=out)
        if whole:
            self._last_meshes = meshes
        return meshes

    def _spare_meshes(self, n_frames: int):
        """The previous whole-sequence meshes to write the next into, when nothing but this session refers to
        them any more (the result that held them was dropped, as in a drag's apply after apply): a fresh array
        of a 500-frame, 10k-vertex take is 59 MB of new pages, whose first touch cost as much as a third of the
        meshes' deform (bench_contention part 2). Anything still holding them (a result, a view, a buffer
        export) adds a reference, and then they are left alone and a new array is made."""
        spare, self._last_meshes = self._last_meshes, None
        n = len(self.sequence.rest_vertices)
        if (spare is None or spare.shape != (n_frames, n, 3) or spare.dtype != np.dtype(self.mesh_dtype)
                or not spare.flags.c_contiguous or not spare.flags.writeable or spare.base is not None):
            return None
        probe = np.empty(0)  # a local referred to once, as `spare` now is: its count is the "nobody else" count
        return spare if sys.getrefcount(spare) <= sys.getrefcount(probe) else None

    # ---------------------------------------------------------------- key-frame recommendation

    def recommend_keyframes(self, k: int, *, exclude_edited: bool = True) -> np.ndarray:
        """The k frames whose editing would most help: greedy maximisation of the total reduction of GP
        posterior variance over the whole sequence (coverage of feature space weighted by how many frames
        each choice explains), given the frames already edited. Uses the learnt GP's kernel (its kind, SE or
        Matérn, and its hyper-parameters) when there is one, else the SE kernel with the median-distance
        length-scale. Returns frame indices in choice order."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InvalidArgumentError(f"k must be a positive integer, got {k!r}")
        seq = self.sequence
        model = self._style.region_model if self._style is not None else self._fit_region_model()
        X = model.encode(seq.markers)
        if self._style is not None:
            gp = self._style.gp
            lengthscale, magnitude, noise, kernel = gp.lengthscale, gp.magnitude, gp.noise, gp.kernel
        else:
            lengthscale, magnitude, noise, kernel = None, 1.0, 0.01, "se"
        chosen = list(self._edits) if exclude_edited else []
        return recommend_frames(X, k, chosen, lengthscale, magnitude, noise, kernel=kernel)


def follow_handles(layout, dragged, follow: str) -> np.ndarray:
    """The follow rule of a drag (the one rule of EditSession.drag and the studio's drags): the markers held as
    thin-shell handles, sorted. follow="region": the dragged markers and every marker of a region none of them
    is in; "face": the dragged markers and the layout's stabilisers."""
    dragged = {int(i) for i in dragged}
    if follow == "region":
        regions = {layout.regions[i] for i in dragged}
        fixed = {j for j in range(len(layout)) if layout.regions[j] not in regions}
    elif follow == "face":
        fixed = {layout.index(n) for n in layout.stabilizers}
    else:
        raise InvalidArgumentError(f"follow must be 'region' or 'face', got {follow!r}")
    return np.array(sorted(dragged | fixed), dtype=np.int64)


def follow_offsets(seq: Sequence, dragged: Mapping[int, np.ndarray], follow: str, deformer_for) -> np.ndarray:
    """Marker offsets (M, 3) of a drag: the dragged markers move by their offsets, the handles of
    `follow_handles` stay, and every other marker follows the rest mesh's thin-shell deformation.
    deformer_for(handle_vertices) gives the deformer of that handle set (EditSession caches one per set; the
    studio builds a solve-mode one and drops it)."""
    handle_markers = follow_handles(seq.layout, dragged, follow)
    mv = seq.marker_vertices
    offsets = np.zeros((len(handle_markers), 3))
    for k, i in enumerate(handle_markers):
        if int(i) in dragged:
            offsets[k] = dragged[int(i)]
    displaced = deformer_for(mv[handle_markers]).deform(seq.rest_vertices[mv[handle_markers]] + offsets)
    out = (displaced - seq.rest_vertices)[mv]
    out[handle_markers] = offsets  # handles land exactly
    return out


def loo_error(gp) -> float:
    """Leave-one-out RMS prediction error of a fitted GP's training targets (the rows' RMS norm of
    GaussianProcess.loo_residuals, computed in C): what `EditSession.learn` compares to choose the kernel."""
    r = gp.loo_residuals()
    return float(np.sqrt((r * r).sum(1).mean())) if len(r) > 1 else 0.0


def recommend_frames(X: np.ndarray, k: int, chosen=(), lengthscale=None, magnitude: float = 1.0,
                     noise: float = 0.01, max_frames: int = 4000, kernel: str = "se") -> np.ndarray:
    """Greedy total-variance-reduction selection of k rows of X (F, d) given rows already `chosen`, under the
    GP prior of `kernel` ("se" or "matern52", cgp.gp.kernel_matrix)."""
    X = np.asarray(X, dtype=np.float64)
    F = len(X)
    k = min(int(k), F - len(set(chosen)))
    if k <= 0:
        return np.zeros(0, dtype=np.int64)
    # Very long sequences: score on an even subsample (the kernel matrix is F x F).
    cand = np.arange(F) if F <= max_frames else np.unique(np.linspace(0, F - 1, max_frames).astype(np.int64))
    Xc = X[cand]
    if lengthscale is None:  # the median pairwise distance of the candidates (C's, as the GP fit's)
        lengthscale = median_distance(Xc)
    ell = np.atleast_1d(np.asarray(lengthscale, dtype=np.float64))
    C = kernel_matrix(Xc, Xc, ell, magnitude, kernel)  # Eq. 2 in C; becomes the posterior covariance among candidates
    pos = {int(f): i for i, f in enumerate(cand)}

    def condition(i):
        nonlocal C
        c = C[:, i].copy()
        C -= np.outer(c, c) / (C[i, i] + noise)

    for f in chosen:
        f = int(f)
        if f in pos:
            condition(pos[f])
        else:  # an edited frame off the subsample: condition through its own kernel row
            kx = kernel_matrix(Xc, X[f][None], ell, magnitude, kernel)[:, 0]
            C -= np.outer(kx, kx) / (magnitude + noise)
    taken = np.zeros(len(cand), dtype=bool)
    for f in chosen:
        if int(f) in pos:
            taken[pos[int(f)]] = True
    picks = []
    for _ in range(k):
        gain = (C * C).sum(0) / (np.diag(C) + noise)
        gain[taken] = -np.inf
        i = int(np.argmax(gain))
        picks.append(int(cand[i]))
        taken[i] = True
        condition(i)
    return np.array(picks, dtype=np.int64)
