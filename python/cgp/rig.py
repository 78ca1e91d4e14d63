"""Linear blendshape rigs: a neutral mesh plus one vertex-delta field per named shape.

A frame of the rig is ``neutral + sum_k w_k * deltas[k]`` (weights usually in [0, 1], not clipped here).
Names follow the ARKit convention with ``_L`` / ``_R`` for the subject's own left / right (+x / -x when the face
looks along +z with +y up). Units are those of the neutral mesh (millimetres for `cgp.sample`).
"""

from __future__ import annotations

import threading
import warnings
from typing import Mapping, Sequence as _Seq

import numpy as np

from . import _cgp
from ._arrays import array, check_finite, faces_array, float_array, number
from .errors import InvalidArgumentError
from .layout import MarkerLayout
from .sequence import Sequence
from .units import canonical_unit




class Rig:
    """A linear blendshape rig.

    Parameters
    ----------
    neutral : array (n, 3), the rest mesh.
    faces : integer array (m, 3), triangles indexing `neutral`.
    names : K unique shape names (ARKit style, e.g. ``jawOpen``, ``eyeBlink_L``).
    deltas : array (K, n, 3), shape minus neutral, in the units of `neutral`.
    marker_vertices : optional (M,) integer vertex of each marker (needed by `markers` and `sequence`).
    layout : optional MarkerLayout with M markers (needed by `sequence`).
    units : length unit of `neutral` and `deltas` ("mm" by default), kept by `save` and by sequences.

    The arrays are copied and made read-only; a Rig is immutable and safe to share between threads.
    """

    def __init__(self, neutral, faces, names: _Seq[str], deltas, marker_vertices=None,
                 layout: MarkerLayout | None = None, units: str = "mm"):
        V = array(neutral, "neutral", (None, 3), min_rows=1).copy()
        F = np.array(faces_array(faces, "faces", V.shape[0], min_rows=0))
        if isinstance(names, str):
            raise TypeError("names must be a sequence of shape names, not a single string")
        names = tuple(str(n) for n in names)
        if len(set(names)) != len(names):
            dup = [n for n in names if names.count(n) > 1][0]
            raise InvalidArgumentError(f"names: shape '{dup}' appears twice")
        D = np.array(deltas, dtype=np.float64)
        if D.shape != (len(names),) + V.shape:
            raise InvalidArgumentError(f"deltas must have shape (K={len(names)}, n={V.shape[0]}, 3), got {D.shape}")
        check_finite(D, "deltas")
        mv = None
        if marker_vertices is not None:
            mv = np.array(marker_vertices)
            if mv.ndim != 1 or not np.issubdtype(mv.dtype, np.integer):
                raise InvalidArgumentError(f"marker_vertices must be a 1-D integer array, got {mv.dtype} {mv.shape}")
            if mv.size and (mv.min() < 0 or mv.max() >= V.shape[0]):
                raise InvalidArgumentError(f"marker_vertices index vertices outside [0, {V.shape[0]})")
            mv = mv.astype(np.int64)
        if layout is not None:
            if not isinstance(layout, MarkerLayout):
                raise TypeError("layout must be a cgp.MarkerLayout")
            if mv is None or len(layout) != mv.shape[0]:
                raise InvalidArgumentError("layout needs marker_vertices with one vertex per layout marker")
        for a in (V, F, D) + ((mv,) if mv is not None else ()):
            a.flags.writeable = False
        self._neutral, self._faces, self._names, self._deltas = V, F.astype(np.int64), names, D
        self._faces.flags.writeable = False
        self._mv, self._layout = mv, layout
        # the deltas at the marker vertices, flattened (K, M*3): markers() never touches the full mesh
        self._mdeltas = None if mv is None else np.ascontiguousarray(D[:, mv, :].reshape(len(names), -1))
        self._index = {n: k for k, n in enumerate(names)}
        if not isinstance(units, str) or not units.strip():
            raise InvalidArgumentError(f"units must be a non-empty string such as 'mm', got {units!r}")
        canonical_unit(units, "units")  # refused here, not by the first sequence made from the rig
        self.units = units.strip()
        self._inverse_rigs: dict = {}  # bounds -> cgp._cgp.InverseRig (immutable C handles)
        self._inverse_lock = threading.Lock()
        self._dependent_warned = False  # the dependent-shapes warning is given once per rig

    def __getstate__(self):
        # plain data only: the C inverse rigs and their lock are remade on first use where the rig lands (a Dask
        # worker, another process)
        state = self.__dict__.copy()
        state["_inverse_rigs"] = {}
        del state["_inverse_lock"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._inverse_lock = threading.Lock()

    # ---- properties ----
    @property
    def neutral(self) -> np.ndarray:
        return self._neutral

    @property
    def faces(self) -> np.ndarray:
        return self._faces

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def deltas(self) -> np.ndarray:
        return self._deltas

    @property
    def marker_vertices(self) -> np.ndarray | None:
        return self._mv

    @property
    def layout(self) -> MarkerLayout | None:
        return self._layout

    @property
    def n_shapes(self) -> int:
        return len(self._names)

    @property
    def n_vertices(self) -> int:
        return self._neutral.shape[0]

    def index(self, name: str) -> int:
        """The index of a shape by name."""
        try:
            return self._index[name]
        except KeyError:
            raise InvalidArgumentError(f"unknown shape '{name}'; the rig has {list(self._names)}") from None

    # ---- evaluation ----
    def weights(self, weights) -> np.ndarray:
        """Weights as a float array (K,) or (F, K): from an array in shape order, or a mapping name -> weight
        (a number or an (F,) track; shapes not named get 0)."""
        K = self.n_shapes
        if isinstance(weights, Mapping):
            tracks = {}
            for name, w in weights.items():
                k = self.index(name)
                tracks[k] = np.asarray(w, dtype=np.float64)
                if tracks[k].ndim > 1:
                    raise InvalidArgumentError(f"weights['{name}'] must be a number or a 1-D track")
            lens = {t.shape[0] for t in tracks.values() if t.ndim == 1}
            if len(lens) > 1:
                raise InvalidArgumentError(f"weights: tracks have different lengths {sorted(lens)}")
            W = np.zeros((lens.pop(), K) if lens else (K,))
            for k, t in tracks.items():
                W[..., k] = t
        else:
            W = float_array(weights, "weights (a numeric array or a mapping shape name -> weight)")
            if W.ndim not in (1, 2) or W.shape[-1] != K:
                raise InvalidArgumentError(f"weights must have shape (K={K},) or (F, K={K}), got {W.shape}")
        return check_finite(W, "weights")

    def mesh(self, weights) -> np.ndarray:
        """The mesh for weights (K,) -> (n, 3), or for a weight track (F, K) -> (F, n, 3)."""
        W = self.weights(weights)
        flat = self._deltas.reshape(self.n_shapes, -1)
        return (W @ flat).reshape(W.shape[:-1] + self._neutral.shape) + self._neutral

    def markers(self, weights) -> np.ndarray:
        """The mesh at the marker vertices: (M, 3) for weights (K,), (F, M, 3) for a track (F, K).
        Computes only the marker vertices (cheap for long tracks), with the C forward rig (cgp_rig_markers):
        the markers the C editor's weights path edits, bit for bit."""
        if self._mv is None:
            raise InvalidArgumentError("this rig has no marker_vertices; pass them to Rig(...)")
        W = self.weights(weights)
        out = self._inverse(warn=False).markers(np.ascontiguousarray(W.reshape(-1, self.n_shapes)))
        return out[0] if W.ndim == 1 else out

    def sequence(self, weights, fps: float, mesh: str | None = "rest", neutral: int = 0) -> Sequence:
        """A cgp.Sequence driven by a weight track (F, K) at `fps` frames per second.

        mesh : "rest" attaches the neutral mesh and marker vertices (light); "frames" attaches the full (F, n, 3)
            mesh sequence (F * n * 24 bytes); None attaches no mesh.
        neutral : the neutral frame index stored in the sequence (frame 0 by default; make it a frame whose
            weights are all zero if the rest mesh should match it).
        """
        if self._layout is None or self._mv is None:
            raise InvalidArgumentError("rig.sequence needs a rig with a layout and marker_vertices")
        W = self.weights(weights)
        if W.ndim == 1:
            W = W[None, :]
        markers = self.markers(W)
        if mesh is None:
            seq = Sequence(markers, self._layout, fps, neutral=neutral, units=self.units)
        elif mesh == "rest":
            seq = Sequence(markers, self._layout, fps, mesh=(self._neutral, self._faces),
                           marker_vertices=self._mv, neutral=neutral, units=self.units)
        elif mesh == "frames":
            seq = Sequence(markers, self._layout, fps, mesh=(self.mesh(W), self._faces),
                           marker_vertices=self._mv, neutral=neutral, units=self.units)
        else:
            raise InvalidArgumentError(f"mesh must be 'rest', 'frames' or None, got {mesh!r}")
        seq.rig, seq.weights = self, W.copy()  # results of edits on it carry weights (see solve_weights)
        seq.weights.flags.writeable = False
        return seq

    # ---- the inverse rig (C: the rig section of cgp.h) ----
    def _bounds(self, bounds) -> tuple[np.ndarray, np.ndarray]:
        K = self.n_shapes
        if not isinstance(bounds, (tuple, list)) or len(bounds) != 2:
            raise InvalidArgumentError("bounds must be a pair (lower, upper) of numbers or (K,) arrays")
        lo, hi = (np.broadcast_to(np.asarray(b, dtype=np.float64), (K,)).copy() for b in bounds)
        check_finite(lo, "bounds[0]")
        check_finite(hi, "bounds[1]")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise InvalidArgumentError(f"bounds: shape '{self._names[bad[0]]}' has lower {lo[bad[0]]} > upper "
                                       f"{hi[bad[0]]}")
        return lo, hi

    def _inverse(self, bounds=(0.0, 1.0), warn: bool = True):
        """The C inverse rig at the markers for these bounds (made once per bounds, then shared). warn: give
        the dependent-shapes warning (once per rig) if it was not given yet (False: the forward rig only)."""
        if self._mv is None:
            raise InvalidArgumentError("this rig has no marker_vertices; pass them to Rig(...)")
        lo, hi = self._bounds(bounds)
        key = (lo.tobytes(), hi.tobytes())
        with self._inverse_lock:
            inv = self._inverse_rigs.get(key)
            if inv is None:
                M = self._mv.shape[0]
                inv = _cgp.InverseRig(self._mdeltas.reshape(self.n_shapes, M, 3), self._neutral[self._mv], lo, hi)
                self._inverse_rigs[key] = inv
            give = warn and not getattr(self, "_dependent_warned", False)
            if give:
                self._dependent_warned = True
        dep = [self._names[k] for k in inv.dependent] if give else []
        if dep:
            warnings.warn(f"rig: shapes {dep} are linearly dependent on earlier shapes at the markers; "
                          "a small Tikhonov term on them gives their weight to the earlier shapes", stacklevel=3)
        return inv

    @property
    def dependent_shapes(self) -> list[str]:
        """Names of the shapes that, at the markers, lie in the span of the shapes before them (or move no
        marker): their weights are not determined by the markers alone (see solve_weights)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return [self._names[k] for k in self._inverse().dependent]

    def solve_weights(self, markers, bounds=(0.0, 1.0), smooth: float = 0.0, sparsity: float = 0.0, *,
                      threads: int = 0, return_report: bool = False, progress=None):
        """The weights that best reproduce markers (F, M, 3) -> (F, K), or (M, 3) -> (K,): per frame the
        bounded least squares min |markers(w) - m|^2 over lower <= w <= upper (libcgp's C inverse rig, an
        exact active-set method; frames warm-started from the one before, threaded, the same for any thread
        count).

        bounds : (lower, upper), numbers or (K,) arrays; default [0, 1].
        smooth : >= 0, unit-free: each frame pulled toward the mean of its neighbours' weights (one pass;
            the pull is smooth * s |w - t|^2 / 2 with s the rig's mean squared shape norm at the markers).
        sparsity : >= 0, unit-free L1 weight (s * sparsity * sum w; needs lower bounds >= 0).
        return_report : also return a dict of per-frame arrays: rig_residual (RMS marker residual, in the
            rig's units), rig_iterations, rig_free, rig_lower, rig_upper.
        Linearly dependent shapes (see dependent_shapes) give a warning once and a defined answer (a tiny
        Tikhonov term on them, relative to the rig's scale: they take only what the earlier shapes cannot).
        progress : None, or a callable taking the share of frames solved (both passes with smooth > 0), called
            between blocks of 256 frames (cgp_rig_set_progress); a true return raises
            cgp.errors.CancelledError, an exception it raises propagates. (The callback is set on the C rig
            for the call, so sequence solves of one rig's bounds from several threads run one at a time.)
        """
        m = np.asarray(markers, dtype=np.float64)
        M = 0 if self._mv is None else self._mv.shape[0]
        single = m.ndim == 2
        if single:
            m = m[None]
        if m.ndim != 3 or m.shape[1:] != (M, 3):
            raise InvalidArgumentError(f"markers must have shape (F, M={M}, 3) or (M, 3), got {np.shape(markers)}")
        smooth, sparsity = number(smooth, "smooth", minimum=0), number(sparsity, "sparsity", minimum=0)
        W, rep = self._inverse(bounds).solve(m, float(smooth), float(sparsity), 0, int(threads), progress)
        if single:
            W = W[0]
            rep = {k: v[0] for k, v in rep.items()}
        return (W, rep) if return_report else W

    def save(self, path) -> None:
        """Write the rig as one versioned .npz (neutral, faces, names, deltas, marker vertices, layout,
        units), atomically, read back and compared before it replaces `path`. Load with cgp.load_rig(path)."""
        from .formats.rig_file import save_rig
        save_rig(self, path)

    def __repr__(self) -> str:
        return f"Rig({self.n_shapes} shapes on {self.n_vertices} vertices)"
