"""The argument checks of the Python layer, written once: numeric arrays of a shape, finiteness, numbers,
triangle indices. They raise what C raises for the same fault (cgp.errors): TypeError for a value that is not
numeric at all, NonFiniteError for NaN or Inf (C: CGP_ERR_NONFINITE), InvalidArgumentError for a wrong
shape, range or size (C: CGP_ERR_INVALID_ARG); every message starts with the argument's name."""

from __future__ import annotations

import numbers

import numpy as np

from .errors import InvalidArgumentError, NonFiniteError


def float_array(value, name: str, ndim: int | None = None, dtype=np.float64) -> np.ndarray:
    """value as a float array; TypeError naming `name` when it is not numeric, InvalidArgumentError when
    it has not `ndim` dimensions."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a numeric array")
    try:
        a = np.asarray(value)
        if a.dtype == object or a.dtype.kind not in "biuf":
            raise TypeError
        a = a.astype(dtype, copy=False)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a numeric array") from None
    if ndim is not None and a.ndim != ndim:
        raise InvalidArgumentError(f"{name} must have {ndim} dimensions, got shape {a.shape}")
    return a


def _shape_text(shape, min_rows: int) -> str:
    parts = []
    for k, s in enumerate(shape):
        if s is None:
            parts.append(("F" if len(shape) > 2 else "n") + (f" >= {min_rows}" if k == 0 and min_rows > 1 else ""))
        else:
            parts.append(str(s))
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def check_shape(a: np.ndarray, name: str, shape: tuple, min_rows: int = 0) -> np.ndarray:
    """a itself; InvalidArgumentError naming `name` unless a.shape matches `shape` (None: any size) and
    the first axis has at least `min_rows` entries."""
    ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
    if not ok or (a.ndim and a.shape[0] < min_rows):
        raise InvalidArgumentError(f"{name} must have shape {_shape_text(shape, min_rows)}, got {a.shape}")
    return a


def array(value, name: str, shape: tuple | None = None, *, min_rows: int = 0, dtype=np.float64,
          finite: bool = True) -> np.ndarray:
    """The one check of a numeric array argument: value as a `dtype` array of `shape` (None entries match any
    size; None: any shape) with at least `min_rows` rows, finite unless finite=False."""
    a = float_array(value, name, dtype=dtype)
    if shape is not None:
        check_shape(a, name, shape, min_rows)
    if finite:
        check_finite(a, name)
    return a


def first_nonfinite(a: np.ndarray) -> list[int] | None:
    """The index of the first NaN or Inf of a, or None."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return None
    return [int(i) for i in np.argwhere(bad)[0]]


def check_finite(a: np.ndarray, name: str, error=NonFiniteError) -> np.ndarray:
    """a itself; `error` naming `name` and the first bad index when a holds NaN or Inf."""
    bad = first_nonfinite(np.asarray(a))
    if bad is not None:
        raise error(f"{name}{bad} is not finite")
    return a


def number(value, name: str, *, minimum=None, maximum=None, strict: bool = False, integer: bool = False):
    """value as a float (an int with integer=True): TypeError naming `name` unless it is a real number (bools
    refused), NonFiniteError for NaN/Inf, InvalidArgumentError outside [minimum, maximum] (strict: minimum
    excluded)."""
    kinds = (numbers.Integral, np.integer) if integer else (numbers.Real, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, kinds):
        raise TypeError(f"{name} must be {'an integer' if integer else 'a number'}, got {type(value).__name__}")
    v = int(value) if integer else float(value)
    if not integer and not np.isfinite(v):
        raise NonFiniteError(f"{name} must be finite, got {v}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise InvalidArgumentError(f"{name} must be {'>' if strict else '>='} {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise InvalidArgumentError(f"{name} must be <= {maximum}, got {v}")
    return v


def positive_number(value, name: str) -> float:
    """value as a float; TypeError naming `name` when it is not a number, InvalidArgumentError unless it is
    positive and finite (NonFiniteError for NaN/Inf)."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number") from None
    if not np.isfinite(x):
        raise NonFiniteError(f"{name} must be positive and finite, got {x}")
    if x <= 0:
        raise InvalidArgumentError(f"{name} must be positive and finite, got {x}")
    return x


def faces_array(value, name: str, n_vertices: int, min_rows: int = 1) -> np.ndarray:
    """Triangles as an int64 (m, 3) array indexing [0, n_vertices): TypeError naming `name` unless integer,
    InvalidArgumentError for a wrong shape or an index out of range."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be an integer array (m, 3)")
    F = np.asarray(value)
    if F.dtype == object or F.dtype.kind not in "iu":
        raise TypeError(f"{name} must be an integer array (m, 3), got dtype {F.dtype}")
    check_shape(F, name, (None, 3), min_rows)
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        bad = int(np.flatnonzero(((F < 0) | (F >= n_vertices)).any(axis=1))[0])
        raise InvalidArgumentError(f"{name}[{bad}] = {F[bad].tolist()} indexes a vertex outside [0, {n_vertices})")
    return F.astype(np.int64, copy=False)


#: The largest coordinate magnitude accepted in edits: its square (1e300) stays finite, so the squared
#: distances of the GP and the solver cannot overflow to Inf. A floating-point bound, not a length: data in
#: any unit is many orders of magnitude below it.
MAX_MAGNITUDE = 1e150


def check_magnitude(a: np.ndarray, name: str) -> np.ndarray:
    """a itself (finite, checked first: NonFiniteError); InvalidArgumentError naming `name` and the first
    index whose magnitude is MAX_MAGNITUDE or more."""
    check_finite(a, name)
    big = np.abs(a) >= MAX_MAGNITUDE
    if big.any():
        i = [int(k) for k in np.argwhere(big)[0]]
        raise InvalidArgumentError(f"{name}{i} = {a[tuple(i)]:g} is too large (magnitude >= {MAX_MAGNITUDE:g}; "
                                   "its square would overflow)")
    return a
