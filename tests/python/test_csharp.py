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
import zlib

import numpy as np
import pytest

import cgp
from cgp import sample
from test_embed import read_output, write_markers

REPO = pathlib.Path(__file__).resolve().parents[2]


def csharp_build():
    """The folder with Cgp.dll, CgpTest.exe, abi.txt and the native library (CGP_CSHARP_DIR, else build-csharp)."""
    d = pathlib.Path(os.environ.get("CGP_CSHARP_DIR") or REPO / "build-csharp")
    if shutil.which("mono") is None or not (d / "CgpTest.exe").is_file():
        pytest.skip(f"the C# binding is not built ({d / 'CgpTest.exe'}) or mono is missing: run `make test-csharp`")
    return d


def face_file(style, seq, out):
    """seq's rest mesh as a face file for the style, saved from Python (cgp.Face: float32 basis, the editor's
    default, as Python's own meshes)."""
    cgp.Face((seq.rest_vertices, seq.faces), seq.marker_vertices, style=style).save(out)
    return out


def run(d, *args):
    env = dict(os.environ)
    native = os.environ.get("CGP_CSHARP_NATIVE_DIR") or str(d)
    env["LD_LIBRARY_PATH"] = native + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    return subprocess.run(["mono", str(d / "CgpTest.exe"), *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


@pytest.fixture(scope="module")
def style_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("csharp")
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in range(0, 60, 12):
        e = seq.markers[f].copy()
        e[:40, 1] += 0.7
        e[40:, 0] -= 0.4
        s.edit(f, e)
    style = s.learn(max_iter=50)
    style.save(tmp / "style.cgps")
    return style, tmp / "style.cgps"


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
    raw = bytearray(path.read_bytes())
    newer = bytearray(raw)
    newer[4] = 9  # container version 9, checksum fixed
    newer[-4:] = zlib.crc32(bytes(newer[:-4])).to_bytes(4, "little")
    (tmp_path / "newer.cgps").write_bytes(bytes(newer))
    damaged = bytearray(raw)
    damaged[len(damaged) // 2] ^= 0x40  # one flipped bit: the CRC catches it
    (tmp_path / "damaged.cgps").write_bytes(bytes(damaged))
    face = face_file(style, sample.sequence(0, frames=1), tmp_path / "own.cgpf")
    r = run(d, "bad", path, tmp_path / "newer.cgps", tmp_path / "damaged.cgps", face)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("ok ")]
    assert len(lines) >= 20, r.stdout
    assert "ok newer file: CgpException" in r.stdout and "ok damaged file: CgpException" in r.stdout


def test_csharp_weights_path_like_python(style_file, tmp_path):
    """A rig's weights through C#'s Editor.SetRig / EditSequenceWeights, against cgp.Editor.edit_weights."""
    import struct
    d = csharp_build()
    style, path = style_file
    seq = sample.sequence(0, frames=2)
    V, faces, mv = seq.rest_vertices, seq.faces, seq.marker_vertices
    size = np.sqrt(((V - V.mean(0)) ** 2).sum(1).mean())  # the face's own scale: no absolute length
    rng = np.random.default_rng(17)
    K = 8
    centres = V[mv[rng.choice(len(mv), K, replace=False)]]
    dirs = rng.standard_normal((K, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    bump = np.exp(-((V[None] - centres[:, None]) ** 2).sum(-1) / (2 * (0.25 * size) ** 2))
    D = 0.1 * size * bump[..., None] * dirs[:, None, :]
    rig = cgp.Rig(V, faces, [f"shape{k}" for k in range(K)], D, marker_vertices=mv)
    t = np.arange(30)[:, None]
    W = 0.5 + 0.4 * np.sin(0.2 * t + np.arange(K)[None])
    ed = cgp.Editor(style, target_neutral=V[mv])
    ed.set_rig(rig)
    w_ref, m_ref, _, conf_ref, _ = ed.edit_weights(W)
    assert np.abs(w_ref - W).max() > 1e-3  # the style changed the weights
    neutral, deltas = V[mv], D[:, mv]
    with open(tmp_path / "rig.bin", "wb") as f:
        f.write(b"CGPG" + struct.pack("<III", K, len(mv), 0))
        for a in (neutral, deltas, np.zeros(K), np.ones(K)):
            f.write(np.ascontiguousarray(a, "<f8").tobytes())
    with open(tmp_path / "weights.bin", "wb") as f:
        f.write(b"CGPW" + struct.pack("<III", len(W), K, 0) + np.ascontiguousarray(W, "<f8").tobytes())
    r = run(d, "weights", path, tmp_path / "rig.bin", tmp_path / "weights.bin", tmp_path / "out.bin")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout and "weights path applied to 30 frames" in r.stdout
    assert sum(ln.startswith("ok ") for ln in r.stdout.splitlines()) >= 6, r.stdout
    blob = (tmp_path / "out.bin").read_bytes()
    assert blob[:4] == b"CGPV"
    F, K2, M = struct.unpack_from("<III", blob, 4)
    a = np.frombuffer(blob, "<f8", offset=16)
    np.testing.assert_allclose(a[:F * K].reshape(F, K), w_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[F * K:F * K + F * M * 3].reshape(F, M, 3), m_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[F * K + F * M * 3:], conf_ref, rtol=0, atol=1e-6)
