"""The engine runtime (libcgp_runtime) against the full library (libcgp) per frame, in one run.

bench_runtime and bench_runtime_full are the same source (bench/bench_runtime.c) linked against each
library. The full one makes the style (90 markers) and the face of a 10k-vertex sheet; then both binaries
run alternately, ROUNDS times each, every run timing FRAMES frames of cgp_editor_edit_frame per case
(markers, 3 constraints, the weights path, 3 constraints + float32 mesh, the mesh alone). Printed: median and p99 per
case and binary, and the runtime / full ratio of the medians, with the load average.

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
    for b in bins.values():
        if not os.access(b, os.X_OK):
            sys.exit(f"bench_runtime.py: {b} is missing (make bench, or cmake --build {a.build})")
    lines = []
    with tempfile.TemporaryDirectory(prefix="cgp-bench-runtime-") as d:
        subprocess.run([bins["bench_runtime_full"], "make", d], check=True)
        samples = {k: {} for k in bins}
        load0 = os.getloadavg()
        for _ in range(a.rounds):
            for k, b in bins.items():
                out = subprocess.run([b, "run", d, str(a.frames)], check=True, capture_output=True, text=True).stdout
                for line in out.splitlines():
                    name, *vals = line.split()
                    samples[k].setdefault(name, []).extend(float(x) for x in vals)
        load1 = os.getloadavg()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip() or "?"
    lines.append(f"bench_runtime: {a.rounds} alternating rounds x {a.frames} frames per case and library; "
                 f"load average {load0[0]:.2f} -> {load1[0]:.2f} (1 min); {os.cpu_count()} cores; "
                 f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; commit {commit}")
    lines.append(f"{'case':<12} {'runtime median':>15} {'p99':>9} {'full median':>12} {'p99':>9} {'ratio':>7}")
    for case in samples["bench_runtime"]:
        rm, rp = summarise(samples["bench_runtime"][case])
        fm, fp = summarise(samples["bench_runtime_full"][case])
        lines.append(f"{case:<12} {rm:>12.1f} us {rp:>6.0f} us {fm:>9.1f} us {fp:>6.0f} us {rm / fm:>7.2f}")
    text = "\n".join(lines)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
