"""Issue 21: hostile files. Each test builds the failing input of the attack pass and checks that it is
refused with one cgp error naming the file (or read correctly), never a crash, a hang or silent wrong data."""
import json
import os
import stat
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import FileError, FileFormatError, InvalidArgumentError

pygltflib = pytest.importorskip("pygltflib")

_FLOAT, _UINT = 5126, 5125


# ------------------------------------------------------------------ .glb (items 1 and 9)

def tiny_glb(path, positions, faces, stride=None, acc_offset=0, view_offset=0, weights=None, targets=()):
    """A one-primitive .glb written with pygltflib alone (not cgp's writer): positions (n, 3) float32 laid out
    with `stride` bytes per vertex (None: tight) after `acc_offset` padding bytes; optional morph targets and
    a weights animation (weights (T, K), key times 0, 1, ...)."""
    g = pygltflib
    P = np.asarray(positions, np.float32)
    n = len(P)
    st = stride or 12
    pos = bytearray(acc_offset + st * (n - 1) + 12)
    for i in range(n):
        pos[acc_offset + i * st: acc_offset + i * st + 12] = P[i].tobytes()
    blob = bytearray(view_offset)
    views, accs = [], []

    def add(data, acc_kwargs, byteStride=None):
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), byteStride=byteStride))
        blob.extend(data)
        accs.append(g.Accessor(bufferView=len(views) - 1, **acc_kwargs))
        return len(accs) - 1

    i_pos = add(bytes(pos), dict(byteOffset=acc_offset, componentType=_FLOAT, count=n, type="VEC3"), stride)
    i_idx = add(np.asarray(faces, np.uint32).tobytes(), dict(componentType=_UINT, count=int(np.size(faces)),
                                                             type="SCALAR"))
    i_tg = [add(np.asarray(t, np.float32).tobytes(), dict(componentType=_FLOAT, count=n, type="VEC3"))
            for t in targets]
    anims = []
    if weights is not None:
        W = np.asarray(weights, np.float32)
        i_t = add(np.arange(len(W), dtype=np.float32).tobytes(), dict(componentType=_FLOAT, count=len(W),
                                                                       type="SCALAR"))
        i_w = add(W.tobytes(), dict(componentType=_FLOAT, count=W.size, type="SCALAR"))
        anims = [g.Animation(samplers=[g.AnimationSampler(input=i_t, output=i_w)],
                             channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(
                                 node=0, path="weights"))])]
    prim = g.Primitive(attributes=g.Attributes(POSITION=i_pos), indices=i_idx,
                       targets=[{"POSITION": i} for i in i_tg] or None)
    gltf = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0)],
                   meshes=[g.Mesh(primitives=[prim])], accessors=accs, bufferViews=views,
                   buffers=[g.Buffer(byteLength=len(blob))], animations=anims)
    gltf.set_binary_blob(bytes(blob))
    assert gltf.save_binary(str(path))
    return path


TRI = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.1, 0.2, 0.3]])
FACES = np.array([[0, 1, 2], [1, 2, 3]])


def mutate(src, dst, fn):
    """A copy of the .glb `src` whose JSON chunk (a dict) is changed by fn(doc), the binary chunk kept byte for
    byte (the GLB container re-assembled here, not by a glTF library that might "fix" the change)."""
    import struct
    data = src.read_bytes()
    jlen, _ = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20:20 + jlen])
    rest = data[20 + jlen:]
    fn(doc)
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    dst.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return dst


def test_glb_strided_and_offset_positions_read_exactly(tmp_path):
    for stride, off in ((16, 0), (20, 4), (252, 8), (None, 12)):
        p = tiny_glb(tmp_path / "s.glb", TRI, FACES, stride=stride, acc_offset=off)
        V, F, times = fm.load_glb(p)
        np.testing.assert_array_equal(V[0], TRI.astype(np.float32))
        np.testing.assert_array_equal(F, FACES)


@pytest.mark.parametrize("stride", [-100000, -12, 0, 2, 6, 8, 13, 256])
def test_glb_bad_byte_stride_refused(tmp_path, stride):
    # 0 and 8 are below the element size (12), 2 below the minimum 4, 6 and 13 not multiples of 4
    src = tiny_glb(tmp_path / "ok.glb", TRI, FACES, stride=16)

    def bad(doc):
        doc["bufferViews"][0]["byteStride"] = stride
    p = mutate(src, tmp_path / "bad.glb", bad)
    with pytest.raises(FileFormatError, match=r"bad\.glb.*byteStride"):
        fm.load_glb(p)


def test_glb_huge_negative_stride_does_not_crash_the_process(tmp_path):
    """The attack pass's SIGSEGV (as_strided with a stride of -100000), in a child so a crash is a failure."""
    src = tiny_glb(tmp_path / "ok.glb", TRI, FACES, stride=16)
    p = mutate(src, tmp_path / "bad.glb", lambda d: d["bufferViews"][0].update(byteStride=-100000))
    code = (f"import cgp.formats as fm\nfrom cgp.errors import FileFormatError\ntry:\n    fm.load_glb({str(p)!r})\n"
            "except FileFormatError as e:\n    print('refused:', e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "refused:" in r.stdout and "byteStride" in r.stdout


@pytest.mark.parametrize("field,value,match", [
    ("acc_offset", -1000, "byteOffset"),
    ("acc_offset", 2, "multiple of the component size"),
    ("acc_offset", 64, "runs past its"),
    ("view_offset", -1, "byteOffset"),
    ("view_length", 10 ** 9, "runs past the"),
    ("count", 0, "count"),
    ("count", -3, "count"),
    ("count", 100, "runs past its"),
    ("count", None, "count = None"),
    ("count", [1], "not a readable .glb"),
    ("bufferView", 7, "bufferView index 7"),
    ("buffer", 1, "buffer 1"),
])
def test_glb_bad_offsets_and_counts_refused(tmp_path, field, value, match):
    src = tiny_glb(tmp_path / "ok.glb", TRI, FACES)

    def bad(doc):
        acc, view = doc["accessors"][0], doc["bufferViews"][0]
        key = {"acc_offset": "byteOffset", "view_offset": "byteOffset", "view_length": "byteLength"}.get(field, field)
        (view if field in ("view_offset", "view_length", "buffer") else acc)[key] = value
    p = mutate(src, tmp_path / "bad.glb", bad)
    with pytest.raises(FileFormatError, match=match):
        fm.load_glb(p)


def test_glb_face_index_beyond_vertices_refused(tmp_path):
    p = tiny_glb(tmp_path / "f.glb", TRI, np.array([[0, 1, 2], [1, 2, 4]]))
    with pytest.raises(FileFormatError, match="index 5 = 4 refers to a vertex outside the 4 positions"):
        fm.load_glb(p)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_glb_nonfinite_position_refused(tmp_path, value):
    P = TRI.copy()
    P[2, 1] = value
    p = tiny_glb(tmp_path / "n.glb", P, FACES)
    with pytest.raises(FileFormatError, match="element 2 holds NaN or Inf"):
        fm.load_glb(p)


def test_glb_animation_read_and_sampler_out_of_range(tmp_path):
    target = np.full((4, 3), 0.5)
    W = np.array([[0.0], [1.0], [0.25]])
    p = tiny_glb(tmp_path / "a.glb", TRI, FACES, targets=[target], weights=W)
    V, _, times = fm.load_glb(p)
    np.testing.assert_allclose(V, TRI[None].astype(np.float32) + W[:, :, None] * 0.5, atol=1e-7)
    np.testing.assert_array_equal(times, [0, 1, 2])
    bad = mutate(p, tmp_path / "bad.glb", lambda d: d["animations"][0]["channels"][0].update(sampler=5))
    with pytest.raises(FileFormatError, match="sampler index 5 is outside the file's 1"):
        fm.load_glb(bad)


def test_glb_written_by_cgp_still_round_trips_through_the_checks(tmp_path, rng):
    V = rng.normal(size=(5, 12, 3))
    faces = rng.integers(0, 12, size=(8, 3))
    fm.save_glb(tmp_path / "r.glb", V, faces)
    V2, F2, _ = fm.load_glb(tmp_path / "r.glb")
    np.testing.assert_allclose(V2, V, atol=1e-5 * np.abs(V).max())
    np.testing.assert_array_equal(F2, faces)


# ------------------------------------------------------------------ NUL bytes in paths (item 7)

def _seq(rng, F=6, units="mm"):
    return cgp.Sequence(rng.normal(size=(F, 90, 3)) * 40 + 100, cgp.MarkerLayout.default(), 30.0, units=units)


def test_nul_byte_in_paths_refused_before_any_write(tmp_path, rng):
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    s = cgp.EditSession(cgp.sample.sequence(seed=0, frames=60))
    s.drag(10, {"brow_inner_L": (0, 3, 0)})
    s.drag(40, {"brow_inner_R": (0, 2, 0)})
    style = s.learn(max_iter=20, ard=False)
    bad = str(victim) + "\0.cgp"
    with pytest.raises(ValueError, match="NUL"):
        style.save(bad)
    with pytest.raises(ValueError, match="NUL"):
        style.region_model.save(str(victim) + "\0.cgpr")
    with pytest.raises(ValueError, match="NUL"):
        cgp.StyleModel.load(bad)
    with pytest.raises(ValueError, match="NUL"):
        cgp.RegionModel.load(bad)
    seq = _seq(rng)
    for ext in (".npz", ".csv", ".c3d"):
        with pytest.raises(ValueError, match="NUL"):
            seq.save(str(victim) + "\0" + ext)
        with pytest.raises(ValueError, match="NUL"):
            cgp.load_sequence(str(victim) + "\0" + ext)
    assert victim.read_bytes() == b"precious"
    # the bindings refuse it too, for callers that reach them directly
    with pytest.raises(ValueError, match="NUL"):
        style._c_style().save(bad)
    with pytest.raises(ValueError, match="NUL"):
        cgp._cgp.Style.load(bad)
    assert victim.read_bytes() == b"precious"


# ------------------------------------------------------------------ irregular files and sizes (item 8)

def _runs_within(code, seconds=20):
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                       timeout=seconds)
    return r


@pytest.mark.parametrize("ext", [".npz", ".csv", ".cgp", ".edits.npz", ".c3d", ".glb", ".obj", ".json"])
def test_fifo_refused_without_blocking(tmp_path, ext):
    fifo = tmp_path / ("pipe" + ext)
    os.mkfifo(fifo)
    loader = {".npz": "cgp.load_sequence(p)", ".csv": "cgp.load_sequence(p)", ".cgp": "cgp.StyleModel.load(p)",
              ".edits.npz": "cgp.formats.load_edits(p)", ".c3d": "cgp.load_sequence(p)",
              ".glb": "cgp.formats.load_glb(p)", ".obj": "cgp.read_obj(p)",
              ".json": "cgp.formats.with_layout(cgp.sample.sequence(seed=0, frames=5), p)"}[ext]
    r = _runs_within(f"""
        import cgp, cgp.formats
        p = {str(fifo)!r}
        try:
            {loader}
        except cgp.errors.FileError as e:
            print("refused:", e)
        """)
    assert r.returncode == 0, r.stderr
    assert "not a regular file (a FIFO)" in r.stdout


def test_symlink_to_dev_zero_refused_before_reading(tmp_path):
    link = tmp_path / "zero.npz"
    link.symlink_to("/dev/zero")
    for load in (cgp.load_sequence, fm.load_edits, cgp.StyleModel.load):
        with pytest.raises(FileError, match="not a regular file \\(a device\\)"):
            load(link)
    r = subprocess.run([sys.executable, "-m", "cgp.cli", "info", str(link)], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "not a regular file" in r.stderr


def test_folder_refused(tmp_path):
    d = tmp_path / "dir.npz"
    d.mkdir()
    with pytest.raises(FileError, match="a folder"):
        cgp.load_sequence(d)


def _bomb(path, nbytes, declared_shape=None):
    """A deflated .npz whose one member inflates to `nbytes` of zeros (or declares `declared_shape`)."""
    import io
    shape = declared_shape or (nbytes // 8,)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("markers.npy", "w", force_zip64=True) as m:
            m.write(header.getvalue())
            chunk = bytes(1 << 20)
            left = nbytes
            while left > 0:
                m.write(chunk[:min(left, len(chunk))])
                left -= len(chunk)
    return path


def test_npz_member_decompressed_size_capped(tmp_path, monkeypatch):
    p = _bomb(tmp_path / "bomb.npz", 64 << 20)  # 64 MiB of zeros in ~64 KB
    assert p.stat().st_size < 200_000
    with pytest.raises(FileFormatError, match="inflates to .* more than the 1048576-byte cap"):
        fm.load_npz(p, max_member_bytes=1 << 20)
    monkeypatch.setenv("CGP_NPZ_MAX_MEMBER_BYTES", str(1 << 20))
    for load in (cgp.load_sequence, fm.load_edits):
        with pytest.raises(FileFormatError, match="1048576-byte cap"):
            load(p)
    monkeypatch.setenv("CGP_NPZ_MAX_MEMBER_BYTES", "lots")
    with pytest.raises(InvalidArgumentError, match="CGP_NPZ_MAX_MEMBER_BYTES"):
        cgp.load_sequence(p)
    monkeypatch.delenv("CGP_NPZ_MAX_MEMBER_BYTES")
    # under the default cap (1 GiB) the member inflates and the file is refused for what it is
    with pytest.raises(FileFormatError, match="field 'format' is missing"):
        cgp.load_sequence(p)
    assert fm._io.NPZ_MAX_MEMBER_BYTES == 1 << 30


def test_npz_declared_shape_checked_against_member_size(tmp_path):
    """An .npy header promising 2**40 floats in a 1 KB member: refused before numpy allocates 8 TB."""
    p = _bomb(tmp_path / "liar.npz", 1024, declared_shape=(1 << 40,))
    with pytest.raises(FileFormatError, match=r"declares an array \(1099511627776,\) of float64"):
        cgp.load_sequence(p)


def test_npz_stored_member_declaring_more_than_it_stores(tmp_path, rng):
    seq = _seq(rng)
    seq.save(tmp_path / "ok.npz")
    data = bytearray((tmp_path / "ok.npz").read_bytes())
    # the central directory's uncompressed size of the first member (offset 24 of its 46-byte record)
    cd = data.rfind(b"PK\x01\x02", 0, data.rfind(b"PK\x05\x06"))
    first = data.find(b"PK\x01\x02")
    data[first + 24:first + 28] = (10 ** 9).to_bytes(4, "little")
    (tmp_path / "lie.npz").write_bytes(bytes(data))
    assert cd > 0
    with pytest.raises(FileFormatError, match="declares 1000000000 bytes but stores"):
        cgp.load_sequence(tmp_path / "lie.npz")


# ------------------------------------------------------------------ one-line errors (item 9)

def _crc_damaged(src, dst, member):
    """A copy of the npz `src` with one data byte of `member` flipped (its CRC no longer matches)."""
    data = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = z.getinfo(member)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size - 1] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


def test_edits_file_with_bad_crc_is_a_format_error(tmp_path, rng):
    seq = _seq(rng)
    fm.save_edits(tmp_path / "e.edits.npz", {2: seq.markers[2] + 1.0}, seq.layout)
    bad = _crc_damaged(tmp_path / "e.edits.npz", tmp_path / "bad.edits.npz", "markers.npy")
    with pytest.raises(FileFormatError, match=r"bad.edits.npz: damaged .*BadZipFile: Bad CRC-32"):
        fm.load_edits(bad)


def test_rig_file_with_bad_crc_is_a_format_error(tmp_path, rng, capsys):
    # attack 10: a rig .npz with one damaged byte escaped read_rig as a bare zipfile.BadZipFile or zlib.error (its members
    # are decompressed lazily, after open_npz's checks), a traceback from `cgp ... --rig`
    from cgp.cli import main
    n = 4000  # members larger than the read of their .npy header (a small one fails in open_npz's checks)
    neutral = rng.normal(size=(n, 3))
    rig = cgp.Rig(neutral, rng.integers(0, n, size=(6, 3)), ["jawOpen", "eyeBlink_L"],
                  rng.normal(size=(2, n, 3)))
    rig.save(tmp_path / "rig.npz")
    for member in ("deltas.npy", "neutral.npy"):
        bad = _crc_damaged(tmp_path / "rig.npz", tmp_path / "bad.npz", member)
        with pytest.raises(FileFormatError, match=r"bad.npz: damaged .npz member"):
            cgp.load_rig(bad)
        (tmp_path / "take.csv").write_text("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,0.5\n")
        assert main(["info", str(tmp_path / "take.csv"), "--rig", str(bad)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "bad.npz: damaged" in err[-1], err


def test_edits_with_overflowing_magnitudes_refused(tmp_path, rng):
    """The attack's markers x 1e160 (which made `cgp edit` spin in the GP fit) are refused when read."""
    seq = _seq(rng)
    p = tmp_path / "e.edits.npz"
    np.savez(p, frames=np.array([1, 3]), markers=np.stack([seq.markers[1], seq.markers[3]]) * 1e160)
    with pytest.raises(FileFormatError, match="magnitude >= 1e\\+150"):
        fm.load_edits(p)


@pytest.mark.parametrize("what", ["layout", "constraints", "style", "mapping"])
def test_deeply_nested_json_is_a_format_error(tmp_path, what):
    deep = "[" * 100_000 + "]" * 100_000
    if what == "layout":
        with pytest.raises(InvalidArgumentError, match="nested 100000 levels deep"):
            cgp.MarkerLayout.from_json(deep)
        p = tmp_path / "layout.json"
        p.write_text(deep)
        with pytest.raises(FileFormatError, match="layout.json.*nested"):
            fm.with_layout(cgp.sample.sequence(seed=0, frames=5), p)
    elif what == "constraints":
        with pytest.raises(InvalidArgumentError, match="nested"):
            cgp.constraints_from_json('{"constraints": ' + deep + "}")
    elif what == "style":
        from cgp import _json
        with pytest.raises(json.JSONDecodeError, match="nested 100001 levels"):
            _json.loads('{"a": ' + deep + "}")
        assert _json.loads('{"s": "' + "[" * 1000 + '"}') == {"s": "[" * 1000}  # brackets in strings
    else:
        p = tmp_path / "map.json"
        p.write_text('{"x": ' + deep + "}")
        with pytest.raises(FileFormatError, match="map.json.*nested"):
            fm.blendshapes._load_mapping(p)


def test_csv_cell_over_the_field_limit_is_a_format_error(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("# fps: 30\nframe,a_x,a_y,a_z\n0,\"" + "1" * 200_000 + "\",2,3\n")
    with pytest.raises(FileFormatError, match=r"m.csv: line 3: field larger than field limit"):
        cgp.load_sequence(p)


# ------------------------------------------------------------------ C3D files ezc3d crashed on (found by tests/fuzz/py_corpus.py)

def _c3d_bytes(tmp_path, rng):
    pytest.importorskip("ezc3d")
    p = tmp_path / "ok.c3d"
    _seq(rng).save(p)
    return bytearray(p.read_bytes())


def _load_in_child(path):
    code = ("import cgp\ntry:\n    cgp.load_sequence(%r)\n    print('loaded')\nexcept cgp.errors.Error as e:\n"
            "    print('refused:', e)\n" % str(path))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"the loader crashed (exit {r.returncode}): {r.stderr[-500:]}"
    return r.stdout


@pytest.mark.parametrize("case", ["cut_in_parameters", "description_past_entry", "link_outside", "data_inside_params",
                                  "parameter_blocks_past_end"])
def test_c3d_layout_checked_before_ezc3d(tmp_path, rng, case):
    data = _c3d_bytes(tmp_path, rng)
    scale = data.find(b"SCALE")
    if case == "cut_in_parameters":          # ezc3d: SIGSEGV
        data = data[:521]
        match = "runs past the"
    elif case == "description_past_entry":   # ezc3d: SIGSEGV (POINT:SCALE's description length 0 -> 255)
        data[scale + 5 + 2 + 2 + 4] = 0xFF
        match = "'SCALE': its description runs past its entry"
    elif case == "link_outside":
        data[scale + 5:scale + 7] = (30000).to_bytes(2, "little")
        match = "'SCALE': its link to the next entry"
    elif case == "data_inside_params":
        data[16:18] = (2).to_bytes(2, "little")   # header word 9: the data starts at block 2
        match = "starts inside the parameter section"
    else:
        data[512 + 2] = 200
        match = "200 blocks"
    p = tmp_path / "bad.c3d"
    p.write_bytes(bytes(data))
    out = _load_in_child(p)
    assert out.startswith("refused:") and match in out, out


def test_c3d_still_reads_ezc3d_files_with_descriptions(tmp_path, rng):
    """Files with parameter descriptions (written by ezc3d directly) pass the layout check."""
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([60.0])
    c["parameters"]["POINT"]["LABELS"]["value"] = ["a", "b"]
    c.add_parameter("POINT", "UNITS", ["mm"])
    pts = np.ones((4, 2, 5))
    pts[:3] = rng.normal(size=(3, 2, 5))
    c["data"]["points"] = pts
    c.write(str(tmp_path / "e.c3d"))
    seq = cgp.load_sequence(tmp_path / "e.c3d")
    np.testing.assert_allclose(seq.markers, np.transpose(pts[:3], (2, 1, 0)), rtol=1e-6)


# ------------------------------------------------------------------ JSON of the wrong types (found by tests/fuzz/py_corpus.py)

@pytest.mark.parametrize("field,value", [("regions", True), ("names", 7), ("roles", [1, 2]), ("roles", {"jaw": [1]}),
                                         ("stabilizers", 3)])
def test_layout_json_fields_of_the_wrong_type(tmp_path, field, value):
    d = cgp.MarkerLayout.default().to_dict()
    d[field] = value
    text = json.dumps(d)
    with pytest.raises(InvalidArgumentError, match="layout"):
        cgp.MarkerLayout.from_json(text)
    p = tmp_path / "layout.json"
    p.write_text(text)
    with pytest.raises(FileFormatError, match="layout.json"):
        fm.with_layout(cgp.sample.sequence(seed=0, frames=5), p)


@pytest.mark.parametrize("type_value", [{"a": 1}, ["KeepSpeech"], 3, None])
def test_constraints_json_type_of_the_wrong_kind(type_value):
    doc = {"format": "cgp.constraints", "version": 1, "constraints": [{"type": type_value}]}
    with pytest.raises(InvalidArgumentError, match=r"constraints\[0\].type: unknown constraint type"):
        cgp.constraints_from_json(json.dumps(doc))
