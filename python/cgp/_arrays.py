"""Argument checks shared by the Python modules: numeric arrays and finiteness, with the argument named."""

from __future__ import annotations

import numpy as np

from .errors import InvalidArgumentError, NonFiniteError


def float_array(value, name: str, ndim: int | None = None) -> np.ndarray:
    """value as a float64 array; TypeError naming `name` when it is not numeric, InvalidArgumentError when
    it has not `ndim` dimensions."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be a numeric array")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a numeric array") from None
    if ndim is not None and a.ndim != ndim:
        raise InvalidArgumentError(f"{name} must have {ndim} dimensions, got shape {a.shape}")
    return a


def first_nonfinite(a: np.ndarray) -> list[int] | None:
    """The index of the first NaN or Inf of a, or None."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return None
    return [int(i) for i in np.argwhere(bad)[0]]


def check_finite(a: np.ndarray, name: str, error=NonFiniteError) -> np.ndarray:
    """a itself; `error` naming `name` and the first bad index when a holds NaN or Inf."""
    bad = first_nonfinite(a)
    if bad is not None:
        raise error(f"{name}{bad} is not finite")
    return a


def positive_number(value, name: str) -> float:
    """value as a float; TypeError naming `name` when it is not a number, InvalidArgumentError unless it is
    positive and finite."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number") from None
    if not np.isfinite(x) or x <= 0:
        raise InvalidArgumentError(f"{name} must be positive and finite, got {x}")
    return x


#: The largest coordinate magnitude accepted in edits: its square (1e300) stays finite, so the squared
#: distances of the GP and the solver cannot overflow to Inf. A floating-point bound, not a length: data in
#: any unit is many orders of magnitude below it.
MAX_MAGNITUDE = 1e150


def check_magnitude(a: np.ndarray, name: str) -> np.ndarray:
    """a itself (finite, checked first); InvalidArgumentError naming `name` and the first index whose
    magnitude is MAX_MAGNITUDE or more."""
    check_finite(a, name, InvalidArgumentError)
    big = np.abs(a) >= MAX_MAGNITUDE
    if big.any():
        i = [int(k) for k in np.argwhere(big)[0]]
        raise InvalidArgumentError(f"{name}{i} = {a[tuple(i)]:g} is too large (magnitude >= {MAX_MAGNITUDE:g}; "
                                   "its square would overflow)")
    return a
