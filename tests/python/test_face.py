"""cgp.Face (face files, cgp_face of the C library): the editor on a face equals the editor on the same rest
mesh bit for bit (the engine runtime's path), the file round-trips through disk and bytes, and a face made
for another mesh or layout, or a damaged or newer file, is refused with a clear error."""
import struct
import zlib

import numpy as np
import pytest

import cgp
from cgp import errors, sample

F = 40


@pytest.fixture(scope="module")
def learnt():
    seq = sample.sequence(0, frames=F)
    s = cgp.EditSession(seq)
    wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
    for f in range(0, F, 10):
        s.edit(f, seq.markers[f] + wave * (1 + 0.02 * f))
    return seq, s.learn(max_iter=40)


@pytest.mark.parametrize("dtype", ["float32", "float64", "float16"])
def test_face_editor_equals_mesh_editor(learnt, tmp_path, dtype):
    seq, style = learnt
    mesh = (seq.rest_vertices, seq.faces)
    face = cgp.Face(mesh, seq.marker_vertices, style=style, dtype=dtype)
    assert (face.n_vertices, face.n_markers, face.n_faces) == (len(seq.rest_vertices), seq.n_markers,
                                                              len(seq.faces))
    face.save(tmp_path / "head.cgpf")
    back = cgp.load_face(tmp_path / "head.cgpf")
    assert back.dtype == dtype
    em = cgp.Editor(style, mesh=mesh, marker_vertices=seq.marker_vertices, dtype=dtype, threads=2)
    ef = cgp.Editor(style, face=back, threads=2)
    for cons in ([], [cgp.KeepSpeech()]):
        em.set_constraints(cons)
        ef.set_constraints(cons)
        m1, v1, c1, _ = em.edit_sequence(seq.markers, mesh=True)
        m2, v2, c2, _ = ef.edit_sequence(seq.markers, mesh=True)
        assert np.array_equal(m1, m2) and np.array_equal(v1, v2) and np.array_equal(c1, c2)
    # the face's own deformer against the thin shell of the same mesh
    H = seq.rest_vertices[seq.marker_vertices] + 0.01 * np.sin(np.arange(seq.n_markers))[:, None]
    ref = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices, dtype=dtype).deform(H)
    np.testing.assert_array_equal(back.deform(H), ref)
    assert cgp.Face.from_bytes(back.to_bytes()).to_bytes() == back.to_bytes()


def test_face_checks(learnt, tmp_path):
    seq, style = learnt
    mesh = (seq.rest_vertices, seq.faces)
    face = cgp.Face(mesh, seq.marker_vertices, style=style)
    face.check_style(style)
    face.check_mesh(mesh, seq.marker_vertices)
    V2 = seq.rest_vertices.copy()
    V2[7, 1] += 1e-9 * np.abs(V2).max()
    with pytest.raises(errors.InvalidArgumentError, match="vertex 7"):
        face.check_mesh((V2, seq.faces), seq.marker_vertices)
    mv = seq.marker_vertices.copy()
    mv[[0, 1]] = mv[[1, 0]]
    with pytest.raises(errors.InvalidArgumentError, match="marker 0"):
        face.check_mesh(mesh, mv)
    # a face for fewer markers is refused by the editor
    small = cgp.Face(mesh, seq.marker_vertices[:-1])
    with pytest.raises(errors.InvalidArgumentError, match="markers"):
        cgp.Editor(style, face=small)
    with pytest.raises(errors.InvalidArgumentError, match="not both"):
        cgp.Editor(style, mesh=mesh, marker_vertices=seq.marker_vertices, face=face)
    with pytest.raises(TypeError, match="cgp.Face"):
        cgp.Editor(style, face="head.cgpf")
    with pytest.raises(errors.InvalidArgumentError):
        cgp.Face(mesh, seq.marker_vertices, dtype="int8")
    # damaged, truncated and newer files
    data = bytearray(face.to_bytes())
    bad = bytearray(data)
    bad[len(bad) // 3] ^= 0x01
    with pytest.raises(errors.FileFormatError):
        cgp.Face.from_bytes(bytes(bad))
    with pytest.raises(errors.FileFormatError):
        cgp.Face.from_bytes(bytes(data[:-100]))
    newer = bytearray(data)
    newer[20:24] = struct.pack("<I", 7)
    newer[-4:] = struct.pack("<I", zlib.crc32(bytes(newer[:-4])))
    with pytest.raises(errors.FileVersionError, match="newer"):
        cgp.Face.from_bytes(bytes(newer))
    (tmp_path / "x.cgpf").write_bytes(bytes(bad))
    with pytest.raises(errors.FileFormatError, match="x.cgpf"):
        cgp.load_face(tmp_path / "x.cgpf")
    with pytest.raises(errors.Error):
        cgp.load_face(tmp_path / "missing.cgpf")


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_face_unit_free(learnt, scale):
    seq, _ = learnt
    V = seq.rest_vertices
    H = V[seq.marker_vertices] + 0.02 * np.cos(np.arange(seq.n_markers))[:, None] * np.abs(V).max()
    a = cgp.Face((V, seq.faces), seq.marker_vertices, dtype="float64").deform(H)
    b = cgp.Face((V * scale, seq.faces), seq.marker_vertices, dtype="float64").deform(H * scale)
    np.testing.assert_allclose(b / scale, a, rtol=1e-9, atol=1e-9 * np.abs(V).max())


def test_one_face_serves_every_style_of_its_layout(learnt, tmp_path):
    """A face saved for style A works with style B of the same marker layout (other edited frames, so another
    layout JSON as a whole): the engine ships one face with several styles; B on the face equals B on the mesh."""
    seq, style_a = learnt
    s = cgp.EditSession(seq)
    for f in (5, 17, 33):
        s.edit(f, seq.markers[f] * 1.01 + 0.02 * np.cos(np.arange(seq.n_markers))[:, None])
    style_b = s.learn(max_iter=40)
    assert list(style_b.edited_frames) != list(style_a.edited_frames)
    assert style_b._c_style().layout_json != style_a._c_style().layout_json
    mesh = (seq.rest_vertices, seq.faces)
    cgp.Face(mesh, seq.marker_vertices, style=style_a).save(tmp_path / "head.cgpf")
    face = cgp.load_face(tmp_path / "head.cgpf")
    face.check_style(style_b)
    ef = cgp.Editor(style_b, face=face)
    em = cgp.Editor(style_b, mesh=mesh, marker_vertices=seq.marker_vertices)
    m1, v1, _, _ = ef.edit_sequence(seq.markers, mesh=True)
    m2, v2, _, _ = em.edit_sequence(seq.markers, mesh=True)
    assert np.array_equal(m1, m2) and np.array_equal(v1, v2)
    assert not np.allclose(m1, cgp.Editor(style_a, face=face).edit_sequence(seq.markers)[0])
