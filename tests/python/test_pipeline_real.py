"""The pipeline on real data: the ICT face (markers placed by cgp.place_markers) driven by a real FACEGOOD
speech track, with editing styles defined on the rig weights so the edited face is known on every frame.
Skips with a message when ../shared/data is absent."""
import json

import numpy as np
import pytest

import cgp

FRAMES = 900  # 30 s of the 110 s track keeps the test quick


@pytest.fixture(scope="module")
def ict(request):
    from conftest import SHARED_DATA
    path = SHARED_DATA / "ict" / "blendshapes.npz"
    track = SHARED_DATA / "facegood" / "track_2_01.npz"
    if not path.exists() or not track.exists():
        pytest.skip(f"real face data not found under {SHARED_DATA} (a fresh checkout has no ../shared)")
    d = np.load(path)
    names = [str(n) for n in d["names"]]
    placed = cgp.place_markers(d["neutral"].astype(np.float64), d["faces"], landmarks=d["landmarks"])
    rig = cgp.Rig(d["neutral"].astype(np.float64) * 10.0, d["faces"], names, d["deltas"].astype(np.float64) * 10.0,
                  marker_vertices=placed.vertices, layout=placed.layout)  # cm -> mm
    mapping = json.loads((SHARED_DATA / "facegood" / "facs_to_arkit.json").read_text())
    _, W, fps = cgp.load_weights(track, target_names=names, mapping=mapping)
    return rig, W[:FRAMES], fps


def rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def sadder(W, names):
    W = W.copy()
    for n, v in (("browInnerUp_L", 0.6), ("browInnerUp_R", 0.6), ("mouthFrown_L", 0.5), ("mouthFrown_R", 0.5)):
        W[:, names.index(n)] += v
    return np.clip(W, 0, 1)


def brows_with_jaw(W, names):
    """Cross-region: the brows rise with the jaw opening."""
    W = W.copy()
    jaw = W[:, names.index("jawOpen")]
    for n in ("browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R"):
        W[:, names.index(n)] += 1.2 * jaw
    return np.clip(W, 0, 1)


@pytest.mark.parametrize("style_fn,limit", [(sadder, 0.1), (brows_with_jaw, 0.35)])
def test_known_edit_on_a_real_speech_track(ict, style_fn, limit):
    rig, W, fps = ict
    names = list(rig.names)
    seq = rig.sequence(W, fps, mesh=None)
    truth = rig.markers(style_fn(W, names))
    keys = cgp.EditSession(seq).recommend_keyframes(12)
    session = cgp.EditSession(seq)
    for f in keys:
        session.edit(int(f), truth[f])
    result = session.apply([cgp.KeepSpeech()] if style_fn is sadder else [])
    held = np.setdiff1d(np.arange(len(W)), keys)
    rel = rmse(result.markers[held], truth[held]) / rmse(seq.markers[held], truth[held])
    assert rel < limit, rel  # the numpy prototype: 0.010 (sadder) and 0.09 (brows with jaw) at N = 12


def test_keep_speech_keeps_the_lip_sync(ict):
    rig, W, fps = ict
    names = list(rig.names)
    seq = rig.sequence(W, fps, mesh=None)
    truth = rig.markers(sadder(W, names))
    session = cgp.EditSession(seq)
    for f in cgp.EditSession(seq).recommend_keyframes(12):
        session.edit(int(f), truth[f])
    lay = seq.layout
    up, lo = lay.role("upper_lip_inner"), lay.role("lower_lip_inner")
    gap = lambda m: np.linalg.norm(m[:, up] - m[:, lo], axis=-1)
    kept = session.apply([cgp.KeepSpeech()]).markers
    # the mouth opening follows the original speech closely (the edit itself barely changes it)
    assert np.corrcoef(gap(kept), gap(seq.markers))[0, 1] > 0.99


def test_transfer_from_the_ict_face_to_the_facecap_head(ict):
    """Another face, another topology and another frame: facecap's head (its skin, welded) with the same
    default layout placed by cgp.place_markers from its openings; the style learnt on ICT + speech runs on
    facecap's own performance. The two rigs' 'sadder' shapes differ marker by marker, so the check is on
    what must carry over: inner brows go up and mouth corners go down, by about the right amount."""
    from conftest import SHARED_DATA
    path = SHARED_DATA / "facecap" / "facecap.npz"
    if not path.exists():
        pytest.skip(f"{path} not found")
    rig, W, fps = ict
    names = list(rig.names)
    seq = rig.sequence(W, fps, mesh=None)
    truth = rig.markers(sadder(W, names))
    session = cgp.EditSession(seq)
    for f in session.recommend_keyframes(12):
        session.edit(int(f), truth[f])
    style = session.learn()

    fc = np.load(path)
    faces = fc["weld_index"][fc["faces"]]
    skin = np.all(fc["component"][faces] == 0, axis=1)
    V = fc["neutral"].astype(np.float64) * 10.0
    placed = cgp.place_markers(V, faces[skin], regions="openings", frame=[[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert placed.layout.names == rig.layout.names
    fnames = [str(n) for n in fc["names"]]
    frig = cgp.Rig(V, fc["faces"], fnames, fc["deltas"].astype(np.float64) * 10.0,
                   marker_vertices=placed.vertices, layout=placed.layout)
    Wf = np.vstack([np.zeros((1, len(fnames))), fc["weights"].astype(np.float64)])  # frame 0 neutral
    target = frig.sequence(Wf, 30.0, mesh=None)
    result = style.apply(target)
    assert result.markers.shape == target.markers.shape and np.all(np.isfinite(result.markers))
    edit = result.markers - target.markers
    up = np.array([0.0, 0.0, -1.0])  # facecap's up is -z
    lay = placed.layout
    for m, sign in (("brow_inner_L", 1), ("brow_inner_R", 1), ("mouth_corner_L", -1), ("mouth_corner_R", -1)):
        along = np.median(edit[:, lay.index(m)] @ up)
        assert sign * along > 1.0, (m, along)  # mm, the ICT edit is ~2-3 mm there
    wt = Wf.copy()
    wt[:, fnames.index("browInnerUp")] += 0.6
    wt[:, fnames.index("mouthFrown_L")] += 0.5
    wt[:, fnames.index("mouthFrown_R")] += 0.5
    truth_fc = frig.markers(np.clip(wt, 0, 1))
    size = lambda a: np.sqrt(np.mean(np.sum(a ** 2, axis=-1)))
    ratio = size(edit) / size(truth_fc - target.markers)
    assert 0.5 < ratio < 2.0, ratio  # the transferred edit has about the size of facecap's own
