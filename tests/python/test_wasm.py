"""The WebAssembly module (build-wasm/cgp_runtime.wasm through bindings/wasm/cgp.mjs, run under node by
`make test-wasm`): a style saved from Python, applied to the sample sequences, must reproduce
`StyleModel.apply` (markers, confidence) to 1e-6; the module must stay within 300 KB; bad input must raise
the right exception (CgpError with the cgp_status and the runtime's message, TypeError / RangeError naming
the argument)."""
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import cgp
from cgp import sample
from engine_bindings import (assert_weight_spaces_match, assert_weights_match, bad_style_files, cancel_case,
                             check_cancel_output, check_constrained_apply, check_driver_run, face_file, face_size,
                             learn_style, read_output, rig_case, weight_space_case, write_markers)

REPO = pathlib.Path(__file__).resolve().parents[2]
DRIVER = REPO / "tests" / "wasm" / "test_wasm.mjs"
MAX_BYTES = 300 * 1024


def wasm_module():
    path = pathlib.Path(os.environ.get("CGP_WASM_MODULE") or REPO / "build-wasm" / "cgp_runtime.wasm")
    if shutil.which("node") is None or not path.is_file():
        pytest.skip(f"the WebAssembly module is not built ({path}) or node is missing: run `make test-wasm`")
    return path


def node(*args):
    return subprocess.run(["node", "--no-warnings", str(DRIVER), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def style_file(tmp_path_factory):
    return learn_style(tmp_path_factory.mktemp("wasm"))


def test_module_size():
    size = wasm_module().stat().st_size
    print(f"cgp_runtime.wasm: {size} bytes ({size / 1024:.1f} KB)")
    assert 0 < size <= MAX_BYTES


@pytest.mark.parametrize("face", ["own face", "another face"])
def test_wasm_applies_a_python_style_like_python(style_file, tmp_path, face):
    module = wasm_module()
    style, path = style_file
    seq = sample.sequence(0, frames=30) if face == "own face" else sample.sequence(1, frames=40)
    expected = style.apply(seq)
    assert np.abs(expected.markers - seq.markers).max() > 0.05  # the style does something
    write_markers(tmp_path / "markers.bin", seq.markers, None if face == "own face" else seq.markers[seq.neutral])
    r = node("apply", module, path, tmp_path / "markers.bin", tmp_path / "out.bin")
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"applied to {len(seq.markers)} frames" in r.stdout
    markers, conf, verts = read_output(tmp_path / "out.bin", reports_written=False)
    assert verts.size == 0
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)


@pytest.mark.parametrize("vertex_type", ["float32", "float64"])
def test_wasm_mesh_from_a_face_file_like_python(style_file, tmp_path, vertex_type):
    module = wasm_module()
    style, path = style_file
    seq = sample.sequence(1, frames=25)  # another face and mesh
    expected = style.apply(seq)
    face = face_file(style, seq, tmp_path / "other.cgpf")
    write_markers(tmp_path / "markers.bin", seq.markers, seq.markers[seq.neutral])
    r = node("apply", module, path, tmp_path / "markers.bin", tmp_path / "out.bin", face, vertex_type)
    assert r.returncode == 0, r.stdout + r.stderr
    markers, conf, verts = read_output(tmp_path / "out.bin", reports_written=False)
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)
    if vertex_type == "float64":
        deformer = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
        np.testing.assert_allclose(verts, deformer.deform_sequence(expected.markers, dtype="float64"),
                                   rtol=0, atol=1e-6)
    else:  # Python's own result mesh is float32
        np.testing.assert_allclose(verts, expected.mesh, rtol=2e-7, atol=1e-6)


def test_wasm_bad_input_raises_the_right_exceptions(style_file, tmp_path):
    module = wasm_module()
    style, path = style_file
    newer, damaged = bad_style_files(path, tmp_path)
    face = face_file(style, sample.sequence(0, frames=1), tmp_path / "own.cgpf")
    r = node("bad", module, path, newer, damaged, face)
    check_driver_run(r, 15)


@pytest.mark.parametrize("case", ["markers", "high level"])
@pytest.mark.parametrize("mesh", [False, True], ids=["markers only", "mesh"])
def test_wasm_constraints_and_reports_like_python(style_file, tmp_path, case, mesh):
    """editor.setConstraints with the cgp.constraints JSON (what the studio page sends) on another face, with
    reports: markers, confidence, guard, variance, novelty and each constraint's residual / weight / met
    against StyleModel.apply with the same constraints, to 1e-6."""
    module = wasm_module()
    style, path = style_file
    # the module's portable float32-basis kernel rounds differently from native's AVX2 one (~2e-8 relative):
    # the mesh to 1e-6 of the face's size
    check_constrained_apply(lambda *files: node("constrained", module, path, *files), style, tmp_path, case, mesh,
                            "json", mesh_atol=lambda seq: 1e-6 * face_size(seq.rest_vertices))


def test_wasm_weights_path_like_python(style_file, tmp_path):
    """createRig / setRig / editSequenceWeights (with the rig's residual per frame) against
    cgp.Editor.edit_weights."""
    module = wasm_module()
    style, path = style_file
    rig, weights, reference = rig_case(style, tmp_path)
    r = node("weights", module, path, rig, weights, tmp_path / "out.bin", tmp_path / "reports.bin")
    check_driver_run(r, 5, says="weights path applied to 30 frames")
    assert_weights_match(tmp_path / "out.bin", tmp_path / "reports.bin", reference)


def test_wasm_progress_and_cancellation(style_file, tmp_path):
    """progress(fraction) hears each block of 256 frames; a true return in the first callback stops the call
    there (CgpError -6; later frames never written); an AbortSignal aborted in or before the call and an
    exception in the callback stop it too; the editor then gives its earlier results."""
    module = wasm_module()
    _, path = style_file
    r = node("cancel", module, path, cancel_case(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    for name in ("cancelled from progress", "cancelled by an AbortSignal", "cancelled before the call",
                 "exception from progress", "editor after cancellation",
                 "progress callback re-entering the editor refused"):
        assert f"ok {name}" in r.stdout, r.stdout
    check_cancel_output(r.stdout)


def test_wasm_bad_constraints_raise_the_right_exceptions(style_file):
    module = wasm_module()
    _, path = style_file
    r = node("badconstraints", module, path)
    check_driver_run(r, 19)


@pytest.fixture(scope="module", params=[None, "gain"], ids=["low-rank", "gain"])
def rig_style_case(tmp_path_factory, request):
    return weight_space_case(tmp_path_factory.mktemp("weight_space"), model=request.param)


def test_wasm_weight_spaces_like_python(rig_style_case, tmp_path):
    """setWeightSpace in each space (the style's, markers, weights, both) on a rig take, against
    StyleModel.apply(space=...).weights; bad spaces and a rig of another shape count refused."""
    module = wasm_module()
    style_path, rig, weights, refs = rig_style_case
    r = node("weightspace", module, style_path, rig, weights, tmp_path / "ws")
    check_driver_run(r, 5, says="weight spaces applied to 90 frames")
    assert_weight_spaces_match(tmp_path / "ws", refs)
