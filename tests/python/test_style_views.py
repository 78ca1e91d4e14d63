"""A style's region model and GP are borrowed, read-only views of the C style's own (cgp_style_region_model /
cgp_style_gp), not copies (issue 14): nothing can change them through Python, a view keeps the style alive,
and the results equal those of independent copies bit for bit."""
import gc

import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import StateError


@pytest.fixture(scope="module")
def learnt(tmp_path_factory):
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    for f in range(3, 60, 14):
        s.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    style = s.learn(max_iter=40)
    path = tmp_path_factory.mktemp("views") / "style.cgp"
    style.save(path)
    return seq, style, path


def test_learnt_and_loaded_styles_hold_views(learnt):
    seq, style, path = learnt
    for st in (style, cgp.StyleModel.load(path), cgp.StyleModel.from_bytes(style.to_bytes())):
        assert st.region_model.is_view and st.gp.is_view
        assert not st.region_model.copy().is_view and not st.gp.copy().is_view


def test_nothing_can_modify_a_view(learnt):
    seq, style, path = learnt
    loaded = cgp.StyleModel.load(path)
    model, gp = loaded.region_model, loaded.gp
    labels, X = model.labels.copy(), model.encode(seq.markers[:5])
    U0, V0 = gp.predict(X)
    with pytest.raises(StateError, match="^set_labels: .*read-only view"):
        model.set_labels(["speech"] * model.n_features)
    with pytest.raises(StateError, match="read-only view"):
        model.labels = ["expression"] * model.n_features
    with pytest.raises(StateError, match="read-only view"):
        model._h.set_metadata(b"{}")
    with pytest.raises(StateError, match="read-only view"):
        model._h.augment(seq.markers[:2], 0.0)
    with pytest.raises(StateError, match="^fit: .*read-only view"):
        gp.fit(X, X)
    with pytest.raises(StateError, match="^fit: .*read-only view"):
        gp._gp.fit(X, X)
    # augment returns a new model; the view is unchanged
    grown = model.augment(seq.markers[:3] * 1.01, threshold=0.0)
    assert not grown.is_view and model.n_features == loaded.region_model.n_features
    np.testing.assert_array_equal(model.labels, labels)
    np.testing.assert_array_equal(model.encode(seq.markers[:5]), X)
    U1, V1 = gp.predict(X)
    np.testing.assert_array_equal(U1, U0)
    np.testing.assert_array_equal(V1, V0)
    # a copy can be changed, and that leaves the style's own alone
    mine = model.copy()
    mine.set_labels(["speech"] * model.n_features)
    assert (mine.labels == "speech").all()
    np.testing.assert_array_equal(loaded.region_model.labels, labels)


def test_a_view_keeps_its_style_alive(learnt):
    seq, style, path = learnt
    loaded = cgp.StyleModel.load(path)
    X = loaded.region_model.encode(seq.markers[:7])
    U0, _ = loaded.gp.predict(X)
    model, gp = loaded.region_model, loaded.gp
    del loaded
    gc.collect()
    for _ in range(3):  # churn the allocator: a dangling pointer would read freed memory
        cgp.StyleModel.load(path).apply(seq, mesh=False)
        gc.collect()
    np.testing.assert_array_equal(model.encode(seq.markers[:7]), X)
    np.testing.assert_array_equal(gp.predict(X)[0], U0)


def test_results_equal_those_of_copies(learnt):
    seq, style, path = learnt
    loaded = cgp.StyleModel.load(path)
    X = seq.markers
    np.testing.assert_array_equal(loaded.region_model.encode(X), loaded.region_model.copy().encode(X))
    Y = loaded.region_model.encode(X)
    for a, b in zip(loaded.gp.predict(Y), loaded.gp.copy().predict(Y)):
        np.testing.assert_array_equal(a, b)
    copied = cgp.StyleModel(loaded.region_model.copy(), loaded.gp.copy(), loaded.layout, loaded.source_neutral,
                            fps=loaded.fps, edited_frames=loaded.edited_frames,
                            source_features=style.source_features, units=loaded.units,
                            key_markers=loaded.key_markers, guard=loaded.guard)
    for constraints in ([], [cgp.KeepSpeech(offset="style")]):
        a = loaded.apply(seq, constraints, mesh=False)
        b = copied.apply(seq, constraints, mesh=False)
        c = style.apply(seq, constraints, mesh=False)
        for r in (b, c):
            np.testing.assert_array_equal(a.markers, r.markers)
            np.testing.assert_array_equal(a.confidence, r.confidence)
            np.testing.assert_array_equal(a.report["guard_factor"], r.report["guard_factor"])
