"""Per-frame soft-constrained editing (paper section 3.5): Eq. 6 with Eq. 7 weights, solved in C.

``y, report = cgp.solve(gp, model, x, constraints, frame=None)`` and
``Y, reports = cgp.solve_sequence(gp, model, X, constraints, threads=None)`` call ``gp.predict`` for the GP mean
U and variance V, then `solve_features` / `solve_features_sequence`, which take U and V directly.

From `model` only this protocol is read: ``model.decode_affine()`` -> (offset (3M,), J (3M, d)) with
``markers.reshape(-1) = offset + J @ y``; ``model.labels`` (d,) of "speech"/"expression";
``model.feature_regions`` (d,) ints; ``model.marker_regions`` (M,) ints; ``model.region_names``;
``model.layout`` (a `cgp.MarkerLayout`); ``model.n_features``.

Weights (Eq. 7, P = ``penalty`` = 50), read relative to the GP prior: the penalty's coefficient is
w_i / (V g_i^2), 1/V the prior's curvature and g_i^2 the constraint's squared gradient at the GP mean (cgp.h),
so a weight pulls the same in any unit and at any variance. w_i starts at weight_i * P; between rounds each unmet constraint's
weight is multiplied by 1 / (1 - min(|C_i / s_i|^2, 1 - 1/weight_cap)), i.e. Eq. 7's P / (1 - |C~|^2) over P,
on the residual normalised by s_i = 2 * tolerance_i and clamped where the literal formula diverges (-> 1) or
turns negative (> 1), at most 2 |C_i| / tolerance_i and rounded up to a power of two; w_i <= weight_i * P * weight_cap. Conflicting soft constraints end at their caps, so the
compromise is ordered by the user weights, and `SolveReport.unmet` lists them; this is never an error.

Methods: "lm" (default; damped Newton / Levenberg-Marquardt), "slsqp" (nlopt SLSQP, as in the paper) and
"hard" (nlopt SLSQP with every constraint an equality; contradictory constraints raise). Frames whose
constraints are all linear in y (Keep*, Regions, MarkerPosition) are solved in closed form with "lm"/"slsqp".
Keyword options (``penalty=50``, ``weight_cap=1e6``, ``max_rounds=8``, ``max_iterations=200``,
``length_scale=0`` (the decode offset's face size L), ``marker_tolerance=1.6e-4`` and ``feature_tolerance=1.6e-10``
(both x L, so "met" means the same in any unit), ``relative_tolerance=1e-4``, ``requested_share=0.01`` (a marker
constraint is also met only within 1 % of the change it asks for), ``exact_fixing=True``
(fix Keep*/Regions features exactly when no marker constraint depends on them; "priority": always fix them,
marker constraints then act through the remaining features; False: penalise them, plain Eq. 6),
``closed_form_linear=True``, ``precondition=True``) are those of the C `cgp_solver_opts`.
"""

from __future__ import annotations

import numbers
import operator
from collections import abc as _abc
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import _cgp
from ._arrays import array
from .constraints import Constraint, build_c_list
from .errors import InvalidArgumentError

__all__ = ["SolveReport", "solve", "solve_sequence", "solve_features", "solve_features_sequence"]

_LABELS = {"speech": _cgp.LABEL_SPEECH, "expression": _cgp.LABEL_EXPRESSION}  # cgp.h CGP_LABEL_*


@dataclass(frozen=True)
class SolveReport:
    """What the solver did for one frame. Arrays have one entry per constraint, in list order."""

    constraints: tuple
    method: str            # "lm", "slsqp", "hard", "closed_form" or "none"
    iterations: int        # LM steps or nlopt evaluations, summed over the Eq. 7 rounds
    rounds: int
    n_fixed: int           # features fixed exactly to the input
    all_met: bool
    blend: float           # Timeline blend applied to the edit (1 without timelines)
    objective: float       # Eq. 6 at the unblended solution, final weights
    weight: np.ndarray = field(repr=False)     # final Eq. 7 weight w_i, relative to the prior (0 when inactive or
                                               # met by fixing)
    residual: np.ndarray = field(repr=False)   # |C_i| at the unblended solution (data units)
    requested: np.ndarray = field(repr=False)  # |C_i| at the GP mean: the change it asked for (residual /
                                               # requested is the share missed)
    tolerance: np.ndarray = field(repr=False)
    active: np.ndarray = field(repr=False)
    exact: np.ndarray = field(repr=False)
    met: np.ndarray = field(repr=False)

    @property
    def unmet(self) -> list:
        """The active constraints that were not met (conflicts resolve to a compromise ordered by weight)."""
        return [c for c, a, m in zip(self.constraints, self.active, self.met) if a and not m]


def _model_arrays(model):
    try:
        offset, J = model.decode_affine()
    except AttributeError:
        raise TypeError("model must implement decode_affine() -> (offset (3M,), J (3M, d))") from None
    offset = np.ascontiguousarray(offset, dtype=np.float64)
    J = np.ascontiguousarray(J, dtype=np.float64)
    d = int(model.n_features)
    if J.ndim != 2 or J.shape[1] != d or J.shape[0] % 3 or offset.shape != (J.shape[0],):
        raise InvalidArgumentError(
            f"model.decode_affine(): expected offset (3M,) and J (3M, {d}), got {offset.shape} and {J.shape}")
    labels = []
    for i, lab in enumerate(model.labels):
        if lab not in _LABELS:
            raise InvalidArgumentError(f"model.labels[{i}] = {lab!r}: expected 'speech' or 'expression'")
        labels.append(_LABELS[lab])
    return offset, J, np.asarray(labels, dtype=np.int64)


def _make_solver(model, method: str, opts: dict):
    if method not in ("lm", "slsqp", "hard"):
        raise InvalidArgumentError(f"method must be 'lm', 'slsqp' or 'hard', got {method!r}")
    if "exact_fixing" in opts:
        ef = opts["exact_fixing"]
        if ef not in (True, False, "priority"):
            raise InvalidArgumentError(f"exact_fixing must be True, False or 'priority', got {ef!r}")
        opts = dict(opts, exact_fixing=2 if ef == "priority" else int(bool(ef)))
    offset, J, labels = _model_arrays(model)
    return _cgp.Solver(offset, J, labels, np.asarray(model.feature_regions, dtype=np.int64),
                       np.asarray(model.marker_regions, dtype=np.int64), len(model.region_names),
                       method=method, **opts)


def _array(a, name: str, shape: tuple) -> np.ndarray:
    """float64 C-contiguous array of the given shape (-1: any), InvalidArgumentError naming `name`; the
    finiteness is C's check (NonFiniteError)."""
    want = tuple(None if w < 0 else w for w in shape)
    return np.ascontiguousarray(array(a, name, want, finite=False))


def _check_constraints(constraints) -> tuple:
    if isinstance(constraints, Constraint):
        constraints = [constraints]
    if constraints is None:
        constraints = []
    return tuple(constraints)


def _report(constraints: tuple, d: dict) -> SolveReport:
    """The SolveReport of a one-frame solve's dict (sequence calls: SolveReports)."""
    return SolveReport(constraints=constraints, method=d["method"], iterations=int(d["iterations"]),
                       rounds=int(d["rounds"]), n_fixed=int(d["n_fixed"]), all_met=bool(d["all_met"]),
                       blend=float(d["blend"]), objective=float(d["objective"]), weight=d["weight"],
                       residual=d["residual"], requested=d["requested"], tolerance=d["tolerance"],
                       active=d["active"], exact=d["exact"], met=d["met"])


class SolveReports(_abc.Sequence):
    """The per-frame SolveReports of a sequence call, made when a frame's is read (a list of 500 took ~5 ms
    of a 500-frame apply with constraints, as long as the C solves): indexing, slicing, len and iteration as
    a list's. The per-constraint columns for every frame at once, (F, C) arrays in constraint order: `active`,
    `met`, `residual`, `requested` (what warn_unmet reads), from `column(name)` (read-only views)."""

    __slots__ = ("_constraints", "_d", "_n", "_scalars")

    def __init__(self, constraints: tuple, d: dict, n: int):
        self._constraints, self._d, self._n, self._scalars = constraints, d, n, None

    def _frame(self, f: int) -> SolveReport:
        """Frame f's report, the scalar columns turned into Python values once, at the first read (per frame,
        the numpy indexing and conversions took ~35 us: more than the C solve of the frame)."""
        d = self._d
        if self._scalars is None:
            self._scalars = (list(d["method"]), d["iterations"].tolist(), d["rounds"].tolist(),
                             d["n_fixed"].tolist(), d["all_met"].tolist(), d["blend"].tolist(),
                             d["objective"].tolist())
        method, iterations, rounds, n_fixed, all_met, blend, objective = self._scalars
        return SolveReport(constraints=self._constraints, method=method[f], iterations=iterations[f],
                           rounds=rounds[f], n_fixed=n_fixed[f], all_met=all_met[f], blend=blend[f],
                           objective=objective[f], weight=d["weight"][f], residual=d["residual"][f],
                           requested=d["requested"][f], tolerance=d["tolerance"][f], active=d["active"][f],
                           exact=d["exact"][f], met=d["met"][f])

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, f):
        if isinstance(f, slice):
            return [self[i] for i in range(*f.indices(self._n))]
        try:  # as a list: anything with __index__ (ints, numpy integers, 0-d integer arrays), never a bool
            if isinstance(f, (bool, np.bool_)):
                raise TypeError
            k = operator.index(f)
        except TypeError:
            raise TypeError(f"report index must be an int or a slice, got {type(f).__name__}") from None
        i = k + (self._n if k < 0 else 0)
        if not 0 <= i < self._n:
            raise IndexError(f"frame {k} out of range for {self._n} reports")
        return self._frame(i)

    def column(self, name: str) -> np.ndarray:
        if not isinstance(name, str):
            raise TypeError(f"column name must be a str, got {type(name).__name__}")
        if name not in self._d:
            raise InvalidArgumentError(f"column name must be one of {sorted(self._d)}, got {name!r}")
        col = np.asarray(self._d[name]).view()  # read-only: the frames' reports share its memory
        col.flags.writeable = False
        return col

    def __repr__(self) -> str:
        return f"SolveReports({self._n} frames, {len(self._constraints)} constraints)"


def _reports(constraints: tuple, d: dict, n: int) -> SolveReports:
    return SolveReports(constraints, d, n)


def solve_features(model, x, U, V, constraints: Sequence[Constraint] = (), frame: int | None = None,
                   method: str = "lm", **opts):
    """Edited features y (d,) for input features x (d,), GP mean U (d,) and variance V (scalar > 0).

    ``frame``: the frame index for constraints with a frame range and for Timelines (None: only the
    constraints without a range apply, timelines are ignored). Returns (y, SolveReport)."""
    constraints = _check_constraints(constraints)
    if frame is None:
        fr = -1
    else:
        if isinstance(frame, bool) or not isinstance(frame, (numbers.Integral, np.integer)):
            raise TypeError(f"frame must be an int or None, got {type(frame).__name__}")
        fr = int(frame)
        if fr < 0:
            raise InvalidArgumentError(f"frame = {fr} is negative")
    V = np.asarray(V, dtype=np.float64)
    if V.size != 1:
        raise InvalidArgumentError(f"V must be a scalar variance, got shape {V.shape}")
    d_ = int(model.n_features)
    x = _array(x, "x", (d_,))
    U = _array(U, "U", (d_,))
    solver = _make_solver(model, method, opts)
    clist = build_c_list(constraints, model)
    y, d = solver.solve(clist, fr, U, float(V.reshape(-1)[0]), x)
    return y, _report(constraints, d)


def solve_features_sequence(model, X, U, V, constraints: Sequence[Constraint] = (), threads: int | None = None,
                            method: str = "lm", progress=None, **opts):
    """Edited features Y (F, d) for inputs X (F, d), GP means U (F, d) and variances V (F,). Frames are
    solved independently over `threads` threads (None: all cores); the result does not depend on it.
    progress: None, or a callable taking the share of frames solved, called between blocks of 256 frames
    (cgp_solver_set_progress); a true return raises cgp.errors.CancelledError, an exception it raises
    propagates. Returns (Y, SolveReports: a SolveReport per frame, made when read)."""
    constraints = _check_constraints(constraints)
    if threads is None:
        threads = 0
    if isinstance(threads, bool) or not isinstance(threads, (numbers.Integral, np.integer)) or threads < 0:
        raise InvalidArgumentError(f"threads must be None or an int >= 0, got {threads!r}")
    d_ = int(model.n_features)
    X = _array(X, "X", (-1, d_))
    U = _array(U, "U", (X.shape[0], d_))
    V = _array(np.asarray(V, dtype=np.float64).reshape(-1), "V", (X.shape[0],))
    solver = _make_solver(model, method, opts)
    clist = build_c_list(constraints, model)
    Y, d = solver.solve_sequence(clist, U, V, X, int(threads), progress)
    return Y, _reports(constraints, d, Y.shape[0])


def solve(gp, model, x, constraints: Sequence[Constraint] = (), frame: int | None = None, **kw):
    """One frame: U, V = gp.predict(x[None]) then `solve_features`. Returns (y, SolveReport)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise InvalidArgumentError(f"x must have shape (d,), got {x.shape}")
    U, V = gp.predict(x[None, :])
    return solve_features(model, x, np.asarray(U)[0], np.asarray(V).reshape(-1)[0], constraints, frame, **kw)


def solve_sequence(gp, model, X, constraints: Sequence[Constraint] = (), threads: int | None = None, **kw):
    """Every frame of X (F, d): U, V = gp.predict(X) then `solve_features_sequence` (progress=... there).
    Returns (Y, reports)."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise InvalidArgumentError(f"X must have shape (F, d), got {X.shape}")
    U, V = gp.predict(X)
    return solve_features_sequence(model, X, U, V, constraints, threads, **kw)
