// The WebAssembly module's test driver, run by tests/python/test_wasm.py (`make test-wasm`) under node:
//   node test_wasm.mjs apply <cgp_runtime.wasm> <style.cgps> <markers.bin> <out.bin> [face.cgpf [float64]]
//       the style applied through bindings/wasm/cgp.mjs by editSequence, checked bit for bit against
//       editFrame frame by frame; written in examples/embed's CGPO format for Python to compare
//   node test_wasm.mjs bad <cgp_runtime.wasm> <style.cgps> <newer.cgps> <damaged.cgps>
//       bad input raises the right exception (prints "ok ..." / "FAIL ..."; exit 1 on a failure)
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

const [mode, ...args] = process.argv.slice(2);
if (mode === "apply" && args.length >= 4 && args.length <= 6) await apply(...args);
else if (mode === "bad" && args.length === 5) await bad(...args);
else { console.error("usage: node test_wasm.mjs apply|bad <cgp_runtime.wasm> ..."); process.exitCode = 2; }
