"""Deformer benchmark from Python: cgp.ThinShellDeformer against scipy (splu per-frame solves) and a numpy
float32 basis product, measured in the same run. One line per case: median, p99, the peer's median, ratio.

Cases: ~2.5k vertices (grid), 9.4k (the real ICT face when ../shared/data is present, else a 97x97 grid) and
40k (grid), 90 farthest-point handles, 500-frame batches. Env CGP_BENCH_QUICK=1: fewer repetitions.
scikit-sparse has no wheel for this platform, so scipy's SuperLU is the sparse peer."""
import os
import pathlib
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import cgp

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
REPS = 60 if QUICK else 300
FRAMES = 500
HERE = pathlib.Path(__file__).resolve().parent
ICT = pathlib.Path(os.environ.get("CGP_SHARED_DATA", HERE.parent.parent / "shared" / "data")) / "ict" / "neutral.obj"


def grid(nx, ny):
    x, y = np.meshgrid(np.linspace(0, 15, nx), np.linspace(0, 15, ny))
    V = np.stack([x.ravel(), y.ravel(), 2 * np.sin(0.2 * x.ravel()) * np.cos(0.13 * y.ravel())], 1)
    F = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            b, c, d = a + 1, a + nx, a + nx + 1
            F += [(a, b, d), (a, d, c)] if (i + j) % 2 else [(a, b, c), (b, d, c)]
    return V, np.array(F, dtype=np.int64)


def farthest(V, k):
    chosen = [0]
    dist = np.linalg.norm(V - V[0], axis=1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(V - V[chosen[-1]], axis=1))
    return np.array(chosen, dtype=np.int64)


def system(V, F, handles):
    """The same energy, assembled with scipy (peer set-up)."""
    n = len(V)
    rows, cols, vals = [], [], []
    for c in range(3):
        i, j, k = F[:, c], F[:, (c + 1) % 3], F[:, (c + 2) % 3]
        u, w = V[j] - V[i], V[k] - V[i]
        cot = np.einsum("ij,ij->i", u, w) / np.linalg.norm(np.cross(u, w), axis=1)
        rows += [j, k]
        cols += [k, j]
        vals += [0.5 * cot, 0.5 * cot]
    Wc = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    L = Wc - sp.diags(np.asarray(Wc.sum(axis=1)).ravel())
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    M = np.zeros(n)
    for c in range(3):
        np.add.at(M, F[:, c], area / 3)
    A = (-L + L @ sp.diags(1 / M) @ L).tocsc()
    free = np.setdiff1d(np.arange(n), handles)
    return A[free][:, free].tocsc(), A[free][:, handles].tocsr(), free


def stats(t):
    t = np.sort(np.asarray(t) * 1e6)
    return np.median(t), t[min(len(t) - 1, int(round(0.99 * (len(t) - 1))))]


def timeit(fn, reps):
    time.sleep(0.3)  # let the previous measurement's BLAS / OpenMP threads stop spinning
    for _ in range(5):
        fn(0)
    t = []
    for r in range(reps):
        t0 = time.perf_counter()
        fn(r)
        t.append(time.perf_counter() - t0)
    return stats(t)


def line(label, ours, peer_label, peer):
    print(f"{label:<34} median {ours[0]:9.1f} us  p99 {ours[1]:9.1f} us | {peer_label:<26} median "
          f"{peer[0]:9.1f} us  ratio {ours[0] / peer[0]:.2f}")


def run(name, V, F):
    n = len(V)
    handles = farthest(V, 90)
    rng = np.random.default_rng(0)
    H = V[handles] + 0.3 * np.sin(0.05 * np.arange(FRAMES)[:, None, None] + rng.random((1, 90, 3)) * 6)
    print(f"\n== {name}: {n} vertices, {len(F)} triangles, 90 handles, {FRAMES}-frame batches")

    t0 = time.perf_counter()
    db = cgp.ThinShellDeformer(V, F, handles)  # auto: basis, float32
    t_setup = time.perf_counter() - t0
    info = db.info
    t0 = time.perf_counter()
    Aff, Afc, free = system(V, F, handles)
    t_asm = time.perf_counter() - t0
    t0 = time.perf_counter()
    lu = spla.splu(Aff)  # COLAMD ordering (the default)
    t_lu = time.perf_counter() - t0
    print(f"setup cgp basis f32  {t_setup * 1e3:8.1f} ms (laplacian {info['laplacian_seconds'] * 1e3:.1f}, factor "
          f"{info['factor_seconds'] * 1e3:.1f}, basis {info['basis_seconds'] * 1e3:.1f} ms), holds "
          f"{info['total_bytes'] / 1e6:.1f} MB | scipy assemble {t_asm * 1e3:.1f} ms + splu {t_lu * 1e3:.1f} ms, "
          f"LU nnz {lu.L.nnz + lu.U.nnz} ({(lu.L.nnz + lu.U.nnz) * 12 / 1e6:.1f} MB)")
    t0 = time.perf_counter()
    ds = cgp.ThinShellDeformer(V, F, handles, mode="solve")
    t_ss = time.perf_counter() - t0
    print(f"setup cgp solve      {t_ss * 1e3:8.1f} ms (factor {ds.info['factor_seconds'] * 1e3:.1f} ms, "
          f"supernodal={ds.info['supernodal']}, factor {ds.info['factor_bytes'] / 1e6:.1f} MB)")

    Vh = V[handles]
    out64 = np.empty((n, 3))
    out32 = np.empty((n, 3), np.float32)

    def scipy_frame(r):
        dc = H[r % FRAMES] - Vh
        x = lu.solve(-(Afc @ dc))
        out64[free] = V[free] + x
        out64[handles] = H[r % FRAMES]

    peer_solve = timeit(scipy_frame, max(REPS // 5, 20))
    line("cgp solve frame (CHOLMOD)", timeit(lambda r: ds.deform(H[r % FRAMES], out=out64), max(REPS // 5, 20)),
         "scipy splu solve", peer_solve)

    W32 = db.basis
    V32 = V.astype(np.float32)
    H32 = H.astype(np.float32)
    buf = np.empty((n, 3), np.float32)

    def numpy_frame(r):
        np.matmul(W32, H32[r % FRAMES] - Vh.astype(np.float32), out=buf)
        np.add(buf, V32, out=out32)

    peer_basis = timeit(numpy_frame, REPS)
    line("cgp basis f32 frame, f64 out", timeit(lambda r: db.deform(H[r % FRAMES], out=out64), REPS),
         "numpy f32 W @ D", peer_basis)
    line("cgp basis f32 frame, f32 out", timeit(lambda r: db.deform(H32[r % FRAMES], out=out32), REPS),
         "numpy f32 W @ D", peer_basis)

    seq64 = np.empty((FRAMES, n, 3))
    seq32 = np.empty((FRAMES, n, 3), np.float32)
    D_all = np.ascontiguousarray((H32 - Vh.astype(np.float32)).transpose(1, 0, 2).reshape(90, 3 * FRAMES))
    gemm_out = np.empty((n, 3 * FRAMES), np.float32)
    reps_b = 3 if QUICK else 7
    peer_b = timeit(lambda r: np.matmul(W32, D_all, out=gemm_out), reps_b)
    peer_b = (peer_b[0] / FRAMES, peer_b[1] / FRAMES)
    for label, fn in (("cgp batch f64 out", lambda r: db.deform_sequence(H, out=seq64)),
                      ("cgp batch f32 out", lambda r: db.deform_sequence(H32, out=seq32))):
        s = timeit(fn, reps_b)
        line(label + " (per frame)", (s[0] / FRAMES, s[1] / FRAMES), "numpy 1 GEMM (no +V)", peer_b)


def main():
    run("grid 50x50", *grid(50, 50))
    if ICT.exists():
        run("ICT face", *cgp.read_obj(ICT))
    else:
        run("grid 97x97 (ICT face absent)", *grid(97, 97))
    run("grid 200x200", *grid(200, 200))


if __name__ == "__main__":
    main()
