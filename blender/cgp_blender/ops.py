"""The operators (bpy.ops.cgp.*), the constraints panel's settings and the "cgp" N-panel.

Every operator checks and computes everything with cgp first and writes to the scene last, so a refused
request leaves the scene untouched; a refusal is one line in self.report({'ERROR'}). Each is one undo step
(bl_options UNDO). The learnt style lives with the add-on (keyed by the face object) until saved as `.cgp`.

Threads: Blender runs operators, panels and handlers on its main thread; the add-on's caches (here, in
scene.py and follow.py) are used from there only, one call after another.
"""

from __future__ import annotations

import os
import time
import warnings

import bpy
import numpy as np
from bpy.props import (BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

import cgp

from . import follow
from . import scene as sc

_sessions: dict = {}   # face object (session_uid) -> the cgp.EditSession of its last Learn style (with its style)
last_timings: dict = {}  # seconds of the last learn / apply (read by the benchmark)

_ERRORS = (cgp.Error, sc.TakeError, ValueError, TypeError, OSError, KeyError)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def _reported(execute):
    """Run an operator's execute; a cgp or input error becomes one ERROR report and CANCELLED."""
    def wrapper(self, context):
        try:
            return execute(self, context)
        except _ERRORS as e:
            self.report({'ERROR'}, f"cgp: {_one_line(e)}")
            return {'CANCELLED'}
    wrapper.__name__ = execute.__name__
    return wrapper


def style_of(obj):
    session = _sessions.get(obj.session_uid) if obj is not None else None
    return None if session is None else session.style


def _same_edits(session, edits) -> bool:
    mine = session.edits
    return mine.keys() == edits.keys() and all(np.array_equal(mine[f], edits[f]) for f in edits)


def learnt_session(take, edits):
    """The session learnt by Learn style when the edits are still those it learnt from, else a new one
    with the edits recorded (its style learnt on first use, by EditSession.apply)."""
    session = _sessions.get(take.obj.session_uid)
    if session is not None and session.style is not None and session.sequence is take.sequence \
            and _same_edits(session, edits):
        return session
    return take.session(edits)


# ---------------------------------------------------------------------------------------------- settings

_REGION_ITEMS = [(r, r.replace("_", " "), f"the {r} region may change") for r in cgp.REGIONS]


class CGP_Constraints(bpy.types.PropertyGroup):
    """The constraints panel (paper section 3.3), turned into cgp constraints by `constraints`."""
    keep_speech: EnumProperty(
        name="Keep speech", default='OFF',
        items=[('OFF', "Off", "the style may change the lips"),
               ('EXACT', "Exactly", "the speech components keep their input values (Eq. 5)"),
               ('MOTION', "Its motion", "the lips keep their input motion; the style's mean edit moves "
                                        "their rest pose")])
    keep_expression: BoolProperty(name="Keep expression", default=False,
                                  description="the expression components keep their input values")
    use_regions: BoolProperty(name="Only regions", default=False,
                              description="only the chosen regions may change")
    regions: EnumProperty(name="Regions", items=_REGION_ITEMS, options={'ENUM_FLAG'}, default={"mouth"})
    use_range: BoolProperty(name="Frame range", default=False,
                            description="the edit acts on this range of frames only")
    range_start: IntProperty(name="Start", default=1, description="first Blender frame of the range")
    range_end: IntProperty(name="End", default=250, description="last Blender frame of the range")
    ease: IntProperty(name="Ease", default=0, min=0, description="frames of blend-in and -out at each border")
    use_mouth_width: BoolProperty(name="Mouth width", default=False)
    mouth_width: FloatProperty(name="Scale", default=1.0, min=0.0, soft_max=2.0,
                               description="mouth width relative to the input frame's")
    use_mouth_height: BoolProperty(name="Mouth height", default=False)
    mouth_height: FloatProperty(name="Scale", default=1.0, min=0.0, soft_max=2.0,
                                description="inner lip opening relative to the input frame's")
    use_eye_openness: BoolProperty(name="Eye openness", default=False)
    eye_openness: FloatProperty(name="Scale", default=1.0, min=0.0, soft_max=2.0,
                                description="both eyes' openness relative to the input frame's")
    guard: BoolProperty(name="Guard", default=True,  # cgp's one default (the style's saved flag, on): see cgp.style
                        description="shrink the predicted edit on frames unlike every edited one")

    def constraints(self, take: sc.FaceTake) -> list:
        """The cgp constraints of these settings (Blender frames turned into take frames)."""
        out = []
        if self.keep_speech != 'OFF':
            out.append(cgp.KeepSpeech(offset="style" if self.keep_speech == 'MOTION' else None))
        if self.keep_expression:
            out.append(cgp.KeepExpression())
        if self.use_regions:
            if not self.regions:
                raise sc.TakeError("Only regions is on but no region is chosen")
            out.append(cgp.Regions(sorted(self.regions)))
        if self.use_range:
            first, last = take.frame_range
            if not (first <= self.range_start <= self.range_end <= last):
                raise sc.TakeError(f"the frame range {self.range_start}..{self.range_end} is not inside the "
                                   f"take's frames {first}..{last}")
            out.append(cgp.Timeline(self.range_start - take.frame_start, self.range_end - take.frame_start + 1,
                                    ease=self.ease))
        if self.use_mouth_width:
            out.append(cgp.MouthWidth(scale=self.mouth_width))
        if self.use_mouth_height:
            out.append(cgp.MouthHeight(scale=self.mouth_height))
        if self.use_eye_openness:
            out += [cgp.EyeOpenness("left", scale=self.eye_openness),
                    cgp.EyeOpenness("right", scale=self.eye_openness)]
        return out


class CGP_Settings(bpy.types.PropertyGroup):
    constraints: PointerProperty(type=CGP_Constraints)
    key_count: IntProperty(name="Key frames", default=8, min=1, max=200,
                           description="how many key frames to recommend")


# ---------------------------------------------------------------------------------------------- operators

class CGP_OT_import_take(bpy.types.Operator):
    """Import a facial take: a weight track with its rig (shape-key animation), or a marker take (empties
    parented to the face); the scene's frame rate and range are set from the take"""
    bl_idname = "cgp.import_take"
    bl_label = "Import take"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(name="Take", subtype='FILE_PATH',
                             description="ARKit / Live Link CSV or weights .npz (with a rig), or a marker "
                                         "take: .npz sequence, .c3d, marker .csv")
    rig_path: StringProperty(name="Rig", subtype='FILE_PATH', default="",
                             description="the rig .npz (cgp Rig.save) of a weight track; empty for a marker take")
    frame_start: IntProperty(name="First frame", default=1, description="the Blender frame of the take's first")
    name: StringProperty(name="Name", default="", description="object name (default: the take file's)")
    fps: FloatProperty(name="Frame rate", default=0.0, min=0.0,
                       description="the take's frame rate when its file has none (0: the file's own)")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @_reported
    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        if not os.path.isfile(path):
            raise sc.TakeError(f"take file '{self.filepath}' does not exist")
        rig = bpy.path.abspath(self.rig_path) if self.rig_path else ""
        if rig and not os.path.isfile(rig):
            raise sc.TakeError(f"rig file '{self.rig_path}' does not exist")
        sc.load_take(path, rig, self.fps)  # read (and refuse) before any data-block is made
        name = self.name or os.path.splitext(os.path.basename(path))[0]
        if rig:
            obj = sc.build_rig_take(context, name, path, rig, self.frame_start, self.fps)
        else:
            obj = sc.build_marker_take(context, name, path, self.frame_start, self.fps)
        for o in context.view_layer.objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        follow.follow(obj)
        return {'FINISHED'}


class _FaceOperator:
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.active_object is not None


class CGP_OT_mark_edits(_FaceOperator, bpy.types.Operator):
    """Mark every edited frame of the active face on the timeline ("cgp edit")"""
    bl_idname = "cgp.mark_edits"
    bl_label = "Mark edits"

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        edits = take.edits()
        sc.set_timeline_markers(context.scene, sc.EDIT_MARKER, [take.frame_start + f for f in edits])
        self.report({'INFO'}, f"cgp: {len(edits)} edited frames")
        return {'FINISHED'}


class CGP_OT_recommend_keyframes(_FaceOperator, bpy.types.Operator):
    """Recommend the frames whose editing helps the style most (timeline markers "cgp key")"""
    bl_idname = "cgp.recommend_keyframes"
    bl_label = "Recommend key frames"

    count: IntProperty(name="Key frames", default=0, min=0, description="0: the panel's number")

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        session = learnt_session(take, take.edits())  # the learnt kernel, when learnt on these edits
        k = self.count or context.scene.cgp.key_count
        frames = session.recommend_keyframes(int(k))
        sc.set_timeline_markers(context.scene, sc.KEY_MARKER, [take.frame_start + int(f) for f in frames])
        return {'FINISHED'}


class CGP_OT_learn_style(_FaceOperator, bpy.types.Operator):
    """Learn the editing style from the edited frames of the active face"""
    bl_idname = "cgp.learn_style"
    bl_label = "Learn style"

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        t0 = time.perf_counter()
        edits = take.edits()
        session = take.session(edits)
        style = session.learn()
        last_timings["learn"] = time.perf_counter() - t0
        _sessions[take.obj.session_uid] = session
        sc.set_timeline_markers(context.scene, sc.EDIT_MARKER, [take.frame_start + f for f in edits])
        self.report({'INFO'}, f"cgp: style learnt from {len(edits)} edited frames")
        return {'FINISHED'}


def _warned(op, run):
    """run() with cgp's warnings (e.g. a constraint the region basis cannot meet) shown as WARNING reports."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = run()
    for w in caught[:3]:
        op.report({'WARNING'}, f"cgp: {_one_line(w.message)}")
    return out


def _apply_and_write(op, take, apply, label):
    """result = apply() (cgp's warnings reported), written to the scene as the action "<face> <label>"."""
    result = _warned(op, apply)
    t = time.perf_counter()
    sc.write_result(take, result, label)
    if take.kind == "markers":
        follow.follow(take.obj)
    return time.perf_counter() - t


class CGP_OT_apply_style(_FaceOperator, bpy.types.Operator):
    """Apply the learnt style to the whole take with the constraints panel's constraints; the result is a new
    action (the take action with the edits is kept)"""
    bl_idname = "cgp.apply_style"
    bl_label = "Apply style"

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        constraints_panel = context.scene.cgp.constraints
        constraints = constraints_panel.constraints(take)
        t0 = time.perf_counter()
        edits = take.edits()
        session = learnt_session(take, edits)
        if session.style is None:
            session.learn()
            _sessions[take.obj.session_uid] = session
        write = _apply_and_write(self, take, lambda: session.apply(constraints, guard=constraints_panel.guard),
                                 "cgp")
        last_timings["apply"] = {"cgp": time.perf_counter() - t0 - write, "write": write}
        return {'FINISHED'}


class CGP_OT_save_style(_FaceOperator, bpy.types.Operator):
    """Save the active face's learnt style as a .cgp file"""
    bl_idname = "cgp.save_style"
    bl_label = "Save style"
    bl_options = {'REGISTER'}

    filepath: StringProperty(name="Style file", subtype='FILE_PATH', default="style.cgp")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @_reported
    def execute(self, context):
        style = style_of(context.active_object)
        if style is None:
            raise sc.TakeError(f"'{context.active_object.name}' has no learnt style: run Learn style first")
        style.save(bpy.path.abspath(self.filepath))
        return {'FINISHED'}


class CGP_OT_apply_saved_style(_FaceOperator, bpy.types.Operator):
    """Apply a saved style (.cgp) to the active face's take (another object, or another take of the same
    face) with the constraints panel's constraints"""
    bl_idname = "cgp.apply_saved_style"
    bl_label = "Apply saved style"

    filepath: StringProperty(name="Style file", subtype='FILE_PATH')

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        constraints = context.scene.cgp.constraints.constraints(take)
        style = cgp.StyleModel.load(bpy.path.abspath(self.filepath))
        _apply_and_write(self, take, lambda: style.apply(take.sequence, constraints, mesh=take.kind == "markers",
                                                         guard=context.scene.cgp.constraints.guard), "cgp style")
        return {'FINISHED'}


class CGP_OT_show_take(_FaceOperator, bpy.types.Operator):
    """Show the take with the animator's edits again (assign the take action), to edit more key frames"""
    bl_idname = "cgp.show_take"
    bl_label = "Show take"

    @_reported
    def execute(self, context):
        take = sc.FaceTake(context.active_object)
        sc.show_take(take)
        if take.kind == "markers":
            context.scene.frame_set(context.scene.frame_current)
        return {'FINISHED'}


# ---------------------------------------------------------------------------------------------- panel

class CGP_PT_panel(bpy.types.Panel):
    bl_label = "cgp"
    bl_idname = "CGP_PT_panel"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "cgp"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.cgp
        layout.operator("cgp.import_take", icon='IMPORT')
        obj = context.active_object
        if obj is None or obj.get(sc.PROP_KIND) is None:
            layout.label(text="Select a face imported with cgp")
            return
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(settings, "key_count")
        row.operator("cgp.recommend_keyframes", text="Recommend")
        col.operator("cgp.mark_edits")
        col.operator("cgp.learn_style", icon='SHADERFX')
        box = layout.box()
        box.label(text="Constraints")
        c = settings.constraints
        box.prop(c, "keep_speech")
        box.prop(c, "keep_expression")
        box.prop(c, "use_regions")
        if c.use_regions:
            box.prop(c, "regions")
        box.prop(c, "use_range")
        if c.use_range:
            row = box.row(align=True)
            row.prop(c, "range_start")
            row.prop(c, "range_end")
            row.prop(c, "ease")
        for flag, value in (("use_mouth_width", "mouth_width"), ("use_mouth_height", "mouth_height"),
                            ("use_eye_openness", "eye_openness")):
            row = box.row(align=True)
            row.prop(c, flag)
            sub = row.row()
            sub.enabled = getattr(c, flag)
            sub.prop(c, value)
        box.prop(c, "guard")
        col = layout.column(align=True)
        col.operator("cgp.apply_style", icon='PLAY')
        col.operator("cgp.save_style", icon='FILE_TICK')
        col.operator("cgp.apply_saved_style", icon='FILE_FOLDER')
        col.operator("cgp.show_take")
        if sc.PROP_CONFIDENCE in obj:
            layout.prop(obj, f'["{sc.PROP_CONFIDENCE}"]', text="Confidence")


CLASSES = (CGP_Constraints, CGP_Settings, CGP_OT_import_take, CGP_OT_mark_edits, CGP_OT_recommend_keyframes,
           CGP_OT_learn_style, CGP_OT_apply_style, CGP_OT_save_style, CGP_OT_apply_saved_style,
           CGP_OT_show_take, CGP_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.cgp = PointerProperty(type=CGP_Settings)


def unregister():
    del bpy.types.Scene.cgp
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    _sessions.clear()
