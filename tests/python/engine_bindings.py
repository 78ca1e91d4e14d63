"""The Python half shared by the engine wrappers' tests (test_csharp.py: bindings/csharp under Mono;
test_wasm.py: bindings/wasm/cgp.mjs under node): the style and face files they load, the damaged files of
the bad-input checks, the weights-path rig, the constraint sets in the form each driver reads, and the
Python references the drivers' outputs are compared with (to 1e-6).

Files (little-endian): markers "CGPM" and output "CGPO" are examples/embed's (test_embed's helpers); the
drivers also write
  reports "CGPQ" | u32 F, C, 0 | F x (REPORT_HEAD + 7 C) float64: confidence, guard_factor, variance, novelty,
    method, iterations, rounds, all_met, blend, objective, rig_residual (NaN off the weights path),
    rig_iterations (-1 off it), then per constraint residual, weight, requested, tolerance, active, met, exact;
  weights "CGPV" | u32 F, K, M | weights F x K | markers F x M x 3 | confidence F;
and read the rig "CGPG" | u32 K, M, 0 | neutral M x 3 | deltas K x M x 3 | lower K | upper K and the input
weights "CGPW" | u32 F, K, 0 | F x K."""
import json
import pathlib
import struct
import warnings
import zlib

import numpy as np

import cgp
from cgp import sample
from test_embed import read_output, write_markers  # noqa: F401  (re-exported for the two test files)

REPORT_HEAD = 12
SOLVER_METHODS = {"lm": 0, "slsqp": 1, "hard": 2, "closed_form": 3, "none": 4}


def learn_style(folder):
    """A style learnt on the sample face (5 edited frames), saved to folder/style.cgps: (StyleModel, path)."""
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in range(0, 60, 12):
        e = seq.markers[f].copy()
        e[:40, 1] += 0.7
        e[40:, 0] -= 0.4
        s.edit(f, e)
    style = s.learn(max_iter=50)
    path = pathlib.Path(folder) / "style.cgps"
    style.save(path)
    return style, path


def face_file(style, seq, out):
    """seq's rest mesh as a face file for the style, saved from Python (cgp.Face: float32 basis, the editor's
    default, as Python's own meshes)."""
    cgp.Face((seq.rest_vertices, seq.faces), seq.marker_vertices, style=style).save(out)
    return out


def bad_style_files(path, folder):
    """(newer, damaged): the style file with container version 9 (checksum fixed) and with one flipped bit."""
    folder = pathlib.Path(folder)
    raw = bytearray(pathlib.Path(path).read_bytes())
    newer = bytearray(raw)
    newer[4] = 9
    newer[-4:] = zlib.crc32(bytes(newer[:-4])).to_bytes(4, "little")
    (folder / "newer.cgps").write_bytes(bytes(newer))
    damaged = bytearray(raw)
    damaged[len(damaged) // 2] ^= 0x40  # the CRC catches it
    (folder / "damaged.cgps").write_bytes(bytes(damaged))
    return folder / "newer.cgps", folder / "damaged.cgps"


def face_size(points):
    """RMS distance from the centroid: the data's own length scale (no absolute lengths in the tests)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return float(np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean()))


# ---- constraints ----

def constraint_cases(seq):
    """Two constraint sets on `seq` (a sample sequence of >= 40 frames): "markers" (the presets, a ranged
    marker position) and "high level" (Keep with the style's offset, Regions, Timeline, a trajectory)."""
    names = seq.layout.names
    size = face_size(seq.markers[seq.neutral])
    chin = names.index("chin_C")
    nose = names.index("nose_tip")
    down = np.array([0.0, -0.03 * size, 0.0])
    trajectory = seq.markers[20:30, nose] + np.linspace(0, 1, 10)[:, None] * np.array([0.02 * size, 0.0, 0.0])
    return {
        "markers": [cgp.MouthWidth(scale=1.15), cgp.EyeOpenness("left", scale=0.7, weight=2.0, frames=(0, 20)),
                    cgp.MarkerPosition("chin_C", seq.markers[10, chin] + down, frames=(5, 15)),
                    cgp.MarkerDistance("brow_inner_L", "brow_inner_R", scale=0.95, weight=0.5)],
        "high level": [cgp.KeepSpeech(offset="style"), cgp.Regions(["eyes", "forehead", "mouth", "nose"]),
                       cgp.Timeline(3, 37, ease=4), cgp.BrowHeight("right", scale=1.1),
                       cgp.MarkerPosition("nose_tip", trajectory, frames=(20, 30))],
    }


def write_constraints_text(path, constraints):
    """The C# driver's form: one constraint a line, `Type key=value ...` (frames=a:b, target=x,y,z[;x,y,z...],
    regions=a,b), from each constraint's JSON dict."""
    lines = []
    for c in constraints:
        d = c.to_dict()
        parts = [d.pop("type")]
        for k, v in d.items():
            if v is None:
                continue
            if k == "frames":
                parts.append(f"frames={v[0]}:{v[1]}")
            elif k == "target":
                rows = v if isinstance(v[0], list) else [v]
                parts.append("target=" + ";".join(",".join(repr(float(x)) for x in r) for r in rows))
            elif k == "regions":
                parts.append("regions=" + ",".join(v))
            else:
                parts.append(f"{k}={v!r}" if isinstance(v, float) else f"{k}={v}")
        lines.append(" ".join(parts))
    pathlib.Path(path).write_text("\n".join(lines) + "\n")
    return path


def write_constraints_json(path, constraints):
    """The JavaScript driver's (and the studio page's) form: cgp.constraints_to_json."""
    pathlib.Path(path).write_text(cgp.constraints_to_json(list(constraints)))
    return path


def read_reports(path):
    """(head (F, REPORT_HEAD), per-constraint dict of (F, C) arrays) from a driver's CGPQ file."""
    blob = pathlib.Path(path).read_bytes()
    assert blob[:4] == b"CGPQ"
    F, C, _ = struct.unpack_from("<III", blob, 4)
    a = np.frombuffer(blob, "<f8", offset=16)
    assert a.size == F * (REPORT_HEAD + 7 * C)
    a = a.reshape(F, REPORT_HEAD + 7 * C)
    per = {k: a[:, REPORT_HEAD + i * C: REPORT_HEAD + (i + 1) * C]
           for i, k in enumerate(("residual", "weight", "requested", "tolerance", "active", "met", "exact"))}
    return a[:, :REPORT_HEAD], per


def python_reference(style, seq, constraints, face=None):
    """Python's apply of `style` to `seq` with `constraints`: StyleModel.apply (markers, confidence, the
    per-frame SolveReports, guard_factor, novelty) and the variance from cgp.Editor's raw per-frame dict."""
    result = style.apply(seq, constraints, mesh=False)
    neutral = seq.markers[seq.neutral]
    target = None if np.array_equal(neutral, style.source_neutral) else neutral
    ed = cgp.Editor(style, target_neutral=target)
    ed.set_constraints(constraints)
    _, _, _, raw = ed._c.edit_sequence(seq.markers, 0, False, 0, None)
    return result, raw


def assert_reports_match(path, result, raw, n_constraints, atol=1e-6):
    """A driver's CGPQ reports against Python's result (python_reference)."""
    head, per = read_reports(path)
    F = len(result.markers)
    assert head.shape == (F, REPORT_HEAD) and per["residual"].shape == (F, n_constraints)
    np.testing.assert_allclose(head[:, 0], result.confidence, rtol=0, atol=atol)
    np.testing.assert_allclose(head[:, 1], result.report["guard_factor"], rtol=0, atol=atol)
    np.testing.assert_allclose(head[:, 2], raw["variance"], rtol=1e-9, atol=0)
    np.testing.assert_allclose(head[:, 3], result.report["novelty"], rtol=0, atol=atol)
    frames = result.report["frames"]
    assert [int(m) for m in head[:, 4]] == [SOLVER_METHODS[r.method] for r in frames]
    assert [int(i) for i in head[:, 5]] == [r.iterations for r in frames]
    assert [bool(m) for m in head[:, 7]] == [r.all_met for r in frames]
    np.testing.assert_allclose(head[:, 8], [r.blend for r in frames], rtol=0, atol=atol)
    np.testing.assert_allclose(head[:, 9], [r.objective for r in frames], rtol=1e-9, atol=atol)
    for k in ("residual", "weight", "requested", "tolerance"):
        want = np.array([getattr(r, k) for r in frames], dtype=np.float64)
        np.testing.assert_allclose(per[k], want, rtol=1e-9, atol=atol, err_msg=k)
    for k in ("active", "met", "exact"):
        want = np.array([getattr(r, k) for r in frames], dtype=bool)
        np.testing.assert_array_equal(per[k] != 0, want, err_msg=k)
    return head, per


def check_constrained_apply(run_driver, style, folder, case, mesh, constraints_form, mesh_atol=1e-6):
    """One driver's constrained apply of `style` to another sample face (constraint_cases()[case]; with the
    face file's mesh when `mesh`) against Python's: markers, confidence and every report field to 1e-6, the
    mesh against Python's float64 deformation of the result's markers to mesh_atol (a length: 1e-6 of the
    face's size where a driver's kernel rounds otherwise). constraints_form: "text" (C#) or "json" (JS).
    run_driver(markers.bin, face path or "-", constraints file, out.bin, reports.bin) -> CompletedProcess."""
    folder = pathlib.Path(folder)
    seq = sample.sequence(1, frames=40)  # another face, same layout
    constraints = constraint_cases(seq)[case]
    result, raw = python_reference(style, seq, constraints)
    assert np.abs(result.markers - style.apply(seq, mesh=False).markers).max() > 1e-3  # the constraints act
    write_markers(folder / "markers.bin", seq.markers, seq.markers[seq.neutral])
    write = write_constraints_text if constraints_form == "text" else write_constraints_json
    cfile = write(folder / f"constraints.{'txt' if constraints_form == 'text' else 'json'}", constraints)
    face = face_file(style, seq, folder / "other.cgpf") if mesh else "-"
    r = run_driver(folder / "markers.bin", face, cfile, folder / "out.bin", folder / "reports.bin")
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"constraints: {len(constraints)}" in r.stdout and "applied with constraints to 40 frames" in r.stdout
    markers, conf, verts = read_output(folder / "out.bin", reports_written=False)
    np.testing.assert_allclose(markers, result.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, result.confidence, rtol=0, atol=1e-6)
    _, per = assert_reports_match(folder / "reports.bin", result, raw, len(constraints))
    assert per["active"].any() and per["residual"].max() > 0
    if mesh:  # the constrained markers deform the mesh as Python's float64 deformation of the same markers
        deformer = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
        atol = mesh_atol(seq) if callable(mesh_atol) else mesh_atol
        np.testing.assert_allclose(verts, deformer.deform_sequence(result.markers, dtype="float64"),
                                   rtol=0, atol=atol)
    else:
        assert verts.size == 0


# ---- the weights path ----

def rig_case(style, folder, frames=30, shapes=8):
    """A blendshape rig on the sample face (smooth bumps at markers, sized by the face) and a weight sequence,
    written as rig.bin / weights.bin; with Python's cgp.Editor.edit_weights results:
    (rig_path, weights_path, (w_ref, m_ref, conf_ref, report))."""
    folder = pathlib.Path(folder)
    seq = sample.sequence(0, frames=2)
    V, faces, mv = seq.rest_vertices, seq.faces, seq.marker_vertices
    size = face_size(V)
    rng = np.random.default_rng(17)
    K = shapes
    centres = V[mv[rng.choice(len(mv), K, replace=False)]]
    dirs = rng.standard_normal((K, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    bump = np.exp(-((V[None] - centres[:, None]) ** 2).sum(-1) / (2 * (0.25 * size) ** 2))
    D = 0.1 * size * bump[..., None] * dirs[:, None, :]
    rig = cgp.Rig(V, faces, [f"shape{k}" for k in range(K)], D, marker_vertices=mv)
    t = np.arange(frames)[:, None]
    W = 0.5 + 0.4 * np.sin(0.2 * t + np.arange(K)[None])
    ed = cgp.Editor(style, target_neutral=V[mv])
    ed.set_rig(rig)
    w_ref, m_ref, _, conf_ref, report = ed.edit_weights(W)
    assert np.abs(w_ref - W).max() > 1e-3  # the style changed the weights
    neutral, deltas = V[mv], D[:, mv]
    with open(folder / "rig.bin", "wb") as f:
        f.write(b"CGPG" + struct.pack("<III", K, len(mv), 0))
        for a in (neutral, deltas, np.zeros(K), np.ones(K)):
            f.write(np.ascontiguousarray(a, "<f8").tobytes())
    with open(folder / "weights.bin", "wb") as f:
        f.write(b"CGPW" + struct.pack("<III", len(W), K, 0) + np.ascontiguousarray(W, "<f8").tobytes())
    return folder / "rig.bin", folder / "weights.bin", (w_ref, m_ref, conf_ref, report)


def assert_weights_match(out_path, reports_path, reference, atol=1e-6):
    """A driver's CGPV weights output (and CGPQ reports, with the rig's residuals) against rig_case's."""
    w_ref, m_ref, conf_ref, report = reference
    blob = pathlib.Path(out_path).read_bytes()
    assert blob[:4] == b"CGPV"
    F, K, M = struct.unpack_from("<III", blob, 4)
    a = np.frombuffer(blob, "<f8", offset=16)
    np.testing.assert_allclose(a[:F * K].reshape(F, K), w_ref, rtol=0, atol=atol)
    np.testing.assert_allclose(a[F * K:F * K + F * M * 3].reshape(F, M, 3), m_ref, rtol=0, atol=atol)
    np.testing.assert_allclose(a[F * K + F * M * 3:], conf_ref, rtol=0, atol=atol)
    head, _ = read_reports(reports_path)
    np.testing.assert_allclose(head[:, 0], conf_ref, rtol=0, atol=atol)
    np.testing.assert_allclose(head[:, 1], report["guard_factor"], rtol=0, atol=atol)
    np.testing.assert_allclose(head[:, 10], report["rig_residual"], rtol=1e-9, atol=atol)
    assert np.all(head[:, 11] >= 1)  # the active-set solve ran on every frame


# ---- the weights path's spaces (Editor.SetWeightSpace / setWeightSpace) ----

WEIGHT_SPACE_NAMES = ("style", "markers", "weights", "both")


def weight_space_case(folder, frames=90, model=None):
    """A style learnt on a rig take of the sample face (edits made in weight space: brows up as the jaw opens,
    so the style carries a weight-space model: the low-rank additive one auto chooses, or `model` when given),
    saved to folder/rig_style.cgps; the rig at the markers and the take's weights as rig.bin / weights.bin (the
    CGPG / CGPW files of rig_case); with Python's StyleModel.apply(sequence, space=s).weights for each of
    WEIGHT_SPACE_NAMES ("style": space=None): (style_path, rig_path, weights_path, {space: weights F x K})."""
    folder = pathlib.Path(folder)
    rig = sample.face(seed=0).rig
    W = sample.performance(seed=0, frames=frames).weights
    seq = rig.sequence(W, 30.0)
    session = cgp.EditSession(seq)
    names = list(rig.names)
    Wt = W.copy()
    for n in ("browInnerUp", "browOuterUp_L", "browOuterUp_R"):
        Wt[:, names.index(n)] += 0.8 * W[:, names.index("jawOpen")]
    Wt = np.clip(Wt, 0, 1)
    for f in np.linspace(3, frames - 3, 8).astype(int):
        session.edit(int(f), rig.markers(Wt[f]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        style = session.learn()
        if model is not None:
            frames_ = np.array(sorted(session.edits))
            cgp.weight_space.learn(style, seq, frames_, np.stack([session.edits[f] for f in frames_]), "auto",
                                   model=model)
        refs = {s: style.apply(seq, space=None if s == "style" else s, mesh=False).weights for s in WEIGHT_SPACE_NAMES}
    assert style.weight_gp is not None
    # the engines apply what was asked: the low-rank model by default (issue 15), else the one given
    assert style.weight_model == (model or "lowrank_additive"), style.weight_model
    assert np.abs(refs["weights"] - refs["markers"]).max() > 1e-3  # the spaces differ: the test can tell them apart
    style.save(folder / "rig_style.cgps")
    K, mv = rig.n_shapes, rig.marker_vertices
    neutral = rig._neutral[mv]  # what Rig._inverse() gives the C inverse rig
    deltas = rig._mdeltas.reshape(K, len(mv), 3)
    with open(folder / "rig.bin", "wb") as f:
        f.write(b"CGPG" + struct.pack("<III", K, len(mv), 0))
        for a in (neutral, deltas, np.zeros(K), np.ones(K)):  # the bounds of Rig._inverse()'s default
            f.write(np.ascontiguousarray(a, "<f8").tobytes())
    with open(folder / "weights.bin", "wb") as f:
        f.write(b"CGPW" + struct.pack("<III", len(W), K, 0) + np.ascontiguousarray(W, "<f8").tobytes())
    return folder / "rig_style.cgps", folder / "rig.bin", folder / "weights.bin", refs


def assert_weight_spaces_match(out_prefix, refs, atol=1e-6):
    """A driver's out_prefix.<space>.bin (CGPV head, weights F x K) against weight_space_case's references."""
    for space in WEIGHT_SPACE_NAMES:
        blob = pathlib.Path(f"{out_prefix}.{space}.bin").read_bytes()
        assert blob[:4] == b"CGPV"
        F, K, _ = struct.unpack_from("<III", blob, 4)
        got = np.frombuffer(blob, "<f8", offset=16).reshape(F, K)
        np.testing.assert_allclose(got, refs[space], rtol=0, atol=atol, err_msg=f"space {space}")


# ---- cancellation ----

CANCEL_FRAMES = 700  # three blocks of 256: the progress callback runs between them


def cancel_case(folder):
    """A long sequence (the sample face's motion repeated) for the progress / cancellation checks: markers.bin."""
    seq = sample.sequence(0, frames=60)
    reps = -(-CANCEL_FRAMES // 60)
    markers = np.concatenate([seq.markers] * reps)[:CANCEL_FRAMES]
    write_markers(pathlib.Path(folder) / "long.bin", markers, None)
    return pathlib.Path(folder) / "long.bin"


def check_driver_run(r, min_ok, says=None):
    """A driver's run (subprocess result) passed: exit 0, no FAIL line, at least min_ok "ok ..." lines and, when
    given, the text `says` in its output."""
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout and (says is None or says in r.stdout), r.stdout
    assert sum(ln.startswith("ok ") for ln in r.stdout.splitlines()) >= min_ok, r.stdout


def check_cancel_output(stdout):
    """The drivers print `progress f1 f2 ...` for an uncancelled run and `cancelled after n call(s) at f;
    frames written w` for the run cancelled in its first callback: the first stops after one block."""
    lines = {ln.split(" ", 1)[0]: ln for ln in stdout.splitlines()}
    fractions = [float(v) for v in lines["progress"].split()[1:]]
    blocks = [256 * k / CANCEL_FRAMES for k in range(1, -(-CANCEL_FRAMES // 256))]
    np.testing.assert_allclose(fractions[:len(blocks)], blocks, rtol=1e-12)
    assert all(0 < f <= 1 for f in fractions) and fractions == sorted(fractions)
    words = lines["cancelled"].split()
    assert words[2] == "1", lines["cancelled"]  # one callback, then the call stopped
    assert float(words[5].rstrip(";")) == blocks[0]
    assert int(words[-1]) <= 256, lines["cancelled"]  # frames after the first block were never written
    return fractions


def json_of(constraints):
    return json.loads(cgp.constraints_to_json(list(constraints)))
