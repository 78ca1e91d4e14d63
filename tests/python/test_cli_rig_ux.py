"""A new user's pass over the rig-weight command line (issue 15's users): a pipeline TD with Live Link Face
takes who never writes Python. Each test is a friction point found by running the commands as the README says,
fixed: what the TD sees (one line naming the file and field, exit 1, nothing written; or the answer)."""
import json

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.cli import main
from cgp.demo import run_demo
from test_cli_rig import with_cell, write_take


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    return write_take(tmp_path_factory.mktemp("cli_rig_ux"), 5)


def one_line(capsys):
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err, err
    return err


def test_info_describes_a_take_without_a_rig(take, capsys):
    """`cgp info take.csv` is what a TD runs first: it described nothing ("pass --rig") before."""
    d, _ = take
    assert main(["info", str(d / "take.csv")]) == 0
    out = capsys.readouterr().out
    assert "Live Link Face CSV, 90 frames at 60 fps" in out and "52 shape channels + 9 head/eye pose" in out
    names, W, _ = fm.read_arkit_csv(d / "take.csv")
    rows = (d / "take.csv").read_text().splitlines()
    assert f"timecode: {rows[1].split(',')[0]} to {rows[-1].split(',')[0]}" in out
    assert "EyeBlinkLeft" in out and "HeadYaw" not in out.split("channels:")[1]
    assert "--rig" in out
    # weights outside [0, 1] are counted (they are kept unless --clip)
    lines = (d / "take.csv").read_text().splitlines()
    cells = lines[4].split(",")
    cells[5] = "1.25000000"
    over = d / "over.csv"
    over.write_text("\n".join(lines[:4] + [",".join(cells)] + lines[5:]) + "\n")
    assert main(["info", str(over)]) == 0
    assert "1 values outside [0, 1]" in capsys.readouterr().out


def test_rig_without_markers_is_named(take, capsys, tmp_path):
    """A rig saved without markers gave "rig.sequence needs a rig with a layout and marker_vertices": Python,
    and no file named."""
    d, rig = take
    cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas).save(tmp_path / "bare.npz")
    out = tmp_path / "out.csv"
    for cmd in (["info", str(d / "take.csv")], ["edit", str(d / "take.csv"), "--edits", str(d / "edits.json"),
                                                 "-o", str(out)]):
        assert main(cmd + ["--rig", str(tmp_path / "bare.npz")]) == 1
        err = one_line(capsys)
        assert "bare.npz" in err and "marker_vertices" in err and "rig.sequence" not in err
    assert not out.exists()


def test_transfer_layout_mismatch_names_style_take_and_rig(take, capsys, tmp_path):
    d, rig = take
    keep = np.arange(80)
    small = cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas, marker_vertices=rig.marker_vertices[keep],
                    layout=cgp.MarkerLayout([rig.layout.names[i] for i in keep],
                                            [rig.layout.regions[i] for i in keep]))
    small.save(tmp_path / "rig80.npz")
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "--style", str(tmp_path / "up.cgp"), "-o", str(tmp_path / "e.csv"), "-q"]) == 0
    out = tmp_path / "out.csv"
    assert main(["transfer", str(tmp_path / "up.cgp"), str(d / "take.csv"), "--rig", str(tmp_path / "rig80.npz"),
                 "-o", str(out)]) == 1
    err = one_line(capsys)
    assert all(s in err for s in ("up.cgp", "take.csv", "rig80.npz", "90", "80")), err
    assert not out.exists()


def test_timecodes_without_a_rate_ask_for_fps(take, capsys, tmp_path):
    """A take whose rows share one timecode (a frozen timecode source) said "pass fps=", a Python keyword;
    the command line now names the field and has --fps."""
    d, rig = take
    lines = (d / "take.csv").read_text().splitlines()
    tc = lines[1].split(",")[0]
    frozen = tmp_path / "frozen.csv"
    frozen.write_text("\n".join([lines[0]] + [tc + "," + ln.split(",", 1)[1] for ln in lines[1:]]) + "\n")
    out = tmp_path / "out.csv"
    edit = ["edit", str(frozen), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"), "-o", str(out), "-q"]
    assert main(edit) == 1
    err = one_line(capsys)
    assert "frozen.csv" in err and "Timecode" in err and "--fps" in err and "fps=" not in err
    assert not out.exists()
    assert main(edit + ["--fps", "60"]) == 0
    assert [ln.split(",")[0] for ln in out.read_text().splitlines()] == \
        [ln.split(",")[0] for ln in frozen.read_text().splitlines()]  # the timecode column as recorded
    assert main(edit + ["--fps", "0"]) == 1 and "--fps" in one_line(capsys)
    assert main(["info", str(d / "edits.json"), "--fps", "30"]) == 1  # not a weight track
    capsys.readouterr()


def test_input_units_cannot_relabel_the_rig(take, capsys, tmp_path):
    """--input-units cm on a take read through a mm rig relabelled its (mm) markers as cm, unscaled: 10x off in
    every marker output. A weight track has no unit; the rig's decides."""
    d, rig = take
    out = tmp_path / "m.npz"
    assert main(["convert", str(d / "take.csv"), str(out), "--rig", str(d / "rig.npz"), "--input-units", "cm"]) == 1
    err = one_line(capsys)
    assert "take.csv" in err and "rig.npz" in err and "mm" in err and "cm" in err
    assert not out.exists()
    assert main(["info", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--input-units", "mm"]) == 0
    capsys.readouterr()


def test_demo_folder_runs_the_readme_rig_commands(tmp_path, capsys):
    """The README's `cgp edit take.csv --rig rig.npz --edits take.edits.npz -o edited.csv`: a TD had no rig,
    take or edits file to run it on; the demo writes all three (and prints the commands)."""
    summary = run_demo(tmp_path / "demo", frames=120, quiet=True, render=False)
    f = summary.files
    assert {f["sample rig"].name, f["input take (Live Link CSV)"].name, f["key-frame edits"].name} == \
        {"rig.npz", "take.csv", "take.edits.npz"}
    assert f"--rig {f['sample rig']}" in summary.text()
    rig = cgp.load_rig(f["sample rig"])
    assert rig.names == cgp.sample.SHAPES
    take = cgp.load_sequence(f["input take (Live Link CSV)"], rig=rig)
    np.testing.assert_allclose(take.markers, cgp.sample.sequence(0, 120).markers, atol=1e-5 * np.ptp(take.markers))
    out = tmp_path / "edited.csv"
    assert main(["edit", str(f["input take (Live Link CSV)"]), "--rig", str(f["sample rig"]),
                 "--edits", str(f["key-frame edits"]), "-o", str(out), "-q"]) == 0
    W = cgp.load_sequence(out, rig=rig).weights
    assert np.abs(W - take.weights).max() > 0.05  # the demo's four key-frame edits reached the weights


def test_edits_json_in_weights(take, capsys, tmp_path):
    """A TD edits weights, not marker offsets in mm: {"weights": {frame: {shape: weight}}} in the edits .json
    (Live Link or rig spelling); each key frame's result is those weights, the rest follow the learnt style."""
    d, rig = take
    k = rig.names.index("browInnerUp")
    (tmp_path / "w.json").write_text(json.dumps(
        {"weights": {str(f): {"BrowInnerUp": 0.7, "mouthFrown_L": 0.3} for f in (10, 45, 80)}}))
    out = tmp_path / "edited.csv"
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(tmp_path / "w.json"),
                 "-o", str(out), "-q"]) == 0
    before = cgp.load_sequence(d / "take.csv", rig=rig).weights
    after = cgp.load_sequence(out, rig=rig).weights
    for f in (10, 45, 80):
        assert after[f, k] == pytest.approx(0.7, abs=0.02)
        assert after[f, rig.names.index("mouthFrown_L")] == pytest.approx(0.3, abs=0.02)
    others = np.setdiff1d(np.arange(len(before)), [10, 45, 80])
    assert np.median(after[others, k] - before[others, k]) > 0.2  # the style reached the other frames
    # the session's edits are the rig's markers at those weights (what the Blender add-on records)
    w = before[45].copy()
    w[k] = 0.7
    w[rig.names.index("mouthFrown_L")] = 0.3
    session = cgp.EditSession(cgp.load_sequence(d / "take.csv", rig=rig))
    from cgp.cli import _apply_edits_file
    _apply_edits_file(session, tmp_path / "w.json")
    np.testing.assert_array_equal(session.edits[45], rig.markers(w))
    # bad weights: one line naming the file, frame and shape; nothing written
    for bad, words in (({"10": {"BrowInnerUpp": 0.5}}, ("BrowInnerUpp", "matches no shape")),
                       ({"10": {"JawOpen": 1.5}}, ("JawOpen", "outside", "[0, 1]")),
                       ({"10": {"JawOpen": "x"}}, ("JawOpen", "not a finite number")),
                       ({"999": {"JawOpen": 0.5}}, ("999", "outside the take"))):
        (tmp_path / "bad.json").write_text(json.dumps({"weights": bad}))
        o = tmp_path / "bad_out.csv"
        assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(tmp_path / "bad.json"),
                     "-o", str(o), "-q"]) == 1
        err = one_line(capsys)
        assert "bad.json" in err and all(w in err for w in words), err
        assert not o.exists()
    # weights on a marker take: --rig is named
    cgp.sample.sequence(0, 20).save(tmp_path / "markers.npz")
    assert main(["edit", str(tmp_path / "markers.npz"), "--edits", str(tmp_path / "w.json"), "-o",
                 str(tmp_path / "m.npz"), "-q"]) == 1
    assert "--rig" in one_line(capsys)


def test_info_lists_the_marker_names_drags_use(take, capsys):
    d, rig = take
    assert main(["info", str(d / "take.csv"), "--rig", str(d / "rig.npz")]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("markers:"))
    assert all(n in line for n in rig.layout.names) and "forehead: brow_inner_L" in line
    assert "lengths in mm" in out


def test_timecodes_out_of_order_are_refused(take, capsys, tmp_path):
    """Two rows swapped (a bad merge of two takes) were read in file order, rc 0: the animation jumped back.
    Now one line naming the file, line and field; a take crossing midnight still reads."""
    d, rig = take
    lines = (d / "take.csv").read_text().splitlines()
    swapped = lines[:20] + [lines[21], lines[20]] + lines[22:]
    (tmp_path / "swapped.csv").write_text("\n".join(swapped) + "\n")
    out = tmp_path / "out.csv"
    assert main(["convert", str(tmp_path / "swapped.csv"), str(out), "--rig", str(d / "rig.npz")]) == 1
    err = one_line(capsys)
    assert "swapped.csv" in err and "line 22" in err and "Timecode" in err and "out of order" in err
    assert not out.exists()
    # midnight: 23:59:59:30 .. 00:00:00:xx at 60 fps
    codes = [f"23:59:59:{f:02d}.000" for f in range(30, 60)] + [f"00:00:00:{f:02d}.000" for f in range(60)]
    body = [c + "," + ln.split(",", 1)[1] for c, ln in zip(codes, lines[1:])]
    (tmp_path / "midnight.csv").write_text("\n".join([lines[0]] + body) + "\n")
    names, W, fps = fm.read_arkit_csv(tmp_path / "midnight.csv")
    assert len(W) == 90 and fps == 60  # midnight is the take's only second boundary: it tells the rate


def test_weights_outside_the_bounds_are_noted(take, capsys, tmp_path):
    """Kept unless --clip (the issue), but no longer silently: one note naming the file, frame and shape."""
    d, rig = take
    with_cell(d / "take.csv", tmp_path / "over.csv", 8, "JawOpen", "1.40000000")
    assert main(["info", str(tmp_path / "over.csv"), "--rig", str(d / "rig.npz")]) == 0
    err = capsys.readouterr().err
    assert err.count("outside [0, 1]") == 1 and "over.csv" in err and "frame 7, jawOpen = 1.4" in err
    assert main(["info", str(tmp_path / "over.csv"), "--rig", str(d / "rig.npz"), "--clip"]) == 0
    assert "outside" not in capsys.readouterr().err
    assert main(["info", str(d / "take.csv"), "--rig", str(d / "rig.npz")]) == 0
    assert "outside" not in capsys.readouterr().err


def test_edits_by_timecode(take, capsys, tmp_path):
    """A TD finds the frame to fix by its timecode (Sequencer, the app); the edits .json may name it so."""
    d, rig = take
    rows = (d / "take.csv").read_text().splitlines()[1:]
    tc = rows[45].split(",")[0]
    by_tc, by_row = tmp_path / "tc.json", tmp_path / "row.json"
    by_tc.write_text(json.dumps({"weights": {tc: {"JawOpen": 0.6}}, "drags": {tc: {"brow_inner_L": [0, 1, 0]}}}))
    by_row.write_text(json.dumps({"weights": {"45": {"JawOpen": 0.6}}, "drags": {"45": {"brow_inner_L": [0, 1, 0]}}}))
    from cgp.cli import _apply_edits_file
    a, b = (cgp.EditSession(cgp.load_sequence(d / "take.csv", rig=rig)) for _ in range(2))
    _apply_edits_file(a, by_tc)
    _apply_edits_file(b, by_row)
    assert a.edited_frames == b.edited_frames == [45]
    np.testing.assert_array_equal(a.edits[45], b.edits[45])
    (tmp_path / "bad.json").write_text(json.dumps({"weights": {"23:00:00:00.000": {"JawOpen": 0.6}}}))
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(tmp_path / "bad.json"),
                 "-o", str(tmp_path / "o.csv"), "-q"]) == 1
    err = one_line(capsys)
    assert "bad.json" in err and "23:00:00:00.000" in err and "no Timecode" in err and rows[0].split(",")[0] in err
