"""`cgp ... --rig RIG`: Live Link Face takes edited, transferred, converted, inspected from the command line;
bad input gives one line naming the file and field, exit 1, and writes nothing."""
import json

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.cli import main
from test_formats_weights import check_glb, live_link_take


def write_take(d, seed):
    """In folder d: the sample face's rig.npz, a 90-frame Live Link take.csv and edits.json (a brow drag on three
    frames); returns (d, rig). Shared with test_cli_rig_ux."""
    rig = cgp.sample.face(seed=0).rig
    rig.save(d / "rig.npz")
    live_link_take(d / "take.csv", np.random.default_rng(seed), F=90)
    (d / "edits.json").write_text(json.dumps(
        {"follow": "region", "drags": {str(f): {"brow_inner_L": [0, 3, 0], "brow_inner_R": [0, 3, 0]}
                                       for f in (10, 45, 80)}}))
    return d, rig


def with_cell(src, dst, line, column, text):
    """dst: the Live Link take src with the cell of `column` on (0-based) `line` set to `text`; returns dst."""
    lines = src.read_text().splitlines()
    cells = lines[line].split(",")
    cells[lines[0].split(",").index(column)] = text
    dst.write_text("\n".join(lines[:line] + [",".join(cells)] + lines[line + 1:]) + "\n")
    return dst


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    return write_take(tmp_path_factory.mktemp("cli_rig"), 3)


def test_edit_and_transfer_write_live_link_csv(take, capsys):
    d, rig = take
    out = d / "edited.csv"
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "--style", str(d / "up.cgp"), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "match no shape" not in err  # the sample rig has all 52 ARKit shapes; pose columns are not shapes
    names, W, fps = fm.read_arkit_csv(out)
    src_names, W0, fps0 = fm.read_arkit_csv(d / "take.csv")
    assert names == src_names and fps == fps0
    j = names.index("BrowInnerUp")
    assert np.median(W[:, j] - W0[:, j]) > 0.02  # brows up, in weights
    a = (d / "take.csv").read_text().splitlines()
    b = out.read_text().splitlines()
    assert [r.split(",")[0] for r in a] == [r.split(",")[0] for r in b]  # the timecode column as recorded
    assert [r.split(",")[-9:] for r in a] == [r.split(",")[-9:] for r in b]  # head and eye pose untouched
    for ext in ("csv", "glb", "npz"):
        o = d / f"sadder.{ext}"
        assert main(["transfer", str(d / "up.cgp"), str(d / "take.csv"), "--rig", str(d / "rig.npz"),
                     "-o", str(o)]) == 0
        assert o.is_file()
    rep = check_glb(d / "sadder.glb")[0]
    assert rep["errors"] == 0 and rep["warnings"] == 0 and rep["three"]["names"] == list(rig.names)
    assert fm.read_weights_npz(d / "sadder.npz")[0] == list(rig.names)


def test_convert_recommend_info(take, capsys):
    d, rig = take
    assert main(["convert", str(d / "take.csv"), str(d / "same.csv"), "--rig", str(d / "rig.npz")]) == 0
    assert (d / "same.csv").read_bytes() == (d / "take.csv").read_bytes()
    assert main(["convert", str(d / "take.csv"), str(d / "take.glb"), "--rig", str(d / "rig.npz")]) == 0
    capsys.readouterr()
    assert main(["recommend", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "-k", "3"]) == 0
    assert len(capsys.readouterr().out.split()) == 3
    assert main(["info", str(d / "take.csv"), "--rig", str(d / "rig.npz")]) == 0
    out = capsys.readouterr().out
    assert "90 frames" in out and "timecode from 14:02:59:50.250" in out
    assert main(["info", str(d / "rig.npz")]) == 0
    assert f"{rig.n_shapes} shapes" in capsys.readouterr().out


def test_bad_input_one_line_exit_1_nothing_written(take, capsys, tmp_path):
    d, rig = take
    out = tmp_path / "out.csv"
    # a weight track without --rig: the command-line option is named, not a Python keyword
    assert main(["edit", str(d / "take.csv"), "--edits", str(d / "edits.json"), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "--rig" in err and "take.csv" in err and "\n" not in err
    # a malformed timecode: file, line and field named
    lines = (d / "take.csv").read_text().splitlines()
    bad = tmp_path / "bad_tc.csv"
    bad.write_text("\n".join(lines[:5] + ["xx" + lines[5][2:]] + lines[6:]) + "\n")
    assert main(["edit", str(bad), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "bad_tc.csv" in err and "line 6" in err and "Timecode" in err and "\n" not in err
    # a rig whose layout disagrees with the style
    other = cgp.Rig(rig.neutral, rig.faces, rig.names, rig.deltas, marker_vertices=rig.marker_vertices[:40],
                    layout=cgp.MarkerLayout(list(rig.layout.names[:40])))
    other.save(tmp_path / "small_rig.npz")
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "--style", str(tmp_path / "s.cgp"), "-o", str(tmp_path / "e.csv")]) == 0
    assert main(["transfer", str(tmp_path / "s.cgp"), str(d / "take.csv"), "--rig", str(tmp_path / "small_rig.npz"),
                 "-o", str(out)]) == 1
    assert "layout" in capsys.readouterr().err
    # a damaged rig file
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not really")
    assert main(["info", str(d / "take.csv"), "--rig", str(tmp_path / "broken.npz")]) == 1
    assert "broken.npz" in capsys.readouterr().err
    # --rig on a marker sequence
    cgp.sample.sequence(0, 20).save(tmp_path / "markers.npz")
    assert main(["recommend", str(tmp_path / "markers.npz"), "--rig", str(d / "rig.npz")]) == 1
    assert "marker sequence" in capsys.readouterr().err
    assert not out.exists()


def test_clip_option(take, tmp_path):
    d, rig = take
    with_cell(d / "take.csv", tmp_path / "over.csv", 3, "JawOpen", "1.30000000")
    k = rig.names.index("jawOpen")
    for flag, want in (([], 1.3), (["--clip"], 1.0)):
        assert main(["convert", str(tmp_path / "over.csv"), str(tmp_path / "w.npz"), "--rig", str(d / "rig.npz")]
                    + flag) == 0
        assert fm.read_weights_npz(tmp_path / "w.npz")[1][2, k] == pytest.approx(want)


def test_studio_needs_the_rig_for_a_take(take, capsys):
    d, _ = take
    assert main(["studio", str(d / "take.csv")]) == 1
    assert "--rig" in capsys.readouterr().err
    seq = __import__("cgp.studio", fromlist=["sequence_factory"]).sequence_factory(
        str(d / "take.csv"), rig=cgp.load_rig(d / "rig.npz"))()
    assert seq.rig is not None and seq.take is not None


def test_unmatched_channels_reported_once(take, capsys, tmp_path):
    d, _ = take
    lines = ["Timecode,BlendShapeCount,JawOpen,FooShape,HeadYaw"]
    for i, tc in enumerate(__import__("test_formats_rig").timecodes(40, 30)):
        lines.append(f"{tc},3,{0.01 * i:.8f},0.50000000,0.10000000")
    (tmp_path / "odd.csv").write_text("\n".join(lines) + "\n")
    assert main(["info", str(tmp_path / "odd.csv"), "--rig", str(d / "rig.npz")]) == 0
    err = capsys.readouterr().err
    assert err.count("match no shape") == 1 and "FooShape" in err and "HeadYaw" not in err
    assert main(["convert", str(tmp_path / "odd.csv"), str(tmp_path / "odd_out.csv"), "--rig", str(d / "rig.npz")]) == 0
    assert (tmp_path / "odd_out.csv").read_bytes() == (tmp_path / "odd.csv").read_bytes()


def test_malformed_live_link_csv_one_line_exit_1_nothing_written(take, capsys, tmp_path):
    """Attack pass 6: each command with --rig on a crafted Live Link CSV. Before: old-Mac CR line endings were
    read as 90 frames by the parser but as no row by the writer-back (`info` raised IndexError, `edit` failed
    on a shape mismatch), mixed endings or a U+2028 inside a row likewise disagreed, and "0_5" was read as the
    weight 5 (Python's float accepts digit underscores); a row's BlendShapeCount was never compared with the
    columns. Now CR-only files work (and are written back with CR),
    the others give one line naming the file (and line / column), exit 1, no output file."""
    import re
    d, rig = take
    text = (d / "take.csv").read_text()
    lines = text.splitlines()
    cells = lines[4].split(",")
    cases = {
        "mixed.csv": ("\r\n".join(lines[:10]) + "\n" + "\n".join(lines[10:]) + "\n", "line endings"),
        "sep.csv": ("\n".join(lines[:4] + [lines[4] + "\u2028" + lines[5]] + lines[6:]) + "\n", "line endings|fields"),
        "underscore.csv": ("\n".join(lines[:4] + [",".join(cells[:7] + ["0_5"] + cells[8:])] + lines[5:]) + "\n",
                           r"line 5, column 8 .*'0_5' is not a number"),
        "count.csv": ("\n".join(lines[:4] + [",".join(cells[:1] + ["52"] + cells[2:])] + lines[5:]) + "\n",
                      r"line 5, column 2 \(BlendShapeCount\): 52 blend shapes, but the header has \d+ value columns"),
    }
    out = tmp_path / "out.csv"
    for name, (body, msg) in cases.items():
        p = tmp_path / name
        p.write_bytes(body.encode())
        for cmd in (["edit", str(p), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"), "-o", str(out)],
                    ["convert", str(p), str(tmp_path / "out.glb"), "--rig", str(d / "rig.npz")],
                    ["info", str(p), "--rig", str(d / "rig.npz")],
                    ["recommend", str(p), "--rig", str(d / "rig.npz"), "-k", "2"]):
            assert main(cmd) == 1, (name, cmd[0])
            err = capsys.readouterr().err.strip()
            assert "\n" not in err and name in err and re.search(msg, err), (name, cmd[0], err)
            assert not out.exists() and not (tmp_path / "out.glb").exists()
    cr = tmp_path / "cr.csv"
    cr.write_bytes(text.replace("\n", "\r").encode())
    assert main(["info", str(cr), "--rig", str(d / "rig.npz")]) == 0
    assert "90 frames" in capsys.readouterr().out
    assert main(["edit", str(cr), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"), "-o", str(out)]) == 0
    b = out.read_bytes()
    assert b"\n" not in b and b.count(b"\r") == 91
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "-o", str(tmp_path / "lf.csv")]) == 0
    assert b.replace(b"\r", b"\n") == (tmp_path / "lf.csv").read_bytes()  # the same edit, CR kept


def test_frames_mesh_on_a_weights_output_is_ignored(take, tmp_path):
    """--frames-mesh is about meshes: a rig take's .npz output is its weight track with or without it (the
    CLI's writer is Result.save's, which refuses the flag for weights when asked in Python)."""
    d, rig = take
    out = tmp_path / "w.npz"
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "edits.json"),
                 "-o", str(out), "--frames-mesh"]) == 0
    names, W, fps = fm.read_weights_npz(out)
    assert names == list(rig.names) and W.shape == (90, rig.n_shapes) and fps == 60


def test_output_naming_the_rig_or_the_take_is_refused(take, capsys):
    # attack 10: `cgp convert take.csv rig.npz --rig rig.npz` replaced the rig by the take's weights, and
    # `-o take.csv` the take by itself converted: outputs were never compared with the inputs
    d, _ = take
    before = {n: (d / n).read_bytes() for n in ("rig.npz", "take.csv")}
    for out, what in (("rig.npz", "is the --rig file"), ("take.csv", "is the input file")):
        assert main(["convert", str(d / "take.csv"), str(d / out), "--rig", str(d / "rig.npz")]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0], err
    assert {n: (d / n).read_bytes() for n in before} == before


@pytest.mark.parametrize("value", ["1e300", "-1e308"])
def test_huge_finite_weight_refused_naming_the_file_and_shape(take, capsys, value):
    # attack 10: a Live Link cell of 1e300 (finite, so the CSV reader took it) was refused as
    # "markers[4, 33, 1] = -7.6e+298 is too large" (or "... is not finite"): an array the user never gave,
    # neither the file nor the weight; cgp.load_sequence raised the same
    d, rig = take
    bad = with_cell(d / "take.csv", d / "huge.csv", 5, "JawOpen", value)
    with pytest.raises(cgp.errors.FileFormatError, match=r"huge.csv: frame 4: weight jawOpen = .* too large"):
        cgp.load_sequence(bad, rig=rig)
    assert main(["convert", str(bad), str(d / "huge_out.npz"), "--rig", str(d / "rig.npz")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "huge.csv: frame 4: weight jawOpen" in err[0], err
    assert not (d / "huge_out.npz").exists()


def test_a_weights_frame_given_by_row_and_by_timecode_is_refused(take, capsys):
    # attack 10: {"weights": {"5": ..., "<row 5's Timecode>": ...}} edited frame 5 twice, the second silently
    # replacing the first
    d, _ = take
    code = (d / "take.csv").read_text().splitlines()[6].split(",")[0]
    (d / "twice.json").write_text(json.dumps({"weights": {"5": {"BrowInnerUp": 0.5}, code: {"BrowInnerUp": 0.7}}}))
    assert main(["edit", str(d / "take.csv"), "--rig", str(d / "rig.npz"), "--edits", str(d / "twice.json"),
                 "-o", str(d / "twice.csv")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"weights: frame 5 is given twice ('5' and '{code}')" in err[0], err
    assert not (d / "twice.csv").exists()
