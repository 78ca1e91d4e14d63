"""Live follow: the face of a marker take follows its empties through cgp's thin-shell deformer; an edited
frame (empties moved off the take, or a rig take's shape keys changed there) is marked on the timeline.

A depsgraph handler (an empty moved, e.g. grabbed with G) and a frame handler (the playhead moved) put the
face's mesh where cgp's thin-shell deformer with every marker a handle (EditSession's marker deformer: the
same mesh, handles and default stiffness) puts it for the empties' current positions; a frame whose empties
were moved off the take is marked on the timeline ("cgp edit"). The deformer is made once per take (its basis
is precomputed: one small product per update) and kept in a small cache keyed by the take file. It runs on one
thread: an update is ~0.1 ms of work, and an OpenMP team on a busy machine (Blender's own threads, other
processes) made it 16 ms median (bench/results/polyglot-2core/bench_blender-*.txt); results do not depend on
the thread count.
"""

from __future__ import annotations

import time

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import scene as sc

_deformers: dict = {}
_busy = [False]       # a handler's own mesh write must not re-enter it
last_timing = {}      # seconds of the last follow update (read by the benchmark)


def deformer_for(take: sc.FaceTake):
    key = (take.obj.get(sc.PROP_TAKE), take.sequence.n_markers)
    d = _deformers.get(key)
    if d is None:
        if len(_deformers) >= 4:
            _deformers.clear()
        import cgp
        seq = take.sequence
        d = _deformers[key] = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices, threads=1)
    return d


def empties_positions(take: sc.FaceTake) -> np.ndarray:
    """The empties' current positions (M, 3) in the face's (the take's) coordinates."""
    out = np.empty((len(take.empties), 3))
    for m, e in enumerate(take.empties):
        out[m] = e.location
    return out


def follow(obj, scene=None) -> bool:
    """Deform the face of marker take `obj` to its empties; mark the frame when it differs from the take.
    False when `obj` is not a marker take with a mesh (or its take cannot be read)."""
    try:
        take = sc.FaceTake(obj)
    except (sc.TakeError, OSError, ValueError):
        return False
    if take.kind != "markers" or obj.type != 'MESH' or not take.sequence.has_mesh:
        return False
    cache = obj.modifiers.get(sc.MESH_CACHE)
    if cache is not None and cache.show_viewport:  # the result's meshes are shown (Show take hides them)
        return False
    t0 = time.perf_counter()
    H = empties_positions(take)
    V = np.empty((take.sequence.rest_vertices.shape[0], 3), dtype=np.float32)  # Blender's vertex precision
    deformer_for(take).deform(H, out=V)
    t1 = time.perf_counter()
    _busy[0] = True
    try:
        obj.data.vertices.foreach_set("co", V.ravel())
        obj.data.update()
        if scene is not None:
            _mark_frame(scene, take, H)
    finally:
        _busy[0] = False
    last_timing.update(deform=t1 - t0, total=time.perf_counter() - t0)
    return True


def _mark_frame(scene, take: sc.FaceTake, H: np.ndarray):
    f = scene.frame_current - take.frame_start
    if not 0 <= f < take.n_frames:
        return
    if np.linalg.norm(H - take.sequence.markers[f], axis=1).max() > sc.marker_tolerance(take.sequence.markers):
        frame = scene.frame_current
        if not any(tm.name == sc.EDIT_MARKER and tm.frame == frame for tm in scene.timeline_markers):
            scene.timeline_markers.new(sc.EDIT_MARKER, frame=frame)


def mark_shape_edit(obj, scene) -> bool:
    """Mark the current frame on the timeline when the rig take's shape-key values there differ from the take
    (a slider moved or keyed). False when `obj` is not a rig take."""
    try:
        take = sc.FaceTake(obj)
    except (sc.TakeError, OSError, ValueError):
        return False
    if take.kind != "rig":
        return False
    f = scene.frame_current - take.frame_start
    if not 0 <= f < take.n_frames:
        return True
    blocks = obj.data.shape_keys.key_blocks
    values = np.array([blocks[n].value for n in take.rig.names])
    if np.abs(values - take.sequence.weights[f]).max() > sc.WEIGHT_TOLERANCE:
        frame = scene.frame_current
        if not any(tm.name == sc.EDIT_MARKER and tm.frame == frame for tm in scene.timeline_markers):
            _busy[0] = True
            try:
                scene.timeline_markers.new(sc.EDIT_MARKER, frame=frame)
            finally:
                _busy[0] = False
    return True


def _faces_of_updates(depsgraph):
    """(faces whose marker empties moved, faces whose shape keys changed) of a depsgraph update."""
    moved, keyed = set(), set()
    for u in depsgraph.updates:
        original = u.id.original
        if isinstance(original, bpy.types.Object):
            if u.is_updated_transform and original.get(sc.PROP_MARKER) and original.parent is not None:
                moved.add(original.parent.name)
        elif isinstance(original, bpy.types.Key) and original.user is not None:
            keyed.update(ob.name for ob in bpy.data.objects
                         if ob.data == original.user and ob.get(sc.PROP_KIND) == "rig")
    return moved, keyed


@persistent
def on_depsgraph_update(scene, depsgraph):
    if _busy[0]:
        return
    moved, keyed = _faces_of_updates(depsgraph)
    for name in moved:
        obj = bpy.data.objects.get(name)
        if obj is not None:
            follow(obj, scene)
    for name in keyed:
        obj = bpy.data.objects.get(name)
        if obj is not None:
            mark_shape_edit(obj, scene)


@persistent
def on_frame_change(scene, depsgraph=None):
    if _busy[0]:
        return
    for obj in scene.objects:
        if obj.get(sc.PROP_KIND) == "markers":
            follow(obj, None)


def register():
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)
    if on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(on_frame_change)


def unregister():
    for handlers, fn in ((bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
                         (bpy.app.handlers.frame_change_post, on_frame_change)):
        while fn in handlers:
            handlers.remove(fn)
    _deformers.clear()
