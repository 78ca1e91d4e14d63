"""The whole pipeline on the built-in sample, against ground truth made with the sample rig: an editing style
is a function of the rig weights, so the edited face is known on every frame."""
import numpy as np
import pytest

import cgp
from cgp import sample

FRAMES = 500


@pytest.fixture(scope="module")
def face():
    return sample.face(0)


@pytest.fixture(scope="module")
def perf():
    return sample.performance(0, FRAMES)


def _w(perf, names, name):
    return perf.weights[:, list(names).index(name)]


def sadder(weights, names):
    """Constant style: inner brows up, mouth corners down; speech channels untouched."""
    w = weights.copy()
    names = list(names)
    w[:, names.index("browInnerUp")] += 0.6
    w[:, names.index("mouthFrown_L")] += 0.5
    w[:, names.index("mouthFrown_R")] += 0.5
    return np.clip(w, 0, 1)


def exaggerate_open(weights, names):
    """Context-dependent style: mouth and jaw shapes exaggerated only while the mouth is open."""
    w = weights.copy()
    j = names.index("jawOpen")
    gate = np.clip((w[:, j] - 0.15) / 0.2, 0, 1)
    for n in ("jawOpen", "mouthPucker", "mouthFunnel"):
        w[:, names.index(n)] *= 1.0 + 0.8 * gate
    return np.clip(w, 0, 1.5)


def rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def time_interpolation(original, frames, edited):
    """Baseline: the edit displacement at the edited frames, linearly interpolated over time."""
    F = original.shape[0]
    disp = np.stack([edited[i] - original[f] for i, f in enumerate(frames)])  # (K, M, 3)
    t = np.arange(F)
    out = np.empty_like(original)
    flat = disp.reshape(len(frames), -1)
    interp = np.stack([np.interp(t, frames, flat[:, c]) for c in range(flat.shape[1])], 1)
    out[:] = original + interp.reshape(original.shape)
    return out


def make_session(face, perf, style_fn, frames, mesh=None):
    seq = face.rig.sequence(perf.weights, perf.fps, mesh=mesh)
    truth = face.rig.markers(style_fn(perf.weights, list(perf.names)))
    session = cgp.EditSession(seq)
    for f in frames:
        session.edit(int(f), truth[f])
    return seq, truth, session


EVEN20 = np.linspace(5, FRAMES - 5, 20).astype(int)


def test_constant_edit_is_recovered_on_every_other_frame(face, perf):
    seq, truth, session = make_session(face, perf, sadder, EVEN20)
    result = session.apply()
    held = np.setdiff1d(np.arange(FRAMES), EVEN20)
    rel = rmse(result.markers[held], truth[held]) / rmse(seq.markers[held], truth[held])
    assert rel < 0.05, rel  # the numpy prototype measured 0.01-0.095 on real tracks


def test_keep_speech_with_the_style_offset_keeps_lip_motion_and_the_mood(face, perf):
    """'Sadder' with KeepSpeech: Eq. 5 as written holds the speech components at their input values, so the
    part of the frown that lies on them is lost; offset="style" holds them at the input plus the style's mean
    edit: their motion (the lip-sync) is the input's exactly, and the frown comes through."""
    seq, truth, session = make_session(face, perf, sadder, EVEN20)
    session.learn()
    held = np.setdiff1d(np.arange(FRAMES), EVEN20)
    base = rmse(seq.markers[held], truth[held])
    plain = session.apply([cgp.KeepSpeech()])
    shifted = session.apply([cgp.KeepSpeech(offset="style")])
    free = session.apply()
    model = session.style.region_model
    speech = model.labels == "speech"
    assert speech.any()
    X, Ys = model.encode(seq.markers), model.encode(shifted.markers)
    c = session.style.gp.mean_edit()
    # on the unedited frames (edited ones reproduce their edits) the speech components move with the input,
    # shifted by the style's mean edit on them
    np.testing.assert_allclose((Ys - X)[held][:, speech], np.broadcast_to(c[speech], (len(held), speech.sum())),
                               atol=1e-6)
    np.testing.assert_allclose((model.encode(plain.markers) - X)[held][:, speech], 0, atol=1e-6)
    rel = {k: rmse(r.markers[held], truth[held]) / base for k, r in
           (("plain", plain), ("shifted", shifted), ("free", free))}
    # measured: plain 0.52, shifted 0.015, no KeepSpeech 0.015 (relative held-out error)
    assert rel["shifted"] < 0.1 * rel["plain"] and rel["shifted"] < 1.2 * rel["free"] + 0.005, rel


@pytest.mark.parametrize("frames", ["even", "recommended"])
def test_context_dependent_edit_beats_no_edit_and_time_interpolation(face, perf, frames):
    """A known edit on 20 of 500 frames: exaggerate mouth and jaw only while the mouth is open."""
    seq = face.rig.sequence(perf.weights, perf.fps, mesh=None)
    keys = EVEN20 if frames == "even" else cgp.EditSession(seq).recommend_keyframes(20)
    seq, truth, session = make_session(face, perf, exaggerate_open, keys)
    result = session.apply()
    held = np.setdiff1d(np.arange(FRAMES), keys)
    err = rmse(result.markers[held], truth[held])
    none = rmse(seq.markers[held], truth[held])
    interp = rmse(time_interpolation(seq.markers, np.sort(keys), truth[np.sort(keys)])[held], truth[held])
    assert err < 0.7 * none, (err, none)
    assert err < 0.7 * interp, (err, interp)
    np.testing.assert_array_equal(result.markers[keys], truth[keys])  # edited frames keep their edits


def test_edited_frames_are_reproduced_within_the_gp_noise(face, perf):
    seq, truth, session = make_session(face, perf, sadder, EVEN20)
    style = session.learn()
    raw = style.apply(seq, guard=False)  # the GP prediction, without the session's exact override
    edit_size = rmse(truth[EVEN20], seq.markers[EVEN20])
    assert rmse(raw.markers[EVEN20], truth[EVEN20]) < 0.05 * edit_size


def test_confidence_is_highest_at_edited_frames(face, perf):
    seq, truth, session = make_session(face, perf, exaggerate_open, EVEN20)
    result = session.apply()
    c = result.confidence
    assert c.shape == (FRAMES,) and np.all((c >= 0) & (c <= 1))
    others = np.setdiff1d(np.arange(FRAMES), EVEN20)
    assert c[EVEN20].mean() > c[others].mean()
    assert c[EVEN20].min() > 0.9
    # frames far (in the GP's feature space) from every edited frame are the least confident
    gp = session.style.gp
    X = session.style.region_model.encode(seq.markers) / np.asarray(gp.lengthscale)
    d = np.min(np.linalg.norm(X[others][:, None] - X[EVEN20][None], axis=-1), axis=1)
    near, far = others[d <= np.quantile(d, 0.1)], others[d >= np.quantile(d, 0.9)]
    assert c[far].mean() < c[near].mean()


def test_recommended_keyframes_lower_held_out_error_faster_than_even_spacing(face, perf):
    seq = face.rig.sequence(perf.weights, perf.fps, mesh=None)
    truth = face.rig.markers(exaggerate_open(perf.weights, list(perf.names)))
    errors = {}
    for kind in ("even", "recommended"):
        for k in (4, 8, 12):
            if kind == "even":
                frames = np.linspace(5, FRAMES - 5, k).astype(int)
            else:
                frames = cgp.EditSession(seq).recommend_keyframes(k)
            session = cgp.EditSession(seq)
            for f in frames:
                session.edit(int(f), truth[f])
            held = np.setdiff1d(np.arange(FRAMES), frames)
            errors[kind, k] = rmse(session.apply().markers[held], truth[held])
    mean = {kind: np.mean([errors[kind, k] for k in (4, 8, 12)]) for kind in ("even", "recommended")}
    assert mean["recommended"] < 0.8 * mean["even"], errors
    assert errors["recommended", 12] < errors["recommended", 4], errors  # more edits help


def test_saved_and_loaded_style_gives_bit_identical_results(face, perf, tmp_path):
    seq, truth, session = make_session(face, perf, sadder, EVEN20[:8])
    style = session.learn()
    path = tmp_path / "sadder.cgp"
    style.save(path)
    again = cgp.StyleModel.load(path)
    a = style.apply(seq, [cgp.KeepSpeech()])
    b = again.apply(seq, [cgp.KeepSpeech()])
    np.testing.assert_array_equal(a.markers, b.markers)
    np.testing.assert_array_equal(a.confidence, b.confidence)


def test_transfer_to_a_second_generated_face(face, perf):
    _, _, session = make_session(face, perf, sadder, EVEN20)
    style = session.learn()
    other = sample.face(1)
    assert other.n_vertices != face.n_vertices  # another topology
    perf2 = sample.performance(1, 300)
    seq2 = other.rig.sequence(perf2.weights, perf2.fps, mesh=None)
    truth2 = other.rig.markers(sadder(perf2.weights, list(perf2.names)))
    result = style.apply(seq2)
    assert result.markers.shape == seq2.markers.shape
    assert rmse(result.markers, truth2) < 0.6 * rmse(seq2.markers, truth2)


def test_drag_with_region_follow_moves_the_region_and_nothing_else(face, perf):
    seq = face.rig.sequence(perf.weights[:50], perf.fps, mesh="rest")
    session = cgp.EditSession(seq)
    lay = seq.layout
    corner = lay.index("mouth_corner_L")
    out = session.drag(10, {"mouth_corner_L": (0.0, -2.0, 0.0)}, follow="region")
    moved = out.markers - seq.markers[10]
    np.testing.assert_allclose(moved[corner], [0.0, -2.0, 0.0], atol=1e-12)
    mouth = lay.region_indices("mouth")
    others = np.setdiff1d(np.arange(len(lay)), mouth)
    np.testing.assert_array_equal(moved[others], 0.0)
    followers = np.setdiff1d(mouth, [corner])
    amount = np.linalg.norm(moved[followers], axis=1)
    assert amount.max() > 0.05 and amount.max() < 2.0
    # the frame's mesh puts every marker vertex on its marker
    np.testing.assert_allclose(out.mesh[seq.marker_vertices], out.markers, atol=1e-8)
    assert list(session.edits) == [10]


def test_mesh_output_follows_the_edited_markers(face, perf):
    seq, truth, session = make_session(face, perf, sadder, EVEN20[:6], mesh="rest")
    result = session.apply()
    assert result.mesh.shape == (FRAMES, face.n_vertices, 3)
    np.testing.assert_allclose(result.mesh[:, seq.marker_vertices], result.markers, atol=1e-4)


def test_apply_writes_meshes_only_into_an_array_nobody_holds(face, perf):
    """EditSession.apply writes the next whole-sequence meshes into the last ones when nothing outside the
    session refers to them (no 59 MB of new pages per apply in a drag); a held result, or a view of it, keeps
    its meshes, and every mesh equals a fresh deform of its markers."""
    seq, truth, session = make_session(face, perf, sadder, EVEN20[:6], mesh="rest")
    deformer = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
    three = [cgp.KeepSpeech(), cgp.MouthWidth(scale=1.1)]

    def address(a):
        return a.__array_interface__["data"][0]

    first = session.apply()
    kept = first.mesh.copy()
    second = session.apply(three)  # `first` is held: a new array
    assert address(second.mesh) != address(first.mesh)
    np.testing.assert_array_equal(first.mesh, kept)
    np.testing.assert_array_equal(second.mesh, deformer.deform_sequence(second.markers, dtype="float32"))
    where = address(second.mesh)
    del second
    third = session.apply()  # `second` was dropped: written into its array
    assert address(third.mesh) == where
    np.testing.assert_array_equal(third.mesh, kept)
    view = third.mesh[3]
    before = view.copy()
    where = address(third.mesh)
    del third
    fourth = session.apply(three)  # a view of `third`'s meshes is alive: left alone
    assert address(fourth.mesh) != where
    np.testing.assert_array_equal(view, before)
    np.testing.assert_array_equal(fourth.mesh, deformer.deform_sequence(fourth.markers, dtype="float32"))


def test_regions_constraint_leaves_other_regions_untouched(face, perf):
    seq, truth, session = make_session(face, perf, sadder, EVEN20)
    result = session.apply([cgp.Regions(["forehead"])])
    held = np.setdiff1d(np.arange(FRAMES), EVEN20)
    outside = np.setdiff1d(np.arange(seq.n_markers), seq.layout.region_indices("forehead"))
    np.testing.assert_array_equal(result.markers[held][:, outside], seq.markers[held][:, outside])
    assert not np.array_equal(result.markers[held], seq.markers[held])


def test_bad_input_is_refused_with_clear_errors(face, perf):
    seq = face.rig.sequence(perf.weights[:40], perf.fps, mesh=None)
    session = cgp.EditSession(seq)
    with pytest.raises(cgp.errors.StateError, match="no edits"):
        session.learn()
    with pytest.raises(ValueError, match=r"shape \(90, 3\)"):
        session.edit(3, np.zeros((89, 3)))
    with pytest.raises(ValueError, match="outside"):
        session.edit(40, seq.markers[0])
    bad = seq.markers[3].copy()
    bad[4, 1] = np.nan
    with pytest.raises(cgp.errors.NonFiniteError, match=r"^markers\[4, 1\] is not finite"):  # as C raises
        session.edit(3, bad)
    with pytest.raises(ValueError, match="unknown marker"):
        session.drag(3, {"no_such_marker": (0, 1, 0)})
    with pytest.raises(ValueError, match="needs a sequence with a mesh"):
        session.drag(3, {"chin_C": (0, 1, 0)}, follow="region")
    with pytest.raises(ValueError, match="no edit"):
        session.remove(5)
    session.edit(3, seq.markers[3] + 0.5)
    style = session.learn()
    small = cgp.MarkerLayout(["a", "b", "c"], ["mouth"] * 3)
    with pytest.raises(ValueError, match="layout"):
        style.apply(cgp.Sequence(np.zeros((5, 3, 3)), small, 30))


def test_a_forked_child_applies_and_frees_what_its_parent_made():
    """Python's multiprocessing forks by default on Linux: a child inherits sessions, styles and editors whose
    helper threads stayed in the parent. It applies with the same bits and frees them (that free used to wait
    forever to join the parent's threads). The child gets 60 s before the test calls it hung."""
    import os
    import signal

    seq = cgp.sample.sequence(0, frames=300)
    session = cgp.EditSession(seq)
    for f in (10, 150, 290):
        session.edit(f, seq.markers[f] + 0.5)
    style = session.learn()
    ref = session.apply()  # the teams (deformer, editor, GP) made and used here
    style.gp.predict(style.region_model.encode(seq.markers))
    pid = os.fork()
    if pid == 0:  # the child: report by exit code only
        code = 1
        try:
            signal.alarm(60)
            out = session.apply()
            same = np.array_equal(out.markers, ref.markers) and np.array_equal(out.mesh, ref.mesh)
            del out, session, style
            import gc
            gc.collect()
            code = 0 if same else 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
