// cgp studio page: three.js viewer + marker dragging + timeline, talking to the server over one WebSocket.
// Vertex and marker arrays travel as binary messages (see python/cgp/studio/protocol.py).
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { MeshoptSimplifier } from "meshoptimizer/simplifier";
import { instantiate as instantiateCgp } from "../../bindings/wasm/cgp.mjs";

const $ = (id) => document.getElementById(id);
const REGION_COLOURS = [0xe6554a, 0x4aa3e6, 0x5fc46a, 0xe6c14a, 0xc06ae6, 0x4ae6d2, 0xe68a4a, 0x9aa0aa];
const regionColour = (r) => (r >= 0 ? REGION_COLOURS[r % REGION_COLOURS.length] : 0xaaaaaa);  // -1: no region
// Software WebGL (no GPU: SwiftShader, llvmpipe) draws every pixel on the CPU.
function softwareGL() {
  try {
    const gl = document.createElement("canvas").getContext("webgl2") || document.createElement("canvas").getContext("webgl");
    const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
    const name = gl ? String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER)) : "";
    return /swiftshader|llvmpipe|softpipe|software/i.test(name);
  } catch (e) { return false; }
}
const PARAMS = new URLSearchParams(location.search);
// fast: no multisampling, half resolution, Lambert shading. On by default with software WebGL (?full turns it
// off), and on request with ?fast.
const SOFTWARE_GL = softwareGL();
const FAST = PARAMS.has("fast") || (!PARAMS.has("full") && SOFTWARE_GL);
// With software WebGL, while a marker is being dragged, the meshes are drawn from a simplified index over the
// same vertices (positions and normals are shared, so the drag deforms both at once) at a fraction of the normal
// resolution; the full mesh and resolution come back on release. Software WebGL spends its time per triangle
// (measured: ~0.23 us each with SwiftShader, whatever the resolution), so this keeps the face following the
// pointer well within a 60 Hz frame without a GPU. With a GPU nothing changes while dragging.
const LIGHT_DRAG = SOFTWARE_GL || PARAMS.has("fast");
const DRAG_RESOLUTION = 0.5;
const DRAG_TRIANGLES = 0.25;  // the simplified mesh's share of the triangles
let basePixelRatio = 1;
function setDragging(dragging) {
  renderer.domElement.classList.toggle("dragging", dragging);
  if (dragging) $("marker-tip").hidden = true;
  if (!LIGHT_DRAG) return;
  renderer.setPixelRatio(dragging ? basePixelRatio * DRAG_RESOLUTION : basePixelRatio);
  if (editedMesh && S.lod) {
    editedMesh.geometry = dragging ? S.lod.edited : geomE;
    originalMesh.geometry = dragging ? S.lod.original : geomO;
  }
}
const DTYPES = { float32: Float32Array, int32: Int32Array, uint32: Uint32Array, uint8: Uint8Array };

// ------------------------------------------------------------------------------------------ connection
class Connection {
  constructor(url) {
    this.pending = new Map();
    this.nextId = 1;
    this.ws = new WebSocket(url);
    this.ws.binaryType = "arraybuffer";
    this.opened = new Promise((res, rej) => {
      this.ws.onopen = () => res();
      this.ws.onerror = () => rej(new Error("cannot connect to the studio server"));
    });
    this.ws.onmessage = (ev) => this.onMessage(ev.data);
    this.ws.onclose = () => {
      for (const p of this.pending.values()) p.reject(new Error("the connection to the server closed"));
      this.pending.clear();
      setStatus("disconnected from the server: reload the page after restarting `cgp studio`", true);
    };
  }
  static parse(buf) {
    const n = new DataView(buf).getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const base = 4 + n;
    const arrays = {};
    for (const b of header.buffers || []) {
      const T = DTYPES[b.dtype];
      arrays[b.name] = new T(buf, base + b.offset, b.nbytes / T.BYTES_PER_ELEMENT);
      arrays[b.name].shape = b.shape;
    }
    return { header, arrays };
  }
  onMessage(data) {
    if (!(data instanceof ArrayBuffer)) return;
    const msg = Connection.parse(data);
    const h = msg.header;
    const p = this.pending.get(h.id);
    if (h.progress) { if (p && p.onProgress) p.onProgress(h.progress); return; }
    if (!p) { if (h.error) setStatus(h.error, true); return; }
    this.pending.delete(h.id);
    if (h.error) { const e = new Error(h.error); e.kind = h.kind; p.reject(e); } else p.resolve(msg);
  }
  request(op, args = {}, onProgress = null) {
    const id = this.nextId++;
    return new Promise((resolve, reject) => {
      this.pending.set(id, { resolve, reject, onProgress });
      this.ws.send(JSON.stringify({ id, op, ...args }));
    });
  }
  raw(text) { this.ws.send(text); }  // for the tests: a malformed message
}

// ------------------------------------------------------------------------------------------ state
const S = {
  scene: null, frame: 0, edits: new Map(), result: null, resultVersion: -1, confidence: null,
  recommended: [], version: 0, canUndo: false, canRedo: false, playing: false, busy: false,
  drag: null, lastDrag: null, timings: { local: [], server: [], serverReply: [], localUpdate: [], render: [] },
  errors: [], ready: false,
  preview: null, // the in-page preview's { vertices, keyFrames, version } while its result is shown
};

let conn, renderer, camera, controls, scene3, editedMesh, originalMesh, markerMesh, geomE, geomO;
let restMarkers;            // Float32Array M*3: rest[mv]
let shown;                  // Float32Array M*3: the markers shown for the current frame
const syncPixel = new Uint8Array(4);

function setStatus(text, error = false) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("error", error);
  if (error) S.errors.push(text);
}

// ------------------------------------------------------------------------------------------ geometry
function framesMarkers(f) {
  const sc = S.scene, M = sc.n_markers;
  if (S.edits.has(f)) return S.edits.get(f);
  const src = S.result || sc.markers;
  return src.subarray(f * M * 3, (f + 1) * M * 3);
}
function originalMarkers(f) {
  const M = S.scene.n_markers;
  return S.scene.markers.subarray(f * M * 3, (f + 1) * M * 3);
}

// vertices = rest + W (markers - rest[mv]): the marker deformer's basis, applied on the page. For a mesh
// sequence: the frame's own mesh + W (markers - the frame's original markers).
function meshFromMarkers(markers, out, f = null) {
  const sc = S.scene, W = sc.basis, M = sc.n_markers;
  let rest = sc.rest, ref = restMarkers;
  if (sc.mesh_sequence && f !== null) { rest = S.frameMeshes.get(f); ref = originalMarkers(f); }
  const n = rest.length / 3;
  const d = new Float32Array(M * 3);
  for (let j = 0; j < M * 3; j++) d[j] = markers[j] - ref[j];
  for (let k = 0; k < n; k++) {
    let x = rest[3 * k], y = rest[3 * k + 1], z = rest[3 * k + 2];
    const row = k * M;
    for (let j = 0; j < M; j++) {
      const w = W[row + j];
      if (w !== 0) { x += w * d[3 * j]; y += w * d[3 * j + 1]; z += w * d[3 * j + 2]; }
    }
    out[3 * k] = x; out[3 * k + 1] = y; out[3 * k + 2] = z;
  }
  return out;
}

// The drag-time level of detail: an index over a subset of the mesh's own vertices (meshoptimizer's quadric
// simplifier), keeping the markers' vertices and the borders (lips, eyelids, outline) exactly.
function simplifiedIndex(faces, positions, markerVertices) {
  if (!MeshoptSimplifier.supported || faces.length < 3000) return null;
  const n = positions.length / 3, lock = new Uint8Array(n);
  for (const v of markerVertices) if (v >= 0 && v < n) lock[v] = 1;
  const target = Math.floor(faces.length * DRAG_TRIANGLES / 3) * 3;
  const [index] = MeshoptSimplifier.simplifyWithAttributes(new Uint32Array(faces), new Float32Array(positions), 3,
    new Float32Array(0), 0, [], lock, target, 0.02, ["LockBorder"]);
  return index.length > 0 && index.length < faces.length ? index : null;
}
function lodGeometry(geom, index) {  // shares geom's position and normal buffers: one upload serves both
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", geom.attributes.position);
  g.setAttribute("normal", geom.attributes.normal);
  g.setIndex(new THREE.BufferAttribute(index, 1));
  g.boundingSphere = geom.boundingSphere;  // the same object, kept current by setVertices
  return g;
}

// Markers: one point each (a disc drawn by the fragment shader, sized in world units), in a single draw call;
// instanced spheres cost as much as the face in software WebGL.
function makeMarkers(regions) {
  const M = regions.length, g = new THREE.BufferGeometry();
  const colours = new Float32Array(M * 3), c = new THREE.Color();
  for (let j = 0; j < M; j++) {
    c.setHex(regionColour(regions[j]));
    c.toArray(colours, 3 * j);
  }
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(M * 3), 3));
  g.setAttribute("markerColour", new THREE.BufferAttribute(colours, 3));
  g.setAttribute("diameter", new THREE.BufferAttribute(new Float32Array(M), 1));
  const material = new THREE.ShaderMaterial({
    uniforms: { pixelsPerUnit: { value: 1 } },
    vertexShader: `
      attribute vec3 markerColour;
      attribute float diameter;
      uniform float pixelsPerUnit;
      varying vec3 vColour;
      varying float vPixels;
      void main() {
        vColour = markerColour;
        vec4 mv = modelViewMatrix * vec4(position, 1.0);
        gl_Position = projectionMatrix * mv;
        vPixels = max(3.0, diameter * pixelsPerUnit / -mv.z);
        gl_PointSize = vPixels;
      }`,
    fragmentShader: `
      varying vec3 vColour;
      varying float vPixels;
      void main() {
        float r = length(2.0 * gl_PointCoord - 1.0), px = 2.0 / vPixels;  // one pixel, in disc radii
        float alpha = clamp((1.0 - r) / px, 0.0, 1.0);  // a soft edge
        if (alpha <= 0.0) discard;
        // a dark one-pixel rim shows larger discs on skin of a similar colour
        float rim = vPixels < 7.0 ? 0.0 : clamp((r - 1.0 + 2.0 * px) / px, 0.0, 1.0);
        gl_FragColor = vec4(mix(vColour, 0.3 * vColour, rim), alpha);
        #include <colorspace_fragment>
      }`,
    depthTest: false,
    transparent: true,
  });
  const points = new THREE.Points(g, material);
  points.frustumCulled = false;
  points.renderOrder = 2;
  points.onBeforeRender = (r, scene, cam) => {  // gl_PointSize is in drawing-buffer pixels
    const h = r.getDrawingBufferSize(new THREE.Vector2()).y;
    material.uniforms.pixelsPerUnit.value = h / (2 * Math.tan(THREE.MathUtils.degToRad(cam.fov) / 2));
  };
  return points;
}

function makeMesh(colour, opts = {}) {
  const sc = S.scene;
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(sc.rest), 3));
  g.setIndex(new THREE.BufferAttribute(sc.faces, 1));
  g.computeVertexNormals();
  const m = FAST ? new THREE.MeshLambertMaterial({ color: colour, side: THREE.DoubleSide, ...opts })
    : new THREE.MeshStandardMaterial({ color: colour, roughness: 0.65, metalness: 0.0, side: THREE.DoubleSide, ...opts });
  return [new THREE.Mesh(g, m), g];
}

function buildScene(msg) {
  const h = msg.header, a = msg.arrays;
  if (scene3) {  // free the previous sequence's GPU buffers and programs (loading another sequence)
    for (const o of [editedMesh, originalMesh, markerMesh]) if (o) o.material.dispose();
    for (const g of [geomE, geomO, markerMesh && markerMesh.geometry, S.lod && S.lod.edited, S.lod && S.lod.original])
      if (g) g.dispose();
    scene3.clear();
  }
  S.scene = { ...h, markers: a.markers, rest: a.rest, faces: a.faces, mv: a.marker_vertices, basis: a.basis,
    regions: a.marker_regions };
  S.edits = editsOf(h, a, h.n_markers);
  buildWeights(h, a);
  S.result = null; S.preview = null; S.confidence = null; S.recommended = []; S.frame = Math.min(S.frame, h.n_frames - 1);
  S.frameMeshes = new Map();
  applyState(h);
  const M = h.n_markers;
  restMarkers = new Float32Array(M * 3);
  if (h.has_mesh) {
    for (let j = 0; j < M; j++) for (let c = 0; c < 3; c++) restMarkers[3 * j + c] = a.rest[3 * a.marker_vertices[j] + c];
  }
  scene3.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
  const key = new THREE.DirectionalLight(0xffffff, 1.6); key.position.set(80, 120, 200); scene3.add(key);
  const fill = new THREE.DirectionalLight(0xbfd4ff, 0.6); fill.position.set(-150, -40, 80); scene3.add(fill);
  if (h.has_mesh) {
    [editedMesh, geomE] = makeMesh(0xd9b8a0);
    [originalMesh, geomO] = makeMesh(0x9aa3ad);
    scene3.add(editedMesh); scene3.add(originalMesh);
    geomE.computeBoundingSphere(); geomO.computeBoundingSphere();
    const index = LIGHT_DRAG ? simplifiedIndex(a.faces, a.rest, a.marker_vertices) : null;
    S.lod = index ? { edited: lodGeometry(geomE, index), original: lodGeometry(geomO, index),
      triangles: [a.faces.length / 3, index.length / 3] } : null;
  } else { editedMesh = originalMesh = null; S.lod = null; }
  markerMesh = makeMarkers(a.marker_regions);
  scene3.add(markerMesh);
  // size markers and camera to the face
  const box = new THREE.Box3().setFromArray(h.has_mesh ? a.rest : a.markers.subarray(0, M * 3));
  S.bounds = box;
  S.markerRadius = Math.max(box.getSize(new THREE.Vector3()).length() * 0.006, 1e-6);
  resetView();
  // legend, constraint panel
  $("legend").innerHTML = h.region_names.map((r, k) =>
    `<span><i style="background:#${regionColour(k).toString(16).padStart(6, "0")}"></i>${r}</span>`).join("");
  $("c-regions").innerHTML = h.region_names.map((r) => `<label><input type="checkbox" data-region="${r}"> ${r}</label>`).join("");
  $("c-end").value = h.n_frames; $("c-start").max = h.n_frames - 1; $("c-end").max = h.n_frames;
  buildSliders(h);
  $("scrub").max = h.n_frames - 1;
  $("follow").disabled = !h.has_mesh;  // following needs the mesh's thin-shell deformation
  if (!h.has_mesh) $("follow").value = "";
  $("name").textContent = `${h.name}: ${h.n_frames} frames, ${M} markers, ${h.fps} fps` +
    (h.has_mesh ? "" : " (no mesh: markers only)");
  showFrame(S.frame);
}

// The server's edited frames: header.edited (K frames) with arrays.edit_markers (K x M x 3), as a Map.
function editsOf(header, arrays, M) {
  const a = arrays.edit_markers;
  return new Map(header.edited.map((f, k) => [f, a.slice(k * M * 3, (k + 1) * M * 3)]));
}

function applyState(h) {
  if (h.version !== undefined) S.version = h.version;
  if (h.can_undo !== undefined) { S.canUndo = h.can_undo; S.canRedo = h.can_redo; }
  if (h.edited) {
    for (const f of [...S.edits.keys()]) if (!h.edited.includes(f)) S.edits.delete(f);
  }
  $("undo").disabled = !S.canUndo; $("redo").disabled = !S.canRedo;
  $("stale").textContent = S.result && S.resultVersion !== S.version
    ? "the edits changed since the last learn: press Learn and apply again" : "";
}

function setMarkers(markers) {
  const M = S.scene.n_markers, r = S.markerRadius, g = markerMesh.geometry;
  g.attributes.position.array.set(markers.subarray ? markers.subarray(0, M * 3) : markers);
  const d = g.attributes.diameter.array;
  for (let j = 0; j < M; j++) d[j] = (S.drag && S.drag.marker === j ? 3.2 : 2) * r;
  g.attributes.position.needsUpdate = true;
  g.attributes.diameter.needsUpdate = true;
}

function setVertices(geom, verts) {
  const pos = geom.attributes.position;
  pos.array.set(verts);
  pos.needsUpdate = true;
  geom.computeVertexNormals();
  geom.computeBoundingSphere();
}

function layoutMeshes() {
  const mode = $("view-mode").value;
  if (!editedMesh) return;
  const width = S.bounds.max.x - S.bounds.min.x;
  originalMesh.visible = mode !== "edited";
  originalMesh.position.x = mode === "side" ? -1.1 * width : 0;
  const om = originalMesh.material;
  om.transparent = mode === "overlay"; om.opacity = mode === "overlay" ? 0.45 : 1.0;
  om.depthWrite = mode !== "overlay";
  om.needsUpdate = true;
}

function showFrame(f) {
  const sc = S.scene;
  if (sc.mesh_sequence && !S.frameMeshes.has(f)) {  // fetch the frame's own mesh once, then show it
    S.frame = f;
    conn.request("frame_mesh", { frame: f }).then((m) => {
      S.frameMeshes.set(f, new Float32Array(m.arrays.vertices));
      if (S.frameMeshes.size > 600) S.frameMeshes.delete(S.frameMeshes.keys().next().value);
      if (S.frame === f) showFrame(f);
    }).catch((e) => setStatus(e.message, true));
    return;
  }
  S.frame = f;
  shown = new Float32Array(framesMarkers(f));
  setMarkers(shown);
  const pv = sc.has_mesh ? previewVertices(f) : null;
  if (pv) setVertices(geomE, pv);
  if (sc.has_mesh && sc.basis) {
    if (!pv) setVertices(geomE, meshFromMarkers(shown, geomE.attributes.position.array, f));
    if ($("view-mode").value !== "edited") setVertices(geomO, meshFromMarkers(originalMarkers(f), geomO.attributes.position.array, f));
  }
  layoutMeshes();
  $("scrub").value = f;
  $("frame-label").textContent = `frame ${f} / ${sc.n_frames - 1}` + (S.edits.has(f) ? " (edited)" : "");
  $("reset-frame").disabled = !S.edits.has(f);
  updateSliderValues();
  drawStrip();
  requestRender();
}

// ------------------------------------------------------------------------------------------ rendering
let renderQueued = false;
function requestRender() {
  if (renderQueued) return;
  renderQueued = true;
  requestAnimationFrame(() => { renderQueued = false; render(); });
}
function render() {
  const t0 = performance.now();
  resize();
  renderer.render(scene3, camera);
  S.rendered = (S.rendered || 0) + 1;
  if (S.syncRender) {  // the benchmark: wait until the frame is drawn (a 1-pixel read-back)
    const gl = renderer.getContext();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, syncPixel);
    S.timings.render.push(performance.now() - t0);
  }
}
function resize() {
  const c = renderer.domElement, w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.floor(w * renderer.getPixelRatio()) || c.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
  }
}
function resetView() {
  const box = S.bounds, c = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3());
  const mode = $("view-mode").value;
  const span = Math.max(size.y, size.x * (mode === "side" ? 2.2 : 1)) * (S.scene.has_mesh ? 1 : 1.35);
  if (mode === "side") c.x -= 0.55 * size.x;
  camera.near = span * 0.01; camera.far = span * 50;
  camera.position.set(c.x, c.y, c.z + span * 1.9);
  camera.updateProjectionMatrix();
  controls.target.copy(c);
  controls.update();
  requestRender();
}

// ------------------------------------------------------------------------------------------ picking and dragging
function markerScreen(j) {
  const rect = renderer.domElement.getBoundingClientRect();
  const v = new THREE.Vector3(shown[3 * j], shown[3 * j + 1], shown[3 * j + 2]).project(camera);
  return { x: rect.left + (v.x + 1) / 2 * rect.width, y: rect.top + (1 - v.y) / 2 * rect.height, z: v.z };
}
function pick(ev) {
  let best = -1, bestD = 14 * 14;
  for (let j = 0; j < S.scene.n_markers; j++) {
    const p = markerScreen(j);
    if (p.z > 1) continue;
    const d = (p.x - ev.clientX) ** 2 + (p.y - ev.clientY) ** 2;
    if (d < bestD) { bestD = d; best = j; }
  }
  return best;
}
function rayAt(ev) {
  const rect = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2((ev.clientX - rect.left) / rect.width * 2 - 1, -((ev.clientY - rect.top) / rect.height) * 2 + 1);
  const rc = new THREE.Raycaster();
  rc.setFromCamera(ndc, camera);
  return rc.ray;
}

async function onPointerDown(ev) {
  if (ev.button !== 0 || !S.scene || S.busy) return;
  const j = pick(ev);
  if (j < 0) return;
  ev.preventDefault(); ev.stopImmediatePropagation();
  controls.enabled = false;
  renderer.domElement.setPointerCapture(ev.pointerId);
  const start = new THREE.Vector3(shown[3 * j], shown[3 * j + 1], shown[3 * j + 2]);
  const normal = camera.getWorldDirection(new THREE.Vector3()).negate();
  const follow = $("follow").value || null;
  const drag = { marker: j, frame: S.frame, start, plane: new THREE.Plane().setFromNormalAndCoplanarPoint(normal, start),
    follow, path: $("drag-path").value, offset: [0, 0, 0], baseMarkers: new Float32Array(shown),
    baseVerts: S.scene.has_mesh ? new Float32Array(geomE.attributes.position.array) : null,
    coeffs: null, dir: null, inflight: false, queued: null, moves: 0, ready: null };
  S.drag = drag;
  setDragging(true);
  // the follow coefficients (one request per drag), then the vertex direction v = W c for the local path
  drag.ready = conn.request("follow", { frame: drag.frame, marker: j, follow }).then((m) => {
    drag.coeffs = m.arrays.coeffs;
    if (S.scene.has_mesh && S.scene.basis) {
      const W = S.scene.basis, M = S.scene.n_markers, n = W.length / M, c = drag.coeffs;
      const v = new Float32Array(n);
      for (let k = 0; k < n; k++) { let s = 0; const row = k * M; for (let i = 0; i < M; i++) s += W[row + i] * c[i]; v[k] = s; }
      drag.dir = v;
    }
    if (drag.pendingMove) updateDrag(drag);
  }).catch((e) => {
    setStatus(e.message, true); S.drag = null; controls.enabled = true; setDragging(false);
  });
  setMarkers(shown);
  requestRender();
}

// Hovering: the marker under the pointer gets a grab cursor and a label (its name and region).
function hover(ev) {
  const canvas = renderer.domElement, tip = $("marker-tip");
  const j = S.scene && !S.busy && ev.buttons === 0 ? pick(ev) : -1;
  canvas.classList.toggle("over-marker", j >= 0);
  tip.hidden = j < 0;
  if (j < 0) return;
  const r = S.scene.regions[j], rect = canvas.getBoundingClientRect();
  tip.textContent = `${S.scene.marker_names[j]}` + (r >= 0 ? ` · ${S.scene.region_names[r]}` : "");
  tip.style.left = `${ev.clientX - rect.left}px`;
  tip.style.top = `${ev.clientY - rect.top}px`;
}

function onPointerMove(ev) {
  const drag = S.drag;
  if (!drag) { hover(ev); return; }
  const hit = rayAt(ev).intersectPlane(drag.plane, new THREE.Vector3());
  if (!hit) return;
  hit.sub(drag.start);
  drag.offset = [hit.x, hit.y, hit.z];
  if (!drag.coeffs) { drag.pendingMove = true; return; }
  updateDrag(drag);
}

function updateDrag(drag) {
  drag.pendingMove = false;
  drag.moves++;
  if (drag.path === "local" || !S.scene.has_mesh) localUpdate(drag);
  else serverUpdate(drag);
}

// Local path: markers = base + c (x) offset, vertices = base + (W c) (x) offset: O(n) per move.
function localUpdate(drag) {
  const t0 = performance.now();
  const [ox, oy, oz] = drag.offset, c = drag.coeffs, M = S.scene.n_markers;
  for (let j = 0; j < M; j++) {
    shown[3 * j] = drag.baseMarkers[3 * j] + c[j] * ox;
    shown[3 * j + 1] = drag.baseMarkers[3 * j + 1] + c[j] * oy;
    shown[3 * j + 2] = drag.baseMarkers[3 * j + 2] + c[j] * oz;
  }
  setMarkers(shown);
  if (drag.dir) {
    const pos = geomE.attributes.position.array, b = drag.baseVerts, v = drag.dir, n = v.length;
    for (let k = 0; k < n; k++) {
      pos[3 * k] = b[3 * k] + v[k] * ox; pos[3 * k + 1] = b[3 * k + 1] + v[k] * oy; pos[3 * k + 2] = b[3 * k + 2] + v[k] * oz;
    }
    geomE.attributes.position.needsUpdate = true;
    geomE.computeVertexNormals();
  }
  S.timings.localUpdate.push(performance.now() - t0);
  render();
  S.timings.local.push(performance.now() - t0);
}

// Server path: one request per move (at most one in flight; the latest offset wins).
function serverUpdate(drag) {
  if (drag.inflight) { drag.queued = drag.offset.slice(); return; }
  drag.inflight = true;
  const t0 = performance.now();
  const offset = drag.offset.slice();
  drag.lastServer = conn.request("preview", { frame: drag.frame, marker: drag.marker, follow: drag.follow, offset })
    .then((m) => {
      if (S.drag !== drag && !drag.finishing) return;
      S.timings.serverReply.push(performance.now() - t0);  // the round trip alone (the benchmark's breakdown)
      shown.set(m.arrays.markers);
      setMarkers(shown);
      setVertices(geomE, m.arrays.vertices);
      render();
      S.timings.server.push(performance.now() - t0);
    }).catch((e) => setStatus(e.message, true)).finally(() => {
      drag.inflight = false;
      if (drag.queued && S.drag === drag) { drag.offset = drag.queued; drag.queued = null; serverUpdate(drag); }
    });
}

async function onPointerUp(ev) {
  const drag = S.drag;
  if (!drag) return;
  S.drag = null;
  drag.finishing = true;
  controls.enabled = true;
  setDragging(false);
  requestRender();
  try {
    await drag.ready;
    if (drag.lastServer) await drag.lastServer;
    const [ox, oy, oz] = drag.offset;
    if (ox === 0 && oy === 0 && oz === 0) { showFrame(drag.frame); return; }
    const m = await conn.request("drag", { frame: drag.frame, marker: drag.marker, follow: drag.follow, offset: drag.offset });
    S.edits.set(drag.frame, new Float32Array(m.arrays.markers));
    applyState(m.header);
    S.lastDrag = { marker: drag.marker, frame: drag.frame, follow: drag.follow, offset: drag.offset,
      before: Array.from(drag.baseMarkers), beforeVerts: drag.baseVerts ? Array.from(drag.baseVerts) : null,
      coeffs: Array.from(drag.coeffs), moves: drag.moves };
    setStatus(`frame ${drag.frame}: ${S.scene.marker_names[drag.marker]} moved by ` +
      `${Math.hypot(ox, oy, oz).toFixed(2)} ${S.scene.units}; ${S.edits.size} edited frame(s)`);
  } catch (e) { setStatus(e.message, true); }
  showFrame(drag.frame);
  refreshRecommended();
}

// ------------------------------------------------------------------------------------------ timeline
function drawStrip() {
  const cv = $("strip"), sc = S.scene;
  if (!sc) return;
  const w = cv.clientWidth, h = cv.clientHeight;
  if (cv.width !== w) cv.width = w;
  cv.height = h;
  const g = cv.getContext("2d"), F = sc.n_frames, x = (f) => (f + 0.5) / F * w;
  g.fillStyle = "#1a1c20"; g.fillRect(0, 0, w, h);
  if (S.confidence) {
    for (let f = 0; f < F; f++) {
      const c = S.confidence[f];
      g.fillStyle = c < 0.5 ? `rgb(${230},${Math.round(90 + 200 * c)},${60})` : `rgb(${Math.round(230 - 300 * (c - 0.5))},${200},${90})`;
      g.fillRect(Math.floor(f / F * w), 12, Math.ceil(w / F) + 1, 12);
    }
  } else {
    g.fillStyle = "#555"; g.font = "10px sans-serif"; g.fillText("confidence: learn and apply to see it", 4, 22);
  }
  g.fillStyle = "#f0a030";
  for (const f of S.recommended) g.fillRect(x(f) - 2, 0, 4, 10);
  g.fillStyle = "#5aa0ff";
  for (const f of S.edits.keys()) { g.beginPath(); g.moveTo(x(f) - 4, h); g.lineTo(x(f) + 4, h); g.lineTo(x(f), h - 9); g.fill(); }
  g.fillStyle = "#fff"; g.fillRect(x(S.frame) - 1, 0, 2, h);
  drawWeights();
}

// A rig take: the weight curves of the selected shapes under the timeline, input (thin, dim) and edited
// (thick) once a result is there, on a [0, 1] scale with the current frame marked.
const CURVE_COLORS = ["#5aa0ff", "#f0a030", "#6fd08c", "#e0608a", "#b48cff", "#e8d25a"];
function buildWeights(h, a) {
  const names = h.shape_names || [];
  S.weights = names.length ? a.weights : null;
  S.shapeNames = names;
  S.resultWeights = null;
  $("weights-panel").hidden = !names.length;
  $("export-csv").hidden = !names.length;
  const sel = $("w-shapes");
  sel.innerHTML = names.map((n, k) => `<option value="${k}"${k < 2 ? " selected" : ""}>${n}</option>`).join("");
  sel.onchange = drawWeights;
}
function drawWeights() {
  const cv = $("wcurves"), sc = S.scene;
  if (!sc || !S.weights || $("weights-panel").hidden) return;
  const w = cv.clientWidth, h = cv.clientHeight, K = S.shapeNames.length, F = sc.n_frames;
  if (cv.width !== w) cv.width = w;
  cv.height = h;
  const g = cv.getContext("2d"), x = (f) => (f + 0.5) / F * w, y = (v) => h - 2 - Math.max(0, Math.min(1, v)) * (h - 4);
  g.fillStyle = "#1a1c20"; g.fillRect(0, 0, w, h);
  const chosen = [...$("w-shapes").selectedOptions].map((o) => parseInt(o.value, 10));
  chosen.forEach((k, i) => {
    const color = CURVE_COLORS[i % CURVE_COLORS.length];
    for (const [W, width, alpha] of [[S.weights, 1, 0.55], [S.resultWeights, 2, 1]]) {
      if (!W) continue;
      g.strokeStyle = color; g.globalAlpha = alpha; g.lineWidth = width; g.beginPath();
      for (let f = 0; f < F; f++) { const v = W[f * K + k]; if (f) g.lineTo(x(f), y(v)); else g.moveTo(x(f), y(v)); }
      g.stroke();
    }
    g.globalAlpha = 1; g.fillStyle = color; g.font = "10px sans-serif"; g.fillText(S.shapeNames[k], 4 + 90 * i, 10);
  });
  g.globalAlpha = 1; g.fillStyle = "#fff"; g.fillRect(x(S.frame) - 1, 0, 2, h);
}

let playTimer = null;
function togglePlay() {
  S.playing = !S.playing;
  $("play").textContent = S.playing ? "Pause" : "Play";
  if (!S.playing) { if (playTimer) cancelAnimationFrame(playTimer); return; }
  const t0 = performance.now(), f0 = S.frame, fps = S.scene.fps, F = S.scene.n_frames;
  const step = (t) => {
    if (!S.playing) return;
    const f = (f0 + Math.floor((t - t0) / 1000 * fps)) % F;
    if (f !== S.frame && !S.drag) showFrame(f);
    playTimer = requestAnimationFrame(step);
  };
  playTimer = requestAnimationFrame(step);
}

async function refreshRecommended() {
  try {
    const m = await conn.request("recommend", { k: 4 });
    S.recommended = m.header.frames;
    drawStrip();
  } catch (e) { setStatus(e.message, true); }
}

// ------------------------------------------------------------------------------------------ constraints
const SLIDERS = [
  { type: "MouthWidth", label: "mouth width", roles: ["mouth_corner_left", "mouth_corner_right"] },
  { type: "MouthHeight", label: "mouth height", roles: ["upper_lip_inner", "lower_lip_inner"] },
  { type: "EyeOpenness", side: "left", label: "left eye openness", roles: ["eye_upper_left", "eye_lower_left"] },
  { type: "EyeOpenness", side: "right", label: "right eye openness", roles: ["eye_upper_right", "eye_lower_right"] },
];
function buildSliders(h) {
  const names = h.marker_names;
  const html = [];
  SLIDERS.forEach((s, k) => {
    s.idx = s.roles.map((r) => names.indexOf(h.roles[r]));
    if (s.idx.some((i) => i < 0)) return;
    html.push(`<div class="slider"><label><input type="checkbox" id="s-on-${k}"> ${s.label}</label>` +
      `<input type="range" id="s-${k}" min="0.5" max="1.5" step="0.01" value="1">` +
      `<output id="s-out-${k}"></output></div>`);
  });
  $("c-sliders").innerHTML = html.join("");
  SLIDERS.forEach((s, k) => { const el = $(`s-${k}`); if (el) el.oninput = () => { $(`s-on-${k}`).checked = true; updateSliderValues(); }; });
}
function updateSliderValues() {
  if (!shown) return;
  SLIDERS.forEach((s, k) => {
    const out = $(`s-out-${k}`);
    if (!out) return;
    const [a, b] = s.idx;
    const d = Math.hypot(shown[3 * a] - shown[3 * b], shown[3 * a + 1] - shown[3 * b + 1], shown[3 * a + 2] - shown[3 * b + 2]);
    const sc = parseFloat($(`s-${k}`).value);
    out.textContent = `${d.toFixed(1)} ${S.scene.units} ×${sc.toFixed(2)}`;
  });
}
function constraints() {
  const out = [];
  if ($("c-speech").checked) {
    out.push($("c-speech-mode").value === "style" ? { type: "KeepSpeech", offset: "style" } : { type: "KeepSpeech" });
  }
  if ($("c-expression").checked) out.push({ type: "KeepExpression" });
  const regions = [...document.querySelectorAll("#c-regions input:checked")].map((e) => e.dataset.region);
  if (regions.length) out.push({ type: "Regions", regions });
  if ($("c-timeline").checked) {
    out.push({ type: "Timeline", start: parseInt($("c-start").value, 10), end: parseInt($("c-end").value, 10),
      ease: parseInt($("c-ease").value, 10) });
  }
  SLIDERS.forEach((s, k) => {
    const on = $(`s-on-${k}`);
    if (!on || !on.checked) return;
    const c = { type: s.type, scale: parseFloat($(`s-${k}`).value) };
    if (s.side) c.side = s.side;
    out.push(c);
  });
  return out;
}

// ------------------------------------------------------------------------------------------ actions
function progressUI(p) {
  $("progress-bar").style.width = `${Math.round(100 * p.fraction)}%`;
  $("progress-text").textContent = p.stage;
}
async function withBusy(fn) {
  if (S.busy) return;
  S.busy = true;
  document.querySelectorAll("#panel button").forEach((b) => { b.dataset.was = b.disabled; b.disabled = true; });
  try { return await fn(); } catch (e) { setStatus(e.message, true); } finally {
    S.busy = false;
    document.querySelectorAll("#panel button").forEach((b) => { b.disabled = b.dataset.was === "true"; });
    applyState({});
    $("reset-frame").disabled = !S.edits.has(S.frame);
    $("load-edits").disabled = !S.nEditsFiles;
  }
}
function takeResult(m) {
  S.preview = null;
  S.result = new Float32Array(m.arrays.result);
  S.confidence = new Float32Array(m.arrays.confidence);
  S.resultWeights = m.arrays.result_weights ? new Float32Array(m.arrays.result_weights) : null;
  S.resultVersion = m.header.version;
  if (m.header.recommended) S.recommended = m.header.recommended;
  applyState(m.header);
}
async function learnAndApply() {
  return withBusy(async () => {
    progressUI({ stage: "sending", fraction: 0.01 });
    const t0 = performance.now();
    const m = await conn.request("apply", { constraints: constraints() }, progressUI);
    takeResult(m);
    const s = m.header.seconds || {};
    S.lastApplyMs = performance.now() - t0;
    S.lastApplySeconds = s;
    $("timings").textContent = `learn ${(1000 * s.learn).toFixed(0)} ms, apply ${(1000 * s.apply).toFixed(0)} ms, ` +
      `round trip ${S.lastApplyMs.toFixed(0)} ms`;
    if ($("view-mode").value === "edited") $("view-mode").value = "side";
    resetView();
    showFrame(S.frame);
    setStatus(`applied to ${S.scene.n_frames} frames from ${S.edits.size} edited frames`);
    return m.header;
  });
}
async function frameOp(op, args) {
  return withBusy(async () => {
    const m = await conn.request(op, args);
    const f = m.header.frame;
    applyState(m.header);
    if (m.header.edited.includes(f)) S.edits.set(f, new Float32Array(m.arrays.markers)); else S.edits.delete(f);
    showFrame(f);
    setStatus(`${op}: frame ${f}`);
  });
}
async function fileOp(op, args) {
  return withBusy(async () => {
    const m = await conn.request(op, args);
    setStatus(`${op === "export" ? "exported" : "saved"} ${m.header.path}`);
    await refreshFiles();
    return m.header.path;
  });
}
async function refreshFiles() {
  const m = await conn.request("files");
  $("folders").textContent = `folders: ${m.header.folders.join(", ")}`;
  $("seq-files").innerHTML = m.header.sequences.map((p) => `<option>${p}</option>`).join("");
  $("edits-files").innerHTML = m.header.edits.map((p) => `<option>${p}</option>`).join("");
  S.nEditsFiles = m.header.edits.length;
  $("load-edits").disabled = S.nEditsFiles === 0;
  $("style-files").innerHTML = `<option value="">(style learnt here)</option>` +
    m.header.styles.map((p) => `<option>${p}</option>`).join("");
}
// The path field with another extension ("take.npz" -> "take.glb"); edits files: "take.npz" -> "take.edits.npz".
const pathWith = (ext) => $("path").value.replace(/\.[^./]*$/, "") + ext;
const editsPath = () => pathWith("").replace(/\.edits$/, "") + ".edits.npz";

async function saveEdits(path = editsPath()) {
  return withBusy(async () => {
    const m = await conn.request("save_edits", { path });
    setStatus(`saved ${m.header.frames.length} edited frame(s) to ${m.header.path}`);
    await refreshFiles();
    return m.header.path;
  });
}
async function loadEdits(path) {
  return withBusy(async () => {
    const m = await conn.request("load_edits", { path });
    S.edits = editsOf(m.header, m.arrays, S.scene.n_markers);
    applyState(m.header);
    showFrame(m.header.frames.length ? m.header.frames[0] : S.frame);
    refreshRecommended();
    setStatus(`loaded ${m.header.frames.length} edited frame(s) from ${m.header.path}; ${S.edits.size} edited in all`);
    return m.header.frames;
  });
}
async function loadSequence(path) {
  return withBusy(async () => {
    const m = await conn.request("load", { path });
    S.frame = 0;
    buildScene(m);
    await refreshRecommended();
    setStatus(`opened ${m.header.name}`);
  });
}
async function applyStyle(path) {
  return withBusy(async () => {
    const m = await conn.request("apply_style", { path: path || null, constraints: constraints() }, progressUI);
    takeResult(m);
    if ($("view-mode").value === "edited") $("view-mode").value = "side";
    resetView();
    showFrame(S.frame);
    setStatus(`style applied to ${S.scene.n_frames} frames`);
  });
}
// "Preview here": the style applied in the page by the engine runtime built for WebAssembly
// (build-wasm/cgp_runtime.wasm, served as /static/cgp_runtime.wasm; bindings/wasm/cgp.mjs), with the page's
// current constraints (the list Apply style sends) and, on a rest-mesh scene, the mesh: the server sends the
// mesh's face file (its thin-shell basis) once per opened sequence and the runtime deforms every frame in the
// page. One request per preview fetches the style's bytes and the sequence in float64; the apply itself makes
// no round trip. The result is shown like a server apply's but stays in the page (exports use the server's).
// On a rig take the page runs the weights path as Apply style does (the take's weights through the rig at the
// markers, the edit, and back in the style's weight space), so the preview has result weights too.
let cgpRuntime = null;
let previewFace = null; // { scene, face }: the runtime's Face of the open scene's mesh, loaded once per scene
const asF64 = (u8) => new Float64Array(u8.buffer, u8.byteOffset, u8.byteLength / 8);
async function previewStyle(path) {
  return withBusy(async () => {
    const t0 = performance.now();
    cgpRuntime ??= instantiateCgp(fetch("/static/cgp_runtime.wasm").then((r) => {
      if (!r.ok) throw new Error("the WebAssembly runtime is not built (make test-wasm builds it)");
      return r;
    }));
    const rt = await cgpRuntime.catch((e) => { cgpRuntime = null; throw e; });
    const sc = S.scene;
    const withMesh = sc.has_mesh && !sc.mesh_sequence; // a mesh sequence's per-frame meshes: markers only
    if (withMesh && previewFace?.scene !== sc) {
      previewFace?.face.dispose();
      previewFace = null;
      const fm = await conn.request("face_bytes", {});
      previewFace = { scene: sc, face: rt.loadFace(fm.arrays.face) };
    }
    const m = await conn.request("style_bytes", { path: path || null });
    const list = constraints();
    const t1 = performance.now();
    const style = rt.loadStyle(m.arrays.style);
    let editor = null, rig = null, r, applyMs;
    try {
      editor = style.createEditor({ targetNeutral: asF64(m.arrays.neutral_f64), face: withMesh ? previewFace.face : null,
        vertexType: "float32" });
      const a = performance.now();
      editor.setConstraints(list);
      if (m.header.key_frames) editor.setKeyFrames("style"); // the style learnt here, as Apply style applies it
      if (m.arrays.weights_f64) { // a rig take: its weights through the rig, the edit and back (Apply style's path)
        rig = rt.createRig({ neutral: asF64(m.arrays.rig_neutral_f64), deltas: asF64(m.arrays.rig_deltas_f64),
          lower: asF64(m.arrays.rig_lower_f64), upper: asF64(m.arrays.rig_upper_f64) });
        editor.setWeightSpace(m.header.weight_space);
        editor.setRig(rig);
        r = editor.editSequenceWeights(asF64(m.arrays.weights_f64), { mesh: withMesh });
      } else {
        r = editor.editSequence(asF64(m.arrays.markers_f64));
      }
      applyMs = performance.now() - a;
    } finally {
      editor?.dispose();
      rig?.dispose();
      style.dispose();
    }
    S.result = new Float32Array(r.markers);
    S.confidence = new Float32Array(r.confidence);
    S.resultWeights = r.weights ? new Float32Array(r.weights) : null;
    S.resultVersion = m.header.version;
    S.preview = { vertices: r.vertices, keyFrames: !!m.header.key_frames, version: m.header.version };
    applyState(m.header);
    if ($("view-mode").value === "edited") $("view-mode").value = "side";
    resetView();
    showFrame(S.frame);
    const what = `${list.length} constraint${list.length === 1 ? "" : "s"}${r.vertices ? ", mesh" : ""}`;
    $("timings").textContent = `page-side apply (WebAssembly) ${applyMs.toFixed(1)} ms for ${m.header.n_frames} ` +
      `frames (${what}); fetch ${(t1 - t0).toFixed(0)} ms`;
    setStatus(`style previewed in the page on ${m.header.n_frames} frames (Apply style to export it)`);
    return { applyMs, fetchMs: t1 - t0, frames: m.header.n_frames, markers: Array.from(r.markers),
      confidence: Array.from(r.confidence), constraints: list.length, nVertices: editor ? editor.vertexCount : 0,
      keyFrames: !!m.header.key_frames, weights: r.weights ? Array.from(r.weights) : null,
      weightSpace: m.header.weight_space ?? null };
  });
}
// The preview's mesh of frame f (the runtime's vertices), while the shown result is that preview's and the
// frame shows it (an edited frame shows its edit, which the preview's mesh follows only with the key frames).
function previewVertices(f) {
  const p = S.preview, n = S.scene.rest ? S.scene.rest.length : 0;
  if (!p || !p.vertices || p.version !== S.version || S.resultVersion !== p.version) return null;
  if (S.edits.has(f) && !p.keyFrames) return null;
  return p.vertices.subarray(f * n, (f + 1) * n);
}

// ------------------------------------------------------------------------------------------ start
async function main() {
  const canvas = $("gl");
  await MeshoptSimplifier.ready.catch(() => {});  // without WebAssembly: no drag-time simplification
  renderer = new THREE.WebGLRenderer({ canvas, antialias: !FAST });
  basePixelRatio = FAST ? 0.5 : Math.min(window.devicePixelRatio, 2);
  renderer.setPixelRatio(basePixelRatio);
  renderer.setClearColor(0x2a2d33);
  scene3 = new THREE.Scene();
  camera = new THREE.PerspectiveCamera(30, 1, 0.1, 1000);
  controls = new OrbitControls(camera, canvas);
  controls.addEventListener("change", requestRender);
  canvas.addEventListener("pointerdown", onPointerDown, { capture: true });
  canvas.addEventListener("pointermove", onPointerMove);
  canvas.addEventListener("pointerup", onPointerUp);
  canvas.addEventListener("pointercancel", onPointerUp);
  canvas.addEventListener("pointerleave", () => { $("marker-tip").hidden = true; canvas.classList.remove("over-marker"); });
  window.addEventListener("resize", () => { requestRender(); drawStrip(); });

  $("reset-view").onclick = resetView;
  $("view-mode").onchange = () => { resetView(); showFrame(S.frame); };
  $("scrub").oninput = (e) => showFrame(parseInt(e.target.value, 10));
  $("strip").onclick = (e) => {
    const r = e.target.getBoundingClientRect();
    showFrame(Math.max(0, Math.min(S.scene.n_frames - 1, Math.floor((e.clientX - r.left) / r.width * S.scene.n_frames))));
  };
  $("play").onclick = togglePlay;
  $("undo").onclick = () => frameOp("undo");
  $("redo").onclick = () => frameOp("redo");
  $("reset-frame").onclick = () => frameOp("reset", { frame: S.frame });
  $("learn").onclick = learnAndApply;
  $("export-npz").onclick = () => fileOp("export", { path: pathWith(".npz") });
  $("export-glb").onclick = () => fileOp("export", { path: pathWith(".glb") });
  $("export-csv").onclick = () => fileOp("export", { path: pathWith(".csv") });
  $("save-style").onclick = () => fileOp("save_style", { path: pathWith(".cgp") });
  $("load-seq").onclick = () => loadSequence($("seq-files").value);
  $("save-edits").onclick = () => saveEdits();
  $("load-edits").onclick = () => loadEdits($("edits-files").value);
  $("apply-style").onclick = () => applyStyle($("style-files").value);
  $("preview-style").onclick = () => previewStyle($("style-files").value);
  window.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && e.target.type !== "range") return;
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") { e.preventDefault(); frameOp(e.shiftKey ? "redo" : "undo"); }
    else if (e.key === " " && !["BUTTON", "SELECT"].includes(e.target.tagName)) { e.preventDefault(); togglePlay(); }
    else if (e.key === "r" || e.key === "R") resetView();
    else if (e.key === "ArrowRight") showFrame(Math.min(S.scene.n_frames - 1, S.frame + 1));
    else if (e.key === "ArrowLeft") showFrame(Math.max(0, S.frame - 1));
  });

  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  conn = new Connection(`${proto}//${location.host}/ws`);
  await conn.opened;
  setStatus("loading the sequence…");
  const m = await conn.request("scene");
  buildScene(m);
  await Promise.all([refreshRecommended(), refreshFiles()]);
  setStatus(`ready: drag a marker to edit frame ${S.frame}`);
  S.ready = true;
}

// Debug and test hooks: the page's state, read by tests/python/test_studio.py and bench/bench_studio.py.
window.__studio = {
  S,
  get ready() { return S.ready; },
  request: (op, args) => conn.request(op, args).then((m) => ({ header: m.header,
    arrays: Object.fromEntries(Object.entries(m.arrays).map(([k, v]) => [k, Array.from(v)])) })),
  raw: (text) => conn.raw(text),
  showFrame, learnAndApply, loadSequence, applyStyle, previewStyle, constraints,
  exportTo: (path) => fileOp("export", { path }),
  saveEdits, loadEdits,
  saveStyle: (path) => fileOp("save_style", { path }),
  markerScreen: (j) => markerScreen(j),
  marker: (j) => Array.from(shown.subarray(3 * j, 3 * j + 3)),
  vertices: () => (geomE ? Array.from(geomE.attributes.position.array) : null),
  frameMarkers: (f) => Array.from(framesMarkers(f)),
  setFollow: (v) => { if (!$("follow").disabled) $("follow").value = v || ""; },
  setPath: (v) => { $("drag-path").value = v; },
  setView: (v) => { $("view-mode").value = v; resetView(); showFrame(S.frame); },
  resetView,
  // what the view draws now: the edited mesh's index size, whether it shares the full mesh's vertex buffers
  drawn: () => ({ indexCount: editedMesh ? editedMesh.geometry.index.count : 0, lightDrag: LIGHT_DRAG,
    sharesBuffers: editedMesh ? editedMesh.geometry.attributes.position === geomE.attributes.position : null,
    pixelRatio: renderer.getPixelRatio() }),
  dragIndex: () => (S.lod ? Array.from(S.lod.edited.index.array) : null),
  // the in-page preview's mesh of frame f (null without one) and the edited mesh the view draws now
  previewVertices: (f) => { const v = previewVertices(f); return v ? Array.from(v) : null; },
  shownVertices: () => (geomE ? Array.from(geomE.attributes.position.array) : null),
  markerColour: (j) => regionColour(S.scene.regions[j]),
  hoverTip: () => ($("marker-tip").hidden ? null : $("marker-tip").textContent),
  camera: () => ({ position: camera.position.toArray(), direction: camera.getWorldDirection(new THREE.Vector3()).toArray(),
    fov: camera.fov, height: renderer.domElement.getBoundingClientRect().height }),
};

main().catch((e) => setStatus(`start-up failed: ${e.message}`, true));
