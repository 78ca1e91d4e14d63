"""Studio benchmark: drag-to-redraw latency on the page (local path: the deformer basis applied in the page)
against the server path (one WebSocket round trip per pointer move: the server's deformer), and the time of
"learn and apply" for the 500-frame built-in sample through the studio against the same EditSession calls made
directly in Python, all in the same run.

The real server on a loopback port, driven by Debian's chromium through Playwright (real mouse events). A
drag-to-redraw sample is the time from the pointer event to the end of the redraw (the page waits for the frame
with a 1-pixel read-back); the server path also includes the request, the server's deform and the binary reply.
Chromium runs with --disable-gpu (SwiftShader), so the redraw itself is software rendering on a shared 2-core
machine. Env CGP_BENCH_QUICK=1: fewer repetitions. Skips with a message when chromium or playwright is missing.
"""
import os
import socket
import time
import warnings

import numpy as np

import cgp

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
MOVES = 40 if QUICK else 120
APPLY_REPS = 3 if QUICK else 7
FRAMES = 500
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
EDITS = {60: ("brow_inner_L", -30), 200: ("mouth_corner_L", -25), 330: ("brow_inner_R", -30),
         450: ("mouth_corner_R", -25)}


def stats(x):
    x = np.asarray(x, dtype=np.float64)
    return float(np.median(x)), float(np.percentile(x, 99))


def line(name, med, p99, peer_name, peer_med, unit="ms"):
    print(f"{name:<58} median {med:8.2f} {unit}  p99 {p99:8.2f} {unit} | {peer_name} {peer_med:8.2f} {unit} "
          f"| ratio {peer_med / med:6.2f}x")


def start_server(folder):
    """`cgp studio` in its own process (so the benchmark's Playwright client does not share its GIL)."""
    import subprocess
    import sys
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    proc = subprocess.Popen([sys.executable, "-W", "ignore", "-m", "cgp.cli", "studio", "--port", str(port),
                             "--folder", folder], stdout=subprocess.PIPE, text=True)
    line_ = proc.stdout.readline()
    if "http://" not in line_:
        proc.kill()
        raise RuntimeError(f"cgp studio did not start: {line_!r}")
    return proc, f"http://127.0.0.1:{port}/"


def main():
    import importlib
    try:
        for mod in ("starlette", "uvicorn", "cgp.studio.app"):
            importlib.import_module(mod)
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        print(f"bench_studio: skipped ({e}); pip install -r requirements-dev.txt")
        return
    if not os.path.exists(CHROMIUM):
        print(f"bench_studio: skipped ({CHROMIUM} not found: install Debian's chromium)")
        return
    warnings.simplefilter("ignore")
    import tempfile
    folder = tempfile.mkdtemp(prefix="cgp-bench-studio-")
    proc, url = start_server(folder)
    seq = cgp.sample.sequence(0, FRAMES)
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            print(f"bench_studio: built-in sample, {FRAMES} frames, {seq.n_markers} markers, "
                  f"{seq.rest_vertices.shape[0]} vertices; chromium {b.version} with --disable-gpu (SwiftShader "
                  f"software GL), {MOVES} pointer moves per path, server in its own process")
            # default: what a user gets (fast rendering on software WebGL); full: ?full, the GPU-quality path
            for quality in ("default", "full"):
                page = b.new_page(viewport={"width": 1200, "height": 800})
                page.goto(url + ("?full" if quality == "full" else ""))
                page.wait_for_function("window.__studio && window.__studio.ready", timeout=60000)
                drag_cases(page, seq, quality)
                if quality == "default":
                    apply_case(page, seq)
                page.close()
            server_share(seq, folder)
            b.close()
    finally:
        proc.terminate()
        proc.wait(10)


def drag_cases(page, seq, quality):
    page.evaluate("__studio.S.syncRender = true; __studio.setFollow('region'); __studio.showFrame(100)")

    def drag(marker, path, moves):
        page.evaluate(f"__studio.setPath('{path}'); __studio.S.timings.{path} = []; "
                      "__studio.S.timings.localUpdate = []; __studio.S.timings.serverReply = []; "
                      "__studio.S.lastDrag = null")
        pt = page.evaluate(f"__studio.markerScreen({marker})")
        page.mouse.move(pt["x"], pt["y"])
        page.mouse.down()
        for k in range(1, moves + 1):
            page.mouse.move(pt["x"] + 0.2 * k, pt["y"] - 0.25 * k)
            if path == "server":  # one pointer move per reply, so every sample is one full round trip
                page.wait_for_function(f"__studio.S.timings.server.length >= {k}")
        page.mouse.up()
        page.wait_for_function("__studio.S.lastDrag !== null")
        t = page.evaluate(f"[__studio.S.timings.{path}, __studio.S.timings.localUpdate, "
                          "__studio.S.timings.serverReply]")
        page.evaluate("__studio.request('undo')")
        return t

    i = seq.layout.index("mouth_corner_L")
    drag(i, "local", 5)  # warm: the follow coefficients of this marker (one factorisation) are cached
    local, update, _ = drag(i, "local", MOVES)
    server, _, reply = drag(i, "server", MOVES)
    lm, lp = stats(local)
    sm, sp = stats(server)
    um, up = stats(update)
    q = f"[{quality} rendering]"
    line(f"drag-to-redraw, local path (basis on the page) {q}", lm, lp, "server path", sm)
    line(f"drag-to-redraw, server path (WebSocket round trip) {q}", sm, sp, "local path", lm)
    line(f"  local path without the redraw (markers+vertices+normals) {q}", um, up, "with redraw", lm)
    rm, rp = stats(reply)
    line(f"  server path: the round trip alone (request to reply) {q}", rm, rp, "with redraw", sm)
    if quality == "default":
        chin = seq.layout.index("chin_C")
        t = time.perf_counter()
        page.evaluate(f"__studio.request('follow', {{frame: 100, marker: {chin}, follow: 'region'}})")
        cold = 1000 * (time.perf_counter() - t)
        t = time.perf_counter()
        page.evaluate(f"__studio.request('follow', {{frame: 100, marker: {chin}, follow: 'region'}})")
        warm = 1000 * (time.perf_counter() - t)
        line("drag start: first grab of a marker (one factorisation)", cold, cold, "later grabs", warm)


def apply_case(page, seq):
    """Learn and apply with 4 edited frames and KeepSpeech: the button click to the strip drawn, against the
    same EditSession calls in this process (region model fitted once, as the studio's session keeps it)."""
    for f, (name, dy) in EDITS.items():
        page.evaluate(f"__studio.setPath('local'); __studio.showFrame({f})")
        pt = page.evaluate(f"__studio.markerScreen({seq.layout.index(name)})")
        page.evaluate("__studio.S.lastDrag = null")
        page.mouse.move(pt["x"], pt["y"])
        page.mouse.down()
        page.mouse.move(pt["x"], pt["y"] + dy / 2)
        page.mouse.move(pt["x"], pt["y"] + dy)
        page.mouse.up()
        page.wait_for_function("__studio.S.lastDrag !== null")
    edits = {int(f): np.asarray(m, dtype=np.float64).reshape(-1, 3)
             for f, m in page.evaluate("Array.from(__studio.S.edits.entries()).map(([f, m]) => [f, Array.from(m)])")}
    assert sorted(edits) == sorted(EDITS)
    page.check("#c-speech")
    studio_ms, server_ms = [], []
    for _ in range(APPLY_REPS):
        page.evaluate("__studio.S.confidence = null")
        t = time.perf_counter()
        page.click("#learn")
        page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=120000)
        studio_ms.append(1000 * (time.perf_counter() - t))
        sec = page.evaluate("__studio.S.lastApplySeconds")
        server_ms.append(1000 * (sec["learn"] + sec["apply"]))
    direct_ms = []
    model = None
    for _ in range(APPLY_REPS):
        es = cgp.EditSession(seq, region_model=model)
        for f, m in edits.items():
            es.edit(f, m)
        if model is None:
            model = es._fit_region_model()
        t = time.perf_counter()
        es.learn()
        es.apply([cgp.KeepSpeech()])
        direct_ms.append(1000 * (time.perf_counter() - t))
    am, ap = stats(studio_ms)
    dm, _ = stats(direct_ms)
    line(f"learn and apply, {FRAMES} frames, 4 edits, KeepSpeech (click to strip)", am, ap,
         "EditSession.learn+apply in-process", dm)
    sm, sp = stats(server_ms)
    line("  server share: learn + apply in the studio's session", sm, sp, "EditSession.learn+apply in-process", dm)


def server_share(seq, folder):
    from cgp.studio import Folders, StudioSession
    from cgp.studio.protocol import pack
    s = StudioSession(seq, Folders([folder]))
    i = seq.layout.index("mouth_corner_L")
    req = {"op": "preview", "frame": 100, "marker": i, "offset": [0.1, 0.2, 0.0], "follow": "region"}
    s.handle(req)
    ts = []
    for _ in range(MOVES):
        t = time.perf_counter()
        pack(*s.handle(req))
        ts.append(1000 * (time.perf_counter() - t))
    pm, pp = stats(ts)
    d = s.edit_session.marker_deformer
    W = np.ascontiguousarray(d.basis, dtype=np.float32)
    rest = seq.rest_vertices.astype(np.float32)
    dH = (seq.markers[100] - seq.rest_vertices[seq.marker_vertices]).astype(np.float32)
    out = np.empty_like(rest)
    tn = []
    for _ in range(MOVES):
        t = time.perf_counter()
        np.add(rest, W @ dH, out=out)
        tn.append(1000 * (time.perf_counter() - t))
    nm, _ = stats(tn)
    line("server share of one move: preview request (deform + pack)", pm, pp, "numpy float32 rest + W @ dH", nm)


if __name__ == "__main__":
    main()
