"""Edited weight tracks out: the Live Link Face CSV written over its take (timecode, pose columns and unedited
cells byte for byte), .npz weight tracks, and .glb files with the rig's own morph targets, every .glb checked
by the Khronos glTF validator (0 errors, 0 warnings) and loaded by three.js's GLTFLoader under node."""
import json
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from test_formats_rig import LIVE_LINK_COLUMNS, timecodes

REPO = pathlib.Path(__file__).resolve().parents[2]
CHECK_GLB = REPO / "tests" / "node" / "check_glb.mjs"


def check_glb(*paths):
    node = shutil.which("node")
    if node is None or not (REPO / "web" / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("node or web/node_modules/gltf-validator missing (make setup installs them)")
    out = subprocess.run([node, str(CHECK_GLB), *map(str, paths)], capture_output=True, text=True, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


def live_link_take(path, rng, F=90, newline="\n"):
    names = LIVE_LINK_COLUMNS[2:]
    W = np.clip(rng.uniform(-0.2, 0.8, size=(F, len(names))), 0, 1)
    W[:, -9:] = rng.uniform(-0.5, 0.5, size=(F, 9))  # head and eye rotations
    lines = [",".join(LIVE_LINK_COLUMNS)]
    for tc, row in zip(timecodes(F, 60, start=(14, 2, 59, 50.25)), W):
        lines.append(",".join([tc, str(len(names))] + [f"{v:.8f}" for v in row]))
    path.write_bytes((newline.join(lines) + newline).encode())
    return W


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_live_link_round_trip_and_edit(tmp_path, rng, newline):
    rig = cgp.sample.face(seed=0).rig
    src = tmp_path / "take.csv"
    live_link_take(src, rng, newline=newline)
    seq = cgp.load_sequence(src, rig=rig)
    assert seq.rig is rig and seq.take is not None and seq.weights.shape == (90, rig.n_shapes)
    # unchanged weights: the file comes back byte for byte
    out = tmp_path / "same.csv"
    fm.save_weights(out, rig, seq.weights, seq.fps, take=seq.take, base_weights=seq.weights)
    assert out.read_bytes() == src.read_bytes()
    # an edit: only the rig's channels change; timecode, count, pose and other channels are the input's text
    session = cgp.EditSession(seq)
    for f in (10, 45, 80):
        session.drag(f, {"brow_inner_L": (0, 2, 0), "brow_inner_R": (0, 2, 0)}, follow="region")
    session.learn()
    result = session.apply()
    out = tmp_path / "edited.csv"
    fm.save_weights(out, rig, result.weights, seq.fps, take=seq.take, base_weights=seq.weights)
    a = [ln.split(",") for ln in src.read_bytes().decode().split(newline)[:-1]]
    b = [ln.split(",") for ln in out.read_bytes().decode().split(newline)[:-1]]
    assert len(a) == len(b) and a[0] == b[0]
    driven = {fm.arkit_csv_name(n) for n in rig.names}
    for j, col in enumerate(a[0]):
        ca, cb = [r[j] for r in a[1:]], [r[j] for r in b[1:]]
        if col not in driven:
            assert ca == cb, col  # Timecode, BlendShapeCount, pose columns, channels the rig does not have
    names, W2, fps2 = fm.read_arkit_csv(out)
    _, W1, fps1 = fm.read_arkit_csv(src)
    assert fps2 == fps1 == 60
    for k, n in enumerate(rig.names):
        j = names.index(fm.arkit_csv_name(n))
        np.testing.assert_allclose(W2[:, j], W1[:, j] + result.weights[:, k] - seq.weights[:, k], atol=1e-8)
    assert np.abs(W2 - W1).max() > 1e-3  # the edit reached the file


def test_weights_npz_round_trip(tmp_path, rng):
    rig = cgp.sample.face(seed=0).rig
    W = rng.uniform(0, 1, size=(12, rig.n_shapes))
    p = tmp_path / "w.npz"
    fm.save_weights(p, rig, W, 24.0)
    names, W2, fps = fm.read_weights_npz(p)
    assert names == list(rig.names) and fps == 24.0 and np.array_equal(W2, W)
    seq = cgp.load_sequence(p, rig=rig)
    assert np.array_equal(seq.weights, W) and seq.fps == 24.0


def test_glb_rig_targets_validated(tmp_path):
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=40, fps=25.0).weights
    p = tmp_path / "take.glb"
    fm.save_rig_glb(p, rig, W, 25.0)
    V, faces, times = fm.load_glb(p)
    np.testing.assert_allclose(times, np.arange(40) / 25.0, atol=1e-6)
    np.testing.assert_allclose(V, rig.mesh(W) * 1e-3, atol=1e-6)  # mm -> metres
    # the PCA encoding of a mesh sequence (Sequence.save) is validated too
    seq = cgp.sample.sequence(seed=0, frames=20, mesh="frames")
    q = tmp_path / "pca.glb"
    seq.save(q)
    reports = check_glb(p, q)
    for rep in reports:
        assert rep["errors"] == 0 and rep["warnings"] == 0, rep["messages"]
    r = reports[0]["three"]
    assert r["meshes"] == 1 and r["targets"] == rig.n_shapes and r["names"] == list(rig.names)
    np.testing.assert_allclose(r["times"], np.arange(40) / 25.0, atol=1e-6)


def test_new_live_link_csv_has_the_app_layout(tmp_path):
    """Without an input take, a rig of ARKit shapes is written in the app's full 61-column layout."""
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=90, fps=60.0).weights  # 1.5 s: a second boundary tells the rate
    p = tmp_path / "new.csv"
    fm.save_weights(p, rig, W, 60.0)
    header = p.read_text().splitlines()[0].split(",")
    assert header == list(LIVE_LINK_COLUMNS)
    names, C, fps = fm.read_arkit_csv(p)
    assert fps == 60.0 and C.shape == (90, 61) and np.all(C[:, -9:] == 0)
    back = cgp.load_sequence(p, rig=rig)  # read back through the rig: the same weights (8 decimals)
    np.testing.assert_allclose(back.weights, W, atol=1e-8)


@pytest.mark.parametrize("style", ["trimmed", "exponent"])
def test_live_link_edit_keeps_precision_of_trimmed_cells(tmp_path, rng, style):
    """A take whose cells are not the app's fixed 8 decimals (zeros written "0", trailing zeros trimmed, or
    exponents as %.8g writes them) gets its edited cells written at least as precisely as its most precise
    cell: a mostly-neutral take once had its edits rounded to one decimal (the most common count of "0")."""
    rig = cgp.sample.face(seed=0).rig
    names = LIVE_LINK_COLUMNS[2:]
    F = 90
    W = np.clip(rng.uniform(-2.0, 0.8, size=(F, len(names))), 0, 1)  # most cells exactly 0
    W[:, -9:] = rng.uniform(-0.5, 0.5, size=(F, 9))
    cell = (lambda v: f"{v:.8f}".rstrip("0").rstrip(".") if v else "0") if style == "trimmed" else \
        (lambda v: f"{v:.8g}")
    lines = [",".join(LIVE_LINK_COLUMNS)]
    for tc, row in zip(timecodes(F, 60, start=(14, 2, 59, 50.25)), W):
        lines.append(",".join([tc, str(len(names))] + [cell(v) for v in row]))
    src = tmp_path / "take.csv"
    src.write_text("\n".join(lines) + "\n")
    seq = cgp.load_sequence(src, rig=rig)
    delta = np.round(rng.uniform(-0.05, 0.05, size=seq.weights.shape), 6)  # six decimals of edit
    out = tmp_path / "edited.csv"
    fm.save_weights(out, rig, seq.weights + delta, seq.fps, take=seq.take, base_weights=seq.weights)
    back = cgp.load_sequence(out, rig=rig)
    np.testing.assert_allclose(back.weights - seq.weights, delta, atol=1e-7)


def test_new_live_link_csv_cells_as_the_app_writes_them(tmp_path):
    """The app writes every cell with 8 fixed decimals ("0.11733060"); a new take wrote "%.8g" (exponents
    such as "1.821852e-05", which the app never writes)."""
    import re
    rig = cgp.sample.face(seed=0).rig
    W = cgp.sample.performance(seed=0, frames=90, fps=60.0).weights
    W[3, 0] = 1.8e-5
    W[4, 1] = -1e-12  # rounds to zero: written "0.00000000", not "-0.00000000"
    p = tmp_path / "new.csv"
    fm.save_weights(p, rig, W, 60.0)
    cells = [c for ln in p.read_text().splitlines()[1:] for c in ln.split(",")[2:]]
    odd = [c for c in cells if not re.fullmatch(r"\d\.\d{8}", c)]
    assert not odd, odd[:5]
    np.testing.assert_allclose(cgp.load_sequence(p, rig=rig).weights, W, atol=5.1e-9)
