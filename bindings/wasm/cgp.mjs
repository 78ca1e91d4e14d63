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
// Constraints are the cgp.constraints JSON objects Python writes (cgp.constraints_to_json) and the studio page
// sends: editor.setConstraints([{ type: "MouthWidth", scale: 1.2 }, { type: "EyeOpenness", side: "left",
// scale: 0.7, weight: 2, frames: [0, 40] }, { type: "MarkerPosition", marker: "chin_C", target: [x, y, z] }]).
// Sequence calls take { reports: true } (per-frame confidence, guard, variance, novelty and the solver's
// residuals, weights, met flags), progress(fractionDone) (a true return cancels) and an AbortSignal `signal`;
// a cancelled call throws CgpError with status -6 ("cancelled"). The weights path: cgp.createRig({ neutral,
// deltas, lower, upper }), editor.setRig(rig), editor.setWeightSpace("weights"), editor.editSequenceWeights(weights).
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

// CGP_WEIGHT_SPACE_* of cgp.h by the names Python uses (cgp.weight_space)
const WEIGHT_SPACES = Object.freeze({ style: -1, markers: 0, weights: 1, both: 2 });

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

// The module's own import (bindings/wasm/cgp_wasm.c): cgp.progress(token, fractionDone) -> non-zero stops.
function wasiShim(module, getMemory, host) {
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
    imports[imp.module][imp.name] = imp.module === "cgp"
      ? (host[imp.name] ?? (() => { throw new Error(`cgp_runtime.wasm imports cgp.${imp.name}, unknown to cgp.mjs`); }))
      : (impl[imp.name] ?? (() => WASI_ENOSYS));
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
  let memory = null, runtime = null;
  const host = { progress: (token, fraction) => runtime._onProgress(token, fraction) };
  const instance = await WebAssembly.instantiate(module, wasiShim(module, () => memory, host));
  memory = instance.exports.memory;
  if (instance.exports._initialize) instance.exports._initialize();
  runtime = new CgpRuntime(instance.exports);
  return runtime;
}

// cgp_wasm_layout's order (bindings/wasm/cgp_wasm.c)
const LAYOUT_FIELDS = ["reportSize", "confidence", "guardFactor", "variance", "novelty", "method", "iterations",
  "rounds", "nConstraints", "nFixed", "allMet", "blend", "objective", "weight", "residual", "tolerance", "active",
  "exact", "met", "requested", "rigReportSize", "rigResidual", "rigIterations", "paramsSize", "maxConstraints"];
const SOLVER_METHODS = ["lm", "slsqp", "hard", "closed_form", "none"];
const FRAME_END = 0x7fffffffffffffffn; // CGP_FRAME_END
const KIND = { KeepSpeech: 0, KeepExpression: 1 };
// The presets' layout roles (cgp.constraints: MouthWidth, MouthHeight, EyeOpenness, BrowHeight)
const ROLE_PAIRS = {
  MouthWidth: () => ["mouth_corner_left", "mouth_corner_right"],
  MouthHeight: () => ["upper_lip_inner", "lower_lip_inner"],
  EyeOpenness: (side) => [`eye_upper_${side}`, `eye_lower_${side}`],
  BrowHeight: (side) => [`brow_${side}`, `eye_upper_${side}`],
};

const finalizer = typeof FinalizationRegistry !== "undefined"
  ? new FinalizationRegistry((release) => release()) : null;

export class CgpRuntime {
  constructor(exports) {
    this._x = exports;
    this._errSize = exports.cgp_wasm_error_size();
    this._errMsg = exports.cgp_wasm_error_msg_offset();
    const p = this._alloc(4 * LAYOUT_FIELDS.length);
    const n = exports.cgp_wasm_layout(p, LAYOUT_FIELDS.length);
    const u32 = this._u32();
    this._layout = Object.fromEntries(LAYOUT_FIELDS.slice(0, n).map((k, i) => [k, u32[(p >> 2) + i]]));
    exports.free(p);
    if (n !== LAYOUT_FIELDS.length) throw new Error("cgp_runtime.wasm is older than cgp.mjs (cgp_wasm_layout)");
    this._progress = new Map(); // token -> the running call's state (the module calls back through cgp.progress)
    this._nextToken = 1;
  }

  _onProgress(token, fraction) {
    const st = this._progress.get(token);
    if (!st) return 0;
    try {
      if (st.signal?.aborted) return 1;
      return st.progress && st.progress(fraction) === true ? 1 : 0;
    } catch (e) { // a callback's exception stops the call and is rethrown after it
      st.error = e;
      return 1;
    }
  }

  /** A blendshape rig seen at the markers for the weights path: neutral Float64Array M x 3, deltas
   * Float64Array K x M x 3 (each shape's marker offsets), lower / upper Float64Array K (omitted: 0 / 1). */
  createRig({ neutral, deltas, lower = null, upper = null } = {}) {
    checkFloat64(neutral, "neutral", null);
    if (neutral.length === 0 || neutral.length % 3 !== 0) throw new RangeError("neutral must hold M x 3 numbers (M >= 1)");
    checkFloat64(deltas, "deltas", null);
    const per = neutral.length;
    if (deltas.length === 0 || deltas.length % per !== 0) {
      throw new RangeError(`deltas must hold K x M x 3 numbers (a multiple of ${per}), not ${deltas.length}`);
    }
    const K = deltas.length / per;
    if (lower !== null) checkFloat64(lower, "lower", K, "K");
    if (upper !== null) checkFloat64(upper, "upper", K, "K");
    const x = this._x;
    const blocks = [neutral, deltas, lower, upper].map((a) => (a ? this._put(a) : 0));
    const out = this._alloc(4), err = this._alloc(this._errSize);
    try {
      this._check(x.cgp_rig_create(K, per / 3, blocks[1], blocks[0], blocks[2], blocks[3], 0, out, err), err);
      return new Rig(this, this._u32()[out >> 2]);
    } finally {
      for (const b of blocks) if (b) x.free(b);
      x.free(out); x.free(err);
    }
  }

  _put(a) { // a copy of a Float64Array in the WebAssembly heap (the caller frees it)
    const p = this._alloc(Math.max(a.length * 8, 8));
    this._f64().set(a, p >> 3);
    return p;
  }

  /** "major.minor.patch" of the runtime in the module. */
  get version() { return this._cstring(this._x.cgp_version_string()); }

  /** Loads a style from the bytes of a .cgps file (Uint8Array or ArrayBuffer). */
  loadStyle(bytes) { return new Style(this, this._loadMemory(bytes, "loadStyle", this._x.cgp_style_load_memory)); }

  /** Loads a face file (the rest mesh's precomputed deformer basis, written by the authoring library's
   * cgp_face_save) from its bytes: what an editor deforms the mesh with. */
  loadFace(bytes) { return new Face(this, this._loadMemory(bytes, "loadFace", this._x.cgp_face_load_memory)); }

  _loadMemory(bytes, what, load) { // cgp_*_load_memory of a file's bytes -> the new object's pointer
    if (bytes instanceof ArrayBuffer) bytes = new Uint8Array(bytes);
    if (!(bytes instanceof Uint8Array)) throw new TypeError(`${what}(bytes): bytes must be a Uint8Array or ArrayBuffer`);
    const x = this._x;
    const data = this._alloc(Math.max(bytes.length, 1));
    const out = this._alloc(4);
    const err = this._alloc(this._errSize);
    try {
      this._u8().set(bytes, data);
      this._check(load(data, bytes.length, 0, out, err), err);
      return this._u32()[out >> 2];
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

// A runtime object owned by JavaScript: freed by dispose() once no editor holds it (editors take a reference),
// or, as a fallback, when garbage-collected.
class Owned {
  constructor(rt, ptr, destroy, name) {
    this._rt = rt;
    this._ptr = ptr;
    this._name = name;
    this._destroy = destroy;
    this._refs = 1; // this object + one per editor holding it
    this._disposed = false;
    this._token = {};
    finalizer?.register(this, () => destroy(ptr), this._token);
  }
  _live() {
    if (this._disposed) throw new Error(`${this._name}: disposed`);
    return this._ptr;
  }
  _release() {
    if (--this._refs === 0) {
      finalizer?.unregister(this._token);
      this._destroy(this._ptr);
    }
  }
  /** Frees it (deferred while editors hold it). Calling it twice is fine. */
  dispose() {
    if (this._disposed) return;
    this._disposed = true;
    this._release();
  }
}

export class Face extends Owned {
  constructor(rt, ptr) { super(rt, ptr, (p) => rt._x.cgp_face_destroy(p), "Face"); }
  /** Vertices of the rest mesh. */
  get vertexCount() { return this._rt._x.cgp_face_n_vertices(this._live()); }
  get markerCount() { return this._rt._x.cgp_face_n_markers(this._live()); }
}

export class Rig extends Owned {
  constructor(rt, ptr) { super(rt, ptr, (p) => rt._x.cgp_rig_destroy(p), "Rig"); }
  /** K, the rig's shapes (a frame of weights is K numbers). */
  get shapeCount() { return this._rt._x.cgp_rig_n_shapes(this._live()); }
  get markerCount() { return this._rt._x.cgp_rig_n_markers(this._live()); }
}

export class Style extends Owned {
  constructor(rt, ptr) { super(rt, ptr, (p) => rt._x.cgp_style_destroy(p), "Style"); }

  /** M, the markers of the style's layout (a frame is M x 3 numbers). */
  get markerCount() { return this._rt._x.cgp_style_n_markers(this._live()); }
  get fps() { return this._rt._x.cgp_style_fps(this._live()); }
  get guardEnabled() { return this._rt._x.cgp_style_guard_enabled(this._live()) !== 0; }
  /** The marker layout (names, regions, roles) as JSON text; "" when none was saved. */
  get layoutJson() { return this._rt._cstring(this._rt._x.cgp_style_layout_json(this._live())); }
  /** The layout's marker names, roles and the region model's regions (from layoutJson; empty when the style
   * was saved without a layout). */
  get layout() { this._live(); return this._layout(); }

  // The getters' bodies without the disposed check: an editor keeps its style's native object alive after the
  // Style's dispose(), and its setConstraints still reads the layout, mean edit and regions through them.
  _layout() {
    if (!this._layoutCache) {
      const text = this._rt._cstring(this._rt._x.cgp_style_layout_json(this._ptr));
      let meta = {};
      try { meta = text ? JSON.parse(text) : {}; } catch { meta = {}; }
      const lay = meta && typeof meta.layout === "object" && meta.layout ? meta.layout : (meta || {});
      const names = Array.isArray(lay.names) ? lay.names.map(String) : [];
      const roles = lay.roles && typeof lay.roles === "object" ? { ...lay.roles } : {};
      this._layoutCache = { names, roles, regionNames: Array.isArray(meta.region_names) ? meta.region_names : null };
    }
    return this._layoutCache;
  }

  /** The style's mean edit (its GP's mean over the editing pairs; the offset of KeepSpeech({offset: "style"})). */
  get meanEdit() { this._live(); return this._meanEdit(); }

  _meanEdit() {
    const rt = this._rt, x = rt._x;
    const gp = x.cgp_style_gp(this._ptr);
    const d = x.cgp_gp_d_out(gp);
    const out = rt._alloc(Math.max(d, 1) * 8), err = rt._alloc(rt._errSize);
    try {
      rt._check(x.cgp_gp_mean_edit(gp, out, d, err), err);
      return rt._f64().slice(out >> 3, (out >> 3) + d);
    } finally { x.free(out); x.free(err); }
  }

  /** R, the regions of the style's region model. */
  get regionCount() { this._live(); return this._regionCount(); }

  _regionCount() {
    const rt = this._rt, x = rt._x;
    const out = rt._alloc(4), err = rt._alloc(rt._errSize);
    try {
      rt._check(x.cgp_region_model_shape(x.cgp_style_region_model(this._ptr), 0, out, 0, err), err);
      return rt._u32()[out >> 2];
    } finally { x.free(out); x.free(err); }
  }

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
    this._buf = 0;      // one WebAssembly-heap block reused across calls (inputs, outputs, reports, error)
    this._bufBytes = 0;
    this._rig = null;   // the Rig set (weights path)
    this._k = 0;
    this._kinds = [];
    this._disposed = false;
    this._token = {};
    const rt = this._rt;
    const state = { buf: 0, list: 0, rig: null };
    this._state = state;
    finalizer?.register(this, () => {
      rt._x.cgp_editor_destroy(ptr);
      if (state.buf) rt._x.free(state.buf);
      if (state.list) rt._x.cgp_constraints_destroy(state.list);
      state.rig?._release();
      style._release();
      face?._release();
    }, this._token);
  }

  get markerCount() { return this._m; }
  /** Vertices of the mesh each frame gives (0 without a face). */
  get vertexCount() { return this._n; }
  /** The type of each constraint set (setConstraints), in order: the reports' arrays are indexed so. */
  get constraintKinds() { return this._kinds.slice(); }

  /** The constraints applied to every later frame: an array of cgp.constraints JSON objects (Python's
   * constraints_to_json entries; the studio page's), or null / [] for none. Marker names and roles come from
   * the style's layout. On an error (TypeError / RangeError naming constraints[i], or CgpError from the
   * runtime's checks) the previous constraints stay. */
  setConstraints(constraints) {
    const rt = this._rt, x = rt._x;
    this._live();
    if (constraints !== null && constraints !== undefined && !Array.isArray(constraints)) {
      throw new TypeError("constraints must be an array of constraint objects (or null)");
    }
    const list = constraints ?? [];
    const out = rt._alloc(4), err = rt._alloc(rt._errSize);
    let c = 0;
    try {
      if (list.length) {
        rt._check(x.cgp_constraints_create(0, out, err), err);
        c = rt._u32()[out >> 2];
        list.forEach((item, i) => addConstraint(this._style, this._m, c, item, `constraints[${i}]`, err));
      }
      rt._check(x.cgp_editor_set_constraints(this._ptr, c, err), err);
    } catch (e) {
      if (c) x.cgp_constraints_destroy(c);
      throw e;
    } finally {
      x.free(out); x.free(err);
    }
    if (this._state.list) x.cgp_constraints_destroy(this._state.list);
    this._state.list = c;
    this._kinds = list.map((item) => item.type);
  }

  /** Key frames kept exactly (cgp_editor_set_key_frames): "style" for the style's own edited frames (for a
   * sequence on the style's own face: what Python's StyleModel.apply(key_frames=True) and the studio's Apply
   * style on the style learnt there do), or null for none. Returns how many there are. */
  setKeyFrames(keys) {
    const rt = this._rt, x = rt._x;
    this._live();
    if (keys !== null && keys !== "style") throw new TypeError('setKeyFrames(keys): keys must be "style" or null');
    const s = this._style._ptr; // alive while this editor is, whether or not the Style was disposed
    const n = keys === null ? 0 : x.cgp_style_n_key_frames(s);
    const err = rt._alloc(rt._errSize);
    try { // the style's own arrays: borrowed, alive as long as the style, which this editor holds
      rt._check(x.cgp_editor_set_key_frames(this._ptr, n, n ? x.cgp_style_key_frames(s) : 0,
        n ? x.cgp_style_key_markers(s) : 0, err), err);
    } finally { x.free(err); }
    return n;
  }

  /** The weights path: frames of a rig's weights in and out (editSequenceWeights). rig: a Rig of the
   * style's M markers (cgp.createRig; create the editor with targetNeutral = the rig's neutral), or null to
   * remove it. sparsity / smooth >= 0 as Python's Editor.set_rig. The editor keeps the rig alive. */
  setRig(rig, { sparsity = 0, smooth = 0 } = {}) {
    const rt = this._rt, x = rt._x;
    this._live();
    if (rig !== null && !(rig instanceof Rig)) throw new TypeError("rig must be a Rig (cgp.createRig) or null");
    if (rig !== null && rig._rt !== rt) throw new TypeError("rig belongs to another instance of the module");
    for (const [name, v] of [["sparsity", sparsity], ["smooth", smooth]]) {
      if (typeof v !== "number") throw new TypeError(`${name} must be a number`);
    }
    const err = rt._alloc(rt._errSize);
    try {
      rt._check(x.cgp_wasm_editor_set_rig(this._ptr, rig === null ? 0 : rig._live(), sparsity, smooth, err), err);
    } finally { x.free(err); }
    if (rig) rig._refs++;
    this._state.rig?._release();
    this._state.rig = rig;
    this._k = rig ? rig.shapeCount : 0;
  }

  /** The space editFrameWeights / editSequenceWeights edit in (cgp_editor_set_weight_space; Python's
   * Editor.set_weight_space and StyleModel.apply(space=...)): "style" or null, the style's saved choice (the
   * default); "markers", the edited markers solved back to weights by the rig; "weights", the style's
   * weight-space GP at the input weights; "both", the markers solved toward that prediction. "weights" and
   * "both" need a style learnt on a rig take (CgpError status -8, bad state, otherwise) with the rig's shape count
   * (checked here and by setRig); on an error the editor keeps its previous space. */
  setWeightSpace(space = null) {
    const rt = this._rt, x = rt._x;
    this._live();
    const known = typeof space === "string" && Object.hasOwn(WEIGHT_SPACES, space);
    if (space !== null && !known) {
      throw new RangeError(`space must be one of ${Object.keys(WEIGHT_SPACES).join(", ")} or null, not ${String(space)}`);
    }
    const err = rt._alloc(rt._errSize);
    try {
      rt._check(x.cgp_editor_set_weight_space(this._ptr, known ? WEIGHT_SPACES[space] : -1, err), err);
    } finally { x.free(err); }
  }

  /** One frame: markers Float64Array M x 3 -> { markers (a new Float64Array), confidence, vertices (a new
   * Float32Array / Float64Array n x 3 with a face and mesh !== false, else null), report (with
   * reports: true) }. */
  editFrame(markers, frame = 0, { mesh = true, reports = false } = {}) {
    checkFloat64(markers, "markers", this._m * 3, "M x 3");
    if (!Number.isInteger(frame)) throw new TypeError("frame must be an integer");
    const r = this._run({ input: markers, frames: 1, mesh, reports }, (x, ptr, b) =>
      x.cgp_editor_edit_frame(ptr, BigInt(frame), b.inp, b.out, b.verts, b.conf, b.reports, b.err));
    return { markers: r.markers, confidence: r.confidence[0], vertices: r.vertices, report: r.reports?.[0] ?? null };
  }

  /** `frames` = markers.length / (M x 3) frames at once; frame i has index firstFrame + i (>= 0).
   * Returns { markers: Float64Array F x M x 3, confidence: Float64Array F, vertices: F x n x 3 or null,
   * reports: an array of F reports with reports: true, else null }; equal to editFrame frame by frame, bit for
   * bit. progress(fractionDone): called between blocks of 256 frames, a true return cancels; signal: an
   * AbortSignal checked there too. A cancelled call throws CgpError status -6. */
  editSequence(markers, { firstFrame = 0, mesh = true, reports = false, progress = null, signal = null } = {}) {
    checkFloat64(markers, "markers", null);
    const per = this._m * 3;
    if (markers.length % per !== 0) {
      throw new RangeError(`markers must hold frames x M x 3 numbers (a multiple of ${per}), not ${markers.length}`);
    }
    if (!Number.isInteger(firstFrame)) throw new TypeError("firstFrame must be an integer");
    const frames = markers.length / per;
    return this._run({ input: markers, frames, mesh, reports, progress, signal }, (x, ptr, b) =>
      x.cgp_editor_edit_sequence(ptr, BigInt(firstFrame), frames, b.inp, b.out, b.verts, b.conf, b.reports, 1, b.err));
  }

  /** One frame of weights (the rig set by setRig): weights Float64Array K -> { weights (within the rig's
   * bounds), markers, confidence, vertices, report (with reports: true; report.rig: the weight solve's) }. */
  editFrameWeights(weights, frame = 0, { mesh = false, reports = false } = {}) {
    this._needRig("editFrameWeights");
    checkFloat64(weights, "weights", this._k, "K");
    if (!Number.isInteger(frame)) throw new TypeError("frame must be an integer");
    const r = this._run({ input: weights, frames: 1, mesh, reports, weightsPath: true }, (x, ptr, b) =>
      x.cgp_editor_edit_frame_weights(ptr, BigInt(frame), b.inp, b.wout, b.out, b.verts, b.conf, b.reports,
        b.rigReports, b.err));
    return { weights: r.weights, markers: r.markers, confidence: r.confidence[0], vertices: r.vertices,
      report: r.reports?.[0] ?? null };
  }

  /** Frames of weights (Float64Array F x K) through the rig, the edit and back: { weights F x K, markers
   * F x M x 3, confidence F, vertices (mesh: true) or null, reports }; options as editSequence's. */
  editSequenceWeights(weights, { firstFrame = 0, mesh = false, reports = false, progress = null, signal = null } = {}) {
    this._needRig("editSequenceWeights");
    checkFloat64(weights, "weights", null);
    if (weights.length % this._k !== 0) {
      throw new RangeError(`weights must hold frames x K numbers (a multiple of ${this._k}), not ${weights.length}`);
    }
    if (!Number.isInteger(firstFrame)) throw new TypeError("firstFrame must be an integer");
    const frames = weights.length / this._k;
    return this._run({ input: weights, frames, mesh, reports, progress, signal, weightsPath: true }, (x, ptr, b) =>
      x.cgp_editor_edit_sequence_weights(ptr, BigInt(firstFrame), frames, b.inp, b.wout, b.out, b.verts, b.conf,
        b.reports, b.rigReports, 1, b.err));
  }

  _live() {
    if (this._disposed) throw new Error("Editor: disposed");
    this._notReentered();
    return this._ptr;
  }

  // From inside its own progress callback the editor takes no call: an edit would overwrite (or free) the
  // running call's input and output block, a setter change what it uses, dispose free it (status -8, as C's).
  _notReentered() {
    if (this._running) {
      throw new CgpError(-8, "Editor: called from its own progress callback while a sequence call runs on it " +
                             "(use another editor)");
    }
  }

  _needRig(what) {
    this._live();
    if (!this._k) throw new Error(`${what} needs a rig: call setRig(rig) first`);
  }

  // One native call on the editor's reusable block: the input frames in, the outputs copied out.
  _run({ input, frames, mesh, reports = false, progress = null, signal = null, weightsPath = false }, call) {
    this._live();
    if (progress !== null && typeof progress !== "function") throw new TypeError("progress must be a function");
    if (signal !== null && typeof signal?.aborted !== "boolean") throw new TypeError("signal must be an AbortSignal");
    if (signal?.aborted) throw new CgpError(-6, "cancelled before the call (the AbortSignal was aborted)");
    const rt = this._rt, x = rt._x, L = rt._layout;
    const withMesh = mesh !== false && this._n > 0;
    const nm = frames * this._m * 3, nv = withMesh ? frames * this._n * 3 : 0, nk = weightsPath ? frames * this._k : 0;
    const up8 = (v) => (v + 7) & ~7;
    const sizes = [input.length * 8, nm * 8, nk * 8, frames * 8, up8(nv * this._V.BYTES_PER_ELEMENT),
      reports ? up8(frames * L.reportSize) : 0, reports && weightsPath ? up8(frames * L.rigReportSize) : 0,
      up8(rt._errSize), up8(rt._errSize)]; // the call's error, and the progress reset's (kept apart)
    const total = sizes.reduce((a, b) => a + b, 0);
    if (total > this._bufBytes || !this._buf) {
      if (this._buf) x.free(this._buf);
      this._buf = 0;
      this._bufBytes = 0;
      this._state.buf = 0;
      this._buf = rt._alloc(total);
      this._bufBytes = total;
      this._state.buf = this._buf;
    }
    const at = [];
    sizes.reduce((p, n) => { at.push(p); return p + n; }, this._buf);
    const b = { inp: at[0], out: at[1], wout: at[2], conf: at[3], verts: withMesh ? at[4] : 0,
      reports: reports ? at[5] : 0, rigReports: reports && weightsPath ? at[6] : 0, err: at[7], err2: at[8] };
    rt._f64().set(input, b.inp >> 3);
    const watch = progress !== null || signal !== null;
    const token = watch ? rt._nextToken++ : 0;
    const st = { progress, signal, error: null };
    let status;
    try {
      if (watch) {
        rt._progress.set(token, st);
        rt._check(x.cgp_wasm_editor_set_progress(this._ptr, token, b.err), b.err);
      }
      this._running = true;
      try { status = call(x, this._ptr, b); } finally { this._running = false; }
    } finally {
      if (watch) {
        x.cgp_wasm_editor_set_progress(this._ptr, 0, b.err2);
        rt._progress.delete(token);
      }
    }
    if (st.error !== null) throw st.error;
    rt._check(status, b.err);
    const f64 = rt._f64();
    const vertices = withMesh ? new this._V(x.memory.buffer, b.verts, nv).slice() : null;
    const result = { markers: f64.slice(b.out >> 3, (b.out >> 3) + nm),
      confidence: f64.slice(b.conf >> 3, (b.conf >> 3) + frames), vertices,
      reports: reports ? readReports(rt, b.reports, b.rigReports, frames) : null };
    if (weightsPath) result.weights = f64.slice(b.wout >> 3, (b.wout >> 3) + nk);
    return result;
  }

  /** Frees the editor (and its hold on the style, face, rig and constraints). Calling it twice is fine. */
  dispose() {
    if (this._disposed) return;
    this._notReentered();
    this._disposed = true;
    finalizer?.unregister(this._token);
    this._rt._x.cgp_editor_destroy(this._ptr);
    if (this._buf) this._rt._x.free(this._buf);
    this._buf = 0;
    if (this._state.list) this._rt._x.cgp_constraints_destroy(this._state.list);
    this._state.list = 0;
    this._state.rig?._release();
    this._state.rig = null;
    this._style._release();
    this._face?._release();
  }
}

// ---- constraints: the cgp.constraints JSON objects onto the runtime's list ----

function markerIndex(style, M, m, where) {
  if (Number.isInteger(m)) {
    if (m < 0 || m >= M) throw new RangeError(`${where} = ${m} is not a marker index in [0, ${M})`);
    return m;
  }
  if (typeof m !== "string") throw new TypeError(`${where} must be a marker name or index`);
  const names = style._layout().names;
  const i = names.indexOf(m);
  if (i < 0) throw new RangeError(`${where}: unknown marker '${m}' (the style's layout has ${names.length} names)`);
  return i;
}

function roleIndex(style, M, role, where) {
  const roles = style._layout().roles;
  const name = roles[role];
  if (name === undefined) {
    const known = Object.keys(roles).sort();
    throw new RangeError(`${where}: the marker layout has no role '${role}' (it defines: ${known.join(", ") || "none"})`);
  }
  return markerIndex(style, M, name, where);
}

function frameRange(frames, where) {
  if (frames === null || frames === undefined) return [0n, FRAME_END];
  if (Number.isInteger(frames)) return [BigInt(frames), BigInt(frames) + 1n]; // the library checks >= 0
  if (Array.isArray(frames) && frames.length === 2 && frames.every(Number.isInteger)) {
    return [BigInt(frames[0]), BigInt(frames[1])];
  }
  throw new TypeError(`${where}.frames must be null, a frame index or a [start, end] pair`);
}

function numberOr(v, fallback, where) {
  if (v === undefined || v === null) return fallback;
  if (typeof v !== "number") throw new TypeError(`${where} must be a number`);
  return v;
}

function addConstraint(style, M, c, item, where, err) {
  const rt = style._rt, x = rt._x;
  if (item === null || typeof item !== "object") throw new TypeError(`${where} must be a constraint object`);
  const type = item.type;
  const weight = numberOr(item.weight, 1, `${where}.weight`);
  const [begin, end] = frameRange(item.frames, where);
  const params = rt._alloc(rt._layout.paramsSize);
  const temps = [];
  const put = (a) => { const p = rt._put(a); temps.push(p); return p; };
  try {
    x.cgp_wasm_constraint_params(params, weight, begin, end);
    let status;
    if (type === "KeepSpeech" || type === "KeepExpression") {
      const offset = item.offset ?? null;
      if (offset === null) {
        status = type === "KeepSpeech" ? x.cgp_constraints_add_keep_speech(c, params, err)
          : x.cgp_constraints_add_keep_expression(c, params, err);
      } else {
        let o;
        if (offset === "style") o = style._meanEdit();
        else if (Array.isArray(offset) || offset instanceof Float64Array) o = Float64Array.from(offset);
        else throw new TypeError(`${where}.offset must be null, "style" or an array of feature values`);
        status = x.cgp_constraints_add_keep_offset(c, KIND[type], put(o), o.length, params, err);
      }
    } else if (type === "Regions") {
      const regions = typeof item.regions === "string" ? [item.regions] : item.regions;
      if (!Array.isArray(regions)) throw new TypeError(`${where}.regions must be an array of region names`);
      const names = style._layout().regionNames;
      const R = style._regionCount();
      if (!names || names.length !== R) {
        throw new RangeError(`${where}: this style file does not name its ${R} regions (saved before region_names; ` +
          "re-save it from Python)");
      }
      const allowed = new Int32Array(R);
      for (const r of regions) {
        const i = names.indexOf(r);
        if (i < 0) throw new RangeError(`${where}: unknown region '${r}'; the style has ${names.join(", ")}`);
        allowed[i] = 1;
      }
      const p = rt._alloc(Math.max(R, 1) * 4);
      temps.push(p);
      new Int32Array(x.memory.buffer, p, R).set(allowed);
      status = x.cgp_constraints_add_regions(c, p, R, params, err);
    } else if (type === "Timeline") {
      for (const k of ["start", "end"]) if (!Number.isInteger(item[k])) throw new TypeError(`${where}.${k} must be an integer`);
      const ease = item.ease ?? 0;
      if (!Number.isInteger(ease)) throw new TypeError(`${where}.ease must be an integer`);
      status = x.cgp_constraints_add_timeline(c, BigInt(item.start), BigInt(item.end), BigInt(ease), err);
    } else if (type === "MarkerDistance" || type in ROLE_PAIRS) {
      let a, b;
      if (type === "MarkerDistance") {
        a = markerIndex(style, M, item.a, `${where}.a`);
        b = markerIndex(style, M, item.b, `${where}.b`);
      } else {
        const side = item.side;
        if ((type === "EyeOpenness" || type === "BrowHeight") && side !== "left" && side !== "right") {
          throw new RangeError(`${where}.side must be "left" or "right", not ${JSON.stringify(side)}`);
        }
        [a, b] = ROLE_PAIRS[type](side).map((r) => roleIndex(style, M, r, where));
      }
      if (a === b) throw new RangeError(`${where}: both ends are marker ${a}`);
      const value = numberOr(item.value, null, `${where}.value`), scale = numberOr(item.scale, null, `${where}.scale`);
      if (value !== null && scale !== null) throw new RangeError(`${where}: give value (absolute) or scale (relative), not both`);
      status = x.cgp_constraints_add_marker_distance(c, a, b, value ?? scale ?? 1, value !== null ? 0 : 1, params, err);
    } else if (type === "MarkerPosition") {
      const m = markerIndex(style, M, item.marker, `${where}.marker`);
      const t = item.target;
      const rows = Array.isArray(t) && t.length && Array.isArray(t[0]);
      const flat = rows ? t.flat() : Array.isArray(t) || t instanceof Float64Array ? Array.from(t) : null;
      if (!flat || flat.some((v) => typeof v !== "number") || (rows ? t.some((r) => r.length !== 3) : flat.length !== 3)) {
        throw new TypeError(`${where}.target must be [x, y, z] or an array of [x, y, z] rows (a trajectory)`);
      }
      if (rows) { // a trajectory over frames [start, start + rows)
        const start = item.frames === null || item.frames === undefined ? 0n : begin;
        x.cgp_wasm_constraint_params(params, weight, 0n, FRAME_END);
        status = x.cgp_constraints_add_marker_trajectory(c, m, start, t.length, put(Float64Array.from(flat)), params, err);
      } else {
        status = x.cgp_constraints_add_marker_position(c, m, put(Float64Array.from(flat)), params, err);
      }
    } else {
      throw new TypeError(`${where}.type ${JSON.stringify(type)} is not a constraint type (KeepSpeech, KeepExpression, ` +
        "Regions, Timeline, MarkerDistance, MouthWidth, MouthHeight, EyeOpenness, BrowHeight, MarkerPosition)");
    }
    rt._check(status, err);
  } catch (e) {
    if (e instanceof CgpError) e.message = `${where} (${type}): ${e.message}`;
    throw e;
  } finally {
    x.free(params);
    for (const p of temps) x.free(p);
  }
}

// ---- per-frame reports ----

function readReports(rt, reports, rigReports, frames) {
  const L = rt._layout, dv = new DataView(rt._x.memory.buffer);
  const out = new Array(frames);
  for (let f = 0; f < frames; f++) {
    const b = reports + f * L.reportSize;
    const f64 = (o) => dv.getFloat64(b + o, true), i32 = (o) => dv.getInt32(b + o, true);
    const n = Math.max(0, Math.min(i32(L.nConstraints), L.maxConstraints));
    const doubles = (o) => Float64Array.from({ length: n }, (_, i) => f64(o + 8 * i));
    const flags = (o) => Array.from({ length: n }, (_, i) => i32(o + 4 * i) !== 0);
    out[f] = {
      confidence: f64(L.confidence), guardFactor: f64(L.guardFactor), variance: f64(L.variance), novelty: f64(L.novelty),
      solve: { method: SOLVER_METHODS[i32(L.method)] ?? i32(L.method), iterations: i32(L.iterations),
        rounds: i32(L.rounds), nConstraints: n, nFixed: i32(L.nFixed), allMet: i32(L.allMet) !== 0,
        blend: f64(L.blend), objective: f64(L.objective), weight: doubles(L.weight), residual: doubles(L.residual),
        tolerance: doubles(L.tolerance), requested: doubles(L.requested), active: flags(L.active),
        exact: flags(L.exact), met: flags(L.met) },
      rig: rigReports ? { residual: dv.getFloat64(rigReports + f * L.rigReportSize + L.rigResidual, true),
        iterations: dv.getInt32(rigReports + f * L.rigReportSize + L.rigIterations, true) } : null,
    };
  }
  return out;
}
