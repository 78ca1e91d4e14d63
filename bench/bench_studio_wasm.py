"""The studio's "Preview here" (the style applied in the page by build-wasm/cgp_runtime.wasm, served from the
studio's static folder) against "Apply style" (one request: the server applies it and sends the result), for
the 500-frame built-in sample, in the same run: the page-side apply alone (editSequence over 500 frames), the
click-to-result time of both buttons' calls, and StyleModel.apply in the server's process for reference.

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
            page.evaluate("__studio.previewStyle('')")  # instantiate the module once (not timed)
            page_ms, preview_ms, server_ms = [], [], []
            for _ in range(REPS):
                t = time.perf_counter()
                out = page.evaluate("__studio.previewStyle('').then((r) => ({applyMs: r.applyMs, frames: r.frames}))")
                preview_ms.append(1000 * (time.perf_counter() - t))
                page_ms.append(out["applyMs"])
                assert out["frames"] == FRAMES
                t = time.perf_counter()
                page.evaluate("__studio.applyStyle('')")
                server_ms.append(1000 * (time.perf_counter() - t))
            print(f"bench_studio_wasm: built-in sample, {FRAMES} frames, {seq.n_markers} markers, 2 edits; chromium "
                  f"{b.version}; {WASM.stat().st_size} bytes of cgp_runtime.wasm; {REPS} repetitions; load average "
                  f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
            b.close()
    finally:
        proc.terminate()
        proc.wait(10)
    pm, pp = stats(page_ms)
    vm, vp = stats(preview_ms)
    sm, sp = stats(server_ms)
    line(f"page-side apply (WebAssembly editSequence, {FRAMES} frames)", pm, pp, "Apply style (server)", sm)
    line("Preview here, call to result (fetch bytes + apply + show)", vm, vp, "Apply style (server)", sm)
    print(f"{'Apply style, call to result (request, server apply, reply)':<58} median {sm:8.2f} ms  p99 {sp:8.2f} ms")


if __name__ == "__main__":
    main()
