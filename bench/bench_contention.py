"""Latency when the other cores are busy, and the batch kernels against the machine's limits (issue 16).

Part 1, per-frame calls, default threads against threads=1, each under five conditions the benchmark makes
itself: quiet, one busy process (`while True: pass`), one busy process pinned to the last core, two busy
processes, and quiet again (the base of the ratios is the lower of the two quiet threads=1 medians: the first
condition also pays for warming up). Calls: the thin-shell deform of one frame (the ICT face, 9.4k vertices, 90 farthest-point
handles, basis mode, float32, when ../shared/data is present; else the built-in 9.8k-vertex sample face),
the C editor's frame with 3 constraints and the mesh, with the markers alone and through the rig's weights
(built-in sample, 20 edits), GP predict of one frame,
one constraint solve. Every line: median / p99 in ms over many calls, and the ratios the issue asks for
(busy median / quiet threads=1 median <= 1.5, busy p99 / quiet threads=1 median <= 3).

Part 2, batch kernels on the same run: 500-frame batch deform against one OpenBLAS sgemm of the same basis
(numpy float32 matmul), GP predict of 500 frames, the 500-frame apply of bench_pipeline (markers alone, with
the mesh, with 3 constraints) against markers alone + one sgemm over all frames; and the machine's floors
measured here: memory bandwidth (copy of 256 MB; of a basis-sized buffer, the cache-resident case) and sgemm
FLOP/s (2048^3).

The machine is shared: the load average is printed; compare ratios within one run. Env CGP_BENCH_QUICK=1:
fewer repetitions. Usage: .venv/bin/python bench/bench_contention.py [--part 1|2]"""
import argparse
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

import cgp
from cgp import sample

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_deformer import ICT, farthest  # noqa: E402

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
CALLS = 600 if QUICK else 3000
FRAMES = 500


def load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class Busy:
    """`count` busy processes (`while True: pass`), optionally pinned to one core; stopped on exit."""

    def __init__(self, count, pin=None):
        self.count, self.pin, self.procs = count, pin, []

    def __enter__(self):
        for _ in range(self.count):
            p = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            if self.pin is not None:
                os.sched_setaffinity(p.pid, {self.pin})
            self.procs.append(p)
        time.sleep(0.5 if self.count else 0.3)  # let them run (and earlier threads go to sleep)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()


def timed(fn, calls):
    for r in range(min(50, calls)):
        fn(r)
    ts = np.empty(calls)
    for r in range(calls):
        t = time.perf_counter()
        fn(r)
        ts[r] = time.perf_counter() - t
    ts = np.sort(ts) * 1e3
    return float(np.median(ts)), float(ts[min(calls - 1, int(0.99 * calls))])


def timed_pair(fa, fb, calls, gap=0.0, ratios=False):
    """timed() of two calls alternating call by call: (median, p99) in ms of each. gap: seconds slept before
    each timed call (untimed), so that threads still spinning after the other call (OpenBLAS's spin for ~0.1 s
    after each call) do not take the cores from this one. ratios: also paired() of the a/b call ratios."""
    for r in range(min(50, calls)):
        fa(r), fb(r)
    ta, tb = np.empty(calls), np.empty(calls)
    for r in range(calls):
        time.sleep(gap)
        t = time.perf_counter()
        fa(r)
        ta[r] = time.perf_counter() - t
        time.sleep(gap)
        t = time.perf_counter()
        fb(r)
        tb[r] = time.perf_counter() - t
    out = []
    for ts in (ta, tb):
        ts = np.sort(ts) * 1e3
        out.append((float(np.median(ts)), float(ts[min(calls - 1, int(0.99 * calls))])))
    if ratios:
        out.append(paired(ta / tb))
    return out


def paired(r):
    """Median and quartiles of call-by-call ratios (each call against the peer call next to it): a drift of
    the machine's speed over the run (up to 2x from one minute to the next here) moves both calls of a pair
    alike, so it cancels in their ratio but not always in the ratio of two medians."""
    q1, med, q3 = np.percentile(np.asarray(r, float), [25, 50, 75])
    return float(med), float(q1), float(q3)


def fmt_paired(p):
    return f"{p[0]:.2f}x (quartiles {p[1]:.2f}-{p[2]:.2f})"


def deform_setup():
    if ICT.exists():
        V, F = cgp.read_obj(ICT)[:2]
        name = "ICT face"
    else:
        face = sample.face(0)
        V, F = face.vertices, face.faces
        name = "sample face (ICT absent)"
    handles = farthest(V, 90)
    rng = np.random.default_rng(0)
    scale = float(np.ptp(V, axis=0).max())
    H = (V[handles][None] + 0.01 * scale * rng.standard_normal((FRAMES, len(handles), 3))).astype(np.float32)
    return name, V, F, handles, H


def editor_setup():
    seq = sample.sequence(0, frames=FRAMES)
    session = cgp.EditSession(seq)
    wave = 0.8 * np.sin(np.arange(seq.n_markers) * 0.37)[:, None] * np.array([0.4, 1.0, 0.3])
    for f in np.linspace(0, FRAMES - 1, 20).astype(int):
        session.edit(int(f), seq.markers[f] + wave)
    style = session.learn()
    three = [cgp.KeepSpeech(), cgp.MarkerDistance(10, 20, scale=1.1),
             cgp.MarkerPosition(5, seq.markers[0, 5] + [0.0, 0.5, 0.0])]
    return seq, session, style, three


def part1():
    name, V, F, handles, H = deform_setup()
    seq, _, style, three = editor_setup()
    model, gp = style.region_model, style.gp
    X = model.encode(seq.markers)
    U, Vv = gp.predict(X)
    # the C solver and constraint list made once, as the editor holds them (cgp.solve_features makes both per call)
    from cgp.solver import _make_solver, build_c_list
    solver, clist = _make_solver(model, "lm", {}), build_c_list(three, model)
    calls = {}
    for threads in (0, 1):
        d = cgp.ThinShellDeformer(V, F, handles, threads=threads)
        d16 = cgp.ThinShellDeformer(V, F, handles, threads=threads, dtype="float16")  # the lighter alternative
        out = np.empty((len(V), 3), np.float32)
        ed = cgp.Editor(style, (seq.rest_vertices, seq.faces), seq.marker_vertices, threads=threads)
        ed.set_constraints(three)
        ed_plain = cgp.Editor(style, (seq.rest_vertices, seq.faces), seq.marker_vertices, threads=threads)
        ed_rig = cgp.Editor(style, (seq.rest_vertices, seq.faces), seq.marker_vertices, threads=threads)
        ed_rig.set_rig(seq.rig)  # the engine's morph-target face: weights in, edited weights out (issue 15)
        ed_rig_warm = cgp.Editor(style, (seq.rest_vertices, seq.faces), seq.marker_vertices, threads=threads)
        ed_rig_warm.set_rig(seq.rig)
        calls[threads] = {
            f"deform frame ({name}, {len(V)} v)": (lambda r, d=d, out=out: d.deform(H[r % FRAMES], out=out), CALLS),
            "deform frame, float16 basis": (lambda r, d=d16, out=out: d.deform(H[r % FRAMES], out=out), CALLS),
            "C editor frame, 3 constraints + mesh": (lambda r, ed=ed: ed.edit_frame(r % FRAMES, seq.markers[r % FRAMES],
                                                                                  mesh=True), CALLS // 2),
            "C editor frame, markers only": (lambda r, ed=ed_plain: ed.edit_frame(r % FRAMES,
                                                                                 seq.markers[r % FRAMES]), CALLS),
            "C editor frame, rig weights": (lambda r, ed=ed_rig: ed.edit_frame_weights(r % FRAMES,
                                                                                      seq.weights[r % FRAMES]),
                                            CALLS),
            # as an engine plays a take: each frame warm-started from the weights it got for the one before
            "C editor frame, rig weights, warm": (lambda r, ed=ed_rig_warm, last=[None]: last.__setitem__(
                0, ed.edit_frame_weights(r % FRAMES, seq.weights[r % FRAMES],
                                         last[0] if r % FRAMES else None)[0]), CALLS),
        }
    conditions = [("quiet", Busy(0)), ("one busy process", Busy(1)),
                  (f"one busy process pinned to core {os.cpu_count() - 1}", Busy(1, pin=os.cpu_count() - 1)),
                  ("two busy processes", Busy(2)), ("quiet, again", Busy(0))]
    res = {}
    fitted = gp._fitted()  # the C model gp.predict calls, with the thread count as an argument

    def predict_with(threads):
        return lambda r: fitted.predict(X[r % FRAMES][None], threads)

    def solve(r):  # no thread count: the two columns time the same call (what the run's noise alone gives)
        return solver.solve(clist, r % FRAMES, U[r % FRAMES], float(Vv[r % FRAMES]), X[r % FRAMES])

    for cond, busy in conditions:
        with busy:
            lavg = load()
            # default threads and threads=1 alternate call by call: measured one after the other, the second
            # half of a condition ran up to 2x faster than the first on this shared machine (session 7), the
            # same call included
            pairs = {label: (calls[0][label][0], calls[1][label][0], calls[0][label][1]) for label in calls[0]}
            pairs["GP predict of one frame"] = (predict_with(0), predict_with(1), CALLS)
            pairs["one solve, 3 constraints (LM)"] = (solve, solve, CALLS)
            for label, (fa, fb, n) in pairs.items():
                res[(cond, label, 0)], res[(cond, label, 1)] = timed_pair(fa, fb, n)
            print(f"[{cond}] load average at start {lavg}", flush=True)
    labels = list(calls[0]) + ["GP predict of one frame", "one solve, 3 constraints (LM)"]
    print(f"\nPer-frame calls, median / p99 ms ({CALLS} calls; Python call overhead included), load now {load()}")
    print(f"{'call':40s} {'condition':34s} {'default threads':>18s} {'threads=1':>18s}  "
          f"busy/quiet1 median  p99/quiet1-median  default/threads=1 (same condition) median  p99")
    for label in labels:
        # the base: the lower of the two quiet threads=1 medians (the first condition also pays for warming up)
        q1 = min(res[("quiet", label, 1)][0], res[("quiet, again", label, 1)][0])
        for cond, _ in conditions:
            a, b = res[(cond, label, 0)], res[(cond, label, 1)]
            print(f"{label:40s} {cond:34s} {a[0]:7.3f} / {a[1]:7.3f}  {b[0]:7.3f} / {b[1]:7.3f}  "
                  f"{a[0] / q1:8.2f}x            {a[1] / q1:8.2f}x            {a[0] / b[0]:8.2f}x  {a[1] / b[1]:6.2f}x")


def floors(nbytes_basis):
    big = np.ones(256 * 2**20 // 4, np.float32)
    dst = np.empty_like(big)
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        np.copyto(dst, big)
        ts.append(time.perf_counter() - t)
    dram = 2 * big.nbytes / min(ts)
    small = np.ones(max(nbytes_basis // 4, 1), np.float32)
    sdst = np.empty_like(small)
    ts = []
    for _ in range(200):
        t = time.perf_counter()
        np.copyto(sdst, small)
        ts.append(time.perf_counter() - t)
    cache = 2 * small.nbytes / float(np.median(ts))
    A = np.random.default_rng(1).standard_normal((2048, 2048)).astype(np.float32)
    A @ A
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        A @ A
        ts.append(time.perf_counter() - t)
    flops = 2 * 2048**3 / min(ts)
    return dram, cache, flops


def part2():
    name, V, F, handles, H = deform_setup()
    print(f"\nBatch kernels, quiet machine (load average {load()}), {FRAMES} frames, {name}")
    d = cgp.ThinShellDeformer(V, F, handles)
    W = d.basis.astype(np.float32)  # n x h
    n, h = W.shape
    rest = V[handles].astype(np.float32)
    D = np.ascontiguousarray((H - rest[None]).transpose(1, 0, 2).reshape(h, 3 * FRAMES))  # h x 3F
    seq32 = np.empty((FRAMES, n, 3), np.float32)
    dram, cache, flops = floors(W.nbytes)
    reps = 7 if QUICK else 21
    from threadpoolctl import threadpool_limits
    G = np.empty((n, 3 * FRAMES), np.float32)
    # batch and sgemm alternate call by call, so that both see the same minutes of this shared machine; then
    # both on one thread (OpenBLAS limited by threadpoolctl): kernel efficiency apart from the threading split
    (t_batch, t_gemm, r_gemm) = timed_pair(lambda r: d.deform_sequence(H, out=seq32, dtype="float32"),
                                           lambda r: W @ D, reps, gap=0.2, ratios=True)
    # and against numpy's out= path, which allocates nothing either (the peer above pays its output's page faults)
    (t_batch_k, t_gemm_kept, r_kept) = timed_pair(lambda r: d.deform_sequence(H, out=seq32, dtype="float32"),
                                                  lambda r: np.matmul(W, D, out=G), reps, gap=0.2, ratios=True)
    with threadpool_limits(1, "blas"):
        (t_batch1, t_gemm1) = timed_pair(lambda r: d.deform_sequence(H, out=seq32, dtype="float32", threads=1),
                                         lambda r: W @ D, reps, gap=0.2)
        # and their CPU time (thread_time: the calling thread's alone, so threads of OpenBLAS still spinning
        # after an earlier call do not count): on a loaded machine the wall time of one thread includes the
        # minutes it waited for a core, its CPU time does not (cache sharing still counts)
        cpu = {"batch": [], "sgemm": []}
        for _ in range(reps):
            for k, fn in (("batch", lambda: d.deform_sequence(H, out=seq32, dtype="float32", threads=1)),
                          ("sgemm", lambda: W @ D)):
                c = time.thread_time()
                fn()
                cpu[k].append(1e3 * (time.thread_time() - c))
        c_batch1, c_gemm1 = (float(np.median(cpu[k])) for k in ("batch", "sgemm"))
    gemm_floor = 2.0 * n * h * 3 * FRAMES / flops * 1e3
    gemv_floor = W.nbytes / cache * 1e3
    print(f"  machine floors: memory copy {dram / 1e9:.1f} GB/s (256 MB), {cache / 1e9:.1f} GB/s "
          f"(basis-sized {W.nbytes / 2**20:.1f} MB, cache-resident), sgemm {flops / 1e9:.1f} GFLOP/s (2048^3)")
    print(f"  500-frame batch deform f32 (out= kept): median {t_batch[0]:.2f} ms ({1e3 * t_batch[0] / FRAMES:.1f} "
          f"us/frame), p99 {t_batch[1]:.2f} | one sgemm W({n}x{h}) @ D({h}x{3 * FRAMES}) {t_gemm[0]:.2f} ms, p99 "
          f"{t_gemm[1]:.2f} (alternating with the batch) | ratio {t_batch[0] / t_gemm[0]:.2f}x, call by call "
          f"{fmt_paired(r_gemm)} (target <= 1.0) | against np.matmul(out=) alternating: batch {t_batch_k[0]:.2f}, "
          f"sgemm {t_gemm_kept[0]:.2f} ms, ratio {t_batch_k[0] / t_gemm_kept[0]:.2f}x, call by call "
          f"{fmt_paired(r_kept)} | FLOP floor {gemm_floor:.2f} ms "
          f"({t_batch[0] / gemm_floor:.1f}x above)")
    print(f"    one thread each (threads=1, OpenBLAS 1 thread): batch {t_batch1[0]:.2f} ms, sgemm {t_gemm1[0]:.2f} ms, "
          f"ratio {t_batch1[0] / t_gemm1[0]:.2f}x; the batch's 2-thread speed-up {t_batch1[0] / t_batch[0]:.2f}x, "
          f"the sgemm's {t_gemm1[0] / t_gemm[0]:.2f}x; CPU time on one thread: batch {c_batch1:.2f} ms, sgemm "
          f"{c_gemm1:.2f} ms, ratio {c_batch1 / c_gemm1:.2f}x")
    f1 = timed(lambda r: d.deform(H[r % FRAMES], out=seq32[0]), 2000)
    print(f"  one frame (GEMV of the basis): median {f1[0]:.3f} ms; bandwidth floor (basis bytes / "
          f"cache-resident copy rate) {gemv_floor:.3f} ms ({f1[0] / gemv_floor:.1f}x above)")

    seq, session, style, three = editor_setup()
    X = style.region_model.encode(seq.markers)
    # 0.1 ms a call: 201 calls each, alternating, so that both see the same minutes
    gp = style.gp
    # after the learn's last BLAS call, OpenBLAS's threads spin ~0.1 s on the other core: the GP's own team
    # (batches of this size, session 8) then measures slower and its policy runs the batch alone, as it should
    # beside a busy core; this line is the quiet machine's
    time.sleep(0.3)
    t_gp, t_gp1 = timed_pair(lambda r: gp.predict(X),
                             lambda r: (setattr(gp, "threads", 1), gp.predict(X), setattr(gp, "threads", 0)), 201)
    print(f"  GP predict of 500 frames: median {t_gp[0]:.3f} ms, p99 {t_gp[1]:.3f} (threads=1 {t_gp1[0]:.3f} / "
          f"{t_gp1[1]:.3f} ms; target <= 0.1 ms)")
    # its floor: the multiply-adds of Eq. 2's exponents (n x d_in), Eq. 3's mean (n x d_out) and the forward
    # substitution (n^2 / 2) per frame, at one core's float64 GEMM rate measured here (exp not counted)
    n_tr, d_in, d_out = style.gp.n_train, X.shape[1], style.gp.predict(X[:1])[0].shape[1]
    gp_flops = 2.0 * FRAMES * n_tr * (d_in + d_out + n_tr / 2)
    A64 = np.random.default_rng(2).standard_normal((1024, 1024))
    with threadpool_limits(1, "blas"):
        A64 @ A64
        dg = timed(lambda r: A64 @ A64, 5)[0]
    dgemm1 = 2 * 1024**3 / (dg * 1e-3)
    print(f"    floor: {gp_flops / 1e6:.2f} MFLOP (N = {n_tr}, D = {d_in}, D' = {d_out}) at one core's dgemm "
          f"{dgemm1 / 1e9:.1f} GFLOP/s (1024^3) = {gp_flops / dgemm1 * 1e3:.3f} ms; threads=1 is "
          f"{t_gp1[0] / (gp_flops / dgemm1 * 1e3):.2f}x the floor")

    session.apply()
    face_basis = None
    ds = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
    face_basis = ds.basis.astype(np.float32)
    Dall = np.ones((face_basis.shape[1], 3 * FRAMES), np.float32)
    reps = 5 if QUICK else 15
    markers_out = session.apply().markers
    # EditSession.apply on this rig take = the C editor's weights path (the markers edit, then the rig weights
    # solved from the edited markers as cgp_rig_solve_sequence does: warm starts within chunks, rig.c) + the
    # meshes (one batch deform of the edited markers); the pieces timed apart, interleaved with the whole, so
    # that the ratios come from one stretch of the run
    pieces = {
        # the markers alone with the apply's own settings (the style's guard flag, on; the key frames kept),
        # the peer; and with the guard off, as bench_pipeline's row from before issue 14 made the guard
        # the default everywhere
        "mark": lambda r: style._apply_features(seq, [], guard=None, threads=None, retarget=None,
                                                mesh_fn=lambda m: None, key_frames=True),
        "mark_noguard": lambda r: style._apply_features(seq, [], guard=False, threads=None, retarget=None,
                                                        mesh_fn=lambda m: None),
        "nomesh": lambda r: style._apply_features(seq, [], guard=None, threads=None, mesh_fn=lambda m: None,
                                                  key_frames=True, space=None),
        "meshonly": lambda r: session.mesh_of(markers_out),
        # the peer's sgemm into one array kept across calls, timed between the meshes and the whole apply so
        # that the call-by-call ratios below pair neighbours
        "sg_out": lambda r: np.matmul(face_basis, Dall, out=sg_out),
        "mesh": lambda r: session.apply(),
        "three": lambda r: session.apply(three),
        "sg": lambda r: face_basis @ Dall,
        # the weights path's own pieces (the C editor alone, no Python around it): the markers edit of the rig's
        # markers, and the whole weights path (forward rig, the edit, each frame's inverse rig solve)
        "ed_mark": lambda r: ed_w.edit_sequence(rig_markers),
        "ed_w": lambda r: ed_w.edit_weights(seq.weights),
    }
    sg_out = np.empty((face_basis.shape[0], Dall.shape[1]), np.float32)
    ed_w = cgp.Editor(style, (seq.rest_vertices, seq.faces), seq.marker_vertices)
    try:
        ed_w.set_rig(seq.rig)
        rig_markers = seq.rig.markers(seq.weights)
    except AttributeError:  # a peer build without the editor's weights path
        del pieces["ed_mark"], pieces["ed_w"]
    try:
        pieces["nomesh"](0)
    except TypeError:  # a peer build older than the weights path of sessions (no `space`): the whole apply only
        del pieces["nomesh"]
    samples = {k: [] for k in pieces}
    for k, fn in pieces.items():
        fn(0)
    for _ in range(reps):
        for k, fn in pieces.items():
            # 0.2 s before each: the sgemm peers leave OpenBLAS's threads spinning for ~0.1 s after them, which
            # took the cores from the piece timed next (the meshes measured 0.95-1.38x the sgemm interleaved
            # without the gap, 1.00x with it: session 8)
            time.sleep(0.2)
            t = time.perf_counter()
            fn(0)
            samples[k].append(1e3 * (time.perf_counter() - t))
    med = {k: float(np.median(v)) for k, v in samples.items()}
    sa = {k: np.asarray(v) for k, v in samples.items()}
    pair_apply = paired(sa["mesh"] / (sa["mark"] + sa["sg_out"]))
    pair_mesh = paired(sa["meshonly"] / sa["sg_out"])
    pair_three = paired(100 * (sa["three"] / sa["mesh"] - 1))
    peer = med["mark"] + med["sg"]
    print(f"  apply 500 frames (sample, {len(seq.rest_vertices)} v; medians of {reps}, interleaved): markers alone "
          f"{med['mark']:.1f} ms (the apply's settings: guard on, key frames kept; guard off "
          f"{med['mark_noguard']:.1f}), with mesh {med['mesh']:.1f} ms, 3 constraints + mesh {med['three']:.1f} ms | "
          f"one sgemm of the basis over all frames {med['sg']:.1f} ms")
    print(f"    mesh / (markers + sgemm) = {med['mesh'] / peer:.2f}x (target <= 1.2); 3 constraints add "
          f"{100 * (med['three'] / med['mesh'] - 1):.0f}% (target <= 30%); with the sgemm writing into a kept array "
          f"({med['sg_out']:.1f} ms, as the session now does with meshes nobody holds): "
          f"{med['mesh'] / (med['mark'] + med['sg_out']):.2f}x")
    if "nomesh" in med:
        print(f"    where the mesh apply goes: the edit of this rig take without the mesh (markers + rig weights) "
              f"{med['nomesh']:.1f} ms (markers alone {med['mark']:.1f}: the rig weights {med['nomesh'] - med['mark']:.1f}), "
              f"the meshes {med['meshonly']:.1f} ms = {med['meshonly'] / med['sg']:.2f}x the sgemm; "
              f"mesh apply / (its edit without the mesh + sgemm) = {med['mesh'] / (med['nomesh'] + med['sg']):.2f}x")
    if "ed_w" in med:
        print(f"    the C editor's weights path alone (cgp.Editor, default threads): edit_weights {med['ed_w']:.1f} ms "
              f"= edit_sequence of the rig's markers {med['ed_mark']:.1f} + forward rig and inverse solves "
              f"{med['ed_w'] - med['ed_mark']:.1f} ({1e3 * (med['ed_w'] - med['ed_mark']) / FRAMES:.1f} us/frame)")
    if "ed_w" in med:
        # CPU time on one thread: what the weights path costs the machine, little moved by the other processes'
        # load (wall-clock medians above are); alternating the two calls, medians of 15. thread_time, not
        # process_time: the latter also counted OpenBLAS's threads spinning after the sgemm timed before
        # (15.8 us a frame for the rig part in session 8's runs, 8 us on the calling thread)
        cpu = {"ed_w": [], "ed_mark": []}
        for _ in range(15):
            for k, fn in (("ed_w", lambda: ed_w.edit_weights(seq.weights, threads=1)),
                          ("ed_mark", lambda: ed_w.edit_sequence(rig_markers, threads=1))):
                t = time.thread_time()
                fn()
                cpu[k].append(1e6 * (time.thread_time() - t) / FRAMES)
        cw, cm = (float(np.median(cpu[k])) for k in ("ed_w", "ed_mark"))
        print(f"    threads=1 CPU time per frame: edit_weights {cw:.1f} us = the markers edit {cm:.1f} + forward rig "
              f"and inverse solve {cw - cm:.1f} us")
    # the peer's sgemm writing into a kept array, as the session's meshes are: after the 0.2 s gaps the allocating
    # sgemm pays its 59 MB of first-touch page faults each call (24-91 ms measured), which no longer says
    # anything about the kernels
    kept = med["mark"] + med["sg_out"]
    print(f"  RATIOS (with mesh, medians of this run): against the issue's peer, markers alone + one sgemm into a "
          f"kept array {med['mesh'] / kept:.2f}x (target <= 1.2; with the guard-off markers "
          f"{med['mesh'] / (med['mark_noguard'] + med['sg_out']):.2f}x; the sgemm allocating its output "
          f"{med['mesh'] / peer:.2f}x)"
          + (f"; against this rig take's own edit without the mesh (markers + rig weights) + that sgemm "
             f"{med['mesh'] / (med['nomesh'] + med['sg_out']):.2f}x; the meshes alone / that sgemm "
             f"{med['meshonly'] / med['sg_out']:.2f}x (target <= 1.0); 3 constraints add "
             f"{100 * (med['three'] / med['mesh'] - 1):.0f}% (target <= 30%)" if "nomesh" in med else ""))
    print(f"  RATIOS call by call (each piece against its neighbours of the same round, medians of {reps} rounds): "
          f"apply / (markers alone + sgemm into a kept array) {fmt_paired(pair_apply)} (target <= 1.2); the "
          f"meshes alone / that sgemm {fmt_paired(pair_mesh)}; 3 constraints add {pair_three[0]:.0f}% (quartiles "
          f"{pair_three[1]:.0f}-{pair_three[2]:.0f}%; target <= 30%)")
    print(f"  load average at end {load()}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("1", "2", "all"), default="all")
    a = ap.parse_args()
    print(f"bench_contention: {os.cpu_count()} cores, load average {load()}, libcgp {cgp.__version__}")
    if a.part in ("1", "all"):
        part1()
    if a.part in ("2", "all"):
        part2()


if __name__ == "__main__":
    main()
