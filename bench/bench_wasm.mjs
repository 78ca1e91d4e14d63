// The WebAssembly module under node, through bindings/wasm/cgp.mjs (what the studio page runs): the loop of
// bench/bench_wasm.c on the same files, with the wrapper's copies in and out included.
//   node bench/bench_wasm.mjs <cgp_runtime.wasm> <style.cgps> <markers.bin> [face.cgpf]
import { readFileSync } from "node:fs";
import { performance } from "node:perf_hooks";
import { instantiate } from "../bindings/wasm/cgp.mjs";

// The mesh case runs fewer passes: its portable kernel is ~400x slower than native AVX2 (see bench_wasm.py).
const REPS = 5, SEQ_REPS = 7, MESH_REPS = 1, MESH_SEQ_REPS = 3;
const [wasmPath, stylePath, markersPath, facePath, ...target] = process.argv.slice(2);
// bench_wasm.c's 3 constraints: marker 44 at the target, markers 3-77 at 1.1 x their input distance, KeepSpeech
const THREE = target.length === 3 ? [{ type: "MarkerPosition", marker: 44, target: target.map(Number) },
  { type: "MarkerDistance", a: 3, b: 77, scale: 1.1 }, { type: "KeepSpeech" }] : null;
const summarise = (t) => {
  t.sort((a, b) => a - b);
  const n = t.length, median = n % 2 ? t[n >> 1] : 0.5 * (t[n / 2 - 1] + t[n / 2]);
  return { median, p99: t[Math.round(0.99 * (n - 1))] };
};

const t0 = performance.now();
const cgp = await instantiate(readFileSync(wasmPath));
const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
const face = facePath ? cgp.loadFace(new Uint8Array(readFileSync(facePath))) : null;
const setupMs = performance.now() - t0;
const b = readFileSync(markersPath);
const F = b.readUInt32LE(4), M = b.readUInt32LE(8), skip = b.readUInt32LE(12) ? M * 3 : 0;
const markers = new Float64Array(b.buffer.slice(b.byteOffset + 16, b.byteOffset + b.length)).slice(skip);
const per = M * 3;
for (const kase of ["markers only", ...(THREE ? ["markers 3c"] : []), ...(face ? ["mesh float32"] : [])]) {
  const withMesh = kase === "mesh float32";
  const editor = style.createEditor({ face: withMesh ? face : null, vertexType: "float32" });
  if (kase === "markers 3c") editor.setConstraints(THREE);
  const label = kase;
  for (let i = 0; i < 20 && i < F; i++) editor.editFrame(markers.subarray(i * per, (i + 1) * per), i);
  const t = [];
  for (let r = 0; r < (withMesh ? MESH_REPS : REPS); r++) {
    for (let i = 0; i < F; i++) {
      const frame = markers.subarray(i * per, (i + 1) * per);
      const a = performance.now();
      editor.editFrame(frame, i);
      t.push(performance.now() - a);
    }
  }
  let s = summarise(t);
  console.log(`wasm frame  ${label}  median ${s.median.toFixed(4)} ms  p99 ${s.p99.toFixed(4)} ms  ` +
    `(instantiate + load style and face ${setupMs.toFixed(1)} ms)`);
  const ts = [];
  for (let r = 0; r < (withMesh ? MESH_SEQ_REPS : SEQ_REPS); r++) {
    const a = performance.now();
    editor.editSequence(markers);
    ts.push(performance.now() - a);
  }
  s = summarise(ts);
  console.log(`wasm sequence  ${label}  ${F} frames  median ${s.median.toFixed(3)} ms  p99 ${s.p99.toFixed(3)} ms`);
  editor.dispose();
}
face?.dispose();
style.dispose();
