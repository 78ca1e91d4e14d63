"""The C# binding (bindings/csharp, built and run under Mono by `make test-csharp`): a style saved from Python,
loaded by C# from a file and from bytes and applied to another face's sequence (its mesh from a face file
saved from Python, cgp.Face), must reproduce
`StyleModel.apply` (markers, confidence, mesh) to 1e-6; its struct mirrors must match the C compiler's; and
bad input must raise the right exception (CgpException with the cgp_status and message, or the .NET argument
exceptions naming the argument)."""
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import cgp
from cgp import sample
from engine_bindings import (assert_weight_spaces_match, assert_weights_match, bad_style_files, cancel_case,
                             check_cancel_output, check_constrained_apply, check_driver_run, face_file, learn_style,
                             read_output, rig_case, weight_space_case, write_markers)

REPO = pathlib.Path(__file__).resolve().parents[2]


def csharp_build():
    """The folder with Cgp.dll, CgpTest.exe, abi.txt and the native library (CGP_CSHARP_DIR, else build-csharp)."""
    d = pathlib.Path(os.environ.get("CGP_CSHARP_DIR") or REPO / "build-csharp")
    if shutil.which("mono") is None or not (d / "CgpTest.exe").is_file():
        pytest.skip(f"the C# binding is not built ({d / 'CgpTest.exe'}) or mono is missing: run `make test-csharp`")
    return d


def run(d, *args):
    env = dict(os.environ)
    native = os.environ.get("CGP_CSHARP_NATIVE_DIR") or str(d)
    env["LD_LIBRARY_PATH"] = native + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    return subprocess.run(["mono", str(d / "CgpTest.exe"), *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


@pytest.fixture(scope="module")
def style_file(tmp_path_factory):
    return learn_style(tmp_path_factory.mktemp("csharp"))


def test_struct_layouts_match_the_c_compiler():
    d = csharp_build()
    r = run(d, "abi", d / "abi.txt")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout and "ok cgp_editor_opts_default" in r.stdout


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_csharp_applies_a_python_style_like_python(style_file, tmp_path, precision):
    d = csharp_build()
    style, path = style_file
    other = sample.sequence(1, frames=40)  # another face (proportions, mesh), same layout
    expected = style.apply(other)
    assert np.abs(expected.markers - other.markers).max() > 0.05  # the style does something
    write_markers(tmp_path / "markers.bin", other.markers, other.markers[other.neutral])
    # the face's basis in float32, the editor's default (as Python's), whichever the vertices' type
    face = face_file(style, other, tmp_path / "other.cgpf")
    args = ["apply", path, tmp_path / "markers.bin", face, tmp_path / "out.bin"]
    r = run(d, *(args + (["f32"] if precision == "f32" else [])))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "applied to 40 frames" in r.stdout
    markers, conf, verts = read_output(tmp_path / "out.bin", reports_written=False)
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)
    # Python's result mesh: float32 vertices of the float32 basis (cgp.ThinShellDeformer's default)
    deformer = cgp.ThinShellDeformer(other.rest_vertices, other.faces, other.marker_vertices)
    if precision == "f64":  # float64 output of the float32 basis: the same deformation in float64 to 1e-6
        reference = deformer.deform_sequence(expected.markers, dtype="float64")
        np.testing.assert_allclose(verts, reference, rtol=0, atol=1e-6)
    else:  # float32 output: Python's float32 mesh to float32 rounding
        np.testing.assert_allclose(verts, expected.mesh, rtol=2e-7, atol=1e-6)


def test_csharp_markers_only_on_the_style_face(style_file, tmp_path):
    d = csharp_build()
    style, path = style_file
    seq = sample.sequence(0, frames=25)
    expected = style.apply(seq)
    write_markers(tmp_path / "markers.bin", seq.markers, None)
    r = run(d, "apply", path, tmp_path / "markers.bin", "-", tmp_path / "out.bin")
    assert r.returncode == 0, r.stdout + r.stderr
    markers, conf, verts = read_output(tmp_path / "out.bin", reports_written=False)
    assert verts.size == 0
    np.testing.assert_allclose(markers, expected.markers, rtol=0, atol=1e-6)
    np.testing.assert_allclose(conf, expected.confidence, rtol=0, atol=1e-6)


def test_csharp_bad_input_raises_the_right_exceptions(style_file, tmp_path):
    d = csharp_build()
    style, path = style_file
    newer, damaged = bad_style_files(path, tmp_path)
    face = face_file(style, sample.sequence(0, frames=1), tmp_path / "own.cgpf")
    r = run(d, "bad", path, newer, damaged, face)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("ok ")]
    assert len(lines) >= 20, r.stdout
    assert "ok newer file: CgpException" in r.stdout and "ok damaged file: CgpException" in r.stdout


def test_csharp_weights_path_like_python(style_file, tmp_path):
    """A rig's weights through C#'s Editor.SetRig / EditSequenceWeights (with reports: the rig's residual),
    against cgp.Editor.edit_weights."""
    d = csharp_build()
    style, path = style_file
    rig, weights, reference = rig_case(style, tmp_path)
    r = run(d, "weights", path, rig, weights, tmp_path / "out.bin", tmp_path / "reports.bin")
    check_driver_run(r, 7, says="weights path applied to 30 frames")
    assert_weights_match(tmp_path / "out.bin", tmp_path / "reports.bin", reference)


@pytest.mark.parametrize("case", ["markers", "high level"])
@pytest.mark.parametrize("mesh", [False, True], ids=["markers only", "mesh"])
def test_csharp_constraints_and_reports_like_python(style_file, tmp_path, case, mesh):
    """A ConstraintSet (presets by layout role, names, ranges, trajectories, Keep with the style's offset,
    Regions, Timeline) on another face, with per-frame reports: markers, confidence, guard, variance, novelty
    and each constraint's residual / weight / met against StyleModel.apply with the same cgp constraints."""
    d = csharp_build()
    style, path = style_file
    check_constrained_apply(lambda *files: run(d, "constrained", path, *files), style, tmp_path, case, mesh, "text")


def test_csharp_progress_and_cancellation(style_file, tmp_path):
    """IProgress<double> hears each block of 256 frames; a CancellationToken cancelled in the first callback
    stops the call there (OperationCanceledException; later frames never written); a token cancelled before
    the call and an exception in the handler stop it too; a call on the editor from its own handler is refused
    with a message saying so (not "one thread at a time"); the editor then gives its earlier results."""
    d = csharp_build()
    _, path = style_file
    markers = cancel_case(tmp_path)
    r = run(d, "cancel", path, markers)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    for name in ("cancelled from progress", "cancelled before the call", "exception from progress",
                 "re-entered from progress", "editor after cancellation"):
        assert f"ok {name}" in r.stdout, r.stdout
    check_cancel_output(r.stdout)


def test_csharp_bad_constraints_raise_the_right_exceptions(style_file):
    d = csharp_build()
    _, path = style_file
    r = run(d, "badconstraints", path)
    check_driver_run(r, 17)


@pytest.fixture(scope="module", params=[None, "gain"], ids=["low-rank", "gain"])
def rig_style_case(tmp_path_factory, request):
    return weight_space_case(tmp_path_factory.mktemp("weight_space"), model=request.param)


def test_csharp_weight_spaces_like_python(rig_style_case, tmp_path):
    """Editor.SetWeightSpace in each space (the style's, markers, weights, both) on a rig take, against
    StyleModel.apply(space=...).weights; bad spaces and a rig of another shape count refused."""
    d = csharp_build()
    style_path, rig, weights, refs = rig_style_case
    r = run(d, "weightspace", style_path, rig, weights, tmp_path / "ws")
    check_driver_run(r, 3, says="weight spaces applied to 90 frames")
    assert_weight_spaces_match(tmp_path / "ws", refs)
