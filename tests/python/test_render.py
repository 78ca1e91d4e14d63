"""Headless previews (cgp.render): pixels checked against the scene set up in each test."""
import os
import sys

import numpy as np
import pytest

import cgp
import cgp.render as render
from cgp.errors import CancelledError, InvalidArgumentError, NonFiniteError

W, H = 320, 240
BG = np.round(np.array(render._BACKGROUND) * 255).astype(np.uint8)   # clear colour, written as is


def dome(k=100):
    """A displaced grid of k*k vertices over [-1, 1]^2 (face-like dome looking along +z, a nose bump),
    triangles counter-clockwise seen from +z."""
    x, y = np.meshgrid(np.linspace(-1, 1, k), np.linspace(-1, 1, k))
    z = 0.6 * np.exp(-1.5 * (x**2 + y**2)) + 0.15 * np.exp(-30 * (x**2 + (y + 0.1) ** 2))
    V = np.c_[x.ravel(), y.ravel(), z.ravel()]
    i = np.arange(k - 1)
    a = (i[:, None] * k + i[None, :]).ravel()          # lower-left corner of each cell (row = y index)
    faces = np.r_[np.c_[a, a + 1, a + k + 1], np.c_[a, a + k + 1, a + k]]
    return V, faces.astype(np.int32)


@pytest.fixture(scope="module")
def mesh():
    return dome()


@pytest.fixture(scope="module")
def renderer(mesh):
    r = render.Renderer(mesh[1], W, H)
    r.frame(mesh[0])
    yield r
    r.close()


def foreground(img):
    return np.any(img != BG, axis=2)


def test_frame_not_blank_and_framed(mesh, renderer):
    V, F = mesh
    img = renderer.render(V)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    fg = foreground(img)
    # corners are background; the dome covers a good part of the image
    assert not fg[0, 0] and not fg[-1, -1] and not fg[0, -1] and not fg[-1, 0]
    assert 0.3 < fg.mean() < 0.95
    # shaded, not flat: the lit skin varies in brightness
    lum = img[fg].astype(float).mean(axis=1)
    assert lum.std() > 8.0 and lum.max() - lum.min() > 60
    # framing: the square [-1,1]^2 seen from the front is centred and fills the image height up to the margin
    rows, cols = np.nonzero(fg)
    assert abs((rows.min() + rows.max()) / 2 - H / 2) < 0.03 * H
    assert abs((cols.min() + cols.max()) / 2 - W / 2) < 0.03 * W
    assert 0.75 * H < rows.max() - rows.min() + 1 <= H


def test_key_light_from_upper_left(mesh, renderer):
    """The key light comes from the upper left: on the dome the upper-left slope is brighter than the
    lower-right one (mirror-symmetric spots about the apex)."""
    img = renderer.render(mesh[0]).astype(float)
    cx, cy, d = W // 2, H // 2, int(0.18 * H)
    ul = img[cy - d - 3:cy - d + 3, cx - d - 3:cx - d + 3].mean()
    lr = img[cy + d - 3:cy + d + 3, cx + d - 3:cx + d + 3].mean()
    assert ul > lr + 20


def test_markers_drawn_at_projection_with_colour(mesh, renderer):
    V, F = mesh
    plain = renderer.render(V)
    k = 100
    idx = np.array([50 * k + 50, 30 * k + 30, 70 * k + 65])          # apex, lower left, upper right
    colors = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], dtype=np.uint8)
    img = renderer.render(V, V[idx], colors)
    diff = np.any(img != plain, axis=2)
    assert diff.any()
    px = renderer.project(V[idx])                                    # (x, y) pixel coordinates
    rows, cols = np.nonzero(diff)
    near = np.zeros(len(rows), dtype=int) - 1
    for j, (x, y) in enumerate(px):
        near[np.hypot(cols + 0.5 - x, rows + 0.5 - y) < renderer.marker_size] = j
    assert (near >= 0).all(), "pixels changed away from every marker"
    for j, (x, y) in enumerate(px):
        sel = near == j
        assert sel.sum() > 5
        # the centroid of the dot's pixels is at the projected marker position
        assert abs(cols[sel].mean() + 0.5 - x) < 1.0 and abs(rows[sel].mean() + 0.5 - y) < 1.0
        centre = img[int(y), int(x)].astype(int)
        c = int(np.argmax(colors[j]))
        assert centre[c] > 90 and all(centre[c] > centre[o] + 60 for o in range(3) if o != c)


def test_marker_behind_the_surface_is_hidden(mesh, renderer):
    V, F = mesh
    plain = renderer.render(V)
    behind = np.array([[0.0, -0.1, -0.3]])                           # under the apex, below the dome
    assert np.array_equal(renderer.render(V, behind), plain)


def test_edit_changes_pixels_only_where_the_edit_is(mesh, renderer):
    V, F = mesh
    edited = V.copy()
    x, y = V[:, 0], V[:, 1]
    bump = np.exp(-((x - 0.5) ** 2 + (y - 0.5) ** 2) / 0.02)          # upper right (+x right, +y up)
    edited[:, 2] += 0.25 * bump * (bump > 1e-3)
    a, b = renderer.render(V), renderer.render(edited)
    d = np.abs(a.astype(int) - b.astype(int)).sum(axis=2)
    assert d.sum() > 0 and (d > 30).sum() > 50
    rows, cols = np.nonzero(d)
    weight = d[rows, cols]
    in_quadrant = (cols >= W / 2) & (rows <= H / 2)
    assert weight[in_quadrant].sum() / weight.sum() > 0.97
    # and the changed pixels surround the image of the bump centre
    cx, cy = renderer.project(np.array([[0.5, 0.5, V[np.argmax(bump), 2]]]))[0]
    assert abs(np.average(cols, weights=weight) - cx) < 0.06 * W
    assert abs(np.average(rows, weights=weight) - cy) < 0.06 * H


def test_yaw_moves_the_front_to_the_left(mesh):
    V, F = mesh
    apex = V[[50 * 100 + 50]]
    xs = []
    for yaw in (-30.0, 0.0, 30.0):
        with render.Renderer(F, W, H, yaw=yaw, antialias="none") as r:
            img = r.render(V, apex, (255, 0, 0))
            red = (img[:, :, 0] > 150) & (img[:, :, 1] < 80)
            xs.append(np.nonzero(red)[1].mean())
    # camera turns towards +x (the subject's left): the front of the face moves to the image left
    assert xs[2] < xs[1] - 10 and xs[0] > xs[1] + 10
    assert abs(xs[1] - W / 2) < 2


@pytest.mark.parametrize("yaw", [0.0, 35.0, -60.0])
def test_framing_fits_and_centres(mesh, yaw):
    """Every vertex is in view with the margin left free, and the silhouette is centred in the image."""
    V, F = mesh
    with render.Renderer(F, W, H, yaw=yaw, antialias="none", margin=0.1) as r:
        img = r.render(V)
        px = r.project(V)
    # independent check of project(): the projected vertices span the rendered silhouette
    rows, cols = np.nonzero(foreground(img))
    assert abs(px[:, 0].min() - cols.min()) < 2 and abs(px[:, 0].max() - cols.max() - 1) < 2
    assert abs(px[:, 1].min() - rows.min()) < 2 and abs(px[:, 1].max() - rows.max() - 1) < 2
    # margins: 10 % of the half-size free on every side, and exactly that on the two binding sides
    free = np.array([px[:, 0].min(), W - px[:, 0].max(), px[:, 1].min(), H - px[:, 1].max()])
    need = np.array([0.1 * W / 2, 0.1 * W / 2, 0.1 * H / 2, 0.1 * H / 2])
    assert (free >= need - 0.5).all()
    assert np.isclose(free[:2], need[:2], atol=0.5).all() or np.isclose(free[2:], need[2:], atol=0.5).all()
    assert abs(free[0] - free[1]) < 1.0 or abs(free[2] - free[3]) < 1.0


def test_unused_vertices_do_not_move_the_camera(mesh):
    V, F = mesh
    with render.Renderer(F, W, H) as r:
        ref = r.render(V)
    far = np.r_[V, [[50.0, -80.0, 9.0]]]                  # an extra vertex that no face uses
    with render.Renderer(F, W, H) as r:
        assert np.array_equal(r.render(far), ref)
    # a vertex in the middle that no face uses (faces renumbered around it)
    V2 = np.r_[V[:10], [[-40.0, 0.0, 0.0]], V[10:]]
    F2 = np.where(F >= 10, F + 1, F)
    with render.Renderer(F2, W, H) as r:
        assert np.array_equal(r.render(V2), ref)


def test_antialias_modes(mesh):
    """All modes show the same picture; fxaa and msaa blend the silhouette into the background (pixels
    outside the aliased silhouette that are no longer pure background), "none" does not."""
    V, F = mesh
    imgs = {}
    for mode in ("none", "fxaa", "msaa"):
        with render.Renderer(F, W, H, antialias=mode) as r:
            imgs[mode] = r.render(V, V[::1500], (0, 200, 255)).astype(int)
    hard = foreground(imgs["none"].astype(np.uint8))
    rows, cols = np.nonzero(hard)
    perimeter = 2 * (rows.max() - rows.min() + cols.max() - cols.min())
    for mode in ("fxaa", "msaa"):
        assert np.abs(imgs[mode] - imgs["none"]).mean() < 2.0
        blended = foreground(imgs[mode].astype(np.uint8)) & ~hard
        assert blended.sum() > 0.2 * perimeter, mode
    with pytest.raises(InvalidArgumentError, match="antialias"):
        render.Renderer(F, antialias="ssaa")


def test_deterministic(mesh):
    V, F = mesh
    m = V[::997]
    out = []
    for _ in range(2):
        with render.Renderer(F, W, H) as r:
            out.append(r.render(V, m, render.region_colors(np.arange(len(m)) % 6), label="x"))
    assert np.array_equal(out[0], out[1])


def test_two_renderers_in_turn(mesh):
    """Each renderer makes its own context current: interleaved calls give what each gives alone."""
    V, F = mesh
    a = render.Renderer(F, W, H)
    ref_a = a.render(V, V[:3])
    b = render.Renderer(F[: len(F) // 2], 200, 100, yaw=20.0)
    ref_b = b.render(V)
    assert ref_b.shape == (100, 200, 3)
    assert np.array_equal(a.render(V, V[:3]), ref_a)
    assert np.array_equal(b.render(V), ref_b)
    b.close()
    b.close()                                            # idempotent
    assert np.array_equal(a.render(V, V[:3]), ref_a)
    with pytest.raises(InvalidArgumentError, match="closed"):
        b.render(V)
    a.close()


def test_side_by_side(mesh, renderer):
    a = renderer.render(mesh[0])
    b = np.zeros((H, 100, 3), np.uint8)
    s = render.side_by_side(a, b)
    assert s.shape == (H, W + 100, 3)
    assert np.array_equal(s[:, :W], a) and np.array_equal(s[:, W:], b)
    with pytest.raises(InvalidArgumentError, match="b"):
        render.side_by_side(a, np.zeros((H + 1, 10, 3), np.uint8))
    with pytest.raises(InvalidArgumentError, match="a"):
        render.side_by_side(a[:, :, 0], b)
    with pytest.raises(TypeError, match="b"):
        render.side_by_side(a, b.astype(float))


def test_region_colors():
    c = render.region_colors(["mouth", "eyes", "", "mouth", "jaw", "ear", "jaw"])
    assert c.dtype == np.uint8 and c.shape == (7, 3)
    assert tuple(c[0]) == render.REGION_COLORS["mouth"] and tuple(c[1]) == render.REGION_COLORS["eyes"]
    assert np.array_equal(c[0], c[3]) and np.array_equal(c[4], c[6]) and not np.array_equal(c[4], c[5])
    ci = render.region_colors(np.arange(6))
    assert [tuple(x) for x in ci] == [render.REGION_COLORS[r] for r in cgp.REGIONS]
    assert len({tuple(x) for x in ci}) == 6


def sequence(mesh, frames=6):
    V, F = mesh
    t = np.linspace(0, 1, frames)
    Vs = np.repeat(V[None], frames, axis=0)
    V2 = Vs.copy()
    V2[:, :, 2] += 0.2 * t[:, None] * np.exp(-((V[:, 0] - 0.4) ** 2 + (V[:, 1] + 0.4) ** 2) / 0.015)[None]
    mi = np.arange(0, len(V), 1013)
    return Vs, V2, Vs[:, mi], V2[:, mi], np.arange(len(mi)) % 6


def test_png_sequence_matches_renderer(mesh, tmp_path):
    from PIL import Image

    Vs, V2, M, M2, regions = sequence(mesh)
    calls = []
    paths = render.render_frames(Vs, mesh[1], M, compare=(V2, M2), regions=regions, out=str(tmp_path) + "/",
                                 width=W, height=H, progress=lambda i, n: calls.append((i, n)))
    assert calls == [(i + 1, 6) for i in range(6)]
    assert [os.path.basename(p) for p in paths] == [f"frame_{i:05d}.png" for i in range(6)]
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(p) for p in paths)   # no temporaries
    frames = [np.asarray(Image.open(p).convert("RGB")) for p in paths]
    assert all(f.shape == (H, 2 * W, 3) for f in frames)
    # Same pixels as a Renderer framed on both sequences, away from the caption and the counter.
    with render.Renderer(mesh[1], W, H) as r:
        r.frame(np.concatenate([Vs, V2]))
        colors = render.region_colors(regions)
        for i in (0, 5):
            a, b = r.render(Vs[i], M[i], colors), r.render(V2[i], M2[i], colors)
            body = slice(int(0.12 * H), int(0.88 * H))
            assert np.array_equal(frames[i][body, :W], a[body])
            assert np.array_equal(frames[i][body, W:], b[body])
    # the left sequence does not move: frames differ only in the counter (bottom left)
    d = np.any(frames[0][:, :W] != frames[3][:, :W], axis=2)
    rows, cols = np.nonzero(d)
    assert len(rows) > 20 and rows.min() > 0.85 * H and cols.max() < 0.6 * W
    # the edited one moves where its edit is (lower right of the right panel, +x right, -y down)
    d2 = np.abs(frames[0][: int(0.85 * H), W:].astype(int) - frames[5][: int(0.85 * H), W:]).sum(axis=2)
    rows, cols = np.nonzero(d2)
    weight = d2[rows, cols]
    assert len(rows) > 50 and weight[(cols > W / 2) & (rows > H / 2)].sum() / weight.sum() > 0.97


def test_png_patterns(mesh, tmp_path):
    Vs = sequence(mesh, 3)[0]
    p = render.render_frames(Vs, mesh[1], out=str(tmp_path / "f_%03d.png"), width=64, height=48)
    assert [os.path.basename(x) for x in p] == ["f_000.png", "f_001.png", "f_002.png"]
    p = render.render_frames(Vs, mesh[1], out=str(tmp_path / "g_{:02d}.png"), width=64, height=48)
    assert [os.path.basename(x) for x in p] == ["g_00.png", "g_01.png", "g_02.png"]
    p = render.render_frames(Vs, mesh[1], out=str(tmp_path / "h.png"), width=64, height=48)
    assert [os.path.basename(x) for x in p] == ["h_00000.png", "h_00001.png", "h_00002.png"]
    assert all(os.path.isfile(x) for x in p)


def test_captions(mesh, tmp_path):
    """With no compare, a caption is drawn only when labels are given; it sits at the top left."""
    from PIL import Image

    Vs = sequence(mesh, 1)[0]
    plain = render.render_frames(Vs, mesh[1], out=str(tmp_path / "a.png"), width=W, height=H)
    named = render.render_frames(Vs, mesh[1], labels=("mine",), out=str(tmp_path / "b.png"), width=W, height=H)
    none = render.render_frames(Vs, mesh[1], labels=None, out=str(tmp_path / "c.png"), width=W, height=H)
    a, b, c = (np.asarray(Image.open(p[0]).convert("RGB")) for p in (plain, named, none))
    assert np.array_equal(a, c)
    rows, cols = np.nonzero(np.any(a != b, axis=2))
    assert len(rows) > 20 and rows.max() < 0.15 * H and cols.max() < 0.4 * W


def test_mp4_written_and_read_back(mesh, tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    from PIL import Image

    Vs, V2, M, M2, regions = sequence(mesh, 8)
    out = str(tmp_path / "cmp.mp4")
    assert render.render_frames(Vs, mesh[1], M, compare=(V2, M2), regions=regions, fps=25, out=out,
                                width=W, height=H) == [out]
    png = render.render_frames(Vs, mesh[1], M, compare=(V2, M2), regions=regions, out=str(tmp_path / "p.png"),
                               width=W, height=H)
    reader = imageio.get_reader(out, format="FFMPEG")
    try:
        meta = reader.get_meta_data()
        frames = [f for f in reader]
    finally:
        reader.close()
    assert len(frames) == 8
    assert tuple(meta["size"]) == (2 * W, H) and abs(meta["fps"] - 25) < 1e-6
    for i in (0, 7):
        ref = np.asarray(Image.open(png[i]).convert("RGB")).astype(float)
        assert frames[i].shape == (H, 2 * W, 3)
        assert np.abs(frames[i].astype(float) - ref).mean() < 4.0      # lossy H.264, same picture
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".tmp-")]


def test_cancel_leaves_nothing(mesh, tmp_path):
    Vs = sequence(mesh, 4)[0]
    with pytest.raises(CancelledError):
        render.render_frames(Vs, mesh[1], out=str(tmp_path / "x.mp4"), width=64, height=48,
                             progress=lambda i, n: i < 2)
    with pytest.raises(CancelledError):
        render.render_frames(Vs, mesh[1], out=str(tmp_path) + "/", width=64, height=48,
                             progress=lambda i, n: False)
    assert os.listdir(tmp_path) == []


def test_mp4_onto_a_folder_or_a_failed_rename_names_the_output(mesh, tmp_path, monkeypatch):
    # attack 10: `render_frames(out="v.mp4")` with v.mp4 a folder rendered every frame and then failed at the
    # rename with "[Errno 21] Is a directory: '/.../.tmp-bm0hqo4m.mp4' -> 'v.mp4'" (the temporary file's name;
    # `cgp render` printed that); any failed rename said the same
    pytest.importorskip("imageio_ffmpeg")
    Vs = sequence(mesh, 2)[0]
    (tmp_path / "v.mp4").mkdir()
    frames = []
    with pytest.raises(InvalidArgumentError, match="v.mp4' is a folder"):
        render.render_frames(Vs, mesh[1], out=str(tmp_path / "v.mp4"), width=64, height=48,
                             progress=lambda i, n: frames.append(i))
    assert frames == []  # refused before rendering
    def no_space(a, b):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "replace", no_space)
    for out in ("x.mp4", "f_{:02d}.png"):
        with pytest.raises(cgp.errors.FileError, match=r"(x.mp4|f_00.png): cannot write: No space left"):
            render.render_frames(Vs, mesh[1], out=str(tmp_path / out), width=64, height=48)
    assert os.listdir(tmp_path) == ["v.mp4"]


def test_bad_input(mesh, renderer, tmp_path):
    V, F = mesh
    with pytest.raises(InvalidArgumentError, match="vertices"):
        renderer.render(V[:-1])
    with pytest.raises(InvalidArgumentError, match="vertices"):
        renderer.render(V[:, :2])
    bad = V.copy()
    bad[7, 1] = np.nan
    with pytest.raises(NonFiniteError, match="vertices"):
        renderer.render(bad)
    with pytest.raises(InvalidArgumentError, match="markers"):
        renderer.render(V, np.zeros((3, 2)))
    with pytest.raises(NonFiniteError, match="markers"):
        renderer.render(V, np.array([[0.0, np.inf, 0.0]]))
    with pytest.raises(InvalidArgumentError, match="marker_colors"):
        renderer.render(V, np.zeros((3, 3)), np.zeros((2, 3), np.uint8))
    with pytest.raises(InvalidArgumentError, match="marker_colors"):
        renderer.render(V, np.zeros((1, 3)), (2.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="label"):
        renderer.render(V, label=3)
    with pytest.raises(InvalidArgumentError, match="faces"):
        render.Renderer(np.array([[0, 1, -2]]))
    with pytest.raises(InvalidArgumentError, match="faces"):
        render.Renderer(np.zeros((3, 4), int))
    with pytest.raises(TypeError, match="faces"):
        render.Renderer(np.array([[0, 1, 2.5]]))
    with pytest.raises(InvalidArgumentError, match="width"):
        render.Renderer(F, width=0)
    with pytest.raises(NonFiniteError, match="yaw"):
        render.Renderer(F, yaw=float("nan"))

    Vs, V2, M, M2, regions = sequence(mesh, 3)
    out = str(tmp_path / "o.mp4")
    with pytest.raises(InvalidArgumentError, match="V2"):
        render.render_frames(Vs, F, compare=(V2[:2], None), out=out)
    with pytest.raises(InvalidArgumentError, match="V2"):
        render.render_frames(Vs, F, compare=(V2[:, :-1], None), out=out)
    nan = V2.copy()
    nan[1, 5, 0] = np.nan
    with pytest.raises(NonFiniteError, match="V2"):
        render.render_frames(Vs, F, compare=(nan, None), out=out)
    with pytest.raises(InvalidArgumentError, match="markers"):
        render.render_frames(Vs, F, M[:2], out=out)
    with pytest.raises(InvalidArgumentError, match="markers2"):
        render.render_frames(Vs, F, M, compare=(V2, M2[:, :-1]), out=out)
    with pytest.raises(InvalidArgumentError, match="regions"):
        render.render_frames(Vs, F, M, regions=regions[:-1], out=out)
    with pytest.raises(InvalidArgumentError, match="faces"):
        render.render_frames(Vs[:, :100], F, out=out)
    with pytest.raises(InvalidArgumentError, match="out"):
        render.render_frames(Vs, F, out=str(tmp_path / "x.avi"))
    with pytest.raises(InvalidArgumentError, match="out"):
        render.render_frames(Vs, F, out=str(tmp_path / "missing" / "x.mp4"))
    with pytest.raises(InvalidArgumentError, match="fps"):
        render.render_frames(Vs, F, fps=0, out=out)
    with pytest.raises(InvalidArgumentError, match="width/height"):
        render.render_frames(Vs, F, out=out, width=65, height=48)
    assert os.listdir(tmp_path) == []


def test_no_headless_gl_is_a_clear_error(mesh, monkeypatch):
    monkeypatch.setenv("GLCONTEXT_LINUX_LIBEGL", "/nonexistent/libEGL.so.1")
    with pytest.raises(render.HeadlessGLError, match="libegl-mesa0") as exc:
        render.Renderer(mesh[1], 32, 32)
    assert isinstance(exc.value, cgp.Error)
    monkeypatch.delenv("GLCONTEXT_LINUX_LIBEGL")
    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(render.HeadlessGLError, match="moderngl"):
        render.Renderer(mesh[1], 32, 32)


def test_import_cgp_does_not_load_render():
    import subprocess

    code = "import sys, cgp; print('cgp.render' in sys.modules, 'moderngl' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1].split() == ["False", "False"]   # (an editable rebuild may print first)


def read_obj(path):
    v, f = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                v.append(line.split()[1:4])
            elif line.startswith("f "):
                f.append([int(t.split("/")[0]) - 1 for t in line.split()[1:4]])
    return np.array(v, float), np.array(f, np.int32)


def test_ict_face(shared_data):
    path = shared_data / "ict" / "neutral.obj"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    V, F = read_obj(path)
    chin, nose = V[[np.argmin(V[:, 1])]], V[[np.argmax(V[:, 2])]]        # lowest point, frontmost point
    with render.Renderer(F, W, H) as r:
        img = r.render(V, np.r_[chin, nose], np.array([[255, 0, 0], [0, 0, 255]], np.uint8))
    fg = foreground(img)
    assert 0.2 < fg.mean() < 0.8
    # front view: the face's silhouette is close to mirror-symmetric
    cols = np.nonzero(fg.any(axis=0))[0]
    c0, c1 = cols.min(), cols.max()
    part = fg[:, c0:c1 + 1]
    assert (part & part[:, ::-1]).sum() / (part | part[:, ::-1]).sum() > 0.9
    # +y is up: the chin's dot is below the nose tip's dot
    red = (img[:, :, 0] > 150) & (img[:, :, 2] < 90) & (img[:, :, 1] < 90)
    blue = (img[:, :, 2] > 150) & (img[:, :, 0] < 90)
    assert red.any() and blue.any()
    assert np.nonzero(red)[0].mean() > np.nonzero(blue)[0].mean() + 0.2 * H
