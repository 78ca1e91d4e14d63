// The WebAssembly module's test driver, run by tests/python/test_wasm.py (`make test-wasm`) under node:
//   node test_wasm.mjs apply <cgp_runtime.wasm> <style.cgps> <markers.bin> <out.bin> [face.cgpf [float64]]
//       the style applied through bindings/wasm/cgp.mjs by editSequence, checked bit for bit against
//       editFrame frame by frame; written in examples/embed's CGPO format for Python to compare
//   node test_wasm.mjs bad <cgp_runtime.wasm> <style.cgps> <newer.cgps> <damaged.cgps>
//       bad input raises the right exception (prints "ok ..." / "FAIL ..."; exit 1 on a failure)
//   node test_wasm.mjs constrained <wasm> <style> <markers.bin> <face.cgpf|-> <constraints.json> <out.bin> <reports.bin>
//       editor.setConstraints(the cgp.constraints JSON) applied with reports (engine_bindings.py's CGPQ)
//   node test_wasm.mjs weights <wasm> <style> <rig.bin> <weights.bin> <out.bin> <reports.bin>
//       the weights path (createRig, setRig, editSequenceWeights with reports)
//   node test_wasm.mjs cancel <wasm> <style> <markers.bin>     progress and cancellation
//   node test_wasm.mjs badconstraints <wasm> <style>            bad constraint input
import { readFileSync, writeFileSync } from "node:fs";
import { CgpError, instantiate } from "../../bindings/wasm/cgp.mjs";

function readMarkers(path) {
  const b = readFileSync(path);
  if (b.toString("latin1", 0, 4) !== "CGPM") throw new Error(`${path}: not a CGPM file`);
  const frames = b.readUInt32LE(4), m = b.readUInt32LE(8), hasNeutral = b.readUInt32LE(12) !== 0;
  const all = new Float64Array(b.buffer.slice(b.byteOffset + 16, b.byteOffset + b.length));
  const neutral = hasNeutral ? all.slice(0, m * 3) : null;
  return { frames, m, neutral, markers: all.slice(hasNeutral ? m * 3 : 0) };
}

function writeOutput(path, frames, m, markers, confidence, vertices) {
  const head = Buffer.alloc(16);
  const n = vertices ? vertices.length / (3 * frames) : 0;
  head.write("CGPO", 0, "latin1");
  head.writeUInt32LE(frames, 4); head.writeUInt32LE(m, 8); head.writeUInt32LE(n, 12);
  const v = vertices ? Buffer.from(Float64Array.from(vertices).buffer) : Buffer.alloc(0);
  writeFileSync(path, Buffer.concat([head, Buffer.from(markers.buffer), Buffer.from(confidence.buffer), v]));
}

// A frame call starts cold and reaches the KKT point of the sequence's warm starts (cgp.h, cgp_editor_set_rig):
// frame 0 (the chunk's cold start) bit for bit, the others within the solver's KKT tolerance.
const sameKkt = (f, a, b) => (f === 0 ? Object.is(a, b) : Math.abs(a - b) <= 1e-8 * (1 + Math.abs(b)));

async function apply(wasmPath, stylePath, markersPath, outPath, facePath = null, vertexType = "float32") {
  const cgp = await instantiate(readFileSync(wasmPath));
  const { frames, m, neutral, markers } = readMarkers(markersPath);
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const face = facePath ? cgp.loadFace(new Uint8Array(readFileSync(facePath))) : null;
  console.log(`cgp_runtime.wasm ${cgp.version}; style: M = ${style.markerCount}, fps = ${style.fps}` +
    (face ? `; face: ${face.vertexCount} vertices, ${vertexType}` : ""));
  if (style.markerCount !== m) throw new Error("the sequence's marker count differs from the style's");
  const editor = style.createEditor({ targetNeutral: neutral, face, vertexType });
  style.dispose(); // the editor keeps them alive
  face?.dispose();
  const seq = editor.editSequence(markers);
  const n = editor.vertexCount;
  for (let f = 0; f < frames; f++) {
    const one = editor.editFrame(markers.subarray(f * m * 3, (f + 1) * m * 3), f);
    for (let i = 0; i < m * 3; i++) {
      if (!Object.is(one.markers[i], seq.markers[f * m * 3 + i])) throw new Error(`frame ${f}: editFrame differs from editSequence`);
    }
    if (!Object.is(one.confidence, seq.confidence[f])) throw new Error(`frame ${f}: confidence differs`);
    for (let i = 0; i < n * 3; i++) {
      if (!Object.is(one.vertices[i], seq.vertices[f * n * 3 + i])) throw new Error(`frame ${f}: editFrame's mesh differs`);
    }
  }
  if (face && !(seq.vertices instanceof (vertexType === "float32" ? Float32Array : Float64Array))) {
    throw new Error("vertices of the wrong type");
  }
  if (face && editor.editSequence(markers, { mesh: false }).vertices !== null) throw new Error("mesh: false gave vertices");
  editor.dispose();
  writeOutput(outPath, frames, m, seq.markers, seq.confidence, seq.vertices);
  console.log(`applied to ${frames} frames`);
}

let failures = 0;
function expect(name, fn, cls, check = () => true) {
  try {
    fn();
    console.log(`FAIL ${name}: no exception`); failures++;
  } catch (e) {
    if (e instanceof cls && check(e)) console.log(`ok ${name}: ${e.name}: ${e.message}`);
    else { console.log(`FAIL ${name}: ${e.name}: ${e.message}`); failures++; }
  }
}
const status = (s, text) => (e) => e.status === s && e.message.length > 0 && (!text || e.message.includes(text));
const names = (arg) => (e) => e.message.includes(arg);

async function bad(wasmPath, stylePath, newerPath, damagedPath, facePath) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const good = new Uint8Array(readFileSync(stylePath));
  expect("newer file", () => cgp.loadStyle(new Uint8Array(readFileSync(newerPath))), CgpError, status(-11, "newer"));
  expect("damaged file", () => cgp.loadStyle(new Uint8Array(readFileSync(damagedPath))), CgpError, status(-10));
  expect("truncated bytes", () => cgp.loadStyle(good.slice(0, good.length >> 1)), CgpError, status(-10));
  expect("empty bytes", () => cgp.loadStyle(new Uint8Array(0)), CgpError, (e) => e.status < 0);
  expect("not bytes", () => cgp.loadStyle("style.cgps"), TypeError, names("bytes"));

  const faceBytes = new Uint8Array(readFileSync(facePath));
  const flipped = faceBytes.slice();
  flipped[flipped.length >> 1] ^= 0x40;
  expect("damaged face", () => cgp.loadFace(flipped), CgpError, status(-10));
  expect("truncated face", () => cgp.loadFace(faceBytes.slice(0, faceBytes.length - 9)), CgpError, status(-10));
  expect("style bytes as a face", () => cgp.loadFace(good), CgpError, status(-10));

  const style = cgp.loadStyle(good);
  const m = style.markerCount;
  expect("face of another type", () => style.createEditor({ face: {} }), TypeError, names("face"));
  expect("bad vertex type", () => style.createEditor({ vertexType: "half" }), TypeError, names("vertexType"));
  const face = cgp.loadFace(faceBytes);
  face.dispose();
  expect("disposed face", () => style.createEditor({ face }), Error, names("disposed"));
  expect("short target neutral", () => style.createEditor({ targetNeutral: new Float64Array(m * 3 - 1) }), RangeError,
    names("targetNeutral"));
  const nanNeutral = style.sourceNeutral;
  nanNeutral[5] = NaN;
  expect("NaN target neutral", () => style.createEditor({ targetNeutral: nanNeutral }), CgpError, status(-2, "[5]"));
  const editor = style.createEditor();
  const x = style.sourceNeutral;
  expect("short markers", () => editor.editFrame(new Float64Array(m * 3 - 3)), RangeError, names("markers"));
  expect("markers of another type", () => editor.editFrame(Array.from(x)), TypeError, names("markers"));
  const inf = x.slice();
  inf[7] = Infinity;
  expect("Inf marker", () => editor.editFrame(inf), CgpError, status(-2, "[7]"));
  const seq = new Float64Array(2 * m * 3);
  seq.set(x); seq.set(inf, m * 3);
  expect("Inf marker in frame 1 of a sequence", () => editor.editSequence(seq), CgpError, status(-2, `[${m * 3 + 7}]`));
  expect("ragged sequence", () => editor.editSequence(new Float64Array(m * 3 + 1)), RangeError, names("markers"));
  expect("negative first frame", () => editor.editSequence(x, { firstFrame: -1 }), CgpError, status(-1, "first_frame"));
  // After the errors the editor still works, and gives what it gave before them.
  const a = editor.editFrame(x, 0);
  const b = editor.editSequence(x).markers;
  if (a.markers.every((v, i) => Object.is(v, b[i])) && a.confidence >= 0 && a.confidence <= 1) console.log("ok editor after errors");
  else { console.log("FAIL editor after errors"); failures++; }
  style.dispose();
  expect("disposed style", () => style.markerCount, Error, names("disposed"));
  editor.editFrame(x); // still alive: the editor holds the style
  editor.dispose();
  editor.dispose();
  expect("disposed editor", () => editor.editFrame(x), Error, names("disposed"));
  console.log(failures === 0 ? "all bad-input checks passed" : `${failures} bad-input checks failed`);
  process.exitCode = failures === 0 ? 0 : 1;
}

// CGPQ (engine_bindings.read_reports)
function writeReports(path, reports) {
  const C = reports.length ? reports[0].solve.nConstraints : 0;
  const head = Buffer.alloc(16);
  head.write("CGPQ", 0, "latin1");
  head.writeUInt32LE(reports.length, 4); head.writeUInt32LE(C, 8); head.writeUInt32LE(0, 12);
  const rows = [];
  for (const r of reports) {
    const s = r.solve;
    const methods = { lm: 0, slsqp: 1, hard: 2, closed_form: 3, none: 4 };
    rows.push(r.confidence, r.guardFactor, r.variance, r.novelty, methods[s.method], s.iterations, s.rounds,
      s.allMet ? 1 : 0, s.blend, s.objective, r.rig ? r.rig.residual : NaN, r.rig ? r.rig.iterations : -1);
    for (const a of [s.residual, s.weight, s.requested, s.tolerance]) rows.push(...a);
    for (const a of [s.active, s.met, s.exact]) rows.push(...a.map((v) => (v ? 1 : 0)));
  }
  writeFileSync(path, Buffer.concat([head, Buffer.from(Float64Array.from(rows).buffer)]));
}

async function constrained(wasmPath, stylePath, markersPath, facePath, constraintsPath, outPath, reportsPath) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const { frames, m, neutral, markers } = readMarkers(markersPath);
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const face = facePath === "-" ? null : cgp.loadFace(new Uint8Array(readFileSync(facePath)));
  const constraints = JSON.parse(readFileSync(constraintsPath, "utf8")).constraints;
  const editor = style.createEditor({ targetNeutral: neutral, face, vertexType: "float64" });
  editor.setConstraints(constraints);
  console.log(`constraints: ${editor.constraintKinds.length} (${editor.constraintKinds.join(", ")})`);
  const seq = editor.editSequence(markers, { reports: true });
  const per = m * 3, n = editor.vertexCount;
  for (let f = 0; f < frames; f++) {
    const one = editor.editFrame(markers.subarray(f * per, (f + 1) * per), f, { reports: true });
    for (let i = 0; i < per; i++) {
      if (!Object.is(one.markers[i], seq.markers[f * per + i])) throw new Error(`frame ${f}: editFrame differs from editSequence`);
    }
    for (let i = 0; i < n * 3; i++) {
      if (!Object.is(one.vertices[i], seq.vertices[f * n * 3 + i])) throw new Error(`frame ${f}: editFrame's mesh differs`);
    }
    const a = one.report.solve, b = seq.reports[f].solve;
    if (!Object.is(a.objective, b.objective) || !a.residual.every((v, k) => Object.is(v, b.residual[k])) ||
        !Object.is(one.confidence, seq.confidence[f])) {
      throw new Error(`frame ${f}: editFrame's report differs`);
    }
  }
  const plain = style.createEditor({ targetNeutral: neutral });
  plain.setConstraints(constraints);
  plain.setConstraints(null);
  const p = plain.editSequence(markers).markers;
  console.log(`constraints moved the markers by up to ${Math.max(...p.map((v, i) => Math.abs(v - seq.markers[i])))}`);
  plain.dispose();
  editor.dispose(); style.dispose(); face?.dispose();
  writeOutput(outPath, frames, m, seq.markers, seq.confidence, seq.vertices);
  writeReports(reportsPath, seq.reports);
  console.log(`applied with constraints to ${frames} frames`);
}

function readF64File(path, magic) {
  const b = readFileSync(path);
  if (b.toString("latin1", 0, 4) !== magic) throw new Error(`${path}: not a ${magic} file`);
  return { a: b.readUInt32LE(4), b: b.readUInt32LE(8), data: new Float64Array(b.buffer.slice(b.byteOffset + 16, b.byteOffset + b.length)) };
}

async function weights(wasmPath, stylePath, rigPath, weightsPath, outPath, reportsPath) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const rigFile = readF64File(rigPath, "CGPG"), K = rigFile.a, M = rigFile.b, d = rigFile.data;
  const neutral = d.slice(0, M * 3), deltas = d.slice(M * 3, M * 3 + K * M * 3);
  const lower = d.slice(M * 3 + K * M * 3, M * 3 + K * M * 3 + K), upper = d.slice(M * 3 + K * M * 3 + K);
  const wFile = readF64File(weightsPath, "CGPW"), F = wFile.a, w = wFile.data;
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const rig = cgp.createRig({ neutral, deltas, lower, upper });
  const editor = style.createEditor({ targetNeutral: neutral });
  expect("weights before setRig", () => editor.editSequenceWeights(w), Error, names("setRig"));
  editor.setRig(rig);
  rig.dispose(); // the editor keeps it alive
  expect("ragged weights", () => editor.editSequenceWeights(w.subarray(1)), RangeError, names("weights"));
  const nanW = new Float64Array(K);
  nanW[1] = NaN;
  expect("NaN weight", () => editor.editFrameWeights(nanW), CgpError, status(-2));
  expect("disposed rig", () => editor.setRig(rig), Error, names("disposed"));
  const seq = editor.editSequenceWeights(w, { reports: true });
  // the marker-space edit is per frame: its confidence exact
  for (let f = 0; f < F; f++) {
    const one = editor.editFrameWeights(w.subarray(f * K, (f + 1) * K), f, { reports: true });
    if (!one.weights.every((v, k) => sameKkt(f, v, seq.weights[f * K + k])) || !Object.is(one.confidence, seq.confidence[f]) ||
        !sameKkt(f, one.report.rig.residual, seq.reports[f].rig.residual)) {
      throw new Error(`frame ${f}: editFrameWeights differs from editSequenceWeights`);
    }
  }
  editor.setRig(null);
  expect("weights after setRig(null)", () => editor.editFrameWeights(new Float64Array(K)), Error, names("setRig"));
  editor.dispose(); style.dispose();
  const head = Buffer.alloc(16);
  head.write("CGPV", 0, "latin1");
  head.writeUInt32LE(F, 4); head.writeUInt32LE(K, 8); head.writeUInt32LE(M, 12);
  writeFileSync(outPath, Buffer.concat([head, Buffer.from(seq.weights.buffer), Buffer.from(seq.markers.buffer),
    Buffer.from(seq.confidence.buffer)]));
  writeReports(reportsPath, seq.reports);
  console.log(`weights path applied to ${F} frames`);
  process.exitCode = failures === 0 ? 0 : 1;
}

// editor.setWeightSpace in every space against Python's StyleModel.apply(space=...): outPrefix.<space>.bin
// (CGPV: F, K, M | weights F x K) for style, markers, weights and both.
async function weightspace(wasmPath, stylePath, rigPath, weightsPath, outPrefix) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const rigFile = readF64File(rigPath, "CGPG"), K = rigFile.a, M = rigFile.b, d = rigFile.data;
  const neutral = d.slice(0, M * 3), deltas = d.slice(M * 3, M * 3 + K * M * 3);
  const lower = d.slice(M * 3 + K * M * 3, M * 3 + K * M * 3 + K), upper = d.slice(M * 3 + K * M * 3 + K);
  const wFile = readF64File(weightsPath, "CGPW"), F = wFile.a, w = wFile.data;
  const rig = cgp.createRig({ neutral, deltas, lower, upper });
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const editor = style.createEditor();
  expect("space 'mesh'", () => editor.setWeightSpace("mesh"), RangeError, names("space"));
  expect("space 1", () => editor.setWeightSpace(1), RangeError, names("space"));
  expect("space 'toString'", () => editor.setWeightSpace("toString"), RangeError, names("space"));
  editor.setRig(rig);
  for (const space of ["style", "markers", "weights", "both"]) {
    editor.setWeightSpace(space);
    const seq = editor.editSequenceWeights(w);
    for (let f = 0; f < F; f++) {
      const one = editor.editFrameWeights(w.subarray(f * K, (f + 1) * K), f);
      if (!one.weights.every((v, k) => sameKkt(f, v, seq.weights[f * K + k]))) {
        throw new Error(`${space}: frame ${f} differs from editSequenceWeights`);
      }
    }
    const head = Buffer.alloc(16);
    head.write("CGPV", 0, "latin1");
    head.writeUInt32LE(F, 4); head.writeUInt32LE(K, 8); head.writeUInt32LE(M, 12);
    writeFileSync(`${outPrefix}.${space}.bin`, Buffer.concat([head, Buffer.from(seq.weights.buffer)]));
  }
  editor.setWeightSpace(null);
  editor.dispose();
  // a rig of K - 1 shapes: refused by setRig in the weights space, and the weights space refused with it set
  const shortRig = cgp.createRig({ neutral, deltas: deltas.slice(0, (K - 1) * M * 3) });
  const e2 = style.createEditor();
  e2.setWeightSpace("weights");
  expect("rig of K - 1 shapes in the weights space", () => e2.setRig(shortRig), CgpError, status(-1, "shapes"));
  e2.setWeightSpace("markers");
  e2.setRig(shortRig);
  expect("weights space with a rig of K - 1 shapes", () => e2.setWeightSpace("both"), CgpError, status(-1, "shapes"));
  e2.dispose(); style.dispose(); shortRig.dispose(); rig.dispose();
  console.log(`weight spaces applied to ${F} frames`);
  process.exitCode = failures === 0 ? 0 : 1;
}

async function cancel(wasmPath, stylePath, markersPath) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const { frames, m, markers } = readMarkers(markersPath);
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const editor = style.createEditor();
  const seen = [];
  const full = editor.editSequence(markers, { progress: (f) => { seen.push(f); } }).markers;
  console.log(`progress ${seen.join(" ")}`);
  // The editor's reused heap block holds the call's outputs (after the copied-in frames): filled with NaN
  // first, the frames a cancelled call never reached stay NaN (a test-only look inside the wrapper).
  const outArea = () => new Float64Array(editor._rt._x.memory.buffer, editor._buf + markers.length * 8, markers.length);
  outArea().fill(NaN);
  const seen2 = [];
  expect("cancelled from progress", () => editor.editSequence(markers, {
    progress: (f) => { seen2.push(f); return true; } }), CgpError, status(-6, "256 of"));
  let written = 0;
  const out = outArea();
  for (let f = 0; f < frames; f++) if (!Number.isNaN(out[f * m * 3])) written++;
  console.log(`cancelled after ${seen2.length} call(s) at ${seen2[0]}; frames written ${written}`);
  const ac = new AbortController();
  const seen3 = [];
  expect("cancelled by an AbortSignal", () => editor.editSequence(markers, {
    signal: ac.signal, progress: (f) => { seen3.push(f); ac.abort(); } }), CgpError, (e) => e.status === -6 && seen3.length === 1);
  expect("cancelled before the call", () => editor.editSequence(markers, { signal: ac.signal }), CgpError, status(-6));
  expect("exception from progress", () => editor.editSequence(markers, {
    progress: () => { throw new SyntaxError("thrown by the progress callback"); } }), SyntaxError, names("thrown"));
  expect("progress of another type", () => editor.editSequence(markers, { progress: 5 }), TypeError, names("progress"));
  // A callback calling back into its own editor (attack pass 6): before, editFrame there wrote its input over
  // the running call's input block (the later blocks edited the wrong frames) and dispose freed the editor
  // under the call; now every call is refused with CgpError -8 and the running call's result is unchanged.
  const verdicts = [];
  const reentered = editor.editSequence(markers, { progress: () => {
    const calls = { editFrame: () => editor.editFrame(markers.subarray(markers.length - m * 3)),
      editSequence: () => editor.editSequence(markers.subarray(markers.length - 2 * m * 3)),
      setConstraints: () => editor.setConstraints([]), setKeyFrames: () => editor.setKeyFrames(null),
      setWeightSpace: () => editor.setWeightSpace(null), setRig: () => editor.setRig(null),
      dispose: () => editor.dispose() };
    for (const [what, fn] of Object.entries(calls)) {
      try { fn(); verdicts.push(`${what}: not refused`); } catch (e) {
        verdicts.push(e instanceof CgpError && e.status === -8 && /progress callback/.test(e.message) ? "refused" : `${what}: ${e}`);
      }
    }
  } }).markers;
  const allRefused = verdicts.length === 7 * Math.ceil(frames / 256) && verdicts.every((v) => v === "refused");
  if (allRefused && reentered.every((v, i) => Object.is(v, full[i]))) console.log("ok progress callback re-entering the editor refused");
  else { console.log(`FAIL progress callback re-entering the editor: ${verdicts.filter((v) => v !== "refused").join("; ")}`); failures++; }
  const again = editor.editSequence(markers).markers;
  if (again.every((v, i) => Object.is(v, full[i]))) console.log("ok editor after cancellation");
  else { console.log("FAIL editor after cancellation"); failures++; }
  editor.dispose(); style.dispose();
  process.exitCode = failures === 0 ? 0 : 1;
}

async function badconstraints(wasmPath, stylePath) {
  const cgp = await instantiate(readFileSync(wasmPath));
  const style = cgp.loadStyle(new Uint8Array(readFileSync(stylePath)));
  const m = style.markerCount;
  const x0 = style.sourceNeutral;
  const editor = style.createEditor();
  const set = (list) => () => editor.setConstraints(list);
  expect("not an array", set({ type: "MouthWidth" }), TypeError, names("array"));
  expect("unknown type", set([{ type: "MouthWidht" }]), TypeError, names("constraints[0].type"));
  expect("unknown marker", set([{ type: "MarkerDistance", a: "no_such", b: "chin_C" }]), RangeError, names("constraints[0].a"));
  expect("marker index out of range", set([{ type: "MarkerPosition", marker: m, target: [0, 0, 0] }]), RangeError,
    names("constraints[0].marker"));
  expect("short target", set([{ type: "MarkerPosition", marker: 0, target: [0, 0] }]), TypeError, names("target"));
  expect("value and scale", set([{ type: "MouthWidth", value: 1, scale: 1 }]), RangeError, names("not both"));
  expect("bad side", set([{ type: "EyeOpenness", side: "up", scale: 1 }]), RangeError, names("side"));
  expect("unknown region", set([{ type: "Regions", regions: ["elbow"] }]), RangeError, names("elbow"));
  expect("weight of another type", set([{ type: "MouthWidth", weight: "1" }]), TypeError, names("weight"));
  expect("NaN weight", set([{ type: "MouthWidth", weight: NaN }]), CgpError, status(-2, "constraints[0]"));
  expect("negative weight", set([{ type: "MouthHeight", scale: 1, weight: -1 }]), CgpError, status(-1, "negative"));
  expect("empty frame range", set([{ type: "MouthWidth", frames: [5, 5] }]), CgpError, status(-1, "empty"));
  expect("NaN target", set([{ type: "MarkerPosition", marker: 0, target: [0, NaN, 0] }]), CgpError, status(-2));
  expect("timeline end before start", set([{ type: "Timeline", start: 10, end: 5 }]), CgpError, status(-1));
  expect("bad frames", set([{ type: "MouthWidth", frames: "all" }]), TypeError, names("frames"));
  expect("second of two bad", set([{ type: "MouthWidth" }, { type: "KeepSpeech", offset: "mood" }]), TypeError,
    names("constraints[1].offset"));
  // a failed set keeps the previous constraints
  editor.setConstraints([{ type: "MouthWidth", scale: 1.2 }, { type: "EyeOpenness", side: "right", scale: 0.8 }]);
  expect("bad list after a good one", set([{ type: "MouthWidth", weight: -1 }]), CgpError, status(-1));
  const r = editor.editFrame(style.sourceNeutral, 0, { reports: true });
  if (r.report.solve.nConstraints === 2 && editor.constraintKinds.join() === "MouthWidth,EyeOpenness") {
    console.log("ok the previous constraints stay after a failed set");
  } else { console.log("FAIL previous constraints: " + r.report.solve.nConstraints); failures++; }
  editor.setConstraints([]);
  if (editor.editFrame(style.sourceNeutral, 0, { reports: true }).report.solve.nConstraints === 0) console.log("ok [] clears");
  else { console.log("FAIL [] clears"); failures++; }
  // an editor keeps its style: after the Style's dispose() it still sets constraints by name, role and offset
  const e2 = style.createEditor();
  style.dispose();
  e2.setConstraints([{ type: "MouthWidth", scale: 1.1 }, { type: "KeepSpeech", offset: "style" },
    { type: "MarkerPosition", marker: "chin_C", target: [0, 0, 0], weight: 0.1 }]);
  if (e2.setKeyFrames("style") >= 0 && e2.editFrame(x0, 0, { reports: true }).report.solve.nConstraints === 3) {
    console.log("ok constraints after the style's dispose");
  } else { console.log("FAIL constraints after the style's dispose"); failures++; }
  e2.dispose();
  editor.dispose();
  expect("disposed editor", set([]), Error, names("disposed"));
  console.log(failures === 0 ? "all bad-constraint checks passed" : `${failures} bad-constraint checks failed`);
  process.exitCode = failures === 0 ? 0 : 1;
}

const [mode, ...args] = process.argv.slice(2);
if (mode === "apply" && args.length >= 4 && args.length <= 6) await apply(...args);
else if (mode === "bad" && args.length === 5) await bad(...args);
else if (mode === "constrained" && args.length === 7) await constrained(...args);
else if (mode === "weights" && args.length === 6) await weights(...args);
else if (mode === "weightspace" && args.length === 5) await weightspace(...args);
else if (mode === "cancel" && args.length === 3) await cancel(...args);
else if (mode === "badconstraints" && args.length === 2) await badconstraints(...args);
else { console.error("usage: node test_wasm.mjs apply|bad <cgp_runtime.wasm> ..."); process.exitCode = 2; }
