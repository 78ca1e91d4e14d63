"""Headless previews of a face mesh with markers: shaded frames, side-by-side comparisons, PNG and MP4.

Import it explicitly (``import cgp.render``); ``import cgp`` does not load it, so the core package needs no
OpenGL. Install the extras with ``pip install cgp[render]`` (moderngl, Pillow, imageio-ffmpeg) and, on Debian,
``apt-get install libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri``.

Rendering is done by OpenGL 3.3 through moderngl on a headless EGL context. With no GPU, Mesa's llvmpipe
software rasteriser runs it on the CPU, so it works on CI machines with no display and no GPU.

Conventions:
- The face looks along +z with +y up (the ICT frame). The camera looks at the face from the front, from +z,
  with a perspective projection. ``yaw`` (degrees) turns the view direction about the vertical axis; a
  positive yaw moves the camera towards +x, the subject's left.
- Framing is automatic from the mesh: the camera moves back until every vertex is in view (with a margin)
  and sideways so that the face is centred (vertices that no face uses are left out). A `Renderer` frames
  its camera on the first vertices it renders and keeps that camera afterwards, so a sequence does not
  jitter; call `Renderer.frame` to reframe. `render_frames` frames once on every frame of both sequences.
- Shading is Phong with a warm key light (upper left) and a cool, weaker fill light (right), with smooth
  vertex normals (area-weighted) and two-sided lighting. Markers are round dots with a dark rim, depth-tested
  against the face (a marker behind the face is hidden), coloured per region. Edges are smoothed by FXAA
  by default (``antialias="msaa"`` for 4x multisampling).
- Output frames are ``(H, W, 3)`` uint8 RGB arrays, row 0 at the top.
- A `Renderer` holds its own OpenGL context, made current around each call, so several renderers can be
  used in turn; use each from one thread at a time (the thread that made it). The output for the same
  input on the same machine and Mesa version is the same, byte for byte.
"""

from __future__ import annotations

import os
import pathlib
import re
import tempfile
from typing import Callable, Optional, Sequence as _Seq, Tuple

import numpy as np

from ._arrays import check_finite, number
from ._extras import MissingExtraError, require
from .errors import CancelledError, Error, FileError, InvalidArgumentError
from .formats._io import check_written, publish, verify_mp4, verify_png
from .layout import REGIONS

__all__ = ["HeadlessGLError", "Renderer", "render_frames", "side_by_side", "region_colors", "REGION_COLORS"]


class HeadlessGLError(Error, RuntimeError):
    """No headless OpenGL is available: moderngl is missing, or no EGL/Mesa context could be created."""


#: Colour (RGB uint8) of the markers of each of the paper's six regions.
REGION_COLORS = {
    "forehead": (80, 160, 255),
    "eyes": (255, 215, 40),
    "left_cheek": (60, 220, 110),
    "right_cheek": (230, 80, 230),
    "mouth": (255, 70, 60),
    "nose": (40, 225, 225),
}
_EXTRA_COLORS = [(255, 150, 40), (170, 120, 255), (150, 230, 40), (255, 130, 170), (120, 200, 255),
                 (210, 180, 120)]
_UNASSIGNED_COLOR = (190, 190, 190)
_DEFAULT_MARKER_COLOR = (255, 70, 60)

_SKIN = (0.76, 0.60, 0.50)
_BACKGROUND = (0.13, 0.14, 0.16)

_MESH_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_nrm;
out vec3 v_pos;
out vec3 v_nrm;
void main() {
    vec4 p = u_view * vec4(in_pos, 1.0);
    v_pos = p.xyz;
    v_nrm = mat3(u_view) * in_nrm;
    gl_Position = u_proj * p;
}
"""

# Phong: ambient + a key and a fill light (directions in view space), Blinn-Phong highlights from the key.
_MESH_FS = """
#version 330
uniform vec3 u_skin;
uniform vec3 u_key_dir;
uniform vec3 u_key_col;
uniform vec3 u_fill_dir;
uniform vec3 u_fill_col;
uniform vec3 u_ambient;
in vec3 v_pos;
in vec3 v_nrm;
out vec4 f_color;
void main() {
    vec3 n = normalize(v_nrm);
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(-v_pos);
    float dk = max(dot(n, u_key_dir), 0.0);
    float df = max(dot(n, u_fill_dir), 0.0);
    vec3 h = normalize(u_key_dir + v);
    float sk = dk > 0.0 ? pow(max(dot(n, h), 0.0), 40.0) : 0.0;
    vec3 albedo = gl_FrontFacing ? u_skin : u_skin * 0.55;
    vec3 c = albedo * (u_ambient + dk * u_key_col + df * u_fill_col) + 0.22 * sk * u_key_col;
    f_color = vec4(pow(clamp(c, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
"""

_MARKER_VS = """
#version 330
uniform mat4 u_view;
uniform mat4 u_proj;
uniform float u_size;
uniform float u_lift;   // world units per pixel at unit depth, times the lift in pixels
in vec3 in_pos;
in vec3 in_col;
out vec3 v_col;
void main() {
    vec4 p = u_view * vec4(in_pos, 1.0);
    // Move the dot towards the camera by about its own radius, so that the flat sprite is not cut by the
    // skin it sits on where the skin slopes away from the view.
    p.xyz += normalize(-p.xyz) * (u_lift * -p.z);
    gl_Position = u_proj * p;
    gl_PointSize = u_size;
    v_col = in_col;
}
"""

# A lit sphere-like dot with a dark rim; its edge coverage is computed analytically (alpha over about one
# pixel), so the dots are smooth in every anti-aliasing mode.
_MARKER_FS = """
#version 330
uniform vec3 u_key_dir;
uniform float u_size;
in vec3 v_col;
out vec4 f_color;
void main() {
    vec2 d = gl_PointCoord * 2.0 - 1.0;
    float r = length(d);
    float half_px = 0.5 * u_size;
    float alpha = clamp((1.0 - r) * half_px + 0.5, 0.0, 1.0);
    if (alpha <= 0.0) discard;
    float rr = min(r, 1.0);
    vec3 n = vec3(d.x, -d.y, sqrt(1.0 - rr * rr));
    float l = 0.45 + 0.55 * max(dot(n, u_key_dir), 0.0);
    float rim = clamp((r - 0.78) * half_px + 0.5, 0.0, 1.0);
    f_color = vec4(mix(v_col * l, vec3(0.05), rim), alpha);
}
"""


# Post pass: FXAA (T. Lottes' fast approximate anti-aliasing, the compact "FXAA 3.11 console" form), on a
# full-screen triangle. On llvmpipe it costs a fraction of what 4x multisampling costs.
_POST_VS = """
#version 330
void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

_FXAA_FS = """
#version 330
uniform sampler2D u_tex;
uniform vec2 u_inv;
out vec4 f_color;
const vec3 LUMA = vec3(0.299, 0.587, 0.114);
void main() {
    vec2 uv = gl_FragCoord.xy * u_inv;
    vec3 m = texture(u_tex, uv).rgb;
    float lnw = dot(texture(u_tex, uv + vec2(-1.0, -1.0) * u_inv).rgb, LUMA);
    float lne = dot(texture(u_tex, uv + vec2( 1.0, -1.0) * u_inv).rgb, LUMA);
    float lsw = dot(texture(u_tex, uv + vec2(-1.0,  1.0) * u_inv).rgb, LUMA);
    float lse = dot(texture(u_tex, uv + vec2( 1.0,  1.0) * u_inv).rgb, LUMA);
    float lm = dot(m, LUMA);
    float lmin = min(lm, min(min(lnw, lne), min(lsw, lse)));
    float lmax = max(lm, max(max(lnw, lne), max(lsw, lse)));
    vec2 dir = vec2(-((lnw + lne) - (lsw + lse)), (lnw + lsw) - (lne + lse));
    float reduce = max((lnw + lne + lsw + lse) * (0.25 / 8.0), 1.0 / 128.0);
    float rcp = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp, vec2(-8.0), vec2(8.0)) * u_inv;
    vec3 a = 0.5 * (texture(u_tex, uv + dir * (1.0 / 3.0 - 0.5)).rgb +
                    texture(u_tex, uv + dir * (2.0 / 3.0 - 0.5)).rgb);
    vec3 b = a * 0.5 + 0.25 * (texture(u_tex, uv - dir * 0.5).rgb + texture(u_tex, uv + dir * 0.5).rgb);
    float lb = dot(b, LUMA);
    f_color = vec4((lb < lmin || lb > lmax) ? a : b, 1.0);
}
"""

_ANTIALIAS = ("fxaa", "msaa", "none")


# ----------------------------------------------------------------------------------------------- validation

def _as_float_array(x, name: str, shape_desc: str, ndim: int, last: Optional[int] = 3) -> np.ndarray:
    try:
        a = np.asarray(x)
    except Exception as exc:  # ragged lists and the like
        raise InvalidArgumentError(f"{name}: expected a numeric array of shape {shape_desc}: {exc}") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool):
        raise TypeError(f"{name}: expected a numeric array of shape {shape_desc}, got dtype {a.dtype}")
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        raise InvalidArgumentError(f"{name}: expected shape {shape_desc}, got {a.shape}")
    return check_finite(np.ascontiguousarray(a, dtype=np.float32), name)


def _check_faces(faces) -> np.ndarray:
    f = np.asarray(faces)
    if not np.issubdtype(f.dtype, np.integer):
        if f.dtype.kind == "f" and f.size and np.isfinite(f).all() and (f == np.round(f)).all():
            f = f.astype(np.int64)
        else:
            raise TypeError(f"faces: expected an integer array of shape (F, 3), got dtype {f.dtype}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InvalidArgumentError(f"faces: expected shape (F, 3) with F >= 1, got {f.shape}")
    if f.min() < 0:
        raise InvalidArgumentError(f"faces: vertex indices must be >= 0, found {int(f.min())}")
    if f.max() >= 2**31 - 1:
        raise InvalidArgumentError(f"faces: vertex index {int(f.max())} is too large")
    return np.ascontiguousarray(f, dtype=np.int32)


def _colors_uint8(colors, name: str, count: int) -> np.ndarray:
    """(count, 3) uint8 from (3,) or (count, 3) colours given as uint8 0..255 or floats 0..1."""
    c = np.asarray(colors)
    if c.dtype == object or not np.issubdtype(c.dtype, np.number):
        raise TypeError(f"{name}: expected RGB colours as numbers, got dtype {c.dtype}")
    if c.shape == (3,):
        c = np.broadcast_to(c, (count, 3))
    if c.shape != (count, 3):
        raise InvalidArgumentError(f"{name}: expected shape (3,) or ({count}, 3), got {c.shape}")
    if np.issubdtype(c.dtype, np.integer):
        if c.size and (c.min() < 0 or c.max() > 255):
            raise InvalidArgumentError(f"{name}: integer colours must be in 0..255")
        return np.ascontiguousarray(c, dtype=np.uint8)
    check_finite(c, name)
    if c.size and (c.min() < 0 or c.max() > 1):
        raise InvalidArgumentError(f"{name}: float colours must be in [0, 1] (use uint8 for 0..255)")
    return np.ascontiguousarray(np.round(c * 255.0), dtype=np.uint8)


def region_colors(regions) -> np.ndarray:
    """Marker colours ``(M, 3)`` uint8 from one region label per marker.

    A label is a region name (one of `cgp.REGIONS` gets its colour in `REGION_COLORS`; ``""`` means
    unassigned and is grey; other names get further colours in order of first appearance) or an integer
    index into `cgp.REGIONS` (indices past it get further colours, -1 is unassigned).
    """
    r = np.asarray(regions)
    if r.ndim != 1:
        raise InvalidArgumentError(f"regions: expected one label per marker, shape (M,), got {r.shape}")
    out = np.empty((r.shape[0], 3), dtype=np.uint8)
    if r.dtype.kind in "iu":
        for i, k in enumerate(r.tolist()):
            if k < 0:
                out[i] = _UNASSIGNED_COLOR
            elif k < len(REGIONS):
                out[i] = REGION_COLORS[REGIONS[k]]
            else:
                out[i] = _EXTRA_COLORS[(k - len(REGIONS)) % len(_EXTRA_COLORS)]
        return out
    if r.dtype.kind not in "US" and not (r.dtype == object and all(isinstance(s, str) for s in r.tolist())):
        raise TypeError(f"regions: expected region names (str) or indices (int), got dtype {r.dtype}")
    extra: dict = {}
    for i, s in enumerate(r.tolist()):
        s = s.decode() if isinstance(s, bytes) else s
        if s in REGION_COLORS:
            out[i] = REGION_COLORS[s]
        elif s == "":
            out[i] = _UNASSIGNED_COLOR
        else:
            out[i] = _EXTRA_COLORS[extra.setdefault(s, len(extra)) % len(_EXTRA_COLORS)]
    return out


# ------------------------------------------------------------------------------------------------- geometry

def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit length; zero for a vertex in no face or only degenerate ones)."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)                      # |fn| = 2 * area
    idx = f.ravel()
    n = np.empty_like(v)
    for c in range(3):
        n[:, c] = np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=v.shape[0])
    length = np.sqrt((n * n).sum(axis=1, keepdims=True))
    np.divide(n, length, out=n, where=length > 0)
    n[length[:, 0] == 0] = 0.0
    return n


def _look_at(eye, target, up) -> np.ndarray:
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def _perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / np.tan(np.radians(fovy_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


# ------------------------------------------------------------------------------------------------- renderer

def _import_moderngl():
    try:
        return require("moderngl", "cgp.render (headless OpenGL)")
    except MissingExtraError as e:  # a HeadlessGLError like every other reason there is no OpenGL
        raise HeadlessGLError(str(e)) from None


def _create_context(backend: str):
    moderngl = _import_moderngl()
    try:
        if backend == "egl":
            return moderngl.create_context(standalone=True, backend="egl", require=330)
        return moderngl.create_context(standalone=True, require=330)
    except Exception as exc:
        raise HeadlessGLError(
            f"no headless OpenGL 3.3 context could be created with backend {backend!r}: {exc}. On Debian "
            "install the Mesa EGL software renderer: `apt-get install libegl1 libgl1 libegl-mesa0 "
            "libgl1-mesa-dri`") from None


class Renderer:
    """Offscreen renderer of one triangle mesh (fixed faces, changing vertex positions) with marker dots.

    Parameters
    ----------
    faces : (F, 3) int array of 0-based triangle indices, counter-clockwise seen from outside.
    width, height : image size in pixels (each 16..8192).
    yaw : camera turn about the vertical axis in degrees (see the module doc), -180..180.
    fov : vertical field of view in degrees.
    antialias : ``"fxaa"`` (default: a fast post-pass, FXAA), ``"msaa"`` (4x multisampling: cleaner edges,
        about 2.5 times the cost on llvmpipe) or ``"none"``.
    marker_size : marker dot diameter in pixels; default ``height / 55``.
    margin : fraction of the half-width and half-height of the view left free around the framed points.
    backend : ``"egl"`` (headless, default) or ``"auto"`` (moderngl's platform default, e.g. GLX with a
        display).

    Raises `HeadlessGLError` when no OpenGL context can be made, ValueError subclasses on bad arguments.
    Use it from one thread at a time (the one that made it); `close` (or a ``with`` block) frees the
    context. Cost on llvmpipe (2 idle cores): about 15 ms per 640x480 frame of a 10k-vertex face with
    ``"none"``, a few ms more with ``"fxaa"``, about 2.5 times as much with ``"msaa"``.
    """

    def __init__(self, faces, width: int = 640, height: int = 480, *, yaw: float = 0.0, fov: float = 22.0,
                 antialias: str = "fxaa", marker_size: Optional[float] = None, margin: float = 0.08,
                 backend: str = "egl"):
        self._faces = _check_faces(faces)
        self._n_min = int(self._faces.max()) + 1
        used = np.unique(self._faces)
        # Framing looks at the vertices the faces use (None: all of 0 .. n_min - 1 are used).
        self._used = None if len(used) == self._n_min else used
        for name, val in (("width", width), ("height", height)):
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or not 16 <= val <= 8192:
                raise InvalidArgumentError(f"{name}: expected an integer in 16..8192, got {val!r}")
        self.width, self.height = int(width), int(height)
        self.yaw = self._check_real(yaw, "yaw", -180.0, 180.0)
        self.fov = self._check_real(fov, "fov", 1.0, 120.0)
        self.margin = self._check_real(margin, "margin", 0.0, 0.9)
        if antialias not in _ANTIALIAS:
            raise InvalidArgumentError(f"antialias: expected one of {_ANTIALIAS}, got {antialias!r}")
        if marker_size is None:
            marker_size = max(4.0, self.height / 55.0)
        self.marker_size = self._check_real(marker_size, "marker_size", 1.0, 64.0)
        if backend not in ("egl", "auto"):
            raise InvalidArgumentError(f"backend: expected 'egl' or 'auto', got {backend!r}")

        self._ctx = _create_context(backend)
        try:
            with self._ctx:
                self._setup_gl(antialias)
        except Exception:
            self._ctx.release()
            self._ctx = None
            raise
        self._view = None
        self._proj = None
        self._font = None

    @staticmethod
    def _check_real(val, name, lo, hi) -> float:
        return number(val, name, minimum=lo, maximum=hi)

    def _setup_gl(self, antialias: str) -> None:
        moderngl = _import_moderngl()
        ctx = self._ctx
        self._mesh_prog = ctx.program(vertex_shader=_MESH_VS, fragment_shader=_MESH_FS)
        self._marker_prog = ctx.program(vertex_shader=_MARKER_VS, fragment_shader=_MARKER_FS)
        key = np.array([-0.45, 0.55, 0.70]); key /= np.linalg.norm(key)
        fill = np.array([0.65, -0.10, 0.75]); fill /= np.linalg.norm(fill)
        self._mesh_prog["u_skin"].value = _SKIN
        self._mesh_prog["u_key_dir"].value = tuple(key)
        self._mesh_prog["u_key_col"].value = (0.82, 0.78, 0.72)
        self._mesh_prog["u_fill_dir"].value = tuple(fill)
        self._mesh_prog["u_fill_col"].value = (0.24, 0.28, 0.36)
        self._mesh_prog["u_ambient"].value = (0.06, 0.06, 0.07)
        self._marker_prog["u_key_dir"].value = tuple(key)
        self._marker_prog["u_size"].value = self.marker_size

        self._ibo = ctx.buffer(self._faces.tobytes())
        self._vbo = None
        self._vao = None
        self._n_alloc = 0
        self._mbo = None
        self._mvao = None
        self._m_alloc = 0

        size = (self.width, self.height)
        self.antialias = antialias
        self._fbo_ms = self._fbo_scene = self._post_vao = self._post_prog = self._scene_tex = None
        if antialias == "msaa":
            samples = min(4, ctx.max_samples)
            if samples < 2:
                raise HeadlessGLError("antialias: this OpenGL has no multisampling; use 'fxaa'")
            self._fbo_ms = ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4, samples=samples)],
                                           depth_attachment=ctx.depth_renderbuffer(size, samples=samples))
        elif antialias == "fxaa":
            self._scene_tex = ctx.texture(size, 4)
            self._scene_tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._scene_tex.repeat_x = self._scene_tex.repeat_y = False
            depth = ctx.depth_renderbuffer(size)
            self._fbo_scene = ctx.framebuffer(color_attachments=[self._scene_tex], depth_attachment=depth)
            self._post_prog = ctx.program(vertex_shader=_POST_VS, fragment_shader=_FXAA_FS)
            self._post_prog["u_tex"].value = 0
            self._post_prog["u_inv"].value = (1.0 / self.width, 1.0 / self.height)
            self._post_vao = ctx.vertex_array(self._post_prog, [])
        # With FXAA the output shares the scene's depth buffer: the mesh is smoothed by the post pass, then
        # the dots are drawn on top, depth-tested against the mesh (they smooth their own edges).
        self._fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)],
                                    depth_attachment=depth if antialias == "fxaa" else ctx.depth_renderbuffer(size))
        self._moderngl = moderngl

    # -- lifetime
    def close(self) -> None:
        """Free the OpenGL context (idempotent). The renderer cannot render afterwards."""
        ctx = getattr(self, "_ctx", None)
        if ctx is not None:
            self._ctx = None
            with ctx:   # free this context's objects while it is current, then the context
                for name in ("_vao", "_vbo", "_mvao", "_mbo", "_ibo", "_fbo_ms", "_fbo", "_fbo_scene",
                             "_scene_tex", "_post_vao", "_post_prog", "_mesh_prog", "_marker_prog"):
                    obj = getattr(self, name, None)
                    if obj is not None:
                        obj.release()
                        setattr(self, name, None)
            ctx.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    @property
    def gl_renderer(self) -> str:
        """The OpenGL renderer string, e.g. ``llvmpipe (LLVM 15.0.6, 256 bits)``."""
        self._check_open()
        with self._ctx as ctx:
            return ctx.info["GL_RENDERER"]

    def _check_open(self):
        if self._ctx is None:
            raise InvalidArgumentError("renderer: this Renderer was closed")

    # -- camera
    def frame(self, points) -> None:
        """Frame the camera on ``points``: (n, 3), or (..., 3) such as a whole sequence (F, n, 3). The view
        direction is fixed (front, turned by the yaw); the camera is moved sideways, up and back so that
        every point is in view with the margin left free and the points are centred in the binding
        direction. The camera stays until the next call (`render` frames on its first vertices when this
        was never called)."""
        self._check_open()
        p = _as_float_array(points, "points", "(..., 3)", np.ndim(points)) if np.ndim(points) >= 2 else None
        if p is None or p.size == 0:
            raise InvalidArgumentError(f"points: expected shape (..., 3) with at least one point, "
                                       f"got {np.shape(points)}")
        self._frame_arrays([p.reshape(-1, 3)])

    def _framed_part(self, v: np.ndarray) -> np.ndarray:
        """The vertices of v ((..., n, 3)) that the faces use, as (k, 3)."""
        if self._used is None:
            v = v[..., : self._n_min, :]
        else:
            v = v[..., self._used, :]
        return v.reshape(-1, 3)

    def _frame_arrays(self, arrays) -> None:
        """`frame` on the union of validated (k, 3) float arrays, in chunks (no copy of a whole sequence)."""
        lo = np.min([arr.min(axis=0) for arr in arrays], axis=0).astype(np.float64)
        hi = np.max([arr.max(axis=0) for arr in arrays], axis=0).astype(np.float64)
        center = 0.5 * (lo + hi)
        extent = float(np.linalg.norm(0.5 * (hi - lo)))
        if extent == 0.0:                       # a single point: look at it from a unit box around it
            arrays = [np.array([lo - 1.0, lo + 1.0])]
            extent = float(np.sqrt(3.0))
        yaw = np.radians(self.yaw)
        # Camera basis: view direction -direction, +y up, turned about +y by the yaw.
        direction = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
        right = np.array([np.cos(yaw), 0.0, -np.sin(yaw)])
        up = np.array([0.0, 1.0, 0.0])
        t_y = np.tan(np.radians(self.fov) / 2.0) * (1.0 - self.margin)
        t_x = t_y * self.width / self.height
        # Eye at center + a right + b up + dist direction. A point (x, y, z in that basis, relative to the
        # centre) is in view when |x - a| <= (dist - z) t_x and |y - b| <= (dist - z) t_y. For x:
        # dist >= u+ - a / t_x and dist >= u- + a / t_x with u+- = max(z +- x / t_x); the smallest dist has
        # a / t_x = (u+ - u-) / 2, which also centres the points in x.
        basis = np.stack([right, up, direction], axis=1)
        m = np.full(6, -np.inf)                 # max of z + x/t_x, z - x/t_x, z + y/t_y, z - y/t_y, z, -z
        for arr in arrays:
            for start in range(0, len(arr), 500_000):
                x, y, z = ((arr[start:start + 500_000] - center) @ basis).T
                m = np.maximum(m, [np.max(z + x / t_x), np.max(z - x / t_x), np.max(z + y / t_y),
                                   np.max(z - y / t_y), z.max(), -z.min()])
        up_x, um_x, up_y, um_y, z_max, z_min = m[0], m[1], m[2], m[3], m[4], -m[5]
        a, b = t_x * (up_x - um_x) / 2.0, t_y * (up_y - um_y) / 2.0
        dist = float(max((up_x + um_x) / 2.0, (up_y + um_y) / 2.0))
        dist = max(dist, z_max + 0.05 * extent)     # keep the camera in front of every point
        target = center + a * right + b * up
        eye = target + direction * dist
        self._view = _look_at(eye, target, up)
        d_min, d_max = dist - z_max, dist - z_min
        near = max(d_min - 0.5 * extent, 0.05 * d_min)
        far = d_max + 0.5 * extent
        self._proj = _perspective(self.fov, self.width / self.height, near, far)
        # Lift = the dot's diameter in world units at its depth (covers slopes up to ~60 degrees).
        self._lift = self.marker_size * 2.0 * np.tan(np.radians(self.fov) / 2.0) / self.height
        with self._ctx:
            for prog in (self._mesh_prog, self._marker_prog):
                prog["u_view"].write(self._view.T.astype(np.float32).tobytes())
                prog["u_proj"].write(self._proj.T.astype(np.float32).tobytes())
            self._marker_prog["u_lift"].value = self._lift

    def project(self, points) -> np.ndarray:
        """Pixel coordinates ``(n, 2)`` (x right, y down, as image column and row) of 3-D points under the
        current camera (the camera must have been framed by `frame` or a first `render`)."""
        self._check_open()
        if self._view is None:
            raise InvalidArgumentError("renderer: the camera is not framed yet; call frame() or render()")
        p = _as_float_array(points, "points", "(n, 3)", 2).astype(np.float64)
        h = np.c_[p, np.ones(len(p))] @ (self._proj @ self._view).T
        ndc = h[:, :2] / h[:, 3:4]
        return np.c_[(ndc[:, 0] + 1.0) * 0.5 * self.width, (1.0 - ndc[:, 1]) * 0.5 * self.height]

    # -- drawing
    def render(self, vertices, markers=None, marker_colors=None, label: Optional[str] = None) -> np.ndarray:
        """Render one frame and return it as ``(height, width, 3)`` uint8 RGB (row 0 at the top).

        The first call frames the camera on these vertices if `frame` was not called; later calls keep it.

        vertices : (n, 3) vertex positions, n > max(faces); finite.
        markers : optional (M, 3) marker positions, drawn as dots.
        marker_colors : optional (3,) or (M, 3) RGB, uint8 0..255 or float 0..1 (default red); see
            `region_colors` to colour by region.
        label : optional text drawn at the top left.
        """
        self._check_open()
        v = _as_float_array(vertices, "vertices", f"(n, 3) with n >= {self._n_min}", 2)
        if v.shape[0] < self._n_min:
            raise InvalidArgumentError(
                f"vertices: expected shape (n, 3) with n >= {self._n_min} (faces index vertex "
                f"{self._n_min - 1}), got {v.shape}")
        m = None
        if markers is not None:
            m = _as_float_array(markers, "markers", "(M, 3)", 2)
        if marker_colors is not None and m is None:
            raise InvalidArgumentError("marker_colors: given without markers")
        cols = None
        if m is not None and len(m):
            cols = _colors_uint8(_DEFAULT_MARKER_COLOR if marker_colors is None else marker_colors,
                                 "marker_colors", len(m))
        if label is not None and not isinstance(label, str):
            raise TypeError(f"label: expected str or None, got {type(label).__name__}")

        if self._view is None:
            self._frame_arrays([self._framed_part(v)])
        normals = _vertex_normals(v, self._faces)
        mg = self._moderngl
        # Make this renderer's context current for the GL calls (another Renderer may be current).
        with self._ctx as ctx:
            self._upload_mesh(v, normals)
            if cols is not None:
                self._upload_markers(m, cols)
            target = next(fb for fb in (self._fbo_ms, self._fbo_scene, self._fbo) if fb is not None)
            target.use()
            ctx.enable_only(mg.DEPTH_TEST)
            target.clear(*_BACKGROUND, 1.0, depth=1.0)
            self._vao.render(mg.TRIANGLES)
            if self._fbo_scene is not None:        # FXAA the mesh into the output, keep the mesh's depth
                self._fbo.use()
                ctx.enable_only(mg.NOTHING)
                self._scene_tex.use(0)
                self._post_vao.render(mg.TRIANGLES, vertices=3)
            if cols is not None:
                ctx.enable_only(mg.DEPTH_TEST | mg.PROGRAM_POINT_SIZE | mg.BLEND)
                ctx.blend_func = mg.SRC_ALPHA, mg.ONE_MINUS_SRC_ALPHA
                self._mvao.render(mg.POINTS, vertices=len(m))
            if self._fbo_ms is not None:
                ctx.copy_framebuffer(self._fbo, self._fbo_ms)
            raw = self._fbo.read(components=3, alignment=1)
        img = np.frombuffer(raw, dtype=np.uint8).reshape(self.height, self.width, 3)[::-1].copy()
        if label:
            self._draw_text(img, [(label, (0.5, 0.4), "la")])
        return img

    def _upload_mesh(self, v: np.ndarray, normals: np.ndarray) -> None:
        n = v.shape[0]
        data = np.empty((n, 6), dtype=np.float32)
        data[:, :3] = v
        data[:, 3:] = normals
        if n != self._n_alloc:
            if self._vao is not None:
                self._vao.release()
                self._vbo.release()
            self._vbo = self._ctx.buffer(reserve=data.nbytes)
            self._vao = self._ctx.vertex_array(self._mesh_prog, [(self._vbo, "3f 3f", "in_pos", "in_nrm")],
                                               index_buffer=self._ibo, index_element_size=4)
            self._n_alloc = n
        self._vbo.write(data.tobytes())

    def _upload_markers(self, m: np.ndarray, cols: np.ndarray) -> None:
        data = np.empty((len(m), 6), dtype=np.float32)
        data[:, :3] = m
        data[:, 3:] = cols / np.float32(255.0)
        if len(m) > self._m_alloc:
            if self._mvao is not None:
                self._mvao.release()
                self._mbo.release()
            self._mbo = self._ctx.buffer(reserve=data.nbytes)
            self._mvao = self._ctx.vertex_array(self._marker_prog, [(self._mbo, "3f 3f", "in_pos", "in_col")])
            self._m_alloc = len(m)
        self._mbo.write(data.tobytes())

    def _draw_text(self, img: np.ndarray, items) -> None:
        """Draw text items ``(text, (x, y) in units of the line height, PIL anchor[, x offset in px])`` onto
        img in place, in one Pillow pass. Negative x or y count from the right or bottom edge."""
        from PIL import Image, ImageDraw

        font = self._get_font()
        pil = Image.fromarray(img)
        draw = ImageDraw.Draw(pil)
        size = self._font_size
        h, w = img.shape[:2]
        for text, (x, y), anchor, *offset in items:
            px = (x * size if x >= 0 else w + x * size) + (offset[0] if offset else 0)
            py = y * size if y >= 0 else h + y * size
            draw.text((px, py), text, font=font, anchor=anchor, fill=(245, 245, 245),
                      stroke_width=max(1, size // 9), stroke_fill=(0, 0, 0))
        img[...] = np.asarray(pil)

    def _get_font(self):
        if self._font is None:
            require("PIL", "cgp.render (drawing text)")
            from PIL import ImageFont
            self._font_size = max(10, int(round(self.height / 24)))
            try:
                self._font = ImageFont.load_default(size=self._font_size)   # Pillow >= 10.1, FreeType
            except TypeError:
                self._font = ImageFont.load_default()
        return self._font


# ------------------------------------------------------------------------------------------------ utilities

def side_by_side(a, b) -> np.ndarray:
    """Join two images of the same height left to right: ``(H, Wa, 3)`` and ``(H, Wb, 3)`` uint8 give
    ``(H, Wa + Wb, 3)`` uint8."""
    arrays = []
    for name, x in (("a", a), ("b", b)):
        x = np.asarray(x)
        if x.ndim != 3 or x.shape[2] != 3:
            raise InvalidArgumentError(f"{name}: expected an image of shape (H, W, 3), got {x.shape}")
        if x.dtype != np.uint8:
            raise TypeError(f"{name}: expected dtype uint8, got {x.dtype}")
        arrays.append(x)
    if arrays[0].shape[0] != arrays[1].shape[0]:
        raise InvalidArgumentError(f"b: height {arrays[1].shape[0]} differs from a's height {arrays[0].shape[0]}")
    return np.concatenate(arrays, axis=1)


_DEFAULT_LABELS = ("original", "edited")


def _png_paths(out: str, count: int):
    p = pathlib.Path(out)
    if out.endswith(("/", os.sep)) or p.is_dir():
        return [str(p / f"frame_{i:05d}.png") for i in range(count)]
    if not out.lower().endswith(".png"):
        raise InvalidArgumentError(f"out: expected a .mp4 file, a .png name or pattern, or a directory, "
                                   f"got {out!r}")
    if re.search(r"%0?\d*d", p.name):
        try:
            names = [p.name % i for i in range(count)]
        except (TypeError, ValueError) as exc:
            raise InvalidArgumentError(f"out: bad frame-number pattern in {out!r}: {exc}") from None
        return [str(p.with_name(nm)) for nm in names]
    if "{" in p.name:
        try:
            names = [p.name.format(i) for i in range(count)]
        except (IndexError, KeyError, ValueError) as exc:
            raise InvalidArgumentError(f"out: bad frame-number pattern in {out!r}: {exc}") from None
        return [str(p.with_name(nm)) for nm in names]
    return [str(p.with_name(f"{p.stem}_{i:05d}.png")) for i in range(count)]


def _sequence(x, name: str, shape_desc: str, n_frames: Optional[int], n_points: Optional[int]):
    a = _as_float_array(x, name, shape_desc, 3)
    if n_frames is not None and a.shape[0] != n_frames:
        raise InvalidArgumentError(f"{name}: expected {n_frames} frames, shape {shape_desc}, got {a.shape}")
    if n_points is not None and a.shape[1] != n_points:
        raise InvalidArgumentError(f"{name}: expected {n_points} points per frame, shape {shape_desc}, "
                                   f"got {a.shape}")
    return a


def render_frames(V, faces, markers=None, compare: Optional[Tuple] = None, regions=None,
                  labels: Optional[_Seq[str]] = _DEFAULT_LABELS, fps: float = 30, out: str = "x.mp4",
                  progress: Optional[Callable[[int, int], object]] = None, *, width: int = 640,
                  height: int = 480, yaw: float = 0.0, antialias: str = "fxaa",
                  renderer: Optional[Renderer] = None, quality: float = 7) -> list:
    """Render a mesh sequence (optionally next to a second one) to an MP4 file or a PNG sequence.

    V : (F, n, 3) vertex positions per frame; faces : (T, 3) triangles.
    markers : optional (F, M, 3) marker positions per frame.
    compare : optional ``(V2, markers2)``, the edited sequence (V2 (F, n, 3), markers2 (F, M, 3) or None),
        drawn to the right of V; each panel is ``width x height``, so the video is ``2 width x height``.
    regions : optional (M,) region label per marker (names or indices, see `region_colors`).
    labels : panel captions (the first for V, the second for compare), or None for none. With no
        ``compare`` a caption is drawn only when ``labels`` is given explicitly.
    fps : frame rate of the video and of the time in the frame counter.
    out : ``"name.mp4"`` (H.264, yuv420p, through the ffmpeg of imageio-ffmpeg); or PNG frames: a
        directory (``frame_00000.png`` ...), a pattern (``"dir/f_%04d.png"`` or ``"dir/f_{:04d}.png"``) or
        ``"dir/name.png"`` (written as ``name_00000.png`` ...). Parent directories must exist. Every file is
        written to a temporary name and renamed at the end, so a failed run leaves existing files alone.
    progress : optional ``callable(done, total)`` after each frame; returning ``False`` stops the run with
        `cgp.errors.CancelledError` (nothing is written then).
    width, height, yaw, antialias : per-panel size, camera yaw and anti-aliasing (see `Renderer`); MP4
        needs an even total size.
    renderer : optional `Renderer` to reuse (its faces must be these; its size, yaw and antialias apply;
        it is reframed on these sequences).
    quality : MP4 quality 1..10 (imageio-ffmpeg's scale).

    Every frame shows a counter ``frame i/F  t s`` at the bottom left. The camera is framed once on all
    frames of both sequences (see `Renderer.frame`). Returns the list of files written.
    """
    v = _sequence(V, "V", "(F, n, 3)", None, None)
    n_frames, n = v.shape[0], v.shape[1]
    if n_frames == 0:
        raise InvalidArgumentError("V: expected at least one frame, got shape (0, ...)")
    f = _check_faces(faces)
    if int(f.max()) >= n:
        raise InvalidArgumentError(f"faces: index {int(f.max())} is out of range for V with {n} vertices")
    mk = None if markers is None else _sequence(markers, "markers", "(F, M, 3)", n_frames, None)
    v2 = mk2 = None
    if compare is not None:
        if not isinstance(compare, (tuple, list)) or len(compare) != 2:
            raise InvalidArgumentError("compare: expected a pair (V2, markers2) with markers2 possibly None")
        v2 = _sequence(compare[0], "compare[0] (V2)", f"({n_frames}, {n}, 3)", n_frames, n)
        if compare[1] is not None:
            mk2 = _sequence(compare[1], "compare[1] (markers2)", "(F, M, 3)", n_frames, None)
    n_markers = {a.shape[1] for a in (mk, mk2) if a is not None}
    if len(n_markers) > 1:
        raise InvalidArgumentError(f"compare[1] (markers2): has {mk2.shape[1]} markers per frame, markers "
                                   f"has {mk.shape[1]}")
    colors = None
    if regions is not None:
        if not n_markers:
            raise InvalidArgumentError("regions: given without markers")
        colors = region_colors(regions)
        if len(colors) != next(iter(n_markers)):
            raise InvalidArgumentError(f"regions: expected one label per marker ({next(iter(n_markers))}), "
                                       f"got {len(colors)}")
    labels_defaulted = labels is _DEFAULT_LABELS
    cap1 = cap2 = None
    if labels is not None:
        if isinstance(labels, str) or not isinstance(labels, (tuple, list)) or \
                not all(isinstance(s, str) for s in labels):
            raise TypeError("labels: expected a sequence of str (or None)")
        labels = list(labels)
        if len(labels) < (2 if compare is not None else 1):
            raise InvalidArgumentError(f"labels: expected {2 if compare is not None else 1} captions, "
                                       f"got {len(labels)}")
        if compare is not None:
            cap1, cap2 = labels[0], labels[1]
        elif not labels_defaulted:
            cap1 = labels[0]
    fps = Renderer._check_real(fps, "fps", 1e-3, 1e4)
    quality = Renderer._check_real(quality, "quality", 1.0, 10.0)
    if progress is not None and not callable(progress):
        raise TypeError(f"progress: expected a callable(done, total) or None, got {type(progress).__name__}")
    if isinstance(out, pathlib.PurePath):
        out = str(out)
    if not isinstance(out, str) or not out:
        raise TypeError(f"out: expected a path (str), got {type(out).__name__}")
    is_mp4 = out.lower().endswith(".mp4")
    png_paths = None if is_mp4 else _png_paths(out, n_frames)
    parent = os.path.dirname(out if is_mp4 else png_paths[0]) or "."
    if not os.path.isdir(parent):
        raise InvalidArgumentError(f"out: directory {parent!r} does not exist")
    if is_mp4 and os.path.isdir(out):  # before rendering every frame, not at the final rename
        raise InvalidArgumentError(f"out: {out!r} is a folder, not a .mp4 file")

    require("PIL", "cgp.render.render_frames")
    from PIL import Image
    if is_mp4:
        imageio_ffmpeg = require("imageio_ffmpeg", "rendering .mp4")

    own = renderer is None
    if not own:
        if not isinstance(renderer, Renderer):
            raise TypeError("renderer: expected a cgp.render.Renderer")
        renderer._check_open()
        if renderer._faces.shape != f.shape or not np.array_equal(renderer._faces, f):
            raise InvalidArgumentError("renderer: was made for other faces")
        width, height = renderer.width, renderer.height
    total_w = width * (2 if compare is not None else 1)
    if is_mp4 and isinstance(width, int) and isinstance(height, int) and (total_w % 2 or height % 2):
        raise InvalidArgumentError(f"width/height: MP4 (yuv420p) needs an even frame size, got "
                                   f"{total_w}x{height}")
    r = Renderer(f, width, height, yaw=yaw, antialias=antialias) if own else renderer

    writer = tmp_mp4 = None
    written_tmp = []
    try:
        r._frame_arrays([r._framed_part(v)] + ([] if v2 is None else [r._framed_part(v2)]))
        if is_mp4:
            fd, tmp_mp4 = tempfile.mkstemp(prefix=".tmp-", suffix=".mp4", dir=parent)
            os.close(fd)
            writer = imageio_ffmpeg.write_frames(tmp_mp4, (total_w, r.height), fps=fps, quality=quality,
                                                 macro_block_size=1, ffmpeg_log_level="error",
                                                 output_params=["-preset", "veryfast"])
            writer.send(None)
        digits = len(str(n_frames))
        for i in range(n_frames):
            img = r.render(v[i], None if mk is None else mk[i], colors if mk is not None else None)
            if compare is not None:
                img2 = r.render(v2[i], None if mk2 is None else mk2[i], colors if mk2 is not None else None)
                img = side_by_side(img, img2)
            # all text in one pass: the captions, then the counter
            texts = [(f"frame {i + 1:>{digits}d}/{n_frames}  {i / fps:6.2f} s", (0.5, -0.4), "ld")]
            if cap1:
                texts.append((cap1, (0.5, 0.4), "la"))
            if cap2:
                texts.append((cap2, (0.5, 0.4), "la", r.width))
            r._draw_text(img, texts)
            if is_mp4:
                writer.send(np.ascontiguousarray(img))
            else:
                d = os.path.dirname(png_paths[i]) or "."
                fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=d)
                os.close(fd)
                written_tmp.append(tmp)
                Image.fromarray(img).save(tmp, format="PNG", compress_level=1)
            if progress is not None and progress(i + 1, n_frames) is False:
                raise CancelledError(f"progress: stopped the rendering after frame {i + 1} of {n_frames}")
        if is_mp4:
            writer.close()
            writer = None
            check_written(tmp_mp4, out, verify_mp4)
            try:
                publish(tmp_mp4, out)
            except OSError as e:  # name the output, not the temporary file
                raise FileError(f"{out}: cannot write: {e.strerror or e}") from None
            tmp_mp4 = None
            return [out]
        for tmp, path in zip(written_tmp, png_paths):
            check_written(tmp, path, verify_png)
        for tmp, path in zip(written_tmp, png_paths):
            try:
                publish(tmp, path)
            except OSError as e:
                raise FileError(f"{path}: cannot write: {e.strerror or e}") from None
        written_tmp = []
        return list(png_paths)
    finally:
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass
        if tmp_mp4 is not None and os.path.exists(tmp_mp4):
            os.unlink(tmp_mp4)
        for tmp in written_tmp:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if own:
            r.close()
