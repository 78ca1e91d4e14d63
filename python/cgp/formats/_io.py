"""Shared helpers of the file formats: paths checked before use, bounded reads, atomic and verified writes,
and error messages naming the file.

Reading: every file is stat'ed before it is opened and must be a regular file (a FIFO, a device such as
/dev/zero behind a symlink, or a folder is refused without reading a byte). An npz archive's members are
checked before any is decompressed: a stored member must hold what it declares, a deflated one may inflate to
at most NPZ_MAX_MEMBER_BYTES (overridable), and each .npy header's shape must fit in its member.

Writing: atomic_path / atomic_open write to a temporary file in the same folder, check what reached it (the
bytes written, and a format's own read-back of its header when given) and only then rename it over the
target; on any failure the temporary file is removed and an existing target is left as it was.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import stat
import tempfile

from ..errors import FileError, FileFormatError, FileVersionError, InvalidArgumentError

#: The most bytes one deflated member of an .npz file may inflate to (a zip-bomb guard: 1.5 MB of deflated
#: zeros inflate to 1.7 GB). Stored (uncompressed) members are bounded by the file's own size and are not
#: capped. Override per call with ``max_member_bytes=`` or for the process with the environment variable
#: ``CGP_NPZ_MAX_MEMBER_BYTES``.
NPZ_MAX_MEMBER_BYTES = 1 << 30
NPZ_MAX_MEMBER_BYTES_ENV = "CGP_NPZ_MAX_MEMBER_BYTES"


def fspath(path, name: str = "path") -> str:
    """`path` as a str (str or os.PathLike), a TypeError naming the argument otherwise; a path holding a NUL
    byte is an InvalidArgumentError (the C library would see it cut short at the NUL, another file)."""
    try:
        p = os.fspath(path)
    except TypeError:
        raise TypeError(f"{name} must be a str or os.PathLike, got {type(path).__name__}") from None
    if isinstance(p, bytes):
        p = os.fsdecode(p)
    if not p:
        raise TypeError(f"{name} must not be empty")
    if "\0" in p:
        raise InvalidArgumentError(f"{name} {p!r} holds a NUL byte")
    return p


def format_error(path, msg: str) -> FileFormatError:
    return FileFormatError(f"{path}: {msg}")


def require_file(path: str) -> int:
    """The size of `path` (symlinks followed), checked before anything opens it: a FileError naming the file
    when it does not exist or is not a regular file (a FIFO would block the reader, a device never end)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileError(f"{path}: no such file") from None
    except OSError as e:
        raise FileError(f"{path}: cannot read: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise FileError(f"{path}: not a regular file ({kind})")
    return st.st_size


def read_bytes(path: str) -> bytes:
    """The bytes of a regular file (require_file first), a FileError naming the file when it cannot be read."""
    size = require_file(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(size + 1)
    except OSError as e:
        raise FileError(f"{path}: cannot read: {e.strerror or e}") from None
    return data


def read_text(path: str) -> str:
    """The UTF-8 text of a regular file (a leading BOM dropped); FileFormatError when it is not UTF-8."""
    data = read_bytes(path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise format_error(path, f"not a UTF-8 text file ({e})") from None


@contextlib.contextmanager
def atomic_path(path: str, verify=None):
    """Yield a temporary path in the folder of `path` (same extension); when the block succeeds, what was
    written is checked (`check_written`: not empty, and `verify(tmp)` when given, which raises on a file that
    does not read back) and then it replaces `path` with os.replace, so readers see either the old file or
    the complete new one. On any exception the temporary file is removed and an existing `path` is left
    untouched."""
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
        try:
            yield tmp
        except FileError:
            raise
        except OSError as e:  # the writer's own open/write of tmp (np.savez on a full disk): name the target
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        check_written(tmp, path, verify)
        try:
            publish(tmp, path)
        except OSError as e:
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def check_float32(path, a, what: str, fmt: str) -> None:
    """An InvalidArgumentError naming `path` when a value of `a` is beyond float32 (|x| > 3.4e38): a format
    storing float32 (C3D, glTF) would write it as inf, a file that does not hold the data."""
    import numpy as np
    big = np.abs(np.asarray(a)) > np.finfo(np.float32).max
    if big.any():
        at = [int(i) for i in np.argwhere(big)[0]]
        raise InvalidArgumentError(f"{path}: {what}{at} = {np.asarray(a)[tuple(at)]:g} is beyond the float32 range "
                                   f"of {fmt} (|x| <= 3.4e+38); write it in a larger unit, or as .npz or .csv")


def check_written(tmp: str, path: str, verify=None, size: int | None = None) -> None:
    """A FileError naming `path` unless the finished temporary file `tmp` holds what the writer meant: not
    empty, `size` bytes when given, and `verify(tmp)` passes (a format's read-back of its own header). Some
    writers (ezc3d) do not report a full disk; this is where that is caught, before the rename."""
    try:
        actual = os.stat(tmp).st_size
    except OSError as e:
        raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
    kept = "the existing file is kept" if os.path.exists(path) else "nothing was written"
    if actual == 0 or (size is not None and actual != size):
        expected = "data" if size is None else f"{size} bytes"
        raise FileError(f"{path}: cannot write: the file written has {actual} bytes, expected {expected} "
                        f"(disk full?); {kept}")
    if verify is not None:
        try:
            verify(tmp)
        except Exception as e:  # noqa: BLE001 - any failure to read it back (zipfile's BadZipFile, zlib.error)
            why = str(e).replace(f"{tmp}: ", "")
            raise FileError(f"{path}: cannot write: the file written does not read back ({why}; disk full?); "
                            f"{kept}") from None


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
def atomic_open(path: str, mode: str = "w", verify=None, **kwargs):
    """Open a temporary file for writing that replaces `path` atomically when the block succeeds, once the
    file on disk is checked to hold every byte handed to the OS (and `verify(tmp)` passes, when given)."""
    with atomic_path(path, verify) as tmp:
        try:
            f = open(tmp, mode, **kwargs)
        except OSError as e:
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        try:
            with f:
                yield f
                f.flush()
                written = os.lseek(f.fileno(), 0, os.SEEK_CUR)  # the bytes write(2) accepted
        except OSError as e:
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        check_written(tmp, path, size=written)


def verify_png(tmp: str) -> None:
    """The read-back check of a written PNG: the signature first and the IEND chunk last."""
    with open(tmp, "rb") as f:
        head = f.read(8)
        f.seek(max(0, os.path.getsize(tmp) - 12))
        tail = f.read(12)
    if head != b"\x89PNG\r\n\x1a\n" or tail[4:8] != b"IEND":
        raise FileFormatError("not a complete PNG (signature or IEND chunk missing)")


def verify_mp4(tmp: str) -> None:
    """The read-back check of a written MP4: it starts with an ftyp box and holds a moov box (the index)."""
    with open(tmp, "rb") as f:
        head = f.read(12)
        data = f.read(1 << 20) if os.path.getsize(tmp) <= (1 << 20) + 12 else None
        if data is None:
            f.seek(-(1 << 20), os.SEEK_END)
            data = f.read()
            f.seek(12)
            data = f.read(1 << 16) + data
    if head[4:8] != b"ftyp" or b"moov" not in data:
        raise FileFormatError("not a complete MP4 (ftyp or moov box missing)")


def verify_npz(tmp: str) -> None:
    """The read-back check of a written .npz: its zip directory lists at least one .npy member and every
    member's data matches its CRC."""
    import zipfile
    with zipfile.ZipFile(tmp) as zf:
        if not any(n.endswith(".npy") for n in zf.namelist()):
            raise FileFormatError("no .npy member")
        bad = zf.testzip()  # every member's data read back against its CRC, not only the directory
        if bad is not None:
            raise FileFormatError(f"member '{bad}' is damaged (bad CRC)")


def npz_member_cap(max_member_bytes: int | None = None) -> int:
    """The decompressed-size cap of a deflated npz member: the argument, else $CGP_NPZ_MAX_MEMBER_BYTES, else
    NPZ_MAX_MEMBER_BYTES."""
    if max_member_bytes is None:
        env = os.environ.get(NPZ_MAX_MEMBER_BYTES_ENV)
        if not env:
            return NPZ_MAX_MEMBER_BYTES
        try:
            max_member_bytes = int(env)
        except ValueError:
            raise InvalidArgumentError(f"${NPZ_MAX_MEMBER_BYTES_ENV} = {env!r} is not an integer") from None
        name = f"${NPZ_MAX_MEMBER_BYTES_ENV}"
    else:
        name = "max_member_bytes"
    if isinstance(max_member_bytes, bool) or not isinstance(max_member_bytes, int) or max_member_bytes < 1:
        raise InvalidArgumentError(f"{name} must be a positive integer, got {max_member_bytes!r}")
    return max_member_bytes


def _check_npz_members(path: str, data: bytes, cap: int) -> None:
    """Refuse an npz whose members declare more than they can hold, before numpy decompresses or allocates
    anything: a stored member's declared size is its stored size, a deflated one's at most `cap`, and each
    .npy header's shape x itemsize fits in the member (numpy allocates the declared shape before reading)."""
    import zipfile
    import numpy as np
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        return  # not an archive: np.load reads it as a single .npy (refused by the callers) or fails
    with zf:
        for info in zf.infolist():
            name = info.filename
            if info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size:
                raise format_error(path, f"member '{name}' declares {info.file_size} bytes but stores "
                                         f"{info.compress_size}")
            if info.compress_type != zipfile.ZIP_STORED and info.file_size > cap:
                raise format_error(path, f"member '{name}' inflates to {info.file_size} bytes, more than the "
                                         f"{cap}-byte cap (cgp.formats._io.NPZ_MAX_MEMBER_BYTES; raise it with "
                                         f"max_member_bytes= or ${NPZ_MAX_MEMBER_BYTES_ENV})")
            if not name.endswith(".npy"):
                continue
            with zf.open(info) as m:
                version = np.lib.format.read_magic(m)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = read(m)
                header = m.tell()
            need = math.prod(shape) * dtype.itemsize
            if need > info.file_size - header:
                raise format_error(path, f"member '{name}' declares an array {shape} of {dtype} ({need} bytes) "
                                         f"but holds {info.file_size - header} bytes")


def np_load(path: str, max_member_bytes: int | None = None):
    """np.load of a regular file read into memory first (so a damaged file never leaves a handle open, as
    numpy's own np.load(path) does when the archive fails to parse), its npz members checked first (see the
    module doc). Raises FileError for a missing or irregular file, FileFormatError for a refused member."""
    import numpy as np
    data = read_bytes(path)
    cap = npz_member_cap(max_member_bytes)
    try:
        _check_npz_members(path, data, cap)
    except FileFormatError:
        raise
    except Exception as e:  # noqa: BLE001 - zipfile, zlib and numpy header errors of a damaged member
        raise format_error(path, f"damaged .npz member ({type(e).__name__}: {e})") from None
    return np.load(io.BytesIO(data), allow_pickle=False)


def open_npz(path: str, max_member_bytes: int | None = None):
    """The npz archive at `path` (an existing file), read into memory: FileFormatError naming the file when it
    is not a readable .npz archive (e.g. a single .npy array)."""
    import numpy as np
    try:
        z = np_load(path, max_member_bytes)
    except (FileError, FileFormatError, InvalidArgumentError):
        raise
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
