"""A learnt editing style: the region model it lives in, the GP from before to after features, and what is
needed to apply it to another sequence of the same face or of another face with the same layout."""

from __future__ import annotations

import time

import numpy as np

from .errors import InvalidArgumentError
from .layout import MarkerLayout
from .retarget import Retarget
from .sequence import Sequence


def guard_factor(confidence: np.ndarray) -> np.ndarray:
    """How much of the predicted edit to keep on a frame of the given confidence: the edit shrinks as the GP
    variance rises. Frames like an edited one (confidence ~1) keep it all; frames unlike every edited one
    (confidence -> 0) keep none. A smoothstep of confidence, so well-covered frames are barely touched."""
    c = np.clip(confidence, 0.0, 1.0)
    return c * c * (3.0 - 2.0 * c)


class StyleModel:
    """Made by `EditSession.learn`, or `StyleModel.load(path)`."""

    def __init__(self, region_model, gp, layout: MarkerLayout, source_neutral, *, fps: float = 30.0,
                 edited_frames=(), timings=None):
        self.region_model = region_model
        self.gp = gp
        self.layout = layout
        self.source_neutral = np.asarray(source_neutral, dtype=np.float64)
        self.fps = float(fps)
        self.edited_frames = np.asarray(edited_frames, dtype=np.int64)
        self.timings = dict(timings or {})

    @property
    def n_edits(self) -> int:
        return int(self.gp.n_train)

    def confidence(self, V: np.ndarray) -> np.ndarray:
        """1 at an edited frame's features, toward 0 far from all of them: 1 - V / theta2."""
        return np.clip(1.0 - np.asarray(V) / self.gp.magnitude, 0.0, 1.0)

    # ---------------------------------------------------------------- applying

    def apply(self, sequence: Sequence, constraints=(), *, guard: bool = True, threads: int | None = None):
        """Apply the style to another sequence (of this face or of another face with the same layout).
        Motion is carried to the source face relative to the neutral frames (see cgp.retarget), edited there
        and the edit re-expressed on the target face."""
        from .pipeline import EditSession
        if not isinstance(sequence, Sequence):
            raise TypeError("sequence must be a cgp.Sequence")
        if sequence.layout.names != self.layout.names:
            raise InvalidArgumentError(
                f"the style was learnt on a layout of {len(self.layout)} markers "
                f"({', '.join(self.layout.names[:3])}, ...); the sequence's layout differs "
                f"({len(sequence.layout)} markers: {', '.join(sequence.layout.names[:3])}, ...)")
        retarget = Retarget.between(self.source_neutral, sequence.markers[sequence.neutral],
                                    self.region_model.marker_regions)
        mesher = EditSession(sequence)._sequence_mesh
        return self._apply_features(sequence, constraints, guard=guard, threads=threads, retarget=retarget,
                                    mesh_fn=mesher)

    def _apply_features(self, sequence: Sequence, constraints, *, guard: bool, threads, retarget, mesh_fn):
        from .solver import solve_features_sequence
        timings = {}
        t0 = time.perf_counter()
        source = sequence.markers if retarget is None else retarget.to_source(sequence.markers)
        X = self.region_model.encode(source)
        U, V = self.gp.predict(X)
        confidence = self.confidence(V)
        if guard:
            U = X + guard_factor(confidence)[:, None] * (U - X)
        t1 = time.perf_counter()
        timings["predict"] = t1 - t0
        reports = None
        constraints = list(constraints or ())
        if constraints:
            Y, reports = solve_features_sequence(self.region_model, X, U, V, constraints, threads=threads)
        else:
            Y = U
        t2 = time.perf_counter()
        timings["solve"] = t2 - t1
        # Delta decode: original + decode(y) - decode(x); decode is affine, so this is J (y - x).
        offset, J = self.region_model.decode_affine()
        delta = ((Y - X) @ J.T).reshape(sequence.n_frames, sequence.n_markers, 3)
        if retarget is not None:
            delta = retarget.edit_to_target(delta)
        markers = sequence.markers + delta
        t3 = time.perf_counter()
        timings["decode"] = t3 - t2
        mesh = mesh_fn(markers)
        timings["mesh"] = time.perf_counter() - t3
        return _result(markers, mesh, confidence, {"frames": reports, "timings": timings})

    # ---------------------------------------------------------------- files

    def save(self, path) -> None:
        from . import style_file
        style_file.save(self, path)

    @classmethod
    def load(cls, path) -> "StyleModel":
        from . import style_file
        return style_file.load(path)

    def __repr__(self) -> str:
        return (f"StyleModel({self.n_edits} edits, {self.region_model.n_features} features, "
                f"{len(self.layout)} markers)")


def _result(markers, mesh, confidence, report):
    from .pipeline import Result
    return Result(markers, mesh, confidence, report)
