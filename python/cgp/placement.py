"""Marker placement on any face mesh: region masks -> farthest-point sampling -> names, regions and roles.

`place_markers(V, faces, regions=..., count=90)` spreads `count` markers over the face regions in proportion to
their surface area (the default layout's counts when count=90 and the six default regions are given), by
farthest-point sampling (FPS) with Euclidean distances between surface vertices inside each region, kept away
from the region borders and the outer rim (distance to them counts 1.5x as a sample). Vertices used by no
triangle are never chosen.

With the default layout:
1. markers with a geometric role are placed first: at landmarks when given, else at the extremes of the mesh
   openings that lie in the mouth / eye regions (mouth corners = extreme-x vertices of the mouth opening, inner
   lips = its top / bottom near the centre, eye corners and mid lids likewise), then outer lip centres, chin
   and brows at typical proportions of those (fractions of the mouth / eye width);
2. the template (the sample face's markers) is mapped onto the mesh by a 2-D affine fit on those markers;
3. per region, the central names are sampled by FPS in a band around the midline, the subject's-left names by
   FPS on the left half (also kept away from the mirror images of what is placed), and each right name is the
   free vertex nearest to the mirror image of its left partner; the sampled points get their names by a
   minimum-cost matching to the mapped template markers. Mouth markers stay between the mouth corners.
Otherwise (another count or other regions) the names are ``<region>_<k>`` (top to bottom) and the roles are
assigned from the positions (mouth corners = extreme-x mouth markers, lips = top / bottom of the mouth centre,
eye markers by side, nose tip = most forward nose marker, ...).

Region masks come from the caller (per-vertex labels or a dict region -> vertex mask), from the openings
(`regions="openings"`, see regions_from_openings), or from the 68 Multi-PIE landmarks (the ICT-FaceKit
`landmarks`), by this rule:

* face frame: x from the centre of landmarks 36-41 to that of 42-47 (subject's right eye -> left eye),
  up from the mouth centre (48-67) to the eyes' midpoint, made orthogonal to x; IOD = distance between the eye
  centres.
* anchors: brows 17-26 -> forehead, plus each brow landmark moved up by 0.4, 0.8 and 1.15 IOD (forehead);
  eyes 36-47 -> eyes; nose 27-35 -> nose; lips 48-67 and chin contour 6-10 -> mouth; the other contour points
  0-5 and 11-16, and the points 1/3 and 2/3 of the way from each of them to the nearest eye-lower-lid
  (40, 41, 46, 47), nostril (31-35) or mouth-corner (48, 54) landmark -> left_cheek / right_cheek by the side
  of the face (x > 0 in the face frame is the subject's left).
* each vertex takes the region of its nearest anchor; vertices farther than 0.45 IOD from every anchor (scalp,
  neck, ears, back of the head) get no region.

Without landmarks, the mesh must follow the library convention (+x subject's left, +y up, face along +z) or
`frame` must give the rotation into it.
"""

from __future__ import annotations

import functools
from typing import Mapping, NamedTuple

import numpy as np

from . import sample
from ._arrays import array, faces_array
from .errors import InvalidArgumentError
from .layout import REGIONS, MarkerLayout

_DEFAULT_COUNTS = {"forehead": 14, "eyes": 16, "left_cheek": 14, "right_cheek": 14, "mouth": 20, "nose": 12}


class PlacedMarkers(NamedTuple):
    """The result of place_markers: `vertices` (M,) mesh vertex of each marker and `layout` (names, regions,
    roles). Unpacks as ``vertices, layout = cgp.place_markers(...)``."""
    vertices: np.ndarray
    layout: MarkerLayout

    @property
    def names(self):
        return self.layout.names

    @property
    def regions(self):
        return self.layout.regions

    @property
    def roles(self):
        return self.layout.roles


# ------------------------------------------------------------------------------------------------------
# validation and helpers
# ------------------------------------------------------------------------------------------------------

def _check_mesh(V, faces):
    V = array(V, "V", (None, 3), min_rows=3)
    return V, faces_array(faces, "faces", V.shape[0])


def _vertex_areas(V, F):
    a = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    out = np.zeros(V.shape[0])
    for k in range(3):
        np.add.at(out, F[:, k], a / 3.0)
    return out


def _boundary_loops(F, n):
    """Closed boundary loops (arrays of vertex ids) of a manifold triangle mesh."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    uniq, cnt = np.unique(key, return_counts=True)
    be = e[np.isin(key, uniq[cnt == 1])]
    nxt = dict(zip(be[:, 0].tolist(), be[:, 1].tolist()))
    loops, seen = [], set()
    for s in be[:, 0].tolist():
        if s in seen:
            continue
        loop, v = [], s
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def _masks_from_regions(regions, n):
    """dict region -> bool (n,) mask, from labels (ints into REGIONS or strings) or a mapping."""
    masks = {}
    if isinstance(regions, Mapping):
        for r, m in regions.items():
            m = np.asarray(m)
            if m.dtype == bool:
                if m.shape != (n,):
                    raise InvalidArgumentError(f"regions['{r}'] must be a boolean mask of shape ({n},), got {m.shape}")
                masks[str(r)] = m.copy()
            elif np.issubdtype(m.dtype, np.integer) and m.ndim == 1:
                if m.size and (m.min() < 0 or m.max() >= n):
                    raise InvalidArgumentError(f"regions['{r}'] holds vertex indices outside [0, {n})")
                mm = np.zeros(n, dtype=bool)
                mm[m] = True
                masks[str(r)] = mm
            else:
                raise InvalidArgumentError(f"regions['{r}'] must be a boolean mask or vertex indices")
        total = sum(m.astype(np.int64) for m in masks.values())
        if np.any(total > 1):
            raise InvalidArgumentError(f"regions: vertex {int(np.argmax(total > 1))} is in more than one region")
    else:
        if isinstance(regions, (str, bytes)):
            raise TypeError("regions must be per-vertex labels or a mapping region -> vertex mask")
        lab = np.asarray(regions)
        if lab.shape != (n,):
            raise InvalidArgumentError(f"regions must have one label per vertex, shape ({n},), got {lab.shape}")
        if np.issubdtype(lab.dtype, np.integer):
            if lab.max() >= len(REGIONS):
                raise InvalidArgumentError(f"regions: integer labels index cgp.REGIONS (0..{len(REGIONS) - 1}, "
                                           f"negative = none), got {lab.max()}")
            for i, r in enumerate(REGIONS):
                if np.any(lab == i):
                    masks[r] = lab == i
        elif lab.dtype.kind in "US":
            for r in dict.fromkeys(lab.tolist()):
                if r:
                    masks[str(r)] = lab == r
        else:
            raise InvalidArgumentError(f"regions: labels must be integers or strings, got {lab.dtype}")
    masks = {r: m for r, m in masks.items() if m.any()}
    if not masks:
        raise InvalidArgumentError("regions: no vertex is in any region")
    return masks


def _check_landmarks(landmarks, n):
    lm = np.asarray(landmarks)
    if lm.shape != (68,) or not np.issubdtype(lm.dtype, np.integer):
        raise InvalidArgumentError(f"landmarks must be 68 integer vertex indices (Multi-PIE order), got "
                                   f"{lm.dtype} {lm.shape}")
    if lm.min() < 0 or lm.max() >= n:
        raise InvalidArgumentError(f"landmarks index vertices outside [0, {n})")
    return lm.astype(np.int64)


def _landmark_frame(V, lm):
    P = V[lm]
    cr, cl = P[36:42].mean(0), P[42:48].mean(0)
    x = cl - cr
    iod = float(np.linalg.norm(x))
    if iod <= 0:
        raise InvalidArgumentError("landmarks: the two eye centres coincide")
    x /= iod
    mid = 0.5 * (cl + cr)
    up = mid - P[48:68].mean(0)
    up -= x * (up @ x)
    nu = np.linalg.norm(up)
    if nu <= 0:
        raise InvalidArgumentError("landmarks: the mouth lies on the eye line")
    up /= nu
    fwd = np.cross(x, up)
    return np.stack([x, up, fwd]), mid, iod


def regions_from_landmarks(V, faces, landmarks):
    """Per-vertex region labels (index into cgp.REGIONS, -1 = none) derived from 68 Multi-PIE landmark vertices
    by the rule in this module's docstring. V (n, 3), faces (m, 3), landmarks (68,) vertex indices."""
    V, F = _check_mesh(V, faces)
    lm = _check_landmarks(landmarks, V.shape[0])
    R, origin, iod = _landmark_frame(V, lm)
    Q = (V - origin) @ R.T
    P = Q[lm]
    anchors, lab = [], []

    def add(pts, region):
        pts = np.atleast_2d(pts)
        anchors.append(pts)
        lab.extend([region] * len(pts))

    brows = P[17:27]
    add(brows, "forehead")
    for k in (0.4, 0.8, 1.15):
        add(brows + np.array([0.0, k * iod, 0.0]), "forehead")
    add(P[36:48], "eyes")
    add(P[27:36], "nose")
    add(P[48:68], "mouth")
    add(P[6:11], "mouth")
    inner = P[[40, 41, 46, 47, 31, 32, 33, 34, 35, 48, 54]]
    for k in list(range(0, 6)) + list(range(11, 17)):
        c = P[k]
        near = inner[np.argmin(np.linalg.norm(inner - c, axis=1))]
        side = "left_cheek" if c[0] > 0 else "right_cheek"
        add(c, side)
        add(c + (near - c) / 3.0, side)
        add(c + 2.0 * (near - c) / 3.0, side)
    A = np.concatenate(anchors)
    lab = np.array([REGIONS.index(r) for r in lab])
    best = np.full(V.shape[0], np.inf)
    out = np.full(V.shape[0], -1, dtype=np.int64)
    for i in range(A.shape[0]):
        d = np.sum((Q - A[i]) ** 2, axis=1)
        closer = d < best
        best[closer] = d[closer]
        out[closer] = lab[i]
    out[best > (0.45 * iod) ** 2] = -1
    return out


def _frame_rotation(frame):
    Rf = array(frame, "frame", (3, 3))
    if not np.allclose(Rf @ Rf.T, np.eye(3), atol=1e-6) or np.linalg.det(Rf) < 0:
        raise InvalidArgumentError("frame must be a proper rotation (orthonormal rows, determinant +1)")
    return Rf


def regions_from_openings(V, faces, frame=None):
    """Per-vertex region labels (index into cgp.REGIONS, -1 = none) of a face mesh with eye and mouth
    openings (like the sample face, the ICT crop and the facecap skin), without landmarks.

    Rule: in the face frame (`frame` rows = subject's left, up, forward; default identity), the outer rim is
    the longest boundary loop, the mouth the lowest of the next three and the eyes the other two. With the eye
    centres e_L, e_R, their midpoint o, IOD = |e_L - e_R| and the mouth centre m, anchors are: the eye rims
    -> eyes; the mouth rim and m moved down by 0.3, 0.6 and 0.85 IOD -> mouth; o + t (m - o) for t = 0.15 ..
    0.65 -> nose; the eye rims moved up by 0.35, 0.7 and 1.05 IOD -> forehead; and on each side the points
    e + IOD (s dx, dy) for (dx, dy) in (0.1, -0.55), (0.35, -0.45), (0.5, -0.1), (0.3, -0.95), (0.6, -0.75),
    (0.55, -1.25) -> that side's cheek. Each vertex used by a triangle takes the region of its nearest anchor,
    or none when it is farther than 0.45 IOD from every anchor.
    """
    V, F = _check_mesh(V, faces)
    n = V.shape[0]
    Rf = np.eye(3) if frame is None else _frame_rotation(frame)
    Q = V @ Rf.T
    loops = sorted(_boundary_loops(F, n), key=len, reverse=True)
    if len(loops) < 4:
        raise InvalidArgumentError(f"faces: the mesh has {len(loops)} boundary loops; regions_from_openings needs "
                                   f"the outer rim and three openings (two eyes, the mouth)")
    holes = loops[1:4]
    c = [Q[h].mean(0) for h in holes]
    k_m = int(np.argmin([p[1] for p in c]))
    mouth = holes[k_m]
    eyes = [h for i, h in enumerate(holes) if i != k_m]
    eyes.sort(key=lambda h: -Q[h, 0].mean())              # left (+x) first
    eL, eR, m = Q[eyes[0]].mean(0), Q[eyes[1]].mean(0), Q[mouth].mean(0)
    o = 0.5 * (eL + eR)
    iod = float(np.linalg.norm(eL - eR))
    up = np.array([0.0, 1.0, 0.0])
    anchors, lab = [], []

    def add(pts, region):
        pts = np.atleast_2d(pts)
        anchors.append(pts)
        lab.extend([region] * len(pts))

    add(Q[np.concatenate(eyes)], "eyes")
    add(Q[mouth], "mouth")
    for k in (0.3, 0.6, 0.85):
        add(m - k * iod * up, "mouth")
    for t in np.linspace(0.15, 0.65, 6):
        add(o + t * (m - o), "nose")
    for k in (0.35, 0.7, 1.05):
        add(Q[np.concatenate(eyes)] + k * iod * up, "forehead")
    for e, s, region in ((eL, 1.0, "left_cheek"), (eR, -1.0, "right_cheek")):
        for dx, dy in ((0.1, -0.55), (0.35, -0.45), (0.5, -0.1), (0.3, -0.95), (0.6, -0.75), (0.55, -1.25)):
            add(e + iod * np.array([s * dx, dy, 0.0]), region)
    A = np.concatenate(anchors)
    lab = np.array([REGIONS.index(r) for r in lab])
    A2 = np.sum(A * A, 1)
    d2 = np.sum(Q * Q, 1)[:, None] + A2[None, :] - 2.0 * (Q @ A.T)
    near = np.argmin(d2, axis=1)
    out = lab[near]
    out[d2[np.arange(n), near] > (0.45 * iod) ** 2] = -1
    out[~np.isin(np.arange(n), F)] = -1
    return out


def _allocate(masks, areas, count):
    names = [r for r in REGIONS if r in masks] + [r for r in masks if r not in REGIONS]
    if count == 90 and set(masks) == set(REGIONS):
        return dict(_DEFAULT_COUNTS)
    if count < len(names):
        raise InvalidArgumentError(f"count = {count} is smaller than the number of regions ({len(names)})")
    a = np.array([areas[masks[r]].sum() for r in names])
    if "left_cheek" in masks and "right_cheek" in masks:      # symmetric counts for the two cheeks
        i, j = names.index("left_cheek"), names.index("right_cheek")
        a[i] = a[j] = 0.5 * (a[i] + a[j])
    extra = count - len(names)
    q = a / a.sum() * extra
    c = np.floor(q).astype(int)
    order = np.argsort(-(q - c), kind="stable")
    c[order[:extra - c.sum()]] += 1
    out = {r: int(c[k]) + 1 for k, r in enumerate(names)}
    if "left_cheek" in out and "right_cheek" in out and out["left_cheek"] != out["right_cheek"]:
        hi = max(("left_cheek", "right_cheek"), key=lambda r: out[r])
        lo = "right_cheek" if hi == "left_cheek" else "left_cheek"
        # give the odd marker to the largest other region, or move it across when there is none
        others = [r for r in names if r not in ("left_cheek", "right_cheek")]
        if others:
            out[hi] -= 1
            out[max(others, key=lambda r: a[names.index(r)])] += 1
        else:
            out[hi] -= 1
            out[lo] += 1
    return out


def _hungarian(C):
    """Minimum-cost perfect assignment for a square cost matrix (O(n^3)); returns col index per row."""
    n = C.shape[0]
    u, v = np.zeros(n + 1), np.zeros(n + 1)
    p = np.zeros(n + 1, dtype=np.int64)
    way = np.zeros(n + 1, dtype=np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            cur = C[i0 - 1, :] - u[i0] - v[1:]
            free = ~used[1:]
            upd = free & (cur < minv[1:])
            minv[1:][upd] = cur[upd]
            way[1:][upd] = j0
            cand = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[p[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    col = np.empty(n, dtype=np.int64)
    col[p[1:] - 1] = np.arange(n)
    return col


@functools.lru_cache(maxsize=1)
def _template():
    """Default-layout marker positions on the sample face (seed 0), as a read-only (90, 3) array."""
    f = sample.face(0)
    m = f.markers.copy()
    m.flags.writeable = False
    return m


def _fps(Q, cand, k, seed_points, border_d):
    """Farthest-point sampling of k vertex ids among `cand` (positions Q), continuing from the points
    `seed_points` (an (s, 3) array of positions already taken) and kept away from the region border by the
    per-candidate border distances `border_d` (None = no border)."""
    P = Q[cand]
    mind = 1.5 * border_d.copy() if border_d is not None else np.full(cand.size, np.inf)
    for s in np.asarray(seed_points, dtype=np.float64).reshape(-1, 3):
        mind = np.minimum(mind, np.sqrt(np.sum((P - s) ** 2, axis=1)))
    chosen = []
    for _ in range(min(k, cand.size)):
        i = int(np.argmax(mind))
        chosen.append(int(cand[i]))
        mind = np.minimum(mind, np.sqrt(np.sum((P - P[i]) ** 2, axis=1)))
        mind[i] = -1.0
    return chosen


def _border_distance(Q, F, mask, rim=None):
    """Euclidean distance of each vertex of `mask` to the nearest vertex on the region's border with other
    vertices or on the outer rim `rim` (the openings of eyes and mouth do not repel)."""
    inside = mask[F]
    mixed = inside.any(1) & ~inside.all(1)
    border = np.unique(F[mixed][~inside[mixed]])     # outside vertices that touch the region
    if rim is not None:
        border = np.union1d(border, rim)
    cand = np.flatnonzero(mask)
    if border.size == 0:
        return None
    A, B = Q[cand], Q[border]
    d2 = np.sum(A * A, 1)[:, None] + np.sum(B * B, 1)[None, :] - 2.0 * (A @ B.T)
    return np.sqrt(np.maximum(d2.min(axis=1), 0.0))


def _nearest_in(Q, cand, point):
    return int(cand[int(np.argmin(np.sum((Q[cand] - point) ** 2, axis=1)))])


def _role_seeds(Q, F, masks, lm, loops):
    """Default-layout marker name -> vertex for the markers with a geometric role."""
    seeds = {}
    cands = {r: np.flatnonzero(m) for r, m in masks.items()}

    def put(name, region, point):
        if region in cands:
            seeds[name] = _nearest_in(Q, cands[region], point)

    if lm is not None:
        P = Q[lm]
        L = P[:, 0] > 0

        def side_pair(a, b):                  # (left, right) of two landmark ids by x
            return (a, b) if P[a, 0] > P[b, 0] else (b, a)
        cl, cr = side_pair(48, 54)
        put("mouth_corner_L", "mouth", P[cl])
        put("mouth_corner_R", "mouth", P[cr])
        put("lip_upper_inner_C", "mouth", P[62])
        put("lip_lower_inner_C", "mouth", P[66])
        put("lip_upper_outer_C", "mouth", P[51])
        put("lip_lower_outer_C", "mouth", P[57])
        # chin: landmark 8 is the menton (under the chin); the layout's chin_C is the chin prominence and
        # chin_upper_C the mentolabial sulcus, taken 75 % and 40 % of the way from the lower lip (57) to 8
        put("chin_upper_C", "mouth", P[57] + 0.4 * (P[8] - P[57]))
        put("chin_C", "mouth", P[57] + 0.75 * (P[8] - P[57]))
        # the other lip landmarks: inner 61/63 (upper), 65/67 (lower); outer 49-50/52-53, 55-56/58-59
        for a, b, stem in ((63, 61, "lip_upper_inner"), (65, 67, "lip_lower_inner")):
            l_, r_ = side_pair(a, b)
            put(f"{stem}_L", "mouth", P[l_])
            put(f"{stem}_R", "mouth", P[r_])
        for (a1, a2, b1, b2), stem in (((53, 52, 49, 50), "lip_upper_outer"), ((55, 56, 59, 58), "lip_lower_outer")):
            if P[a1, 0] < P[b1, 0]:
                a1, a2, b1, b2 = b1, b2, a1, a2
            put(f"{stem}_L2", "mouth", P[a1])
            put(f"{stem}_L1", "mouth", P[a2])
            put(f"{stem}_R2", "mouth", P[b1])
            put(f"{stem}_R1", "mouth", P[b2])
        for eye in (range(36, 42), range(42, 48)):
            e = np.array(eye)
            S = "L" if L[e].mean() > 0.5 else "R"
            corners = e[[0, 3]]
            inner, outer = sorted(corners, key=lambda k: abs(P[k, 0]))
            put(f"eye_corner_inner_{S}", "eyes", P[inner])
            put(f"eye_corner_outer_{S}", "eyes", P[outer])
            put(f"lid_upper_mid_{S}", "eyes", P[e[[1, 2]]].mean(0))
            put(f"lid_lower_mid_{S}", "eyes", P[e[[4, 5]]].mean(0))
        for brow in (range(17, 22), range(22, 27)):
            b = np.array(brow)
            S = "L" if L[b].mean() > 0.5 else "R"
            inner, outer = sorted(b[[0, 4]], key=lambda k: abs(P[k, 0]))
            put(f"brow_inner_{S}", "forehead", P[inner])
            put(f"brow_outer_{S}", "forehead", P[outer])
            put(f"brow_mid_{S}", "forehead", P[b[2]])
        put("nose_tip", "nose", P[30])
        put("nose_bridge_upper", "nose", P[27])
        put("nose_bridge_lower", "nose", 0.5 * (P[28] + P[29]))
        put("subnasale", "nose", P[33])
        return seeds

    # no landmarks: use the mesh openings (boundary loops) that lie in the mouth / eye regions
    for loop in loops:
        for region in ("mouth", "eyes"):
            if region not in masks or masks[region][loop].mean() < 0.8:
                continue
            P = Q[loop]
            c = P.mean(0)
            S = "L" if c[0] > 0 else "R"
            i_max, i_min = loop[np.argmax(P[:, 0])], loop[np.argmin(P[:, 0])]
            near_c = np.abs(P[:, 0] - c[0]) < 0.15 * (P[:, 0].max() - P[:, 0].min())
            top = loop[near_c][np.argmax(P[near_c, 1])]
            bot = loop[near_c][np.argmin(P[near_c, 1])]
            if region == "mouth":
                seeds.update(mouth_corner_L=int(i_max), mouth_corner_R=int(i_min),
                             lip_upper_inner_C=int(top), lip_lower_inner_C=int(bot))
                hw = 0.5 * (P[:, 0].max() - P[:, 0].min())
                upper = P[:, 1] >= 0.5 * (Q[top, 1] + Q[bot, 1])
                for S, sg in (("L", 1.0), ("R", -1.0)):
                    for stem, part in (("lip_upper_inner", upper), ("lip_lower_inner", ~upper)):
                        k = np.argmin(np.abs(P[part, 0] - (c[0] + sg * 0.5 * hw)))
                        seeds[f"{stem}_{S}"] = int(loop[part][k])
            else:
                inner, outer = (i_min, i_max) if S == "L" else (i_max, i_min)
                seeds.update({f"eye_corner_inner_{S}": int(inner), f"eye_corner_outer_{S}": int(outer),
                              f"lid_upper_mid_{S}": int(top), f"lid_lower_mid_{S}": int(bot)})
    # markers at typical proportions from the openings: outer lip borders and chin below / above the inner lip
    # points (fractions of the half mouth width), brows above the eye corners and lids (fractions of the eye width)
    if "mouth_corner_L" in seeds and "lip_upper_inner_C" in seeds:
        hw = 0.5 * (Q[seeds["mouth_corner_L"], 0] - Q[seeds["mouth_corner_R"], 0])
        top, bot = Q[seeds["lip_upper_inner_C"]], Q[seeds["lip_lower_inner_C"]]
        put("lip_upper_outer_C", "mouth", top + [0.0, 0.34 * hw, 0.0])
        put("lip_lower_outer_C", "mouth", bot - [0.0, 0.38 * hw, 0.0])
        put("chin_upper_C", "mouth", bot - [0.0, 0.75 * hw, 0.0])
        put("chin_C", "mouth", bot - [0.0, 1.45 * hw, 0.0])
    for S in ("L", "R"):
        if f"eye_corner_inner_{S}" in seeds and f"lid_upper_mid_{S}" in seeds:
            ci, co = Q[seeds[f"eye_corner_inner_{S}"]], Q[seeds[f"eye_corner_outer_{S}"]]
            w = float(np.linalg.norm(co - ci))
            put(f"brow_inner_{S}", "forehead", ci + [0.0, 0.55 * w, 0.0])
            put(f"brow_mid_{S}", "forehead", Q[seeds[f"lid_upper_mid_{S}"]] + [0.0, 0.5 * w, 0.0])
            put(f"brow_outer_{S}", "forehead", co + [0.0, 0.55 * w, 0.0])
    if "nose" in cands:
        nose = cands["nose"]
        tip = int(nose[np.argmax(Q[nose, 2])])
        seeds["nose_tip"] = tip
        corners = [seeds[k] for k in ("eye_corner_inner_L", "eye_corner_inner_R") if k in seeds]
        if len(corners) == 2:
            # the midline of the nose: bridge at the eye line and halfway down to the tip, subnasale at the
            # bottom of the nose region (its border with the upper lip)
            w = abs(Q[corners[0], 0] - Q[corners[1], 0])
            mid = nose[np.abs(Q[nose, 0] - Q[tip, 0]) <= 0.12 * w]
            if mid.size >= 4:
                y_eye = Q[corners, 1].mean()
                top = int(mid[np.argmin(np.abs(Q[mid, 1] - y_eye) - 1e-6 * Q[mid, 2])])
                below = mid[Q[mid, 1] < Q[tip, 1]]
                seeds["nose_bridge_upper"] = top
                y_half = 0.5 * (Q[top, 1] + Q[tip, 1])
                seeds["nose_bridge_lower"] = int(mid[np.argmin(np.abs(Q[mid, 1] - y_half) - 1e-6 * Q[mid, 2])])
                if below.size:
                    seeds["subnasale"] = int(below[np.argmin(Q[below, 1])])
    return seeds


def _generic_roles(Q, mv, names, regions):
    """Roles of a generic layout, assigned from the marker positions (face frame Q)."""
    roles = {}
    idx = {r: [i for i, g in enumerate(regions) if g == r] for r in set(regions)}
    P = Q[mv]
    if len(idx.get("mouth", [])) >= 2:
        m = np.array(idx["mouth"])
        roles["mouth_corner_left"] = names[m[np.argmax(P[m, 0])]]
        roles["mouth_corner_right"] = names[m[np.argmin(P[m, 0])]]
        cx = P[m, 0].mean()
        span = np.ptp(P[m, 0])
        mid = m[np.abs(P[m, 0] - cx) <= 0.25 * span]
        if mid.size >= 2:
            roles["upper_lip"] = names[mid[np.argmax(P[mid, 1])]]
            roles["lower_lip"] = names[mid[np.argmin(P[mid, 1])]]
    if len(idx.get("nose", [])) >= 1:
        m = np.array(idx["nose"])
        roles["nose_tip"] = names[m[np.argmax(P[m, 2])]]
    if len(idx.get("forehead", [])) >= 1:
        m = np.array(idx["forehead"])
        roles["forehead_center"] = names[m[np.argmax(P[m, 1] - np.abs(P[m, 0]))]]
    if len(idx.get("eyes", [])) >= 4:
        m = np.array(idx["eyes"])
        for S, sel in (("left", P[m, 0] > 0), ("right", P[m, 0] <= 0)):
            e = m[sel]
            if e.size >= 4:
                roles[f"eye_upper_{S}"] = names[e[np.argmax(P[e, 1])]]
                roles[f"eye_lower_{S}"] = names[e[np.argmin(P[e, 1])]]
                ax = np.abs(P[e, 0])
                roles[f"eye_inner_{S}"] = names[e[np.argmin(ax)]]
                roles[f"eye_outer_{S}"] = names[e[np.argmax(ax)]]
    return roles


def _side(name: str) -> int:
    """+1 for a subject's-left marker name (``..._L``, ``..._L1``), -1 for right, 0 for a central one."""
    if name.endswith("_L") or (len(name) > 3 and name[-3:-1] == "_L" and name[-1].isdigit()):
        return 1
    if name.endswith("_R") or (len(name) > 3 and name[-3:-1] == "_R" and name[-1].isdigit()):
        return -1
    return 0


def _partner(name: str) -> str:
    if name.endswith(("_L", "_R")):
        return name[:-1] + ("R" if name[-1] == "L" else "L")
    return name[:-2] + ("R" if name[-2] == "L" else "L") + name[-1]


def _match(points, slots, Q, T, Tm, fixed_slots, mv):
    """Names for sampled vertices `points`: minimum-cost matching to the template markers of `slots`."""
    if not points:
        return
    a = Q[np.array(points)][:, :2]
    if Tm is not None:
        b = Tm[np.array(slots)]
    else:   # no usable seeds: normalise both point sets by their centroid and spread
        allp = np.array([int(mv[s]) for s in fixed_slots] + list(points))
        tgt, tmpl = Q[allp][:, :2], T[np.array(list(fixed_slots) + list(slots))][:, :2]
        mu_t, sd_t = tgt.mean(0), tgt.std(0) + 1e-12
        mu_m, sd_m = tmpl.mean(0), tmpl.std(0) + 1e-12
        a = (a - mu_t) / sd_t
        b = (tmpl[len(fixed_slots):] - mu_m) / sd_m
    C = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2)
    if C.shape[0] < C.shape[1]:       # fewer points than names: dummy rows leave some names for later
        C = np.vstack([C, np.zeros((C.shape[1] - C.shape[0], C.shape[1]))])
    col = _hungarian(C)
    for i, j in enumerate(col[:len(points)]):
        mv[slots[j]] = points[i]


def _place_region_symmetric(r, layout0, masks, Q, F, mv, T, Tm, rim, areas, mirror):
    """Fill the free default-layout slots of region r: central names by FPS near the midline, left names by
    FPS on the left half (kept away from the mirror images of what is placed), right names as the mirror
    images of their left partners (nearest free vertex)."""
    mask = masks[r]
    slots = [int(s) for s in layout0.region_indices(r)]
    names = layout0.names

    def mirror_into(t, point):
        """The free vertex of slot t's region nearest to `point`, on t's side of the midline if possible."""
        used = set(int(v) for v in mv[mv >= 0])
        c = np.array([v for v in np.flatnonzero(masks[layout0.regions[t]]) if v not in used], dtype=np.int64)
        side = np.sign(Q[c, 0]) == _side(names[t])
        return _nearest_in(Q, c[side] if side.any() else c, point)
    taken = set(int(v) for v in mv[mv >= 0])
    cand_all = np.array([v for v in np.flatnonzero(mask) if v not in taken], dtype=np.int64)
    if r == "mouth":
        # the default layout's mouth markers (lips, chin) lie between the mouth corners, which stay the
        # extreme-x mouth markers
        cl, cr = mv[layout0.index("mouth_corner_L")], mv[layout0.index("mouth_corner_R")]
        if cl >= 0 and cr >= 0:
            inside = (Q[cand_all, 0] < 0.95 * Q[cl, 0]) & (Q[cand_all, 0] > 0.95 * Q[cr, 0])
            if inside.sum() >= len(slots):
                cand_all = cand_all[inside]
    bd_all = _border_distance(Q, F, mask, rim)
    region_ids = np.flatnonzero(mask)
    pos = {int(v): i for i, v in enumerate(region_ids)}
    bd_c = None if bd_all is None else bd_all[[pos[int(v)] for v in cand_all]]
    h = np.sqrt(areas[mask].sum() / len(slots))
    band = 0.25 * h
    fixed = [s for s in slots if mv[s] >= 0]

    def placed_points():
        ids = [int(mv[s]) for s in slots if mv[s] >= 0]
        P = Q[ids] if ids else np.zeros((0, 3))
        return np.concatenate([P, P * mirror])

    def free_cands(sel):
        used = set(int(v) for v in mv[mv >= 0])
        keep = np.array([v not in used for v in cand_all], dtype=bool) & sel
        return cand_all[keep], (None if bd_c is None else bd_c[keep])

    # one side fixed: the other is its mirror image
    for s in slots:
        if _side(names[s]) != 0 and mv[s] < 0:
            t = layout0.index(_partner(names[s]))
            if mv[t] >= 0:
                mv[s] = mirror_into(s, Q[mv[t]] * mirror)
    central = [s for s in slots if _side(names[s]) == 0 and mv[s] < 0]
    if central:
        sel = np.abs(Q[cand_all, 0]) <= band
        if sel.sum() < len(central):
            sel = np.abs(Q[cand_all, 0]) <= np.sort(np.abs(Q[cand_all, 0]))[min(cand_all.size - 1,
                                                                                 4 * len(central))]
        c, b = free_cands(sel)
        pts = _fps(Q, c, len(central), placed_points(), b)
        _match(pts, central, Q, T, Tm, fixed, mv)
    left = [s for s in slots if _side(names[s]) > 0 and mv[s] < 0]
    if left:
        c, b = free_cands(Q[cand_all, 0] > band)
        if c.size < len(left):
            c, b = free_cands(Q[cand_all, 0] > 0)
        pts = _fps(Q, c, len(left), placed_points(), b)
        _match(pts, left, Q, T, Tm, fixed, mv)
        for s in left:
            t = layout0.index(_partner(names[s]))
            mv[t] = mirror_into(t, Q[mv[s]] * mirror)
    # anything left (a region without a usable side): plain FPS and matching
    rest = [s for s in slots if mv[s] < 0]
    if rest:
        c, b = free_cands(np.ones(cand_all.size, dtype=bool))
        pts = _fps(Q, c, len(rest), placed_points(), b)
        _match(pts, rest, Q, T, Tm, fixed, mv)


# ------------------------------------------------------------------------------------------------------
# public
# ------------------------------------------------------------------------------------------------------

def place_markers(V, faces, regions=None, count: int = 90, landmarks=None, frame=None) -> PlacedMarkers:
    """Place a marker layout on a face mesh.

    Parameters
    ----------
    V : (n, 3) vertex positions (any unit); faces : (m, 3) integer triangles.
    regions : per-vertex labels ((n,) ints indexing cgp.REGIONS with negative = none, or (n,) strings with
        "" = none) or a mapping region -> boolean (n,) mask or vertex indices; or "openings" to derive them
        from the eye and mouth openings (regions_from_openings). None derives them from `landmarks` (see the
        module docstring for the rule). Vertices used by no triangle are never chosen.
    count : number of markers. With count=90 and exactly the six default regions the result uses the
        default layout (MarkerLayout.default(): its names, regions, counts, roles and stabilisers); otherwise
        the counts follow region area (at least one per region, equal counts for the two cheeks), the names
        are ``<region>_<k>`` and the roles are assigned geometrically from the marker positions.
    landmarks : optional (68,) vertex indices of the Multi-PIE landmarks (as in the ICT data); they give the
        face frame, the region masks when `regions` is None, and the vertices of the role markers.
    frame : optional (3, 3) rotation whose rows are the subject's left, up and forward directions in the
        mesh's coordinates (default: from landmarks, else the identity, i.e. the library convention).

    Returns
    -------
    PlacedMarkers(vertices (count,) distinct vertex ids, layout MarkerLayout).

    Deterministic; pure numpy; about 0.2-0.3 s for a 10k-vertex face.
    """
    V, F = _check_mesh(V, faces)
    n = V.shape[0]
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise InvalidArgumentError(f"count must be a positive integer, got {count!r}")
    lm = None if landmarks is None else _check_landmarks(landmarks, n)
    if frame is not None:
        Rf = _frame_rotation(frame)
        origin = V[np.unique(F)].mean(0)
    elif lm is not None:
        Rf, origin, _ = _landmark_frame(V, lm)
    else:
        Rf, origin = np.eye(3), V[np.unique(F)].mean(0)
    if isinstance(regions, str) and regions == "openings":
        regions = regions_from_openings(V, F, Rf)
    if regions is None:
        if lm is None:
            raise InvalidArgumentError("place_markers needs regions= (labels, masks or 'openings') or landmarks=")
        regions = regions_from_landmarks(V, F, lm)
    masks = _masks_from_regions(regions, n)
    referenced = np.zeros(n, dtype=bool)
    referenced[F.ravel()] = True
    masks = {r: m & referenced for r, m in masks.items() if (m & referenced).any()}   # only vertices in use
    Q = (V - origin) @ Rf.T
    areas = _vertex_areas(V, F)
    counts = _allocate(masks, areas, int(count))
    loops = _boundary_loops(F, n)
    rim = max(loops, key=len) if loops else None      # the outer rim: the longest boundary loop
    for r, c in counts.items():
        if c > masks[r].sum():
            raise InvalidArgumentError(f"region '{r}' has {int(masks[r].sum())} vertices, fewer than the {c} "
                                       f"markers it needs")
    default = counts == _DEFAULT_COUNTS and int(count) == 90
    if default:
        layout0 = MarkerLayout.default()
        seeds = _role_seeds(Q, F, masks, lm, loops)
        # keep seeds inside their own region and distinct
        used = set()
        for name in list(seeds):
            r = layout0.regions[layout0.index(name)]
            if not masks[r][seeds[name]] or seeds[name] in used:
                del seeds[name]
            else:
                used.add(seeds[name])
        T = _template()
        mv = np.full(len(layout0), -1, dtype=np.int64)
        for name, v in seeds.items():
            mv[layout0.index(name)] = v
        # map the template face onto this one with a 2-D affine fit on the seeded role markers (front view of
        # the face frame); the names of the sampled markers then follow the nearest mapped template markers
        fixed_all = np.flatnonzero(mv >= 0)
        Tm = None
        if fixed_all.size >= 3:
            X = np.c_[T[fixed_all, :2], np.ones(fixed_all.size)]
            Aff, *_ = np.linalg.lstsq(X, Q[mv[fixed_all], :2], rcond=None)
            if np.linalg.matrix_rank(X) == 3:
                Tm = np.c_[T[:, :2], np.ones(T.shape[0])] @ Aff
        # the midline: x = 0 of the face frame, moved to the middle of the seeded left/right pairs
        pairs = [(mv[layout0.index(a)], mv[layout0.index(_partner(a))]) for a in layout0.names
                 if _side(a) > 0 and mv[layout0.index(a)] >= 0 and mv[layout0.index(_partner(a))] >= 0]
        if pairs:
            Q = Q - [np.mean([0.5 * (Q[a, 0] + Q[b, 0]) for a, b in pairs]), 0.0, 0.0]
            if Tm is not None:
                X = np.c_[T[fixed_all, :2], np.ones(fixed_all.size)]
                Aff, *_ = np.linalg.lstsq(X, Q[mv[fixed_all], :2], rcond=None)
                Tm = np.c_[T[:, :2], np.ones(T.shape[0])] @ Aff
        mirror = np.array([-1.0, 1.0, 1.0])
        for r in REGIONS:
            _place_region_symmetric(r, layout0, masks, Q, F, mv, T, Tm, rim, areas, mirror)
        if np.any(mv < 0) or len(np.unique(mv)) != len(mv):
            bad = [layout0.names[i] for i in np.flatnonzero(mv < 0)]
            raise InvalidArgumentError(f"regions: could not place distinct vertices for {bad[:5] or 'all markers'}; "
                                       f"a region is too small or too thin")
        return PlacedMarkers(mv, layout0)
    names, regs, mv = [], [], []
    for r, c in counts.items():
        cand = np.flatnonzero(masks[r])
        bd = _border_distance(Q, F, masks[r], rim)
        pts = _fps(Q, cand, c, np.zeros((0, 3)), bd)
        # order each region's markers top-to-bottom, then by x, so names are stable and readable
        pts = sorted(pts, key=lambda v: (-round(float(Q[v, 1]), 6), float(Q[v, 0])))
        for k, v in enumerate(pts):
            names.append(f"{r}_{k:02d}")
            regs.append(r)
            mv.append(v)
    mv = np.array(mv, dtype=np.int64)
    roles = _generic_roles(Q, mv, names, regs)
    return PlacedMarkers(mv, MarkerLayout(names, regs, roles))
