"""Editor benchmark: the C editor's per-frame latency (bench_editor, mesh included) and the whole edit of a
sequence, against the Python-orchestrated pipeline doing the same work in the same run (the peer: numpy
calls of RegionModel.encode, GaussianProcess.predict, solve_features_sequence, the numpy delta decode and
ThinShellDeformer.deform_sequence -- what StyleModel.apply ran before it called the C editor).

Built-in sample: 500 frames, 90 markers, a 9845-vertex mesh, 20 edited frames. Cases: no constraint and 3
(KeepSpeech, markers 10-20 at 1.1x their input distance, marker 5 at its frame-0 position + (0, 0.5, 0)).
Env CGP_BENCH_EDITOR: the bench_editor binary (default build-bench/bench/bench_editor)."""
import os
import pathlib
import re
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

import cgp
from cgp import sample
from cgp.style import guard_factor

HERE = pathlib.Path(__file__).resolve().parent
BINARY = os.environ.get("CGP_BENCH_EDITOR", str(HERE.parent / "build-bench" / "bench" / "bench_editor"))
FRAMES, EDITS, REPS = 500, 20, 5


def constraints(seq):
    return [cgp.KeepSpeech(), cgp.MarkerDistance(10, 20, scale=1.1),
            cgp.MarkerPosition(5, seq.markers[0, 5] + [0.0, 0.5, 0.0])]


def python_pipeline(style, seq, cons, deformer):
    """The peer: the same algorithm orchestrated in Python over the whole sequence (mesh included)."""
    X = style.region_model.encode(seq.markers)
    U, V = style.gp.predict(X)
    Y = cgp.solve_features_sequence(style.region_model, X, U, V, cons, threads=1)[0] if cons else U
    _, J = style.region_model.decode_affine()
    markers = seq.markers + ((Y - X) @ J.T).reshape(seq.markers.shape)
    return markers, deformer.deform_sequence(markers)


def median(f, reps=REPS):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def main():
    seq = sample.sequence(0, frames=FRAMES)
    session = cgp.EditSession(seq)
    frames = np.linspace(0, FRAMES - 1, EDITS).astype(int)
    wave = 0.8 * np.sin(np.arange(seq.n_markers) * 0.37)[:, None] * np.array([0.4, 1.0, 0.3])
    for f in frames:
        session.edit(int(f), seq.markers[f] + wave)
    t_learn, style = median(lambda: (len(session.edited_frames), session.learn())[1], 1)
    print(f"sample: {FRAMES} frames, {seq.n_markers} markers, {seq.rest_vertices.shape[0]} vertices, "
          f"{EDITS} edits; learn {1e3 * t_learn:.1f} ms")
    with tempfile.TemporaryDirectory(prefix="cgp-bench-editor-") as tmp:
        tmp = pathlib.Path(tmp)
        style.save(tmp / "style.cgps")
        with open(tmp / "markers.bin", "wb") as fh:
            fh.write(b"CGPM" + struct.pack("<III", FRAMES, seq.n_markers, 0))
            fh.write(np.ascontiguousarray(seq.markers, "<f8").tobytes())
        with open(tmp / "mesh.bin", "wb") as fh:
            fh.write(b"CGPR" + struct.pack("<III", len(seq.rest_vertices), len(seq.faces), seq.n_markers))
            fh.write(np.ascontiguousarray(seq.rest_vertices, "<f8").tobytes())
            fh.write(np.ascontiguousarray(seq.faces, "<i8").tobytes())
            fh.write(np.ascontiguousarray(seq.marker_vertices, "<i8").tobytes())
        c_lines = []
        if os.path.isfile(BINARY):
            run = subprocess.run([BINARY, str(tmp / "style.cgps"), str(tmp / "markers.bin"), str(tmp / "mesh.bin")],
                                 capture_output=True, text=True, timeout=600)
            if run.returncode != 0:
                print(run.stderr, file=sys.stderr)
                sys.exit(1)
            c_lines = run.stdout.splitlines()
        else:
            print(f"(no {BINARY}: run `make bench` to build the C bench; only the Python figures follow)")
    c_frame = {}
    for line in c_lines:
        m = re.match(r"editor frame\s+(\d) constraints .* float64\s+median ([\d.]+) ms\s+p99 ([\d.]+) ms", line)
        if m:
            c_frame[int(m.group(1))] = (float(m.group(2)), float(m.group(3)))
    deformer = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices)
    for nc in (0, 3):
        cons = constraints(seq)[:nc]
        t_py, _ = median(lambda: python_pipeline(style, seq, cons, deformer))
        t_apply, _ = median(lambda: session.apply(cons))
        peer = 1e3 * t_py / FRAMES
        if nc in c_frame:
            med, p99 = c_frame[nc]
            print(f"C editor per frame, {nc} constraints, mesh: median {med:.3f} ms  p99 {p99:.3f} ms  | "
                  f"Python pipeline (peer, same run) {peer:.3f} ms/frame  ratio {peer / med:.1f}x  "
                  f"(target <= {0.3 if nc == 0 else 0.6} ms)")
        print(f"whole sequence, {nc} constraints, mesh: EditSession.apply {1e3 * t_apply:.1f} ms "
              f"(+ learn {1e3 * t_learn:.1f} ms = {1e3 * (t_apply + t_learn):.1f} ms; target "
              f"{50 if nc == 0 else 150} ms)  | Python pipeline {1e3 * t_py:.1f} ms  ratio {t_py / t_apply:.1f}x")
    for line in c_lines:
        print("  " + line)


if __name__ == "__main__":
    main()
