"""WebAssembly against native, per frame, in the same run: build-wasm/cgp_runtime.wasm under node through
bindings/wasm/cgp.mjs (bench/bench_wasm.mjs, the studio page's path, its copies in and out included) against
the same runtime natively running the same loop (bench/bench_wasm.c, libcgp_runtime), one thread, on the
built-in sample (500 frames, 90 markers, a style learnt from 20 edited frames): markers only, and with the
mesh from a face file (9845 vertices, float32 basis; saved from Python, cgp.Face), and markers with
bench_runtime's 3 constraints (a marker position, a relative distance, KeepSpeech; cgp.mjs's setConstraints
against cgp_editor_set_constraints). The two alternate over ROUNDS rounds
so that both see the same machine load; the load average is printed. The module's mesh frames run the
runtime's portable basis kernel, unfused multiply-adds vectorised by wasm SIMD (wasm32 has no FMA instruction;
see deformer.c, CGP_MADDF), against AVX2 FMA natively.
Env: CGP_BENCH_WASM_NATIVE (default build-bench/bench/bench_wasm), CGP_WASM_MODULE (default
build-wasm/cgp_runtime.wasm)."""
import os
import pathlib
import re
import struct
import subprocess
import sys
import tempfile

import numpy as np

import cgp
from cgp import sample

HERE = pathlib.Path(__file__).resolve().parent
NATIVE = os.environ.get("CGP_BENCH_WASM_NATIVE", str(HERE.parent / "build-bench" / "bench" / "bench_wasm"))
MODULE = os.environ.get("CGP_WASM_MODULE", str(HERE.parent / "build-wasm" / "cgp_runtime.wasm"))
FRAMES, EDITS, ROUNDS = 500, 20, 3
LINE = re.compile(r"(native|wasm) (frame|sequence)\s+(markers only|markers 3c|mesh float32) .*median ([\d.]+) ms\s+p99 "
                  r"([\d.]+) ms")


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        print(r.stdout + r.stderr, file=sys.stderr)
        sys.exit(1)
    return r.stdout


def main():
    missing = [p for p in (NATIVE, MODULE) if not os.path.isfile(p)]
    if missing:
        print(f"(bench_wasm: {', '.join(missing)} not built: `make bench` and `make test-wasm` build them)")
        return
    seq = sample.sequence(0, frames=FRAMES)
    session = cgp.EditSession(seq)
    wave = 0.8 * np.sin(np.arange(seq.n_markers) * 0.37)[:, None] * np.array([0.4, 1.0, 0.3])
    for f in np.linspace(0, FRAMES - 1, EDITS).astype(int):
        session.edit(int(f), seq.markers[f] + wave)
    style = session.learn()
    with tempfile.TemporaryDirectory(prefix="cgp-bench-wasm-") as tmp:
        tmp = pathlib.Path(tmp)
        style.save(tmp / "style.cgps")
        with open(tmp / "markers.bin", "wb") as fh:
            fh.write(b"CGPM" + struct.pack("<III", FRAMES, seq.n_markers, 0))
            fh.write(np.ascontiguousarray(seq.markers, "<f8").tobytes())
        cgp.Face((seq.rest_vertices, seq.faces), seq.marker_vertices, style=style).save(tmp / "face.cgpf")
        # the 3-constraint case's marker target: marker 44 of frame 0 moved by 1% of the face's size (unit-free)
        m0 = seq.markers[0]
        size = float(np.sqrt(((m0 - m0.mean(0)) ** 2).sum(1).mean()))
        target = m0[44] + 0.01 * size * np.array([1.0, 0.0, -0.7])
        face = [tmp / "face.cgpf", *(repr(float(v)) for v in target)]
        results = {}
        for r in range(ROUNDS):
            for name, cmd in (("native", [NATIVE, tmp / "style.cgps", tmp / "markers.bin", *face]),
                              ("wasm", ["node", "--no-warnings", HERE / "bench_wasm.mjs", MODULE,
                                        tmp / "style.cgps", tmp / "markers.bin", *face])):
                out = run([str(c) for c in cmd])
                for line in out.splitlines():
                    print(f"round {r + 1}: {line}")
                    m = LINE.match(line)
                    if m:
                        results.setdefault((m.group(1), m.group(2), m.group(3)), []).append(
                            (float(m.group(4)), float(m.group(5))))
    print(f"sample: {FRAMES} frames, {seq.n_markers} markers, {EDITS} edits; "
          f"{os.path.getsize(MODULE)} bytes of cgp_runtime.wasm; {os.uname().nodename} load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for what, label in sorted({k[1:] for k in results}, key=lambda k: (k[1], k[0])):
        nat, was = results[("native", what, label)], results[("wasm", what, label)]
        n, w = np.median([m for m, _ in nat]), np.median([m for m, _ in was])
        n99, w99 = np.median([p for _, p in nat]), np.median([p for _, p in was])
        unit = "per frame" if what == "frame" else f"for {FRAMES} frames"
        print(f"{what} {label}: wasm median {w:.4f} ms p99 {w99:.4f} ms | native runtime (peer, same run) median "
              f"{n:.4f} ms p99 {n99:.4f} ms | wasm / native {w / n:.2f}x ({unit}; median of {ROUNDS} rounds)")

if __name__ == "__main__":
    main()
