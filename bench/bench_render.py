"""Benchmark of cgp.render: time per frame of a 10k-vertex face at 640x480, against matplotlib in the same run.

Cases (one line each: median and p99 per frame in ms, frames per second, the peer's median and the ratio):
- Renderer.render, one panel, 90 markers, antialias "fxaa" (the default), "msaa" (4x) and "none";
- render_frames to MP4, original and edited side by side (1280x480) with the frame counter, per frame
  including H.264 encoding (ffmpeg runs in its own process);
- the peer: matplotlib's Poly3DCollection (Agg, 640x480, Lambert-shaded face colours computed in numpy,
  depth-sorted polygons, markers as a scatter) of the same mesh, drawn to an RGB buffer; for the video
  case two such panels piped to the same H.264 writer.
The mesh is a displaced 100x100 grid (10,000 vertices, 19,602 triangles); with ../shared/data present the
ICT face (9,409 vertices) is measured too. Frames are made before the timed loops. The machine is shared:
cgp and the peer are interleaved (frame by frame, or in chunks for the video) so both see the same load.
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


class MatplotlibPeer:
    """The peer: matplotlib Poly3DCollection, `panels` 640x480 panels side by side, optionally piped to
    the same H.264 writer as render_frames. `draw(i)` renders frame i and returns its time in s."""

    def __init__(self, V_seq, F, mk, colors, panels=1, video=False):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt, self.V_seq, self.F, self.mk, self.colors = plt, V_seq, F, mk, colors / 255.0
        self.fig = plt.figure(figsize=(6.4 * panels, 4.8), dpi=100)
        lo, hi = V_seq.min(axis=(0, 1)), V_seq.max(axis=(0, 1))
        self.axes = []
        for k in range(panels):
            ax = self.fig.add_axes([k / panels, 0, 1 / panels, 1], projection="3d")
            ax.set_axis_off()
            ax.view_init(elev=90, azim=-90)         # front view: look down -z, +y up, +x right
            ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(hi - lo)
            self.axes.append(ax)
        self.light = np.array([-0.45, 0.55, 0.70]) / np.linalg.norm([-0.45, 0.55, 0.70])
        self.artists = []
        self.writer = self.tmp = None
        if video:
            import imageio_ffmpeg

            self.tmp = tempfile.TemporaryDirectory()
            self.writer = imageio_ffmpeg.write_frames(
                os.path.join(self.tmp.name, "peer.mp4"), (640 * panels, 480), fps=30, quality=7,
                macro_block_size=1, ffmpeg_log_level="error", output_params=["-preset", "veryfast"])
            self.writer.send(None)
        self.draw(0)                                # warm-up

    def draw(self, i):
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        t0 = time.perf_counter()
        V = self.V_seq[i % len(self.V_seq)]
        tri = V[self.F]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.15 + 0.85 * np.clip(n @ self.light, 0, 1)
        fc = np.c_[np.outer(shade, (0.76, 0.60, 0.50)), np.ones(len(self.F))]
        for art in self.artists:
            art.remove()
        self.artists = []
        for ax in self.axes:
            self.artists.append(ax.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors="none")))
            self.artists.append(ax.scatter(*self.mk[i % len(self.mk)].T, c=self.colors, s=12, depthshade=False))
        self.fig.canvas.draw()
        rgb = np.ascontiguousarray(np.asarray(self.fig.canvas.buffer_rgba())[:, :, :3])
        if self.writer is not None:
            self.writer.send(rgb)
        return time.perf_counter() - t0

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.tmp.cleanup()
        self.plt.close(self.fig)


def bench_single(F, seq, mk, colors, peer_frames):
    """Renderer.render for each anti-aliasing mode, interleaved frame by frame with the peer."""
    modes = ("fxaa", "msaa", "none")
    rs = {m: render.Renderer(F, 640, 480, antialias=m) for m in modes}
    peer = MatplotlibPeer(seq, F, mk, colors)
    times = {m: [] for m in modes}
    peer_times = []
    every = max(1, len(seq) // peer_frames)
    try:
        for r in rs.values():
            r.frame(seq)
            r.render(seq[0], mk[0], colors)          # warm-up (shader compile, buffer allocation)
        for i in range(len(seq)):
            for m, r in rs.items():
                t0 = time.perf_counter()
                r.render(seq[i], mk[i], colors, label="edited")
                times[m].append(time.perf_counter() - t0)
            if i % every == 0:
                peer_times.append(peer.draw(i))
        gl = rs["fxaa"].gl_renderer
    finally:
        for r in rs.values():
            r.close()
        peer.close()
    return {m: stats(t) for m, t in times.items()}, stats(peer_times), gl


def bench_video(F, seq, mk, regions, colors, peer_frames, rounds=3):
    """render_frames to MP4, side by side, in `rounds` chunks alternating with the peer's chunks."""
    edited = seq.copy()
    edited[:, :, 1] *= 1.02
    ts, peer_times = [], []
    chunk = len(seq) // rounds
    peer = MatplotlibPeer(seq, F, mk, colors, panels=2, video=True)
    with tempfile.TemporaryDirectory() as d, render.Renderer(F, 640, 480) as r:
        try:
            for k in range(rounds):
                part = slice(k * chunk, (k + 1) * chunk)
                last = [0.0]

                def progress(i, n):
                    now = time.perf_counter()
                    if i > 1:                         # the first frame also starts ffmpeg
                        ts.append(now - last[0])
                    last[0] = now

                last[0] = time.perf_counter()
                render.render_frames(seq[part], F, mk[part], compare=(edited[part], mk[part]), regions=regions,
                                     out=os.path.join(d, f"cmp{k}.mp4"), renderer=r, progress=progress)
                for i in range(max(1, peer_frames // rounds)):
                    peer_times.append(peer.draw(k * chunk + i))
        finally:
            peer.close()
    return stats(ts), stats(peer_times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per cgp case (default 60)")
    ap.add_argument("--peer-frames", type=int, default=9, help="frames for the matplotlib peer (default 9)")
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
        res, (pm, pp), gl = bench_single(F, seq, mk, colors, args.peer_frames)
        for mode, (med, p99) in res.items():
            print(f"render {name:16s} 640x480 {mode:5s} median {med:6.1f} ms p99 {p99:6.1f} ms "
                  f"{1e3 / med:6.1f} fps | peer matplotlib Poly3DCollection median {pm:7.1f} ms p99 {pp:7.1f} ms"
                  f" | ratio {pm / med:5.1f}x  [{gl}]")
        (med, p99), (pm, pp) = bench_video(F, seq, mk, regions, colors, args.peer_frames)
        print(f"frames {name:16s} 1280x480 side by side, fxaa, mp4: median {med:6.1f} ms p99 {p99:6.1f} ms "
              f"{1e3 / med:6.1f} fps | peer matplotlib 2 panels + same mp4 writer median {pm:7.1f} ms "
              f"p99 {pp:7.1f} ms | ratio {pm / med:5.1f}x")
        sys.stdout.flush()

if __name__ == "__main__":
    main()
