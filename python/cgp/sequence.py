"""A facial animation: markers over time, their layout and, optionally, the face mesh they sit on."""

from __future__ import annotations

import copy

import numpy as np

from ._arrays import check_finite, check_magnitude, faces_array, float_array, positive_number
from .errors import InvalidArgumentError
from .layout import MarkerLayout
from .units import canonical_unit, unit_factor


def _float_array(value, name: str, ndim: int) -> np.ndarray:
    """Finite, and small enough that squared distances stay finite (check_magnitude: the GP, the solver and
    the region model square coordinates; a take of 1e160 would overflow them to Inf)."""
    return check_magnitude(check_finite(float_array(value, name, ndim), name), name)


class Sequence:
    """Markers (F, M, 3) in the order of `layout`, sampled at `fps`.

    Parameters
    ----------
    markers : array (F, M, 3)
    layout : MarkerLayout with M markers
    fps : frame rate, > 0
    mesh : optional; either (V, faces) with V (n, 3) a rest mesh, or (V, faces) with V (F, n, 3) a mesh
        sequence (one mesh per frame); faces (m, 3) integer triangles.
    marker_vertices : optional (M,) mesh vertex of each marker; required with a mesh.
    neutral : index of the neutral (rest) frame, used to express motion relative to the face at rest.
    units : length unit of markers and mesh: "m", "cm", "mm", "in", "ft" or "dm" (spelled-out names accepted,
        anything else refused), kept by the file formats; default "mm". Results do not depend on it; it
        converts where two units meet (`to_units`, a style applied to a take in another unit, glTF's metres).
    """

    def __init__(self, markers, layout: MarkerLayout, fps: float, mesh=None, marker_vertices=None,
                 neutral: int = 0, units: str = "mm"):
        if not isinstance(layout, MarkerLayout):
            raise TypeError("layout must be a cgp.MarkerLayout")
        m = _float_array(markers, "markers", 3)
        if m.shape[0] < 1 or m.shape[2] != 3:
            raise InvalidArgumentError(f"markers must have shape (F >= 1, M, 3), got {m.shape}")
        if m.shape[1] != len(layout):
            raise InvalidArgumentError(
                f"markers has {m.shape[1]} markers per frame but the layout has {len(layout)}")
        fps = positive_number(fps, "fps")
        if isinstance(neutral, bool) or not isinstance(neutral, (int, np.integer)):
            raise TypeError("neutral must be a frame index")
        if not 0 <= int(neutral) < m.shape[0]:
            raise InvalidArgumentError(f"neutral = {neutral} is outside the {m.shape[0]} frames")
        units = canonical_unit(units)
        self.markers = m
        self.layout = layout
        self.units = units
        self.fps = fps
        self.neutral = int(neutral)
        self.rig = None      # the cgp.Rig of a sequence made from a weight track (Rig.sequence), else None
        self.weights = None  # that track's weights (F, K), in rig.names order
        self.take = None     # a Live Link CSV's text (formats.LiveLinkTake), to write edited weights over it
        self.timecode = None  # that CSV's (start seconds, timecode rate), for a new CSV (formats.save_weights)
        self.mapping = None  # the channel -> shape mapping it was read with
        self.weights_path = None  # the weight-track file (Live Link .csv, weights .npz) it was read from
        self.mesh_vertices = None
        self.faces = None
        self.marker_vertices = None
        if mesh is not None:
            if not isinstance(mesh, (tuple, list)) or len(mesh) != 2:
                raise TypeError("mesh must be a pair (vertices, faces)")
            verts = float_array(mesh[0], "mesh vertices")  # TypeError for text, not numpy's ValueError
            if verts.ndim == 2:
                verts = _float_array(verts, "mesh vertices", 2)
            elif verts.ndim == 3:
                verts = _float_array(verts, "mesh vertices", 3)
                if verts.shape[0] != m.shape[0]:
                    raise InvalidArgumentError(
                        f"a mesh sequence needs one mesh per frame: {verts.shape[0]} meshes, {m.shape[0]} frames")
            else:
                raise InvalidArgumentError(f"mesh vertices must be (n, 3) or (F, n, 3), got {verts.shape}")
            if verts.shape[-1] != 3:
                raise InvalidArgumentError(f"mesh vertices must have 3 coordinates, got shape {verts.shape}")
            n = verts.shape[-2]
            faces = faces_array(mesh[1], "mesh faces", n, min_rows=0)
            if marker_vertices is None:
                raise InvalidArgumentError("marker_vertices (the mesh vertex of each marker) is required with a mesh")
            mv = np.asarray(marker_vertices)
            if mv.shape != (len(layout),) or not np.issubdtype(mv.dtype, np.integer):
                raise InvalidArgumentError(f"marker_vertices must be {len(layout)} integer vertex indices, "
                                           f"got {mv.dtype} {mv.shape}")
            if mv.min() < 0 or mv.max() >= n:
                raise InvalidArgumentError(f"marker_vertices index vertices outside [0, {n})")
            self.mesh_vertices = verts
            self.faces = faces.copy()  # not the caller's array
            self.marker_vertices = mv.astype(np.int64)
        elif marker_vertices is not None:
            raise InvalidArgumentError("marker_vertices given without a mesh")

    @property
    def n_frames(self) -> int:
        return self.markers.shape[0]

    @property
    def n_markers(self) -> int:
        return self.markers.shape[1]

    @property
    def has_mesh(self) -> bool:
        return self.mesh_vertices is not None

    @property
    def is_mesh_sequence(self) -> bool:
        """True when the mesh is given per frame (F, n, 3) rather than as one rest mesh."""
        return self.has_mesh and self.mesh_vertices.ndim == 3

    @property
    def rest_vertices(self) -> np.ndarray | None:
        """The rest mesh: the mesh itself, or the neutral frame's mesh of a mesh sequence."""
        if not self.has_mesh:
            return None
        return self.mesh_vertices[self.neutral] if self.is_mesh_sequence else self.mesh_vertices

    @property
    def mesh(self):
        return None if not self.has_mesh else (self.mesh_vertices, self.faces)

    def __len__(self) -> int:
        return self.n_frames

    def to_units(self, units: str) -> "Sequence":
        """The same sequence with markers and mesh expressed in `units` (a new Sequence; self if already in
        them), a rig take's rig (seq.rig) too; everything else (layout, fps, faces, neutral, weights) is kept."""
        units = canonical_unit(units)
        if units == self.units:
            return self
        f = unit_factor(self.units, units)
        out = copy.copy(self)
        out.markers = self.markers * f
        if self.mesh_vertices is not None:
            out.mesh_vertices = self.mesh_vertices * f
        out.units = units
        rig = getattr(self, "rig", None)
        if rig is not None:  # a rig take's rig follows: its markers and the rig's shapes stay in one unit
            out.rig = type(rig)(rig.neutral * f, rig.faces, rig.names, rig.deltas * f,  # cgp.Rig (imports this)
                                marker_vertices=rig.marker_vertices, layout=rig.layout, units=units)
        return out

    def save(self, path, weights: bool | None = None, **options) -> None:
        """Write to `path`, the format chosen by its extension (see cgp.formats.save_sequence).

        A sequence read from a weight track with ``rig=`` (a Live Link Face CSV or a weights .npz) writes its
        weights, as `cgp convert --rig` does: ``.csv`` a Live Link Face CSV (over the take it was read from:
        its timecode, BlendShapeCount and head and eye columns kept), ``.npz`` a weight track, ``.glb`` the
        rig's own morph targets. ``weights=False`` writes the markers (and mesh) formats instead (a marker
        CSV, a native sequence .npz, a mesh animation .glb); ``weights=True`` writes weights of any sequence
        with a rig (e.g. the built-in sample's)."""
        from .formats import save_sequence
        save_sequence(self, path, weights=weights, **options)

    def __repr__(self) -> str:
        mesh = ""
        if self.has_mesh:
            mesh = f", mesh {self.mesh_vertices.shape[-2]} vertices" + (" per frame" if self.is_mesh_sequence else "")
        return f"Sequence({self.n_frames} frames x {self.n_markers} markers at {self.fps:g} fps{mesh})"
