"""The C example of examples/embed (built against the installed library by `make test-embed`) loads a style
saved from Python, edits a sequence of another face frame by frame with cgp_editor, and must reproduce
`StyleModel.apply` (markers, confidence and mesh) to 1e-6."""
import os
import pathlib
import struct
import subprocess

import numpy as np
import pytest

import cgp
from cgp import sample

REPO = pathlib.Path(__file__).resolve().parents[2]


def example_binary():
    path = os.environ.get("CGP_EMBED_EXAMPLE") or str(REPO / "build" / "embed" / "embed_example")
    if not os.path.isfile(path) or not os.access(path, os.X_OK):
        pytest.skip(f"the embed example is not built ({path}): run `make test-embed`")
    return path


def write_markers(path, markers, neutral):
    F, M, _ = markers.shape
    with open(path, "wb") as f:
        f.write(b"CGPM" + struct.pack("<III", F, M, neutral is not None))
        if neutral is not None:
            f.write(np.ascontiguousarray(neutral, "<f8").tobytes())
        f.write(np.ascontiguousarray(markers, "<f8").tobytes())


def write_mesh(path, V, faces, marker_vertices):
    with open(path, "wb") as f:
        f.write(b"CGPR" + struct.pack("<III", len(V), len(faces), len(marker_vertices)))
        f.write(np.ascontiguousarray(V, "<f8").tobytes())
        f.write(np.ascontiguousarray(faces, "<i8").tobytes())
        f.write(np.ascontiguousarray(marker_vertices, "<i8").tobytes())


def read_output(path, with_reports=False, reports_written=True):
    """markers (F, M, 3), confidence (F,), vertices (F, n, 3) and, with_reports, the per-frame report (F, 4):
    guard_factor, novelty, variance, solver objective. reports_written=False: a driver that writes no reports
    (the C# and WebAssembly test drivers)."""
    blob = pathlib.Path(path).read_bytes()
    assert blob[:4] == b"CGPO"
    F, M, n = struct.unpack_from("<III", blob, 4)
    a = np.frombuffer(blob, "<f8", offset=16)
    assert a.size == F * M * 3 + F + F * n * 3 + (F * 4 if reports_written else 0)
    assert reports_written or not with_reports
    markers = a[: F * M * 3].reshape(F, M, 3)
    conf = a[F * M * 3: F * M * 3 + F]
    verts = a[F * M * 3 + F: F * M * 3 + F + F * n * 3].reshape(F, n, 3)
    if not with_reports:
        return markers, conf, verts
    return markers, conf, verts, a[F * M * 3 + F + F * n * 3:].reshape(F, 4)


def test_embed_example_reproduces_python(tmp_path):
    from engine_bindings import learn_style  # the style the C# and WebAssembly drivers' tests use too
    exe = example_binary()
    style, _ = learn_style(tmp_path)
    other = sample.sequence(1, frames=40)  # another face (other proportions and mesh topology), same layout
    expected = style.apply(other)
    assert np.abs(expected.markers - other.markers).max() > 0.05
    write_markers(tmp_path / "markers.bin", other.markers, other.markers[other.neutral])
    write_mesh(tmp_path / "mesh.bin", other.rest_vertices, other.faces, other.marker_vertices)
    run = subprocess.run([exe, str(tmp_path / "style.cgps"), str(tmp_path / "markers.bin"),
                          str(tmp_path / "mesh.bin"), str(tmp_path / "out.bin")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "per frame median" in run.stdout and "p99" in run.stdout
    markers, conf, verts = read_output(tmp_path / "out.bin")
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)
    # Python's result meshes are float32 (EditSession's mesh_dtype default); the example writes float64, so
    # its mesh is checked against the same deformation in float64 to 1e-6 and against the result to float32
    # rounding.
    deformer = cgp.ThinShellDeformer(other.rest_vertices, other.faces, other.marker_vertices)
    np.testing.assert_allclose(verts, deformer.deform_sequence(expected.markers, dtype="float64"), rtol=0, atol=1e-6)
    np.testing.assert_allclose(verts, expected.mesh, rtol=2e-7, atol=1e-6)


def test_embed_example_with_keep_speech_motion_reproduces_python(tmp_path):
    """The engine path with a constraint: KeepSpeech shifted by the style's mean edit (cgp_gp_mean_edit +
    cgp_constraints_add_keep_offset), against StyleModel.apply with KeepSpeech(offset="style")."""
    exe = example_binary()
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in range(0, 60, 12):
        s.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    style = s.learn(max_iter=50)
    style.save(tmp_path / "style.cgps")
    other = sample.sequence(1, frames=40)
    expected = style.apply(other, [cgp.KeepSpeech(offset="style")])
    assert np.abs(expected.markers - style.apply(other, [cgp.KeepSpeech()]).markers).max() > 0.05
    write_markers(tmp_path / "markers.bin", other.markers, other.markers[other.neutral])
    write_mesh(tmp_path / "mesh.bin", other.rest_vertices, other.faces, other.marker_vertices)
    run = subprocess.run([exe, str(tmp_path / "style.cgps"), str(tmp_path / "markers.bin"),
                          str(tmp_path / "mesh.bin"), str(tmp_path / "out.bin"), "--keep-speech-motion"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    markers, conf, _ = read_output(tmp_path / "out.bin")
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)


def test_embed_example_refuses_bad_input(tmp_path):
    exe = example_binary()
    (tmp_path / "bad.cgps").write_bytes(b"CGPF" + b"\0" * 40)
    write_markers(tmp_path / "m.bin", np.zeros((2, 90, 3)), None)
    run = subprocess.run([exe, str(tmp_path / "bad.cgps"), str(tmp_path / "m.bin"), "-", str(tmp_path / "o.bin")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and "bad.cgps" in run.stderr


def test_embed_example_weights_path_reproduces_python(tmp_path):
    """An engine whose face is driven by morph-target weights (--rig: its shapes at the marker vertices):
    cgp_editor_set_rig + cgp_editor_edit_frame_weights frame by frame give cgp.Editor.edit_weights' weights,
    markers and confidence to 1e-6; a rig of another marker count is refused naming the file."""
    from engine_bindings import learn_style, rig_case
    exe = example_binary()
    style, path = learn_style(tmp_path)
    rig, weights, (w_ref, m_ref, conf_ref, _) = rig_case(style, tmp_path)
    run = subprocess.run([exe, str(path), str(weights), "-", str(tmp_path / "out.bin"), f"--rig={rig}"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "weights in and out" in run.stdout and "p99" in run.stdout
    blob = (tmp_path / "out.bin").read_bytes()
    assert blob[:4] == b"CGPV"
    F, K, M = struct.unpack_from("<III", blob, 4)
    a = np.frombuffer(blob, "<f8", offset=16)
    assert a.size == F * K + F * M * 3 + F
    np.testing.assert_allclose(a[:F * K].reshape(F, K), w_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[F * K:F * K + F * M * 3].reshape(F, M, 3), m_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[F * K + F * M * 3:], conf_ref, rtol=0, atol=1e-6)
    # a rig at another number of markers
    raw = bytearray(pathlib.Path(rig).read_bytes())
    struct.pack_into("<I", raw, 8, M - 1)
    (tmp_path / "small.bin").write_bytes(bytes(raw))
    small = tmp_path / "small.bin"
    run = subprocess.run([exe, str(path), str(weights), "-", str(tmp_path / "o2.bin"), f"--rig={small}"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and "small.bin" in run.stderr and not (tmp_path / "o2.bin").exists()
