"""The studio's "Preview here" (the style applied in the page by build-wasm/cgp_runtime.wasm, served from the
studio's static folder) against "Apply style" (one request: the server applies it and sends the result), for
the 500-frame built-in sample with the page's constraints (mouth width x1.2, left eye x0.7) and the mesh (the
runtime deforms every frame in the page from the face file the server sends once), in the same run: the
page-side apply alone (setConstraints + editSequence with the mesh over 500 frames), the click-to-result time
of both buttons' calls, and native: StyleModel.apply with the same constraints, key frames and mesh in this
process (the server's computation without the transport), alternated with the page's in each repetition.

The real `cgp studio` in its own process on a loopback port, Debian's chromium through Playwright (as
bench_studio.py). Skips with a message when chromium, playwright or the WebAssembly module is missing.
Env CGP_BENCH_QUICK=1: fewer repetitions."""
import os
import pathlib
import time
import warnings

import numpy as np

import cgp
from bench_studio import ARGS, CHROMIUM, FRAMES, line, start_server, stats
from cgp.studio.session import _constraints

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
REPS = 5 if QUICK else 15
WASM = pathlib.Path(cgp.__file__).resolve().parent / "studio" / "static" / "cgp_runtime.wasm"


def main():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        print(f"bench_studio_wasm: skipped ({e}); pip install -r requirements-dev.txt")
        return
    if not os.path.exists(CHROMIUM) or not WASM.is_file():
        print(f"bench_studio_wasm: skipped ({CHROMIUM} or {WASM} missing: `make test-wasm` builds the module)")
        return
    warnings.simplefilter("ignore")
    import tempfile
    folder = tempfile.mkdtemp(prefix="cgp-bench-studio-wasm-")
    proc, url = start_server(folder)
    seq = cgp.sample.sequence(0, FRAMES)
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = b.new_page(viewport={"width": 1200, "height": 800})
            page.goto(url)
            page.wait_for_function("window.__studio && window.__studio.ready", timeout=60000)
            for f, name, dy in ((60, "brow_inner_L", -30), (330, "mouth_corner_R", -25)):
                page.evaluate(f"__studio.setPath('local'); __studio.showFrame({f})")
                pt = page.evaluate(f"__studio.markerScreen({seq.layout.index(name)})")
                page.evaluate("__studio.S.lastDrag = null")
                page.mouse.move(pt["x"], pt["y"])
                page.mouse.down()
                page.mouse.move(pt["x"], pt["y"] + dy / 2)
                page.mouse.move(pt["x"], pt["y"] + dy)
                page.mouse.up()
                page.wait_for_function("__studio.S.lastDrag !== null")
            page.click("#learn")
            page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=120000)
            page.evaluate("""(() => {
              for (const [k, v] of [[0, '1.2'], [2, '0.7']]) {
                document.getElementById(`s-on-${k}`).checked = true;
                document.getElementById(`s-${k}`).value = v;
              }
            })()""")
            listed = page.evaluate("__studio.constraints()")
            page.wait_for_function("!__studio.S.busy")
            style_path = page.evaluate("__studio.saveStyle('bench-preview.cgp')")
            if style_path is None:
                raise RuntimeError("saving the style failed: " + page.evaluate("document.getElementById('status').textContent"))
            style = cgp.StyleModel.load(os.path.join(folder, style_path))
            constraints = _constraints({"constraints": listed})
            # instantiate the module and fetch the face file once (not timed); the page's result is native's
            first = page.evaluate("__studio.previewStyle('')")
            native = style.apply(seq, constraints, key_frames=True)
            assert first["nVertices"] == native.mesh.shape[1] and first["constraints"] == len(listed) == 2
            assert np.abs(np.array(first["markers"]).reshape(native.markers.shape) - native.markers).max() < 1e-6
            page_ms, preview_ms, server_ms, native_ms = [], [], [], []
            for _ in range(REPS):
                t = time.perf_counter()
                out = page.evaluate("__studio.previewStyle('').then((r) => ({applyMs: r.applyMs, frames: r.frames}))")
                preview_ms.append(1000 * (time.perf_counter() - t))
                page_ms.append(out["applyMs"])
                assert out["frames"] == FRAMES
                t = time.perf_counter()
                style.apply(seq, constraints, key_frames=True)
                native_ms.append(1000 * (time.perf_counter() - t))
                t = time.perf_counter()
                page.evaluate("__studio.applyStyle('')")
                server_ms.append(1000 * (time.perf_counter() - t))
            print(f"bench_studio_wasm: built-in sample, {FRAMES} frames, {seq.n_markers} markers, "
                  f"{native.mesh.shape[1]} vertices, 2 edits, constraints {[c['type'] for c in listed]}; chromium "
                  f"{b.version}; {WASM.stat().st_size} bytes of cgp_runtime.wasm; {REPS} repetitions; load average "
                  f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
            b.close()
    finally:
        proc.terminate()
        proc.wait(10)
    pm, pp = stats(page_ms)
    vm, vp = stats(preview_ms)
    sm, sp = stats(server_ms)
    nm, np99 = stats(native_ms)
    line(f"page-side apply (WebAssembly, {FRAMES} frames, 2 constraints, mesh)", pm, pp, "native StyleModel.apply", nm)
    print(f"{'native StyleModel.apply (same constraints, key frames, mesh)':<58} median {nm:8.2f} ms  p99 {np99:8.2f} ms")
    line(f"page-side apply (WebAssembly, {FRAMES} frames, 2 constraints, mesh)", pm, pp, "Apply style (server)", sm)
    line("Preview here, call to result (fetch bytes + apply + show)", vm, vp, "Apply style (server)", sm)
    print(f"{'Apply style, call to result (request, server apply, reply)':<58} median {sm:8.2f} ms  p99 {sp:8.2f} ms")


if __name__ == "__main__":
    main()
