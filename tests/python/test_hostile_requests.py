"""Issue 21: a full disk, refused edits, shared handles, units through the CLI, runaway work. Each test builds
the failing case of the attack pass."""
import contextlib
import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import FileError, InvalidArgumentError, NonFiniteError


def _seq(rng, F=8, units="mm", mesh=False):
    lay = cgp.MarkerLayout.default()
    markers = rng.normal(size=(F, len(lay), 3)) * 40 + 100
    return cgp.Sequence(markers, lay, 30.0, units=units)


# ------------------------------------------------------------------ writers on a full disk (item 2)

def test_c3d_writer_that_silently_fails_keeps_the_old_file(tmp_path, rng, monkeypatch):
    """ezc3d's write reports nothing on a full disk: an empty or cut file must not be renamed over the take."""
    ezc3d = pytest.importorskip("ezc3d")
    p = tmp_path / "take.c3d"
    _seq(rng).save(p)
    old = p.read_bytes()
    real_write = ezc3d.c3d.write
    for keep in (0, 100, len(old) // 2):
        def short_write(self, path, keep=keep):
            real_write(self, path)
            with open(path, "r+b") as fh:  # what a full disk leaves: the first `keep` bytes
                fh.truncate(keep)
        monkeypatch.setattr(ezc3d.c3d, "write", short_write)
        with pytest.raises(FileError, match="take.c3d: cannot write.*existing file is kept"):
            _seq(rng, F=20).save(p)
        assert p.read_bytes() == old
        assert sorted(os.listdir(tmp_path)) == ["take.c3d"]
    monkeypatch.undo()
    # the CLI reports it in one line with exit 1
    src = tmp_path / "src.npz"
    _seq(rng, F=20).save(src)
    monkeypatch.setattr(ezc3d.c3d, "write", lambda self, path: open(path, "wb").close())
    from cgp.cli import main
    assert main(["convert", str(src), str(p)]) == 1
    assert p.read_bytes() == old


def test_every_writer_checks_the_bytes_reached_the_file(tmp_path, rng, monkeypatch):
    """atomic_open compares the file's size with the bytes the OS accepted: a write lost after it was
    accepted (simulated by truncating at close) is refused before the rename."""
    p = tmp_path / "m.csv"
    seq = _seq(rng)
    seq.save(p)
    old = p.read_bytes()
    real_open = open

    class Lossy:
        def __init__(self, f):
            self._f = f

        def __getattr__(self, k):
            return getattr(self._f, k)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._f.flush()
            os.ftruncate(self._f.fileno(), 10)
            return self._f.__exit__(*exc)

    def lossy_open(file, mode="r", *a, **k):
        f = real_open(file, mode, *a, **k)
        return Lossy(f) if "w" in mode and ".tmp" in os.fspath(file) else f
    monkeypatch.setattr("builtins.open", lossy_open)
    for target, write in ((p, lambda: _seq(rng).save(p)),
                          (tmp_path / "m.npz", lambda: _seq(rng).save(tmp_path / "m.npz")),
                          (tmp_path / "e.edits.npz", lambda: fm.save_edits(tmp_path / "e.edits.npz",
                                                                          {0: seq.markers[0]}, seq.layout))):
        with pytest.raises(FileError, match="expected|does not read back"):
            write()
    monkeypatch.undo()
    assert p.read_bytes() == old
    assert sorted(os.listdir(tmp_path)) == ["m.csv"]


@contextlib.contextmanager
def tiny_disk(tmp_path, size="512k"):
    """A tmpfs of `size` mounted at tmp_path/disk (root only; the test is skipped where mount is refused)."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode().strip() or 'not root'}); the monkeypatched "
                    "tests cover the same paths")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill(folder):
    """Fill the file system of `folder` up to its last block."""
    with open(folder / "filler", "wb", buffering=0) as f, contextlib.suppress(OSError):
        while True:
            f.write(b"\0" * 4096)


@pytest.mark.parametrize("ext", ["npz", "c3d", "csv", "glb", "obj", "edits.npz", "cgp", "cgpr"])
def test_full_disk_keeps_the_old_file(tmp_path, rng, ext):
    if ext == "c3d":
        pytest.importorskip("ezc3d")
    if ext == "glb":
        pytest.importorskip("pygltflib")
    sample = cgp.sample.sequence(seed=0, frames=40)
    mesh_seq = cgp.Sequence(sample.markers, sample.layout, sample.fps,
                            mesh=(np.repeat(sample.rest_vertices[None], 40, 0), sample.faces),
                            marker_vertices=sample.marker_vertices) if ext == "glb" else None
    style = None
    if ext in ("cgp", "cgpr"):
        s = cgp.EditSession(sample)
        s.drag(5, {"brow_inner_L": (0, 3, 0)})
        s.drag(30, {"brow_inner_R": (0, 2, 0)})
        style = s.learn(max_iter=10, ard=False)

    def write(path):
        if ext in ("npz", "c3d", "csv"):
            sample.save(path)
        elif ext == "glb":
            mesh_seq.save(path)
        elif ext == "obj":
            cgp.write_obj(path, sample.rest_vertices, sample.faces)
        elif ext == "edits.npz":
            fm.save_edits(path, {f: sample.markers[f] for f in range(0, 40, 2)}, sample.layout)
        elif ext == "cgp":
            style.save(path)
        else:
            style.region_model.save(path)
    with tiny_disk(tmp_path, "4m") as disk:
        p = disk / f"take.{ext}"
        write(p)
        old = p.read_bytes()
        _fill(disk)
        with pytest.raises((FileError, OSError, cgp.errors.Error)):
            write(p)
        assert p.read_bytes() == old
        assert sorted(os.listdir(disk)) == ["filler", f"take.{ext}"]


# ------------------------------------------------------------------ refused edits (item 4)

def test_refused_edit_leaves_the_session_unchanged(rng):
    seq = cgp.sample.sequence(seed=0, frames=30)
    s = cgp.EditSession(seq)
    s.drag(3, {"brow_inner_L": (0, 1, 0)})
    before = s.edits
    # 1e39 fits float64 but not the float32 mesh: the mesh step refuses it, after nothing was recorded
    with pytest.raises((NonFiniteError, InvalidArgumentError)):
        s.drag(10, {"brow_inner_L": (0, 1e39, 0)})
    with pytest.raises((NonFiniteError, InvalidArgumentError)):
        s.drag(3, {"brow_inner_L": (0, 1e39, 0)})
    # 1e160 squares to Inf: refused up front (the GP fit never saw it)
    with pytest.raises(InvalidArgumentError, match="too large"):
        s.edit(12, seq.markers[12] * 1e160)
    with pytest.raises(InvalidArgumentError, match="too large"):
        s.drag(3, {0: (1e160, 0, 0)})
    after = s.edits
    assert sorted(after) == sorted(before) == [3]
    np.testing.assert_array_equal(after[3], before[3])
    # a good edit afterwards still works and the style learns from the one good pair only
    s.drag(10, {"brow_inner_L": (0, 2, 0)})
    assert s.edited_frames == [3, 10]


def test_refused_edit_without_mesh_leaves_the_session_unchanged(rng):
    seq = _seq(rng)
    s = cgp.EditSession(seq)
    with pytest.raises(InvalidArgumentError, match="too large"):
        s.drag(2, {"brow_inner_L": (0, 1e151, 0)})
    assert s.edits == {}


def test_studio_drag_with_an_absurd_offset_keeps_no_edit():
    pytest.importorskip("starlette")
    from cgp.studio.session import Folders, StudioSession
    s = StudioSession(cgp.sample.sequence(seed=0, frames=30), Folders([os.getcwd()]))
    for off in (1e39, 1e160):
        with pytest.raises((NonFiniteError, InvalidArgumentError)):
            s.handle({"op": "drag", "frame": 10, "marker": 0, "offset": [0, off, 0], "follow": None})
    assert s.edit_session.edited_frames == [] and s.undo_stack == []


def test_cgp_edit_with_huge_edits_file_fails_fast(tmp_path):
    """The attack's edits x 1e160 made `cgp edit` spin forever in the GP fit; now it is one line, exit 1."""
    seq = cgp.sample.sequence(seed=0, frames=40)
    seq.save(tmp_path / "take.npz")
    np.savez(tmp_path / "e.edits.npz", frames=np.array([3, 20]),
             markers=np.stack([seq.markers[3], seq.markers[20]]) * 1e160)
    r = subprocess.run([sys.executable, "-m", "cgp.cli", "edit", str(tmp_path / "take.npz"), "--edits",
                        str(tmp_path / "e.edits.npz"), "-o", str(tmp_path / "out.npz")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert r.stderr.count("\n") == 1 and "magnitude" in r.stderr


def test_gp_fit_on_overflowing_inputs_returns():
    """Issue 21 item 3: the fit used to spin forever on inputs whose squares overflow; it now runs on data
    divided by its length scale, and refuses (promptly) only lengths whose variances leave the double range."""
    code = textwrap.dedent("""
        import numpy as np, cgp
        rng = np.random.default_rng(0)
        S = rng.normal(size=(6, 4)) * 1e160
        try:
            cgp.GaussianProcess().fit(S, S + 1e159)
            print("fitted")
        except cgp.errors.Error as e:
            print("refused:", e)
        """)
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=10)
    except subprocess.TimeoutExpired:
        pytest.fail("cgp_gp_fit did not return within 10 s on inputs of magnitude 1e160")
    assert r.returncode == 0 and "refused:" in r.stdout, r.stdout + r.stderr


# ------------------------------------------------------------------ shared handles (item 5)

def _style():
    seq = cgp.sample.sequence(seed=0, frames=60)
    s = cgp.EditSession(seq)
    s.drag(10, {"brow_inner_L": (0, 3, 0), "brow_inner_R": (0, 3, 0)})
    s.drag(45, {"mouth_corner_L": (0, -2, 0)})
    return seq, s.learn(max_iter=20, ard=False)


def test_shared_editor_from_threads_matches_serial():
    seq, style = _style()
    ed = cgp.Editor(style, mesh=(seq.rest_vertices, seq.faces), marker_vertices=seq.marker_vertices)
    frames = list(range(0, 60, 2))
    serial = {f: ed.edit_frame(f, seq.markers[f], mesh=True) for f in frames}
    serial_seq = ed.edit_sequence(seq.markers[:12], mesh=True)
    results, seq_results, errors = {}, [], []

    def work(k):
        try:
            for j, f in enumerate(frames):
                if (j + k) % 3 == 0:
                    seq_results.append(ed.edit_sequence(seq.markers[:12], mesh=True))
                results.setdefault(f, []).append(ed.edit_frame(f, seq.markers[f], mesh=True))
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)
    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for f in frames:
        assert len(results[f]) == 4
        for markers, verts, conf in results[f]:
            np.testing.assert_array_equal(markers, serial[f][0])
            np.testing.assert_array_equal(verts, serial[f][1])
            assert conf == serial[f][2]
    assert seq_results
    for out in seq_results:
        np.testing.assert_array_equal(out[0], serial_seq[0])
        np.testing.assert_array_equal(out[1], serial_seq[1])


def test_shared_deformer_from_threads_matches_serial(rng):
    seq = cgp.sample.sequence(seed=0, frames=5)
    d = cgp.ThinShellDeformer(seq.rest_vertices, seq.faces, seq.marker_vertices, mode="solve")
    H = seq.rest_vertices[seq.marker_vertices][None] + rng.normal(size=(16, len(seq.marker_vertices), 3))
    serial = [d.deform(h) for h in H]
    out = [[] for _ in H]

    def work():
        for i, h in enumerate(H):
            out[i].append(d.deform(h))
    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(len(H)):
        for v in out[i]:
            np.testing.assert_array_equal(v, serial[i])


def test_every_handle_class_states_its_thread_rule():
    for cls in (cgp.GaussianProcess, cgp.RegionModel, cgp.ThinShellDeformer, cgp.Editor, cgp.StyleModel):
        assert "Threads:" in cls.__doc__, cls.__name__


# ------------------------------------------------------------------ units through the CLI (item 6)

@pytest.mark.parametrize("command", ["edit", "transfer"])
def test_cli_keeps_the_takes_units(tmp_path, command):
    sample = cgp.sample.sequence(seed=0, frames=40)
    cm = cgp.Sequence(sample.markers / 10, sample.layout, sample.fps, units="cm")
    cm.save(tmp_path / "take.npz")
    (tmp_path / "drags.json").write_text('{"5": {"brow_inner_L": [0, 0.3, 0]}, "30": {"brow_inner_R": [0, 0.2, 0]}}')
    from cgp.cli import main
    out = tmp_path / "out.npz"
    if command == "edit":
        assert main(["edit", str(tmp_path / "take.npz"), "--edits", str(tmp_path / "drags.json"), "-o", str(out),
                     "--style", str(tmp_path / "s.cgp"), "-q"]) == 0
    else:
        s = cgp.EditSession(cm)
        s.drag(5, {"brow_inner_L": (0, 0.3, 0)})
        s.learn(max_iter=10, ard=False).save(tmp_path / "s.cgp")
        assert main(["transfer", str(tmp_path / "s.cgp"), str(tmp_path / "take.npz"), "-o", str(out), "-q"]) == 0
    assert cgp.load_sequence(out).units == "cm"


# ------------------------------------------------------------------ the CLI: one line, exit 1 (items 8, 9)

@pytest.mark.parametrize("case", ["deep_drags", "deep_constraints", "deep_layout", "bad_crc_edits", "huge_csv_cell",
                                  "fifo_sequence", "dev_zero_style", "nul_in_output"])
def test_cli_hostile_inputs_give_one_line(tmp_path, capsys, case):
    import zipfile
    from cgp.cli import main
    sample = cgp.sample.sequence(seed=0, frames=30)
    take = tmp_path / "take.npz"
    sample.save(take)
    drags = tmp_path / "drags.json"
    drags.write_text('{"5": {"brow_inner_L": [0, 1, 0]}}')
    out = str(tmp_path / "out.npz")
    deep = "[" * 200_000 + "]" * 200_000
    if case == "deep_drags":
        drags.write_text('{"drags": ' + deep + "}")
        argv, match = ["edit", str(take), "--edits", str(drags), "-o", out], "nested 200001 levels deep"
    elif case == "deep_constraints":
        (tmp_path / "c.json").write_text(deep)
        argv = ["edit", str(take), "--edits", str(drags), "--constraints", str(tmp_path / "c.json"), "-o", out]
        match = "nested"
    elif case == "deep_layout":
        (tmp_path / "l.json").write_text(deep)
        argv, match = ["convert", str(take), out, "--layout", str(tmp_path / "l.json")], "nested"
    elif case == "bad_crc_edits":
        e = tmp_path / "e.edits.npz"
        fm.save_edits(e, {4: sample.markers[4] + 0.5}, sample.layout)
        data = bytearray(e.read_bytes())
        with zipfile.ZipFile(e) as z:
            info = z.getinfo("markers.npy")
        data[info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size - 1] ^= 0xFF
        e.write_bytes(bytes(data))
        argv, match = ["edit", str(take), "--edits", str(e), "-o", out], "Bad CRC-32"
    elif case == "huge_csv_cell":
        c = tmp_path / "m.csv"
        c.write_text("# fps: 30\nframe,a_x,a_y,a_z\n0,\"" + "7" * 300_000 + "\",2,3\n")
        argv, match = ["info", str(c)], "field larger than field limit"
    elif case == "fifo_sequence":
        os.mkfifo(tmp_path / "p.npz")
        argv, match = ["info", str(tmp_path / "p.npz")], "not a regular file (a FIFO)"
    elif case == "dev_zero_style":
        (tmp_path / "z.cgp").symlink_to("/dev/zero")
        argv, match = ["info", str(tmp_path / "z.cgp")], "not a regular file (a device)"
    else:
        argv, match = ["convert", str(take), str(tmp_path / "victim") + "\0.npz"], "NUL byte"
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err, err


def test_png_and_mp4_read_back_checks(tmp_path):
    """render and the demo check their PNG / MP4 outputs the same way before the rename."""
    from PIL import Image
    from cgp.formats._io import check_written, verify_mp4, verify_png
    p = tmp_path / "a.png"
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(p)
    verify_png(str(p))
    cut = tmp_path / "cut.png"
    cut.write_bytes(p.read_bytes()[:-12])
    with pytest.raises(FileError, match="out.png: cannot write: .*not a complete PNG"):
        check_written(str(cut), str(tmp_path / "out.png"), verify_png)
    mp4 = tmp_path / "a.mp4"
    mp4.write_bytes(b"\0\0\0\x18ftypisom" + bytes(100))
    with pytest.raises(FileError, match="not a complete MP4"):
        check_written(str(mp4), str(tmp_path / "o.mp4"), verify_mp4)
    mp4.write_bytes(b"\0\0\0\x18ftypisom" + bytes(100) + b"\0\0\0\x08moov")
    check_written(str(mp4), str(tmp_path / "o.mp4"), verify_mp4)


def test_sequences_of_overflowing_magnitude_refused(tmp_path, rng):
    """A take of 1e160 would reach the GP fit (item 3) through `cgp edit` or `cgp recommend`: refused when
    the Sequence is made, so from every file format."""
    seq = _seq(rng)
    with pytest.raises(InvalidArgumentError, match=r"markers\[0, 0, 0\] = .* is too large"):
        cgp.Sequence(np.full_like(seq.markers, 1e160), seq.layout, 30.0)
    np.savez(tmp_path / "big.npz", format=np.array("cgp.sequence"), version=np.array(1), markers=seq.markers * 1e160,
             layout=np.array(seq.layout.to_json()), fps=np.array(30.0), units=np.array("mm"), neutral=np.array(0))
    with pytest.raises(cgp.errors.FileFormatError, match="big.npz: .*too large"):
        cgp.load_sequence(tmp_path / "big.npz")
