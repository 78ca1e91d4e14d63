"""The studio's "Preview here": the page applies a style itself with the WebAssembly runtime
(static/cgp_runtime.wasm, copied there by `make test-wasm`; bindings/wasm/cgp.mjs bundled into the page),
from the bytes the server's `style_bytes` op sends, and must show what the server's `apply_style` computes
(StyleModel.apply) to 1e-6. The server side is checked without a browser too."""
import pathlib

import numpy as np
import pytest

import cgp
from cgp.errors import StateError

pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
from cgp.studio import Folders, StudioSession  # noqa: E402
from test_studio import FRAMES, Page, _session_of, browser, server  # noqa: E402,F401  (the module's fixtures)

REPO = pathlib.Path(__file__).resolve().parents[2]
WASM = REPO / "python" / "cgp" / "studio" / "static" / "cgp_runtime.wasm"


def test_style_bytes_op(tmp_path):
    seq = cgp.sample.sequence(0, 40)
    s = StudioSession(seq, Folders([tmp_path]), "sample")
    with pytest.raises(StateError, match="no style yet"):
        s.handle({"op": "style_bytes"})
    e = seq.markers[10].copy()
    e[:30, 1] += 0.5
    s.edit_session.edit(10, e)
    s.handle({"op": "apply", "constraints": []})
    header, arrays = s.handle({"op": "style_bytes"})
    assert header["n_frames"] == 40 and header["n_markers"] == seq.n_markers
    assert bytes(arrays["style"]) == s.style.to_bytes()
    markers = arrays["markers_f64"].view("<f8").reshape(seq.markers.shape)
    np.testing.assert_array_equal(markers, seq.markers)  # float64, bit for bit
    np.testing.assert_array_equal(arrays["neutral_f64"].view("<f8").reshape(-1, 3), seq.markers[seq.neutral])
    again = cgp.StyleModel.from_bytes(bytes(arrays["style"]))
    np.testing.assert_allclose(again.apply(seq).markers, s.style.apply(seq).markers, rtol=0, atol=1e-12)


def test_preview_in_the_page_equals_the_server_apply(browser, server):  # noqa: F811
    if not WASM.is_file():
        pytest.skip(f"{WASM} is missing: `make test-wasm` builds the WebAssembly runtime and copies it there")
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    try:
        session = _session_of(server, before)
        page.js("__studio.setFollow(''); __studio.showFrame(20)")
        page.drag_marker(0, 0, -20)
        page.page.click("#learn")
        page.page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=60000)
        out = page.js("__studio.previewStyle('')")
        assert out is not None, page.js("document.getElementById('status').textContent")
        ref = session.style.apply(session.sequence, mesh=False)
        assert out["frames"] == FRAMES
        markers = np.array(out["markers"]).reshape(ref.markers.shape)
        assert np.abs(markers - session.sequence.markers).max() > 1e-3  # the style moved something
        np.testing.assert_allclose(markers, ref.markers, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["confidence"], ref.confidence, rtol=0, atol=1e-6)
        print(f"page-side apply (WebAssembly, chromium): {out['applyMs']:.1f} ms for {FRAMES} frames")
        assert "page-side apply" in page.js("document.getElementById('timings').textContent")
        assert page.errors() == []
    finally:
        page.close()
