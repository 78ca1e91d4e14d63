"""The studio's "Preview here": the page applies a style itself with the WebAssembly runtime
(static/cgp_runtime.wasm, copied there by `make test-wasm`; bindings/wasm/cgp.mjs bundled into the page),
from the bytes the server's `style_bytes` op sends, with the page's current constraints and the mesh (the
`face_bytes` op's face file, fetched once per opened sequence), and must show what the server's
`apply_style` computes (markers, confidence, the result meshes) to 1e-6. The server side is checked without a
browser too."""
import pathlib

import numpy as np
import pytest

import cgp
from cgp.errors import InvalidArgumentError, StateError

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
    # a rig take (the sample is one): the rig at the markers and the take's weights, for the page's weights path
    rig, mv = seq.rig, seq.rig.marker_vertices
    f64 = lambda name: arrays[name].view("<f8")  # noqa: E731
    np.testing.assert_array_equal(f64("rig_neutral_f64"), rig.neutral[mv].ravel())
    np.testing.assert_array_equal(f64("rig_deltas_f64"), rig.deltas[:, mv].ravel())
    np.testing.assert_array_equal(f64("rig_lower_f64"), np.zeros(rig.n_shapes))
    np.testing.assert_array_equal(f64("rig_upper_f64"), np.ones(rig.n_shapes))
    np.testing.assert_array_equal(f64("weights_f64"), seq.weights.ravel())
    assert header["weight_space"] == s.style.apply(seq, mesh=False).report["weight_space"]["space"]
    markers_only = cgp.Sequence(seq.markers, seq.layout, seq.fps, neutral=seq.neutral)
    s2 = StudioSession(markers_only, Folders([tmp_path]), "markers")
    s2.edit_session.edit(10, e)
    s2.handle({"op": "apply", "constraints": []})
    h2, a2 = s2.handle({"op": "style_bytes"})
    assert "weight_space" not in h2 and "weights_f64" not in a2



def test_style_bytes_refuses_another_layout_as_apply_style_does(tmp_path):
    """A style learnt on one take, then another take of another layout opened: Apply style refused it, but
    style_bytes sent the style with the new take's markers, so the in-page preview showed a result the server
    refuses (the runtime only sees the marker count). Both now refuse it with the same message."""
    seq = cgp.sample.sequence(0, 20)
    lay = seq.layout
    other = cgp.Sequence(seq.markers.copy(), cgp.MarkerLayout([n + "_x" for n in lay.names], list(lay.regions)),
                         seq.fps, units=seq.units)
    other.save(tmp_path / "other.npz")
    s = StudioSession(seq, Folders([tmp_path]), "sample")
    e = seq.markers[3].copy()
    e[0, 0] += 0.5
    s.edit_session.edit(3, e)
    s.handle({"op": "apply", "constraints": []})
    s.handle({"op": "load", "path": "other.npz"})
    with pytest.raises(InvalidArgumentError, match="layout differs") as refused:
        s.handle({"op": "apply_style"})
    with pytest.raises(InvalidArgumentError, match="layout differs") as also:
        s.handle({"op": "style_bytes"})
    assert str(also.value) == str(refused.value)


def test_face_bytes_op(tmp_path):
    seq = cgp.sample.sequence(0, 20)
    s = StudioSession(seq, Folders([tmp_path]), "sample")
    header, arrays = s.handle({"op": "face_bytes"})
    face = cgp.Face.from_bytes(bytes(arrays["face"]))
    assert header["n_vertices"] == face.n_vertices == len(seq.rest_vertices) and face.dtype == "float32"
    again = s.handle({"op": "face_bytes"})[1]["face"]
    assert again is arrays["face"] or bytes(again) == bytes(arrays["face"])  # made once per sequence
    # the face's mesh is the server's result mesh: the runtime's editor with this face gives the meshes of
    # StyleModel.apply (the server's apply), to 1e-6 of the face's size (float32 vertices)
    e = seq.markers[5].copy()
    e[:30, 1] += 0.5
    s.edit_session.edit(5, e)
    s.handle({"op": "apply", "constraints": []})
    ref = s.style.apply(seq)
    ed = cgp.Editor(s.style, face=face, float32_output=True)
    markers, verts, _, _ = ed.edit_sequence(seq.markers, mesh=True)
    np.testing.assert_allclose(markers, ref.markers, rtol=0, atol=1e-9)
    V = seq.rest_vertices
    size = float(np.sqrt(((V - V.mean(0)) ** 2).sum(1).mean()))
    np.testing.assert_allclose(verts, ref.mesh, rtol=0, atol=1e-6 * size)
    markers_only = cgp.Sequence(seq.markers, seq.layout, seq.fps, neutral=seq.neutral)
    s2 = StudioSession(markers_only, Folders([tmp_path]), "markers")
    with pytest.raises(StateError, match="no mesh"):
        s2.handle({"op": "face_bytes"})


def _check_preview_weights(page, session, out, ref):
    """On a rig take (the studio's sample is one) the preview runs the weights path: its result weights, those
    the page shows (S.resultWeights, float32), are the server's Apply style's to 1e-6, in the same space."""
    seq = session.sequence
    assert seq.rig is not None and ref.weights is not None, "the studio's sample is expected to be a rig take"
    K = len(seq.rig.names)
    assert out["weightSpace"] == ref.report["weight_space"]["space"]
    W = np.array(out["weights"]).reshape(seq.n_frames, K)
    assert np.abs(W - seq.weights).max() > 1e-3  # the style changed the weights
    np.testing.assert_allclose(W, ref.weights, rtol=0, atol=1e-6)
    shown = np.array(page.js("Array.from(__studio.S.resultWeights)")).reshape(seq.n_frames, K)
    np.testing.assert_allclose(shown, ref.weights, rtol=0, atol=1e-6)


def _learnt_page(browser, server):  # noqa: F811
    """A new page on the studio with one edit (frame 20) learnt: (Page, its StudioSession)."""
    if not WASM.is_file():
        pytest.skip(f"{WASM} is missing: `make test-wasm` builds the WebAssembly runtime and copies it there")
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    session = _session_of(server, before)
    page.js("__studio.setFollow(''); __studio.showFrame(20)")
    page.drag_marker(0, 0, -20)
    page.page.click("#learn")
    page.page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=60000)
    return page, session


def test_preview_with_constraints_and_mesh_equals_the_server_apply(browser, server):  # noqa: F811
    page, session = _learnt_page(browser, server)
    try:
        # the page's constraint panel: mouth width x1.2, the left eye x0.7, only the mouth, eyes and brows move
        page.js("""(() => {
          const on = (id, v) => { document.getElementById(`s-on-${id}`).checked = true;
                                  document.getElementById(`s-${id}`).value = v; };
          on(0, '1.2'); on(2, '0.7');
          for (const r of ['mouth', 'eyes', 'forehead']) {
            const el = document.querySelector(`#c-regions input[data-region="${r}"]`);
            if (el) el.checked = true;
          }
        })()""")
        listed = page.js("__studio.constraints()")
        assert [c["type"] for c in listed][-2:] == ["MouthWidth", "EyeOpenness"] and len(listed) >= 2, listed
        out = page.js("__studio.previewStyle('')")
        assert out is not None, page.js("document.getElementById('status').textContent")
        assert out["constraints"] == len(listed) and out["keyFrames"] is True
        session.handle({"op": "apply_style", "path": None, "constraints": listed})  # the server's Apply style
        ref = session.result[1]
        assert out["frames"] == FRAMES and out["nVertices"] == ref.mesh.shape[1]
        markers = np.array(out["markers"]).reshape(ref.markers.shape)
        plain = session.style.apply(session.sequence, mesh=False, key_frames=True)
        assert np.abs(markers - plain.markers).max() > 1e-3  # the constraints moved something
        np.testing.assert_allclose(markers, ref.markers, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["confidence"], ref.confidence, rtol=0, atol=1e-6)
        _check_preview_weights(page, session, out, ref)
        # the mesh: the page's runtime (float32 basis of the face file) against the server's result meshes, to
        # 1e-6 of the face's size (float32 vertices)
        V = session.sequence.rest_vertices
        size = float(np.sqrt(((V - V.mean(0)) ** 2).sum(1).mean()))
        for f in (0, 20, 77, FRAMES - 1):
            v = np.array(page.js(f"__studio.previewVertices({f})")).reshape(-1, 3)
            np.testing.assert_allclose(v, ref.mesh[f], rtol=0, atol=1e-6 * size, err_msg=f"frame {f}")
        # and the view draws it: the shown frame's edited mesh is the preview's
        page.js("__studio.showFrame(77)")
        assert page.js("__studio.shownVertices()") == page.js("__studio.previewVertices(77)")
        assert "1 constraint" in page.js("document.getElementById('timings').textContent") or \
            f"{len(listed)} constraints, mesh" in page.js("document.getElementById('timings').textContent")
        assert page.errors() == []
    finally:
        page.close()


def test_preview_in_the_page_equals_the_server_apply(browser, server):  # noqa: F811
    page, session = _learnt_page(browser, server)
    try:
        out = page.js("__studio.previewStyle('')")
        assert out is not None, page.js("document.getElementById('status').textContent")
        ref = session.style.apply(session.sequence, mesh=False, key_frames=True)  # as op_apply_style
        assert out["frames"] == FRAMES
        markers = np.array(out["markers"]).reshape(ref.markers.shape)
        assert np.abs(markers - session.sequence.markers).max() > 1e-3  # the style moved something
        np.testing.assert_allclose(markers, ref.markers, rtol=0, atol=1e-6)
        np.testing.assert_allclose(out["confidence"], ref.confidence, rtol=0, atol=1e-6)
        session.handle({"op": "apply_style", "path": None, "constraints": []})  # the server's Apply style
        _check_preview_weights(page, session, out, session.result[1])
        print(f"page-side apply (WebAssembly, chromium): {out['applyMs']:.1f} ms for {FRAMES} frames")
        assert "page-side apply" in page.js("document.getElementById('timings').textContent")
        assert page.errors() == []
    finally:
        page.close()
