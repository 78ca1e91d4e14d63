"""Style files: written and read by the C library (cgp_style_save / cgp_style_load), bit-identical results
after a round trip, damaged / truncated / newer files refused with a message."""
import struct
import zlib

import numpy as np
import pytest

import cgp
from cgp import sample

F = 40


@pytest.fixture(scope="module")
def learnt():
    seq = sample.sequence(0, frames=F)
    s = cgp.EditSession(seq)
    for f in (0, 13, 26, 39):
        e = seq.markers[f].copy()
        e[:30, 1] += 0.8
        s.edit(f, e)
    return seq, s, s.learn(max_iter=40)


def parse(blob: bytes):
    """An independent reader of the container layout documented in serial.h."""
    magic, version, kind, n = struct.unpack_from("<4sIII", blob, 0)
    pos, sections = 16, []
    for _ in range(n):
        tag, sver, size = struct.unpack_from("<4sIQ", blob, pos)
        sections.append((tag, sver, pos, size))
        pos += 16 + size
    return magic, version, kind, sections, pos


def with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def test_round_trip_is_bit_identical(learnt, tmp_path):
    seq, _, style = learnt
    path = tmp_path / "style.cgps"
    style.save(path)
    loaded = cgp.StyleModel.load(path)
    assert loaded.layout == style.layout and loaded.fps == style.fps and loaded.n_edits == style.n_edits
    np.testing.assert_array_equal(loaded.source_neutral, style.source_neutral)
    np.testing.assert_array_equal(loaded.edited_frames, style.edited_frames)
    np.testing.assert_array_equal(loaded.gp.theta, style.gp.theta)
    np.testing.assert_array_equal(loaded.gp.X_train, style.gp.X_train)
    assert loaded.gp.magnitude == style.gp.magnitude
    np.testing.assert_array_equal(loaded.gp.lengthscale, style.gp.lengthscale)  # a float, or an array with ARD
    other = sample.sequence(1, frames=F)
    cons = [cgp.KeepSpeech(), cgp.MarkerDistance(3, 40, scale=1.1)]
    for s_ in (seq, other):
        a, b = style.apply(s_, cons), loaded.apply(s_, cons)
        np.testing.assert_array_equal(a.markers, b.markers)
        np.testing.assert_array_equal(a.mesh, b.mesh)
        np.testing.assert_array_equal(a.confidence, b.confidence)
    X = style.region_model.encode(seq.markers)
    for x, y in zip(style.gp.predict(X), loaded.gp.predict(X)):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(loaded.region_model.encode(seq.markers), X)
    # the bytes in memory are the file's, and a second save is byte-identical
    blob = path.read_bytes()
    assert style.to_bytes() == blob and loaded.to_bytes() == blob
    again = cgp.StyleModel.from_bytes(blob)
    np.testing.assert_array_equal(again.apply(seq).markers, style.apply(seq).markers)


def test_file_layout(learnt):
    _, _, style = learnt
    blob = style.to_bytes()
    magic, version, kind, sections, end = parse(blob)
    assert magic == b"CGPF" and version == 1 and kind == int.from_bytes(b"STYL", "little")
    # the sample sequence comes from its rig: the weight-space model follows the key frames (issue 15)
    assert [t for t, *_ in sections] == [b"RMOD", b"GPRC", b"META", b"NOVL", b"KEYS", b"WSPC"]
    assert end + 4 == len(blob)
    assert struct.unpack_from("<I", blob, end)[0] == zlib.crc32(blob[:end]) & 0xFFFFFFFF
    # META v1: u64 M, f64 fps, u32 guard, M*3 f64 neutral, u64 length + layout JSON
    _, _, pos, size = sections[2]
    M, fps, guard = struct.unpack_from("<QdI", blob, pos + 16)
    assert M == 90 and fps == style.fps and guard == 1
    neutral = np.frombuffer(blob, "<f8", 3 * M, pos + 16 + 20).reshape(M, 3)
    np.testing.assert_array_equal(neutral, style.source_neutral)
    # NOVL v1: u64 n, u64 d, f64 radius, d f64 scale, d f64 fallback, n*d f64 source features (every k-th
    # frame of the sequence learnt on, at most 512)
    _, _, pos, size = sections[3]
    n, d, radius = struct.unpack_from("<QQd", blob, pos + 16)
    X = style.source_features
    stride = -(-len(X) // 512)
    assert (n, d) == (len(X[::stride]), style.region_model.n_features) and radius > 0
    rows = np.frombuffer(blob, "<f8", n * d, pos + 16 + 24 + 16 * d).reshape(n, d)
    np.testing.assert_array_equal(rows, X[::stride])
    scale = np.frombuffer(blob, "<f8", d, pos + 16 + 24)
    sd = X[::stride].std(axis=0)
    np.testing.assert_allclose(scale, np.maximum(sd, 0.01 * np.sqrt(np.mean(sd ** 2))), rtol=1e-12)
    # the radius: the largest distance from a kept frame to its nearest kept frame at least one second away
    # (the build runs the guard's own search with the frames near each skipped: novelty.c), in numpy
    scaled = rows / scale
    dist = np.sqrt(((scaled[:, None, :] - scaled[None, :, :]) ** 2).mean(-1))
    gap = int(np.ceil(style.fps / stride))
    gap = (n - 1 if n > 1 else 1) if gap >= n else gap  # a source shorter than a second: farthest apart
    near = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]) < gap
    nearest = np.where(near, np.inf, dist).min(axis=1)  # inf: a frame with no other a second away
    assert radius == pytest.approx(max(float(nearest[np.isfinite(nearest)].max()), 1e-6), rel=1e-12)
    # KEYS v1: u64 n, n u64 frame indices, n*M*3 f64 edited markers (what EditSession.apply keeps exactly)
    tag, sver, pos, size = sections[4]
    assert sver == 1
    (n,) = struct.unpack_from("<Q", blob, pos + 16)
    assert size == 8 + 8 * n + 8 * n * M * 3
    frames = np.frombuffer(blob, "<u8", n, pos + 24)
    keys = np.frombuffer(blob, "<f8", n * M * 3, pos + 24 + 8 * n).reshape(n, M, 3)
    _, s, _ = learnt
    np.testing.assert_array_equal(frames, s.edited_frames)
    np.testing.assert_array_equal(keys, np.stack([s.edits[f] for f in s.edited_frames]))
    # WSPC v1: u32 space (0 markers, 1 weights, 2 both), f64 prior weight, u32 model (0 additive, 1 gain), f64
    # gain floor, then a GP payload as GPRC's (its own u32 version, ..., the training inputs: the key frames'
    # input rig weights)
    tag, sver, pos, size = sections[5]
    assert sver == 1
    space, prior, model, floor = struct.unpack_from("<IdId", blob, pos + 16)
    assert ["markers", "weights", "both"][space] == style.weight_space and prior == style.weight_prior
    assert ["additive", "gain"][model] == style.weight_model and floor == cgp.weight_space.GAIN_FLOOR
    gp_blob = blob[pos + 16 + 24: pos + 16 + size]
    assert gp_blob[:4] == blob[sections[1][2] + 16: sections[1][2] + 20]  # the GP payload's version, as GPRC's
    W_keys = np.ascontiguousarray(s.sequence.weights[s.edited_frames])
    assert W_keys.tobytes() in gp_blob


def test_files_without_the_weight_space_section(learnt, tmp_path):
    """A file from before WSPC (the section dropped, CRC fixed) loads unchanged with the marker space; the
    markers it gives are the same bits; a damaged or newer WSPC is refused like any section."""
    seq, s, style = learnt
    blob = style.to_bytes()
    _, _, _, sections, end = parse(blob)
    tag, sver, pos, size = sections[5]
    assert tag == b"WSPC"
    body = bytearray(blob[:pos] + blob[pos + 16 + size:end])
    struct.pack_into("<I", body, 12, len(sections) - 1)
    old = cgp.StyleModel.from_bytes(with_crc(bytes(body)))
    assert old.weight_gp is None and old.weight_space == "markers"
    a, b = old.apply(seq, mesh=False), style.apply(seq, mesh=False, space="markers")
    np.testing.assert_array_equal(a.markers, b.markers)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert a.report["weight_space"]["space"] == "markers"
    for name, (off, fmt, value, exc, msg) in {
            "bad space": (pos + 16, "<I", 7, cgp.errors.FileFormatError, "WSPC"),
            "NaN prior": (pos + 16 + 4, "<d", float("nan"), cgp.errors.FileFormatError, "WSPC"),
            "zero prior": (pos + 16 + 4, "<d", 0.0, cgp.errors.FileFormatError, "WSPC"),
            "bad model": (pos + 16 + 12, "<I", 5, cgp.errors.FileFormatError, "WSPC"),
            "NaN floor": (pos + 16 + 16, "<d", float("nan"), cgp.errors.FileFormatError, "WSPC"),
            "newer WSPC": (pos + 4, "<I", 3, cgp.errors.FileVersionError, "WSPC")}.items():
        body = bytearray(blob[:end])
        struct.pack_into(fmt, body, off, value)
        with pytest.raises(exc, match=msg):
            cgp.StyleModel.from_bytes(with_crc(bytes(body)))
    body = bytearray(blob[:end])
    body[pos + 16 + size - 8: pos + 16 + size] = struct.pack("<d", float("inf"))  # inside the GP's factor
    with pytest.raises(cgp.errors.FileFormatError):
        cgp.StyleModel.from_bytes(with_crc(bytes(body)))


def test_damaged_truncated_newer_refused(learnt, tmp_path):
    _, _, style = learnt
    blob = style.to_bytes()
    _, _, _, sections, end = parse(blob)
    cases = {
        "truncated": (blob[: len(blob) // 2], cgp.errors.FileFormatError, "truncated|short|size|length"),
        "one byte short": (blob[:-1], cgp.errors.FileFormatError, None),
        "flipped byte": (blob[:100] + bytes([blob[100] ^ 0x40]) + blob[101:], cgp.errors.FileFormatError,
                         "checksum|CRC"),
        "newer container": (with_crc(blob[:4] + struct.pack("<I", 99) + blob[8:end]), cgp.errors.FileVersionError,
                            "version"),
    }
    # a newer META section (CRC fixed, so only the version is wrong)
    _, _, pos, _ = sections[2]
    body = bytearray(blob[:end])
    struct.pack_into("<I", body, pos + 4, 2)
    cases["newer META"] = (with_crc(bytes(body)), cgp.errors.FileVersionError, "META")
    # a damaged META payload with a valid CRC: a NaN in the neutral
    body = bytearray(blob[:end])
    struct.pack_into("<d", body, pos + 16 + 20, float("nan"))
    cases["NaN neutral"] = (with_crc(bytes(body)), cgp.errors.FileFormatError, "neutral")
    # the optional NOVL section: damaged or newer is refused like the others
    _, _, npos, _ = sections[3]
    body = bytearray(blob[:end])
    struct.pack_into("<d", body, npos + 16 + 16, float("nan"))  # the radius
    cases["NaN radius"] = (with_crc(bytes(body)), cgp.errors.FileFormatError, "NOVL")
    body = bytearray(blob[:end])
    struct.pack_into("<I", body, npos + 4, 2)
    cases["newer NOVL"] = (with_crc(bytes(body)), cgp.errors.FileVersionError, "NOVL")
    # a region model file is not a style
    rm = tmp_path / "rm.cgpr"
    style.region_model.save(rm)
    cases["wrong kind"] = (rm.read_bytes(), cgp.errors.FileFormatError, "kind|STYL|REGM")
    for name, (data, exc, msg) in cases.items():
        p = tmp_path / f"{name}.cgps"
        p.write_bytes(data)
        with pytest.raises(exc, match=msg) as info:
            cgp.StyleModel.load(p)
        assert str(p) in str(info.value), name
        with pytest.raises(exc):
            cgp.StyleModel.from_bytes(data)
    with pytest.raises(cgp.errors.FileError):
        cgp.StyleModel.load(tmp_path / "missing.cgps")


def test_failed_save_keeps_existing_file(learnt, tmp_path):
    _, _, style = learnt
    p = tmp_path / "s.cgps"
    style.save(p)
    before = p.read_bytes()
    with pytest.raises(cgp.errors.FileError):
        style.save(tmp_path / "no-such-dir" / "s.cgps")
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["s.cgps"]  # no temp file left behind


def test_layout_mismatch_refused(learnt):
    _, _, style = learnt
    seq = sample.sequence(0, frames=5)
    names = list(seq.layout.names)
    names[0], names[1] = names[1], names[0]
    lay = cgp.MarkerLayout(names, seq.layout.regions)
    other = cgp.Sequence(seq.markers, lay, seq.fps)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="layout"):
        style.apply(other)


def test_style_without_source_frames_keeps_the_plain_guard(learnt):
    """A style made without its source performance (as files written before the novelty guard) has no NOVL
    section and guards with the GP variance alone, toward no edit."""
    seq, _, style = learnt
    bare = cgp.StyleModel(style.region_model, style.gp, style.layout, style.source_neutral, fps=style.fps,
                          edited_frames=style.edited_frames)
    blob = bare.to_bytes()
    assert [t for t, *_ in parse(blob)[3]] == [b"RMOD", b"GPRC", b"META"]
    loaded = cgp.StyleModel.from_bytes(blob)
    assert loaded._c_style().n_source_frames == 0 and style._c_style().n_source_frames > 0
    out = loaded.apply(seq)
    X = style.region_model.encode(seq.markers)
    U, V = style.gp.predict(X)
    g = guard_factor(np.clip(1.0 - V / style.gp.magnitude, 0, 1))[:, None]
    _, J = style.region_model.decode_affine()
    ref = seq.markers + (g * (U - X) @ J.T).reshape(seq.markers.shape)
    np.testing.assert_allclose(out.markers, ref, rtol=0, atol=1e-10)


def test_report_has_guard_factor_and_novelty(learnt):
    """On the sequence learnt on the novelty is 1; on an exaggerated copy, far outside it, it is ~0 and the
    guard keeps next to none of the GP's extrapolation."""
    seq, _, style = learnt
    r = style.apply(seq)
    assert r.report["novelty"].shape == (seq.n_frames,) and np.all(r.report["novelty"] == 1.0)
    assert np.all((r.report["guard_factor"] >= 0) & (r.report["guard_factor"] <= 1))
    n0 = seq.markers[seq.neutral]
    wild = cgp.Sequence(n0 + 20.0 * (seq.markers - n0), seq.layout, seq.fps)
    w = style.apply(wild)
    far = w.report["novelty"] < 1e-3
    assert far.mean() > 0.5 and np.all(w.report["guard_factor"][far] < 1e-5)
    off = style.apply(wild, guard=False)
    assert np.all(off.report["novelty"] == 1.0) and np.all(off.report["guard_factor"] == 1.0)


def guard_factor(confidence):
    """Reference of the editor's step 4 (cgp.h): the smoothstep g(c) = c^2 (3 - 2c) of the clipped confidence,
    the share of the predicted edit a frame keeps with the guard on."""
    c = np.clip(confidence, 0.0, 1.0)
    return c * c * (3.0 - 2.0 * c)


def test_loaded_style_gp_is_a_gaussian_process(learnt):
    """A loaded style's GP is a cgp.GaussianProcess over a copy of the style's C GP (cgp_gp_copy), with the
    options it was fitted with: the same numbers as the learnt one, bit for bit."""
    seq, _, style = learnt
    loaded = cgp.StyleModel.from_bytes(style.to_bytes())
    assert isinstance(loaded.gp, cgp.GaussianProcess)
    X = style.region_model.encode(seq.markers[::7])
    for a, b in zip(loaded.gp.predict(X), style.gp.predict(X)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(loaded.gp.theta, style.gp.theta)
    np.testing.assert_array_equal(loaded.gp.loo_residuals(), style.gp.loo_residuals())
    assert (loaded.gp.ard, loaded.gp.mean, loaded.gp.learn_noise) == (style.gp.ard, style.gp.mean, style.gp.learn_noise)
    assert loaded.gp.magnitude == style.gp.magnitude and loaded.gp.noise == style.gp.noise
