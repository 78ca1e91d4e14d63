"""cgp.RegionModel: PCA truncation, locality, ICA against known sources and scikit-learn, Jacobian, augment,
labels (synthetic and on the real ICT face driven by a FACEGOOD speech track), save/load, bad input."""
import json
import warnings

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import cgp
from cgp.errors import FileFormatError, FileVersionError, InvalidArgumentError, NonFiniteError

FPS = 30.0


def synthetic(rng, F=400, static=(), ranks=None, noise=0.02):
    """Markers of the default layout: each region moves in a few Laplacian source directions plus noise."""
    layout = cgp.MarkerLayout.default()
    M = len(layout)
    base = rng.normal(size=(M, 3)) * 30
    X = np.repeat(base[None], F, axis=0)
    ranks = ranks or {r: 3 for r in layout.region_names}
    for r in layout.region_names:
        if r in static:
            continue
        idx = layout.region_indices(r)
        S = rng.laplace(size=(F, ranks[r]))
        D = rng.normal(size=(ranks[r], len(idx), 3)) * (1 + np.arange(ranks[r]))[:, None, None]
        X[:, idx] += np.einsum("fk,kmc->fmc", S, D) + noise * rng.normal(size=(F, len(idx), 3))
    return X, layout


def match_abs_corr(a, b):
    """Mean-free columns of a and b; the |corr| of the best one-to-one matching (Hungarian), per pair."""
    a = (a - a.mean(0)) / a.std(0)
    b = (b - b.mean(0)) / b.std(0)
    C = np.abs(a.T @ b) / len(a)
    rows, cols = linear_sum_assignment(-C)
    return C[rows, cols]


@pytest.fixture
def data(rng):
    return synthetic(rng)


def test_round_trip_is_exactly_the_pca_truncation_and_keeps_the_variance(data):
    X, layout = data
    model = cgp.RegionModel.fit(X, layout, variance=0.95)
    Xr = model.decode(model.encode(X))
    assert model.region_names == cgp.REGIONS
    for r in model.region_names:
        idx = layout.region_indices(r)
        Xc = X[:, idx].reshape(len(X), -1)
        mu = Xc.mean(0)
        _, s, Vt = np.linalg.svd(Xc - mu, full_matrices=False)
        k = model.n_components[r]
        share = np.cumsum(s ** 2) / np.sum(s ** 2)
        assert share[k - 1] >= 0.95 and (k == 1 or share[k - 2] < 0.95)  # minimal count keeping >= 95 %
        assert model.explained_variance[r] == pytest.approx(share[k - 1], rel=1e-10)
        proj = mu + (Xc - mu) @ Vt[:k].T @ Vt[:k]
        np.testing.assert_allclose(Xr[:, idx].reshape(len(X), -1), proj, atol=1e-9 * np.abs(X).max())
    # single frames and batches agree
    np.testing.assert_array_equal(model.encode(X[7]), model.encode(X)[7])
    assert model.decode(model.encode(X[7])).shape == (len(layout), 3)


def test_fixed_counts_in_regions_order_and_by_dict(data):
    X, layout = data
    model = cgp.RegionModel.fit(X, layout, components=(3, 3, 2, 2, 3, 1))
    assert model.n_components == dict(zip(cgp.REGIONS, (3, 3, 2, 2, 3, 1)))
    assert model.n_features == 14
    sl = model.slices
    assert sl["forehead"] == slice(0, 3) and sl["nose"] == slice(13, 14)
    np.testing.assert_array_equal(model.feature_regions, np.repeat(np.arange(6), (3, 3, 2, 2, 3, 1)))
    np.testing.assert_array_equal(model.marker_regions,
                                  [cgp.REGIONS.index(r) for r in layout.regions])
    m2 = cgp.RegionModel.fit(X, layout, components={"mouth": 2})
    assert m2.n_components["mouth"] == 2
    assert m2.n_components["forehead"] == model.n_components["forehead"]  # 3 by variance here


def test_locality_other_regions_bit_identical(data):
    X, layout = data
    model = cgp.RegionModel.fit(X, layout)
    y = model.encode(X[3])
    base = model.decode(y)
    for r, sl in model.slices.items():
        y2 = y.copy()
        y2[sl] += 1.7
        moved = model.decode(y2)
        inside = np.isin(np.arange(len(layout)), layout.region_indices(r))
        assert np.array_equal(moved[~inside], base[~inside])
        assert np.abs(moved[inside] - base[inside]).max() > 0.1
        # encoding one region ignores the other regions' markers
        X2 = X[3].copy()
        X2[~inside] += 100.0
        assert np.array_equal(model.encode(X2)[sl], y[sl])


def test_decode_affine_protocol_and_finite_differences(data):
    X, layout = data
    model = cgp.RegionModel.fit(X, layout)
    offset, J = model.decode_affine()
    d = model.n_features
    assert offset.shape == (3 * len(layout),) and J.shape == (3 * len(layout), d)
    y = model.encode(X[10]) + 0.3
    np.testing.assert_allclose(model.decode(y).reshape(-1), offset + J @ y, atol=1e-10)
    h = 1e-4
    for j in range(d):
        e = np.zeros(d)
        e[j] = h
        fd = (model.decode(y + e) - model.decode(y - e)).reshape(-1) / (2 * h)
        np.testing.assert_allclose(fd, J[:, j], atol=1e-7)
    # block structure and physical scale: unit-norm columns, zero outside the feature's region
    np.testing.assert_allclose(np.linalg.norm(J, axis=0), 1.0, rtol=1e-12)
    rows_region = np.repeat(model.marker_regions, 3)
    for j, r in enumerate(model.feature_regions):
        assert np.all(J[rows_region != r, j] == 0)


def test_ica_recovers_known_sources_and_matches_sklearn(rng):
    from sklearn.decomposition import FastICA

    F = 2000
    t = np.arange(F) / FPS
    S = np.c_[np.sign(np.sin(2 * np.pi * 0.7 * t)), rng.laplace(size=F), rng.uniform(-1, 1, size=F)]
    layout = cgp.MarkerLayout([f"p{i}" for i in range(8)], ["mouth"] * 8)
    A = rng.normal(size=(3, 24))
    X = (S @ A).reshape(F, 8, 3) + 5
    model = cgp.RegionModel.fit(X, layout, components=3, tol=1e-8, max_iter=1000)
    Y = model.encode(X)
    assert np.all(match_abs_corr(Y, S) >= 0.98)
    # scikit-learn's FastICA (same algorithm and contrast) on the same whitened PCA coefficients
    Xc = X.reshape(F, -1) - X.reshape(F, -1).mean(0)
    U, s, Vt = np.linalg.svd(Xc, full_matrices=False)
    Z = Xc @ Vt[:3].T / (s[:3] / np.sqrt(F))
    ica = FastICA(algorithm="parallel", fun="logcosh", whiten=False, max_iter=2000, tol=1e-10,
                  random_state=0)
    S_sk = ica.fit_transform(Z)
    assert np.all(match_abs_corr(Y, S_sk) >= 0.999)
    # features carry physical scale: var(y_j) equals the energy the component puts into the markers
    _, J = model.decode_affine()
    recon = (Y - Y.mean(0)) @ J.T
    np.testing.assert_allclose(np.sum(recon ** 2), np.sum(Xc ** 2), rtol=1e-8)
    # deterministic given the seed
    np.testing.assert_array_equal(cgp.RegionModel.fit(X, layout, components=3, tol=1e-8, max_iter=1000)
                                  .encode(X), Y)


@pytest.mark.parametrize("seed", [0, 2])
def test_ica_converges_where_the_plain_fixed_point_wanders(seed):
    """The built-in sample's nose region (seeds 0 and 2): the plain symmetric fixed-point iteration wanders
    from most random starts (numpy, as scikit-learn's algorithm); the fit falls back on the stabilised one and
    converges. Checked independently: the sources are a fixed point of the FastICA update, in numpy."""
    import warnings
    seq = cgp.sample.sequence(seed, 500)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "did not converge" warning
        model = cgp.RegionModel.fit(seq.markers, seq.layout, fps=seq.fps)
    info = model.region_info("nose")
    assert info["ica_converged"] and info["n_components"] >= 2
    X = seq.markers[:, seq.layout.region_indices("nose")].reshape(len(seq.markers), -1)
    Xc = X - X.mean(0)
    ev, V = np.linalg.eigh(Xc.T @ Xc / len(Xc))
    k = info["n_components"]
    Z = Xc @ V[:, ::-1][:, :k] / np.sqrt(ev[::-1][:k])  # whitened PCA coefficients
    Y = model.encode(seq.markers)[:, model.slices["nose"]]
    W, *_ = np.linalg.lstsq(Z, Y - Y.mean(0), rcond=None)  # Y = Z W: the unmixing, up to scale
    W = (W / np.linalg.norm(W, axis=0)).T
    np.testing.assert_allclose(W @ W.T, np.eye(k), atol=1e-6)

    def sym(M):
        s, u = np.linalg.eigh(M @ M.T)
        return (u / np.sqrt(s)) @ u.T @ M
    G = np.tanh(Z @ W.T)
    W1 = sym(G.T @ Z / len(Z) - (1 - G ** 2).mean(0)[:, None] * W)
    assert np.max(np.abs(np.abs(np.sum(W1 * W, 1)) - 1)) < 1e-3


def test_static_region_warns_and_augment_makes_an_unseen_edit_representable(rng):
    X, layout = synthetic(rng, static=("forehead",))
    with pytest.warns(UserWarning, match="forehead"):
        model = cgp.RegionModel.fit(X, layout)
    assert model.n_components["forehead"] == 0
    brows = layout.region_indices("forehead")
    edit = X[5].copy()
    edit[brows, 1] += 4.0 * np.linspace(0.5, 1.0, len(brows))  # raise the brows
    def rel_err(m):
        best = m.decode(m.encode(edit))
        return np.linalg.norm(best[brows] - edit[brows]) / np.linalg.norm(edit[brows] - X[5][brows])
    assert rel_err(model) == pytest.approx(1.0)
    aug = model.augment(edit[None], threshold=0.05)
    assert aug is not model and model.n_components["forehead"] == 0  # the original is unchanged
    assert aug.added["forehead"] == 1 and aug.n_components["forehead"] == 1
    assert rel_err(aug) < 1e-9
    # existing features keep their meaning (a GP can be refit after re-encoding)
    y_old, y_new = model.encode(X), aug.encode(X)
    for r in model.region_names:
        so, sn = model.slices[r], aug.slices[r]
        np.testing.assert_allclose(y_new[:, sn][:, : so.stop - so.start], y_old[:, so], atol=1e-9)
    assert list(aug.labels[aug.slices["forehead"]]) == ["expression"]


def test_labels_rule_on_synthetic_speech(rng):
    F = 1200
    t = np.arange(F) / FPS
    layout = cgp.MarkerLayout.default()
    X, _ = synthetic(rng, F=F, ranks={r: 1 for r in layout.region_names}, noise=0.0)
    mouth = layout.region_indices("mouth")
    jaw = 0.6 * (1 + np.sin(2 * np.pi * 4.0 * t + 0.3 * np.sin(2 * np.pi * 0.9 * t)))  # syllables
    smile = 1.5 * np.sin(2 * np.pi * 0.15 * t)  # a slow expression
    djaw = np.zeros((len(mouth), 3))
    djaw[:, 1] = -np.linspace(0, 1, len(mouth))
    lower = layout.index(layout.roles["lower_lip_inner"])
    djaw[list(mouth).index(lower), 1] = -2.0
    dsmile = rng.normal(size=(len(mouth), 3))
    dsmile[list(mouth).index(lower)] = 0
    dsmile[list(mouth).index(layout.index(layout.roles["upper_lip_inner"]))] = 0
    X[:, mouth] = X[0, mouth] + jaw[:, None, None] * djaw + smile[:, None, None] * dsmile \
        + 0.001 * rng.normal(size=(F, len(mouth), 3))
    model = cgp.RegionModel.fit(X, layout, components={"mouth": 2}, fps=FPS)
    sl = model.slices["mouth"]
    Y = model.encode(X)[:, sl]
    which_jaw = int(np.argmax([abs(np.corrcoef(Y[:, j], jaw)[0, 1]) for j in range(2)]))
    labels = model.labels[sl]
    assert labels[which_jaw] == "speech" and labels[1 - which_jaw] == "expression"
    scores = model.speech_scores[sl]
    assert scores[which_jaw] == pytest.approx(1.0) and scores[1 - which_jaw] < 0.5
    # only the mouth can be speech by default
    outside = np.ones(model.n_features, bool)
    outside[sl] = False
    assert np.all(model.labels[outside] == "expression") and np.all(model.speech_scores[outside] == 0)
    # override
    model.set_labels({sl.start + which_jaw: "expression"})
    assert model.labels[sl][which_jaw] == "expression"
    model.labels = ["speech"] * model.n_features
    assert np.all(model.labels == "speech")
    with pytest.raises(InvalidArgumentError, match="labels"):
        model.set_labels(["happy"] * model.n_features)
    with pytest.raises(InvalidArgumentError, match="labels"):
        model.set_labels(["speech"])


def test_global_mode(data):
    X, layout = data
    model = cgp.RegionModel.fit(X, layout, mode="global", components=12)
    assert model.region_names == ("global",) and model.n_components == {"global": 12}
    assert np.all(model.marker_regions == 0)
    Xc = X.reshape(len(X), -1)
    mu = Xc.mean(0)
    _, _, Vt = np.linalg.svd(Xc - mu, full_matrices=False)
    proj = mu + (Xc - mu) @ Vt[:12].T @ Vt[:12]
    np.testing.assert_allclose(model.decode(model.encode(X)).reshape(len(X), -1), proj, atol=1e-8)


def test_save_load_bit_identical_and_bad_files(tmp_path, data):
    import zlib
    X, layout = data
    model = cgp.RegionModel.fit(X, layout)
    model.set_labels({0: "speech"})
    p = tmp_path / "model.cgp"
    model.save(p)
    back = cgp.RegionModel.load(p)
    assert back.layout == layout and back.region_names == model.region_names and back.fps == model.fps
    np.testing.assert_array_equal(back.encode(X), model.encode(X))
    np.testing.assert_array_equal(back.decode_affine()[1], model.decode_affine()[1])
    np.testing.assert_array_equal(back.labels, model.labels)
    np.testing.assert_array_equal(back.speech_scores, model.speech_scores)
    raw = p.read_bytes()
    (tmp_path / "t.cgp").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(FileFormatError):
        cgp.RegionModel.load(tmp_path / "t.cgp")
    bad = bytearray(raw)
    bad[len(raw) // 3] ^= 0xFF
    (tmp_path / "d.cgp").write_bytes(bytes(bad))
    with pytest.raises(FileFormatError):
        cgp.RegionModel.load(tmp_path / "d.cgp")
    newer = bytearray(raw)
    newer[4] = 9  # container version 9, checksum fixed
    newer[-4:] = zlib.crc32(bytes(newer[:-4])).to_bytes(4, "little")
    (tmp_path / "n.cgp").write_bytes(bytes(newer))
    with pytest.raises(FileVersionError, match="newer"):
        cgp.RegionModel.load(tmp_path / "n.cgp")


def test_bad_input(data):
    X, layout = data
    with pytest.raises(InvalidArgumentError, match="layout has 90"):
        cgp.RegionModel.fit(X[:, :80], layout)
    with pytest.raises(InvalidArgumentError, match="components"):
        cgp.RegionModel.fit(X, layout, components={"nose": 37})  # 12 markers: at most 36
    with pytest.raises(InvalidArgumentError, match="frames"):
        cgp.RegionModel.fit(X[:3], layout, components={"mouth": 5})
    with pytest.raises(InvalidArgumentError, match="frames"):
        cgp.RegionModel.fit(X[:1], layout)
    with pytest.raises(InvalidArgumentError, match="unknown region 'chin'"):
        cgp.RegionModel.fit(X, layout, components={"chin": 2})
    with pytest.raises(InvalidArgumentError, match="6 regions"):
        cgp.RegionModel.fit(X, layout, components=(4, 8, 3))
    with pytest.raises(InvalidArgumentError, match="mode"):
        cgp.RegionModel.fit(X, layout, mode="local")
    with pytest.raises(InvalidArgumentError, match="variance"):
        cgp.RegionModel.fit(X, layout, variance=0.0)
    with pytest.raises(TypeError, match="layout"):
        cgp.RegionModel.fit(X, None)
    with pytest.raises(InvalidArgumentError, match="region"):
        cgp.RegionModel.fit(X, cgp.MarkerLayout(layout.names))
    Xn = X.copy()
    Xn[4, 2, 1] = np.nan
    with pytest.raises(NonFiniteError, match="markers"):
        cgp.RegionModel.fit(Xn, layout)
    model = cgp.RegionModel.fit(X, layout)
    with pytest.raises(InvalidArgumentError, match="markers"):
        model.encode(X[:, :10])
    with pytest.raises(NonFiniteError, match="markers"):
        model.encode(Xn)
    with pytest.raises(InvalidArgumentError, match="features"):
        model.decode(np.zeros(model.n_features + 1))
    with pytest.raises(TypeError, match="markers"):
        model.encode("abc")
    with pytest.raises(InvalidArgumentError, match="threshold"):
        model.augment(X[:1], threshold=-1)
    with pytest.raises(InvalidArgumentError, match="frames"):
        model.augment(X[:1, :5])


# ---- real data: the ICT face driven by a FACEGOOD speech track ----

def ict_speech_markers(data, track="track_2_01"):
    """90 markers on the ICT face: vertices grouped by their nearest of the 68 landmarks (brows -> forehead,
    eyes, nose, mouth + chin, jaw line by side -> cheeks), farthest-point sampled per group; the inner-lip
    landmarks 62/66 are forced in as the upper/lower_lip_inner roles. Driven by the FACEGOOD weights mapped
    to ICT shapes through facs_to_arkit.json."""
    d = np.load(data / "ict" / "blendshapes.npz")
    V = d["neutral"].astype(np.float64)
    lm = d["landmarks"]
    names = [str(n) for n in d["names"]]
    lmpos = V[lm]
    group = np.empty(68, dtype=object)
    group[17:27], group[36:48], group[27:36], group[48:68] = "forehead", "eyes", "nose", "mouth"
    for i in list(range(0, 8)) + list(range(9, 17)):
        group[i] = "left_cheek" if lmpos[i, 0] > 0 else "right_cheek"
    group[8] = "mouth"
    dist = np.linalg.norm(V[:, None] - lmpos[None], axis=2)
    near, ok = dist.argmin(axis=1), dist.min(axis=1) < 3.0
    counts = {"forehead": 14, "eyes": 16, "left_cheek": 14, "right_cheek": 14, "mouth": 20, "nose": 12}
    sel, regs = [], []
    for reg, c in counts.items():
        cand = np.flatnonzero(ok & (group[near] == reg))
        chosen = [int(lm[62]), int(lm[66])] if reg == "mouth" else [int(cand[0])]
        dmin = np.min(np.linalg.norm(V[cand][:, None] - V[chosen][None], axis=2), axis=1)
        while len(chosen) < c:
            j = int(cand[int(dmin.argmax())])
            chosen.append(j)
            dmin = np.minimum(dmin, np.linalg.norm(V[cand] - V[j], axis=1))
        sel += chosen
        regs += [reg] * c
    sel = np.array(sel)
    t = np.load(data / "facegood" / f"{track}.npz")
    W = t["weights"].astype(np.float64)
    mapping = json.loads((data / "facegood" / "facs_to_arkit.json").read_text())
    G = np.zeros((W.shape[1], len(names)))
    for i, f in enumerate(str(n) for n in t["names"]):
        entry = mapping.get(f)
        if isinstance(entry, list):
            for ict, gain in entry:
                G[i, names.index(ict)] += gain
    X = V[sel][None] + np.einsum("fk,kmc->fmc", np.clip(W @ G, 0, 1), d["deltas"][:, sel].astype(np.float64))
    mouth0 = 14 + 16 + 14 + 14
    layout = cgp.MarkerLayout([f"m{i}" for i in range(90)], regs,
                              roles={"upper_lip_inner": f"m{mouth0}", "lower_lip_inner": f"m{mouth0 + 1}"})
    return X, layout, float(t["fps"])


@pytest.mark.parametrize("components", [None, (4, 8, 3, 3, 6, 3)])
def test_real_speech_track_puts_jaw_and_lip_opening_on_the_speech_side(shared_data, components):
    if not (shared_data / "ict" / "blendshapes.npz").exists() or \
            not (shared_data / "facegood" / "track_2_01.npz").exists():
        pytest.skip("ICT blendshapes or FACEGOOD track missing from the shared data")
    X, layout, fps = ict_speech_markers(shared_data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = cgp.RegionModel.fit(X, layout, components=components, fps=fps)
    sl = model.slices["mouth"]
    Y = model.encode(X)[:, sl]
    opening = np.linalg.norm(X[:, layout.role("upper_lip_inner")] - X[:, layout.role("lower_lip_inner")], axis=1)
    corr = np.array([abs(np.corrcoef(Y[:, j], opening)[0, 1]) for j in range(Y.shape[1])])
    labels = model.labels[sl]
    assert labels[int(np.argmax(corr))] == "speech"
    assert np.all(labels[corr >= 0.5] == "speech")
    assert corr.max() > 0.9  # the jaw/lip-opening component exists and tracks the opening
    assert np.all(model.labels[~np.isin(np.arange(model.n_features), np.arange(sl.start, sl.stop))]
                  == "expression")


def test_fit_and_batches_are_bit_identical_for_any_thread_count(rng):
    # big enough (frames x sum k^2 >= 4e6) that the fit runs FastICA on several threads
    X, layout = synthetic(rng, F=2000, ranks={r: 20 for r in cgp.REGIONS}, noise=0.001)
    m1 = cgp.RegionModel.fit(X, layout, components=20, threads=1)
    m2 = cgp.RegionModel.fit(X, layout, components=20, threads=2)
    assert 2000 * 6 * 20 ** 2 >= 4e6
    y1 = m1.encode(X, threads=1)
    np.testing.assert_array_equal(y1, m2.encode(X, threads=2))
    np.testing.assert_array_equal(m1.decode(y1, threads=1), m1.decode(y1, threads=2))


def test_tiny_float_noise_counts_as_static(rng):
    X, layout = synthetic(rng, static=("forehead",))
    brows = layout.region_indices("forehead")
    X[:, brows] = X[:, brows].astype(np.float32).astype(np.float64) \
        + 1e-7 * np.abs(X[:, brows]).max() * rng.normal(size=X[:, brows].shape) * 1e-1
    with pytest.warns(UserWarning, match="forehead"):
        model = cgp.RegionModel.fit(X, layout)
    assert model.n_components["forehead"] == 0
    # a requested count of 0 is not warned about
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cgp.RegionModel.fit(X, layout, components={"forehead": 0})
