"""The deformer's licence-clean factorisation against the one it replaced, measured in the same run.

    python bench/compare_factor.py --peer OLD/bench_deformer_factor [--new build-bench/bench/bench_deformer_factor]
                                   [--rounds 3] [mesh.obj | grid:NX ...]

Runs bench_deformer_factor built from this tree ("new": simplicial LDL^T, A assembled by libcgp) and the same
program built from libcgp before issue 17 ("peer": supernodal LL^T in basis mode and above 20k free vertices,
CHOLMOD MatrixOps for the assembly; e.g. `git archive 5541772` into a folder, copy bench_deformer_factor.c and
bench_mesh.h into its bench/, build with -DCGP_BUILD_BENCH=ON), alternating which runs first in each round. Prints
each figure's median over the rounds for both and the ratio new / peer, and how far the two bases W (float64)
are apart. Not run by `make bench` (it needs the peer build)."""
import argparse
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
FIGURES = [("basis_setup_ms", "basis f32 set-up (ms)"), ("assembly_ms", "  assembly of L, M, A (ms)"),
           ("factor_ms", "  factorise A_ff (ms)"), ("basis_ms", "  basis solve, 90 RHS (ms)"),
           ("solve_setup_ms", "solve set-up (ms)"), ("solve_factor_ms", "  factorise A_ff (ms)"),
           ("nnz_solve", "  nnz(L)"), ("solve_frame_us", "solve frame, 1 thread, median (us)"),
           ("solve_frame_p99_us", "solve frame, 1 thread, p99 (us)")]


def run(binary, meshes, basis_prefix, env):
    e = dict(os.environ, CGP_BENCH_BASIS_OUT=basis_prefix, **env)
    out = subprocess.run([binary, *meshes], capture_output=True, text=True, env=e, check=True).stdout
    rows = []
    for line in out.splitlines():
        if line.startswith("RESULT "):
            fields = dict(kv.split("=", 1) for kv in line[7:].split())
            rows.append({k: (v if k == "mesh" else float(v)) for k, v in fields.items()})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--peer", required=True)
    ap.add_argument("--new", default=str(HERE.parent / "build-bench" / "bench" / "bench_deformer_factor"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="set-up threads of both (0 = all cores): opts.threads "
                    "for new, OPENBLAS_NUM_THREADS for the peer's supernodal BLAS")
    ap.add_argument("meshes", nargs="*")
    a = ap.parse_args()
    meshes = a.meshes or [str(HERE.parent.parent / "shared" / "data" / "ict" / "neutral.obj")]
    ap_threads = a.threads
    env = {"CGP_BENCH_THREADS": str(ap_threads), "OPENBLAS_NUM_THREADS": str(ap_threads or os.cpu_count())}
    res = {"new": [], "peer": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            order = ("new", "peer") if r % 2 == 0 else ("peer", "new")
            for who in order:
                res[who].append(run(a.new if who == "new" else a.peer, meshes, f"{tmp}/{who}", env))
        print(f"compare_factor: {a.rounds} rounds, set-up threads {env['OPENBLAS_NUM_THREADS']}; "
              "new = simplicial LDL^T + own assembly, peer = supernodal LL^T + CHOLMOD MatrixOps")
        for k, _ in enumerate(meshes):
            name = res["new"][0][k]["mesh"]
            print(f"\n== {name}")
            for key, label in FIGURES:
                n = float(np.median([rr[k][key] for rr in res["new"]]))
                p = float(np.median([rr[k][key] for rr in res["peer"]]))
                print(f"{label:38s} new {n:10.1f} | peer {p:10.1f}  ratio {n / p:5.2f}")
            Wn = np.fromfile(f"{tmp}/new{k}.bin")
            Wp = np.fromfile(f"{tmp}/peer{k}.bin")
            rel = np.abs(Wn - Wp).max() / np.abs(Wp).max()
            print(f"basis W: max |W_new - W_peer| / max |W_peer| = {rel:.2e} "
                  f"(Frobenius {np.linalg.norm(Wn - Wp) / np.linalg.norm(Wp):.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
