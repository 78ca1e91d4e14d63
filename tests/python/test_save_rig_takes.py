"""Saving what a rig take (a Live Link Face CSV or weights .npz read with rig=) becomes: Sequence.save and
Result.save write its weights (a .csv over the take it was read from, a weight track .npz, the rig's .glb), the
markers formats with weights=False; a new CSV keeps the take's start timecode and rate. Checked with the real
readers (read_arkit_csv, read_weights_npz, load_glb, load_sequence) and timecodes made by the tests' own
generator."""
import copy

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import InvalidArgumentError
from test_formats_rig import LIVE_LINK_COLUMNS, timecodes
from test_formats_weights import live_link_take

START = (14, 2, 59, 50.25)  # live_link_take's first timecode, at 60 timecode frames per second


@pytest.fixture(scope="module")
def rig():
    return cgp.sample.face(seed=0).rig


@pytest.fixture()
def take(tmp_path, rig):
    src = tmp_path / "take.csv"
    live_link_take(src, np.random.default_rng(4), F=90)
    return src, cgp.load_sequence(src, rig=rig)


def column(path, j=0):
    return [ln.split(",")[j] for ln in path.read_text().splitlines()[1:]]


def test_a_live_link_take_saves_as_itself_and_as_markers_on_request(take, tmp_path, rig):
    src, seq = take
    h, m, s, f = START
    assert seq.weights_path == str(src) and seq.timecode == (h * 3600 + m * 60 + s + f / 60, 60)
    seq.save(tmp_path / "same.csv")  # the weights, over the take: unchanged, so the very bytes
    assert (tmp_path / "same.csv").read_bytes() == src.read_bytes()
    seq.save(tmp_path / "w.npz")
    names, W, fps = fm.read_weights_npz(tmp_path / "w.npz")
    assert names == list(rig.names) and np.array_equal(W, seq.weights) and fps == 60
    seq.save(tmp_path / "markers.csv", weights=False)
    assert not fm.is_arkit_csv(tmp_path / "markers.csv")
    back = cgp.load_sequence(tmp_path / "markers.csv")
    assert back.layout.names == seq.layout.names and np.array_equal(back.markers, seq.markers)  # 17 digits
    seq.save(tmp_path / "native.npz", weights=False)
    assert np.array_equal(cgp.load_sequence(tmp_path / "native.npz").markers, seq.markers)
    with pytest.raises(TypeError, match="weights=False"):
        seq.save(tmp_path / "p.csv", precision=6)  # a marker CSV's option on a weights file
    with pytest.raises(InvalidArgumentError, match="weight output"):
        seq.save(tmp_path / "t.c3d", weights=True)


def test_other_sequences_keep_the_markers_formats(tmp_path, rig):
    """The built-in sample is driven by a rig but was not read from a weight track: .csv stays a marker CSV;
    weights=True writes its weights (a new Live Link CSV from 00:00:00:00); a sequence without a rig refuses."""
    seq = cgp.sample.sequence(0, frames=70)
    seq.save(tmp_path / "m.csv")
    assert not fm.is_arkit_csv(tmp_path / "m.csv")
    seq.save(tmp_path / "w.csv", weights=True)
    assert column(tmp_path / "w.csv")[:2] == ["00:00:00:00.000", "00:00:00:01.000"]
    back = cgp.load_sequence(tmp_path / "w.csv", rig=seq.rig)
    np.testing.assert_allclose(back.weights, seq.weights, atol=1e-8)
    bare = cgp.Sequence(seq.markers, seq.layout, seq.fps)
    with pytest.raises(InvalidArgumentError, match="no rig"):
        bare.save(tmp_path / "b.csv", weights=True)


def test_a_new_csv_keeps_the_take_start_timecode_and_rate(take, tmp_path, rig):
    src, seq = take
    want = timecodes(90, 60, start=START)
    assert column(src) == want
    fm.save_weights(tmp_path / "new.csv", rig, seq.weights, seq.fps, timecode=seq.timecode)  # no take=
    assert column(tmp_path / "new.csv") == want
    assert column(tmp_path / "new.csv", 1) == ["61"] * 90
    no_take = copy.copy(seq)
    no_take.take = None  # Sequence.save without the take writes a new CSV, from the take's start
    no_take.save(tmp_path / "new2.csv")
    assert column(tmp_path / "new2.csv") == want
    np.testing.assert_allclose(cgp.load_sequence(tmp_path / "new2.csv", rig=rig).weights, seq.weights, atol=1e-8)
    fm.save_weights(tmp_path / "zero.csv", rig, seq.weights, seq.fps)  # no timecode given: from 00:00:00
    assert column(tmp_path / "zero.csv")[:2] == ["00:00:00:00.000", "00:00:00:01.000"]


def test_a_timecode_rate_other_than_the_frame_rate_is_kept(tmp_path, rig):
    """60 fps stamped at 30 timecode frames per second (half-frame steps) and an HH:MM:SS.sss take."""
    src = tmp_path / "half.csv"
    codes = timecodes(90, 30, step=0.5, start=(1, 2, 3, 4.5))
    W = np.random.default_rng(1).uniform(0, 1, size=(90, 61))
    src.write_text("\n".join([",".join(LIVE_LINK_COLUMNS)] + [",".join([tc, "61"] + [f"{v:.8f}" for v in row])
                                                             for tc, row in zip(codes, W)]) + "\n")
    seq = cgp.load_sequence(src, rig=rig)
    assert seq.fps == 60 and seq.timecode == (3723 + 4.5 / 30, 30)
    fm.save_weights(tmp_path / "out.csv", rig, seq.weights, seq.fps, timecode=seq.timecode)
    assert column(tmp_path / "out.csv") == codes
    seconds = [f"10:00:{i // 25:02d}.{(i % 25) * 40:03d}" for i in range(50)]  # HH:MM:SS.sss at 25 fps
    src2 = tmp_path / "secs.csv"
    src2.write_text("\n".join(["Timecode,JawOpen"] + [f"{t},{0.01 * i:.8f}" for i, t in enumerate(seconds)]) + "\n")
    seq2 = cgp.load_sequence(src2, rig=rig)
    assert seq2.fps == 25 and seq2.timecode == (36000.0, None)
    fm.save_weights(tmp_path / "out2.csv", rig, seq2.weights, seq2.fps, timecode=seq2.timecode)
    assert column(tmp_path / "out2.csv") == [f"10:00:{i // 25:02d}:{i % 25:02d}.000" for i in range(50)]


def test_timecodes_a_rounding_error_below_a_second_are_that_seconds_frame_0(tmp_path):
    fm.write_arkit_csv(tmp_path / "a.csv", ["jawOpen"], np.zeros((3, 1)), 60.0, start=5 - 1e-12)
    assert column(tmp_path / "a.csv") == ["00:00:05:00.000", "00:00:05:01.000", "00:00:05:02.000"]
    fm.write_arkit_csv(tmp_path / "b.csv", ["jawOpen"], np.zeros((2, 1)), 60.0, start=4 + 59.99999999 / 60)
    assert column(tmp_path / "b.csv") == ["00:00:05:00.000", "00:00:05:01.000"]
    assert fm.timecode_start(["01:02:03:04.567", "01:02:03:05.567"], fps=60) == (3723 + 4.567 / 60, 60)
    with pytest.raises(InvalidArgumentError, match="rate"):
        fm.write_arkit_csv(tmp_path / "c.csv", ["jawOpen"], np.zeros((2, 1)), 60.0, rate=0)


@pytest.fixture()
def edited(take):
    src, seq = take
    session = cgp.EditSession(seq)
    for f in (10, 45, 80):
        session.drag(f, {"brow_inner_L": (0, 2, 0), "brow_inner_R": (0, 2, 0)}, follow="region")
    return src, seq, session.apply()


def test_result_save_writes_the_edited_weights_as_the_cli_does(edited, tmp_path, rig):
    src, seq, result = edited
    assert result.sequence is seq and result.weights is not None
    out = tmp_path / "edited.csv"
    result.save(out)
    a = [ln.split(",") for ln in src.read_text().splitlines()]
    b = [ln.split(",") for ln in out.read_text().splitlines()]
    driven = {fm.arkit_csv_name(n) for n in rig.names}
    assert a[0] == b[0] and len(a) == len(b)
    for j, col in enumerate(a[0]):
        if col not in driven:  # Timecode, BlendShapeCount, pose columns: the take's own text
            assert [r[j] for r in a[1:]] == [r[j] for r in b[1:]], col
    names, W2, _ = fm.read_arkit_csv(out)
    _, W1, _ = fm.read_arkit_csv(src)
    for k, n in enumerate(rig.names):
        j = names.index(fm.arkit_csv_name(n))
        np.testing.assert_allclose(W2[:, j], W1[:, j] + result.weights[:, k] - seq.weights[:, k], atol=1e-8)
    result.save(tmp_path / "w.npz")
    names, W, fps = fm.read_weights_npz(tmp_path / "w.npz")
    assert names == list(rig.names) and np.array_equal(W, result.weights) and fps == 60
    result.save(tmp_path / "rig.glb")
    V, _, times = fm.load_glb(tmp_path / "rig.glb")
    np.testing.assert_allclose(times, np.arange(90) / 60.0, atol=1e-6)
    np.testing.assert_allclose(V, rig.mesh(result.weights) * 1e-3, atol=1e-6)  # mm -> metres
    result.save(tmp_path / "m.npz", weights=False)  # the edited markers with the rest mesh
    m = cgp.load_sequence(tmp_path / "m.npz")
    assert np.array_equal(m.markers, result.markers) and not m.is_mesh_sequence
    np.testing.assert_array_equal(m.rest_vertices, seq.rest_vertices)
    result.save(tmp_path / "frames.npz", weights=False, frames_mesh=True)
    np.testing.assert_allclose(cgp.load_sequence(tmp_path / "frames.npz").mesh_vertices, result.mesh, atol=1e-5)


def test_result_save_of_a_marker_take_and_without_a_sequence(tmp_path):
    seq = cgp.sample.sequence(0, frames=40)
    session = cgp.EditSession(seq)
    session.drag(10, {"brow_inner_L": (0, 2, 0)}, follow="region")
    result = session.apply()
    result.save(tmp_path / "r.npz")  # the sample is not a weight-track file: markers with the rest mesh
    back = cgp.load_sequence(tmp_path / "r.npz")
    assert np.array_equal(back.markers, result.markers) and back.fps == seq.fps
    result.save(tmp_path / "r.glb")
    V, _, _ = fm.load_glb(tmp_path / "r.glb")
    np.testing.assert_allclose(V, result.mesh * 1e-3, atol=2e-5)  # mm -> m, the glb's morph encoding
    styled = session.style.apply(seq)
    assert styled.sequence is seq
    lone = cgp.Result(result.markers, None, result.confidence)
    with pytest.raises(InvalidArgumentError, match="pass sequence="):
        lone.save(tmp_path / "x.npz")
    cgp.formats.save_result(lone, tmp_path / "x.npz", sequence=seq)
    assert np.array_equal(cgp.load_sequence(tmp_path / "x.npz").markers, result.markers)


def test_a_take_within_one_second_keeps_its_start_at_the_given_rate(tmp_path, rig):
    """Codes within one second do not tell the timecode rate: fps= gives it, for the start's frame too."""
    src = tmp_path / "short.csv"
    codes = timecodes(20, 60, start=(9, 0, 0, 10.0))
    W = np.random.default_rng(2).uniform(0, 1, size=(20, 61))
    src.write_text("\n".join([",".join(LIVE_LINK_COLUMNS)] + [",".join([tc, "61"] + [f"{v:.8f}" for v in row])
                                                             for tc, row in zip(codes, W)]) + "\n")
    seq = cgp.load_sequence(src, rig=rig, fps=60)
    assert seq.timecode == (32400 + 10 / 60, 60)
    fm.save_weights(tmp_path / "out.csv", rig, seq.weights, seq.fps, timecode=seq.timecode)
    assert column(tmp_path / "out.csv") == codes
