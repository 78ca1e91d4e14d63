"""The Blender side of a take: build the face from a cgp take, read the animator's edits back, write results.

A face object imported by `build_*` carries custom properties naming its take (the file it came from, the rig
file of a rig take, the Blender frame of take frame 0); `FaceTake` reads them back and loads the take with
`cgp.load_sequence` (cached per file and modification time), so everything numeric is cgp's. This module only
moves arrays between cgp and Blender data (mesh vertices, shape keys, F-curves, empties, timeline markers).

Frames: take frame i is Blender frame ``frame_start + i``. Lengths: the mesh, the shape keys and the empties
hold the take's own coordinates (its unit); the face object's scale converts that unit to Blender's metres,
so what cgp computes is written back without conversion.
"""

from __future__ import annotations

import os

import bpy
import numpy as np

import cgp
from cgp.errors import FileFormatError
from cgp.formats import atomic_open

PROP_KIND = "cgp_kind"            # "rig" (shape-key animation) or "markers" (marker empties)
PROP_TAKE = "cgp_take"            # absolute path of the take file
PROP_RIG = "cgp_rig"              # absolute path of the rig file (rig takes)
PROP_START = "cgp_frame_start"    # the Blender frame of take frame 0
PROP_FPS = "cgp_fps"              # the frame rate given at import (0: the file's own)
PROP_TAKE_ACTION = "cgp_take_action"  # the action holding the take and the animator's edits
PROP_MARKER = "cgp_marker"        # on an empty: its marker name
PROP_SLOT = "cgp_slot"            # on an empty: its slot in the take action (kept when the empty is renamed)
PROP_CONFIDENCE = "cgp_confidence"
EDIT_MARKER = "cgp edit"          # timeline markers of the edited frames
KEY_MARKER = "cgp key"            # timeline markers of recommended key frames
_SLOT_PREFIX = {"KEY": "KE", "OBJECT": "OB"}

# Edit detection tolerances. Keyframe values are float32 in Blender: a weight (unit-free) that differs from
# the take by more than this is an edit; a marker that moved by more than this share of the face size (or
# than float32 rounding of the take's coordinates, for a face far from the origin) is one.
WEIGHT_TOLERANCE = 1e-6
MARKER_TOLERANCE = 1e-5


class TakeError(ValueError):
    """A take, object or edit the add-on cannot use; the message is one line for self.report."""


# ---------------------------------------------------------------------------------------------- the take

_sequence_cache: dict = {}


def _cached(key, load):
    """One cached value per file set (paths and modification times): a re-imported file is read again."""
    hit = _sequence_cache.get(key)
    if hit is None:
        if len(_sequence_cache) >= 8:
            _sequence_cache.clear()
        hit = _sequence_cache[key] = load()
    return hit


def _stamp(path: str):
    try:
        return (path, os.stat(path).st_mtime_ns)
    except OSError:
        raise TakeError(f"the take file {path} is missing (it was imported from there)") from None


def load_take(take_path: str, rig_path: str = "", fps: float = 0.0):
    """(cgp.Sequence, cgp.Rig or None) of a take file (rig takes need the rig file). fps > 0 is the frame rate
    of a file that has none (a Live Link CSV without usable timecodes, a marker CSV); 0 takes the file's."""
    take_path = os.path.abspath(bpy.path.abspath(take_path))
    rig_path = os.path.abspath(bpy.path.abspath(rig_path)) if rig_path else ""
    key = (_stamp(take_path), _stamp(rig_path) if rig_path else None, float(fps))
    options = {"fps": float(fps)} if fps > 0 else {}

    def load():
        if rig_path:
            rig = cgp.load_rig(rig_path)
            return cgp.load_sequence(take_path, rig=rig, **options), rig
        return cgp.load_sequence(take_path, **options), None
    return _cached(key, load)


class FaceTake:
    """The take behind an imported face object (raises TakeError for an object that is not one)."""

    def __init__(self, obj):
        if obj is None:
            raise TakeError("no active object: select a face imported with cgp (Import take)")
        kind = obj.get(PROP_KIND)
        if kind not in ("rig", "markers"):
            raise TakeError(f"object '{obj.name}' has no cgp take: import one with cgp (it needs shape keys "
                            "or marker empties made by Import take)")
        self.obj = obj
        self.kind = kind
        self.sequence, self.rig = load_take(obj.get(PROP_TAKE, ""), obj.get(PROP_RIG, ""),
                                            float(obj.get(PROP_FPS, 0.0)))
        self.frame_start = int(obj.get(PROP_START, 1))
        self.n_frames = self.sequence.n_frames
        if kind == "rig":
            if obj.type != 'MESH' or obj.data.shape_keys is None:
                raise TakeError(f"object '{obj.name}' has no shape keys: its rig take cannot be edited")
            missing = [n for n in self.rig.names if n not in obj.data.shape_keys.key_blocks]
            if missing:
                raise TakeError(f"object '{obj.name}' lacks the rig's shape key '{missing[0]}'")
        else:
            self.empties = marker_empties(obj, self.sequence.layout)

    @property
    def frame_range(self) -> tuple[int, int]:
        """First and last Blender frame of the take."""
        return self.frame_start, self.frame_start + self.n_frames - 1

    def take_action(self):
        name = self.obj.get(PROP_TAKE_ACTION, "")
        action = bpy.data.actions.get(name)
        if action is None:
            raise TakeError(f"the take's action '{name}' of '{self.obj.name}' is gone: import the take again")
        return action

    # ---- the animator's edits ----

    def edits(self) -> dict[int, np.ndarray]:
        """take frame -> edited markers (M, 3), read from the take action's keys: a frame whose shape-key
        weights or marker positions differ from the take file's is an edit. A key outside the take's frames
        is refused (TakeError), as cgp refuses an edit of a frame the sequence does not have."""
        action = self.take_action()
        first, last = self.frame_range
        for fc in action_fcurves(action):
            frames, _ = curve_keys(fc)
            outside = frames[(frames < first - 0.5) | (frames > last + 0.5)]
            if outside.size:
                raise TakeError(f"{fc.data_path} has a key on frame {outside[0]:g}, outside the take's frames "
                                f"{first}..{last}: move or delete it")
        if self.kind == "rig":
            return self._rig_edits(action)
        return self._marker_edits(action)

    def scene_weights(self, action) -> np.ndarray:
        """The take action's shape-key weights (F, K) at every take frame, in the rig's shape order."""
        curves = {fc.data_path: fc for fc in action_fcurves(action)}
        W = np.array(self.sequence.weights, dtype=np.float64, copy=True)
        frames = self.frame_start + np.arange(self.n_frames)
        for k, name in enumerate(self.rig.names):
            fc = curves.get(shape_key_path(name))
            if fc is not None:
                W[:, k] = curve_at_frames(fc, frames)
        return W

    def _rig_edits(self, action) -> dict[int, np.ndarray]:
        take = self.sequence.weights
        W = self.scene_weights(action)
        keyed = np.abs(W - take) > WEIGHT_TOLERANCE
        edits = {}
        for f in np.flatnonzero(keyed.any(axis=1)):
            w = take[f].copy()
            w[keyed[f]] = W[f][keyed[f]]  # the unchanged shapes keep the take's float64 weights
            edits[int(f)] = self.rig.markers(w)
        return edits

    def scene_markers(self, action) -> np.ndarray:
        """The empties' positions (F, M, 3) from the take action, in the face's (the take's) coordinates."""
        P = self.sequence.markers.copy()
        frames = self.frame_start + np.arange(self.n_frames)
        slots = {s.identifier: s for s in action.slots}
        for m, empty in enumerate(self.empties):
            slot = slots.get(empty.get(PROP_SLOT, ""))
            if slot is None:
                continue
            for fc in slot_fcurves(action, slot):
                if fc.data_path == "location" and 0 <= fc.array_index < 3:
                    P[:, m, fc.array_index] = curve_at_frames(fc, frames)
        return P

    def _marker_edits(self, action) -> dict[int, np.ndarray]:
        take = self.sequence.markers
        P = self.scene_markers(action)
        moved = np.linalg.norm(P - take, axis=2) > marker_tolerance(take)
        edits = {}
        for f in np.flatnonzero(moved.any(axis=1)):
            m = take[f].copy()
            m[moved[f]] = P[f][moved[f]]  # the unmoved markers keep the take's float64 values
            edits[int(f)] = m
        return edits

    def session(self, edits=None) -> "cgp.EditSession":
        """A cgp.EditSession on the take with the animator's edits recorded (read now unless given)."""
        session = cgp.EditSession(self.sequence)
        for f, m in sorted((self.edits() if edits is None else edits).items()):
            session.edit(f, m)
        return session


def marker_tolerance(markers: np.ndarray) -> float:
    """How far a marker must be from the take's position to count as moved (see MARKER_TOLERANCE)."""
    rounding = 8 * float(np.finfo(np.float32).eps) * float(np.abs(markers).max())
    return max(MARKER_TOLERANCE * face_size(markers), rounding)


def face_size(markers: np.ndarray) -> float:
    """The RMS distance of the neutral-frame markers from their centroid: the take's length scale."""
    m0 = markers[0]
    return float(np.sqrt(((m0 - m0.mean(0)) ** 2).sum(1).mean())) or 1.0


def marker_empties(obj, layout) -> list:
    """The marker empties parented to `obj`, in the layout's order."""
    by_name = {c.get(PROP_MARKER): c for c in obj.children if c.type == 'EMPTY' and c.get(PROP_MARKER)}
    missing = [n for n in layout.names if n not in by_name]
    if missing:
        raise TakeError(f"object '{obj.name}' lacks the marker empty of '{missing[0]}' ({len(missing)} of "
                        f"{len(layout)} missing)")
    return [by_name[n] for n in layout.names]


# ---------------------------------------------------------------------------------------------- F-curves

def shape_key_path(name: str) -> str:
    return f'key_blocks["{bpy.utils.escape_identifier(name)}"].value'


def _channelbag(action, slot):
    """The channel bag of `slot` in the action's first keyframe strip (made when missing)."""
    layer = action.layers[0] if action.layers else action.layers.new("Layer")
    strip = layer.strips[0] if layer.strips else layer.strips.new(type='KEYFRAME')
    bag = strip.channelbag(slot)
    return bag if bag is not None else strip.channelbags.new(slot)


def curve_keys(fc) -> tuple[np.ndarray, np.ndarray]:
    """The frames and values of an F-curve's keys."""
    co = np.empty(2 * len(fc.keyframe_points))
    fc.keyframe_points.foreach_get("co", co)
    return co[0::2], co[1::2]


def curve_at_frames(fc, frames: np.ndarray) -> np.ndarray:
    """The F-curve's values at integer frames. With one key on each of those frames and no F-curve modifier
    (the layout Import take writes and keying keeps), the values are the keys' own (a curve passes through its
    keys whatever the interpolation): one bulk read instead of an evaluate call a frame."""
    x, y = curve_keys(fc)
    if len(fc.modifiers) == 0 and np.array_equal(x, frames):
        return y
    return np.array([fc.evaluate(float(f)) for f in frames])


def slot_fcurves(action, slot):
    if not action.layers or not action.layers[0].strips:
        return []
    bag = action.layers[0].strips[0].channelbag(slot)
    return [] if bag is None else list(bag.fcurves)


def action_fcurves(action):
    return [fc for slot in action.slots for fc in slot_fcurves(action, slot)]


def new_action(name: str, id_type: str, slot_names):
    """An action with one slot per name (the ids it animates) and its keyframe strip."""
    action = bpy.data.actions.new(name)
    slots = [action.slots.new(id_type=id_type, name=n) for n in slot_names]
    action.layers.new("Layer").strips.new(type='KEYFRAME')
    return action, slots


def write_curve(action, slot, data_path: str, index: int, frames: np.ndarray, values: np.ndarray):
    """An F-curve with one linear key per frame (replacing any curve of that path)."""
    bag = _channelbag(action, slot)
    old = bag.fcurves.find(data_path, index=index)
    if old is not None:
        bag.fcurves.remove(old)
    fc = bag.fcurves.new(data_path, index=index)
    fc.keyframe_points.add(len(frames))
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    fc.keyframe_points.foreach_set("co", co)
    fc.keyframe_points.foreach_set("interpolation",
                                   np.full(len(frames), _LINEAR, dtype=np.int32))
    fc.update()
    return fc


_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def assign(id_block, action, slot):
    ad = id_block.animation_data or id_block.animation_data_create()
    ad.action = action
    ad.action_slot = slot


# ---------------------------------------------------------------------------------------------- building

def set_scene_timing(scene, fps: float, frame_start: int, n_frames: int):
    """The scene's frame rate and range from the take (fps / fps_base gives non-integer rates exactly)."""
    rate = max(1, int(round(fps)))
    scene.render.fps = rate
    scene.render.fps_base = rate / fps
    scene.frame_start = frame_start
    scene.frame_end = frame_start + n_frames - 1
    scene.frame_set(frame_start)


def _mesh_object(context, name: str, V: np.ndarray, faces: np.ndarray, units: str):
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(V))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(V, dtype=np.float32).ravel())
    n = len(faces)
    mesh.loops.add(3 * n)
    mesh.loops.foreach_set("vertex_index", np.ascontiguousarray(faces, dtype=np.int32).ravel())
    mesh.polygons.add(n)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * n, 3, dtype=np.int32))
    mesh.polygons.foreach_set("loop_total", np.full(n, 3, dtype=np.int32))
    mesh.update()
    mesh.validate(verbose=False)
    obj = bpy.data.objects.new(name, mesh)
    _scale_to_metres(obj, units)
    context.collection.objects.link(obj)
    return obj


def _scale_to_metres(obj, units: str):
    s = cgp.units.unit_factor(units, "m")
    obj.scale = (s, s, s)


def build_rig_take(context, name: str, take_path: str, rig_path: str, frame_start: int = 1, fps: float = 0.0):
    """A mesh with the rig's shape keys and the take's weights as their animation (one linear key a frame)."""
    seq, rig = load_take(take_path, rig_path, fps)
    obj = _mesh_object(context, name, rig.neutral, rig.faces, rig.units)
    obj.shape_key_add(name="Basis", from_mix=False)
    for k, shape in enumerate(rig.names):
        kb = obj.shape_key_add(name=shape, from_mix=False)
        kb.slider_min, kb.slider_max = 0.0, 1.0  # the inverse rig's bounds
        kb.data.foreach_set("co", np.ascontiguousarray(rig.neutral + rig.deltas[k], dtype=np.float32).ravel())
    key = obj.data.shape_keys
    action, (slot,) = new_action(f"{name} take", 'KEY', [key.name])
    frames = frame_start + np.arange(seq.n_frames)
    for k, shape in enumerate(rig.names):
        write_curve(action, slot, shape_key_path(shape), 0, frames, seq.weights[:, k])
    assign(key, action, slot)
    _tag(obj, "rig", take_path, rig_path, frame_start, action, fps)
    set_scene_timing(context.scene, seq.fps, frame_start, seq.n_frames)
    return obj


def build_marker_take(context, name: str, take_path: str, frame_start: int = 1, fps: float = 0.0):
    """The face (the take's rest mesh; an empty when the take has no mesh) with one empty per marker parented
    to it, the take's marker positions as the empties' animation (one action, a slot per empty)."""
    seq, _ = load_take(take_path, "", fps)
    if seq.has_mesh:
        obj = _mesh_object(context, name, seq.rest_vertices, seq.faces, seq.units)
    else:
        obj = bpy.data.objects.new(name, None)
        _scale_to_metres(obj, seq.units)
        context.collection.objects.link(obj)
    size = face_size(seq.markers)
    empties = []
    for m, marker in enumerate(seq.layout.names):
        e = bpy.data.objects.new(f"{name}.{marker}", None)
        e.empty_display_type = 'SPHERE'
        e.empty_display_size = 0.02 * size
        e.parent = obj
        e[PROP_MARKER] = marker
        context.collection.objects.link(e)
        empties.append(e)
    action, slots = new_action(f"{name} take", 'OBJECT', [e.name for e in empties])
    frames = frame_start + np.arange(seq.n_frames)
    for m, (e, slot) in enumerate(zip(empties, slots)):
        for axis in range(3):
            write_curve(action, slot, "location", axis, frames, seq.markers[:, m, axis])
        assign(e, action, slot)
        e[PROP_SLOT] = slot.identifier
    _tag(obj, "markers", take_path, "", frame_start, action, fps)
    set_scene_timing(context.scene, seq.fps, frame_start, seq.n_frames)
    return obj


def _tag(obj, kind, take_path, rig_path, frame_start, action, fps):
    obj[PROP_KIND] = kind
    obj[PROP_TAKE] = os.path.abspath(bpy.path.abspath(take_path))
    obj[PROP_RIG] = os.path.abspath(bpy.path.abspath(rig_path)) if rig_path else ""
    obj[PROP_START] = int(frame_start)
    obj[PROP_FPS] = float(fps)
    obj[PROP_TAKE_ACTION] = action.name


# ---------------------------------------------------------------------------------------------- results

def write_result(take: FaceTake, result, label: str):
    """Write a cgp.Result as a new action "<face> <label>" assigned to the face (the take action, with the
    animator's edits, is kept): rig takes get the result's weights (the inverse rig's) as shape-key animation,
    marker takes the result's markers as the empties' animation (the face follows them, see follow.py). The
    per-frame confidence becomes the face's custom property with an F-curve (its own action)."""
    obj = take.obj
    frames = take.frame_start + np.arange(take.n_frames)
    name = f"{obj.name} {label}"
    old = bpy.data.actions.get(name)
    if take.kind == "rig":
        if result.weights is None:
            raise TakeError("the result has no rig weights (the take's rig lost its markers)")
        key = obj.data.shape_keys
        action, (slot,) = new_action(name, 'KEY', [key.name])
        for k, shape in enumerate(take.rig.names):
            write_curve(action, slot, shape_key_path(shape), 0, frames, result.weights[:, k])
        assign(key, action, slot)
    else:
        cache = None
        if result.mesh is not None and obj.type == 'MESH':
            cache = write_pc2(cache_path(obj, label), result.mesh, take.frame_start, take.sequence.fps)
        action, slots = new_action(name, 'OBJECT', [e.name for e in take.empties])
        for m, (e, slot) in enumerate(zip(take.empties, slots)):
            for axis in range(3):
                write_curve(action, slot, "location", axis, frames, result.markers[:, m, axis])
            assign(e, action, slot)
        if cache is not None:
            use_mesh_cache(obj, cache, take.frame_start)
    if old is not None:
        bpy.data.actions.remove(old)
        action.name = name
    write_confidence(obj, frames, result.confidence)
    return action


MESH_CACHE = "cgp result"  # the face's Mesh Cache modifier reading a marker take's result meshes


def cache_path(obj, label: str) -> str:
    """Where a result's mesh cache goes: a cgp/ folder next to the saved .blend, else Blender's temp folder."""
    folder = os.path.join(bpy.path.abspath("//"), "cgp") if bpy.data.filepath else bpy.app.tempdir
    os.makedirs(folder, exist_ok=True)
    return os.path.join(folder, bpy.path.clean_name(f"{obj.name}_{label}") + ".pc2")


def write_pc2(path: str, meshes: np.ndarray, frame_start: int, fps: float) -> str:
    """The meshes (F, n, 3) as a PC2 point cache (the format of Blender's Mesh Cache modifier): a 32-byte
    little-endian header, then float32 frames. Written through cgp's atomic writer (cgp.formats.atomic_open: a
    temporary file in the same folder, removed on any failure, an existing cache left untouched) and renamed
    over `path` only once every byte, header and frames, reads back as written."""
    F, n, _ = meshes.shape
    header = np.zeros(1, dtype=[("sig", "S12"), ("version", "<i4"), ("points", "<i4"), ("start", "<f4"),
                                ("rate", "<f4"), ("samples", "<i4")])
    header[0] = (b"POINTCACHE2\0", 1, n, float(frame_start), 1.0, F)
    head, frames = header.tobytes(), np.ascontiguousarray(meshes, dtype="<f4").tobytes()

    def verify(tmp: str) -> None:
        if _pc2_readback(tmp) != head + frames:
            raise FileFormatError(f"the mesh cache {path} did not read back as written")

    with atomic_open(path, "wb", verify=verify) as f:
        f.write(head)
        f.write(frames)
    return path


def _pc2_readback(tmp: str) -> bytes:
    with open(tmp, "rb") as f:
        return f.read()


def use_mesh_cache(obj, path: str, frame_start: int):
    mod = obj.modifiers.get(MESH_CACHE) or obj.modifiers.new(MESH_CACHE, 'MESH_CACHE')
    mod.cache_format = 'PC2'
    mod.filepath = path
    mod.frame_start = float(frame_start)
    mod.show_viewport = mod.show_render = True


def write_confidence(obj, frames, confidence):
    name = f"{obj.name} confidence"
    old = bpy.data.actions.get(name)
    if old is not None:
        bpy.data.actions.remove(old)
    obj[PROP_CONFIDENCE] = float(confidence[0])
    ui = obj.id_properties_ui(PROP_CONFIDENCE)
    ui.update(min=0.0, max=1.0, description="cgp: how like an edited frame each frame is (1) or unlike all (0)")
    action, (slot,) = new_action(name, 'OBJECT', [obj.name])
    write_curve(action, slot, f'["{PROP_CONFIDENCE}"]', 0, frames, confidence)
    assign(obj, action, slot)


def show_take(take: FaceTake):
    """Assign the take action (with the animator's edits) back to the face."""
    action = take.take_action()
    if take.kind == "rig":
        key = take.obj.data.shape_keys
        assign(key, action, action.slots[0])
    else:
        slots = {s.identifier: s for s in action.slots}
        for e in take.empties:
            assign(e, action, slots[e[PROP_SLOT]])
        mod = take.obj.modifiers.get(MESH_CACHE)
        if mod is not None:  # the result's meshes would hide the face following the take's empties
            mod.show_viewport = mod.show_render = False


def set_timeline_markers(scene, label: str, frames):
    """Replace the timeline markers named `label` by one at each Blender frame given."""
    for tm in [tm for tm in scene.timeline_markers if tm.name == label]:
        scene.timeline_markers.remove(tm)
    for f in frames:
        scene.timeline_markers.new(label, frame=int(f))
