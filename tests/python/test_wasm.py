"""The WebAssembly module (build-wasm/cgp_runtime.wasm through bindings/wasm/cgp.mjs, run under node by
`make test-wasm`): a style saved from Python, applied to the sample sequences, must reproduce
`StyleModel.apply` (markers, confidence) to 1e-6; the module must stay within 300 KB; bad input must raise
the right exception (CgpError with the cgp_status and the runtime's message, TypeError / RangeError naming
the argument)."""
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
DRIVER = REPO / "tests" / "wasm" / "test_wasm.mjs"
MAX_BYTES = 300 * 1024


def wasm_module():
    path = pathlib.Path(os.environ.get("CGP_WASM_MODULE") or REPO / "build-wasm" / "cgp_runtime.wasm")
    if shutil.which("node") is None or not path.is_file():
        pytest.skip(f"the WebAssembly module is not built ({path}) or node is missing: run `make test-wasm`")
    return path


def face_file(style, seq, out):
    """seq's rest mesh as a face file for the style, saved from Python (cgp.Face: float32 basis, the editor's
    default, as Python's own meshes)."""
    cgp.Face((seq.rest_vertices, seq.faces), seq.marker_vertices, style=style).save(out)
    return out


def node(*args):
    return subprocess.run(["node", "--no-warnings", str(DRIVER), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def style_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wasm")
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
    raw = bytearray(path.read_bytes())
    newer = bytearray(raw)
    newer[4] = 9  # container version 9, checksum fixed
    newer[-4:] = zlib.crc32(bytes(newer[:-4])).to_bytes(4, "little")
    (tmp_path / "newer.cgps").write_bytes(bytes(newer))
    damaged = bytearray(raw)
    damaged[len(damaged) // 2] ^= 0x40
    (tmp_path / "damaged.cgps").write_bytes(bytes(damaged))
    face = face_file(style, sample.sequence(0, frames=1), tmp_path / "own.cgpf")
    r = node("bad", module, path, tmp_path / "newer.cgps", tmp_path / "damaged.cgps", face)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout
    assert sum(ln.startswith("ok ") for ln in r.stdout.splitlines()) >= 15, r.stdout
