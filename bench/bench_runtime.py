"""The engine runtime (libcgp_runtime) against the full library (libcgp) per frame, in one run.

bench_runtime and bench_runtime_full are the same source (bench/bench_runtime.c) linked against each
library. The full one makes the style (90 markers) and the face of a 10k-vertex sheet; then both binaries
run alternately, ROUNDS times each, every run timing FRAMES frames of cgp_editor_edit_frame per case
(markers, 3 constraints, the weights path, 3 constraints + float32 mesh, the mesh alone). Printed: median and p99 per
case and binary, and the runtime / full ratio of the medians, with the load average.

The full library's process links OpenBLAS (pthread build), whose worker threads, started when it loads, spin
(sched_yield) for ~0.1 s before they sleep: the first ~0.1 s of every run, that is most of a run's timed frames,
with the other core busy. On the quiet 2-core machine that made the full library's editor frame 20-35% slower
than the runtime's, though it runs fewer instructions (callgrind: 788 M against 836 M for the five cases). The
full binary therefore runs as an engine is told to run it (README, Threads: OPENBLAS_NUM_THREADS=1), and once
more with OpenBLAS's default threads, printed apart ("full, OpenBLAS default") to show that cost.

    python bench/bench_runtime.py [--build build-bench] [--rounds 6] [--frames 300] [--out FILE]
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def summarise(v):
    v = sorted(v)
    return statistics.median(v), v[int(0.99 * (len(v) - 1) + 0.5)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build-bench")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--out")
    a = ap.parse_args()
    bins = {k: os.path.join(a.build, "bench", k) for k in ("bench_runtime", "bench_runtime_full")}
    quiet_blas = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    runs = {"bench_runtime": (bins["bench_runtime"], quiet_blas),
            "bench_runtime_full": (bins["bench_runtime_full"], quiet_blas),
            "full_blas_default": (bins["bench_runtime_full"], {k: v for k, v in os.environ.items()
                                                               if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")})}
    for b in bins.values():
        if not os.access(b, os.X_OK):
            sys.exit(f"bench_runtime.py: {b} is missing (make bench, or cmake --build {a.build})")
    lines = []
    with tempfile.TemporaryDirectory(prefix="cgp-bench-runtime-") as d:
        subprocess.run([bins["bench_runtime_full"], "make", d], check=True)
        samples = {k: {} for k in runs}
        load0 = os.getloadavg()
        for _ in range(a.rounds):
            for k, (b, env) in runs.items():
                out = subprocess.run([b, "run", d, str(a.frames)], check=True, capture_output=True, text=True,
                                     env=env).stdout
                for line in out.splitlines():
                    name, *vals = line.split()
                    samples[k].setdefault(name, []).extend(float(x) for x in vals)
        load1 = os.getloadavg()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip() or "?"
    lines.append(f"bench_runtime: {a.rounds} alternating rounds x {a.frames} frames per case and library; "
                 f"load average {load0[0]:.2f} -> {load1[0]:.2f} (1 min); {os.cpu_count()} cores; "
                 f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; commit {commit}")
    lines.append("both with OPENBLAS_NUM_THREADS=1 (README, Threads); last columns: the full library with OpenBLAS's "
                 "default threads (its workers spin ~0.1 s after they start)")
    lines.append(f"{'case':<12} {'runtime median':>15} {'p99':>9} {'full median':>12} {'p99':>9} {'ratio':>7}"
                 f"   {'full, OpenBLAS default':>22} {'p99':>9} {'ratio':>7}")
    for case in samples["bench_runtime"]:
        rm, rp = summarise(samples["bench_runtime"][case])
        fm, fp = summarise(samples["bench_runtime_full"][case])
        bm, bp = summarise(samples["full_blas_default"][case])
        lines.append(f"{case:<12} {rm:>12.1f} us {rp:>6.0f} us {fm:>9.1f} us {fp:>6.0f} us {rm / fm:>7.2f}"
                     f"   {bm:>19.1f} us {bp:>6.0f} us {rm / bm:>7.2f}")
    text = "\n".join(lines)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
