"""The take options of the command line on real files: --missing (a C3D with a gap), --input-units (a CSV
without units), --mesh (an OBJ written by write_obj), convert's formats and on-the-fly deformation, compact
.npz outputs (--frames-mesh on request), and the frame rate in every .glb's asset.extras."""
import json
import struct

import numpy as np
import pytest

import cgp
from cgp.cli import build_parser, main
from cgp.formats import SEQUENCE_READ_EXTENSIONS, SEQUENCE_WRITE_EXTENSIONS

ezc3d = pytest.importorskip("ezc3d")
pytest.importorskip("pygltflib")

GAP = (20, 27)  # frames [20, 27) of one marker are removed from the C3D


def glb_json(path):
    """The JSON chunk of a .glb, read with struct + json (not through cgp or pygltflib)."""
    data = open(path, "rb").read()
    magic, _, _ = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF"
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + length])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("takes")
    seq = cgp.sample.sequence(0, 60)
    seq.save(d / "talk.npz")  # rest mesh + markers
    bare = cgp.Sequence(seq.markers, seq.layout, seq.fps, neutral=seq.neutral, units=seq.units)
    bare.save(d / "bare.npz")
    cgp.write_obj(d / "face.obj", seq.rest_vertices, seq.faces)
    # a C3D take with a gap: written by the project's save_c3d, then one marker's samples removed with ezc3d
    bare.save(d / "take.c3d")
    c = ezc3d.c3d(str(d / "take.c3d"))
    pts = c["data"]["points"]
    m = seq.layout.index("mouth_corner_L")
    pts[:3, m, GAP[0]:GAP[1]] = np.nan
    c["data"]["points"] = pts
    c.write(str(d / "gap.c3d"))
    # a marker CSV without a units line
    bare.save(d / "units.csv")
    text = (d / "units.csv").read_text().splitlines(keepends=True)
    (d / "nounits.csv").write_text("".join(ln for ln in text if not ln.startswith("# units:")))
    (d / "region.json").write_text(json.dumps(
        {"follow": "region", "drags": {str(f): {"brow_inner_L": [0, 3, 0]} for f in (10, 40)}}))
    return d, seq, m


def test_missing_interpolate_fills_the_gap_linearly(files, capsys):
    d, seq, m = files
    assert main(["convert", str(d / "gap.c3d"), str(d / "gap.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--missing interpolate" in err and "mouth_corner_L" in err
    assert not (d / "gap.npz").exists()
    assert main(["convert", str(d / "gap.c3d"), str(d / "gap.npz"), "--missing", "interpolate"]) == 0
    got = cgp.load_sequence(d / "gap.npz").markers
    # reference: straight line in time between the last frame before and the first frame after the gap
    a, b = GAP[0] - 1, GAP[1]
    t = (np.arange(*GAP) - a) / (b - a)
    ref = seq.markers[a, m] + t[:, None] * (seq.markers[b, m] - seq.markers[a, m])
    scale = np.ptp(seq.markers[0], axis=0).max()
    np.testing.assert_allclose(got[GAP[0]:GAP[1], m], ref, atol=1e-5 * scale)
    # every other sample is the file's (float32 storage)
    keep = np.ones(seq.n_frames, bool)
    keep[GAP[0]:GAP[1]] = False
    np.testing.assert_allclose(got[keep], seq.markers[keep], atol=1e-5 * scale)
    # the other commands that read takes take it too
    assert main(["recommend", str(d / "gap.c3d"), "-k", "3", "--missing", "interpolate"]) == 0
    assert main(["info", str(d / "gap.c3d"), "--missing", "interpolate"]) == 0
    # and it is refused on a file that cannot have gaps
    capsys.readouterr()
    assert main(["info", str(d / "talk.npz"), "--missing", "interpolate"]) == 1
    assert "--missing applies to" in capsys.readouterr().err


def test_input_units_for_a_csv_without_units(files, capsys):
    d, seq, _ = files
    assert main(["convert", str(d / "nounits.csv"), str(d / "cm.npz"), "--input-units", "cm"]) == 0
    got = cgp.load_sequence(d / "cm.npz")
    assert got.units == "cm"
    np.testing.assert_allclose(got.markers, seq.markers, rtol=1e-12)
    # --input-units (what the file is in) and --units (what to write) together: cm -> m is a factor 1/100
    assert main(["convert", str(d / "nounits.csv"), str(d / "m.npz"), "--input-units", "cm", "--units", "m"]) == 0
    got = cgp.load_sequence(d / "m.npz")
    assert got.units == "m"
    np.testing.assert_allclose(got.markers, seq.markers / 100, rtol=1e-12)
    assert main(["convert", str(d / "nounits.csv"), str(d / "mm.npz")]) == 0
    assert cgp.load_sequence(d / "mm.npz").units == "mm"  # the CSV reader's documented default
    capsys.readouterr()
    assert main(["info", str(d / "nounits.csv"), "--input-units", "furlong"]) == 1
    assert "--input-units" in capsys.readouterr().err
    assert main(["info", str(d / "talk.npz"), "--input-units", "cm"]) == 1
    assert "records its units" in capsys.readouterr().err


def test_mesh_option_gives_a_marker_take_a_face(files, capsys):
    d, seq, _ = files
    # without a mesh, region drags are refused; with --mesh face.obj they run
    assert main(["edit", str(d / "bare.npz"), "--edits", str(d / "region.json"), "-o", str(d / "x.npz")]) == 1
    capsys.readouterr()
    out = d / "bare_edited.npz"
    assert main(["edit", str(d / "bare.npz"), "--edits", str(d / "region.json"), "--mesh", str(d / "face.obj"),
                 "-o", str(out)]) == 0
    edited = cgp.load_sequence(out)
    from cgp.studio import attach_mesh
    ref = attach_mesh(cgp.load_sequence(d / "bare.npz"), d / "face.obj")
    np.testing.assert_array_equal(edited.marker_vertices, ref.marker_vertices)
    np.testing.assert_allclose(edited.rest_vertices, seq.rest_vertices)
    # the same edit as on the take that carries this mesh itself
    s = cgp.EditSession(seq)
    for f in (10, 40):
        s.drag(f, {"brow_inner_L": [0, 3, 0]}, follow="region")
    s.learn()
    np.testing.assert_allclose(edited.markers, s.apply([]).markers, atol=1e-9)
    # a C3D take rendered to glTF through --mesh: the deformation of the face by its markers, in metres
    assert main(["convert", str(d / "take.c3d"), str(d / "take.glb"), "--mesh", str(d / "face.obj")]) == 0
    V, _, times = cgp.formats.load_glb(d / "take.glb")
    expected = cgp.EditSession(attach_mesh(cgp.load_sequence(d / "take.c3d"), d / "face.obj")).mesh_of(
        cgp.load_sequence(d / "take.c3d").markers)
    size = np.ptp(seq.rest_vertices, axis=0).max() * 1e-3
    assert np.abs(V - expected * 1e-3).max() < 1e-3 * size
    np.testing.assert_allclose(times, np.arange(seq.n_frames) / seq.fps, rtol=1e-6)
    capsys.readouterr()
    assert main(["info", str(d / "bare.npz"), "--mesh", str(d / "nope.obj")]) == 1
    assert "no such mesh file" in capsys.readouterr().err


def test_convert_help_lists_every_format_and_each_option_an_example():
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices
    text = sub["convert"].format_help()
    for ext in SEQUENCE_READ_EXTENSIONS + SEQUENCE_WRITE_EXTENSIONS:
        assert ext in text
    for name in ("edit", "transfer", "recommend", "convert", "render", "info", "studio"):
        p = sub[name]
        for action in p._actions:
            if set(action.option_strings) & {"--missing", "--input-units", "--mesh", "--frames-mesh", "--units"}:
                assert "e.g." in (action.help or ""), (name, action.option_strings)
        opts = {o for a in p._actions for o in a.option_strings}
        assert {"--missing", "--input-units", "--mesh"} <= opts, name


def test_rest_mesh_take_converts_to_glb_and_obj_by_deforming(files):
    d, seq, _ = files
    expected = cgp.EditSession(seq).mesh_of(seq.markers)
    assert main(["convert", str(d / "talk.npz"), str(d / "talk.glb")]) == 0
    V, faces, _ = cgp.formats.load_glb(d / "talk.glb")
    np.testing.assert_array_equal(faces, seq.faces)
    size = np.ptp(seq.rest_vertices, axis=0).max() * 1e-3
    assert np.abs(V - expected * 1e-3).max() < 1e-3 * size
    assert main(["convert", str(d / "talk.npz"), str(d / "f_{:03d}.obj")]) == 0
    V7 = cgp.read_obj(d / "f_007.obj")[0]
    np.testing.assert_allclose(V7, expected[7], atol=1e-9 * size * 1e3)
    # one .obj without a pattern stays the rest mesh
    assert main(["convert", str(d / "talk.npz"), str(d / "rest.obj")]) == 0
    np.testing.assert_allclose(cgp.read_obj(d / "rest.obj")[0], seq.rest_vertices)


def test_npz_outputs_stay_compact_unless_asked(files):
    d, seq, _ = files
    edits = d / "edits.json"
    edits.write_text(json.dumps({"5": {"brow_inner_L": [0, 2, 0]}, "30": {"brow_inner_L": [0, 2, 0]}}))
    assert main(["edit", str(d / "talk.npz"), "--edits", str(edits), "-o", str(d / "c.npz")]) == 0
    with np.load(d / "c.npz") as z:
        assert z["mesh_vertices"].shape == seq.rest_vertices.shape
    size_in = (d / "talk.npz").stat().st_size
    assert (d / "c.npz").stat().st_size < 1.1 * size_in
    assert main(["edit", str(d / "talk.npz"), "--edits", str(edits), "-o", str(d / "f.npz"), "--frames-mesh"]) == 0
    compact, full = cgp.load_sequence(d / "c.npz"), cgp.load_sequence(d / "f.npz")
    assert full.is_mesh_sequence and full.mesh_vertices.shape[0] == seq.n_frames
    np.testing.assert_allclose(full.markers, compact.markers)
    # the per-frame meshes are the compact file's, deformed from its rest mesh by its markers
    np.testing.assert_allclose(full.mesh_vertices, cgp.EditSession(compact).mesh_of(compact.markers),
                               atol=1e-6 * np.ptp(seq.rest_vertices))
    # convert --frames-mesh: the same for a plain conversion
    assert main(["convert", str(d / "talk.npz"), str(d / "ff.npz"), "--frames-mesh"]) == 0
    assert cgp.load_sequence(d / "ff.npz").is_mesh_sequence


def test_every_glb_records_its_frame_rate_in_asset_extras(files, tmp_path):
    d, seq, _ = files
    take = cgp.Sequence(seq.markers, seq.layout, 24.0, mesh=(seq.rest_vertices, seq.faces),
                        marker_vertices=seq.marker_vertices, units=seq.units)
    take.save(tmp_path / "t24.npz")
    assert main(["convert", str(tmp_path / "t24.npz"), str(tmp_path / "t24.glb")]) == 0
    doc = glb_json(tmp_path / "t24.glb")
    assert doc["asset"]["extras"] == {"fps": 24.0}
    times = cgp.formats.load_glb(tmp_path / "t24.glb")[2]
    assert times[-1] == pytest.approx((seq.n_frames - 1) / 24.0, rel=1e-6)
    # the rig writer (save_rig_glb) shares the one writer
    face = cgp.sample.face(0)
    rig = face.rig if hasattr(face, "rig") else None
    if rig is None:
        pytest.skip("the sample face has no rig")
    W = np.zeros((10, rig.n_shapes))
    W[:, 0] = np.linspace(0, 1, 10)
    cgp.formats.save_rig_glb(tmp_path / "rig.glb", rig, W, 60.0)
    assert glb_json(tmp_path / "rig.glb")["asset"]["extras"]["fps"] == 60.0


def test_transfer_onto_a_gappy_c3d_take_with_a_mesh(files, capsys):
    d, seq, m = files
    edits = d / "t_edits.json"
    edits.write_text(json.dumps({"follow": "region", "drags": {"12": {"brow_inner_L": [0, 3, 0]},
                                                               "44": {"brow_inner_L": [0, 3, 0]}}}))
    assert main(["edit", str(d / "talk.npz"), "--edits", str(edits), "-o", str(d / "t_e.npz"),
                 "--style", str(d / "up.cgp")]) == 0
    out = d / "gap_up.npz"
    argv = ["transfer", str(d / "up.cgp"), str(d / "gap.c3d"), "--layout", str(d / "layout.json"), "-o", str(out)]
    (d / "layout.json").write_text(seq.layout.to_json())
    assert main(argv) == 1 and "--missing interpolate" in capsys.readouterr().err
    assert main(argv + ["--missing", "interpolate", "--mesh", str(d / "face.obj")]) == 0
    got = cgp.load_sequence(out)
    assert got.has_mesh and not got.is_mesh_sequence  # compact: the rest mesh from face.obj
    np.testing.assert_allclose(got.rest_vertices, seq.rest_vertices)
    # the same as the library on the same interpolated take
    take = cgp.load_sequence(d / "gap.c3d", missing="interpolate", layout=seq.layout)
    from cgp.studio import attach_mesh
    ref = cgp.StyleModel.load(d / "up.cgp").apply(attach_mesh(take, d / "face.obj"), [])
    np.testing.assert_allclose(got.markers, ref.markers, atol=1e-9)


def test_studio_reads_its_take_with_the_options(files):
    d, seq, m = files
    from cgp.studio import sequence_factory
    with pytest.raises(ValueError, match="missing"):
        sequence_factory(str(d / "gap.c3d"))()
    s = sequence_factory(str(d / "gap.c3d"), mesh=str(d / "face.obj"), load_options={"missing": "interpolate"})()
    assert s.has_mesh and np.isfinite(s.markers).all() and s.n_frames == seq.n_frames


def test_convert_of_a_mesh_sequence_to_npz_is_compact_unless_asked(files, tmp_path, capsys):
    d, seq, _ = files
    frames = cgp.EditSession(seq).mesh_of(seq.markers)
    cgp.Sequence(seq.markers, seq.layout, seq.fps, mesh=(frames, seq.faces), marker_vertices=seq.marker_vertices,
                 units=seq.units).save(tmp_path / "frames.npz")
    assert main(["convert", str(tmp_path / "frames.npz"), str(tmp_path / "c.npz")]) == 0
    assert "--frames-mesh" in capsys.readouterr().err
    c = cgp.load_sequence(tmp_path / "c.npz")
    assert not c.is_mesh_sequence
    np.testing.assert_array_equal(c.rest_vertices, frames[seq.neutral])
    assert main(["convert", str(tmp_path / "frames.npz"), str(tmp_path / "f.npz"), "--frames-mesh"]) == 0
    np.testing.assert_array_equal(cgp.load_sequence(tmp_path / "f.npz").mesh_vertices, frames)


def test_render_a_c3d_take_through_mesh(files, tmp_path):
    """`cgp render take.c3d --mesh face.obj`: the frames are those of the library's renderer on the take with
    that mesh attached (the same pixels)."""
    pytest.importorskip("moderngl")
    pytest.importorskip("PIL")
    from PIL import Image
    d, seq, _ = files
    short = cgp.Sequence(seq.markers[:4], seq.layout, seq.fps, units=seq.units)
    short.save(tmp_path / "short.c3d")
    try:
        code = main(["render", str(tmp_path / "short.c3d"), "--mesh", str(d / "face.obj"), "-q",
                     "-o", str(tmp_path / "cli_{:02d}.png")])
    except cgp.Error as e:  # no headless GL here
        pytest.skip(str(e))
    assert code == 0
    from cgp import render
    from cgp.studio import attach_mesh
    take = attach_mesh(cgp.load_sequence(tmp_path / "short.c3d", layout=seq.layout), d / "face.obj")
    regions = np.array([take.layout.region_names.index(r) if r in take.layout.region_names else -1
                        for r in take.layout.regions])
    render.render_frames(cgp.EditSession(take).mesh_of(take.markers), take.faces, take.markers, regions=regions,
                         fps=take.fps, out=str(tmp_path / "lib_{:02d}.png"), labels=("",))
    for i in range(4):
        a = np.asarray(Image.open(tmp_path / f"cli_{i:02d}.png"))
        b = np.asarray(Image.open(tmp_path / f"lib_{i:02d}.png"))
        assert a.shape == b.shape and a.std() > 1  # a picture, not a blank frame
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1
