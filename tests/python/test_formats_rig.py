"""Blendshape rigs and weight tracks: shapes from OBJ/npz, Live Link Face / ARKit CSV, npz tracks, name
mapping, and the FACEGOOD -> ICT retargeting of ../shared/data against the README's numpy formula."""
import json

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import FileFormatError, InvalidArgumentError

# The real Live Link Face CSV column layout (52 ARKit shapes, then head and eye rotations).
LIVE_LINK_COLUMNS = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
    "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
    "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
    "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
    "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
    "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
    "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
    "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll").split(",")

# The 53 ICT-FaceKit shape names (as listed in ../shared/data/README.md).
ICT_NAMES = (
    "browDown_L browDown_R browInnerUp_L browInnerUp_R browOuterUp_L browOuterUp_R cheekPuff_L cheekPuff_R "
    "cheekSquint_L cheekSquint_R eyeBlink_L eyeBlink_R eyeLookDown_L eyeLookDown_R eyeLookIn_L eyeLookIn_R "
    "eyeLookOut_L eyeLookOut_R eyeLookUp_L eyeLookUp_R eyeSquint_L eyeSquint_R eyeWide_L eyeWide_R jawForward "
    "jawLeft jawOpen jawRight mouthClose mouthDimple_L mouthDimple_R mouthFrown_L mouthFrown_R mouthFunnel "
    "mouthLeft mouthLowerDown_L mouthLowerDown_R mouthPress_L mouthPress_R mouthPucker mouthRight "
    "mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper mouthSmile_L mouthSmile_R mouthStretch_L "
    "mouthStretch_R mouthUpperUp_L mouthUpperUp_R noseSneer_L noseSneer_R").split()


def write_live_link(path, W, codes):
    names = LIVE_LINK_COLUMNS[2:]
    assert W.shape[1] == len(names)
    lines = [",".join(LIVE_LINK_COLUMNS)]
    for tc, row in zip(codes, W):
        lines.append(",".join([tc, str(len(names))] + [repr(float(v)) for v in row]))
    path.write_text("\n".join(lines) + "\n")


def timecodes(n, rate, step=1.0, start=(1, 2, 3, 4.567)):
    """SMPTE codes HH:MM:SS:FF.fff counting `step` timecode frames per row at `rate` timecode frames/s."""
    h, m, s, f = start
    out = []
    for _ in range(n):
        out.append(f"{h:02d}:{m:02d}:{s:02d}:{f:06.3f}")
        f += step
        if f >= rate - 1e-9:
            f -= rate
            s += 1
            if s == 60:
                s, m = 0, m + 1
    return out


def test_read_arkit_csv_real_layout(tmp_path, rng):
    F = 150
    W = rng.uniform(0, 1, size=(F, 61))
    p = tmp_path / "MySlate_7_iPhone.csv"
    write_live_link(p, W, timecodes(F, 60))
    names, Wr, fps = fm.read_arkit_csv(p)
    assert names == LIVE_LINK_COLUMNS[2:] and len(names) == 61
    np.testing.assert_allclose(Wr, W, rtol=0, atol=1e-15)
    assert fps == 60.0
    assert tuple(names[-9:]) == fm.ARKIT_POSE_COLUMNS
    # 60 Hz capture stamped with a 30 fps timecode: two rows per timecode frame (sub-frame .5)
    write_live_link(p, W, timecodes(F, 30, step=0.5, start=(0, 0, 59, 28.0)))
    assert fm.read_arkit_csv(p)[2] == 60.0
    # under one second: the timecode rate is unknown
    write_live_link(p, W[:20], timecodes(20, 60, start=(0, 0, 0, 1.0)))
    assert fm.read_arkit_csv(p)[2] is None
    with pytest.raises(InvalidArgumentError, match="pass fps="):
        fm.load_weights(p)
    assert fm.load_weights(p, fps=60)[2] == 60


@pytest.mark.parametrize("fps", [60.0, 30.0, 29.97])
def test_arkit_csv_round_trip(tmp_path, rng, fps):
    names = list(ICT_NAMES[:6]) + ["jawLeft", "browInnerUp"]
    W = rng.uniform(0, 1, size=(75, len(names)))
    p = tmp_path / "out.csv"
    fm.write_arkit_csv(p, names, W, fps, start=3723.5)
    header = p.read_text().splitlines()[0].split(",")
    assert header[:4] == ["Timecode", "BlendShapeCount", "BrowDownLeft", "BrowDownRight"]
    assert header[-2:] == ["JawLeft", "BrowInnerUp"]
    got_names, Wr, got_fps = fm.read_arkit_csv(p)
    np.testing.assert_allclose(Wr, W, atol=1e-9)
    assert got_fps == pytest.approx(fps, rel=1e-4)
    assert [fm.canonical_shape_name(n) for n in got_names] == names
    np.testing.assert_array_equal(fm.map_weights(got_names, Wr, names), Wr)


def test_timecode_parsing():
    assert fm.parse_timecode("01:02:03:04.567") == (3723, 4.567)
    assert fm.parse_timecode("00:00:01.250") == (1.25, None)
    assert fm.parse_timecode("garbage") is None
    assert fm.fps_from_timecodes(["00:00:00.000", "00:00:00.040", "00:00:00.080"]) == 25.0
    codes = timecodes(150, 60)
    del codes[70]  # a dropped row
    assert fm.fps_from_timecodes(codes) == 60.0


@pytest.mark.parametrize("body,match", [
    ("Frame,BlendShapeCount,EyeBlinkLeft\n", "line 1: the first column is 'Frame', expected 'Timecode'"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n01:00:00:00.000,2,0.1,0.2\n01:00:00:01.000,2,0.1\n",
     "line 3: 3 fields, the header has 4"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n01:00:00:00.000,2,0.1,x\n",
     r"line 2, column 4 \(JawOpen\): 'x' is not a number"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n1 o'clock,2,0.1,0.3\n", "line 2, column 1 \\(Timecode\\)"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n", "no data rows"),
    # the app writes the number of columns after BlendShapeCount (61 in its layout): a row that disagrees
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n01:00:00:00.000,2,0.1,0.2\n01:00:00:01.000,61,0.1,0.2\n",
     r"line 3, column 2 \(BlendShapeCount\): 61 blend shapes, but the header has 2 value columns after it"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n01:00:00:00.000,2.5,0.1,0.2\n",
     r"line 2, column 2 \(BlendShapeCount\): '2.5' is not a count"),
    ("Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n01:00:00:00.000,,0.1,0.2\n",
     r"line 2, column 2 \(BlendShapeCount\): '' is not a count"),
    ("", "empty file"),
])
def test_arkit_csv_malformed(tmp_path, body, match):
    p = tmp_path / "take.csv"
    p.write_text(body)
    with pytest.raises(FileFormatError, match="take.csv: " + match):
        fm.read_arkit_csv(p)


def test_arkit_csv_blend_shape_count_as_the_app_writes_it(tmp_path, rng):
    """61 value columns with BlendShapeCount 61 on every row (the app's own layout) read; " 61" and "061" are
    the same count; 52 (the shapes without the nine rotations) is refused, naming the first row."""
    p = tmp_path / "take.csv"
    W = rng.uniform(size=(6, 61))
    write_live_link(p, W, timecodes(6, 60))
    names, got, _ = fm.read_arkit_csv(p)
    assert names == LIVE_LINK_COLUMNS[2:] and np.array_equal(got, W)
    lines = p.read_text().splitlines()
    for cell, ok in ((" 61", True), ("061", True), ("52", False), ("-61", False), ("6_1", False)):
        rows = [ln.split(",") for ln in lines[1:]]
        for r in rows:
            r[1] = cell
        p.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
        if ok:
            assert np.array_equal(fm.read_arkit_csv(p)[1], W)
        else:
            with pytest.raises(FileFormatError, match=r"take.csv: line 2, column 2 \(BlendShapeCount\)"):
                fm.read_arkit_csv(p)


def test_arkit_csv_truncated(tmp_path, rng):
    p = tmp_path / "take.csv"
    write_live_link(p, rng.uniform(size=(10, 61)), timecodes(10, 60))
    text = p.read_text()
    p.write_text(text[: len(text) - 200])
    with pytest.raises(FileFormatError, match=r"take.csv: line 11: \d+ fields"):
        fm.read_arkit_csv(p)


def test_canonical_names():
    cases = {"EyeBlinkLeft": "eyeBlink_L", "eyeBlinkRight": "eyeBlink_R", "eyeBlink_L": "eyeBlink_L",
             "brow_lower_l": "brow_lower_L", "BrowInnerUp": "browInnerUp", "JawLeft": "jawLeft",
             "MouthRight": "mouthRight", "MouthSmileRight": "mouthSmile_R", "TongueOut": "tongueOut"}
    for src, want in cases.items():
        assert fm.canonical_shape_name(src) == want, src
    assert fm.arkit_csv_name("eyeBlink_L") == "EyeBlinkLeft"
    assert fm.arkit_csv_name("browInnerUp") == "BrowInnerUp"
    assert fm.arkit_csv_name("mouthLeft") == "MouthLeft"


def test_map_arkit_onto_ict_names(rng):
    src = LIVE_LINK_COLUMNS[2:]
    W = rng.uniform(0, 1, size=(7, len(src)))
    out = fm.map_weights(src, W, ICT_NAMES)
    col = {n: W[:, src.index(n)] for n in src}
    # hand-written expectations of the convention mapping
    expect = {"eyeBlink_L": "EyeBlinkLeft", "eyeLookIn_R": "EyeLookInRight", "jawLeft": "JawLeft",
              "jawRight": "JawRight", "mouthLeft": "MouthLeft", "mouthRight": "MouthRight",
              "browInnerUp_L": "BrowInnerUp", "browInnerUp_R": "BrowInnerUp", "cheekPuff_L": "CheekPuff",
              "cheekPuff_R": "CheekPuff", "mouthSmile_R": "MouthSmileRight", "mouthClose": "MouthClose",
              "noseSneer_L": "NoseSneerLeft", "mouthRollUpper": "MouthRollUpper"}
    for t, s in expect.items():
        np.testing.assert_array_equal(out[:, ICT_NAMES.index(t)], col[s])
    # every ICT shape is driven by exactly one channel; TongueOut and the head pose drive nothing
    G = fm.mapping_matrix(src, ICT_NAMES)
    assert np.all((G > 0).sum(axis=0) == 1) and np.all(G[G > 0] == 1)
    for s in ("TongueOut",) + fm.ARKIT_POSE_COLUMNS:
        assert not G[src.index(s)].any()
    with pytest.raises(InvalidArgumentError, match="TongueOut.*strict"):
        fm.map_weights(src, W, ICT_NAMES, strict=True)
    # sided channels onto an unsided rig shape: the mean of both sides
    out = fm.map_weights(src, W, ["mouthSmile", "tongueOut"])
    np.testing.assert_allclose(out[:, 0], 0.5 * (col["MouthSmileLeft"] + col["MouthSmileRight"]))
    np.testing.assert_array_equal(out[:, 1], col["TongueOut"])


def test_map_weights_with_mapping(rng, tmp_path):
    src = ["a_l", "a_r", "b", "c"]
    W = rng.uniform(0, 1, size=(9, 4))
    mapping = {"a_l": [["shapeA_L", 1.0]], "a_r": [["shapeA_R", 0.7], ["B", 0.5]], "b": [["B", 2.0]],
               "_unmapped": ["c"], "_note": "test"}
    tgt = ["shapeA_L", "shapeA_R", "B", "unused"]
    ref = np.zeros((9, 4))
    ref[:, 0] = W[:, 0]
    ref[:, 1] = 0.7 * W[:, 1]
    ref[:, 2] = 0.5 * W[:, 1] + 2.0 * W[:, 2]
    ref = np.clip(ref, 0, 1)
    np.testing.assert_allclose(fm.map_weights(src, W, tgt, mapping), ref, atol=1e-15)
    jp = tmp_path / "map.json"
    jp.write_text(json.dumps(mapping))
    np.testing.assert_allclose(fm.map_weights(src, W, tgt, str(jp), strict=True), ref, atol=1e-15)
    with pytest.raises(InvalidArgumentError, match="'a_r' maps to shape 'B'"):
        fm.map_weights(src, W, ["shapeA_L", "shapeA_R"], mapping)
    jp.write_text('{"a_l": [["x", 1.0]')
    with pytest.raises(FileFormatError, match="map.json: malformed JSON at line 1"):
        fm.map_weights(src, W, tgt, str(jp))
    with pytest.raises(InvalidArgumentError, match="'a_l'\\[0\\] must be a pair"):
        fm.map_weights(src, W, tgt, {"a_l": [[1, 2, 3]]})


def test_weights_npz(tmp_path, rng):
    W = rng.uniform(size=(12, 3))
    p = tmp_path / "track.npz"
    np.savez(p, weights=W, names=np.array(["jawOpen", "EyeBlinkLeft", "x"]), fps=np.array(24.0))
    names, Wr, fps = fm.read_weights_npz(p)
    assert names == ["jawOpen", "EyeBlinkLeft", "x"] and fps == 24.0
    np.testing.assert_array_equal(Wr, W)
    names, Wm, fps = fm.load_weights(p, target_names=["eyeBlink_L", "jawOpen"])
    np.testing.assert_array_equal(Wm, W[:, [1, 0]])
    np.savez(p, weights=W, names=np.array(["a", "b"]))
    with pytest.raises(FileFormatError, match=r"track.npz: field 'weights' has shape \(12, 3\)"):
        fm.read_weights_npz(p)
    np.savez(p, names=np.array(["a", "b"]))
    with pytest.raises(FileFormatError, match="field 'weights' is missing"):
        fm.read_weights_npz(p)
    p.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(FileFormatError, match="track.npz"):
        fm.read_weights_npz(p)


@pytest.mark.parametrize("case, match", [
    ("empty", r"field 'weights' has shape \(0, 3\); expected \(F >= 1, 3\)"),
    ("duplicate", "field 'names': channel 'jawOpen' appears twice"),
    ("complex", "field 'weights' must be numbers, got complex128"),
    ("strings", "field 'weights' must be numbers, got <U"),
    ("nan", r"field 'weights'\[2, 1\] is not finite"),
])
def test_weights_npz_refusals_name_the_file_and_field(tmp_path, rng, case, match):
    # attack 10: a weight track of 0 frames was read (then "zero-size array to reduction operation minimum"
    # from cgp info, "markers must have shape (F >= 1, ...)" from load_sequence: neither naming the file), two
    # columns of one channel were both mapped onto its shape, complex weights lost their imaginary part and
    # string weights were parsed; a NaN was named as "'weights'[np.int64(2), np.int64(1)]"
    W = rng.uniform(size=(6, 3))
    names = np.array(["jawOpen", "eyeBlink_L", "x"])
    fields = {"empty": dict(weights=W[:0], names=names), "duplicate": dict(weights=W, names=names[[0, 1, 0]]),
              "complex": dict(weights=W + 0j, names=names), "strings": dict(weights=W.astype(str), names=names),
              "nan": dict(weights=np.where(np.arange(18).reshape(6, 3) == 7, np.nan, W), names=names)}[case]
    p = tmp_path / "track.npz"
    np.savez(p, fps=np.array(30.0), **fields)
    with pytest.raises(FileFormatError, match="track.npz: " + match):
        fm.read_weights_npz(p)


# ------------------------------------------------------------------ rig shapes

def _tiny_rig(tmp_path, rng):
    n = 12
    neutral = rng.normal(size=(n, 3))
    faces = rng.integers(0, n, size=(10, 3))
    shapes = {"jawOpen": neutral + rng.normal(size=(n, 3)), "eyeBlink_L": neutral + rng.normal(size=(n, 3))}
    fm.write_obj(tmp_path / "neutral.obj", neutral, faces)
    (tmp_path / "shapes").mkdir()
    for k, v in shapes.items():
        fm.write_obj(tmp_path / "shapes" / f"{k}.obj", v, faces)
    return neutral, faces, shapes


def test_read_shapes_from_objs(tmp_path, rng):
    neutral, faces, shapes = _tiny_rig(tmp_path, rng)
    paths = {k: tmp_path / "shapes" / f"{k}.obj" for k in shapes}
    N, F, names, D = fm.read_shapes(tmp_path / "neutral.obj", paths)
    np.testing.assert_allclose(N, neutral, atol=1e-8)
    np.testing.assert_array_equal(F, faces)
    assert names == ["jawOpen", "eyeBlink_L"]
    for k, name in enumerate(names):
        np.testing.assert_allclose(D[k], shapes[name] - neutral, atol=1e-7)
    N2, F2, names2, D2 = fm.read_shapes(tmp_path / "neutral.obj", tmp_path / "shapes")  # folder, sorted
    assert names2 == ["eyeBlink_L", "jawOpen"]
    np.testing.assert_allclose(D2, D[::-1], atol=1e-12)
    fm.write_obj(tmp_path / "shapes" / "bad.obj", neutral[:5], faces[:0])
    with pytest.raises(InvalidArgumentError, match="bad.obj: shape 'bad' has 5 vertices"):
        fm.read_shapes(tmp_path / "neutral.obj", tmp_path / "shapes")
    with pytest.raises(InvalidArgumentError, match="neutral_obj is required"):
        fm.read_shapes(None, paths)


def test_read_shapes_npz(tmp_path, rng):
    n = 8
    neutral = rng.normal(size=(n, 3))
    faces = rng.integers(0, n, size=(6, 3)).astype(np.int32)
    deltas = rng.normal(size=(2, n, 3)).astype(np.float32)
    p = tmp_path / "bs.npz"
    np.savez(p, names=np.array(["jawOpen", "mouthLeft"]), deltas=deltas, faces=faces, neutral=neutral)
    N, F, names, D = fm.read_shapes(None, p)
    np.testing.assert_array_equal(N, neutral)
    np.testing.assert_array_equal(F, faces)
    np.testing.assert_array_equal(D, deltas)
    assert names == ["jawOpen", "mouthLeft"]
    np.savez(p, names=np.array(["jawOpen"]), deltas=deltas)
    with pytest.raises(FileFormatError, match=r"bs.npz: field 'deltas' has shape \(2, 8, 3\)"):
        fm.read_shapes(None, p)
    np.savez(p, names=np.array(["jawOpen", "mouthLeft"]), deltas=deltas)
    with pytest.raises(InvalidArgumentError, match="pass neutral_obj"):
        fm.read_shapes(None, p)


def test_load_rig_and_weight_track_sequence(tmp_path, rng):
    pytest.importorskip("cgp.rig")
    neutral, faces, shapes = _tiny_rig(tmp_path, rng)
    mv = np.array([0, 3, 5])
    rig = cgp.load_rig(tmp_path / "neutral.obj", shapes=tmp_path / "shapes", marker_vertices=mv,
                       layout=cgp.MarkerLayout(["p", "q", "r"]))
    F = 70
    W = rng.uniform(0, 1, size=(F, 61))
    p = tmp_path / "take.csv"
    write_live_link(p, W, timecodes(F, 60))
    seq = cgp.load_sequence(p, rig=rig, units="cm")
    assert seq.fps == 60.0 and seq.units == "cm" and seq.n_frames == F
    src = LIVE_LINK_COLUMNS[2:]
    w = np.stack([W[:, src.index("EyeBlinkLeft")], W[:, src.index("JawOpen")]], axis=1)  # folder order
    ref = neutral[mv] + np.einsum("fk,kmc->fmc", w, np.stack([shapes["eyeBlink_L"], shapes["jawOpen"]])[:, mv]
                                  - neutral[mv])
    np.testing.assert_allclose(seq.markers, ref, atol=1e-7)
    with pytest.raises(InvalidArgumentError, match="pass rig="):
        cgp.load_sequence(p)


# ------------------------------------------------------------------ real data: FACEGOOD track -> ICT rig

def _facegood(shared_data):
    ict = np.load(shared_data / "ict" / "blendshapes.npz")
    track = np.load(shared_data / "facegood" / "track_2_01.npz")
    mapping = json.loads((shared_data / "facegood" / "facs_to_arkit.json").read_text())
    return ict, track, mapping


def _reference_ict_weights(track, mapping, ict_names):
    """The README's formula: a = clip(sum_f gain(f, a) * w_f, 0, 1), built with a plain loop."""
    W = track["weights"].astype(np.float64)
    names = [str(n) for n in track["names"]]
    G = np.zeros((len(names), len(ict_names)))
    for facs, pairs in mapping.items():
        if facs.startswith("_"):
            continue
        for ict_name, gain in pairs:
            G[names.index(facs), ict_names.index(ict_name)] += gain
    return np.clip(W @ G, 0.0, 1.0)


def test_facegood_to_ict_weights(shared_data):
    ict, track, mapping = _facegood(shared_data)
    ict_names = [str(n) for n in ict["names"]]
    assert ict_names == ICT_NAMES
    ref = _reference_ict_weights(track, mapping, ict_names)
    path = shared_data / "facegood" / "track_2_01.npz"
    names, W, fps = fm.load_weights(path, ict_names, mapping=shared_data / "facegood" / "facs_to_arkit.json",
                                    strict=True)
    assert names == ict_names and fps == 30.0 and W.shape == (3295, 53)
    np.testing.assert_allclose(W, ref, atol=1e-12)
    # README sanity figure: jawOpen reaches 0.71 over track 2_01
    assert W[:, ict_names.index("jawOpen")].max() == pytest.approx(0.71, abs=0.01)
    # the rig read from the npz (and the neutral OBJ) matches the npz
    N, F, rn, D = fm.read_shapes(None, shared_data / "ict" / "blendshapes.npz")
    assert rn == ict_names
    np.testing.assert_array_equal(D, ict["deltas"])
    N2, F2, _, _ = fm.read_shapes(shared_data / "ict" / "neutral.obj", shared_data / "ict" / "blendshapes.npz")
    np.testing.assert_array_equal(F2, ict["faces"])
    np.testing.assert_allclose(N2, ict["neutral"], atol=1e-4)  # the OBJ keeps 6 significant digits
    frames = slice(1000, 1010)
    face = ict["neutral"].astype(np.float64) + np.tensordot(ref[frames], ict["deltas"].astype(np.float64), 1)
    mine = N + np.einsum("fk,knc->fnc", W[frames], D)
    np.testing.assert_allclose(mine, face, atol=1e-9)


def test_facegood_to_ict_rig_sequence(shared_data):
    pytest.importorskip("cgp.rig")
    ict, track, mapping = _facegood(shared_data)
    lm = ict["landmarks"].astype(np.int64)
    layout = cgp.MarkerLayout([f"lm{i:02d}" for i in range(lm.size)])
    rig = cgp.load_rig(shapes=shared_data / "ict" / "blendshapes.npz", marker_vertices=lm, layout=layout)
    seq = cgp.load_sequence(shared_data / "facegood" / "track_2_01.npz", rig=rig,
                            mapping=shared_data / "facegood" / "facs_to_arkit.json", units="cm")
    ref_w = _reference_ict_weights(track, mapping, [str(n) for n in ict["names"]])
    ref = ict["neutral"][lm].astype(np.float64) + np.einsum("fk,kmc->fmc", ref_w,
                                                            ict["deltas"][:, lm].astype(np.float64))
    assert seq.n_frames == 3295 and seq.fps == 30.0 and seq.units == "cm"
    np.testing.assert_allclose(seq.markers, ref, atol=1e-9)
