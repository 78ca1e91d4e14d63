"""cgp.solve / cgp.solve_sequence on a small random affine face model (block-structured J by region).

The GP is stood in for by a few lines of numpy (U, V); every number is checked against a plain numpy formula,
finite differences, or scipy.optimize.minimize(method="SLSQP") on the same objective."""
import numpy as np
import pytest
from scipy.optimize import minimize

import cgp
from cgp import _cgp
from cgp.constraints import build_c_list


class AffineModel:
    """Implements exactly the protocol cgp.solve reads: decode_affine, labels, feature_regions,
    marker_regions, region_names, layout, n_features."""

    def __init__(self, rng, layout=None, sizes=(5, 4, 4, 4, 6, 4)):
        self.layout = layout or cgp.MarkerLayout.default()
        self.region_names = self.layout.region_names
        self.feature_regions = np.repeat(np.arange(len(sizes)), sizes)
        self.n_features = int(sum(sizes))
        self.labels = np.array(["speech" if j % 3 == 0 else "expression" for j in range(self.n_features)])
        self.marker_regions = np.array([self.region_names.index(r) for r in self.layout.regions])
        M = self.layout.n_markers
        self.J = np.zeros((3 * M, self.n_features))
        for m in range(M):
            cols = np.flatnonzero(self.feature_regions == self.marker_regions[m])
            self.J[3 * m:3 * m + 3, cols] = 2.0 * rng.normal(size=(3, cols.size))
        self.offset = 30.0 * rng.normal(size=3 * M)

    def decode_affine(self):
        return self.offset.copy(), self.J.copy()

    def decode(self, y):
        return (self.offset + self.J @ y).reshape(-1, 3)


class FakeGP:
    """U(x) = x + 0.4 tanh(A x) + b, V(x) = 0.2 + 0.05 |x|^2 / d: stands in for cgp.GaussianProcess."""

    def __init__(self, rng, d):
        self.A = rng.normal(size=(d, d)) / np.sqrt(d)
        self.b = 0.3 * rng.normal(size=d)

    def predict(self, X):
        X = np.atleast_2d(X)
        return X + 0.4 * np.tanh(X @ self.A.T) + self.b, 0.2 + 0.05 * np.sum(X * X, axis=1) / X.shape[1]


@pytest.fixture
def setup(rng):
    model = AffineModel(rng)
    gp = FakeGP(rng, model.n_features)
    x = rng.normal(size=model.n_features)
    U, V = gp.predict(x)
    return model, gp, x, U[0], float(V[0])


def dist(P, a, b):
    return float(np.linalg.norm(P[a] - P[b]))


def test_no_constraints_returns_gp_mean_exactly(setup):
    model, gp, x, U, V = setup
    for method in ("lm", "slsqp", "hard"):
        y, rep = cgp.solve(gp, model, x, [], method=method)
        assert np.array_equal(y, U)
        assert rep.method == "none" and rep.all_met and rep.blend == 1.0


@pytest.mark.parametrize("method", ["lm", "slsqp", "hard"])
@pytest.mark.parametrize("make", [
    lambda L: (cgp.MouthWidth(scale=1.15), ("mouth_corner_left", "mouth_corner_right"), "rel", 1.15),
    lambda L: (cgp.MouthHeight(value=9.0), ("upper_lip_inner", "lower_lip_inner"), "abs", 9.0),
    lambda L: (cgp.EyeOpenness("left", scale=0.7), ("eye_upper_left", "eye_lower_left"), "rel", 0.7),
    lambda L: (cgp.BrowHeight("right", scale=1.3), ("brow_right", "eye_upper_right"), "rel", 1.3),
    lambda L: (cgp.MarkerDistance("nose_tip", "chin_C", scale=0.95), None, "rel", 0.95),
])
def test_each_distance_constraint_alone_is_met(setup, method, make):
    model, gp, x, U, V = setup
    L = model.layout
    c, roles, mode, v = make(L)
    a, b = (L.role(roles[0]), L.role(roles[1])) if roles else (L.index("nose_tip"), L.index("chin_C"))
    y, rep = cgp.solve_features(model, x, U, V, [c], method=method)
    target = v * dist(model.decode(x), a, b) if mode == "rel" else v
    got = dist(model.decode(y), a, b)
    assert abs(got - target) <= max(0.01, 1e-4 * target)
    assert rep.all_met and rep.met[0] and not rep.unmet
    assert rep.residual[0] == pytest.approx(abs(got - target), abs=1e-9)


@pytest.mark.parametrize("method", ["lm", "slsqp", "hard"])
def test_marker_position_alone_is_met(setup, method):
    model, gp, x, U, V = setup
    m = model.layout.index("nose_tip")
    target = model.decode(U)[m] + np.array([1.5, -2.0, 0.5])
    y, rep = cgp.solve_features(model, x, U, V, [cgp.MarkerPosition("nose_tip", target)], method=method)
    assert np.linalg.norm(model.decode(y)[m] - target) <= 0.01
    assert rep.all_met
    if method != "hard":
        assert rep.method == "closed_form"


def test_linear_closed_form_equals_normal_equations(setup):
    model, gp, x, U, V = setup
    m = model.layout.index("nose_tip")
    target = model.decode(U)[m] + np.array([1.5, -2.0, 0.5])
    y, rep = cgp.solve_features(model, x, U, V, [cgp.MarkerPosition(m, target)], max_rounds=1)
    A = model.J[3 * m:3 * m + 3]
    w = rep.weight[0] / (V * np.sum(A * A) / 3)  # the Eq. 7 weight relative to the prior (cgp.h)
    bvec = model.offset[3 * m:3 * m + 3] - target
    H = np.eye(model.n_features) / V + 2 * w * A.T @ A
    ref = np.linalg.solve(H, U / V - 2 * w * A.T @ bvec)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-10)


def test_keep_speech_and_keep_expression(setup):
    model, gp, x, U, V = setup
    speech = model.labels == "speech"
    y, rep = cgp.solve_features(model, x, U, V, [cgp.KeepSpeech()])
    assert np.array_equal(y[speech], x[speech]) and np.array_equal(y[~speech], U[~speech])
    assert rep.exact[0] and rep.n_fixed == speech.sum()
    y, rep = cgp.solve_features(model, x, U, V, [cgp.KeepExpression()])
    assert np.array_equal(y[~speech], x[~speech])
    # with a mouth-width edit that needs mouth features: soft on the mouth's speech features by default,
    # exact with exact_fixing="priority"; the mouth width is met either way
    a, b = model.layout.role("mouth_corner_left"), model.layout.role("mouth_corner_right")
    target = 1.1 * dist(model.decode(x), a, b)
    cons = [cgp.KeepSpeech(), cgp.MouthWidth(scale=1.1)]
    y, rep = cgp.solve_features(model, x, U, V, cons)
    assert np.max(np.abs(y[speech] - x[speech])) <= 1e-6 and not rep.exact[0]
    assert abs(dist(model.decode(y), a, b) - target) <= max(0.01, 1e-4 * target)
    y, rep = cgp.solve_features(model, x, U, V, cons, exact_fixing="priority")
    assert np.max(np.abs(y[speech] - x[speech])) <= 1e-9 and rep.exact[0]
    assert abs(dist(model.decode(y), a, b) - target) <= max(0.01, 1e-4 * target)
    assert rep.all_met


def test_keep_with_an_offset(setup, rng):
    """KeepSpeech(offset=o): C = y_s - (x_s + o_s). Fixed exactly when no marker constraint needs those
    features; with a marker position on them it is penalised: the normal equations in numpy, at the weights
    the solver reports."""
    model, gp, x, U, V = setup
    speech = model.labels == "speech"
    o = rng.normal(size=model.n_features)
    y, rep = cgp.solve_features(model, x, U, V, [cgp.KeepSpeech(offset=o)])
    np.testing.assert_array_equal(y[speech], x[speech] + o[speech])
    np.testing.assert_array_equal(y[~speech], U[~speech])
    assert rep.exact[0] and rep.n_fixed == speech.sum()
    y, _ = cgp.solve_features(model, x, U, V, [cgp.KeepExpression(offset=o)])
    np.testing.assert_array_equal(y[~speech], x[~speech] + o[~speech])
    # penalised: one marker whose features include speech ones, one round of fixed weights
    m = model.layout.index("nose_tip")
    A = model.J[3 * m:3 * m + 3]
    assert np.any(A[:, speech] != 0)
    target = model.decode(U)[m] + np.array([1.0, -0.5, 0.75])
    y, rep = cgp.solve_features(model, x, U, V, [cgp.KeepSpeech(offset=o), cgp.MarkerPosition(m, target)],
                                max_rounds=1)
    held = speech & np.any(A != 0, axis=0)  # the speech features the marker depends on: penalised
    fixed = speech & ~held                  # the others: fixed at x + o
    free = ~fixed
    ref = np.where(fixed, x + o, 0.0)
    Af = A[:, free]
    # the Eq. 7 weights relative to the prior: w / (V g^2), g^2 = 1 for a keep, |Af|^2 / 3 for a position
    wk, wm = rep.weight[0] / V, rep.weight[1] / (V * np.sum(Af * Af) / 3)
    bvec = model.offset[3 * m:3 * m + 3] + A[:, fixed] @ ref[fixed] - target
    S = np.diag(held[free].astype(float))
    H = np.eye(free.sum()) / V + 2 * wk * S + 2 * wm * Af.T @ Af
    rhs = U[free] / V + 2 * wk * S @ (x + o)[free] - 2 * wm * Af.T @ bvec
    np.testing.assert_allclose(y[free], np.linalg.solve(H, rhs), atol=1e-8)
    np.testing.assert_array_equal(y[fixed], (x + o)[fixed])
    # bad offsets
    with pytest.raises(cgp.errors.InvalidArgumentError, match="offset"):
        cgp.solve_features(model, x, U, V, [cgp.KeepSpeech(offset=o[:-1])])
    with pytest.raises(cgp.errors.InvalidArgumentError, match="needs a learnt style"):
        cgp.solve_features(model, x, U, V, [cgp.KeepSpeech(offset="style")])
    for bad, err in ((np.r_[o[:-1], np.nan], cgp.errors.NonFiniteError), ("mean", cgp.errors.InvalidArgumentError),
                     ([[1.0]], cgp.errors.InvalidArgumentError), (object(), TypeError)):
        with pytest.raises(err):
            cgp.KeepSpeech(offset=bad)
    # JSON round trip keeps the offset; without one the JSON is as before
    cons = [cgp.KeepSpeech(offset="style"), cgp.KeepExpression(offset=o), cgp.KeepSpeech()]
    back = cgp.constraints_from_json(cgp.constraints_to_json(cons))
    assert back == cons and "offset" not in cgp.KeepSpeech().to_dict()
    np.testing.assert_array_equal(back[1].offset, o)


def test_regions_leave_other_regions_bit_identical(setup):
    model, gp, x, U, V = setup
    L = model.layout
    m = L.index("nose_tip")
    cons = [cgp.Regions(["mouth", "nose"]), cgp.MouthWidth(scale=1.2),
            cgp.MarkerPosition(m, model.decode(U)[m] + 1.0)]
    y, rep = cgp.solve_features(model, x, U, V, cons)
    frozen = ~np.isin(model.marker_regions, [L.region_names.index("mouth"), L.region_names.index("nose")])
    assert np.array_equal(model.decode(y)[frozen], model.decode(x)[frozen])
    fr = ~np.isin(model.feature_regions, [L.region_names.index("mouth"), L.region_names.index("nose")])
    assert np.array_equal(y[fr], x[fr])
    assert rep.exact[0] and rep.all_met


def coefficients(model, U, V, w, parts):
    """The penalty coefficients w_i / (V g_i^2) of cgp.h: g_i^2 the squared gradient of C_i at y = U (a
    distance's), or the mean squared row norm of a position's decode rows."""
    P = model.decode(U)
    out = []
    for wi, p in zip(w, parts):
        if p[0] == "dist":
            dv = P[p[1]] - P[p[2]]
            Jd = model.J[3 * p[1]:3 * p[1] + 3] - model.J[3 * p[2]:3 * p[2] + 3]
            g2 = np.sum(((dv / np.linalg.norm(dv)) @ Jd) ** 2)
        else:
            g2 = np.sum(model.J[3 * p[1]:3 * p[1] + 3] ** 2) / 3
        out.append(wi / (V * g2))
    return out


def numpy_objective(model, x, U, V, y, w, parts):
    """Eq. 6 written out in numpy: parts = list of ('dist', a, b, target) / ('pos', m, t); w the Eq. 7
    weights (read relative to the prior, see coefficients)."""
    w = coefficients(model, U, V, w, parts)
    P = model.decode(y)
    L = np.sum((y - U) ** 2) / (2 * V) + 0.5 * len(y) * np.log(V)
    for wi, p in zip(w, parts):
        if p[0] == "dist":
            L += wi * (np.linalg.norm(P[p[1]] - P[p[2]]) - p[3]) ** 2
        else:
            L += wi * np.sum((P[p[1]] - p[2]) ** 2)
    return L


def numpy_gradient(model, x, U, V, y, w, parts):
    w = coefficients(model, U, V, w, parts)
    P = model.decode(y)
    g = (y - U) / V
    for wi, p in zip(w, parts):
        if p[0] == "dist":
            a, b, t = p[1], p[2], p[3]
            dv = P[a] - P[b]
            n = np.linalg.norm(dv)
            Jd = model.J[3 * a:3 * a + 3] - model.J[3 * b:3 * b + 3]
            g = g + 2 * wi * (n - t) * (dv / n) @ Jd
        else:
            m, t = p[1], p[2]
            g = g + 2 * wi * (P[m] - t) @ model.J[3 * m:3 * m + 3]
    return g


def three_constraints(model, x, U):
    L = model.layout
    Px = model.decode(x)
    a, b = L.role("mouth_corner_left"), L.role("mouth_corner_right")
    c, e = L.role("brow_left"), L.role("eye_upper_left")
    m = L.index("nose_tip")
    t = model.decode(U)[m] + np.array([0.8, -0.5, 0.3])
    cons = [cgp.MouthWidth(scale=1.2), cgp.BrowHeight("left", value=dist(Px, c, e) + 2.0),
            cgp.MarkerPosition("nose_tip", t, weight=0.5)]
    parts = [("dist", a, b, 1.2 * dist(Px, a, b)), ("dist", c, e, dist(Px, c, e) + 2.0), ("pos", m, t)]
    return cons, parts


def test_objective_and_gradient_against_numpy_and_finite_differences(setup, rng):
    model, gp, x, U, V = setup
    cons, parts = three_constraints(model, x, U)
    solver = _cgp.Solver(*model.decode_affine(), (model.labels == "expression").astype(int),
                         model.feature_regions, model.marker_regions, len(model.region_names))
    clist = build_c_list(cons, model)
    w = np.array([3.0, 0.7, 11.0])
    y = U + 0.3 * rng.normal(size=U.size)
    val, g = solver.objective(clist, -1, U, V, x, w, y)
    assert val == pytest.approx(numpy_objective(model, x, U, V, y, w, parts), rel=1e-12)
    np.testing.assert_allclose(g, numpy_gradient(model, x, U, V, y, w, parts), rtol=1e-9, atol=1e-9)
    h = 1e-6
    fd = np.array([(solver.objective(clist, -1, U, V, x, w, y + h * e)[0] -
                    solver.objective(clist, -1, U, V, x, w, y - h * e)[0]) / (2 * h) for e in np.eye(U.size)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(g).max()))


@pytest.mark.parametrize("method", ["lm", "slsqp"])
def test_same_optimum_as_scipy_slsqp(setup, method):
    model, gp, x, U, V = setup
    cons, parts = three_constraints(model, x, U)
    # fixed weights (one round): w = u * P
    y, rep = cgp.solve_features(model, x, U, V, cons, method=method, max_rounds=1)
    w = rep.weight
    np.testing.assert_allclose(w, [50.0, 50.0, 25.0])
    res = minimize(lambda v: numpy_objective(model, x, U, V, v, w, parts), U, method="SLSQP",
                   jac=lambda v: numpy_gradient(model, x, U, V, v, w, parts),
                   options={"ftol": 1e-15, "maxiter": 1000})
    np.testing.assert_allclose(y, res.x, rtol=0, atol=1e-6)
    assert rep.objective == pytest.approx(res.fun, rel=1e-10)


def test_lm_on_the_coupled_features_is_the_full_optimum(rng):
    """LM solves only the features a marker constraint couples (here the mouth's and the nose's regions) and the
    rest in closed form (the prior and KeepSpeech's diagonal penalty, which exact_fixing=False keeps soft on every
    speech feature): on several frames, the result with the final Eq. 7 weights is scipy's minimum of Eq. 6 over
    all d features, and its objective is no worse."""
    model = AffineModel(rng)
    gp = FakeGP(rng, model.n_features)
    L = model.layout
    a, b, m = L.role("mouth_corner_left"), L.role("mouth_corner_right"), L.index("nose_tip")
    speech = model.labels == "speech"
    regions = {model.marker_regions[a], model.marker_regions[m]}
    assert (~np.isin(model.feature_regions, list(regions)) & speech).any()  # speech features outside the coupled
    for _ in range(4):
        x = rng.normal(size=model.n_features)
        U, V = gp.predict(x)
        U, V = U[0], float(V[0])
        Px = model.decode(x)
        t = model.decode(U)[m] + np.array([0.6, -0.4, 0.2])
        cons = [cgp.KeepSpeech(weight=0.2), cgp.MouthWidth(scale=1.15), cgp.MarkerPosition("nose_tip", t)]
        parts = [("dist", a, b, 1.15 * dist(Px, a, b)), ("pos", m, t)]
        y, rep = cgp.solve_features(model, x, U, V, cons, method="lm", exact_fixing=False)
        assert rep.method == "lm" and rep.n_fixed == 0
        w = rep.weight

        def objective(v):  # Eq. 6: numpy_objective's marker terms plus KeepSpeech's w / V (y_s - x_s)^2
            return numpy_objective(model, x, U, V, v, w[1:], parts) + w[0] / V * np.sum((v - x)[speech] ** 2)

        def gradient(v):
            return numpy_gradient(model, x, U, V, v, w[1:], parts) + 2 * w[0] / V * np.where(speech, v - x, 0.0)

        res = minimize(objective, U, jac=gradient, method="SLSQP", options={"ftol": 1e-15, "maxiter": 1000})
        assert rep.objective <= res.fun + 1e-10 * abs(res.fun)
        assert rep.objective == pytest.approx(objective(y), rel=1e-12)
        np.testing.assert_allclose(y, res.x, rtol=0, atol=1e-6)
        # the features no constraint touches stay at the GP mean exactly
        untouched = ~np.isin(model.feature_regions, list(regions)) & ~speech
        assert untouched.any() and np.array_equal(y[untouched], U[untouched])


def test_lm_and_slsqp_reach_the_same_optimum(setup):
    model, gp, x, U, V = setup
    cons, parts = three_constraints(model, x, U)
    y1, r1 = cgp.solve_features(model, x, U, V, cons, method="lm")
    y2, r2 = cgp.solve_features(model, x, U, V, cons, method="slsqp")
    assert r1.method == "lm" and r2.method == "slsqp"
    np.testing.assert_allclose(y1, y2, rtol=0, atol=1e-6)
    assert r1.all_met and r2.all_met
    # the result is a stationary point of Eq. 6 with the final weights
    g = numpy_gradient(model, x, U, V, y1, r1.weight, parts)
    assert np.abs(g).max() <= 1e-7 * max(coefficients(model, U, V, r1.weight, parts)) * max(1.0, V)


def test_conflicting_constraints_compromise_by_weight(setup):
    model, gp, x, U, V = setup
    m = model.layout.index("nose_tip")
    p0 = model.decode(U)[m]
    A, B = p0 + [4.0, 0, 0], p0 + [-4.0, 1.0, 0]
    y, rep = cgp.solve_features(model, x, U, V, [cgp.MarkerPosition(m, A, weight=1.0),
                                                 cgp.MarkerPosition(m, B, weight=3.0)])
    p = model.decode(y)[m]
    np.testing.assert_allclose(p, (A + 3 * B) / 4, atol=1e-3)
    assert np.linalg.norm(p - A) / np.linalg.norm(p - B) == pytest.approx(3.0, rel=1e-3)
    assert not rep.all_met and len(rep.unmet) == 2
    assert rep.weight[1] / rep.weight[0] == pytest.approx(3.0)


def test_timeline_ease_has_no_pop_at_the_borders(setup, rng):
    model, gp, x, U, V = setup
    F = 50
    t = np.arange(F)[:, None]
    X = x + 0.15 * np.sin(0.2 * t + rng.uniform(0, 6, size=x.size))
    Ug, Vg = gp.predict(X)
    Ug = X + 0.1 * (Ug - X)  # an edit of about a millimetre
    Px = np.stack([model.decode(v) for v in X])
    input_jump = np.max(np.linalg.norm(np.diff(Px, axis=0), axis=2))  # the input's own largest jump

    def border_jump(ease):
        """The largest frame-to-frame jump the edit adds, over the blend-in and blend-out windows."""
        Y, reps = cgp.solve_features_sequence(model, X, Ug, Vg, [cgp.Timeline(10, 30, ease=ease),
                                                                 cgp.MouthWidth(scale=1.02)])
        assert np.array_equal(Y[:10], X[:10]) and np.array_equal(Y[30:], X[30:])
        E = np.stack([model.decode(v) for v in Y]) - Px
        jumps = np.max(np.linalg.norm(np.diff(E, axis=0), axis=2), axis=1)  # jumps[f]: f -> f + 1
        window = list(range(9, 10 + ease + 1)) + list(range(29 - ease - 1, 30))
        return jumps[window].max(), reps

    popped, _ = border_jump(0)
    assert popped > input_jump  # without ease the edit pops in
    eased, reps = border_jump(10)
    assert eased <= input_jump
    s = np.array([r.blend for r in reps])
    assert s[:10].max() == 0 and s[30:].max() == 0
    assert np.all(np.diff(s[9:20]) > 0) and np.all(np.diff(s[20:31]) < 0)
    np.testing.assert_array_equal(s[10:30], s[10:30][::-1])  # symmetric ramps
    f = np.arange(10, 30)
    tt = np.minimum(1, np.minimum((f - 9) / 11, (30 - f) / 11))
    np.testing.assert_allclose(s[10:30], tt * tt * (3 - 2 * tt), rtol=1e-14)


def test_sequence_thread_invariance_and_trajectory(setup, rng):
    model, gp, x, U, V = setup
    F = 60
    X = x + 0.1 * rng.normal(size=(F, x.size))
    m = model.layout.index("chin_C")
    traj = model.decode(x)[m] + rng.normal(size=(10, 3))
    cons = [cgp.MouthWidth(scale=1.1, frames=(5, 40)), cgp.KeepSpeech(frames=(0, 20)),
            cgp.MarkerPosition("chin_C", traj, frames=30), cgp.Timeline(2, 58, ease=3)]
    Y1, r1 = cgp.solve_sequence(gp, model, X, cons, threads=1)
    Y2, r2 = cgp.solve_sequence(gp, model, X, cons, threads=2)
    assert np.array_equal(Y1, Y2)
    assert [r.iterations for r in r1] == [r.iterations for r in r2]
    # single frames give the same bits
    Ug, Vg = gp.predict(X)
    for f in (0, 7, 33):
        y, rep = cgp.solve_features(model, X[f], Ug[f], Vg[f], cons, frame=f)
        assert np.array_equal(y, Y1[f])
    for f in range(30, 40):
        assert r1[f].active[2] and r1[f].met[2]
        assert np.linalg.norm(model.decode(Y1[f])[m] - traj[f - 30]) <= 0.01
    assert not r1[29].active[2] and not r1[40].active[2]


def test_bad_input(setup):
    model, gp, x, U, V = setup
    E = cgp.errors
    with pytest.raises(E.InvalidArgumentError, match="nose_tipp"):
        cgp.solve_features(model, x, U, V, [cgp.MarkerPosition("nose_tipp", [0, 0, 0])])
    bare = AffineModel(np.random.default_rng(1), layout=cgp.MarkerLayout(
        model.layout.names, model.layout.regions, roles={}))
    with pytest.raises(E.InvalidArgumentError, match="mouth_corner_left"):
        cgp.solve_features(bare, x, U, V, [cgp.MouthWidth(scale=1.1)])
    with pytest.raises(E.InvalidArgumentError, match="region 'lips'"):
        cgp.solve_features(model, x, U, V, [cgp.Regions(["lips"])])
    with pytest.raises(E.InvalidArgumentError, match="weight"):
        cgp.KeepSpeech(weight=-1)
    with pytest.raises(E.NonFiniteError, match="target"):
        cgp.MarkerPosition(3, [0, np.nan, 0])
    with pytest.raises(E.InvalidArgumentError, match="side"):
        cgp.EyeOpenness("middle")
    with pytest.raises(E.InvalidArgumentError, match="frames"):
        cgp.KeepSpeech(frames=(5, 5))
    X = np.tile(x, (10, 1))
    with pytest.raises(E.InvalidArgumentError, match="outside the sequence"):
        cgp.solve_sequence(gp, model, X, [cgp.MouthWidth(scale=1.1, frames=(5, 12))])
    with pytest.raises(E.InvalidArgumentError, match="outside the sequence"):
        cgp.solve_sequence(gp, model, X, [cgp.Timeline(3, 11)])
    with pytest.raises(E.InvalidArgumentError, match="x must have shape"):
        cgp.solve_features(model, x[:-1], U, V, [])
    with pytest.raises(E.InvalidArgumentError, match="V"):
        cgp.solve_features(model, x, U, -1.0, [])
    with pytest.raises(E.NonFiniteError, match="U"):
        cgp.solve_features(model, x, np.full_like(U, np.nan), V, [])
    with pytest.raises(TypeError, match="constraints\\[0\\]"):
        cgp.solve_features(model, x, U, V, ["KeepSpeech"])
    with pytest.raises(E.InvalidArgumentError, match="method"):
        cgp.solve_features(model, x, U, V, [], method="newton")
    m = model.layout.index("nose_tip")
    p0 = model.decode(U)[m]
    # contradictory hard constraints: a clear error; the same as soft constraints: a compromise
    cons = [cgp.MarkerPosition(m, p0 + 3), cgp.MarkerPosition(m, p0 - 3)]
    with pytest.raises(E.InvalidArgumentError, match="contradictory"):
        cgp.solve_features(model, x, U, V, cons, method="hard")
    y, rep = cgp.solve_features(model, x, U, V, cons)
    assert not rep.all_met


def test_eq7_weight_edges():
    assert _cgp.solver_eq7_weight(50, 0.0, 1e6) == 50.0
    assert _cgp.solver_eq7_weight(50, 0.75, 1e6) == pytest.approx(200.0)
    for q in (1 - 1e-13, 1.0, 2.5, np.inf):
        assert _cgp.solver_eq7_weight(50, q, 1e6) == pytest.approx(50e6)
    with pytest.raises(cgp.errors.NonFiniteError):
        _cgp.solver_eq7_weight(50, np.nan, 1e6)
    with pytest.raises(cgp.errors.InvalidArgumentError):
        _cgp.solver_eq7_weight(50, -0.1, 1e6)


def test_sequence_reports_are_made_when_read_and_equal_the_frame_solves(setup, rng):
    """solve_features_sequence's SolveReports (made per frame when read, session 8: a list of 500 took as long
    as the C solves) index, slice, count and iterate as a list, each frame's equal to solve_features of that
    frame alone; warn_unmet reads their columns and warns as it does from a list."""
    model, gp, x, _, _ = setup
    X = x + 0.2 * rng.normal(size=(12, x.size))
    U, V = gp.predict(X)
    p3 = model.decode(x)[3]  # two targets for one marker: neither can be met
    cons = [cgp.MouthWidth(scale=1.5), cgp.MarkerPosition(3, p3 + [5.0, 0.0, 0.0]),
            cgp.MarkerPosition(3, p3 - [5.0, 0.0, 0.0])]
    Y, reps = cgp.solve_features_sequence(model, X, U, V, cons)
    assert isinstance(reps, cgp.SolveReports) and len(reps) == 12
    assert [r.iterations for r in reps] == [reps[f].iterations for f in range(12)]
    assert reps[-1].objective == reps[11].objective and [r.objective for r in reps[2:5]] == \
        [reps[f].objective for f in (2, 3, 4)]
    with pytest.raises(IndexError):
        reps[12]
    with pytest.raises(TypeError):
        reps[1.0]
    for f in (0, 7):
        y, alone = cgp.solve_features(model, X[f], U[f], V[f], cons, frame=f)
        np.testing.assert_array_equal(Y[f], y)
        assert (reps[f].method, reps[f].iterations, reps[f].objective) == (alone.method, alone.iterations,
                                                                         alone.objective)
        for k in ("residual", "requested", "active", "met", "weight"):
            np.testing.assert_array_equal(getattr(reps[f], k), getattr(alone, k))
    np.testing.assert_array_equal(reps.column("met"), np.array([r.met for r in reps]))
    from cgp.constraints import warn_unmet
    with pytest.warns(UserWarning) as lazy:
        warn_unmet(cons, reps, "mm")
    with pytest.warns(UserWarning) as listed:
        warn_unmet(cons, list(reps), "mm")
    assert [str(w.message) for w in lazy] == [str(w.message) for w in listed]
    assert any("constraints[1] (MarkerPosition) not met on 12 of 12 frames" in str(w.message) for w in lazy)


def test_sequence_reports_column_names_checked(setup, rng):
    """Attack pass 9: SolveReports.column of a name it does not have raised a bare KeyError('bogus') (and
    KeyError(3) for a number), naming neither the argument nor the columns there are."""
    model, gp, x, _, _ = setup
    X = x + 0.2 * rng.normal(size=(4, x.size))
    U, V = gp.predict(X)
    _, reps = cgp.solve_features_sequence(model, X, U, V, [cgp.MouthWidth(scale=1.5)])
    with pytest.raises(cgp.errors.InvalidArgumentError, match=r"column name must be one of .*'met'.*got 'bogus'"):
        reps.column("bogus")
    with pytest.raises(TypeError, match="column name must be a str, got int"):
        reps.column(3)
    for name in ("active", "met", "residual", "requested", "weight", "tolerance", "exact", "method", "iterations",
                 "rounds", "n_fixed", "all_met", "blend", "objective"):
        assert len(reps.column(name)) == 4


def test_sequence_reports_columns_are_read_only(setup, rng):
    """Attack pass 9: SolveReports.column handed out the reports' own (F, C) array, so a caller writing to it
    (col[:] = 0, col &= mask) silently changed every frame's SolveReport and what warn_unmet reads afterwards.
    A column is a read-only view; the frames' reports keep their values."""
    model, gp, x, _, _ = setup
    X = x + 0.2 * rng.normal(size=(4, x.size))
    U, V = gp.predict(X)
    _, reps = cgp.solve_features_sequence(model, X, U, V, [cgp.MouthWidth(scale=1.5)])
    before = [r.residual.copy() for r in reps]
    for name in ("residual", "met", "active", "requested", "iterations"):
        col = reps.column(name)
        with pytest.raises(ValueError, match="read-only"):
            col[...] = 0
    for r, b in zip(reps, before):
        np.testing.assert_array_equal(r.residual, b)


def test_sequence_reports_index_as_a_list_does(setup, rng):
    """SolveReports takes every index a list takes (anything with __index__: ints, numpy integers, 0-d integer
    arrays; a 0-d array raised TypeError, attack pass 9's note) and refuses what a list refuses (bools here too,
    floats, 1-d arrays), with the same IndexError range."""
    model, gp, x, _, _ = setup
    X = x + 0.2 * rng.normal(size=(5, x.size))
    U, V = gp.predict(X)
    _, reps = cgp.solve_features_sequence(model, X, U, V, [cgp.MouthWidth(scale=1.5)])
    listed = list(reps)
    for i in (3, np.int64(3), np.uint8(3), np.array(3), np.array(-2, dtype=np.int32), -5):
        assert reps[i].objective == listed[i].objective
    for bad in (True, np.bool_(False), 1.0, np.float64(2.0), np.array([1]), "1", None):
        with pytest.raises(TypeError, match="report index must be an int or a slice"):
            reps[bad]
    for out in (5, -6, np.array(9)):
        with pytest.raises(IndexError):
            reps[out]
        with pytest.raises(IndexError):
            listed[out]
