"""What watching costs (issue 14): each progress producer timed with a no-op progress callback against the same
call without one, interleaved in the same run (the peer), on the built-in sample. One line per case: median and
p99 with the callback, the peer's median and p99, the ratio of medians. The blocks of 256 frames change no result
(tests/python/test_progress.py); this shows what they cost in time. Env CGP_BENCH_QUICK=1: fewer repetitions."""
import os
import time

import numpy as np

import cgp
from cgp import sample

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
REPS = 7 if QUICK else 25


def stats(ts):
    ts = np.sort(np.asarray(ts)) * 1e3
    return float(np.median(ts)), float(np.percentile(ts, 99))


def case(name, fn):
    watched, plain = [], []
    noop = lambda fraction: None  # noqa: E731
    fn(None)  # warm-up
    for _ in range(REPS):  # interleaved: the machine's load hits both alike
        t0 = time.perf_counter()
        fn(noop)
        t1 = time.perf_counter()
        fn(None)
        t2 = time.perf_counter()
        watched.append(t1 - t0)
        plain.append(t2 - t1)
    (wm, wp), (pm, pp) = stats(watched), stats(plain)
    print(f"{name:34s} with callback median {wm:8.2f} ms p99 {wp:8.2f} ms | "
          f"none median {pm:8.2f} ms p99 {pp:8.2f} ms | ratio {wm / pm:5.3f}")


def main():
    print(f"load average: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}; {REPS} interleaved repetitions")
    seq = sample.sequence(0, frames=120)
    s = cgp.EditSession(seq)
    wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
    for f in range(0, 120, 20):
        s.edit(f, seq.markers[f] + wave)
    style = s.learn(max_iter=60)
    long = np.concatenate([seq.markers] * 20)  # 2400 frames
    d = s.marker_deformer
    case("deform_sequence (2400 frames)", lambda p: d.deform_sequence(long, dtype="float32", progress=p))
    X = style.region_model.encode(long)
    case("solve_sequence (2400 frames)",
         lambda p: cgp.solve_sequence(style.gp, style.region_model, X, [cgp.KeepSpeech()], progress=p))
    case("RegionModel.fit (120 frames)", lambda p: cgp.RegionModel.fit(seq.markers, seq.layout, progress=p))
    S, T = style.region_model.encode(seq.markers[::20]), style.region_model.encode(seq.markers[::20] + wave)
    case("GaussianProcess.fit (6 pairs)", lambda p: cgp.GaussianProcess().fit(S, T, max_iter=60, progress=p))


if __name__ == "__main__":
    main()
