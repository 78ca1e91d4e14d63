"""progress= beyond the editor (issue 14): batch deform, the rig's and the solver's sequence solves, the GP and
region-model fits and EditSession.learn. Each reports rising fractions ending at 1, changes no result, cancels
with CancelledError on a true return and lets an exception raised by the callback through as itself; the CLI
wires them to its tqdm bar."""
import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import CancelledError


class Stop(Exception):
    pass


def check_rising(seen):
    assert seen and seen[-1] == 1.0
    assert all(0.0 < a < b <= 1.0 for a, b in zip(seen, seen[1:])) and seen[0] > 0.0


def raising(_fraction):
    raise Stop("from the callback")


@pytest.fixture(scope="module")
def learnt():
    seq = sample.sequence(0, frames=60)
    s = cgp.EditSession(seq)
    wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
    for f in range(0, 60, 10):
        s.edit(f, seq.markers[f] + wave * (1 + 0.02 * f))
    return seq, s, s.learn(max_iter=60)


def test_deform_sequence_progress_and_cancel():
    rng = np.random.default_rng(3)
    x, y = np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8))
    V = np.stack([x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel())], 1)
    F = np.array([(j * 8 + i, j * 8 + i + 1, (j + 1) * 8 + i) for j in range(7) for i in range(7)] +
                 [(j * 8 + i + 1, (j + 1) * 8 + i + 1, (j + 1) * 8 + i) for j in range(7) for i in range(7)])
    handles = np.array([0, 7, 56, 63, 27], dtype=np.int64)
    d = cgp.ThinShellDeformer(V, F, handles)
    H = V[handles][None] + 0.1 * rng.random((600, len(handles), 3))
    ref = d.deform_sequence(H, threads=2)
    seen = []
    np.testing.assert_array_equal(d.deform_sequence(H, threads=1, progress=seen.append), ref)
    assert seen == [256 / 600, 512 / 600, 1.0]
    out = np.full_like(ref, -7.0)
    with pytest.raises(CancelledError, match="256 of 600"):
        d.deform_sequence(H, out=out, progress=lambda f: True)
    np.testing.assert_array_equal(out[:256], ref[:256])
    assert (out[256:] == -7.0).all()
    with pytest.raises(Stop):
        d.deform_sequence(H, progress=raising)
    with pytest.raises(TypeError, match="progress"):
        d.deform_sequence(H, progress=3)
    np.testing.assert_array_equal(d.deform_sequence(H), ref)  # the callback is gone after the call


def test_rig_solve_weights_progress_and_cancel():
    rng = np.random.default_rng(5)
    K, M, n = 6, 10, 20
    V = rng.normal(size=(n, 3)) * 10
    rig = cgp.Rig(V, np.array([[i, i + 1, i + 2] for i in range(n - 2)]), [f"s{k}" for k in range(K)],
                  rng.normal(size=(K, n, 3)), marker_vertices=np.arange(M),
                  layout=cgp.MarkerLayout([f"m{i}" for i in range(M)]))
    W = 0.5 + 0.4 * np.sin(0.03 * np.arange(600)[:, None] * np.arange(1, K + 1))
    markers = rig.markers(W)
    for smooth, calls in ((0.0, 3), (0.2, 6)):
        ref = rig.solve_weights(markers, smooth=smooth, threads=2)
        seen = []
        np.testing.assert_array_equal(rig.solve_weights(markers, smooth=smooth, threads=1, progress=seen.append),
                                      ref)
        check_rising(seen)
        assert len(seen) == calls
    with pytest.raises(CancelledError, match="256 of 600"):
        rig.solve_weights(markers, progress=lambda f: True)
    with pytest.raises(Stop):
        rig.solve_weights(markers, progress=raising)


def test_solver_sequence_progress_and_cancel(learnt):
    seq, _, style = learnt
    model, gp = style.region_model, style.gp
    X = model.encode(np.concatenate([seq.markers] * 10))  # 600 frames
    cons = [cgp.MouthWidth(scale=1.1, frames=(250, 300))]
    Y, _ = cgp.solve_sequence(gp, model, X, cons, threads=2)
    seen = []
    Y1, _ = cgp.solve_sequence(gp, model, X, cons, threads=1, progress=seen.append)
    np.testing.assert_array_equal(Y1, Y)
    assert seen == [256 / 600, 512 / 600, 1.0]
    with pytest.raises(CancelledError, match="256 of 600"):
        cgp.solve_sequence(gp, model, X, cons, progress=lambda f: True)
    with pytest.raises(Stop):
        cgp.solve_sequence(gp, model, X, cons, progress=raising)


def test_fits_progress_and_cancel(learnt):
    seq, _, style = learnt
    seen = []
    m1 = cgp.RegionModel.fit(seq.markers, seq.layout, progress=seen.append)
    m0 = cgp.RegionModel.fit(seq.markers, seq.layout)
    np.testing.assert_array_equal(m1.encode(seq.markers), m0.encode(seq.markers))
    check_rising(seen)
    assert len(seen) == len(m0.region_names) + 2
    with pytest.raises(CancelledError, match="region model fit"):
        cgp.RegionModel.fit(seq.markers, seq.layout, progress=lambda f: True)
    S = m0.encode(seq.markers[::10])
    T = S + 0.01 * np.cos(np.arange(S.size)).reshape(S.shape)
    g0 = cgp.GaussianProcess().fit(S, T, max_iter=40)
    seen = []
    g1 = cgp.GaussianProcess().fit(S, T, max_iter=40, progress=seen.append)
    np.testing.assert_array_equal(g1.theta, g0.theta)
    check_rising(seen)
    with pytest.raises(CancelledError, match="gp_fit"):
        g1.fit(S + 1.0, T, max_iter=40, progress=lambda f: True)
    np.testing.assert_array_equal(g1.theta, g0.theta)  # a cancelled fit keeps the previous one
    with pytest.raises(Stop):
        g1.fit(S, T, progress=raising)


def test_learn_progress_and_cancel(learnt):
    seq, s, style = learnt
    seen = []
    again = s.learn(max_iter=60, progress=seen.append)
    check_rising(seen)
    np.testing.assert_array_equal(again.gp.theta, style.gp.theta)
    kept = s.style
    with pytest.raises(CancelledError):
        s.learn(max_iter=60, progress=lambda f: f > 0.5)
    assert s.style is kept  # the session keeps the style it had
    with pytest.raises(Stop):
        s.learn(max_iter=60, progress=raising)
    assert s.style is kept


class FakeTqdm:
    """Records what the CLI's bars are asked to draw."""
    made = []

    def __init__(self, total, desc, leave, unit):
        self.total, self.desc, self.unit, self.n, self.closed, self.steps = total, desc, unit, 0, False, []
        FakeTqdm.made.append(self)

    def update(self, k):
        self.n += k
        self.steps.append(self.n)

    def close(self):
        self.closed = True


def test_cli_bars_follow_the_c_progress(tmp_path, monkeypatch):
    import sys

    import cgp.progress
    from cgp.cli import main
    monkeypatch.setattr(cgp.progress, "_tqdm", lambda: FakeTqdm)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    FakeTqdm.made = []
    seq = sample.sequence(0, 300)
    seq.save(tmp_path / "talk.npz")
    (tmp_path / "edits.json").write_text(
        '{"follow": "region", "drags": {"10": {"brow_inner_L": [0, 3, 0]}, "200": {"brow_inner_L": [0, 3, 0]}}}')
    assert main(["edit", str(tmp_path / "talk.npz"), "--edits", str(tmp_path / "edits.json"),
                 "-o", str(tmp_path / "out.npz")]) == 0
    bars = {b.desc: b for b in FakeTqdm.made}
    learn, edit = bars["learn"], bars["edit"]
    assert learn.total == 100 and learn.unit == "%" and learn.n == 100 and learn.closed
    assert len(learn.steps) > 3 and learn.steps == sorted(learn.steps)
    assert edit.total == 300 and edit.steps == [256, 300] and edit.closed  # the C editor's blocks
    FakeTqdm.made = []
    assert main(["convert", str(tmp_path / "talk.npz"), str(tmp_path / "talk.glb")]) == 0
    deform = {b.desc: b for b in FakeTqdm.made}["deform"]
    assert deform.total == 300 and deform.steps == [256, 300] and deform.closed  # the C deformer's blocks
    FakeTqdm.made = []
    assert main(["convert", "-q", str(tmp_path / "talk.npz"), str(tmp_path / "quiet.glb")]) == 0
    assert FakeTqdm.made == []


def test_studio_apply_reports_within_learning_and_applying(tmp_path):
    pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
    from cgp.studio import Folders, StudioSession
    seq = sample.sequence(0, 300)
    s = StudioSession(seq, Folders([tmp_path]))
    i = seq.layout.index("brow_inner_L")
    for f in (10, 200):
        s.handle({"op": "drag", "frame": f, "marker": i, "offset": [0, 2, 0], "follow": "region"})
    seen = []
    s.handle({"op": "apply", "constraints": []}, lambda stage, fraction: seen.append((stage, fraction)))
    learning = [f for st, f in seen if st == "learning the style"]
    applying = [f for st, f in seen if st == "applying to every frame"]
    assert len(learning) > 5 and learning == sorted(learning) and learning[-1] == pytest.approx(0.5)
    assert applying == pytest.approx([0.5, 0.5 + 0.45 * 256 / 300, 0.95])  # the editor's blocks of frames
    assert seen[-1] == ("done", 1.0)

    def close_during_learning(stage, fraction):
        if stage == "learning the style" and fraction > 0.1:
            raise CancelledError("the page closed")
    with pytest.raises(CancelledError, match="page closed"):
        s.handle({"op": "apply", "constraints": []}, close_during_learning)
