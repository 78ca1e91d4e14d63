"""`cgp demo` runs to completion in a fresh folder, and every file it reports exists and loads."""
import numpy as np
import pytest

import cgp
from cgp.demo import run_demo


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    render = True
    try:
        import moderngl  # noqa: F401
    except ImportError:
        render = False
    return run_demo(out, frames=150, quiet=True, render=render), render


def test_every_reported_file_exists_and_loads(demo):
    summary, render = demo
    files = summary.files
    edited = cgp.load_sequence(files["edited sequence"])
    assert edited.n_frames == 150 and edited.has_mesh
    style = cgp.StyleModel.load(files["style model"])
    assert style.n_edits == 4
    transferred = cgp.load_sequence(files["transferred sequence"])
    assert transferred.n_frames == 150 and transferred.has_mesh
    # the edit as rig weights: a Live Link CSV and .glb files with the rig's own named targets
    names, W, fps = cgp.formats.read_arkit_csv(files["edited take (Live Link CSV)"])
    # the app's full layout: the 52 shapes (all in the sample rig) and the nine pose columns
    assert names == list(cgp.formats.LIVE_LINK_SHAPES) + list(cgp.formats.ARKIT_POSE_COLUMNS)
    assert W.shape == (150, 61) and fps == edited.fps
    from test_formats_weights import check_glb
    for rep in check_glb(files["edited take (glTF, rig targets)"], files["transferred take (glTF, rig targets)"],
                         files["edited mesh (glTF)"]):
        assert rep["errors"] == 0 and rep["warnings"] == 0, rep["messages"]
        assert rep["three"]["tracks"] == 1
    assert check_glb(files["edited take (glTF, rig targets)"])[0]["three"]["names"] == list(cgp.sample.SHAPES)
    V, faces, times = cgp.formats.load_glb(files["edited mesh (glTF)"])
    assert V.shape == (150, edited.rest_vertices.shape[0], 3) and len(times) == 150
    np.testing.assert_array_equal(faces, edited.faces)
    # the glTF animation plays back the edited meshes (metres in the file, mm in the sequence): the marker
    # vertices of every frame sit on the edited markers
    np.testing.assert_allclose(V[:, edited.marker_vertices] * 1000.0, edited.markers, atol=0.05)
    if render:
        import imageio.v3 as iio
        video = iio.imread(files["side-by-side video"])
        assert video.shape[0] == 150
        keys = [int(k) for k in summary.figures["key frames"].split()]
        for k in keys:
            img = iio.imread(str(files["key-frame images"]).format(k))
            assert img.ndim == 3 and img.std() > 5


def test_the_demo_edit_is_sadder_and_keeps_speech(demo):
    summary, _ = demo
    edited = cgp.load_sequence(summary.files["edited sequence"])
    original = cgp.sample.sequence(0, 150)
    lay = original.layout
    brows = [lay.index("brow_inner_L"), lay.index("brow_inner_R")]
    corners = [lay.index("mouth_corner_L"), lay.index("mouth_corner_R")]
    lift = edited.markers[:, brows, 1] - original.markers[:, brows, 1]
    drop = edited.markers[:, corners, 1] - original.markers[:, corners, 1]
    assert np.median(lift) > 1.0 and np.median(drop) < -0.5  # inner brows up, corners down, mm
    up, lo = lay.role("upper_lip_inner"), lay.role("lower_lip_inner")
    gap = lambda m: np.linalg.norm(m[:, up] - m[:, lo], axis=-1)
    assert np.corrcoef(gap(edited.markers), gap(original.markers))[0, 1] > 0.98


def test_summary_reports_timings_for_each_step(demo):
    summary, render = demo
    for step in ("learn", "apply (keep speech) + mesh", "transfer to second face", "write"):
        assert summary.timings[step] >= 0
    if render:
        assert "render" in summary.timings
    text = summary.text()
    assert "timings:" in text and "files:" in text


@pytest.mark.parametrize("frames", [0, 1])
def test_a_refused_demo_leaves_no_folder(tmp_path, capsys, frames):
    # attack 10: `cgp demo --frames 0 --out a/b` exited 1 after making a/b (an empty folder left behind: the
    # folder was made before anything was checked or computed), and `--out FILE` said only "[Errno 17] File
    # exists"
    from cgp.cli import main
    assert main(["demo", "--frames", str(frames), "--out", str(tmp_path / "a" / "b"), "--no-render", "-q"]) == 1
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "a").exists()
    (tmp_path / "f").write_bytes(b"x")
    assert main(["demo", "--out", str(tmp_path / "f"), "--no-render", "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "output folder is a file" in err[0], err
    assert (tmp_path / "f").read_bytes() == b"x"
