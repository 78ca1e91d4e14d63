"""File formats: native npz, C3D, marker CSV, OBJ and glb round trips, malformed files, atomic writes."""
import os

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import FileFormatError, FileVersionError, InvalidArgumentError


def _names(M):
    return [f"mk{i:03d}" for i in range(M)]


def make_seq(rng, F=6, M=90, n=None, per_frame=False, units="mm", regions=True, fps=30.0, neutral=1):
    lay = cgp.MarkerLayout.default() if (M == 90 and regions) else cgp.MarkerLayout(_names(M))
    markers = rng.normal(size=(F, M, 3)) * 40.0 + 100.0
    mesh = mv = None
    if n is not None:
        V = rng.normal(size=(F, n, 3) if per_frame else (n, 3))
        faces = rng.integers(0, n, size=(2 * n, 3))
        mesh, mv = (V, faces), rng.integers(0, n, size=M)
    return cgp.Sequence(markers, lay, fps, mesh=mesh, marker_vertices=mv, neutral=neutral, units=units)


def same_seq(a, b, atol=1e-12, rtol=0.0, layout=True):
    assert a.n_frames == b.n_frames and a.n_markers == b.n_markers
    np.testing.assert_allclose(b.markers, a.markers, atol=atol, rtol=rtol)
    assert b.layout.names == a.layout.names
    if layout:
        assert b.layout == a.layout
    assert b.units == a.units
    assert b.fps == pytest.approx(a.fps, rel=1e-12)


def files_in(folder):
    return sorted(os.listdir(folder))


# ------------------------------------------------------------------ native npz

@pytest.mark.parametrize("mesh", ["none", "rest", "frames"])
def test_npz_round_trip(tmp_path, rng, mesh):
    seq = make_seq(rng, n=None if mesh == "none" else 120, per_frame=mesh == "frames", units="cm")
    p = tmp_path / "s.npz"
    seq.save(p)
    back = cgp.load_sequence(p)
    same_seq(seq, back)
    assert back.neutral == seq.neutral == 1
    assert back.has_mesh == seq.has_mesh
    if seq.has_mesh:
        np.testing.assert_array_equal(back.mesh_vertices, seq.mesh_vertices)
        np.testing.assert_array_equal(back.faces, seq.faces)
        np.testing.assert_array_equal(back.marker_vertices, seq.marker_vertices)
    # the file holds the documented fields, read back with plain numpy
    with np.load(p) as z:
        assert str(z["format"]) == "cgp.sequence" and int(z["version"]) == fm.FORMAT_VERSION
        assert str(z["units"]) == "cm"
        np.testing.assert_array_equal(z["markers"], seq.markers)


def test_npz_unassigned_regions_and_layout_option(tmp_path, rng):
    seq = make_seq(rng, M=5, regions=False)
    p = tmp_path / "s.npz"
    fm.save_npz(seq, p, compress=True)
    back = cgp.load_sequence(p)
    assert not back.layout.has_regions and back.layout.names == seq.layout.names
    names = list(seq.layout.names)[::-1]
    lay = cgp.MarkerLayout(names, ["mouth"] * 5)
    back = cgp.load_sequence(p, layout=lay)
    assert back.layout == lay
    np.testing.assert_array_equal(back.markers, seq.markers[:, ::-1])
    lp = tmp_path / "layout.json"
    lp.write_text(lay.to_json())
    assert cgp.load_sequence(p, layout=lp).layout == lay  # a layout file, as a CLI --layout gives
    lp.write_text('{"names": ["a", "a"]}')
    with pytest.raises(FileFormatError, match="layout.json: names: marker 'a' appears twice"):
        cgp.load_sequence(p, layout=lp)
    with pytest.raises(InvalidArgumentError, match="missing in the file"):
        cgp.load_sequence(p, layout=cgp.MarkerLayout(["a", "b", "c", "d", "e"]))


def _rewrite_npz(src, dst, drop=(), **replace):
    with np.load(src) as z:
        d = {k: z[k] for k in z.files if k not in drop}
    d.update(replace)
    np.savez(dst, **d)


def test_npz_newer_version_and_missing_fields(tmp_path, rng):
    seq = make_seq(rng, n=50)
    p = tmp_path / "s.npz"
    seq.save(p)
    q = tmp_path / "q.npz"
    _rewrite_npz(p, q, version=np.array(fm.FORMAT_VERSION + 1))
    with pytest.raises(FileVersionError, match="newer"):
        cgp.load_sequence(q)
    for field in ("markers", "layout", "fps", "units", "faces"):
        _rewrite_npz(p, q, drop=(field,))
        with pytest.raises(FileFormatError, match=f"q.npz.*'{field}' is missing"):
            cgp.load_sequence(q)
    _rewrite_npz(p, q, drop=("format",))
    with pytest.raises(FileFormatError, match="not a cgp sequence file"):
        cgp.load_sequence(q)
    _rewrite_npz(p, q, markers=np.zeros((3, 4, 3)))
    with pytest.raises(FileFormatError, match="inconsistent fields.*markers"):
        cgp.load_sequence(q)
    _rewrite_npz(p, q, layout=np.array("{not json"))
    with pytest.raises(FileFormatError, match="field 'layout'"):
        cgp.load_sequence(q)


def test_npz_truncated(tmp_path, rng):
    seq = make_seq(rng, n=50, per_frame=True)
    p = tmp_path / "s.npz"
    seq.save(p)
    data = p.read_bytes()
    for cut in (0, 20, len(data) // 2, len(data) - 10):
        t = tmp_path / "t.npz"
        t.write_bytes(data[:cut])
        with pytest.raises(FileFormatError, match="t.npz"):
            cgp.load_sequence(t)
    with pytest.raises(cgp.errors.FileError, match="no such file"):
        cgp.load_sequence(tmp_path / "absent.npz")


# ------------------------------------------------------------------ C3D

def test_c3d_round_trip(tmp_path, rng):
    ezc3d = pytest.importorskip("ezc3d")
    seq = make_seq(rng, units="cm", fps=120.0, neutral=0)
    p = tmp_path / "s.c3d"
    seq.save(p)
    back = cgp.load_sequence(p)
    # C3D stores float32: relative precision 6e-8; names and regions kept (roles are not stored in C3D)
    same_seq(seq, back, rtol=1e-6, layout=False)
    assert back.layout.regions == seq.layout.regions
    # independent read with ezc3d: the standard fields
    c = ezc3d.c3d(str(p))
    P = c["parameters"]["POINT"]
    assert P["UNITS"]["value"][0] == "cm"
    assert P["RATE"]["value"][0] == 120.0
    assert [s.strip() for s in P["LABELS"]["value"]] == list(seq.layout.names)
    np.testing.assert_allclose(c["data"]["points"][:3].transpose(2, 1, 0), seq.markers, rtol=1e-6)


def test_c3d_more_than_255_markers_uses_labels2(tmp_path, rng):
    ezc3d = pytest.importorskip("ezc3d")
    seq = make_seq(rng, F=3, M=300, units="m")
    p = tmp_path / "big.c3d"
    seq.save(p)
    P = ezc3d.c3d(str(p))["parameters"]["POINT"]
    assert len(P["LABELS"]["value"]) == 255 and len(P["LABELS2"]["value"]) == 45
    back = cgp.load_sequence(p)
    same_seq(seq, back, rtol=1e-6)
    assert not back.layout.has_regions


def _ezc3d_file(path, names, X, rate, units):
    import ezc3d
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([rate])
    c["parameters"]["POINT"]["LABELS"]["value"] = names
    pts = np.ones((4, len(names), X.shape[0]))
    pts[:3] = X.transpose(2, 1, 0)
    c["data"]["points"] = pts
    if units is not None:
        c.add_parameter("POINT", "UNITS", [units])
    c.write(str(path))


def test_c3d_written_by_ezc3d_units_gaps(tmp_path, rng):
    pytest.importorskip("ezc3d")
    X = rng.normal(size=(10, 4, 3))
    X[3:5, 2] = np.nan  # a gap in marker c
    p = tmp_path / "g.c3d"
    _ezc3d_file(p, ["a", "b", "c", "d"], X, 60.0, "m")
    with pytest.raises(FileFormatError, match="marker 'c' is missing at frame 3"):
        cgp.load_sequence(p)
    s = cgp.load_sequence(p, missing="interpolate")
    assert s.units == "m" and s.fps == 60.0 and s.layout.names == ("a", "b", "c", "d")
    t = np.arange(10)
    ok = ~np.isnan(X[:, 2, 0])
    for d in range(3):
        np.testing.assert_allclose(s.markers[:, 2, d], np.interp(t, t[ok], X[ok, 2, d]), rtol=1e-6, atol=1e-6)
    Y = np.nan_to_num(X)
    q = tmp_path / "nounits.c3d"
    _ezc3d_file(q, ["a", "b", "c", "d"], Y, 60.0, None)
    with pytest.raises(FileFormatError, match="POINT:UNITS is missing"):
        cgp.load_sequence(q)
    assert cgp.load_sequence(q, units="mm").units == "mm"


def test_c3d_truncated_and_garbage(tmp_path, rng):
    pytest.importorskip("ezc3d")
    seq = make_seq(rng, F=20, M=30)
    p = tmp_path / "s.c3d"
    seq.save(p)
    data = p.read_bytes()
    for cut in (100, 600, len(data) // 2, len(data) - 600):
        t = tmp_path / "t.c3d"
        t.write_bytes(data[:cut])
        with pytest.raises(FileFormatError, match="t.c3d"):
            cgp.load_sequence(t)
    g = tmp_path / "g.c3d"
    g.write_bytes(b"not a c3d file " * 100)
    with pytest.raises(FileFormatError, match="g.c3d"):
        cgp.load_sequence(g)


# ------------------------------------------------------------------ marker CSV

def test_csv_round_trip(tmp_path, rng):
    seq = make_seq(rng, units="cm", fps=59.94)
    p = tmp_path / "m.csv"
    seq.save(p)
    back = cgp.load_sequence(p)
    same_seq(seq, back, layout=False)  # 17 digits: exact
    assert not back.layout.has_regions
    lines = p.read_text().splitlines()
    assert "# units: cm" in lines
    header = next(line for line in lines if not line.startswith("#"))
    assert header.split(",")[:4] == ["frame", "brow_inner_L_x", "brow_inner_L_y", "brow_inner_L_z"]
    # regions come back through a layout
    assert cgp.load_sequence(p, layout=seq.layout).layout == seq.layout


def test_csv_without_lead_column_and_with_time(tmp_path):
    X = np.arange(2 * 2 * 3, dtype=float).reshape(2, 2, 3) / 7
    rows = [",".join(repr(float(v)) for v in X[f].ravel()) for f in range(2)]
    p = tmp_path / "plain.csv"
    p.write_text("a_x,a_y,a_z,b_x,b_y,b_z\n" + "\n".join(rows) + "\n")
    with pytest.raises(InvalidArgumentError, match="pass fps="):
        cgp.load_sequence(p)
    s = cgp.load_sequence(p, fps=25, units="m")
    np.testing.assert_allclose(s.markers, X, rtol=1e-15)
    assert s.layout.names == ("a", "b") and s.fps == 25 and s.units == "m"
    q = tmp_path / "timed.csv"
    q.write_text("# units: mm\ntime,a_x,a_y,a_z,b_x,b_y,b_z\n"
                 + "\n".join(f"{f / 50!r}," + rows[f] for f in range(2)) + "\n")
    s = cgp.load_sequence(q)
    assert s.fps == pytest.approx(50.0) and s.units == "mm"
    r = tmp_path / "fps.csv"
    r.write_text("# fps: 30\n" + p.read_text())
    assert cgp.load_sequence(r).fps == 30.0
    with pytest.raises(InvalidArgumentError, match="fps=25"):
        cgp.load_sequence(r, fps=25)
    with pytest.raises(InvalidArgumentError, match="units"):
        cgp.load_sequence(q, units="cm")


@pytest.mark.parametrize("body,match", [
    ("frame,a_x,a_y,a_z\n0,1,2,3\n1,1,2\n", "line 4: 3 fields"),
    ("frame,a_x,a_y,a_z\n0,1,oops,3\n", r"line 3, column 3 \(a_y\): 'oops' is not a number"),
    ("frame,a_x,a_y,a_q\n0,1,2,3\n", "line 2, column 2: expected 'name_x,name_y,name_z'"),
    ("frame,a_x,a_y\n0,1,2\n", "three per marker"),
    ("frame,a_x,a_y,a_z\n", "no data rows"),
    ("# only a comment\n", "no header"),
    ("frame,a_x,a_y,a_z,a_x,a_y,a_z\n0,1,2,3,4,5,6\n", "appears twice"),
    ("frame,a_x,a_y,a_z\n0,1,,3\n", "marker 'a' has an empty"),
    # attack 10: the frame (or, with '# fps:', the time) column was never read, so rows out of order or
    # repeated were taken in file order, silently moving frames in time
    ("frame,a_x,a_y,a_z\n1,1,2,3\n0,1,2,3\n2,1,2,3\n", r"line 4, column 1 \(frame\): 0 does not follow 1"),
    ("frame,a_x,a_y,a_z\n0,1,2,3\n0,1,2,3\n", r"line 4, column 1 \(frame\): 0 does not follow 0"),
    ("frame,a_x,a_y,a_z\n0,1,2,3\n1.5,1,2,3\n", r"line 4, column 1 \(frame\): '1.5' is not a frame number"),
    ("time,a_x,a_y,a_z\n0.1,1,2,3\n0.0,1,2,3\n", r"line 4, column 1 \(time\): 0 does not follow 0.1"),
    # attack 10: of two '# units:' (or '# fps:') lines the last won silently: the take read in metres, 1000x
    ("# units: mm\n# units: m\nframe,a_x,a_y,a_z\n0,1,2,3\n", r"line 3: '# units: m' contradicts '# units: mm'"),
    ("# fps: 60\nframe,a_x,a_y,a_z\n0,1,2,3\n", r"line 2: '# fps: 60' contradicts '# fps: 30'"),
])
def test_csv_malformed(tmp_path, body, match):
    p = tmp_path / "bad.csv"
    p.write_text("# fps: 30\n" + body)
    with pytest.raises(FileFormatError, match=match) as e:
        cgp.load_sequence(p)
    assert "bad.csv" in str(e.value)


def test_csv_truncated_file(tmp_path, rng):
    seq = make_seq(rng, M=4, regions=False)
    p = tmp_path / "m.csv"
    seq.save(p)
    data = p.read_text()
    t = tmp_path / "t.csv"
    t.write_text(data[: len(data) - 15])
    with pytest.raises(FileFormatError, match=r"t.csv: truncated"):
        cgp.load_sequence(t)
    lines = data.splitlines(keepends=True)
    t.write_text("".join(lines[:-2]))  # whole rows missing
    with pytest.raises(FileFormatError, match=r"t.csv: truncated: '# frames: 6' but 4 data rows"):
        cgp.load_sequence(t)
    t.write_text(data[: len(data) - len(lines[-1]) // 2])  # cut inside the last row: fewer fields
    with pytest.raises(FileFormatError, match=r"t.csv: line 11: \d+ fields, the header has 13"):
        cgp.load_sequence(t)


def test_csv_interpolates_gaps(tmp_path):
    p = tmp_path / "gap.csv"
    p.write_text("# fps: 10\nframe,a_x,a_y,a_z\n0,0,0,0\n1,,,\n2,2,4,6\n")
    s = cgp.load_sequence(p, missing="interpolate")
    np.testing.assert_allclose(s.markers[1, 0], [1, 2, 3])


# ------------------------------------------------------------------ OBJ

def test_obj_round_trip_and_mesh_sequence(tmp_path, rng):
    V = rng.normal(size=(3, 25, 3)) * 10
    faces = rng.integers(0, 25, size=(40, 3))
    paths = fm.save_mesh_sequence(tmp_path / "seq", V, faces)
    assert [os.path.basename(p) for p in paths] == ["frame_0000.obj", "frame_0001.obj", "frame_0002.obj"]
    for f, p in enumerate(paths):
        Vr, Fr = fm.read_obj(p)
        np.testing.assert_allclose(Vr, V[f], rtol=1e-8, atol=1e-8)
        np.testing.assert_array_equal(Fr, faces)
    paths = fm.save_mesh_sequence(str(tmp_path / "f_%02d.obj"), V, faces, start=5)
    assert [os.path.basename(p) for p in paths] == ["f_05.obj", "f_06.obj", "f_07.obj"]
    seq = cgp.Sequence(rng.normal(size=(3, 2, 3)), cgp.MarkerLayout(["a", "b"]), 30, mesh=(V, faces),
                       marker_vertices=[0, 1])
    seq.save(tmp_path / "s_{:03d}.obj")
    np.testing.assert_allclose(fm.read_obj(tmp_path / "s_002.obj")[0], V[2], atol=1e-7)
    with pytest.raises(InvalidArgumentError, match="pattern"):
        seq.save(tmp_path / "plain.obj")


def test_obj_reader_polygons_and_errors(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\ng quad\n"
                 "f 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -3//1 -2//1\n")
    V, F = fm.read_obj(p)
    np.testing.assert_array_equal(V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 1, 2]])
    for body, match in [("v 0 0\n", ":1: a vertex needs 3"), ("v 0 0 0\nv 1 1 x\n", ":2: bad vertex"),
                        ("v 0 0 0\nf 1 2 3\n", ":2: face index 2 refers"), ("f 1 2\n", ":1: a face"),
                        ("# nothing\n", ": no vertices")]:
        b = tmp_path / "bad.obj"
        b.write_text(body)
        with pytest.raises(FileFormatError, match="bad.obj" + match):
            fm.read_obj(b)


# ------------------------------------------------------------------ glTF binary

def _pyglb_frames(path):
    """Independent decode of a glb's morph-target animation with pygltflib + numpy."""
    pygltflib = pytest.importorskip("pygltflib")
    g = pygltflib.GLTF2().load_binary(str(path))
    blob = g.binary_blob()

    def acc(i, comps):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        assert a.componentType in (5126, 5125) and v.byteStride in (None, 0, 4 * comps)
        dt = np.float32 if a.componentType == 5126 else np.uint32
        off = (v.byteOffset or 0) + (a.byteOffset or 0)
        return np.frombuffer(blob, dtype=dt, count=a.count * comps, offset=off).reshape(a.count, comps)

    prim = g.meshes[0].primitives[0]
    base = acc(prim.attributes.POSITION, 3).astype(np.float64)
    T = np.stack([acc(t["POSITION"], 3) for t in prim.targets]).astype(np.float64)
    faces = acc(prim.indices, 1).reshape(-1, 3)
    (anim,) = g.animations
    ch = anim.channels[0]
    assert ch.target.path == "weights" and g.nodes[ch.target.node].mesh == 0
    s = anim.samplers[ch.sampler]
    times = acc(s.input, 1).ravel().astype(np.float64)
    W = acc(s.output, 1).reshape(times.size, len(prim.targets)).astype(np.float64)
    assert g.accessors[prim.attributes.POSITION].min is not None
    return base + np.einsum("fk,knc->fnc", W, T), faces, times, g


def test_glb_round_trip_exact(tmp_path, rng):
    F, n = 12, 60
    # a low-rank animation plus noise: full rank, the default encoding is exact
    V = rng.normal(size=(n, 3)) + np.einsum("fk,knc->fnc", rng.normal(size=(F, 3)), rng.normal(size=(3, n, 3)))
    V += 1e-3 * rng.normal(size=V.shape)
    faces = rng.integers(0, n, size=(100, 3))
    seq = cgp.Sequence(V[:, :2], cgp.MarkerLayout(["a", "b"]), 24.0, mesh=(V, faces),
                       marker_vertices=[0, 1], neutral=3, units="m")
    p = tmp_path / "anim.glb"
    seq.save(p)
    frames, fr, times, g = _pyglb_frames(p)
    assert g.extras["cgp"]["scale"] == 1.0 and g.extras["cgp"]["source_units"] == "m"
    assert frames.shape == (F, n, 3)
    np.testing.assert_allclose(frames, V, atol=1e-5)
    np.testing.assert_array_equal(fr, faces)
    np.testing.assert_allclose(times, np.arange(F) / 24.0, atol=1e-6)
    # default weights show the rest frame; weights live in [0, 1]
    prim_targets = len(g.meshes[0].primitives[0].targets)
    assert prim_targets == min(F - 1, 3 * n) and len(g.meshes[0].extras["targetNames"]) == prim_targets
    assert g.animations[0].samplers[0].interpolation == "LINEAR"
    # cgp's own reader agrees
    V2, f2, t2 = fm.load_glb(p)
    np.testing.assert_allclose(V2, V, atol=1e-5)
    np.testing.assert_array_equal(f2, faces)


def test_glb_converts_units_to_metres(tmp_path, rng):
    V = rng.normal(size=(5, 30, 3)) * 50.0  # mm
    faces = rng.integers(0, 30, size=(20, 3))
    seq = cgp.Sequence(V[:, :2], cgp.MarkerLayout(["a", "b"]), 30.0, mesh=(V, faces), marker_vertices=[0, 1],
                       units="mm")
    seq.save(tmp_path / "mm.glb")
    frames, _, _, g = _pyglb_frames(tmp_path / "mm.glb")
    np.testing.assert_allclose(frames, V * 1e-3, atol=1e-6)
    assert g.extras["cgp"]["source_units"] == "mm" and g.extras["cgp"]["scale"] == 1e-3
    seq.save(tmp_path / "raw.glb", scale=1.0)
    np.testing.assert_allclose(_pyglb_frames(tmp_path / "raw.glb")[0], V, atol=1e-5 * np.abs(V).max())


def test_glb_truncated_pca_matches_svd(tmp_path, rng):
    F, n = 10, 40
    V = rng.normal(size=(F, n, 3))
    faces = rng.integers(0, n, size=(50, 3))
    p = tmp_path / "k2.glb"
    assert fm.save_glb(p, V, faces, fps=30, max_targets=2) == 2
    frames, _, _, _ = _pyglb_frames(p)
    X = V.reshape(F, -1)
    mean = X.mean(0)
    U, S, Vt = np.linalg.svd(X - mean, full_matrices=False)
    ref = (mean + (U[:, :2] * S[:2]) @ Vt[:2]).reshape(F, n, 3)
    np.testing.assert_allclose(frames, ref, atol=1e-5)


def test_glb_static_and_errors(tmp_path, rng):
    V = np.repeat(rng.normal(size=(1, 20, 3)), 4, axis=0)
    faces = rng.integers(0, 20, size=(10, 3))
    p = tmp_path / "static.glb"
    fm.save_glb(p, V, faces)
    frames, _, times, _ = _pyglb_frames(p)
    assert frames.shape == (4, 20, 3)
    np.testing.assert_allclose(frames, V, atol=1e-6)
    data = p.read_bytes()
    for cut in (8, len(data) // 2, len(data) - 8):
        t = tmp_path / "t.glb"
        t.write_bytes(data[:cut])
        with pytest.raises(FileFormatError, match="t.glb"):
            fm.load_glb(t)
    seq = make_seq(rng, n=20)  # rest mesh only
    with pytest.raises(InvalidArgumentError, match="one mesh per frame"):
        seq.save(tmp_path / "x.glb")
    with pytest.raises(InvalidArgumentError, match="has no mesh"):
        make_seq(rng).save(tmp_path / "x.glb")


# ------------------------------------------------------------------ dispatch and atomicity

def test_write_into_missing_folder(tmp_path, rng):
    with pytest.raises(cgp.errors.FileError, match="does not exist"):
        make_seq(rng).save(tmp_path / "no" / "such" / "s.npz")


def test_unknown_extension(tmp_path, rng):
    with pytest.raises(InvalidArgumentError, match="unknown sequence extension"):
        cgp.load_sequence(tmp_path / "x.bvh")
    with pytest.raises(InvalidArgumentError, match="unknown sequence extension"):
        make_seq(rng).save(tmp_path / "x.bvh")
    with pytest.raises(TypeError, match="seq"):
        cgp.save_sequence("nope", tmp_path / "x.npz")


@pytest.mark.parametrize("ext", ["npz", "c3d", "csv", "glb"])
def test_failed_write_keeps_old_file(tmp_path, rng, monkeypatch, ext):
    if ext == "c3d":
        pytest.importorskip("ezc3d")
    if ext == "glb":
        pytest.importorskip("pygltflib")
    seq = make_seq(rng, n=30, per_frame=True, M=5, regions=False)
    p = tmp_path / f"s.{ext}"
    seq.save(p)
    old = p.read_bytes()
    before = files_in(tmp_path)
    other = make_seq(rng, n=30, per_frame=True, M=5, regions=False)

    # 1. the rename fails after a complete temporary file was written
    def bad_replace(src, dst):
        assert os.path.exists(src) and os.path.dirname(os.path.abspath(src)) == str(tmp_path)
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", bad_replace)
    with pytest.raises(cgp.errors.FileError, match="No space left"):
        other.save(p)
    monkeypatch.undo()
    assert p.read_bytes() == old and files_in(tmp_path) == before

    # 2. the writer itself fails half way
    class Boom(Exception):
        pass

    def half(*args, **kwargs):
        target = args[0]
        if hasattr(target, "write"):
            target.write(b"partial" if "b" in getattr(target, "mode", "b") else "partial")
        else:
            with open(target, "wb") as fh:
                fh.write(b"partial")
        raise Boom()
    if ext == "npz":
        monkeypatch.setattr(np, "savez", half)
    elif ext == "csv":
        monkeypatch.setattr(fm.markers_csv.csv, "writer", lambda f, **k: half(f))
    elif ext == "c3d":
        import ezc3d
        monkeypatch.setattr(ezc3d.c3d, "write", lambda self, path: half(path))
    else:
        import pygltflib
        monkeypatch.setattr(pygltflib.GLTF2, "save_binary", lambda self, path: half(path))
    with pytest.raises((Boom, FileFormatError)):
        other.save(p)
    monkeypatch.undo()
    assert p.read_bytes() == old and files_in(tmp_path) == before
    # and a successful write replaces it
    other.save(p)
    assert p.read_bytes() != old


def test_optional_dependencies_missing(tmp_path, rng, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "ezc3d", None)
    monkeypatch.setitem(sys.modules, "pygltflib", None)
    seq = make_seq(rng, n=10, per_frame=True)
    with pytest.raises(ImportError, match=r"needs the 'files' extra: pip install 'cgp\[files\]'"):
        seq.save(tmp_path / "x.c3d")
    with pytest.raises(ImportError, match=r"needs the 'files' extra: pip install 'cgp\[files\]'"):
        seq.save(tmp_path / "x.glb")
    assert files_in(tmp_path) == []


def test_weight_npz_without_rig_asks_for_it(tmp_path):
    p = tmp_path / "track.npz"
    np.savez(p, weights=np.zeros((3, 2)), names=np.array(["a", "b"]), fps=np.array(30.0))
    with pytest.raises(InvalidArgumentError, match="weight track: pass rig="):
        cgp.load_sequence(p)


def test_edits_round_trip_and_bad_files(tmp_path, rng):
    seq = cgp.sample.sequence(0, 30)
    s = cgp.EditSession(seq)
    s.drag(4, {"brow_inner_L": (0, 2.5, 0)})
    s.edit(17, seq.markers[17] + rng.normal(scale=0.5, size=(seq.n_markers, 3)))
    path = tmp_path / "take.edits.npz"
    s.save_edits(path)
    with np.load(path, allow_pickle=False) as z:  # the documented fields, read with plain numpy
        assert str(z["format"]) == "cgp.edits" and int(z["version"]) == 1
        np.testing.assert_array_equal(z["frames"], [4, 17])
        np.testing.assert_array_equal(z["markers"], np.stack([s.edits[4], s.edits[17]]))
        assert list(z["marker_names"]) == list(seq.layout.names)
    t = cgp.EditSession(seq)
    t.edit(9, seq.markers[9] + 1.0)
    assert t.load_edits(path, replace=False) == [4, 17]
    assert t.edited_frames == [4, 9, 17]
    for f in (4, 17):
        np.testing.assert_array_equal(t.edits[f], s.edits[f])
    assert t.load_edits(path) == [4, 17] and t.edited_frames == [4, 17]
    assert fm.load_edits(path).keys() == {4, 17}
    with pytest.raises(cgp.errors.StateError, match="no edits"):
        cgp.EditSession(seq).save_edits(tmp_path / "none.edits.npz")
    # another layout, too few frames, damaged and newer files: refused, nothing recorded
    other = cgp.MarkerLayout([f"m{i}" for i in range(seq.n_markers)], list(seq.layout.regions))
    good = dict(format=np.array("cgp.edits"), version=np.array(1), frames=np.array([4, 17]),
                markers=np.stack([s.edits[4], s.edits[17]]), marker_names=np.array(list(seq.layout.names)))
    cases = [(dict(good, marker_names=np.array(list(other.names))), "another marker layout"),
             (dict(good, version=np.array(2)), "newer"),
             (dict(good, frames=np.array([4, 4])), "twice"),
             (dict(good, frames=np.array([4, 30])), "frame 30 is outside"),
             (dict(good, markers=good["markers"][:, :5]), "5 markers"),
             (dict(good, markers=np.where(good["markers"] > 0, np.nan, 0.0)), "NaN"),
             ({k: v for k, v in good.items() if k != "markers"}, "needs 'frames'"),
             (dict(good, format=np.array("cgp.sequence")), "format")]
    for k, (fields, match) in enumerate(cases):
        p = tmp_path / f"bad{k}.edits.npz"
        np.savez(p, **fields)
        u = cgp.EditSession(seq)
        with pytest.raises((FileFormatError, FileVersionError), match=match):
            u.load_edits(p)
        assert u.edited_frames == []
    p = tmp_path / "array.edits.npz"  # a single .npy array under an .npz name
    with open(p, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(FileFormatError, match="single .npy"):
        cgp.EditSession(seq).load_edits(p)
    p = tmp_path / "cut.edits.npz"
    p.write_bytes(path.read_bytes()[:200])
    with pytest.raises(FileFormatError, match="cut.edits.npz"):
        cgp.EditSession(seq).load_edits(p)
    # the older bare format of the CLI (frames + markers) still reads
    np.savez(tmp_path / "bare.npz", frames=np.array([17]), markers=s.edits[17][None])
    assert list(fm.load_edits(tmp_path / "bare.npz", seq.layout, seq.n_frames)) == [17]


def test_a_sequence_npz_whose_mesh_is_text_is_a_format_error(tmp_path):
    """Found by the Python corpus fuzzer (seed 7): a mesh_vertices member holding strings raised numpy's
    ValueError from Sequence (not a cgp error); now TypeError there, FileFormatError from the file."""
    seq = cgp.sample.sequence(0, frames=5)
    with pytest.raises(TypeError, match="mesh vertices must be a numeric array"):
        cgp.Sequence(seq.markers, seq.layout, seq.fps, mesh=(np.full((4, 3), "cgp.sequence"), seq.faces),
                     marker_vertices=seq.marker_vertices)
    seq.save(tmp_path / "s.npz")
    with np.load(tmp_path / "s.npz") as z:
        fields = {k: z[k] for k in z.files}
    fields["mesh_vertices"] = np.full(fields["mesh_vertices"].shape, "cgp.sequence")
    np.savez(tmp_path / "bad.npz", **fields)
    with pytest.raises(FileFormatError, match="bad.npz: inconsistent fields: mesh vertices"):
        cgp.load_sequence(tmp_path / "bad.npz")
