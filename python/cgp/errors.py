"""Exceptions raised by libcgp. Each C status code maps onto one class; bad input is a ValueError."""


class Error(Exception):
    """Base class of every error libcgp raises itself."""


class InvalidArgumentError(Error, ValueError):
    """An argument has the wrong shape, size, range or value (C: CGP_ERR_INVALID_ARG)."""


class NonFiniteError(InvalidArgumentError):
    """An input holds NaN or Inf (C: CGP_ERR_NONFINITE)."""


class OutOfMemoryError(Error, MemoryError):
    """An allocation failed (C: CGP_ERR_OUT_OF_MEMORY)."""


class NotPositiveDefiniteError(Error, ArithmeticError):
    """A matrix that must be positive definite is not, or a linear system is singular (CGP_ERR_NOT_POSDEF)."""


class ConvergenceError(Error, ArithmeticError):
    """An optimiser or iteration did not converge (C: CGP_ERR_NO_CONVERGENCE)."""


class CancelledError(Error):
    """A progress callback asked to stop (C: CGP_ERR_CANCELLED)."""


class StateError(Error, RuntimeError):
    """The object is not in a state for this call, e.g. predict before fit (C: CGP_ERR_BAD_STATE)."""


class FileError(Error, OSError):
    """A file could not be opened, read, written or renamed (C: CGP_ERR_IO)."""


class FileFormatError(Error, ValueError):
    """A file is damaged, truncated or not of the expected kind (C: CGP_ERR_BAD_FORMAT)."""


class FileVersionError(FileFormatError):
    """A file was written by a newer libcgp (C: CGP_ERR_UNSUPPORTED_VERSION)."""


__all__ = [name for name in dir() if name.endswith("Error")]
