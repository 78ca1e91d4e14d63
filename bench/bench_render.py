"""Benchmark of cgp.render: time per frame of a 10k-vertex face at 640x480, against matplotlib in the same run.

Cases (one line each: median and p99 per frame in ms, frames per second, the peer's median and the ratio):
- Renderer.render, one panel, 90 markers, MSAA 4x (the default) and MSAA off;
- render_frames to MP4, original and edited side by side (1280x480) with the frame counter, per frame
  including H.264 encoding (ffmpeg runs in its own process);
- the peer: matplotlib's Poly3DCollection (Agg, 640x480, Lambert-shaded face colours computed in numpy,
  depth-sorted polygons, markers as a scatter) of the same mesh, drawn to an RGB buffer.
The mesh is a displaced 100x100 grid (10,000 vertices, 19,602 triangles); with ../shared/data present the
ICT face (9,409 vertices) is measured too. Frames are made before the timed loops.
Usage: python bench/bench_render.py [--frames N]
"""
import argparse
import os
import pathlib
import sys
import tempfile
import time

import numpy as np

import cgp.render as render

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = pathlib.Path(os.environ.get("CGP_SHARED_DATA", REPO.parent / "shared" / "data"))


def dome(k=100):
    x, y = np.meshgrid(np.linspace(-1, 1, k), np.linspace(-1, 1, k))
    z = 0.6 * np.exp(-1.5 * (x**2 + y**2)) + 0.15 * np.exp(-30 * (x**2 + (y + 0.1) ** 2))
    V = np.c_[x.ravel(), y.ravel(), z.ravel()]
    i = np.arange(k - 1)
    a = (i[:, None] * k + i[None, :]).ravel()
    return V, np.r_[np.c_[a, a + 1, a + k + 1], np.c_[a, a + k + 1, a + k]].astype(np.int32)


def animate(V, frames, scale):
    """A moving bump (an 'edit') on the lower half: (frames, n, 3), made before timing."""
    t = np.sin(np.linspace(0, 2 * np.pi, frames))[:, None]
    c = V.mean(axis=0)
    r2 = ((V[:, 0] - c[0]) ** 2 + (V[:, 1] - c[1] + 0.3 * scale) ** 2) / (0.1 * scale**2)
    out = np.repeat(V[None], frames, axis=0)
    out[:, :, 2] += 0.08 * scale * t * np.exp(-r2)[None]
    return out


def stats(ts):
    ts = np.asarray(ts) * 1e3
    return float(np.median(ts)), float(np.percentile(ts, 99))


def bench_renderer(F, seq, mk, colors, samples):
    with render.Renderer(F, 640, 480, samples=samples) as r:
        r.frame(seq)
        r.render(seq[0], mk[0], colors)        # warm-up (shader compile, buffer allocation)
        ts = []
        for i in range(len(seq)):
            t0 = time.perf_counter()
            r.render(seq[i], mk[i], colors, label="edited")
            ts.append(time.perf_counter() - t0)
        return stats(ts), r.gl_renderer


def bench_frames_mp4(F, seq, mk, regions):
    edited = seq.copy()
    edited[:, :, 1] *= 1.02
    with tempfile.TemporaryDirectory() as d, render.Renderer(F, 640, 480) as r:
        out = os.path.join(d, "cmp.mp4")
        ts = []
        last = [time.perf_counter()]

        def progress(i, n):
            now = time.perf_counter()
            ts.append(now - last[0])
            last[0] = now

        t0 = time.perf_counter()
        last[0] = t0
        render.render_frames(seq, F, mk, compare=(edited, mk), regions=regions, out=out, renderer=r,
                             progress=progress)
        total = time.perf_counter() - t0
        return stats(ts[1:]), len(seq) / total     # the first frame includes starting ffmpeg


def bench_matplotlib(V_seq, F, mk, colors, frames):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(6.4, 4.8), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1], projection="3d")
    ax.set_axis_off()
    ax.view_init(elev=90, azim=-90)             # front view: look down -z, +y up, +x right
    lo, hi = V_seq.min(axis=(0, 1)), V_seq.max(axis=(0, 1))
    ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    light = np.array([-0.45, 0.55, 0.70]); light /= np.linalg.norm(light)
    ts = []
    coll = scat = None
    for i in range(frames + 1):
        t0 = time.perf_counter()
        V = V_seq[i % len(V_seq)]
        tri = V[F]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.15 + 0.85 * np.clip(n @ light, 0, 1)
        fc = np.c_[np.outer(shade, (0.76, 0.60, 0.50)), np.ones(len(F))]
        if coll is not None:
            coll.remove(); scat.remove()
        coll = Poly3DCollection(tri, facecolors=fc, edgecolors="none")
        ax.add_collection3d(coll)
        scat = ax.scatter(*mk[i % len(mk)].T, c=colors / 255.0, s=12, depthshade=False)
        fig.canvas.draw()
        np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
        if i:                                      # the first frame is a warm-up
            ts.append(time.perf_counter() - t0)
    plt.close(fig)
    return stats(ts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per cgp case (default 60)")
    ap.add_argument("--peer-frames", type=int, default=5, help="frames for the matplotlib peer (default 5)")
    args = ap.parse_args()

    meshes = [("grid 10000 v", *dome())]
    obj = SHARED / "ict" / "blendshapes.npz"
    if obj.is_file():
        d = np.load(obj)
        meshes.append(("ICT face 9409 v", d["neutral"].astype(np.float64), d["faces"]))
    else:
        print(f"# {obj} not found: ICT case skipped", file=sys.stderr)
    for name, V, F in meshes:
        scale = float(np.ptp(V[:, 1]) / 2)
        seq = animate(V, args.frames, scale)
        rng = np.random.default_rng(0)
        mi = rng.choice(len(V), 90, replace=False)
        mk = np.ascontiguousarray(seq[:, mi])
        regions = np.arange(90) % 6
        colors = render.region_colors(regions)
        peer_med, peer_p99 = bench_matplotlib(seq, F, mk, colors, args.peer_frames)
        peer = f"peer matplotlib Poly3DCollection median {peer_med:8.1f} ms p99 {peer_p99:8.1f} ms"
        for samples in (4, 0):
            (med, p99), gl = bench_renderer(F, seq, mk, colors, samples)
            print(f"render {name:16s} 640x480 msaa {samples}x  median {med:6.1f} ms p99 {p99:6.1f} ms "
                  f"{1e3 / med:6.1f} fps | {peer} | ratio {peer_med / med:6.1f}x  [{gl}]")
        (med, p99), fps = bench_frames_mp4(F, seq, mk, regions)
        print(f"frames {name:16s} 1280x480 side-by-side mp4  median {med:6.1f} ms p99 {p99:6.1f} ms "
              f"{1e3 / med:6.1f} fps (overall {fps:5.1f} fps incl. start-up) | {peer} | "
              f"ratio {peer_med / med:6.1f}x (peer draws one panel, no video)")


if __name__ == "__main__":
    main()
