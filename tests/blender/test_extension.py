"""The Blender extension against cgp in plain Python: a scene is built from the sample take, frames are edited
by script as an animator would (keyframing shape keys, moving empties), each operator runs, and the action it
writes is compared with `cgp.EditSession` on the same edits (1e-6)."""

from __future__ import annotations

import os
import tomllib
import zipfile

import numpy as np
import pytest

import bpy
import cgp

FRAMES = 500
START = 1  # the Blender frame of take frame 0 (the import operator's default)


# ---------------------------------------------------------------------------------------------- helpers

def import_take(takes, kind="rig", seed=0, **kw):
    if kind == "rig":
        assert bpy.ops.cgp.import_take(filepath=takes[f"weights{seed}"], rig_path=takes["rig"], **kw) == {'FINISHED'}
    else:
        assert bpy.ops.cgp.import_take(filepath=takes["markers"], **kw) == {'FINISHED'}
    return bpy.context.active_object


def fcurves(action):
    return [fc for slot in action.slots
            for fc in (action.layers[0].strips[0].channelbag(slot).fcurves
                       if action.layers[0].strips[0].channelbag(slot) else [])]


def curve_values(fc, n=FRAMES) -> np.ndarray:
    return np.array([fc.evaluate(float(START + f)) for f in range(n)])


def shape_action_weights(obj, names) -> np.ndarray:
    """The weights (F, K) of the action assigned to the object's shape keys."""
    action = obj.data.shape_keys.animation_data.action
    by_path = {fc.data_path: fc for fc in fcurves(action)}
    return np.stack([curve_values(by_path[f'key_blocks["{n}"].value']) for n in names], axis=1)


def empties_of(obj, layout):
    by = {c["cgp_marker"]: c for c in obj.children}
    return [by[n] for n in layout.names]


def empty_action_markers(obj, layout, n=FRAMES) -> np.ndarray:
    """The markers (n, M, 3) of the actions assigned to the face's empties."""
    out = np.empty((n, len(layout), 3))
    for m, e in enumerate(empties_of(obj, layout)):
        ad = e.animation_data
        bag = ad.action.layers[0].strips[0].channelbag(ad.action_slot)
        for fc in bag.fcurves:
            out[:, m, fc.array_index] = curve_values(fc, n)
    return out


def confidence_curve(obj) -> np.ndarray:
    (fc,) = fcurves(obj.animation_data.action)
    assert fc.data_path == '["cgp_confidence"]'
    return curve_values(fc)


def snapshot():
    """Everything an operator could have changed, to check that a refused one changed nothing."""
    state = {"objects": sorted(o.name for o in bpy.data.objects),
             "actions": sorted(a.name for a in bpy.data.actions),
             "markers": sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers),
             "assigned": sorted((o.name, o.animation_data.action.name if o.animation_data and
                                 o.animation_data.action else "") for o in bpy.data.objects),
             "props": sorted((o.name, k, str(o[k])) for o in bpy.data.objects for k in o.keys())}
    for a in bpy.data.actions:
        for fc in fcurves(a):
            co = np.empty(2 * len(fc.keyframe_points))
            fc.keyframe_points.foreach_get("co", co)
            state[(a.name, fc.data_path, fc.array_index)] = co.tobytes()
    return state


def refused(op, **kw) -> str:
    """Run an operator that must refuse: its one-line ERROR report, with the scene untouched."""
    bpy.context.view_layer.update()  # the handlers' marks of edits made before belong to those edits
    before = snapshot()
    with pytest.raises(RuntimeError) as err:
        op(**kw)
    assert snapshot() == before
    message = str(err.value).strip()
    assert message.startswith("Error: cgp: ") and "\n" not in message, message
    return message


def key_shape(obj, name, frame, value):
    """What an animator does: go to the frame, set the slider, insert a key."""
    bpy.context.scene.frame_set(frame)
    kb = obj.data.shape_keys.key_blocks[name]
    kb.value = value
    assert kb.keyframe_insert("value", frame=frame)


def rig_edits(takes):
    """Two smiles keyed on a rig take: the Blender frames and values, and the markers cgp sees for them."""
    rig = cgp.load_rig(takes["rig"])
    seq = cgp.load_sequence(takes["weights0"], rig=rig)
    W = seq.weights.copy()
    frames = {60: 0.9, 250: 0.8}
    for f, v in frames.items():
        W[f - START, rig.index("mouthSmile_L")] = np.float32(v)
        W[f - START, rig.index("mouthSmile_R")] = np.float32(v)
    return seq, rig, frames, {f - START: rig.markers(W[f - START]) for f in frames}


def plain_session(seq, edits):
    session = cgp.EditSession(seq)
    for f, m in sorted(edits.items()):
        session.edit(f, m)
    return session


# ---------------------------------------------------------------------------------------------- the zip

def test_extension_zip_bundles_the_cgp_wheel():
    path = os.environ.get("CGP_BLENDER_ZIP")
    if not path:
        pytest.skip("CGP_BLENDER_ZIP is not set: run make test-blender (it builds the extension zip)")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["schema_version"] == "1.0.0" and manifest["type"] == "add-on"
    assert manifest["id"] == "cgp_blender" and manifest["blender_version_min"] >= "4.2.0"
    assert manifest["license"] == ["SPDX:MIT"]
    wheel, *others = manifest["wheels"]
    assert wheel.startswith("./wheels/cgp-") and "manylinux" in wheel and wheel.endswith(".whl")
    assert [w.split("/")[-1].split("-")[0] for w in others] == ["ezc3d"]  # C3D takes
    assert all(w[2:] in names for w in manifest["wheels"])
    assert {"__init__.py", "ops.py", "scene.py", "follow.py"} <= names
    with zipfile.ZipFile(path) as z:  # the bundled wheel is the cgp that the tests import
        import io
        with zipfile.ZipFile(io.BytesIO(z.read(wheel[2:]))) as w:
            assert any(n.startswith("cgp/_cgp") and n.endswith(".so") for n in w.namelist())
            meta = next(n for n in w.namelist() if n.endswith("METADATA"))
            assert f"Version: {cgp.__version__}" in w.read(meta).decode()


def test_cgp_runs_with_numpy_below_2():
    # bpy pins numpy<2; the cgp extension's pybind11 numpy API is resolved at run time, so one wheel serves both
    assert int(np.__version__.split(".")[0]) < 2
    seq = cgp.sample.sequence(0, 40)
    session = cgp.EditSession(seq)
    session.drag(20, {"mouth_corner_L": (0.0, -2.0, 0.0)}, follow="region")
    r = session.apply()
    assert r.markers.shape == (40, 90, 3) and r.weights.shape == (40, 52)
    assert np.allclose(r.markers[20], session.edits[20])


# ---------------------------------------------------------------------------------------------- import

def test_import_rig_take_as_shape_key_animation(scene, takes):
    obj = import_take(takes, "rig")
    rig = cgp.load_rig(takes["rig"])
    seq = cgp.load_sequence(takes["weights0"], rig=rig)
    assert len(obj.data.vertices) == rig.n_vertices and len(obj.data.polygons) == len(rig.faces)
    key_blocks = obj.data.shape_keys.key_blocks
    assert [kb.name for kb in key_blocks] == ["Basis"] + list(rig.names)
    co = np.empty(3 * rig.n_vertices, dtype=np.float32)
    key_blocks["jawOpen"].data.foreach_get("co", co)
    assert np.allclose(co.reshape(-1, 3), rig.neutral + rig.deltas[rig.index("jawOpen")], atol=1e-4)
    W = shape_action_weights(obj, rig.names)
    assert np.abs(W - seq.weights).max() < 1e-6
    assert scene.render.fps / scene.render.fps_base == pytest.approx(seq.fps)
    assert (scene.frame_start, scene.frame_end) == (START, START + FRAMES - 1)
    assert obj.scale[0] == pytest.approx(1e-3)  # millimetres shown in Blender's metres


def test_import_sets_a_non_integer_frame_rate(scene, takes, tmp_path):
    perf = cgp.sample.performance(0, 50)
    np.savez(tmp_path / "ntsc.npz", weights=perf.weights, names=np.array(perf.names), fps=29.97)
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "ntsc.npz"), rig_path=takes["rig"],
                                   frame_start=10) == {'FINISHED'}
    assert (scene.render.fps, scene.render.fps / scene.render.fps_base) == (30, pytest.approx(29.97, rel=1e-7))  # fps_base is float32
    assert (scene.frame_start, scene.frame_end) == (10, 59)


def test_import_marker_take_as_empties_parented_to_the_face(scene, takes):
    obj = import_take(takes, "markers")
    seq = cgp.load_sequence(takes["markers"])
    assert len(obj.data.vertices) == seq.rest_vertices.shape[0]
    empties = empties_of(obj, seq.layout)
    assert len(empties) == 90 and all(e.parent == obj and e.type == 'EMPTY' for e in empties)
    P = empty_action_markers(obj, seq.layout)
    assert np.abs(P - seq.markers).max() < 1e-6 * np.abs(seq.markers).max() * 10
    # the face follows the empties from the first frame: the take's frame-0 deformation
    V = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
    obj.data.vertices.foreach_get("co", V)
    ref = cgp.EditSession(seq).marker_deformer.deform(seq.markers[0])
    assert np.abs(V.reshape(-1, 3) - ref).max() < 1e-5 * np.abs(ref).max()


# ---------------------------------------------------------------------------------------------- rig takes

def test_learn_and_apply_on_a_rig_take_match_edit_session(scene, takes):
    obj = import_take(takes, "rig")
    seq, rig, frames, edits = rig_edits(takes)
    for f, v in frames.items():
        key_shape(obj, "mouthSmile_L", f, v)
        key_shape(obj, "mouthSmile_R", f, v)
    bpy.context.view_layer.update()  # the depsgraph handler marks the frame just keyed
    assert [m.frame for m in scene.timeline_markers if m.name == "cgp edit"] == [250]
    assert bpy.ops.cgp.learn_style() == {'FINISHED'}  # marks every edited frame
    assert sorted(m.frame for m in scene.timeline_markers if m.name == "cgp edit") == sorted(frames)
    c = scene.cgp.constraints
    c.keep_speech, c.use_mouth_width, c.mouth_width = 'EXACT', True, 1.05
    c.use_range, c.range_start, c.range_end, c.ease = True, 20, 400, 10
    assert bpy.ops.cgp.apply_style() == {'FINISHED'}

    session = plain_session(seq, edits)
    ref = session.apply([cgp.KeepSpeech(), cgp.Timeline(19, 400, ease=10), cgp.MouthWidth(scale=1.05)])
    assert obj.data.shape_keys.animation_data.action.name == f"{obj.name} cgp"
    W = shape_action_weights(obj, rig.names)
    assert np.abs(W - ref.weights).max() < 1e-6
    assert np.abs(confidence_curve(obj) - ref.confidence).max() < 1e-6
    assert np.abs(ref.weights - seq.weights).max() > 0.05  # the style did change the take
    # the take action keeps the animator's keys: Show take brings it back
    assert bpy.ops.cgp.show_take() == {'FINISHED'}
    assert obj.data.shape_keys.animation_data.action.name == f"{obj.name} take"


def test_recommend_keyframes_marks_the_timeline(scene, takes):
    obj = import_take(takes, "rig")
    seq, rig, frames, edits = rig_edits(takes)
    key_shape(obj, "mouthSmile_L", 60, 0.9)
    key_shape(obj, "mouthSmile_R", 60, 0.9)
    assert bpy.ops.cgp.recommend_keyframes(count=6) == {'FINISHED'}
    ref = plain_session(seq, {59: edits[59]}).recommend_keyframes(6)
    got = sorted(m.frame for m in scene.timeline_markers if m.name == "cgp key")
    assert got == sorted(int(f) + START for f in ref) and 60 not in got


def test_saved_style_applies_to_another_object(scene, takes, tmp_path):
    obj = import_take(takes, "rig")
    seq, rig, frames, edits = rig_edits(takes)
    for f, v in frames.items():
        key_shape(obj, "mouthSmile_L", f, v)
        key_shape(obj, "mouthSmile_R", f, v)
    assert bpy.ops.cgp.learn_style() == {'FINISHED'}
    path = str(tmp_path / "smile.cgp")
    assert bpy.ops.cgp.save_style(filepath=path) == {'FINISHED'}
    other = import_take(takes, "rig", seed=1, name="other")
    assert other != obj
    scene.cgp.constraints.keep_speech = 'MOTION'
    assert bpy.ops.cgp.apply_saved_style(filepath=path) == {'FINISHED'}
    seq1 = cgp.load_sequence(takes["weights1"], rig=rig)
    ref = cgp.StyleModel.load(path).apply(seq1, [cgp.KeepSpeech(offset="style")], mesh=False)  # guard: the default
    assert np.abs(shape_action_weights(other, rig.names) - ref.weights).max() < 1e-6
    assert np.abs(confidence_curve(other) - ref.confidence).max() < 1e-6
    # the style saved by the add-on is the one plain Python learns from the same edits
    mine = plain_session(seq, edits).learn()
    assert np.allclose(cgp.StyleModel.load(path).gp.theta, mine.gp.theta, rtol=1e-9, atol=0)


# ---------------------------------------------------------------------------------------------- marker takes

@pytest.mark.parametrize("scale, offset", [(1e-3, 0.0), (1.0, 0.0), (1e3, 0.0), (1.0, 5e4)])
def test_moving_an_empty_makes_the_face_follow_and_marks_the_frame(scene, takes, tmp_path, scale, offset, addon):
    """Any unit, and a face far from the origin (a capture volume's coordinates: 50 m away in mm)."""
    seq = cgp.load_sequence(takes["markers"])
    shift = np.array([offset, 0.0, 0.0])
    scaled = cgp.Sequence(seq.markers * scale + shift, seq.layout, seq.fps,
                          mesh=(seq.rest_vertices * scale + shift, seq.faces), marker_vertices=seq.marker_vertices)
    scaled.save(tmp_path / "scaled.npz")
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "scaled.npz")) == {'FINISHED'}
    obj = bpy.context.active_object
    assert addon.scene.FaceTake(obj).edits() == {}  # float32 keys of the take are no edits, at any scale
    e = empties_of(obj, seq.layout)[seq.layout.index("mouth_corner_L")]
    scene.frame_set(120)
    e.location.y -= 3.0 * scale
    bpy.context.view_layer.update()  # the depsgraph handler runs the deformer
    H = np.array([x.location for x in empties_of(obj, seq.layout)])
    V = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
    obj.data.vertices.foreach_get("co", V)
    ref = cgp.EditSession(scaled).marker_deformer.deform(H)
    assert np.abs(V.reshape(-1, 3) - ref).max() < 2e-4 * scale + 1e-6 * offset  # float32 vertices
    moved = np.linalg.norm(ref - scaled.rest_vertices, axis=1)
    assert moved.max() > 2.0 * scale  # the face did follow
    assert [m.frame for m in scene.timeline_markers if m.name == "cgp edit"] == [120]
    assert e.keyframe_insert("location", frame=120)
    edits = addon.scene.FaceTake(obj).edits()
    assert list(edits) == [119] and np.allclose(edits[119], H, rtol=0, atol=2e-7 * (scale * 200 + offset))


def test_learn_and_apply_on_a_marker_take_match_edit_session(scene, takes):
    obj = import_take(takes, "markers")
    seq = cgp.load_sequence(takes["markers"])
    empties_of(obj, seq.layout)[seq.layout.index("mouth_corner_L")].name = "renamed by the animator"
    edits = {}
    for f, dy in ((100, -2.0), (300, -2.5)):
        scene.frame_set(f)
        for name in ("mouth_corner_L", "mouth_corner_R"):
            e = empties_of(obj, seq.layout)[seq.layout.index(name)]
            e.location.y += dy
            assert e.keyframe_insert("location", frame=f)
        m = seq.markers[f - START].copy()
        for name in ("mouth_corner_L", "mouth_corner_R"):
            i = seq.layout.index(name)
            m[i] = np.float32(seq.markers[f - START, i] + (0.0, dy, 0.0))  # Blender keeps float32 keys
        edits[f - START] = m
    scene.cgp.constraints.keep_expression = True
    assert bpy.ops.cgp.apply_style() == {'FINISHED'}
    ref = plain_session(seq, edits).apply([cgp.KeepExpression()])
    size = np.abs(seq.markers).max()
    P = empty_action_markers(obj, seq.layout)
    assert np.abs(P - ref.markers).max() < 1e-6 * size
    assert np.abs(confidence_curve(obj) - ref.confidence).max() < 1e-6
    # the result's meshes are the face's mesh cache: with the base mesh zeroed, the modifier alone shows them
    mod = obj.modifiers["cgp result"]
    assert mod.type == 'MESH_CACHE' and mod.cache_format == 'PC2' and mod.show_viewport
    pc2 = np.fromfile(bpy.path.abspath(mod.filepath), dtype="<f4", offset=32).reshape(ref.mesh.shape)
    assert np.array_equal(pc2, ref.mesh.astype(np.float32))
    obj.data.vertices.foreach_set("co", np.zeros(3 * len(obj.data.vertices), dtype=np.float32))
    obj.data.update()
    for f in (0, 200, FRAMES - 1):
        scene.frame_set(START + f)
        evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        E = np.empty(3 * len(evaluated.vertices), dtype=np.float32)
        evaluated.vertices.foreach_get("co", E)
        assert np.abs(E.reshape(-1, 3) - ref.mesh[f]).max() < 1e-6 * size, f
    # Show take hides the result so the face follows the take's empties again (the edited frame's pose)
    assert bpy.ops.cgp.show_take() == {'FINISHED'}
    assert not mod.show_viewport
    scene.frame_set(100)  # an edited frame: its keyed empties
    V = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
    obj.data.vertices.foreach_get("co", V)
    assert np.abs(V.reshape(-1, 3) - ref.mesh[100 - START]).max() < 1e-6 * size


# ---------------------------------------------------------------------------------------------- bad input

def test_an_object_without_shape_keys_or_markers_is_refused(scene, takes):
    mesh = bpy.data.meshes.new("plain")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    plain = bpy.data.objects.new("plain", mesh)
    scene.collection.objects.link(plain)
    bpy.context.view_layer.objects.active = plain
    for op in (bpy.ops.cgp.learn_style, bpy.ops.cgp.apply_style, bpy.ops.cgp.recommend_keyframes):
        assert "has no cgp take" in refused(op)
    # a face whose shape keys were removed
    obj = import_take(takes, "rig")
    obj.shape_key_clear()
    assert "has no shape keys" in refused(bpy.ops.cgp.learn_style)


def test_a_take_whose_layout_does_not_match_the_style_is_refused(scene, takes, tmp_path):
    obj = import_take(takes, "rig")
    key_shape(obj, "mouthSmile_L", 60, 0.9)
    assert bpy.ops.cgp.learn_style() == {'FINISHED'}
    path = str(tmp_path / "style.cgp")
    assert bpy.ops.cgp.save_style(filepath=path) == {'FINISHED'}
    seq = cgp.load_sequence(takes["markers"])
    keep = 60
    small = cgp.Sequence(seq.markers[:, :keep], cgp.MarkerLayout(seq.layout.names[:keep], seq.layout.regions[:keep]),
                         seq.fps)
    small.save(tmp_path / "small.npz")
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "small.npz")) == {'FINISHED'}
    assert "layout" in refused(bpy.ops.cgp.apply_saved_style, filepath=path)
    damaged = tmp_path / "damaged.cgp"
    damaged.write_bytes(open(path, "rb").read()[:100])
    refused(bpy.ops.cgp.apply_saved_style, filepath=str(damaged))


def test_an_edit_on_a_frame_outside_the_action_is_refused(scene, takes):
    obj = import_take(takes, "rig")
    key_shape(obj, "mouthSmile_L", 60, 0.9)
    key_shape(obj, "jawOpen", START + FRAMES + 20, 0.7)
    for op in (bpy.ops.cgp.learn_style, bpy.ops.cgp.apply_style):
        assert "outside the take's frames" in refused(op)


def test_bad_requests_are_refused_with_one_line(scene, takes, tmp_path):
    refused(bpy.ops.cgp.import_take, filepath=str(tmp_path / "missing.npz"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    refused(bpy.ops.cgp.import_take, filepath=str(tmp_path / "junk.npz"), rig_path=takes["rig"])
    obj = import_take(takes, "rig")
    assert "no edits" in refused(bpy.ops.cgp.learn_style)
    assert "no learnt style" in refused(bpy.ops.cgp.save_style, filepath=str(tmp_path / "s.cgp"))
    key_shape(obj, "mouthSmile_L", 60, 0.9)
    c = scene.cgp.constraints
    c.use_range, c.range_start, c.range_end = True, 400, 900
    assert "frame range" in refused(bpy.ops.cgp.apply_style)


INSTALL_SCRIPT = r"""
import sys, bpy, numpy as np
zip_path, take, rig = sys.argv[-3:]
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                 enable_on_install=True) == {'FINISHED'}
import addon_utils
assert addon_utils.check("bl_ext.user_default.cgp_blender") == (True, True)
assert bpy.ops.cgp.import_take(filepath=take, rig_path=rig) == {'FINISHED'}
obj = bpy.context.active_object
bpy.context.scene.frame_set(60)
kb = obj.data.shape_keys.key_blocks["mouthSmile_L"]
kb.value = 0.9
kb.keyframe_insert("value", frame=60)
assert bpy.ops.cgp.apply_style() == {'FINISHED'}
print("INSTALLED", bpy.utils.user_resource('EXTENSIONS'))
"""


def test_the_zip_installs_as_a_blender_extension(takes, tmp_path):
    """Blender's own installer (Preferences > Install from Disk) takes the zip, installs its cgp wheel and
    enables the add-on; run in a child process with its own HOME so no user configuration is touched."""
    import subprocess
    import sys
    path = os.environ.get("CGP_BLENDER_ZIP")
    if not path:
        pytest.skip("CGP_BLENDER_ZIP is not set: run make test-blender (it builds the extension zip)")
    env = dict(os.environ, HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path / ".config"))
    out = subprocess.run([sys.executable, "-c", INSTALL_SCRIPT, path, takes["weights0"], takes["rig"]],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "INSTALLED" in out.stdout
    site = list(tmp_path.glob(".config/blender/*/extensions/.local/lib/python3.*/site-packages"))
    assert len(site) == 1, list(tmp_path.rglob("site-packages"))
    assert list((site[0] / "cgp").glob("_cgp*.so"))
    assert (site[0] / f"cgp-{cgp.__version__}.dist-info").is_dir()
    # the cgp Blender installed from the bundled wheel runs on its own (its vendored libraries, numpy<2)
    check = ("import sys; sys.path.insert(0, sys.argv[1]); import cgp, numpy; "
             "assert cgp.__file__.startswith(sys.argv[1]), cgp.__file__; "
             "s = cgp.sample.sequence(0, 30); e = cgp.EditSession(s); "
             "e.drag(10, {'mouth_corner_L': (0, -2, 0)}, follow='region'); r = e.apply(); "
             "print('RAN', numpy.__version__, r.markers.shape)")
    ran = subprocess.run([sys.executable, "-c", check, str(site[0])], capture_output=True, text=True, timeout=300)
    assert ran.returncode == 0 and "RAN 1." in ran.stdout, ran.stdout + ran.stderr


def test_import_a_live_link_csv_and_a_marker_csv(scene, takes, tmp_path):
    from cgp.formats import write_arkit_csv
    rig = cgp.load_rig(takes["rig"])
    perf = cgp.sample.performance(0, 60)
    write_arkit_csv(tmp_path / "take.csv", perf.names, perf.weights, 60.0)
    # cgp cannot derive this file's rate from its timecodes: refused alone, read with the fps option
    refused(bpy.ops.cgp.import_take, filepath=str(tmp_path / "take.csv"), rig_path=takes["rig"])
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "take.csv"), rig_path=takes["rig"],
                                   fps=60.0) == {'FINISHED'}
    obj = bpy.context.active_object
    ref = cgp.load_sequence(tmp_path / "take.csv", rig=rig, fps=60.0)
    assert obj["cgp_fps"] == 60.0 and scene.render.fps == 60
    assert scene.render.fps / scene.render.fps_base == pytest.approx(ref.fps) and scene.frame_end == 60
    W = np.stack([curve_values(fc, 60) for fc in fcurves(obj.data.shape_keys.animation_data.action)], axis=1)
    assert np.abs(W - ref.weights).max() < 1e-6

    seq = cgp.sample.sequence(0, 40, mesh=None)
    seq.save(tmp_path / "markers.csv")
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "markers.csv")) == {'FINISHED'}
    root = bpy.context.active_object
    ref = cgp.load_sequence(tmp_path / "markers.csv")
    assert root.type == 'EMPTY' and len(root.children) == len(ref.layout)  # no mesh: the empties' parent
    assert scene.frame_end == 40
    P = empty_action_markers(root, ref.layout, 40)
    assert np.abs(P - ref.markers).max() < 1e-6 * np.abs(ref.markers).max()


def test_the_constraints_panel_gives_the_cgp_constraints(scene, takes, addon):
    obj = import_take(takes, "rig")
    take = addon.scene.FaceTake(obj)
    c = scene.cgp.constraints
    assert c.constraints(take) == []
    c.keep_speech, c.keep_expression = 'MOTION', True
    c.use_regions, c.regions = True, {"mouth", "nose"}
    c.use_range, c.range_start, c.range_end, c.ease = True, 1, 500, 12
    c.use_mouth_width, c.mouth_width = True, 1.2
    c.use_mouth_height, c.mouth_height = True, 0.5
    c.use_eye_openness, c.eye_openness = True, 0.8
    expected = [cgp.KeepSpeech(offset="style"), cgp.KeepExpression(), cgp.Regions(["mouth", "nose"]),
                cgp.Timeline(0, 500, ease=12), cgp.MouthWidth(scale=1.2), cgp.MouthHeight(scale=0.5),
                cgp.EyeOpenness("left", scale=0.8), cgp.EyeOpenness("right", scale=0.8)]
    got = c.constraints(take)
    assert [type(x) for x in got] == [type(x) for x in expected]
    for g, e in zip(got, expected):  # float32 panel values: compare the numbers to their float32 rounding
        gd, ed = g.to_dict(), e.to_dict()
        assert gd.keys() == ed.keys()
        for k in gd:
            if isinstance(ed[k], float):
                assert gd[k] == pytest.approx(ed[k], rel=1e-7), k
            else:
                assert gd[k] == ed[k], k
    c.keep_speech, c.keep_expression, c.use_mouth_width = 'OFF', False, False
    c.use_range = False
    key_shape(obj, "mouthSmile_L", 60, 0.9)
    assert bpy.ops.cgp.apply_style() == {'FINISHED'}
    seq, rig = cgp.load_sequence(takes["weights0"], rig=cgp.load_rig(takes["rig"])), cgp.load_rig(takes["rig"])
    W = seq.weights.copy()
    W[59, rig.index("mouthSmile_L")] = np.float32(0.9)
    ref = plain_session(seq, {59: rig.markers(W[59])}).apply(
        [cgp.Regions(["mouth", "nose"]), cgp.MouthHeight(scale=float(np.float32(0.5))),
         cgp.EyeOpenness("left", scale=float(np.float32(0.8))), cgp.EyeOpenness("right", scale=float(np.float32(0.8)))])
    assert np.abs(shape_action_weights(obj, rig.names) - ref.weights).max() < 1e-6


def test_import_a_c3d_marker_take(scene, tmp_path):
    pytest.importorskip("ezc3d", reason="ezc3d (bundled in the extension for C3D takes) is not installed")
    seq = cgp.sample.sequence(0, 30, mesh=None)
    seq.save(tmp_path / "take.c3d")
    assert bpy.ops.cgp.import_take(filepath=str(tmp_path / "take.c3d")) == {'FINISHED'}
    root = bpy.context.active_object
    ref = cgp.load_sequence(tmp_path / "take.c3d")  # read by cgp through ezc3d
    assert scene.frame_end == 30 and scene.render.fps / scene.render.fps_base == pytest.approx(ref.fps)
    P = empty_action_markers(root, ref.layout, 30)
    assert np.abs(P - ref.markers).max() < 1e-6 * np.abs(ref.markers).max()
    assert np.abs(ref.markers - seq.markers).max() < 1e-5 * np.abs(seq.markers).max()  # C3D stores float32


def test_mesh_cache_replaces_the_old_one_only_when_every_byte_reads_back(addon, tmp_path, monkeypatch):
    """write_pc2 goes through cgp's atomic writer: the cache reads back header and frames before the rename,
    and a write that does not (here a damaged read-back) leaves the existing cache as it was and no temporary
    file behind (it checked the size and header only, and left its .tmp when the write failed)."""
    meshes = np.arange(2 * 5 * 3, dtype=np.float32).reshape(2, 5, 3) * 0.25
    path = str(tmp_path / "face.pc2")
    addon.scene.write_pc2(path, meshes, 1, 30.0)
    head = np.fromfile(path, dtype=np.uint8, count=32).tobytes()
    assert head[:12] == b"POINTCACHE2\0" and np.frombuffer(head[16:20], "<i4")[0] == 5
    assert np.array_equal(np.fromfile(path, dtype="<f4", offset=32).reshape(2, 5, 3), meshes)
    before = open(path, "rb").read()
    monkeypatch.setattr(addon.scene, "_pc2_readback", lambda tmp: b"damaged")
    with pytest.raises(cgp.errors.Error, match="face.pc2"):
        addon.scene.write_pc2(path, meshes + 1.0, 1, 30.0)
    assert open(path, "rb").read() == before
    assert os.listdir(tmp_path) == ["face.pc2"]
