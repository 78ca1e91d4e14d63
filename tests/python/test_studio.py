"""cgp studio: the server's session logic (no browser), then the real page in Debian's chromium driven by
Playwright against the real server on a loopback port. Screenshots go to tests/output/studio/."""

import json
import os
import pathlib
import socket
import threading
import time

import numpy as np
import pytest

import cgp
from cgp.errors import InvalidArgumentError, StateError

pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
pytest.importorskip("uvicorn", reason="the studio needs uvicorn (pip install 'cgp[studio]')")
from cgp.studio import Folders, StudioSession, create_app, sequence_factory  # noqa: E402
from cgp.studio.protocol import pack, unpack  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]
OUTPUT = REPO / "tests" / "output" / "studio"
STATIC = REPO / "python" / "cgp" / "studio" / "static" / "app.js"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
FRAMES = 200


@pytest.fixture(scope="module")
def seq():
    return cgp.sample.sequence(0, FRAMES)


def _region_follow_reference(seq, base, i, offset):
    """Independent reference of a region-follow drag: a thin-shell solve (mode="solve") with the dragged
    marker and every marker of the other regions as handles, the dragged one moved by `offset`."""
    lay = seq.layout
    M = seq.n_markers
    handles = sorted({i} | {j for j in range(M) if lay.regions[j] != lay.regions[i]})
    mv = seq.marker_vertices
    d = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, mv[handles], mode="solve")
    off = np.zeros((len(handles), 3))
    off[handles.index(i)] = offset
    disp = d.deform(seq.rest_vertices[mv[handles]] + off) - seq.rest_vertices
    out = base + disp[mv]
    out[handles] = base[handles] + off
    return out


def _mesh_reference(seq, markers):
    d = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices, mode="solve")
    return d.deform(markers)


# ------------------------------------------------------------------------------------------ without a browser

def test_protocol_round_trip(rng):
    a = rng.standard_normal((7, 3)).astype(np.float32)
    b = np.arange(5, dtype=np.uint32)
    msg = pack({"id": 3, "op": "x"}, {"a": a, "b": b})
    n = int.from_bytes(msg[:4], "little")
    assert (4 + n) % 8 == 0
    h, arrs = unpack(msg)
    assert h["id"] == 3 and h["op"] == "x"
    np.testing.assert_array_equal(arrs["a"], a)
    np.testing.assert_array_equal(arrs["b"], b)
    assert all(buf["offset"] % 8 == 0 for buf in h["buffers"])


def test_session_drag_undo_redo_and_bad_input(seq, tmp_path):
    s = StudioSession(seq, Folders([tmp_path]))
    i = seq.layout.index("mouth_corner_L")
    off = np.array([1.5, -0.5, 0.25])
    h, bufs = s.handle({"op": "drag", "frame": 10, "marker": i, "offset": off.tolist(), "follow": "region"})
    expected = _region_follow_reference(seq, seq.markers[10], i, off)
    np.testing.assert_allclose(s.edit_session.edits[10], expected, atol=1e-6)
    np.testing.assert_allclose(bufs["markers"], expected, atol=1e-4)
    # the server preview equals the committed drag, and its mesh the marker deformer's mesh
    _, pv = s.handle({"op": "preview", "frame": 11, "marker": i, "offset": off.tolist(), "follow": "region"})
    np.testing.assert_allclose(pv["markers"], _region_follow_reference(seq, seq.markers[11], i, off), atol=1e-4)
    np.testing.assert_allclose(pv["vertices"], _mesh_reference(seq, pv["markers"].astype(np.float64)), atol=1e-3)
    assert 11 not in s.edit_session.edits  # a preview records nothing
    s.handle({"op": "reset", "frame": 10})
    assert s.edit_session.edits == {}
    s.handle({"op": "undo"})
    np.testing.assert_allclose(s.edit_session.edits[10], expected)
    s.handle({"op": "undo"})
    assert s.edit_session.edits == {}
    with pytest.raises(StateError, match="undo"):
        s.handle({"op": "undo"})
    s.handle({"op": "redo"})
    assert list(s.edit_session.edits) == [10]
    before = s.edit_session.edits
    bad = [({"op": "nope"}, "op"), ({"op": "drag", "frame": FRAMES, "marker": 0, "offset": [0, 0, 0]}, "frame"),
           ({"op": "drag", "frame": 0, "marker": -1, "offset": [0, 0, 0]}, "marker"),
           ({"op": "drag", "frame": 0, "marker": 0, "offset": [0, "a", 0]}, "offset"),
           ({"op": "drag", "frame": 0, "marker": 0, "offset": [0, float("nan"), 0]}, "offset"),
           ({"op": "drag", "frame": 0, "marker": 0, "offset": [0, 0, 0], "follow": "x"}, "follow"),
           ({"op": "apply", "constraints": [{"type": "Nope"}]}, "type"), ("[]", "object")]
    for msg, word in bad:
        with pytest.raises(InvalidArgumentError, match=word):
            s.handle(msg)
    assert {f: m.tolist() for f, m in s.edit_session.edits.items()} == {f: m.tolist() for f, m in before.items()}


def test_session_keep_speech_modes(seq, tmp_path):
    """The constraint panel's "keep speech: its motion" sends KeepSpeech with offset "style": the speech
    components follow the input shifted by the style's mean edit (exactly: they stay at the input)."""
    s = StudioSession(seq, Folders([tmp_path]))
    for f, name in ((20, "mouth_corner_L"), (120, "mouth_corner_R")):
        s.handle({"op": "drag", "frame": f, "marker": seq.layout.index(name), "offset": [0, -2, 0],
                  "follow": "region"})
    _, exact = s.handle({"op": "apply", "constraints": [{"type": "KeepSpeech"}]})
    _, shifted = s.handle({"op": "apply", "constraints": [{"type": "KeepSpeech", "offset": "style"}]})
    model, gp = s.style.region_model, s.style.gp
    speech = model.labels == "speech"
    assert speech.any()
    X = model.encode(seq.markers)
    held = np.setdiff1d(np.arange(FRAMES), [20, 120])
    de = model.encode(exact["result"].astype(np.float64)) - X
    ds = model.encode(shifted["result"].astype(np.float64)) - X
    np.testing.assert_allclose(de[held][:, speech], 0, atol=1e-3)  # float32 markers on the wire
    np.testing.assert_allclose(ds[held][:, speech], np.broadcast_to(gp.mean_edit()[speech],
                                                                    (len(held), speech.sum())), atol=1e-3)
    assert np.abs(gp.mean_edit()[speech]).max() > 0.05
    with pytest.raises(InvalidArgumentError, match="offset"):
        s.handle({"op": "apply", "constraints": [{"type": "KeepSpeech", "offset": "mean"}]})


def test_session_rig_take_weights(tmp_path, rng):
    """A Live Link take opened through its rig: the scene carries the shape names and input weights, apply
    the edited weights (as EditSession computes them), and a .csv export writes them over the take."""
    from test_formats_weights import live_link_take
    rig = cgp.sample.face(seed=0).rig
    live_link_take(tmp_path / "take.csv", rng, F=90)
    take = cgp.load_sequence(tmp_path / "take.csv", rig=rig)
    s = StudioSession(take, Folders([tmp_path]))
    h, bufs = s.handle({"op": "scene"})
    assert h["shape_names"] == list(rig.names)
    np.testing.assert_allclose(bufs["weights"], take.weights, atol=1e-6)
    i = take.layout.index("brow_inner_L")
    for f in (10, 60):
        s.handle({"op": "drag", "frame": f, "marker": i, "offset": [0, 2, 0], "follow": "region"})
    h, bufs = s.handle({"op": "apply", "constraints": []})
    ref = cgp.EditSession(take)
    for f, m in s.edit_session.edits.items():
        ref.edit(f, m)
    np.testing.assert_allclose(bufs["result_weights"], ref.apply([]).weights, atol=1e-5)
    s.handle({"op": "export", "path": "edited.csv"})
    names, W, fps = cgp.formats.read_arkit_csv(tmp_path / "edited.csv")
    assert fps == 60 and W.shape == (90, 61)
    plain = StudioSession(cgp.Sequence(take.markers, take.layout, take.fps), Folders([tmp_path]))
    assert "shape_names" not in plain.handle({"op": "scene"})[0]
    with pytest.raises(InvalidArgumentError, match="rig"):
        plain.handle({"op": "export", "path": "x.csv"})


def test_session_saves_and_loads_edits(seq, tmp_path):
    s = StudioSession(seq, Folders([tmp_path]))
    i = seq.layout.index("brow_inner_R")
    with pytest.raises(StateError, match="no edits"):
        s.handle({"op": "save_edits", "path": "keys.edits.npz"})
    for f in (5, 40):
        s.handle({"op": "drag", "frame": f, "marker": i, "offset": [0, 2, 0], "follow": "region"})
    h, bufs = s.handle({"op": "save_edits", "path": "keys.edits.npz"})
    assert h["frames"] == [5, 40] and h["path"] == str(tmp_path / "keys.edits.npz")
    saved = cgp.load_edits(tmp_path / "keys.edits.npz", seq.layout, seq.n_frames)
    for f in (5, 40):
        np.testing.assert_array_equal(saved[f], s.edit_session.edits[f])
    listing = s.handle({"op": "files"})[0]
    assert listing["edits"] == [str(tmp_path / "keys.edits.npz")]
    assert str(tmp_path / "keys.edits.npz") not in listing["sequences"]
    # another page: loading keeps its own other edits, each loaded frame one undoable step
    t = StudioSession(seq, Folders([tmp_path]))
    t.handle({"op": "drag", "frame": 7, "marker": i, "offset": [0, -1, 0], "follow": None})
    h, bufs = t.handle({"op": "load_edits", "path": "keys.edits.npz"})
    assert h["frames"] == [5, 40] and h["edited"] == [5, 7, 40] and bufs["edit_markers"].shape == (3, 90, 3)
    np.testing.assert_allclose(bufs["edit_markers"][2], s.edit_session.edits[40], atol=1e-4)
    t.handle({"op": "undo"})
    assert t.edit_session.edited_frames == [5, 7]
    for path, err in (("keys.npz", InvalidArgumentError), ("../x.edits.npz", PermissionError),
                      ("missing.edits.npz", InvalidArgumentError)):
        with pytest.raises(err):
            t.handle({"op": "load_edits", "path": path})
    assert t.edit_session.edited_frames == [5, 7]


@pytest.mark.parametrize("follow", [None, "region", "face"])
def test_session_drag_equals_edit_session_drag(seq, tmp_path, follow):
    s = StudioSession(seq, Folders([tmp_path]))
    ref = cgp.EditSession(seq)
    for f, name, off in ((7, "brow_inner_R", (0.3, 2.0, -0.4)), (7, "chin_C", (-1.0, 0.0, 0.5)),
                         (9, "nose_tip", (0.0, 0.0, 1.5))):
        i = seq.layout.index(name)
        s.handle({"op": "drag", "frame": f, "marker": i, "offset": list(off), "follow": follow})
        ref.drag(f, {name: off}, follow=follow)
    assert sorted(s.edit_session.edits) == sorted(ref.edits) == [7, 9]
    for f in (7, 9):
        np.testing.assert_allclose(s.edit_session.edits[f], ref.edits[f], atol=1e-4)
    # no per-marker basis kept: at most the marker deformer (handles = every marker's vertex)
    assert set(s.edit_session._deformers) <= {tuple(int(v) for v in seq.marker_vertices)}


def test_session_refuses_files_outside_the_folders(seq, tmp_path):
    inside = tmp_path / "in"
    inside.mkdir()
    s = StudioSession(seq, Folders([inside]))
    for path in ("../out.npz", str(tmp_path / "out.npz"), "/etc/passwd.npz"):
        with pytest.raises(PermissionError, match="outside"):
            s.handle({"op": "export", "path": path})
    os.symlink(tmp_path, inside / "link")
    with pytest.raises(PermissionError, match="outside"):
        s.handle({"op": "export", "path": "link/out.npz"})
    with pytest.raises(InvalidArgumentError, match="expected one of"):
        s.handle({"op": "export", "path": "out.txt"})
    assert not list(tmp_path.glob("*.npz"))



def test_failed_load_leaves_the_open_take_and_its_edits(seq, tmp_path):
    """A take whose mesh the thin-shell deformer refuses (degenerate triangles) loads as a file, but its scene
    reply failed after the session had switched to it: the page kept showing the old take while the server
    held the new one with the old take's edits and undo gone, and every scene request failing. Load now
    changes nothing unless the new take opens completely."""
    V = seq.rest_vertices.copy()
    V[:, 1:] = 0.0  # every triangle of zero area
    cgp.Sequence(seq.markers, seq.layout, seq.fps, mesh=(V, seq.faces), marker_vertices=seq.marker_vertices,
                 units=seq.units).save(tmp_path / "flat.npz")
    s = StudioSession(seq, Folders([tmp_path]), "sample")
    s.handle({"op": "drag", "frame": 4, "marker": 0, "offset": [0.5, 0.0, 0.0], "follow": "region"})
    edit = s.edit_session.edit_of(4).copy()
    with pytest.raises(InvalidArgumentError, match="degenerate"):
        s.handle({"op": "load", "path": "flat.npz"})
    assert s.sequence is seq and s.name == "sample"
    header, _ = s.handle({"op": "scene"})
    assert header["name"] == "sample" and header["edited"] == [4] and header["can_undo"]
    np.testing.assert_array_equal(s.edit_session.edit_of(4), edit)
    s.handle({"op": "undo"})
    assert s.edit_session.edited_frames == []


def test_files_lists_only_what_the_page_may_open(seq, tmp_path):
    """A symlink in the folder to a take outside it was listed among the sequences (its name shown, every
    open refused as outside); the listing now shows what `load` would open, a symlink inside still listed."""
    inside = tmp_path / "in"
    inside.mkdir()
    seq.save(tmp_path / "secret.npz")
    seq.save(inside / "take.npz")
    os.symlink(tmp_path / "secret.npz", inside / "escape.npz")
    os.symlink(inside / "take.npz", inside / "alias.npz")
    s = StudioSession(seq, Folders([inside]))
    with pytest.raises(PermissionError, match="outside"):
        s.handle({"op": "load", "path": "escape.npz"})
    listed = s.handle({"op": "files"})[0]["sequences"]
    assert listed == [str(inside / "alias.npz"), str(inside / "take.npz")]
    for p in listed:
        s.handle({"op": "load", "path": p})


# ------------------------------------------------------------------------------------------ the real page

@pytest.fixture(scope="module")
def server(tmp_path_factory):
    import uvicorn
    folder = tmp_path_factory.mktemp("studio")
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    app = create_app(sequence_factory(None, None, FRAMES), [folder], "sample")
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        assert th.is_alive() and time.monotonic() < deadline, "the studio server did not start"
        time.sleep(0.02)
    yield {"url": f"http://127.0.0.1:{port}/", "app": app, "folder": folder}
    srv.should_exit = True
    th.join(10)


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (requirements-dev)")
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium package (make setup does)")
    if not STATIC.exists():
        pytest.skip("the studio page is not built: run make setup (npm ci && npm run build in web/)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Page:
    def __init__(self, browser, server):
        self.server = server
        self.page = browser.new_page(viewport={"width": 1200, "height": 800})
        self.console = []
        self.page.on("console", lambda m: self.console.append((m.type, m.text)))
        self.page.on("pageerror", lambda e: self.console.append(("pageerror", str(e))))
        self.page.goto(server["url"])
        self.page.wait_for_function("window.__studio && window.__studio.ready", timeout=30000)

    def js(self, expr, arg=None):
        return self.page.evaluate(expr, arg)


    def errors(self):
        return [c for c in self.console if c[0] in ("error", "pageerror")]

    def drag_marker(self, j, dx_px, dy_px, steps=8):
        p = self.js(f"__studio.markerScreen({j})")
        n = self.js("__studio.S.lastDragCount || 0")
        self.js("__studio.S.lastDrag = null")
        self.page.mouse.move(p["x"], p["y"])
        self.page.mouse.down()
        for k in range(1, steps + 1):
            self.page.mouse.move(p["x"] + dx_px * k / steps, p["y"] + dy_px * k / steps)
        self.page.mouse.up()
        self.page.wait_for_function("__studio.S.lastDrag !== null")
        return self.js("__studio.S.lastDrag"), n

    def shot(self, name):
        OUTPUT.mkdir(parents=True, exist_ok=True)
        path = OUTPUT / name
        self.page.screenshot(path=str(path))
        return path

    def close(self):
        self.page.close()


@pytest.fixture
def page(browser, server):
    p = Page(browser, server)
    yield p
    p.close()


def _session_of(server, before: set):
    """The StudioSession the page opened (the one not in `before`)."""
    sessions = server["app"].state.registry.sessions
    new = [s for k, s in sessions.items() if k not in before]
    assert len(new) == 1
    return new[0]


def test_page_loads_and_draws_the_mesh(page):
    from PIL import Image
    path = page.shot("loaded.png")
    assert page.errors() == []
    img = np.asarray(Image.open(path).convert("RGB"), dtype=np.int32)
    view = img[60:700, 0:890]  # the 3-D view (the panel is on the right, the timeline below)
    background = np.array([0x2a, 0x2d, 0x33])
    differs = np.abs(view - background).sum(-1) > 30
    assert differs.mean() > 0.15, f"only {differs.mean():.1%} of the view is not background"
    # a shaded mesh, not a flat silhouette: many grey levels
    assert len(np.unique(view[differs].sum(-1) // 8)) > 20
    s = page.js("({F: __studio.S.scene.n_frames, M: __studio.S.scene.n_markers, basis: __studio.S.scene.basis.length,"
                " n: __studio.S.scene.rest.length})")
    assert s == {"F": FRAMES, "M": 90, "basis": s["n"] // 3 * 90, "n": s["n"]}
    # the markers are drawn on top, each in its region's colour (the centre of its disc)
    names = page.js("__studio.S.scene.marker_names")
    for name in ("brow_mid_L", "nose_tip", "chin_C", "cheek_mid_outer_L", "cheek_mid_outer_R", "forehead_high_R"):
        j = names.index(name)
        p = page.js(f"__studio.markerScreen({j})")
        colour = page.js(f"__studio.markerColour({j})")
        expected = np.array([(colour >> 16) & 255, (colour >> 8) & 255, colour & 255])
        centre = img[int(round(p["y"])), int(round(p["x"]))]
        assert np.abs(centre - expected).max() < 40, (name, centre, expected)


@pytest.mark.parametrize("path", ["local", "server"])
def test_mouse_drag_moves_marker_and_neighbours(browser, server, seq, path):
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    try:
        session = _session_of(server, before)
        i = seq.layout.index("mouth_corner_L")
        page.js(f"__studio.setPath('{path}'); __studio.setFollow('region'); __studio.showFrame(30)")
        cam = page.js("__studio.camera()")
        marker0 = np.array(page.js(f"__studio.marker({i})"))
        np.testing.assert_allclose(marker0, seq.markers[30, i], atol=1e-4)
        d, _ = page.drag_marker(i, 0, -40)
        page.shot(f"drag_{path}.png")
        off = np.array(d["offset"])
        # the offset: 40 px up on the plane through the marker facing the camera
        depth = np.dot(marker0 - np.array(cam["position"]), np.array(cam["direction"]))
        mm_per_px = 2 * depth * np.tan(np.radians(cam["fov"]) / 2) / cam["height"]
        assert off[1] == pytest.approx(40 * mm_per_px, rel=0.03)
        assert abs(off[0]) < 0.02 * off[1] and abs(off[2]) < 0.02 * off[1]
        expected = _region_follow_reference(seq, seq.markers[30], i, off)
        # the page shows the marker moved by the offset, its region following, others still
        shown = np.array(page.js("__studio.frameMarkers(30)")).reshape(-1, 3)
        np.testing.assert_allclose(shown, expected, atol=2e-3)
        np.testing.assert_allclose(shown[i] - marker0, off, atol=2e-3)
        # the mesh: the thin-shell deformation of the edited markers (independent solve)
        verts = np.array(page.js("__studio.vertices()")).reshape(-1, 3)
        ref = _mesh_reference(seq, expected)
        np.testing.assert_allclose(verts, ref, atol=5e-3)
        moved = np.linalg.norm(ref - _mesh_reference(seq, seq.markers[30]), axis=1)
        near = np.linalg.norm(seq.rest_vertices - seq.rest_vertices[seq.marker_vertices[i]], axis=1) < 3.0
        assert moved[near].min() > 0.3 * np.linalg.norm(off)
        # the server recorded the editing pair
        assert list(session.edit_session.edits) == [30]
        np.testing.assert_allclose(session.edit_session.edits[30], expected, atol=2e-3)
        assert page.errors() == []
        key = "local" if path == "local" else "server"
        assert len(page.js(f"__studio.S.timings.{key}")) >= 1
    finally:
        page.close()


def _edges(faces):
    f = np.asarray(faces)
    return np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)


def _area(faces, v):
    a, b, c = (v[faces[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()


def test_drag_draws_a_simplified_mesh_over_the_same_vertices(browser, server, seq):
    """With software WebGL the page draws a simplified index of the mesh while a marker is dragged (the cost of
    software rendering is per triangle): the same vertices, the markers' vertices and the borders kept, the same
    surface; the full mesh comes back on release."""
    page = Page(browser, server)
    try:
        still = page.js("__studio.drawn()")
        if not still["lightDrag"]:
            pytest.skip("hardware WebGL: the full mesh is drawn while dragging")
        faces = np.asarray(seq.faces)
        assert still["indexCount"] == faces.size and still["sharesBuffers"]
        lod = np.array(page.js("__studio.dragIndex()"), dtype=np.int64).reshape(-1, 3)
        assert 0.15 * len(faces) <= len(lod) <= 0.4 * len(faces)
        assert lod.min() >= 0 and lod.max() < len(seq.rest_vertices)
        assert (lod[:, 0] != lod[:, 1]).all() and (lod[:, 1] != lod[:, 2]).all() and (lod[:, 0] != lod[:, 2]).all()
        assert set(np.asarray(seq.marker_vertices).tolist()) <= set(np.unique(lod).tolist())
        edges, counts = np.unique(_edges(faces), axis=0, return_counts=True)
        kept = {tuple(e) for e in _edges(lod).tolist()}
        border = edges[counts == 1]
        assert len(border) > 100 and all(tuple(e) in kept for e in border.tolist())  # lips, eyelids, outline
        v = np.asarray(seq.rest_vertices, dtype=np.float64)
        assert _area(lod, v) == pytest.approx(_area(faces, v), rel=0.03)
        # while dragging: the simplified index over the full mesh's buffers, at a lower resolution
        i = seq.layout.index("brow_inner_L")
        page.js("__studio.setPath('local'); __studio.setFollow('region'); __studio.showFrame(12)")
        p = page.js(f"__studio.markerScreen({i})")
        page.js("__studio.S.lastDrag = null")
        page.page.mouse.move(p["x"] + 200, p["y"] + 200)
        page.page.mouse.move(p["x"], p["y"])  # hovering names the marker under the pointer
        assert page.js("__studio.hoverTip()") == "brow_inner_L · forehead"
        assert "over-marker" in page.js("document.getElementById('gl').className")
        page.page.mouse.down()
        page.page.mouse.move(p["x"], p["y"] - 10)
        page.page.mouse.move(p["x"], p["y"] - 20)
        page.page.wait_for_function("__studio.S.timings.local.length > 0")
        during = page.js("__studio.drawn()")
        assert during["indexCount"] == lod.size and during["sharesBuffers"]
        assert during["pixelRatio"] < still["pixelRatio"]
        page.shot("dragging.png")
        page.page.mouse.up()
        page.page.wait_for_function("__studio.S.lastDrag !== null")
        assert page.js("__studio.drawn()") == still
        assert page.errors() == []
    finally:
        page.close()


def test_learn_and_apply_changes_other_frames(browser, server, seq):
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    try:
        session = _session_of(server, before)
        page.js("__studio.setFollow('region')")
        brow = seq.layout.index("brow_inner_L")
        for f in (40, 150):
            page.js(f"__studio.showFrame({f})")
            page.drag_marker(brow, 0, -30)
        assert sorted(session.edit_session.edits) == [40, 150]
        page.page.click("#learn")
        page.page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=60000)
        page.js("__studio.showFrame(100)")
        page.shot("applied_side_by_side.png")
        result = np.array(page.js("Array.from(__studio.S.result)")).reshape(FRAMES, -1, 3)
        conf = np.array(page.js("Array.from(__studio.S.confidence)"))
        rec = page.js("__studio.S.recommended")
        # other frames changed (brows raised), by what the library computes for the same editing pairs
        others = [f for f in range(FRAMES) if f not in (40, 150)]
        change = np.linalg.norm(result[others] - seq.markers[others], axis=2).max(axis=1)
        assert (change > 0.1).mean() > 0.5
        ref = cgp.EditSession(seq)
        for f, m in session.edit_session.edits.items():
            ref.edit(f, m)
        r = ref.apply([])
        np.testing.assert_allclose(result, r.markers, atol=1e-3)
        np.testing.assert_allclose(conf, r.confidence, atol=1e-5)
        assert conf.shape == (FRAMES,) and conf.min() >= 0 and conf.max() <= 1
        assert conf[40] > 0.9 and conf[150] > 0.9
        assert len(rec) == 4 and not set(rec) & {40, 150}
        np.testing.assert_array_equal(rec, ref.recommend_keyframes(4))
        # a rig take: the edited weights came too, and their curves are drawn under the timeline
        K = len(seq.rig.names)
        rw = np.array(page.js("Array.from(__studio.S.resultWeights)")).reshape(FRAMES, K)
        np.testing.assert_allclose(rw, r.weights, atol=1e-5)
        assert page.js("document.getElementById('weights-panel').hidden") is False
        curves = page.page.locator("#wcurves").screenshot()
        # the strip shows the confidence (colours over many columns) and the recommended frames (orange)
        strip = page.page.locator("#strip").screenshot()
        from io import BytesIO

        from PIL import Image
        img = np.asarray(Image.open(BytesIO(strip)).convert("RGB"), dtype=np.int32)
        band = img[img.shape[0] // 2]
        assert len(np.unique(band // 16, axis=0)) >= 2
        top = img[2]
        orange = (np.abs(top - np.array([0xf0, 0xa0, 0x30])).sum(-1) < 60).sum()
        assert orange >= 4
        cimg = np.asarray(Image.open(BytesIO(curves)).convert("RGB"), dtype=np.int32)
        blue = (np.abs(cimg - np.array([0x5a, 0xa0, 0xff])).sum(-1) < 60).sum()  # the first shape's curves
        assert blue > cimg.shape[1] // 2
        # undo/redo through the buttons
        page.page.click("#undo")
        page.page.wait_for_function("__studio.S.canRedo && !__studio.S.busy")
        assert sorted(session.edit_session.edits) == [40]
        page.page.click("#redo")
        page.page.wait_for_function("!__studio.S.canRedo && !__studio.S.busy")
        assert sorted(session.edit_session.edits) == [40, 150]
        assert page.errors() == []
    finally:
        page.close()


def test_export_load_and_bad_messages(browser, server, seq):
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    folder = server["folder"]
    try:
        session = _session_of(server, before)
        page.js("__studio.setFollow(''); __studio.showFrame(12)")
        page.drag_marker(seq.layout.index("chin_C"), 25, 0)
        path = page.js("__studio.exportTo('take_edited.npz')")
        assert path == str(folder / "take_edited.npz")
        out = cgp.load_sequence(path)
        assert out.n_frames == FRAMES and out.layout.names == seq.layout.names
        np.testing.assert_allclose(out.markers[12], session.edit_session.edits[12])
        np.testing.assert_array_equal(out.markers[:12], seq.markers[:12])
        glb = page.js("__studio.exportTo('take_edited.glb')")
        assert os.path.getsize(glb) > 1000
        # refused: a file outside the opened folder; a malformed message; an unknown op. The page stays up.
        page.js("__studio.exportTo('../escape.npz')")
        page.page.wait_for_function("document.getElementById('status').textContent.includes('outside')")
        assert not (folder.parent / "escape.npz").exists()
        page.js("__studio.raw('this is not json')")
        page.page.wait_for_function("document.getElementById('status').textContent.includes('malformed')")
        err = page.js("__studio.request('frobnicate').then(() => 'ok', (e) => e.message)")
        assert "unknown operation" in err
        page.js("__studio.raw(JSON.stringify({id: 99, op: 'drag', frame: 'x'}))")
        state = page.js("__studio.request('state')")
        assert state["header"]["edited"] == [12]
        # load another sequence (another face, same layout) and apply the style learnt here
        page.page.click("#learn")
        page.page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=60000)
        other = cgp.sample.sequence(0, 120, face=cgp.sample.face(1))
        other.save(folder / "other_face.npz")
        page.js(f"__studio.loadSequence({json.dumps(str(folder / 'other_face.npz'))})")
        page.page.wait_for_function("__studio.S.scene.n_frames === 120 && !__studio.S.busy")
        page.js("__studio.applyStyle('')")
        page.page.wait_for_function("__studio.S.result !== null && !__studio.S.busy", timeout=60000)
        res = np.array(page.js("Array.from(__studio.S.result)")).reshape(120, -1, 3)
        assert np.abs(res - other.markers).max() > 0.05
        # the strip: the editor's own confidence, as StyleModel.apply and "apply" report it (issue 14)
        ref = session.style.apply(other)
        strip = np.array(page.js("Array.from(__studio.S.confidence)"))
        np.testing.assert_array_equal(strip, ref.confidence.astype(np.float32))
        page.shot("other_face_styled.png")
        assert page.errors() == []
    finally:
        page.close()


def test_save_and_load_edits_on_the_page(browser, server, seq):
    """"Save edits" writes the edited frames to <file>.edits.npz; "Load edits" on another page brings them back
    (the page's own state and the server's)."""
    folder = server["folder"]
    page = Page(browser, server)
    try:
        i = seq.layout.index("mouth_corner_R")
        page.js("__studio.setPath('local'); __studio.setFollow('region'); __studio.showFrame(33)")
        page.drag_marker(i, 25, 10)
        edited = np.array(page.js("__studio.frameMarkers(33)")).reshape(-1, 3)
        page.page.fill("#path", "session1.npz")
        page.page.click("#save-edits")
        page.page.wait_for_function("document.getElementById('status').textContent.includes('saved 1 edited')")
        saved = cgp.load_edits(folder / "session1.edits.npz", seq.layout, FRAMES)
        assert list(saved) == [33]
        np.testing.assert_allclose(saved[33], edited, atol=1e-4)
        assert page.errors() == []
    finally:
        page.close()
    before = set(server["app"].state.registry.sessions)
    page = Page(browser, server)
    try:
        session = _session_of(server, before)
        page.page.wait_for_function("!document.getElementById('load-edits').disabled")
        page.page.select_option("#edits-files", str(folder / "session1.edits.npz"))
        page.page.click("#load-edits")
        page.page.wait_for_function("__studio.S.edits.has(33) && __studio.S.frame === 33 && !__studio.S.busy")
        np.testing.assert_allclose(np.array(page.js("__studio.frameMarkers(33)")).reshape(-1, 3), edited, atol=1e-4)
        assert session.edit_session.edited_frames == [33]
        assert page.errors() == []
    finally:
        page.close()


def test_save_style(browser, server):
    page = Page(browser, server)
    try:
        page.js("__studio.showFrame(5)")
        page.drag_marker(0, 0, -20)
        page.page.click("#learn")
        page.page.wait_for_function("__studio.S.confidence !== null && !__studio.S.busy", timeout=60000)
        path = page.js("__studio.saveStyle('mine.cgp')")
        style = cgp.StyleModel.load(path)
        assert style.n_edits == 1
    finally:
        page.close()


def test_pages_have_separate_sessions_freed_on_close(browser, server):
    import urllib.request
    health = server["url"] + "api/health"

    def count():
        return json.loads(urllib.request.urlopen(health).read())["sessions"]

    a, b = Page(browser, server), Page(browser, server)
    assert count() >= 2
    a.js("__studio.setFollow(''); __studio.showFrame(3)")
    a.drag_marker(5, 10, 0)
    assert a.js("__studio.request('state')")["header"]["edited"] == [3]
    assert b.js("__studio.request('state')")["header"]["edited"] == []
    a.close()
    b.close()
    deadline = time.monotonic() + 10
    while count() != 0:
        assert time.monotonic() < deadline, "closing the pages did not free their sessions"
        time.sleep(0.05)


def test_cli_studio_serves_the_page_on_loopback(tmp_path):
    import subprocess
    import sys
    import urllib.error
    import urllib.request
    bad = subprocess.run([sys.executable, "-m", "cgp.cli", "studio", str(tmp_path / "missing.npz")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "missing.npz: no such file" in bad.stderr
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    proc = subprocess.Popen([sys.executable, "-W", "ignore", "-m", "cgp.cli", "studio", "--port", str(port),
                             "--folder", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"cgp studio: http://127.0.0.1:{port}/"), (line, proc.stderr.read())
        base = f"http://127.0.0.1:{port}"
        html = urllib.request.urlopen(base + "/").read().decode()
        assert "<title>cgp studio</title>" in html and "http" not in html.replace(base, "")  # no CDN
        assert json.loads(urllib.request.urlopen(base + "/api/health").read()) == {"sessions": 0}
        if STATIC.exists():
            js = urllib.request.urlopen(base + "/static/app.js").read()
            assert len(js) > 100_000 and b"fonts.googleapis" not in js
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(base + "/static/../session.py")
        assert e.value.code == 404
    finally:
        proc.terminate()
        proc.wait(10)


def test_websocket_from_another_origin_is_refused(server):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    url = server["url"].replace("http://", "ws://") + "ws"
    with pytest.raises(InvalidStatus) as e:
        connect(url, origin="http://evil.example", open_timeout=10)
    assert e.value.response.status_code == 403
    own = server["url"].rstrip("/")
    with connect(url, origin=own, open_timeout=10) as ws:
        ws.send(json.dumps({"id": 1, "op": "state"}))
        header, _ = unpack(ws.recv(timeout=30))
        assert header["id"] == 1 and header["edited"] == []
        ws.send("{not json")
        header, _ = unpack(ws.recv(timeout=30))
        assert "malformed JSON" in header["error"]


def test_mesh_option_attaches_markers_to_the_nearest_vertices(seq, tmp_path):
    from cgp.studio import attach_mesh
    cgp.write_obj(tmp_path / "face.obj", seq.rest_vertices, seq.faces)
    bare = cgp.Sequence(seq.markers, seq.layout, seq.fps)
    out = attach_mesh(bare, tmp_path / "face.obj")
    assert out.has_mesh and out.n_frames == seq.n_frames
    V = out.rest_vertices
    # each marker sits on its vertex, and no other vertex is nearer (brute force)
    d = np.linalg.norm(V[out.marker_vertices] - seq.markers[0], axis=1)
    nearest = np.min(np.linalg.norm(V[None, :, :] - seq.markers[0][:, None, :], axis=2), axis=1)
    np.testing.assert_allclose(d, nearest, atol=1e-9)
    assert d.max() < 1e-6
    with pytest.raises(InvalidArgumentError, match="same mesh vertex"):
        attach_mesh(cgp.Sequence(seq.markers * 0.001, seq.layout, seq.fps), tmp_path / "face.obj")


def test_mesh_sequence_draws_each_frames_own_mesh(browser, server):
    folder = server["folder"]
    mseq = cgp.sample.sequence(0, 40, mesh="frames")
    mseq.save(folder / "mesh_take.npz")
    page = Page(browser, server)
    try:
        page.js(f"__studio.loadSequence({json.dumps(str(folder / 'mesh_take.npz'))})")
        page.page.wait_for_function("__studio.S.scene.n_frames === 40 && __studio.S.scene.mesh_sequence "
                                    "&& !__studio.S.busy")
        page.js("__studio.showFrame(25)")
        page.page.wait_for_function("__studio.S.frameMeshes.has(25) && __studio.S.frame === 25")
        page.page.wait_for_function("__studio.S.rendered > 0")
        verts = np.array(page.js("__studio.vertices()")).reshape(-1, 3)
        np.testing.assert_allclose(verts, mseq.mesh_vertices[25], atol=2e-3)
        page.js("__studio.setFollow(''); __studio.setPath('local')")
        i = mseq.layout.index("mouth_corner_R")
        page.drag_marker(i, -30, 0)
        edited = np.array(page.js("__studio.frameMarkers(25)")).reshape(-1, 3)
        ref = cgp.EditSession(mseq).edit(25, edited).mesh  # the frame's mesh + the marker edit's deformation
        verts = np.array(page.js("__studio.vertices()")).reshape(-1, 3)
        np.testing.assert_allclose(verts, ref, atol=5e-3)
        assert np.abs(verts - mseq.mesh_vertices[25]).max() > 1.0
        assert page.errors() == []
    finally:
        page.close()


def test_markers_only_sequence(browser, server, seq):
    folder = server["folder"]
    bare = cgp.Sequence(seq.markers[:30], seq.layout, seq.fps)
    bare.save(folder / "markers_only.npz")
    page = Page(browser, server)
    try:
        page.js(f"__studio.loadSequence({json.dumps(str(folder / 'markers_only.npz'))})")
        page.page.wait_for_function("__studio.S.scene.n_frames === 30 && !__studio.S.busy")
        assert page.js("__studio.S.scene.has_mesh") is False
        page.js("__studio.setFollow('region'); __studio.showFrame(4)")
        assert page.js("[document.getElementById('follow').disabled, document.getElementById('follow').value]") \
            == [True, ""]
        i = seq.layout.index("nose_tip")
        err = page.js(f"__studio.request('follow', {{frame: 4, marker: {i}, follow: 'region'}})"
                      ".then(() => 'ok', (e) => e.message)")
        assert "needs a sequence with a mesh" in err
        d, _ = page.drag_marker(i, 20, 0)
        shown = np.array(page.js("__studio.frameMarkers(4)")).reshape(-1, 3)
        expected = seq.markers[4].copy()
        expected[i] += d["offset"]
        np.testing.assert_allclose(shown, expected, atol=1e-4)
        page.shot("markers_only.png")
        assert page.errors() == []
    finally:
        page.close()
