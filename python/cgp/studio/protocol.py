"""The studio's wire format: one binary WebSocket message = a JSON header plus raw little-endian arrays.

    uint32 header_length | header (UTF-8 JSON, padded with spaces to a multiple of 8 bytes) | buffers

The header carries ``"buffers": [{"name", "dtype", "shape", "offset", "nbytes"}]`` with offsets relative to the
start of the payload (each buffer 8-byte aligned), so the page wraps them as typed arrays without copying.
Requests from the page are JSON text messages ``{"id": n, "op": "...", ...}``; replies echo the id.
"""

from __future__ import annotations

import json
import struct

import numpy as np

_DTYPES = {"float32": np.float32, "int32": np.int32, "uint32": np.uint32, "uint8": np.uint8}


def pack(header: dict, buffers: dict | None = None) -> bytes:
    """Header dict + {name: array} -> one binary message (arrays converted to their listed dtype)."""
    parts, meta, offset = [], [], 0
    for name, arr in (buffers or {}).items():
        a = np.ascontiguousarray(arr)
        if a.dtype.name not in _DTYPES:
            a = a.astype(np.float32 if a.dtype.kind == "f" else np.int32)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        raw = a.tobytes()
        meta.append({"name": name, "dtype": a.dtype.name, "shape": list(a.shape), "offset": offset,
                     "nbytes": len(raw)})
        pad = (-len(raw)) % 8
        parts.append(raw + b"\0" * pad)
        offset += len(raw) + pad
    h = dict(header)
    h["buffers"] = meta
    text = json.dumps(h, separators=(",", ":"), allow_nan=False).encode()
    # 4 bytes of length + header: pad so the payload starts 8-byte aligned.
    text += b" " * ((-(len(text) + 4)) % 8)
    return struct.pack("<I", len(text)) + text + b"".join(parts)


def unpack(message: bytes) -> tuple[dict, dict]:
    """The inverse of `pack` (used by tests and the benchmark's client)."""
    (n,) = struct.unpack_from("<I", message, 0)
    header = json.loads(message[4:4 + n].decode())
    base = 4 + n
    arrays = {}
    for b in header.get("buffers", []):
        a = np.frombuffer(message, dtype=np.dtype(_DTYPES[b["dtype"]]).newbyteorder("<"), count=int(np.prod(
            b["shape"], dtype=np.int64)), offset=base + b["offset"])
        arrays[b["name"]] = a.reshape(b["shape"])
    return header, arrays
