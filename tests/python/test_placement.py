"""Marker placement on any mesh: region masks, farthest-point sampling, names and geometric roles."""
import os
import pathlib

import numpy as np
import pytest

import cgp
from cgp import place_markers, sample
from cgp.placement import regions_from_landmarks


@pytest.fixture(scope="module")
def face():
    return sample.face(2)


def _areas(V, F):
    a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    out = np.zeros(len(V))
    for k in range(3):
        out += np.bincount(F[:, k], a / 3.0, minlength=len(V))
    return out


def _check_roles(P, lay, min_lid_gap):
    R = {r: P[lay.role(r)] for r in lay.roles}
    assert R["mouth_corner_left"][0] > R["mouth_corner_right"][0]
    assert R["upper_lip"][1] > R["lower_lip"][1]
    if "upper_lip_inner" in R:
        assert R["upper_lip"][1] > R["upper_lip_inner"][1] > R["lower_lip_inner"][1] > R["lower_lip"][1]
    for S in ("left", "right"):
        assert R[f"eye_upper_{S}"][1] > R[f"eye_lower_{S}"][1] + min_lid_gap
        sg = 1 if S == "left" else -1
        assert sg * R[f"eye_outer_{S}"][0] > sg * R[f"eye_inner_{S}"][0]
    # anatomical order down the midline
    y = {n: P[lay.index(n), 1] for n in ("nose_bridge_upper", "nose_bridge_lower", "nose_tip", "subnasale",
                                         "lip_upper_outer_C", "lip_lower_outer_C", "chin_upper_C", "chin_C")}
    assert y["nose_bridge_upper"] > y["nose_bridge_lower"] > y["subnasale"]
    assert y["nose_tip"] > y["subnasale"] > y["lip_upper_outer_C"]
    assert y["lip_lower_outer_C"] > y["chin_upper_C"] > y["chin_C"]
    mouth = lay.region_indices("mouth")
    # the corners are the extreme-x mouth markers
    assert lay.role("mouth_corner_left") == mouth[np.argmax(P[mouth, 0])]
    assert lay.role("mouth_corner_right") == mouth[np.argmin(P[mouth, 0])]


def test_default_layout_on_the_sample_face_by_region_labels(face):
    V, F = face.vertices, face.faces
    mv, lay = place_markers(V, F, regions=face.region_of_vertex, count=90)
    assert lay == cgp.MarkerLayout.default()
    assert mv.shape == (90,) and len(np.unique(mv)) == 90
    assert [cgp.REGIONS[i] for i in face.region_of_vertex[mv]] == list(lay.regions)
    P = V[mv]
    _check_roles(P, lay, min_lid_gap=5.0)
    # role markers sit on the openings: inner lips and corners on the mouth loop, lids and corners on the eyes
    for n in ("mouth_corner_L", "mouth_corner_R", "lip_upper_inner_C", "lip_lower_inner_C"):
        assert mv[lay.index(n)] in face.boundary["mouth"]
    for S in ("L", "R"):
        for n in (f"eye_corner_inner_{S}", f"eye_corner_outer_{S}", f"lid_upper_mid_{S}", f"lid_lower_mid_{S}"):
            assert mv[lay.index(n)] in face.boundary[f"eye_{S}"]
    # names follow the anatomy: _L markers on +x, brows above the lids, nose tip the most forward
    for n, p in zip(lay.names, P):
        if n.endswith("_L"):
            assert p[0] > 0, n
        if n.endswith("_R"):
            assert p[0] < 0, n
    assert P[lay.role("brow_left")][1] > P[lay.role("eye_upper_left")][1]
    assert P[lay.index("nose_tip"), 2] == P[:, 2].max()
    # close to the hand-placed markers of the generator for the role markers (mm)
    for role in ("mouth_corner_left", "upper_lip_inner", "eye_upper_left", "eye_inner_right", "nose_tip",
                 "brow_left", "upper_lip", "lower_lip"):
        i = lay.role(role)
        assert np.linalg.norm(P[i] - face.markers[i]) < 6.0, role


def test_farthest_point_sampling_spreads_markers_evenly(face):
    V, F = face.vertices, face.faces
    # the generic layout: every marker placed by the sampling (the default layout also has role markers
    # that are close by design, e.g. the inner lips across the lip gap)
    mv, lay = place_markers(V, F, regions=face.region_of_vertex, count=60)
    A = _areas(V, F)
    rng = np.random.default_rng(7)
    for r in cgp.REGIONS:
        idx = lay.region_indices(r)
        P = V[mv[idx]]
        d = np.linalg.norm(P[:, None] - P[None], axis=2) + np.eye(len(P)) * 1e9
        spacing = np.sqrt(A[face.region_mask(r)].sum() / len(idx))
        assert d.min() > 0.3 * spacing, r
        # better spread than random vertices of the region (median over draws of their minimum distance)
        if len(idx) < 6:
            continue
        cand = np.flatnonzero(face.region_mask(r))
        rand = []
        for _ in range(20):
            Q = V[rng.choice(cand, len(idx), replace=False)]
            dq = np.linalg.norm(Q[:, None] - Q[None], axis=2) + np.eye(len(Q)) * 1e9
            rand.append(dq.min())
        assert d.min() > np.median(rand), r


def test_generic_count_follows_region_area(face):
    V, F = face.vertices, face.faces
    mv, lay = place_markers(V, F, regions=face.region_of_vertex, count=40)
    assert len(lay) == 40 and len(np.unique(mv)) == 40
    A = _areas(V, F)
    area = {r: A[face.region_mask(r)].sum() for r in cgp.REGIONS}
    total = sum(area.values())
    for r in cgp.REGIONS:
        c = len(lay.region_indices(r))
        assert c >= 1
        assert abs(c - 40 * area[r] / total) <= 2.0, (r, c, 40 * area[r] / total)
        assert all(n.startswith(r + "_") for n in np.array(lay.names)[lay.region_indices(r)])
    assert len(lay.region_indices("left_cheek")) == len(lay.region_indices("right_cheek"))
    assert [cgp.REGIONS[i] for i in face.region_of_vertex[mv]] == list(lay.regions)
    P = V[mv]
    R = {r: P[lay.role(r)] for r in lay.roles}
    assert R["mouth_corner_left"][0] > 0 > R["mouth_corner_right"][0]
    assert R["upper_lip"][1] > R["lower_lip"][1]
    assert lay.role("nose_tip") == lay.region_indices("nose")[np.argmax(P[lay.region_indices("nose"), 2])]


def test_region_inputs_are_equivalent_and_deterministic(face):
    V, F = face.vertices, face.faces
    lab = face.region_of_vertex
    a = place_markers(V, F, regions=lab)
    b = place_markers(V, F, regions={r: lab == i for i, r in enumerate(cgp.REGIONS)})
    c = place_markers(V, F, regions=np.array(cgp.REGIONS)[lab])
    d = place_markers(V, F, regions={r: np.flatnonzero(lab == i) for i, r in enumerate(cgp.REGIONS)})
    for other in (b, c, d):
        np.testing.assert_array_equal(a.vertices, other.vertices)
        assert a.layout == other.layout
    # a rigid motion of the mesh given with its frame gives the same markers
    th = np.radians(30)
    Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    e = place_markers(V @ Rz.T + [5, -3, 2], F, regions=lab, frame=Rz.T)
    np.testing.assert_array_equal(a.vertices, e.vertices)


def test_bad_input_is_rejected_with_the_argument_named(face):
    V, F, lab = face.vertices, face.faces, face.region_of_vertex
    E = cgp.errors
    with pytest.raises(E.InvalidArgumentError, match="V must have shape"):
        place_markers(V[:, :2], F, regions=lab)
    bad = V.copy()
    bad[3, 1] = np.nan
    with pytest.raises(E.NonFiniteError, match=r"V\[3, 1\]"):
        place_markers(bad, F, regions=lab)
    with pytest.raises(E.InvalidArgumentError, match="faces"):
        place_markers(V, F + len(V), regions=lab)
    with pytest.raises(E.InvalidArgumentError, match="regions must have one label per vertex"):
        place_markers(V, F, regions=lab[:-1])
    with pytest.raises(E.InvalidArgumentError, match="more than one region"):
        place_markers(V, F, regions={"a": lab >= 0, "b": lab == 1})
    with pytest.raises(E.InvalidArgumentError, match="count"):
        place_markers(V, F, regions=lab, count=3)
    with pytest.raises(E.InvalidArgumentError, match="count"):
        place_markers(V, F, regions=lab, count=0)
    with pytest.raises(E.InvalidArgumentError, match="regions= .* or landmarks="):
        place_markers(V, F)
    with pytest.raises(E.InvalidArgumentError, match="landmarks"):
        place_markers(V, F, landmarks=np.arange(10))
    with pytest.raises(E.InvalidArgumentError, match="frame"):
        place_markers(V, F, regions=lab, frame=np.eye(3) * 2)
    with pytest.raises(TypeError, match="regions"):
        place_markers(V, F, regions="mouth")


# ---------------------------------------------------------------------------------------------------- ICT

def _shared_file(rel):
    """A file of ../shared/data (or $CGP_SHARED_DATA), read in place; the test skips when it is absent."""
    root = pathlib.Path(os.environ.get("CGP_SHARED_DATA",
                                       pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"))
    path = root / rel
    if not path.is_file():
        pytest.skip(f"real face data not found at {path} (a fresh checkout has no ../shared)")
    return path


@pytest.fixture(scope="module")
def ict():
    d = np.load(_shared_file("ict/blendshapes.npz"))
    return d["neutral"].astype(np.float64), d["faces"], d["landmarks"]


def test_place_markers_on_the_ict_face_from_landmarks(ict):
    V, F, lm = ict
    mv, lay = place_markers(V, F, landmarks=lm)
    assert lay == cgp.MarkerLayout.default()
    assert len(mv) == 90 and len(np.unique(mv)) == 90
    P = V[mv]
    lab = regions_from_landmarks(V, F, lm)
    assert [cgp.REGIONS[i] for i in lab[mv]] == list(lay.regions)
    L = V[lm]
    iod = np.linalg.norm(L[42:48].mean(0) - L[36:42].mean(0))
    # mouth markers near the ICT mouth landmarks (lips 48-67, chin contour 6-10)
    mouth_lm = L[np.r_[48:68, 6:11]]
    for i in lay.region_indices("mouth"):
        assert np.min(np.linalg.norm(mouth_lm - P[i], axis=1)) < 0.45 * iod, lay.names[i]
    for name, k in (("mouth_corner_L", 54), ("mouth_corner_R", 48), ("lip_upper_inner_C", 62),
                    ("lip_lower_inner_C", 66), ("nose_tip", 30), ("eye_corner_outer_L", 45)):
        assert np.linalg.norm(P[lay.index(name)] - L[k]) < 0.05 * iod, name
    # left/right: _L names on +x, symmetric counts
    for n, p in zip(lay.names, P):
        if n.endswith("_L"):
            assert p[0] > 0, n
        if n.endswith("_R"):
            assert p[0] < 0, n
    left, right = np.sum(P[:, 0] > 0.05 * iod), np.sum(P[:, 0] < -0.05 * iod)
    assert abs(int(left) - int(right)) <= 3
    _check_roles(P, lay, min_lid_gap=0.1 * iod)
    # landmark-derived regions: the six regions around their landmarks, scalp and neck left out
    assert set(np.unique(lab)) == {-1, 0, 1, 2, 3, 4, 5}
    for region, ks in (("eyes", range(36, 48)), ("mouth", range(48, 68)), ("nose", range(27, 36)),
                       ("forehead", range(17, 27))):
        assert np.all(lab[lm[list(ks)]] == cgp.REGIONS.index(region)), region
    assert lab[np.argmin(V[:, 1])] == -1                         # the bottom of the neck has no region


def test_generic_count_on_the_ict_face(ict):
    V, F, lm = ict
    mv, lay = place_markers(V, F, landmarks=lm, count=60)
    assert len(mv) == 60 and len(np.unique(mv)) == 60
    assert len(lay.region_indices("left_cheek")) == len(lay.region_indices("right_cheek"))
    P = V[mv]
    R = {r: P[lay.role(r)] for r in lay.roles}
    assert R["mouth_corner_left"][0] > 0 > R["mouth_corner_right"][0]
    assert R["upper_lip"][1] > R["lower_lip"][1]


def test_regions_from_openings_agree_with_the_generator(face):
    from cgp.placement import regions_from_openings
    lab = regions_from_openings(face.vertices, face.faces)
    assert set(np.unique(lab)) <= set(range(-1, 6))
    assert np.mean(lab == face.region_of_vertex) > 0.6
    # the openings themselves are labelled: eye rims -> eyes, mouth rim -> mouth
    assert np.all(lab[face.boundary["eye_L"]] == cgp.REGIONS.index("eyes"))
    assert np.all(lab[face.boundary["mouth"]] == cgp.REGIONS.index("mouth"))


def test_regions_from_openings_agree_with_the_landmark_rule_on_ict(ict):
    from cgp.placement import regions_from_openings
    V, F, lm = ict
    a, b = regions_from_openings(V, F), regions_from_landmarks(V, F, lm)
    both = (a >= 0) & (b >= 0)
    assert np.mean(a[both] == b[both]) > 0.6


@pytest.fixture(scope="module")
def facecap():
    d = np.load(_shared_file("facecap/facecap.npz"))
    F = d["weld_index"][d["faces"]]
    F = F[d["component"][d["faces"][:, 0]] == 0]        # the welded skin part
    return d["neutral"].astype(np.float64), F


def test_place_markers_on_the_facecap_head_by_its_openings(facecap):
    V, F = facecap
    # mesh-local frame of facecap: +x subject's left, -z up, +y out of the face
    frame = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    mv, lay = place_markers(V, F, regions="openings", frame=frame)
    assert lay == cgp.MarkerLayout.default()
    assert len(np.unique(mv)) == 90 and np.all(np.isin(mv, F))   # distinct skin vertices
    Q = V[mv] @ frame.T
    _check_roles(Q, lay, min_lid_gap=0.05)
    for n, p in zip(lay.names, Q):
        if n.endswith("_L"):
            assert p[0] > 0, n
        if n.endswith("_R"):
            assert p[0] < 0, n
    from cgp.placement import _boundary_loops
    loops = sorted(_boundary_loops(F, len(V)), key=len)
    mouth = max(loops[:3], key=lambda l: -np.mean(V[l] @ frame[1]))      # the lowest opening
    assert mv[lay.index("mouth_corner_L")] in mouth and mv[lay.index("lip_upper_inner_C")] in mouth


def test_name_matching_is_a_minimum_cost_assignment():
    from scipy.optimize import linear_sum_assignment
    from cgp.placement import _hungarian
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 20):
        C = rng.random((n, n))
        col = _hungarian(C)
        assert sorted(col) == list(range(n))
        r, c = linear_sum_assignment(C)
        assert np.isclose(C[np.arange(n), col].sum(), C[r, c].sum())


def test_a_region_too_small_for_its_markers_is_reported(face):
    lab = face.region_of_vertex.copy()
    nose = np.flatnonzero(lab == cgp.REGIONS.index("nose"))
    lab[nose[5:]] = cgp.REGIONS.index("left_cheek")          # 5 nose vertices for 12 nose markers
    with pytest.raises(cgp.errors.InvalidArgumentError, match="region 'nose' has 5 vertices"):
        place_markers(face.vertices, face.faces, regions=lab)
