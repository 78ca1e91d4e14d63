"""What an animator waits for in Blender (headless bpy), against cgp doing the same work in plain Python in the
same run (the peer): learn the style, apply it to a 500-frame take, and the live follow while moving an empty.

    make bench-blender      (.venv-blender/bin/python bench/blender/bench_blender.py)

Built-in sample: 500 frames at 30 fps, 52-shape rig / 90 markers on a 9845-vertex face, 4 edited frames.
- learn: bpy.ops.cgp.learn_style (reads the edits from the take action's F-curves, EditSession.learn) against
  EditSession(...).edit(...) x 4 + learn() in plain Python.
- apply: bpy.ops.cgp.apply_style with KeepSpeech (the style learnt: reads the edits, EditSession.apply, writes
  52 F-curves of 500 keys and the confidence curve) against EditSession.apply(KeepSpeech) on a learnt session.
- follow: move one empty and update the view layer (the depsgraph handler deforms the face and writes its
  9845 vertices) against ThinShellDeformer.deform of the same handles (the cgp part alone, one thread as in the
  handler; also shown: the deformer EditSession makes, threads=0).
Medians and p99 over the repetitions; run under the machine's load average (printed).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

import bpy
import cgp

ROOT = Path(__file__).resolve().parents[2]
FRAMES, REPS, FOLLOW_UPDATES = 500, 9, 300


def addon():
    zpath = os.environ.get("CGP_BLENDER_ZIP")
    where = ROOT / "blender"
    if zpath:
        where = Path(tempfile.mkdtemp(prefix="cgp-bench-ext-"))
        with zipfile.ZipFile(zpath) as z:
            z.extractall(where / "cgp_blender")
    sys.path.insert(0, str(where))
    import cgp_blender
    cgp_blender.register()
    return cgp_blender


def stats(samples):
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def line(name, mine, peer):
    (m, mp), (p, pp) = stats(mine), stats(peer)
    print(f"{name:8s} blender median {m:8.2f} ms  p99 {mp:8.2f} ms | plain cgp median {p:8.2f} ms  p99 {pp:8.2f} ms"
          f" | ratio {m / p:5.2f}x  (n={len(mine)})")


def main():
    ext = addon()
    tmp = Path(tempfile.mkdtemp(prefix="cgp-bench-blender-"))
    face = cgp.sample.face(0)
    face.rig.save(tmp / "rig.npz")
    perf = cgp.sample.performance(0, FRAMES)
    np.savez(tmp / "take.npz", weights=perf.weights, names=np.array(perf.names), fps=perf.fps)
    cgp.sample.sequence(0, FRAMES, face=face).save(tmp / "markers.npz")
    print(f"bench_blender: bpy {bpy.app.version_string}, numpy {np.__version__}, cgp {cgp.__version__}, "
          f"{FRAMES} frames, load average {os.getloadavg()[0]:.1f}")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.cgp.import_take(filepath=str(tmp / "take.npz"), rig_path=str(tmp / "rig.npz")) == {'FINISHED'}
    obj = bpy.context.active_object
    rig = cgp.load_rig(tmp / "rig.npz")
    seq = cgp.load_sequence(tmp / "take.npz", rig=rig)
    W = seq.weights.copy()
    for f, v in ((40, 0.9), (150, 0.7), (260, 0.8), (420, 0.6)):
        for shape in ("mouthSmile_L", "mouthSmile_R"):
            bpy.context.scene.frame_set(f)
            kb = obj.data.shape_keys.key_blocks[shape]
            kb.value = v
            kb.keyframe_insert("value", frame=f)
            W[f - 1, rig.index(shape)] = np.float32(v)
    edits = {f - 1: rig.markers(W[f - 1]) for f in (40, 150, 260, 420)}

    def plain_session():
        s = cgp.EditSession(seq)
        for f, m in edits.items():
            s.edit(f, m)
        return s

    learn_b, learn_p, apply_b, apply_p = [], [], [], []
    bpy.context.scene.cgp.constraints.keep_speech = 'EXACT'
    for _ in range(REPS):
        t = time.perf_counter()
        assert bpy.ops.cgp.learn_style() == {'FINISHED'}
        learn_b.append(time.perf_counter() - t)
        t = time.perf_counter()
        s = plain_session()
        s.learn()
        learn_p.append(time.perf_counter() - t)
        t = time.perf_counter()
        assert bpy.ops.cgp.apply_style() == {'FINISHED'}
        apply_b.append(time.perf_counter() - t)
        t = time.perf_counter()
        s.apply([cgp.KeepSpeech()])
        apply_p.append(time.perf_counter() - t)
    line("learn", learn_b, learn_p)
    line("apply", apply_b, apply_p)
    print(f"         (apply inside Blender: cgp {ext.ops.last_timings['apply']['cgp'] * 1e3:.1f} ms, writing the "
          f"action {ext.ops.last_timings['apply']['write'] * 1e3:.1f} ms, last run)")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.cgp.import_take(filepath=str(tmp / "markers.npz")) == {'FINISHED'}
    face_obj = bpy.context.active_object
    mseq = cgp.load_sequence(tmp / "markers.npz")
    by = {c["cgp_marker"]: c for c in face_obj.children}
    empties = [by[n] for n in mseq.layout.names]
    corner = by["mouth_corner_L"]
    bpy.context.scene.frame_set(120)
    deformer = cgp.ThinShellDeformer(mseq.rest_vertices, mseq.faces, mseq.marker_vertices, threads=1)
    out = np.empty((mseq.rest_vertices.shape[0], 3), dtype=np.float32)
    team = cgp.EditSession(mseq).marker_deformer  # threads=0: an OpenMP team, as EditSession makes it
    follow_team = []
    H = np.array([e.location for e in empties])
    k = mseq.layout.index("mouth_corner_L")
    follow_b, follow_p, deform_in = [], [], []
    for i in range(FOLLOW_UPDATES):
        dy = 0.01 * ((i % 20) - 10)  # a drag back and forth, 0.1 mm steps
        t = time.perf_counter()
        corner.location.y = H[k, 1] + dy
        bpy.context.view_layer.update()
        follow_b.append(time.perf_counter() - t)
        deform_in.append(ext.follow.last_timing["deform"])
        Hp = H.copy()
        Hp[k, 1] += dy
        t = time.perf_counter()
        deformer.deform(Hp, out=out)
        follow_p.append(time.perf_counter() - t)
        t = time.perf_counter()
        team.deform(Hp, out=out)
        follow_team.append(time.perf_counter() - t)
    line("follow", follow_b, follow_p)
    m, p = stats(follow_team)
    print(f"         (the same deform on EditSession's marker deformer, threads=0: median {m:.2f} ms, p99 {p:.2f} ms)")
    m, p = stats(deform_in)
    print(f"         (the deform call inside the handler: median {m:.2f} ms, p99 {p:.2f} ms; an update at the "
          f"median is {1e3 / stats(follow_b)[0]:.0f} updates/s)")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
