"""Linear thin-shell deformation of a face mesh driven by handle (marker) vertices, on CHOLMOD.

The displacements d of the mesh minimise ``stretch * d^T (-L) d + bend * d^T L M^-1 L d`` with d fixed at the
handles (L: cotangent Laplacian, M: lumped mass). The free-vertex system is factorised once at construction.
"""
from __future__ import annotations

import numpy as np

from . import _cgp
from ._handle_lock import HandleLock
from .errors import InvalidArgumentError, StateError

_MODES = {"auto": 0, "solve": 1, "basis": 2}
_MODE_NAMES = {1: "solve", 2: "basis"}
_DTYPES = {"float32": 0, "float64": 1, "float16": 2}
_MASS = {"barycentric": 0, "voronoi": 1}
_FACTOR = {"auto": 0, "simplicial": 1, "supernodal": 2}


def _choice(value, table, name):
    key = value if isinstance(value, str) else getattr(np.dtype(value), "name", None) if name == "dtype" else value
    if key not in table:
        raise InvalidArgumentError(f"{name} must be one of {sorted(table)} (got {value!r})")
    return table[key]


class ThinShellDeformer:
    """Deforms a triangle mesh (V (n,3), F (m,3)) so that the `handles` vertices land where asked.

    mode: "solve" (one CHOLMOD solve per frame), "basis" (a precomputed n x h basis; a frame is one small
    product) or "auto" (basis unless W would exceed 256 MiB). dtype: the basis precision ("float32" default,
    "float64"; "float16": half the memory per frame, offsets within ~5e-4 of float32's, see cgp.h). mass: "barycentric" (default) or "voronoi". degenerate_area_tol: None (default) makes a
    degenerate triangle an error; a number >= 0 drops triangles of area <= it (see `dropped_faces`).
    threads: threads for deform/deform_sequence and for the basis solve at construction (0 = all cores);
    results do not depend on it.
    factor: "auto", "simplicial" or "supernodal": all run CHOLMOD's simplicial LDL^T, since its supernodal
    module is GPL-2+ (THIRD-PARTY.md); "supernodal" is kept so that older code runs, with the same results.

    Outputs are float64 unless a float32 `out` array (or dtype="float32" in deform_sequence) is given.

    Threads: the C deformer owns its CHOLMOD workspaces and is used by one thread at a time (cgp.h); this
    class enforces that with a lock around deform and deform_sequence, so a deformer shared by several
    threads gives the serial results, one call after another (deform_sequence is threaded inside C).
    """

    def __init__(self, V, F, handles, stretch=1.0, bend=1.0, mode="auto", dtype="float32", mass="barycentric",
                 degenerate_area_tol=None, threads=0, factor="auto"):
        mode_i = _choice(mode, _MODES, "mode")
        prec_i = _choice(dtype, _DTYPES, "dtype")
        mass_i = _choice(mass, _MASS, "mass")
        factor_i = _choice(factor, _FACTOR, "factor")
        for name, val in (("stretch", stretch), ("bend", bend)):
            if not isinstance(val, (int, float, np.floating, np.integer)) or isinstance(val, bool):
                raise TypeError(f"{name} must be a number (got {type(val).__name__})")
        if not isinstance(threads, (int, np.integer)) or isinstance(threads, bool) or threads < 0:
            raise InvalidArgumentError(f"threads must be an integer >= 0 (got {threads!r})")
        tol = -1.0 if degenerate_area_tol is None else float(degenerate_area_tol)
        if degenerate_area_tol is not None and not tol >= 0:
            raise InvalidArgumentError(f"degenerate_area_tol must be None or >= 0 (got {degenerate_area_tol!r})")
        self._d = _cgp.Deformer(V, F, handles, float(stretch), float(bend), mass_i, mode_i, prec_i, factor_i,
                                tol, int(threads))
        self._lock = HandleLock("ThinShellDeformer")  # the C deformer is one thread at a time (GIL released)

    # ---- per frame ----
    def deform(self, handle_positions, out=None):
        """(h,3) handle positions, in the order of `handles` -> (n,3) vertex positions.

        `out`, if given, is a C-contiguous (n,3) float64 or float32 array written in place (float32 runs the
        float32 entry point: no conversion of the result)."""
        with self._lock:
            return self._d.deform(handle_positions, out)

    def deform_sequence(self, H, out=None, dtype="float64", threads=None, progress=None):
        """(F,h,3) handle positions -> (F,n,3) vertex positions, threaded; equal frame by frame to `deform`.

        progress: None, or a callable taking the share of frames done, called between blocks of 256 frames
        (cgp_deformer_set_progress); a true return raises cgp.errors.CancelledError and an exception it raises
        propagates, either way with the frames after the last finished block of `out` untouched."""
        if dtype not in ("float32", "float64", np.float32, np.float64):
            raise InvalidArgumentError(f"dtype must be 'float32' or 'float64' (got {dtype!r})")
        if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 0):
            raise InvalidArgumentError(f"threads must be None or an integer >= 0 (got {threads!r})")
        f32 = np.dtype(dtype) == np.float32
        with self._lock:
            return self._d.deform_batch(H, out, 0 if threads is None else int(threads), f32, progress)

    # ---- properties ----
    @property
    def basis(self):
        """W (n,h) with d = W @ (handle offsets), in the basis dtype (basis mode only)."""
        W = self._d.basis
        if W is None:
            raise StateError("basis: this deformer is in solve mode (construct it with mode='basis')")
        return W

    @property
    def mode(self) -> str:
        return _MODE_NAMES[self._d.mode]

    @property
    def dtype(self):
        return np.dtype({0: np.float32, 1: np.float64, 2: np.float16}[self._d.precision])

    @property
    def n_vertices(self) -> int:
        return self._d.n_vertices

    @property
    def n_handles(self) -> int:
        return self._d.n_handles

    @property
    def handles(self):
        return self._d.handles

    @property
    def dropped_faces(self) -> int:
        return self._d.dropped_faces

    @property
    def info(self) -> dict:
        """Set-up timings (s) and memory (bytes): laplacian/factor/basis_seconds, factor_nnz, ... ."""
        return self._d.info

    def __repr__(self):
        return f"ThinShellDeformer(n_vertices={self.n_vertices}, n_handles={self.n_handles}, mode={self.mode!r})"


__all__ = ["ThinShellDeformer"]
