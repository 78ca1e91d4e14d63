"""glTF 2.0 binary (.glb) of an animated mesh, written and read with the optional `pygltflib` package.

Encoding (chosen for Blender and three.js, which both import morph targets with a weights animation):
the frames V (F, n, 3) are compressed by PCA. With the mean frame m, the centred frames' principal
components give K components (K = the numerical rank by default: the encoding is then exact up to float32 rounding; fewer
with `max_targets` or `tol`). Each component k becomes one morph target, scaled so that its weight runs over
[0, 1] across the frames (importers clamp shape-key sliders to [0, 1] by default):

    frame_f = base + sum_k w[f, k] * target_k,   base = m + sum_k cmin_k * b_k,
    target_k = (cmax_k - cmin_k) * b_k,          w[f, k] = (c[f, k] - cmin_k) / (cmax_k - cmin_k).

The weights animation has one key per frame at t = f / fps with LINEAR interpolation (linear in the weights
is linear between the two frames, so in-between times blend neighbouring frames). Positions are
multiplied by `scale` (glTF's unit is the metre; Sequence.save converts from Sequence.units, so a face in mm
imports at its real size in Blender and three.js). The mesh's default weights are those of `rest_frame`, so a viewer that does not play the animation shows that frame. Targets
are named ``pca_000`` ... in ``mesh.extras.targetNames`` (what three.js and Blender read). No normals are
written: Blender recomputes them and three.js's GLTFLoader falls back to flat shading. three.js before r133
applies at most 8 morph targets at once; keep `max_targets` <= 8 for such players.

A rig animation (`save_rig_glb`) is written without PCA: the rig's neutral mesh, its own shapes as the morph
targets named by the rig's shape names, and the weight track itself as the animation.
"""

from __future__ import annotations

import numpy as np

from .._arrays import array, number, positive_number
from .._extras import require
from ..errors import FileError, FileFormatError, InvalidArgumentError
from ..rig import Rig
from ..units import METRES_PER_UNIT
from ._io import atomic_path, check_float32, format_error, fspath, require_file
from .obj import _check_mesh

_FLOAT, _UINT = 5126, 5125
_ARRAY, _ELEMENTS = 34962, 34963


def _pygltflib():
    return require("pygltflib", "writing and reading .glb")


def pca_morph_encoding(vertices, max_targets: int | None = None, tol: float | None = None):
    """The morph-target encoding of a mesh sequence (see the module doc) in float64:
    (base (n, 3), targets (K, n, 3), weights (F, K)) with frames = base + weights @ targets.

    The components come from the eigenvectors U (F, K) of the frames' Gram matrix Xc Xc^T (cheaper than an
    SVD of Xc when F << 3n); the targets are U^T Xc, so the reconstruction is the projection U U^T Xc and
    stays exact whatever the conditioning of the kept components.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F, n, _ = V.shape
    X = V.reshape(F, -1)
    mean = X.mean(axis=0)
    Xc = X - mean
    if F > 1:
        lam, U = np.linalg.eigh(Xc @ Xc.T)
        lam, U = lam[::-1], U[:, ::-1]
        lam = np.maximum(lam, 0.0)
    else:
        lam, U = np.zeros(0), np.zeros((1, 0))
    K = int(np.sum(lam > lam[0] * F * 64 * np.finfo(np.float64).eps)) if lam.size and lam[0] > 0 else 0
    if tol is not None and K:
        # smallest K whose residual (Frobenius) is <= tol * ||Xc||
        tail = np.sqrt(np.concatenate([np.cumsum(lam[::-1])[::-1], [0.0]]))  # tail[k]: residual with k comps
        ok = [k for k in range(1, K + 1) if tail[k] <= tol * tail[0]]
        K = min(K, ok[0] if ok else K)
    if max_targets is not None:
        K = min(K, int(max_targets))
    if K == 0:
        return mean.reshape(n, 3), np.zeros((1, n, 3)), np.zeros((F, 1))
    C = U[:, :K]                      # coefficients (F, K), orthonormal columns
    B = C.T @ Xc                      # directions (K, 3n)
    cmin, cmax = C.min(axis=0), C.max(axis=0)
    r = cmax - cmin
    r[r <= 0] = 1.0
    base = mean + cmin @ B
    targets = r[:, None] * B
    W = (C - cmin) / r
    return base.reshape(n, 3), targets.reshape(K, n, 3), W


def save_glb(path, vertices, faces, fps: float = 30.0, rest_frame: int = 0, max_targets: int | None = None,
             tol: float | None = None, name: str = "face", scale: float = 1.0, units: str | None = None) -> int:
    """Write the mesh animation V (F, n, 3) with triangles `faces` (m, 3) as a .glb (atomically).

    fps : frame rate of the key times. rest_frame : the frame shown without the animation.
    max_targets / tol : limit the PCA morph targets (count, or relative Frobenius residual); default exact.
    scale : factor applied to the positions (glTF's unit is the metre: 0.001 for mm data, 0.01 for cm);
        units : the unit of `vertices`, recorded in the file's extras with the scale.
    Returns the number of morph targets written.
    """
    path = fspath(path)
    V, Fc = _check_mesh(vertices, faces)
    if V.ndim == 2:
        V = V[None]
    if V.ndim != 3 or V.shape[2] != 3 or V.shape[0] < 1 or V.shape[1] < 1:
        raise InvalidArgumentError(f"vertices must have shape (F, n, 3), got {V.shape}")
    if Fc.shape[0] == 0:
        raise InvalidArgumentError("faces: a .glb mesh needs at least one triangle")
    fps = positive_number(fps, "fps")
    if not 0 <= int(rest_frame) < V.shape[0]:
        raise InvalidArgumentError(f"rest_frame = {rest_frame} is outside the {V.shape[0]} frames")
    if max_targets is not None and int(max_targets) < 1:
        raise InvalidArgumentError(f"max_targets must be >= 1, got {max_targets}")
    if tol is not None:
        tol = number(tol, "tol", minimum=0)
    scale = positive_number(scale, "scale")
    if scale != 1.0:
        V = V * scale
    base, targets, W = pca_morph_encoding(V, max_targets, tol)
    K = W.shape[1]
    _write_morph_glb(path, base, Fc, targets, [f"pca_{k:03d}" for k in range(K)], W, fps, W[int(rest_frame)],
                     name, {"encoding": "pca-morph-targets", "scale": scale, "source_units": units})
    return K


def save_rig_glb(path, rig, weights, fps: float, name: str = "face", scale: float | None = None,
                 rest_weights=None) -> int:
    """Write a blendshape rig animation as a .glb (atomically): the rig's neutral mesh, its own shapes as
    morph targets named in ``mesh.extras.targetNames`` (rig.names), and `weights` (F, K) as the weights
    animation, one key per frame at t = f / fps (LINEAR). Positions are scaled to metres from rig.units
    (or by `scale`). rest_weights : the mesh's default weights (zeros by default: the neutral face).
    Returns the number of morph targets."""
    path = fspath(path)
    if not isinstance(rig, Rig):
        raise TypeError("rig must be a cgp.Rig")
    W = array(weights, "weights", (None, rig.n_shapes), min_rows=1)
    fps = positive_number(fps, "fps")
    scale = METRES_PER_UNIT.get(rig.units, 1.0) if scale is None else positive_number(scale, "scale")
    rest = np.zeros(rig.n_shapes) if rest_weights is None else array(rest_weights, "rest_weights", (rig.n_shapes,))
    if rig.faces.shape[0] == 0:
        raise InvalidArgumentError("rig: a .glb mesh needs at least one triangle")
    _write_morph_glb(path, rig.neutral * scale, rig.faces, rig.deltas * scale, list(rig.names), W, fps, rest, name,
                     {"encoding": "rig-morph-targets", "scale": scale, "source_units": rig.units})
    return rig.n_shapes


def _write_morph_glb(path, base, faces, targets, names, W, fps, rest_weights, name, extras) -> None:
    """The .glb writer shared by save_glb and save_rig_glb: one mesh with morph targets and a weights
    animation at t = f / fps."""
    for a, what in ((base, "positions"), (targets, "morph targets"), (W, "weights")):
        check_float32(path, a, what, "glTF")
    g = _pygltflib()
    nF, K = W.shape
    blob = bytearray()
    views, accessors = [], []

    def add(arr: np.ndarray, typ: str, target=None, minmax=False) -> int:
        data = np.ascontiguousarray(arr).tobytes()
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        comp = _UINT if arr.dtype == np.uint32 else _FLOAT
        count = arr.shape[0]
        acc = g.Accessor(bufferView=len(views) - 1, byteOffset=0, componentType=comp, count=count, type=typ)
        if minmax:
            a2 = arr.reshape(count, -1)
            acc.min = [float(x) for x in a2.min(axis=0)]
            acc.max = [float(x) for x in a2.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    i_idx = add(np.asarray(faces).astype(np.uint32).reshape(-1), "SCALAR", _ELEMENTS, minmax=False)
    i_pos = add(np.asarray(base).astype(np.float32), "VEC3", _ARRAY, minmax=True)
    i_tg = [add(np.asarray(t).astype(np.float32), "VEC3", _ARRAY, minmax=True) for t in targets]
    times = (np.arange(nF, dtype=np.float64) / fps).astype(np.float32)
    i_t = add(times, "SCALAR", None, minmax=True)
    i_w = add(W.astype(np.float32).reshape(-1), "SCALAR", None)
    prim = g.Primitive(attributes=g.Attributes(POSITION=i_pos), indices=i_idx, mode=4,
                       targets=[{"POSITION": i} for i in i_tg])
    mesh = g.Mesh(name=name, primitives=[prim], weights=[float(x) for x in rest_weights],
                  extras={"targetNames": list(names)})
    anim = g.Animation(name=f"{name}_animation",
                       samplers=[g.AnimationSampler(input=i_t, output=i_w, interpolation="LINEAR")],
                       channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=0,
                                                                                               path="weights"))])
    # asset.extras.fps: the take's rate where an importer or add-on looks first (Blender keeps its scene at 24
    # fps unless told; the sampler times alone are right but play at the scene's rate)
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="libcgp", extras={"fps": float(fps)}), scene=0, scenes=[g.Scene(nodes=[0])],
                   nodes=[g.Node(name=name, mesh=0)], meshes=[mesh], accessors=accessors, bufferViews=views,
                   buffers=[g.Buffer(byteLength=len(blob))], animations=[anim],
                   extras={"cgp": dict({"fps": fps, "frames": int(nF)}, **extras)})
    gltf.set_binary_blob(bytes(blob))
    with atomic_path(path, verify=_verify_glb) as tmp:
        try:
            saved = gltf.save_binary(tmp)
        except OSError as e:  # pygltflib lets a full disk's error through, naming only the temporary file
            raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        if not saved:
            raise format_error(path, "pygltflib could not write the file")


_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_DTYPES = {_FLOAT: np.float32, _UINT: np.uint32, 5123: np.uint16, 5121: np.uint8}


def _count(value, what: str, path: str, default=None, minimum: int = 0) -> int:
    """A glTF integer field: a FileFormatError naming it unless it is an int >= minimum."""
    if value is None and default is not None:
        return default
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise format_error(path, f"{what} = {value!r} is not an integer >= {minimum}")
    return value


def _item(items, index, what: str, path: str):
    """items[index] of a glTF array, a FileFormatError naming it when the index is missing or out of range."""
    n = len(items or [])
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
        raise format_error(path, f"{what} index {index!r} is outside the file's {n} {what}s")
    return items[index]


def _verify_glb(path: str) -> None:
    """The read-back of a written .glb: the GLB header (magic, version 2) and its total length equal to the
    file's size (glTF 2.0, 4.4.2)."""
    import os
    import struct
    with open(path, "rb") as f:
        head = f.read(12)
    if len(head) < 12:
        raise format_error(path, f"no GLB header ({len(head)} bytes)")
    magic, version, length = struct.unpack("<4sII", head)
    if magic != b"glTF" or version != 2 or length != os.path.getsize(path):
        raise format_error(path, f"GLB header {magic!r} version {version}, length {length} for a "
                                 f"{os.path.getsize(path)}-byte file")


def _read_accessor(gltf, blob: bytes, index: int, path: str) -> np.ndarray:
    """Accessor `index` as an (count, ncomp) array (float64 or int64), its layout checked against glTF 2.0
    (3.6.2: byteStride a multiple of 4 in [4, 252] and at least the element size; offsets non-negative; the
    accessor inside its bufferView, the view inside the binary chunk) before a byte is read."""
    acc = _item(gltf.accessors, index, "accessor", path)
    where = f"accessor {index}"
    view = _item(gltf.bufferViews, acc.bufferView, f"{where}: bufferView", path)
    ncomp = _NCOMP.get(acc.type)
    dtype = _DTYPES.get(acc.componentType)
    if ncomp is None or dtype is None or acc.sparse is not None or getattr(acc, "normalized", False):
        raise format_error(path, f"{where}: unsupported type {acc.type}/{acc.componentType}")
    if view.buffer not in (None, 0):
        raise format_error(path, f"{where}: bufferView {acc.bufferView} refers to buffer {view.buffer!r}; "
                                 "only the binary chunk (buffer 0) is read")
    comp = np.dtype(dtype).itemsize
    itemsize = comp * ncomp
    count = _count(acc.count, f"{where}: count", path, minimum=1)
    acc_offset = _count(acc.byteOffset, f"{where}: byteOffset", path, default=0)
    view_offset = _count(view.byteOffset, f"bufferView {acc.bufferView}: byteOffset", path, default=0)
    view_length = _count(view.byteLength, f"bufferView {acc.bufferView}: byteLength", path, minimum=1)
    if acc_offset % comp:
        raise format_error(path, f"{where}: byteOffset {acc_offset} is not a multiple of the component size {comp}")
    stride = itemsize
    if view.byteStride is not None:
        stride = _count(view.byteStride, f"bufferView {acc.bufferView}: byteStride", path, minimum=4)
        if stride > 252 or stride % 4 or stride < itemsize:
            raise format_error(path, f"bufferView {acc.bufferView}: byteStride {stride} must be a multiple of 4 "
                                     f"in [4, 252] and at least the element size {itemsize}")
    if view_offset + view_length > len(blob):
        raise format_error(path, f"bufferView {acc.bufferView} ({view_length} bytes at {view_offset}) runs past "
                                 f"the {len(blob)}-byte binary chunk (truncated file?)")
    need = acc_offset + stride * (count - 1) + itemsize
    if need > view_length:
        raise format_error(path, f"{where} ({count} x {itemsize} bytes, stride {stride}, at {acc_offset}) runs "
                                 f"past its {view_length}-byte bufferView (truncated file?)")
    start = view_offset + acc_offset
    raw = np.frombuffer(blob, dtype=np.uint8, count=need - acc_offset, offset=start)
    if stride == itemsize:
        out = raw.view(dtype).reshape(count, ncomp)
    else:  # every row start + itemsize lies inside `raw` (checked above): a copy of the strided rows
        rows = np.lib.stride_tricks.as_strided(raw, (count, itemsize), (stride, 1), writeable=False)
        out = np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp)
    if dtype == np.float32:
        out = out.astype(np.float64)
        if not np.all(np.isfinite(out)):
            bad = int(np.flatnonzero(~np.isfinite(out).all(axis=1))[0])
            raise format_error(path, f"{where}: element {bad} holds NaN or Inf")
        return out
    return out.astype(np.int64)


def _weights_animation(gltf, blob: bytes, node, K: int, path: str):
    """(times (T,), weights (T, K)) of the first weights animation of `node`, or None."""
    for ai, a in enumerate(gltf.animations or []):
        for ch in a.channels or []:
            if ch.target is None or ch.target.path != "weights" or ch.target.node != node:
                continue
            s = _item(a.samplers, ch.sampler, f"animation {ai}: sampler", path)
            times = _read_accessor(gltf, blob, s.input, path).ravel()
            W = _read_accessor(gltf, blob, s.output, path).ravel()
            if W.size != times.size * K:
                raise format_error(path, f"weights animation has {W.size} values for {times.size} keys x "
                                         f"{K} targets")
            if np.any(np.diff(times) < 0):
                raise format_error(path, f"animation {ai}: the key times decrease")
            return times, W.reshape(times.size, K)
    return None


def load_glb(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read the first mesh's morph-target animation of a .glb -> (V (F, n, 3), faces (m, 3), times (F,)).

    The frames are ``base + weights(t_f) @ targets`` at the key times of the first weights animation of
    the mesh's node; a mesh without one gives one frame with its default weights. Every index, offset and
    stride is checked before it is used: a damaged or hostile file raises FileFormatError naming the field.
    """
    path = fspath(path)
    require_file(path)
    g = _pygltflib()
    try:
        gltf = g.GLTF2().load_binary(path)
    except Exception as e:  # noqa: BLE001 - pygltflib raises whatever its JSON/struct parse hits
        raise format_error(path, f"not a readable .glb file ({e})") from None
    if gltf is None:
        raise format_error(path, "not a readable .glb file")
    try:
        return _decode(gltf, path)
    except FileFormatError:
        raise
    except (AttributeError, TypeError, KeyError, ValueError) as e:  # a field of the wrong JSON type (e.g. a string count)
        raise format_error(path, f"malformed glTF structure ({type(e).__name__}: {e})") from None


def _decode(gltf, path: str):
    blob = gltf.binary_blob()
    if blob is None or not gltf.meshes or not gltf.meshes[0].primitives:
        raise format_error(path, "no mesh or binary chunk")
    prim = gltf.meshes[0].primitives[0]
    if prim.attributes is None or prim.attributes.POSITION is None or prim.indices is None:
        raise format_error(path, "the first primitive has no POSITION or indices")
    base = _read_accessor(gltf, blob, prim.attributes.POSITION, path)
    if base.shape[1] != 3:
        raise format_error(path, f"POSITION has {base.shape[1]} components, expected 3")
    idx = _read_accessor(gltf, blob, prim.indices, path).ravel()
    if idx.size % 3:
        raise format_error(path, f"{idx.size} indices do not make whole triangles")
    if idx.size and idx.max() >= base.shape[0]:
        bad = int(np.flatnonzero(idx >= base.shape[0])[0])
        raise format_error(path, f"index {bad} = {int(idx[bad])} refers to a vertex outside the "
                                 f"{base.shape[0]} positions")
    faces = idx.reshape(-1, 3)
    targets = []
    for k, t in enumerate(prim.targets or []):
        if not isinstance(t, dict) or "POSITION" not in t:
            raise format_error(path, f"morph target {k} has no POSITION")
        tk = _read_accessor(gltf, blob, t["POSITION"], path)
        if tk.shape != base.shape:
            raise format_error(path, f"morph target {k} has {tk.shape[0]} x {tk.shape[1]} values, POSITION "
                                     f"{base.shape[0]} x 3")
        targets.append(tk)
    targets = np.stack(targets) if targets else np.zeros((0,) + base.shape)
    K = targets.shape[0]
    node = next((i for i, nd in enumerate(gltf.nodes or []) if nd.mesh == 0), None)
    anim = _weights_animation(gltf, blob, node, K, path)
    if anim is None:
        weights = gltf.meshes[0].weights or [0.0] * K
        W = np.array([weights], dtype=np.float64) if len(weights) == K else None
        if W is None or not np.all(np.isfinite(W)):
            raise format_error(path, f"mesh 0: default weights {weights!r} are not {K} finite numbers")
        times = np.zeros(1)
    else:
        times, W = anim
    V = base[None] + np.einsum("fk,knc->fnc", W, targets)
    if not np.all(np.isfinite(V)):
        raise format_error(path, "the morph targets and weights give non-finite positions")
    return V, faces, times
