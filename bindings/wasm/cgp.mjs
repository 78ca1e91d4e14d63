// libcgp's engine runtime in WebAssembly (build-wasm/cgp_runtime.wasm): load a learnt style from its bytes
// and apply it to marker frames, in a browser or under node, with no server.
//
//   import { instantiate } from "./cgp.mjs";
//   const cgp = await instantiate(await fetch("cgp_runtime.wasm"));       // or the module's bytes
//   const style = cgp.loadStyle(new Uint8Array(await (await fetch("sadder.cgps")).arrayBuffer()));
//   const face = cgp.loadFace(faceBytes);                                 // optional: the mesh (a face file)
//   const editor = style.createEditor({ targetNeutral, face });           // Float64Array M x 3, optional
//   const { markers, confidence, vertices } = editor.editSequence(frames); // frames: Float64Array F x M x 3
//   editor.dispose(); face.dispose(); style.dispose();
//
// Errors: a failed runtime call throws CgpError (status: the cgp_status number, statusName, message: the
// runtime's cgp_error text); a wrong argument (type, length) throws TypeError / RangeError naming it before
// the call; a disposed object throws Error("... disposed"). Native memory is freed by dispose() (and, as a
// fallback, when the JavaScript object is garbage-collected); an editor keeps its style and face alive.
// The module is a WASI "reactor" that makes no system calls on this path: the few WASI imports it declares
// are served by a small shim here (stderr to console.error, the clock; the rest report ENOSYS), so no WASI
// implementation is needed in the browser.

const STATUS_NAMES = {
  0: "ok", [-1]: "invalid argument", [-2]: "non-finite value", [-3]: "out of memory", [-4]: "not positive definite",
  [-5]: "no convergence", [-6]: "cancelled", [-7]: "uninitialized options", [-8]: "bad state", [-9]: "I/O error",
  [-10]: "bad format", [-11]: "unsupported version", [-12]: "internal error",
};

export class CgpError extends Error {
  constructor(status, message) {
    super(message);
    this.name = "CgpError";
    this.status = status;
    this.statusName = STATUS_NAMES[status] ?? `status ${status}`;
  }
}

const WASI_ENOSYS = 52;
const WASI_EBADF = 8;

function wasiShim(module, getMemory) {
  const decoder = new TextDecoder();
  let stderrLine = "";
  const view = () => new DataView(getMemory().buffer);
  const impl = {
    fd_write(fd, iovs, iovsLen, nwritten) {
      if (fd !== 1 && fd !== 2) return WASI_EBADF;
      const dv = view();
      let total = 0;
      for (let i = 0; i < iovsLen; i++) {
        const ptr = dv.getUint32(iovs + 8 * i, true), len = dv.getUint32(iovs + 8 * i + 4, true);
        stderrLine += decoder.decode(new Uint8Array(getMemory().buffer, ptr, len));
        total += len;
      }
      const lines = stderrLine.split("\n");
      stderrLine = lines.pop();
      for (const line of lines) console.error(line);
      dv.setUint32(nwritten, total, true);
      return 0;
    },
    proc_exit(code) { throw new Error(`cgp_runtime.wasm called exit(${code})`); },
    clock_time_get(id, precision, out) {
      const ns = BigInt(Math.round((globalThis.performance?.now() ?? Date.now()) * 1e6));
      view().setBigUint64(out, ns, true);
      return 0;
    },
    environ_sizes_get(count, size) { view().setUint32(count, 0, true); view().setUint32(size, 0, true); return 0; },
    environ_get() { return 0; },
    args_sizes_get(count, size) { view().setUint32(count, 0, true); view().setUint32(size, 0, true); return 0; },
    args_get() { return 0; },
  };
  const imports = {};
  for (const imp of WebAssembly.Module.imports(module)) {
    if (imp.kind !== "function") continue;
    imports[imp.module] ??= {};
    imports[imp.module][imp.name] = impl[imp.name] ?? (() => WASI_ENOSYS);
  }
  return imports;
}

async function toModule(source) {
  source = await source; // a promise of any of the below (e.g. fetch(...))
  if (source instanceof WebAssembly.Module) return source;
  if (typeof Response !== "undefined" && source instanceof Response) {
    return WebAssembly.compile(await source.arrayBuffer());
  }
  if (typeof source === "string" || source instanceof URL) {
    return toModule(await fetch(source));
  }
  return WebAssembly.compile(source); // ArrayBuffer or a typed array
}

/** Instantiates cgp_runtime.wasm (a WebAssembly.Module, its bytes, a fetch Response, a URL, or a promise of
 * one of them). */
export async function instantiate(source) {
  const module = await toModule(source);
  let memory = null;
  const instance = await WebAssembly.instantiate(module, wasiShim(module, () => memory));
  memory = instance.exports.memory;
  if (instance.exports._initialize) instance.exports._initialize();
  return new CgpRuntime(instance.exports);
}

const finalizer = typeof FinalizationRegistry !== "undefined"
  ? new FinalizationRegistry((release) => release()) : null;

export class CgpRuntime {
  constructor(exports) {
    this._x = exports;
    this._errSize = exports.cgp_wasm_error_size();
    this._errMsg = exports.cgp_wasm_error_msg_offset();
  }

  /** "major.minor.patch" of the runtime in the module. */
  get version() { return this._cstring(this._x.cgp_version_string()); }

  /** Loads a style from the bytes of a .cgps file (Uint8Array or ArrayBuffer). */
  loadStyle(bytes) {
    if (bytes instanceof ArrayBuffer) bytes = new Uint8Array(bytes);
    if (!(bytes instanceof Uint8Array)) throw new TypeError("loadStyle(bytes): bytes must be a Uint8Array or ArrayBuffer");
    const x = this._x;
    const data = this._alloc(Math.max(bytes.length, 1));
    const out = this._alloc(4);
    const err = this._alloc(this._errSize);
    try {
      this._u8().set(bytes, data);
      this._check(x.cgp_style_load_memory(data, bytes.length, 0, out, err), err);
      return new Style(this, this._u32()[out >> 2]);
    } finally {
      x.free(data); x.free(out); x.free(err);
    }
  }

  /** Loads a face file (the rest mesh's precomputed deformer basis, written by the authoring library's
   * cgp_face_save) from its bytes: what an editor deforms the mesh with. */
  loadFace(bytes) {
    if (bytes instanceof ArrayBuffer) bytes = new Uint8Array(bytes);
    if (!(bytes instanceof Uint8Array)) throw new TypeError("loadFace(bytes): bytes must be a Uint8Array or ArrayBuffer");
    const x = this._x;
    const data = this._alloc(Math.max(bytes.length, 1));
    const out = this._alloc(4);
    const err = this._alloc(this._errSize);
    try {
      this._u8().set(bytes, data);
      this._check(x.cgp_face_load_memory(data, bytes.length, 0, out, err), err);
      return new Face(this, this._u32()[out >> 2]);
    } finally {
      x.free(data); x.free(out); x.free(err);
    }
  }

  // ---- memory helpers (views are made afresh after every allocation: a grown memory detaches old ones) ----
  _u8() { return new Uint8Array(this._x.memory.buffer); }
  _u32() { return new Uint32Array(this._x.memory.buffer); }
  _f64() { return new Float64Array(this._x.memory.buffer); }
  _alloc(bytes) {
    const p = this._x.malloc(bytes);
    if (!p) throw new CgpError(-3, `out of memory (${bytes} bytes in the WebAssembly heap)`);
    return p;
  }
  _cstring(p) {
    const u8 = this._u8();
    let end = p;
    while (u8[end] !== 0) end++;
    return new TextDecoder().decode(u8.subarray(p, end));
  }
  _check(status, err) {
    if (status === 0) return;
    const message = this._cstring(err + this._errMsg) || STATUS_NAMES[status] || `status ${status}`;
    throw new CgpError(status, message);
  }
}

export class Face {
  constructor(rt, ptr) {
    this._rt = rt;
    this._ptr = ptr;
    this._refs = 1; // this object + one per live editor
    this._disposed = false;
    this._token = {};
    finalizer?.register(this, () => rt._x.cgp_face_destroy(ptr), this._token);
  }
  _live() {
    if (this._disposed) throw new Error("Face: disposed");
    return this._ptr;
  }
  _release() {
    if (--this._refs === 0) {
      finalizer?.unregister(this._token);
      this._rt._x.cgp_face_destroy(this._ptr);
    }
  }
  /** Vertices of the rest mesh. */
  get vertexCount() { return this._rt._x.cgp_face_n_vertices(this._live()); }
  get markerCount() { return this._rt._x.cgp_face_n_markers(this._live()); }
  /** Frees the face (deferred while editors made with it are alive). Calling it twice is fine. */
  dispose() {
    if (this._disposed) return;
    this._disposed = true;
    this._release();
  }
}

export class Style {
  constructor(rt, ptr) {
    this._rt = rt;
    this._ptr = ptr;
    this._refs = 1; // this object + one per live editor
    this._disposed = false;
    this._token = {};
    finalizer?.register(this, () => rt._x.cgp_style_destroy(ptr), this._token);
  }

  _live() {
    if (this._disposed) throw new Error("Style: disposed");
    return this._ptr;
  }
  _release() {
    if (--this._refs === 0) {
      finalizer?.unregister(this._token);
      this._rt._x.cgp_style_destroy(this._ptr);
    }
  }

  /** M, the markers of the style's layout (a frame is M x 3 numbers). */
  get markerCount() { return this._rt._x.cgp_style_n_markers(this._live()); }
  get fps() { return this._rt._x.cgp_style_fps(this._live()); }
  get guardEnabled() { return this._rt._x.cgp_style_guard_enabled(this._live()) !== 0; }
  /** The marker layout (names, regions, roles) as JSON text; "" when none was saved. */
  get layoutJson() { return this._rt._cstring(this._rt._x.cgp_style_layout_json(this._live())); }
  /** The source face's neutral markers, M x 3 (a copy). */
  get sourceNeutral() {
    const p = this._rt._x.cgp_style_source_neutral(this._live());
    return this._rt._f64().slice(p >> 3, (p >> 3) + this.markerCount * 3);
  }

  /** An editor applying this style. targetNeutral: Float64Array M x 3 of the face being edited (omitted:
   * the style's own face). face: a Face from cgp.loadFace (omitted: markers only). vertexType: "float32"
   * (default, as engines and WebGL want) or "float64". useGuard: true / false, or omitted for the style's. */
  createEditor({ targetNeutral = null, useGuard = null, face = null, vertexType = "float32" } = {}) {
    const rt = this._rt, x = rt._x, m = this.markerCount;
    if (targetNeutral !== null) checkFloat64(targetNeutral, "targetNeutral", m * 3, "M x 3");
    if (face !== null && !(face instanceof Face)) throw new TypeError("face must be a Face (cgp.loadFace)");
    if (face !== null && face._rt !== rt) throw new TypeError("face belongs to another instance of the module");
    if (vertexType !== "float32" && vertexType !== "float64") {
      throw new TypeError(`vertexType must be "float32" or "float64", not ${JSON.stringify(vertexType)}`);
    }
    const guard = useGuard === null ? -1 : useGuard ? 1 : 0;
    const facePtr = face === null ? 0 : face._live();
    const tn = targetNeutral ? rt._alloc(m * 24) : 0;
    const out = rt._alloc(4);
    const err = rt._alloc(rt._errSize);
    try {
      if (tn) rt._f64().set(targetNeutral, tn >> 3);
      rt._check(x.cgp_wasm_editor_create(this._ptr, facePtr, tn, guard, vertexType === "float32" ? 1 : 0, out, err), err);
      this._refs++;
      if (face) face._refs++;
      return new Editor(this, face, rt._u32()[out >> 2], m, vertexType);
    } finally {
      if (tn) x.free(tn);
      x.free(out); x.free(err);
    }
  }

  /** Frees the style (deferred while editors made from it are alive). Calling it twice is fine. */
  dispose() {
    if (this._disposed) return;
    this._disposed = true;
    this._release();
  }
}

function checkFloat64(a, name, length, shape) {
  if (!(a instanceof Float64Array)) throw new TypeError(`${name} must be a Float64Array`);
  if (length !== null && a.length !== length) {
    throw new RangeError(`${name} must hold ${shape} = ${length} numbers, not ${a.length}`);
  }
}

export class Editor {
  constructor(style, face, ptr, markers, vertexType) {
    this._style = style;
    this._face = face;
    this._rt = style._rt;
    this._ptr = ptr;
    this._m = markers;
    this._n = this._rt._x.cgp_editor_n_vertices(ptr);
    this._V = vertexType === "float32" ? Float32Array : Float64Array;
    this._buf = 0;      // one WebAssembly-heap block reused across calls: in, out, confidence, vertices, error
    this._bufFrames = 0;
    this._disposed = false;
    this._token = {};
    const rt = this._rt;
    const state = { buf: 0 };
    this._state = state;
    finalizer?.register(this, () => {
      rt._x.cgp_editor_destroy(ptr);
      if (state.buf) rt._x.free(state.buf);
      style._release();
      face?._release();
    }, this._token);
  }

  get markerCount() { return this._m; }
  /** Vertices of the mesh each frame gives (0 without a face). */
  get vertexCount() { return this._n; }

  /** One frame: markers Float64Array M x 3 -> { markers (a new Float64Array), confidence, vertices (a new
   * Float32Array / Float64Array n x 3 with a face and mesh !== false, else null) }. */
  editFrame(markers, frame = 0, { mesh = true } = {}) {
    checkFloat64(markers, "markers", this._m * 3, "M x 3");
    if (!Number.isInteger(frame)) throw new TypeError("frame must be an integer");
    const r = this._run(markers, 1, mesh, (x, ptr, inp, out, verts, conf, err) =>
      x.cgp_editor_edit_frame(ptr, BigInt(frame), inp, out, verts, conf, 0, err));
    return { markers: r.markers, confidence: r.confidence[0], vertices: r.vertices };
  }

  /** `frames` = markers.length / (M x 3) frames at once; frame i has index firstFrame + i (>= 0).
   * Returns { markers: Float64Array F x M x 3, confidence: Float64Array F, vertices: F x n x 3 or null };
   * equal to editFrame frame by frame, bit for bit. */
  editSequence(markers, { firstFrame = 0, mesh = true } = {}) {
    checkFloat64(markers, "markers", null);
    const per = this._m * 3;
    if (markers.length % per !== 0) {
      throw new RangeError(`markers must hold frames x M x 3 numbers (a multiple of ${per}), not ${markers.length}`);
    }
    if (!Number.isInteger(firstFrame)) throw new TypeError("firstFrame must be an integer");
    const frames = markers.length / per;
    return this._run(markers, frames, mesh, (x, ptr, inp, out, verts, conf, err) =>
      x.cgp_editor_edit_sequence(ptr, BigInt(firstFrame), frames, inp, out, verts, conf, 0, 1, err));
  }

  _run(markers, frames, mesh, call) {
    if (this._disposed) throw new Error("Editor: disposed");
    const rt = this._rt, x = rt._x;
    const withMesh = mesh !== false && this._n > 0;
    const n = frames * this._m * 3, nv = withMesh ? frames * this._n * 3 : 0;
    const vBytes = this._V.BYTES_PER_ELEMENT;
    if (frames > this._bufFrames || !this._buf) {
      if (this._buf) x.free(this._buf);
      this._buf = 0;
      this._bufFrames = 0;
      this._state.buf = 0;
      const f = Math.max(frames, 1);
      this._buf = rt._alloc(f * ((2 * this._m * 3 + 1) * 8 + this._n * 3 * vBytes) + rt._errSize + 8);
      this._bufFrames = f;
      this._state.buf = this._buf;
    }
    const F = this._bufFrames;
    const inp = this._buf, out = inp + F * this._m * 24, conf = out + F * this._m * 24, verts = conf + F * 8;
    const err = verts + ((F * this._n * 3 * vBytes + 7) & ~7);
    rt._f64().set(markers, inp >> 3);
    rt._check(call(x, this._ptr, inp, out, withMesh ? verts : 0, conf, err), err);
    const f64 = rt._f64();
    const vertices = withMesh
      ? new this._V(x.memory.buffer, verts, nv).slice() : null;
    return { markers: f64.slice(out >> 3, (out >> 3) + n), confidence: f64.slice(conf >> 3, (conf >> 3) + frames), vertices };
  }

  /** Frees the editor (and its hold on the style and face). Calling it twice is fine. */
  dispose() {
    if (this._disposed) return;
    this._disposed = true;
    finalizer?.unregister(this._token);
    this._rt._x.cgp_editor_destroy(this._ptr);
    if (this._buf) this._rt._x.free(this._buf);
    this._buf = 0;
    this._style._release();
    this._face?._release();
  }
}
