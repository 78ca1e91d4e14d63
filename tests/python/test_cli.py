"""The `cgp` command: each subcommand end to end in a temporary folder, exit codes, one-line errors."""
import json
import os

import numpy as np
import pytest

import cgp
from cgp.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    seq = cgp.sample.sequence(0, 90)
    seq.save(d / "talk.npz")
    (d / "edits.json").write_text(json.dumps(
        {"follow": "region", "drags": {str(f): {"brow_inner_L": [0, 3, 0], "brow_inner_R": [0, 3, 0]}
                                       for f in (10, 45, 80)}}))
    (d / "keep.json").write_text(cgp.constraints_to_json([cgp.KeepSpeech()]))
    return d, seq


def test_edit_learns_from_drags_and_writes_the_edited_sequence(files, capsys):
    d, seq = files
    out = d / "edited.npz"
    assert main(["edit", str(d / "talk.npz"), "--edits", str(d / "edits.json"), "--constraints",
                 str(d / "keep.json"), "-o", str(out)]) == 0
    edited = cgp.load_sequence(out)
    assert edited.markers.shape == seq.markers.shape and edited.has_mesh
    lay = seq.layout
    brow = lay.index("brow_inner_L")
    # the dragged frame carries the drag exactly; other frames are edited too, by the learnt style
    np.testing.assert_allclose(edited.markers[10, brow] - seq.markers[10, brow], [0, 3, 0], atol=1e-9)
    lift = edited.markers[:, brow, 1] - seq.markers[:, brow, 1]
    assert np.median(lift) > 1.0  # the learnt "brows up" style reaches the unedited frames
    assert "edited 90 frames from 3 edits" in capsys.readouterr().out


def test_edit_runs_an_edits_file_as_the_session_that_saved_it(files, capsys):
    """An edits file saved by EditSession.save_edits (the studio's "Save edits") runs in `cgp edit` to the
    same result as that session's learn + apply; one of another layout is refused in one line."""
    d, seq = files
    s = cgp.EditSession(seq)
    for f in (12, 50, 77):
        s.drag(f, {"mouth_corner_L": (0, -2, 0), "mouth_corner_R": (0, -2, 0)}, follow="region")
    s.save_edits(d / "keys.edits.npz")
    s.learn()
    expected = s.apply([cgp.KeepSpeech()]).markers
    out = d / "keys_out.npz"
    assert main(["edit", str(d / "talk.npz"), "--edits", str(d / "keys.edits.npz"), "--constraints",
                 str(d / "keep.json"), "-o", str(out)]) == 0
    np.testing.assert_allclose(cgp.load_sequence(out).markers, expected, atol=1e-9)
    with np.load(d / "keys.edits.npz") as z:
        fields = dict(z)
    fields["marker_names"] = np.array([f"x{i}" for i in range(seq.n_markers)])
    np.savez(d / "other.edits.npz", **fields)
    capsys.readouterr()
    assert main(["edit", str(d / "talk.npz"), "--edits", str(d / "other.edits.npz"), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "another marker layout" in err and "other.edits.npz" in err


def test_recommend_prints_k_distinct_frames(files, capsys):
    d, seq = files
    assert main(["recommend", str(d / "talk.npz"), "-k", "5"]) == 0
    frames = [int(x) for x in capsys.readouterr().out.split()]
    assert len(frames) == 5 and len(set(frames)) == 5 and all(0 <= f < 90 for f in frames)
    np.testing.assert_array_equal(frames, cgp.EditSession(seq).recommend_keyframes(5))


def test_convert_and_info(files, capsys):
    d, seq = files
    assert main(["convert", str(d / "talk.npz"), str(d / "talk.csv")]) == 0
    back = cgp.load_sequence(d / "talk.csv")
    np.testing.assert_allclose(back.markers, seq.markers, atol=1e-9)
    assert back.layout.names == seq.layout.names
    capsys.readouterr()
    assert main(["info", str(d / "talk.npz")]) == 0
    text = capsys.readouterr().out
    assert "90 frames x 90 markers at 30 fps" in text and "rest mesh: 9845 vertices" in text


def test_render_writes_a_video(files):
    pytest.importorskip("moderngl")
    d, _ = files
    out = d / "talk.mp4"
    try:
        code = main(["render", str(d / "talk.npz"), "-o", str(out), "-q"])
    except cgp.Error as e:  # no headless GL here
        pytest.skip(str(e))
    assert code == 0 and out.stat().st_size > 1000


def test_user_errors_exit_1_with_one_line_naming_the_file(files, capsys):
    d, _ = files
    assert main(["info", str(d / "missing.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing.npz" in err
    bad = d / "bad.json"
    bad.write_text("{not json")
    assert main(["edit", str(d / "talk.npz"), "--edits", str(bad), "-o", str(d / "x.npz")]) == 1
    assert "bad.json" in capsys.readouterr().err
    (d / "badframe.json").write_text(json.dumps({"900": {"chin_C": [0, 1, 0]}}))
    assert main(["edit", str(d / "talk.npz"), "--edits", str(d / "badframe.json"), "-o", str(d / "x.npz")]) == 1
    assert "frame 900" in capsys.readouterr().err
    assert not (d / "x.npz").exists()  # a failed run writes nothing


@pytest.mark.parametrize("style", ["no_such_folder/up.cgp", "a_folder"])
def test_edit_with_an_unwritable_style_writes_no_output(files, tmp_path, capsys, style):
    # attack 10: `cgp edit -o OUT --style STYLE` wrote OUT, then failed on STYLE (a missing folder, a folder):
    # exit 1 with the edited take written anyway, or an existing OUT replaced
    d, _ = files
    (tmp_path / "a_folder").mkdir()
    out = tmp_path / "out.npz"
    argv = ["edit", str(d / "talk.npz"), "--edits", str(d / "edits.json"), "--style", str(tmp_path / style)]
    assert main(argv + ["-o", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and style in err[0] and "--style" in err[0], err
    assert not out.exists()
    out.write_bytes(b"kept")
    assert main(argv + ["-o", str(out)]) == 1
    assert out.read_bytes() == b"kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder", "out.npz"]


def test_outputs_naming_an_input_or_each_other_are_refused(files, tmp_path, capsys):
    # attack 10: `cgp edit take.npz -o take.npz` replaced the take with its edit (a rerun then edited the
    # edit), `-o x.npz --style x.npz` wrote the result and then the style over it (exit 0, no result), and
    # `cgp convert take.csv rig.npz --rig rig.npz` replaced the rig: no command compared its outputs with its
    # inputs (cgp.batch refuses an output that would replace its input)
    d, _ = files
    take = tmp_path / "take.npz"
    take.write_bytes((d / "talk.npz").read_bytes())
    (tmp_path / "link.npz").symlink_to(take)
    before = take.read_bytes()
    edit = ["edit", str(take), "--edits", str(d / "edits.json")]
    for argv, what in ((edit + ["-o", str(take)], "-o is the input"),
                       (edit + ["-o", str(tmp_path / "link.npz")], "-o is the input"),
                       (edit + ["-o", str(tmp_path / "x.npz"), "--style", str(tmp_path / "x.npz")],
                        "name the same file"),
                       (["convert", str(take), str(take)], "the output is the input"),
                       (["convert", str(take), str(tmp_path / "link.npz")], "the output is the input")):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
    assert take.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.npz", "take.npz"]


@pytest.mark.parametrize("text, what", [
    ('{"drags": {"5": {"brow_inner_L": [0, 1, 0]}, "5": {"brow_inner_L": [0, 2, 0]}}}', "key '5' appears twice"),
    ('{"drags": {"5": {"brow_inner_L": [0, 1, 0], "brow_inner_L": [0, 2, 0]}}}',
     "key 'brow_inner_L' appears twice"),
    ('{"drags": {"5": {"brow_inner_L": [0, 1, 0]}, "05": {"brow_inner_L": [0, 2, 0]}}}',
     "frame 5 is given twice ('5' and '05')"),
])
def test_an_edits_json_naming_a_frame_or_marker_twice_is_refused(files, tmp_path, capsys, text, what):
    # attack 10: a frame given twice in an edits .json lost one of its drags silently when the keys were equal
    # (json keeps the last: the frame moved by 2) and added both when they were spelled differently ("5" and
    # "05": moved by 3), exit 0 either way
    d, _ = files
    (tmp_path / "dup.json").write_text(text)
    assert main(["edit", str(d / "talk.npz"), "--edits", str(tmp_path / "dup.json"), "-o",
                 str(tmp_path / "x.npz")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dup.json" in err[0] and what in err[0], err
    assert not (tmp_path / "x.npz").exists()


def test_bad_usage_exits_2(capsys):
    assert main(["edit"]) == 2
    assert main([]) == 2
    assert main(["no-such-command"]) == 2
    assert main(["--help"]) == 0
    assert "examples:" in capsys.readouterr().out


def test_cgp_command_runs_blas_on_one_thread(tmp_path, capsys):
    """The cgp command (and the studio's serve()) limit the BLAS pools of their process to one thread: they only
    compete with libcgp's OpenMP threads. Checked through threadpoolctl; the test process's limits are restored."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    path = tmp_path / "take.npz"
    cgp.sample.sequence(0, 10).save(path)

    def blas_threads():
        return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    with threadpoolctl.threadpool_limits(limits=None):  # restores the current limits on exit
        threadpoolctl.threadpool_limits(limits=2, user_api="blas")
        assert blas_threads() and set(blas_threads()) == {2}
        assert main(["info", str(path)]) == 0
        assert set(blas_threads()) == {1}
    capsys.readouterr()


def test_convert_units(files, capsys, tmp_path):
    """--units writes the take in another unit (the values converted, the unit recorded); an OBJ says its
    unit; an unknown unit is one line and exit 1, nothing written."""
    d, seq = files
    out = tmp_path / "talk_m.npz"
    assert main(["convert", str(d / "talk.npz"), str(out), "--units", "m"]) == 0
    back = cgp.load_sequence(out)
    assert back.units == "m"
    np.testing.assert_allclose(back.markers, seq.markers * 1e-3, rtol=1e-15)
    obj = tmp_path / "rest.obj"
    assert main(["convert", str(d / "talk.npz"), str(obj), "--units", "cm"]) == 0
    text = obj.read_text()
    assert "# units: cm" in text
    v = np.array([[float(t) for t in line.split()[1:4]] for line in text.splitlines() if line.startswith("v ")])
    np.testing.assert_allclose(v, seq.rest_vertices * 0.1, rtol=1e-12)
    capsys.readouterr()
    bad = tmp_path / "bad.npz"
    assert main(["convert", str(d / "talk.npz"), str(bad), "--units", "furlong"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "furlong" in err[0] and "mm" in err[0]
    assert not bad.exists()
