"""One path to an edit (issue 14): EditSession.apply, StyleModel.apply, the studio's "apply" / "apply style" and
the engine's cgp_editor (the embed example) run the same C editor with the same guard default and the same key
frames, so they give bit-identical markers, confidence and reports, and meshes within 1e-6, on the built-in
sample and on a real speech track (../shared/data), with and without constraints and the guard."""
import numpy as np
import pytest

import cgp
from cgp import sample

from test_embed import example_binary, read_output, write_markers, write_mesh

CASES = [(guard, constrained) for guard in (None, False) for constrained in (False, True)]


def _constraints(constrained):
    return [cgp.KeepSpeech(offset="style")] if constrained else []


def _sample_session():
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in range(3, 60, 14):
        s.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    s.learn(max_iter=50)
    return s


def _real_session():
    from conftest import SHARED_DATA
    from test_pipeline_real import sadder
    import json
    path, track = SHARED_DATA / "ict" / "blendshapes.npz", SHARED_DATA / "facegood" / "track_2_01.npz"
    if not path.exists() or not track.exists():
        pytest.skip(f"real face data not found under {SHARED_DATA} (a fresh checkout has no ../shared)")
    d = np.load(path)
    names = [str(n) for n in d["names"]]
    placed = cgp.place_markers(d["neutral"].astype(np.float64), d["faces"], landmarks=d["landmarks"])
    rig = cgp.Rig(d["neutral"].astype(np.float64), d["faces"], names, d["deltas"].astype(np.float64),
                  marker_vertices=placed.vertices, layout=placed.layout)
    mapping = json.loads((SHARED_DATA / "facegood" / "facs_to_arkit.json").read_text())
    _, W, fps = cgp.load_weights(track, target_names=names, mapping=mapping)
    W = W[:300]
    seq = rig.sequence(W, fps, mesh=None)  # markers only: the ICT mesh's factorisation would dominate the test
    truth = rig.markers(sadder(W, names))
    s = cgp.EditSession(seq)
    for f in (10, 75, 140, 205, 270):
        s.edit(f, truth[f])
    s.learn(max_iter=50)
    return s


@pytest.fixture(scope="module")
def sessions():
    return {"sample": _sample_session()}


def _session(sessions, which):
    if which not in sessions:
        sessions[which] = _real_session()
    return sessions[which]


def assert_same(a, b, mesh_atol=1e-6):
    np.testing.assert_array_equal(a.markers, b.markers)
    np.testing.assert_array_equal(a.confidence, b.confidence)
    for key in ("guard_factor", "novelty"):
        np.testing.assert_array_equal(a.report[key], b.report[key])
    fa, fb = a.report["frames"], b.report["frames"]
    assert (fa is None) == (fb is None)
    for ra, rb in zip(fa or (), fb or ()):
        assert (ra.method, ra.iterations, ra.all_met, ra.objective, ra.blend) == \
            (rb.method, rb.iterations, rb.all_met, rb.objective, rb.blend)
        np.testing.assert_array_equal(ra.residual, rb.residual)
    assert (a.mesh is None) == (b.mesh is None)
    if a.mesh is not None:
        np.testing.assert_allclose(a.mesh, b.mesh, rtol=0, atol=mesh_atol)
    if a.weights is not None or b.weights is not None:
        np.testing.assert_array_equal(a.weights, b.weights)


def test_one_guard_default_everywhere(sessions):
    s = sessions["sample"]
    style = s.style
    assert style.guard is True  # cgp_style_opts_default: on
    assert cgp.StyleModel.from_bytes(style.to_bytes()).guard is True
    on = s.apply()
    assert on.report["guard_factor"].min() < 1.0  # the guard is really on by default ...
    assert_same(on, s.apply(guard=True))
    off = s.apply(guard=False)
    assert np.all(off.report["guard_factor"] == 1.0) and np.abs(off.markers - on.markers).max() > 0
    # on frames unlike the learnt sequence (its motion x4) the guard matters: the default is the guarded edit
    seq = s.sequence
    n = seq.markers[seq.neutral]
    far = cgp.Sequence(n + 4.0 * (seq.markers - n), seq.layout, seq.fps, neutral=seq.neutral)
    t_on, t_off = style.apply(far, mesh=False), style.apply(far, guard=False, mesh=False)
    assert_same(t_on, style.apply(far, guard=True, mesh=False))
    assert t_on.report["novelty"].min() < 0.5 and np.abs(t_on.markers - t_off.markers).max() > 1e-3
    # ... and a style learnt with the guard off keeps that flag for every path, the file and the C editor
    s2 = cgp.EditSession(s.sequence)
    for f, m in s.edits.items():
        s2.edit(f, m)
    st2 = s2.learn(max_iter=50, guard=False)
    assert st2.guard is False and cgp.StyleModel.from_bytes(st2.to_bytes()).guard is False
    assert cgp.Editor(st2).guard is False
    assert_same(s2.apply(), off)


def test_key_frames_are_saved_and_kept_exactly(sessions, tmp_path):
    s = sessions["sample"]
    style = s.style
    r = s.apply()
    for f, m in s.edits.items():
        np.testing.assert_array_equal(r.markers[f], m)
    style.save(tmp_path / "s.cgps")
    loaded = cgp.StyleModel.load(tmp_path / "s.cgps")
    np.testing.assert_array_equal(loaded.edited_frames, s.edited_frames)
    np.testing.assert_array_equal(loaded.key_markers, np.stack([s.edits[f] for f in s.edited_frames]))
    # without key_frames the editor returns its own prediction there (not the edit)
    plain = style.apply(s.sequence)
    f0 = s.edited_frames[0]
    assert np.abs(plain.markers[f0] - s.edits[f0]).max() > 0
    assert_same(loaded.apply(s.sequence, key_frames=True), r)
    # another face: the style's key markers are on its own face
    with pytest.raises(cgp.errors.InvalidArgumentError, match="own face"):
        style.apply(sample.sequence(1, frames=20), key_frames=True)


@pytest.mark.parametrize("which", ["sample", "real"])
@pytest.mark.parametrize("guard,constrained", CASES)
def test_session_apply_equals_style_apply(sessions, which, guard, constrained):
    s = _session(sessions, which)
    c = _constraints(constrained)
    assert_same(s.apply(c, guard=guard), s.style.apply(s.sequence, c, guard=guard, key_frames=True))


@pytest.mark.parametrize("constrained", [False, True])
def test_studio_apply_equals_apply_style_and_session(sessions, tmp_path, constrained):
    pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
    from cgp.studio import Folders, StudioSession
    s = sessions["sample"]
    studio = StudioSession(s.sequence, Folders([tmp_path]))
    for f, m in s.edits.items():
        studio.edit_session.edit(f, m)
    msg = {"constraints": [{"type": "KeepSpeech", "offset": "style"}] if constrained else []}
    _, a = studio.handle({"op": "apply", **msg})
    ra = studio.result[1]
    _, b = studio.handle({"op": "apply_style", **msg})
    rb = studio.result[1]
    assert_same(ra, rb)
    np.testing.assert_array_equal(a["result"], b["result"])
    np.testing.assert_array_equal(a["confidence"], b["confidence"])
    # and equal to the library's own paths with the same default guard
    assert_same(ra, s.apply(_constraints(constrained)))


@pytest.mark.parametrize("guard,constrained", CASES)
def test_engine_editor_equals_session_apply(sessions, tmp_path, guard, constrained):
    """The embed example (cgp_editor_edit_frame per frame, the style's key frames via cgp_editor_set_key_frames)
    against EditSession.apply: markers, confidence and reports bit for bit, the mesh to 1e-6."""
    exe = example_binary()
    s = sessions["sample"]
    seq = s.sequence
    expected = s.apply(_constraints(constrained), guard=guard)
    s.style.save(tmp_path / "style.cgps")
    write_markers(tmp_path / "markers.bin", seq.markers, None)  # no target neutral: the style's own face
    write_mesh(tmp_path / "mesh.bin", seq.rest_vertices, seq.faces, seq.marker_vertices)
    args = [exe, str(tmp_path / "style.cgps"), str(tmp_path / "markers.bin"), str(tmp_path / "mesh.bin"),
            str(tmp_path / "out.bin"), "--key-frames"]
    if constrained:
        args.append("--keep-speech-motion")
    if guard is not None:
        args.append("--guard=on" if guard else "--guard=off")
    import subprocess
    run = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    markers, conf, verts, facts = read_output(tmp_path / "out.bin", with_reports=True)
    np.testing.assert_array_equal(markers, expected.markers)
    np.testing.assert_array_equal(conf, expected.confidence)
    np.testing.assert_array_equal(facts[:, 0], expected.report["guard_factor"])
    np.testing.assert_array_equal(facts[:, 1], expected.report["novelty"])
    if constrained:
        np.testing.assert_array_equal(facts[:, 3], [r.objective for r in expected.report["frames"]])
    # the example's mesh is float64 through the editor's deformer; the session's the float32 result mesh
    ref = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
    np.testing.assert_allclose(verts, ref.deform_sequence(expected.markers, dtype="float64"), rtol=0, atol=1e-6)
    np.testing.assert_allclose(verts, expected.mesh, rtol=2e-7, atol=1e-6)


# ---------------------------------------------------------------- rig sequences (issue 15)

def _rig_session_sample():
    rig = sample.face(seed=0).rig
    W = sample.performance(seed=0, frames=160).weights
    seq = rig.sequence(W, 30.0, mesh=None)  # markers only: the weights are the point here
    names = list(rig.names)
    Wt = W.copy()  # brows up with the jaw: a context-dependent weight-space edit
    for n in ("browInnerUp", "browOuterUp_L", "browOuterUp_R"):
        Wt[:, names.index(n)] += 0.8 * W[:, names.index("jawOpen")]
    Wt = np.clip(Wt, 0, 1)
    s = cgp.EditSession(seq)
    for f in np.linspace(5, 155, 10).astype(int):
        s.edit(int(f), rig.markers(Wt[f]))
    return s


def _rig_session_real():
    s = _real_session()
    seq = s.sequence
    r = cgp.EditSession(seq.rig.sequence(seq.weights, seq.fps, mesh=None))
    for f, m in s.edits.items():
        r.edit(f, m)
    return r


@pytest.fixture(scope="module")
def rig_sessions():
    return {}


def _rig_session(rig_sessions, which):
    if which not in rig_sessions:
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = _rig_session_sample() if which == "sample" else _rig_session_real()
            s.learn(max_iter=50)
        rig_sessions[which] = s
    return rig_sessions[which]


@pytest.mark.parametrize("which", ["sample", "real"])
@pytest.mark.parametrize("space", [None, "markers", "weights", "both"])
def test_rig_weights_one_path(rig_sessions, tmp_path, which, space):
    """Edited rig weights: EditSession.apply, StyleModel.apply of the saved and loaded style, and the C editor's
    weights path (cgp.Editor) bit for bit in every space; markers, confidence and reports too."""
    s = _rig_session(rig_sessions, which)
    seq = s.sequence
    style = s.style
    assert style.weight_gp is not None and style.weight_shapes == list(seq.rig.names)
    assert style.weight_space in ("markers", "weights", "both")  # "auto" resolved by learn
    a = s.apply(space=space)
    used = a.report["weight_space"]["space"]
    assert used == (style.weight_space if space is None else space)
    style.save(tmp_path / "rig.cgps")
    loaded = cgp.StyleModel.load(tmp_path / "rig.cgps")
    assert loaded.weight_space == style.weight_space and loaded.weight_shapes == style.weight_shapes
    assert loaded.weight_selection == style.weight_selection
    b = loaded.apply(seq, space=space, key_frames=True, mesh=False)
    assert_same(a, b)
    assert b.report["weight_space"]["space"] == used
    np.testing.assert_array_equal(a.report["rig_residual"], b.report["rig_residual"])
    # the engine's calls: a C editor of the loaded style on the rig, in its default (the style's) space
    ed = cgp.Editor(loaded, target_neutral=None)
    ed.set_key_frames(loaded.edited_frames, loaded.key_markers)
    ed.set_rig(seq.rig)
    if space is not None:
        ed.set_weight_space(space)
    assert ed.weight_space == used
    W, markers, _, conf, rep = ed.edit_weights(seq.weights, threads=3)
    np.testing.assert_array_equal(W, a.weights)
    np.testing.assert_array_equal(markers, a.markers)
    np.testing.assert_array_equal(conf, a.confidence)
    # per frame (the engine's loop, each frame cold) reaches the sequence call's KKT points: a chunk's first
    # frame bit for bit, the others (warm-started in the sequence) within the solver's KKT tolerance
    np.testing.assert_array_equal(ed.edit_frame_weights(0, seq.weights[0])[0], W[0])
    for f in (7, len(W) - 1):
        np.testing.assert_allclose(ed.edit_frame_weights(f, seq.weights[f])[0], W[f], rtol=0, atol=1e-8)


def test_rig_default_space_is_the_styles_everywhere(rig_sessions, tmp_path):
    """One default: learn(space=None) is weight_space.DEFAULT_SPACE ("auto", resolved by leave-one-out) and
    every apply without a space uses the saved choice; a style learnt with another space keeps that one."""
    s = _rig_session(rig_sessions, "sample")
    style = s.style
    loo = style.weight_selection["loo_error"]
    assert cgp.weight_space.DEFAULT_SPACE == "auto" and style.weight_selection["requested"] == "auto"
    assert style.weight_space == min(("markers", "weights", "both"), key=lambda k: loo[k])
    np.testing.assert_array_equal(s.apply().weights, s.apply(space="auto").weights)
    s2 = cgp.EditSession(s.sequence)
    for f, m in s.edits.items():
        s2.edit(f, m)
    st2 = s2.learn(max_iter=50, space="both")
    assert st2.weight_space == "both"
    st2.save(tmp_path / "both.cgps")
    back = cgp.StyleModel.load(tmp_path / "both.cgps")
    ed = cgp.Editor(back)
    ed.set_rig(s.sequence.rig)
    assert back.weight_space == "both" and ed.weight_space == "both"
    np.testing.assert_array_equal(back.apply(s.sequence, key_frames=True, mesh=False).weights,
                                  s2.apply(space="both").weights)
    # a style learnt without a rig has no weight-space model: "markers", and asking for more is refused
    plain = cgp.EditSession(cgp.Sequence(s.sequence.markers, s.sequence.layout, 30.0))
    for f, m in s.edits.items():
        plain.edit(f, m)
    pst = plain.learn(max_iter=50)
    assert pst.weight_gp is None and pst.weight_space == "markers"
    r = pst.apply(s.sequence, mesh=False)
    assert r.report["weight_space"]["space"] == "markers" and r.weights is not None
    with pytest.raises(cgp.errors.InvalidArgumentError, match="weight-space"):
        pst.apply(s.sequence, space="weights", mesh=False)


def test_rig_studio_apply_equals_session(rig_sessions, tmp_path):
    """The studio's "apply" and "apply style" on a rig take give the session's weights bit for bit (the style's
    saved space), and send them to the page."""
    pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
    from cgp.studio import Folders, StudioSession
    s = _rig_session(rig_sessions, "sample")
    studio = StudioSession(s.sequence, Folders([tmp_path]))
    for f, m in s.edits.items():
        studio.edit_session.edit(f, m)
    _, a = studio.handle({"op": "apply", "constraints": []})
    ra = studio.result[1]
    _, b = studio.handle({"op": "apply_style", "constraints": []})
    rb = studio.result[1]
    expected = s.apply()
    for r in (ra, rb):
        assert r.report["weight_space"]["space"] == expected.report["weight_space"]["space"]
        np.testing.assert_array_equal(r.weights, expected.weights)
    np.testing.assert_array_equal(a["result_weights"], expected.weights.astype(np.float32))
