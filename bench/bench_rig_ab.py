"""Interleaved A/B of two builds of the C inverse-rig benchmark (bench/bench_rig.c) on bench_rig.py's problem (the
real Face Cap take, 52 shapes x 90 markers): this build's binary and a peer's (CGP_BENCH_RIG_PEER, e.g. bench_rig
built from main) run in turn, the order alternating, each pinned to one core, so both see the same minutes of a
shared machine. Prints, per figure of bench_rig (warm / cold median and p99 of all samples, and of each frame's
fastest of 5 repeats), the median over the runs of each build and the peer/this ratio.

    CGP_BENCH_RIG_PEER=/path/to/peer/bench_rig .venv/bin/python bench/bench_rig_ab.py [pairs]

Without CGP_BENCH_RIG_PEER (as in `make bench`) it says so and measures nothing."""
import os
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import bench_rig  # noqa: E402  (the problem and the binary's default path)

FIGURES = ["warm median", "warm p99", "cold median", "cold p99", "fastest-of-5 warm median",
           "fastest-of-5 warm p99", "fastest-of-5 cold median", "fastest-of-5 cold p99"]
PATTERN = re.compile(r"warm  median\s+([\d.]+) us  p99\s+([\d.]+).*\n.*cold  median\s+([\d.]+) us  p99\s+([\d.]+).*\n"
                     r".*warm median\s+([\d.]+) us  p99\s+([\d.]+) us; cold median\s+([\d.]+) us  p99\s+([\d.]+)")


def run(binary, dump):
    cmd = ["taskset", "-c", os.environ.get("CGP_BENCH_CPU", "1"), binary, dump]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    found = PATTERN.search(out)
    if not found:
        raise SystemExit(f"bench_rig_ab: unexpected output of {binary}:\n{out}")
    return [float(x) for x in found.groups()]


def main():
    peer = os.environ.get("CGP_BENCH_RIG_PEER")
    pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    if not peer or not os.path.isfile(bench_rig.BINARY):
        print("# bench_rig_ab: set CGP_BENCH_RIG_PEER to a peer bench_rig binary (and build this one with "
              "`make bench`) to run the A/B")
        return 0
    rig, markers, src = bench_rig.problem()
    mv = rig.marker_vertices
    rows = {"this": [], "peer": []}
    with tempfile.TemporaryDirectory() as tmp:
        dump = os.path.join(tmp, "rig.bin")
        with open(dump, "wb") as f:
            bench_rig.np.array([rig.n_shapes, len(mv), markers.shape[0]], dtype=bench_rig.np.int64).tofile(f)
            bench_rig.np.ascontiguousarray(rig.deltas[:, mv]).tofile(f)
            bench_rig.np.ascontiguousarray(rig.neutral[mv]).tofile(f)
            bench_rig.np.ascontiguousarray(markers).tofile(f)
        for i in range(pairs):
            order = (("this", bench_rig.BINARY), ("peer", peer))
            for name, binary in order if i % 2 == 0 else order[::-1]:
                rows[name].append(run(binary, dump))
    print(f"# bench_rig_ab: {src}; {pairs} pairs, order alternating, one core; the median over the runs of "
          f"each build (us)")
    for j, name in enumerate(FIGURES):
        a = statistics.median(r[j] for r in rows["this"])
        b = statistics.median(r[j] for r in rows["peer"])
        per_pair = statistics.median(p[j] / t[j] for t, p in zip(rows["this"], rows["peer"]))
        print(f"{name:26s} this {a:7.2f}  peer {b:7.2f}  peer/this x{b / a:.2f} (median per-pair ratio "
              f"x{per_pair:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
