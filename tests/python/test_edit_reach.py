"""Edits absurdly far from the face (a drag of 3e9 mm) are refused wherever an edit enters: EditSession.edit and
drag, an edits file (EditSession.load_edits, `cgp edit --edits`), the studio's drag, the C editor's key frames
and a style file's keys. The limit is 100 times the face's size (its markers' bounding-box diagonal, computed
here with numpy) from that box: unit-free, so the same edit is refused or kept at any scale."""
import json
import struct
import subprocess
import sys

import numpy as np
import pytest

import cgp
from cgp.errors import FileFormatError, InvalidArgumentError
from test_style_hostile import assemble, pieces


def box(points):
    lo, hi = points.min(axis=0), points.max(axis=0)
    return lo, hi, float(np.linalg.norm(hi - lo))


@pytest.fixture(scope="module")
def seq():
    return cgp.sample.sequence(0, frames=40)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_edit_and_drag_refused_beyond_100_face_sizes_at_any_scale(seq, scale):
    s_seq = cgp.Sequence(seq.markers * scale, seq.layout, seq.fps, neutral=seq.neutral)
    session = cgp.EditSession(s_seq)
    f, i = 12, s_seq.layout.index("mouth_corner_L")
    lo, hi, size = box(s_seq.markers[f])
    for k, ok in ((99.5, True), (100.5, False)):
        m = s_seq.markers[f].copy()
        m[i] = hi + k * size / np.sqrt(3.0)  # off the box's corner: the distance to the box is k sizes
        if ok:
            session.edit(f, m)
            assert f in session.edits
            session.remove(f)
        else:
            with pytest.raises(InvalidArgumentError, match=rf"frame {f}, marker {i} \('mouth_corner_L'\) is .* "
                                                           r"more than 100 times its size"):
                session.edit(f, m)
    with pytest.raises(InvalidArgumentError, match=r"frame 3, marker \d+ \('brow_inner_L'\)"):
        session.drag(3, {"brow_inner_L": (0, 3e9 * scale, 0)})
    assert session.edits == {}
    session.drag(3, {"brow_inner_L": (0, 2 * scale, 0)})  # a real drag still works
    assert session.edited_frames == [3]


def test_edits_file_with_a_far_edit_is_refused_whole(seq, tmp_path):
    far = seq.markers[20].copy()
    far[5, 2] += 3e9
    p = tmp_path / "far.edits.npz"
    cgp.save_edits(p, {4: seq.markers[4] + 0.5, 20: far}, seq.layout)
    session = cgp.EditSession(seq)
    session.edit(9, seq.markers[9] + 0.3)
    with pytest.raises(InvalidArgumentError, match=rf"far.edits.npz: frame 20, marker 5 \('{seq.layout.names[5]}'\)"):
        session.load_edits(p)
    assert session.edited_frames == [9]  # nothing of the file recorded, the old edit kept


def test_cli_edit_with_a_far_drag_fails_in_one_line_and_writes_nothing(seq, tmp_path):
    seq.save(tmp_path / "take.npz")
    (tmp_path / "edits.json").write_text(json.dumps({"drags": {"10": {"brow_inner_L": [0, 3e9, 0]}}}))
    out = tmp_path / "out.npz"
    r = subprocess.run([sys.executable, "-m", "cgp.cli", "edit", str(tmp_path / "take.npz"), "--edits",
                        str(tmp_path / "edits.json"), "-o", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    assert r.stderr.count("\n") == 1 and "frame 10, marker" in r.stderr and "'brow_inner_L'" in r.stderr
    assert "100 times its size" in r.stderr and not out.exists()


def test_studio_drag_and_load_edits_far_from_the_face_are_refused(seq, tmp_path):
    pytest.importorskip("starlette")
    from cgp.studio.session import Folders, StudioSession
    s = StudioSession(seq, Folders([tmp_path]))
    i = seq.layout.index("brow_inner_L")
    with pytest.raises(InvalidArgumentError, match=rf"frame 10, marker {i} \('brow_inner_L'\).*100 times"):
        s.handle({"op": "drag", "frame": 10, "marker": i, "offset": [0, 3e9, 0], "follow": None})
    assert s.edit_session.edited_frames == [] and s.undo_stack == []
    far = seq.markers[30].copy()
    far[i, 1] += 3e9
    cgp.save_edits(tmp_path / "keys.edits.npz", {4: seq.markers[4] + 0.5, 30: far}, seq.layout)
    with pytest.raises(InvalidArgumentError, match=rf"keys.edits.npz: frame 30, marker {i}"):
        s.handle({"op": "load_edits", "path": "keys.edits.npz"})
    assert s.edit_session.edited_frames == [] and s.undo_stack == []  # frame 4 was not recorded either


@pytest.fixture(scope="module")
def style(seq):
    session = cgp.EditSession(seq)
    for f in (5, 20, 35):
        session.drag(f, {"brow_inner_L": (0, 2, 0), "brow_inner_R": (0, 2, 0)}, follow="region")
    return session.learn(max_iter=30)


def test_c_editor_key_frames_far_from_the_face_are_refused(seq, style):
    ed = cgp.Editor(style)
    keys = np.stack([seq.markers[5], seq.markers[20]])
    ed.set_key_frames([5, 20], keys)
    keys[1, 7, 0] += 3e9
    with pytest.raises(InvalidArgumentError, match="key frame 20, marker 7 is .* more than 100 times its size"):
        ed.set_key_frames([5, 20], keys)


def test_style_file_with_a_far_key_is_refused(style):
    data = style.to_bytes()
    header, secs = pieces(data)
    i = [t for t, _, _ in secs].index(b"KEYS")
    tag, ver, payload = secs[i]
    n = struct.unpack_from("<Q", payload)[0]
    assert n == 3 and len(payload) == 8 + n * 8 + n * len(style.layout) * 3 * 8
    far = payload[:-8] + struct.pack("<d", 3e9)  # the last key's last marker, z
    secs[i] = (tag, ver, far)
    with pytest.raises(FileFormatError, match=rf"style file section KEYS: key frame 35, marker "
                                              rf"{len(style.layout) - 1} is .* 100 times its size"):
        cgp.StyleModel.from_bytes(assemble(header, secs))
    secs[i] = (tag, ver, payload)
    cgp.StyleModel.from_bytes(assemble(header, secs))  # the same file with its own keys loads
