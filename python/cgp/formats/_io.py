"""Shared helpers of the file formats: atomic writes and error messages naming the file."""

from __future__ import annotations

import contextlib
import os
import tempfile

from ..errors import FileError, FileFormatError, FileVersionError


def fspath(path, name: str = "path") -> str:
    """`path` as a str (str or os.PathLike), a TypeError naming the argument otherwise."""
    try:
        p = os.fspath(path)
    except TypeError:
        raise TypeError(f"{name} must be a str or os.PathLike, got {type(path).__name__}") from None
    if isinstance(p, bytes):
        p = os.fsdecode(p)
    if not p:
        raise TypeError(f"{name} must not be empty")
    return p


def format_error(path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def require_file(path: str) -> None:
    """A FileError naming the file when it does not exist or is not a regular file."""
    if not os.path.exists(path):
        raise FileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise FileError(f"{path}: not a regular file")


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path in the folder of `path` (same extension); on success it replaces `path` with
    os.replace, so readers see either the old file or the complete new one. On any exception the temporary
    file is removed and an existing `path` is left untouched."""
    path = fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise FileError(f"{path}: the folder {folder} does not exist")
    base = os.path.basename(path)
    _, ext = os.path.splitext(base)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".tmp{ext}", dir=folder)
    except OSError as e:
        raise FileError(f"{path}: cannot create a temporary file in {folder}: {e.strerror or e}") from None
    os.close(fd)
    try:
        yield tmp
        try:
            publish(tmp, path)
        except OSError as e:
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def publish(tmp: str, path: str) -> None:
    """Give a finished temporary file the permissions `path` has (or a new file would get: 0666 less the
    umask; mkstemp makes it 0600) and rename it over `path`."""
    if os.path.exists(path):
        os.chmod(tmp, os.stat(path).st_mode & 0o7777)
    else:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_open(path: str, mode: str = "w", **kwargs):
    """Open a temporary file for writing that replaces `path` atomically when the block succeeds."""
    with atomic_path(path) as tmp:
        try:
            f = open(tmp, mode, **kwargs)
        except OSError as e:
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        with f:
            yield f


def np_load(path: str):
    """np.load of a file read into memory first, so a damaged file never leaves a handle open (numpy's own
    np.load(path) leaks it when the archive fails to parse)."""
    import io
    import numpy as np
    with open(path, "rb") as fh:
        data = fh.read()
    return np.load(io.BytesIO(data), allow_pickle=False)


def open_npz(path: str):
    """The npz archive at `path` (an existing file), read into memory: FileFormatError naming the file when it
    is not a readable .npz archive (e.g. a single .npy array)."""
    import numpy as np
    require_file(path)
    try:
        z = np_load(path)
    except Exception as e:  # noqa: BLE001 - any parse failure is a damaged file
        raise format_error(path, f"not a readable .npz file ({e})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise format_error(path, "not an .npz archive (a single .npy array)")
    return z


def npz_scalar(z, key: str, path, kind):
    """Field `key` of an npz archive as a `kind` scalar; FileFormatError naming the file and field."""
    a = z[key]
    if a.shape != ():
        raise format_error(path, f"field '{key}' must be a scalar, got shape {a.shape}")
    try:
        return kind(a[()])
    except (TypeError, ValueError):
        raise format_error(path, f"field '{key}' is not a {kind.__name__}: {a[()]!r}") from None


def check_npz_format(z, path, name: str, max_version: int, what: str) -> int:
    """The 'format' field of a cgp npz file equals `name` and its 'version' is 1..max_version (a newer one is
    a FileVersionError); returns the version. `what` names the kind of file in the messages."""
    fmt = npz_scalar(z, "format", path, str)
    if fmt != name:
        raise format_error(path, f"field 'format' is '{fmt}', expected '{name}'")
    if "version" not in z.files:
        raise format_error(path, "field 'version' is missing")
    version = npz_scalar(z, "version", path, int)
    if version > max_version:
        raise FileVersionError(f"{path}: {what} version {version} is newer than this libcgp supports "
                               f"({max_version}); upgrade libcgp")
    if version < 1:
        raise format_error(path, f"field 'version' = {version} is invalid")
    return version
