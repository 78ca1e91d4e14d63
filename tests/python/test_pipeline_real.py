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
