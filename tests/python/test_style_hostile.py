"""Attack pass 6 on the style file's WSPC section (the weight-space model) and the container around it: a
section present twice, every truncation of the section, oversized counts and NaN inside its GP payload. Each
file is re-sealed with a valid CRC (so only the crafted part is wrong) and must be refused with one
FileFormatError naming the section, never load, crash or hang."""
import struct
import zlib

import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import FileFormatError


def parse(blob):
    """An independent reader of the container layout (serial.h): 16-byte header, then per section a
    4-byte tag, u32 version, u64 size and the payload; a CRC32 of everything before it last."""
    n = struct.unpack_from("<I", blob, 12)[0]
    pos, sections = 16, []
    for _ in range(n):
        tag, ver, size = struct.unpack_from("<4sIQ", blob, pos)
        sections.append((tag, ver, pos, size))
        pos += 16 + size
    return sections, pos


def assemble(header, sections):
    """header (16 bytes, its count fixed here) + (tag, version, payload) sections, CRC appended."""
    body = bytearray(header)
    struct.pack_into("<I", body, 12, len(sections))
    for tag, ver, payload in sections:
        body += struct.pack("<4sIQ", tag, ver, len(payload)) + payload
    return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF)


def small_style(**learn_options):
    """The sample's 40 frames with 4 key frames edited (30 markers up) and learnt: (sequence, style)."""
    seq = sample.sequence(0, frames=40)
    s = cgp.EditSession(seq)
    for f in (0, 13, 26, 39):
        e = seq.markers[f].copy()
        e[:30, 1] += 0.8
        s.edit(f, e)
    return seq, s.learn(max_iter=40, **learn_options)


@pytest.fixture(scope="module")
def blob():
    data = small_style()[1].to_bytes()
    sections, end = parse(data)
    assert [t for t, *_ in sections][-1] == b"WSPC" and end + 4 == len(data)
    return data


def pieces(data):
    sections, _ = parse(data)
    return data[:16], [(t, v, data[p + 16:p + 16 + n]) for t, v, p, n in sections]


def with_doubles(header, secs, i, values):
    """The style file with section i's payload holding each (offset, value) float64 of `values`."""
    tag, ver, payload = secs[i]
    p = bytearray(payload)
    for at, value in values:
        struct.pack_into("<d", p, at, value)
    return assemble(header, secs[:i] + [(tag, ver, bytes(p))] + secs[i + 1:])


def loads_or_refused(data, refused: bool, match: str):
    """StyleModel.from_bytes(data): refused with a FileFormatError matching `match`, or loaded (returned)."""
    if refused:
        with pytest.raises(FileFormatError, match=match):
            cgp.StyleModel.from_bytes(data)
        return None
    return cgp.StyleModel.from_bytes(data)


def test_the_reassembled_file_loads(blob):
    header, secs = pieces(blob)
    assert assemble(header, secs) == blob  # the crafting below changes only what each case says
    cgp.StyleModel.from_bytes(blob)


@pytest.mark.parametrize("which", [b"WSPC", b"KEYS", b"NOVL", b"META", b"GPRC", b"RMOD"])
def test_a_section_present_twice_is_refused(blob, which):
    """Before: the first copy was used and the second ignored (a reader choosing the last would load another
    style from the same bytes)."""
    header, secs = pieces(blob)
    i = [t for t, _, _ in secs].index(which)
    for twin in (secs[i], (which, secs[i][1], secs[i][2][:-8] + b"\0" * 8)):
        with pytest.raises(FileFormatError, match=f"'{which.decode()}' appears twice"):
            cgp.StyleModel.from_bytes(assemble(header, secs + [twin]))


def test_every_truncation_of_the_weight_space_section_is_refused(blob):
    header, secs = pieces(blob)
    tag, ver, payload = secs[-1]
    step = max(1, len(payload) // 300)  # every byte of the fixed head, then ~300 cuts through the GP payload
    for cut in sorted(set(range(0, 40)) | set(range(0, len(payload), step))):
        with pytest.raises(FileFormatError, match="WSPC"):
            cgp.StyleModel.from_bytes(assemble(header, secs[:-1] + [(tag, ver, payload[:cut])]))
    # and one byte too many
    with pytest.raises(FileFormatError, match="WSPC"):
        cgp.StyleModel.from_bytes(assemble(header, secs[:-1] + [(tag, ver, payload + b"\0")]))


def test_oversized_counts_and_nan_in_the_weight_space_gp_are_refused(blob):
    """Every u64 of the GP payload (after WSPC's 24-byte head) set to a huge count, and every f64 word to NaN in
    turn: refused or (where the word is not a count) loaded, never a crash, a hang or a huge allocation."""
    header, secs = pieces(blob)
    tag, ver, payload = secs[-1]
    gp = payload[24:]
    loaded = refused = 0
    for off in range(0, min(len(gp) - 8, 256), 4):
        for value in (struct.pack("<Q", 1 << 62), struct.pack("<Q", 0xFFFFFFFFFFFFFFFF), struct.pack("<d", np.nan)):
            p = bytearray(payload)
            p[24 + off:24 + off + 8] = value
            try:
                cgp.StyleModel.from_bytes(assemble(header, secs[:-1] + [(tag, ver, bytes(p))]))
                loaded += 1
            except FileFormatError as e:
                assert "WSPC" in str(e), e
                refused += 1
    assert refused > 0


def test_a_weight_space_gp_for_other_shapes_is_refused(blob):
    """The weights GP maps the rig's K weights to K weights: a file whose WSPC holds another square GP (the
    style's own, features -> features) is refused by the shapes the style names, with both counts."""
    header, secs = pieces(blob)
    tags = [t for t, _, _ in secs]
    gprc = secs[tags.index(b"GPRC")][2]
    tag, ver, payload = secs[-1]
    with pytest.raises(FileFormatError, match=r"weight-space model maps \d+ weights but the style names \d+ rig"):
        cgp.StyleModel.from_bytes(assemble(header, secs[:-1] + [(tag, ver, payload[:24] + gprc)]))


@pytest.mark.parametrize("selection", [[1, 2], "x", 5])
def test_a_weight_selection_that_is_not_an_object_is_refused(blob, selection):
    """META's JSON weight_selection (how the weight space was chosen) must be an object: checked only with
    weight_shapes, so a file without a weight-space model raised a bare TypeError / ValueError from dict()."""
    import json
    header, secs = pieces(blob)
    tags = [t for t, _, _ in secs]
    i = tags.index(b"META")
    tag, ver, payload = secs[i]
    M = struct.unpack_from("<Q", payload, 0)[0]
    at = 20 + 24 * M
    n = struct.unpack_from("<Q", payload, at)[0]
    meta = json.loads(payload[at + 8:at + 8 + n])
    meta.pop("weight_shapes", None)
    meta["weight_selection"] = selection
    js = json.dumps(meta).encode()
    p = payload[:at] + struct.pack("<Q", len(js)) + js + payload[at + 8 + n:]
    kept = [sec for sec in secs if sec[0] != b"WSPC"]
    kept[[t for t, _, _ in kept].index(b"META")] = (tag, ver, p)
    with pytest.raises(FileFormatError, match="JSON is damaged"):
        cgp.StyleModel.from_bytes(assemble(header, kept))


@pytest.mark.parametrize("which", [b"GPRC", b"WSPC"])
def test_a_length_scale_whose_square_underflows_is_refused(blob, which):
    """Attack pass 7: theta_1 = 1e-200 in a style's GP (its 1 / l^2 overflows) loaded, predicted NaN, and
    StyleModel.apply then failed in the rig solve with "the free block of the normal equations is singular". It
    is refused at the load, naming the section; a length scale of 1e200 (a flat kernel) still loads."""
    header, secs = pieces(blob)
    i = [t for t, *_ in secs].index(which)
    payload = secs[i][2]
    head = 24 if which == b"WSPC" else 0
    # cgp_gp_write: the fixed head (its last 3 u32: threads, kernel, fitted), n, d_in, d_out, then theta
    at = head + 4 + 8 + 8 + 5 * 4 + 2 * 8 + 3 * 4 + 3 * 8
    assert 1e-3 < struct.unpack_from("<d", payload, at)[0] < 1e6
    for value, refused in ((1e-200, True), (1e200, False)):
        loads_or_refused(with_doubles(header, secs, i, [(at, value)]), refused, f"{which.decode()}.*predict tables")


def test_a_novelty_scale_whose_reciprocal_overflows_is_refused(blob):
    """Attack pass 9: a NOVL scale s_j of 1e-310 (positive, finite, denormal) loaded with 1 / s_j = inf, so every
    term (x_j - row_j) / s_j was inf or NaN: the guard found every frame, the source's own included, infinitely
    far (novelty 0, the whole edit shrunk away). It is refused at the load naming the scale; 1e-300 (a
    reciprocal of 1e300) and 1e300 still load."""
    header, secs = pieces(blob)
    i = [t for t, *_ in secs].index(b"NOVL")
    payload = secs[i][2]
    d = struct.unpack_from("<QQd", payload, 0)[1]
    for value, refused in ((1e-310, True), (5e-324, True), (1e-300, False), (1e300, False)):
        # the last feature's scale
        loads_or_refused(with_doubles(header, secs, i, [(24 + 8 * (d - 1), value)]), refused, f"NOVL: scale {d - 1} ")


def test_source_features_whose_spread_overflows_are_refused(blob):
    """Attack pass 9: finite source features near 1e200 (or whose scales' mean square overflows, near 1e160)
    made a style whose novelty scales were inf (1 / s_j = 0: every frame at distance 0, the guard never
    acting), and saving it failed with "the written file does not load back". The create refuses them, naming
    the argument; 1e150 (far from every take, but finite scales) is still a style that saves and loads."""
    style = cgp.StyleModel.from_bytes(blob)
    X = style.region_model.encode(sample.sequence(0, frames=40).markers)

    def make(src):
        return cgp.StyleModel(style.region_model, style.gp, style.layout, style.source_neutral, fps=style.fps,
                              source_features=src)

    for big in (1e200, 1e160):
        with pytest.raises(cgp.errors.InvalidArgumentError, match="source_features.*overflow"):
            make(X * big)
    m = make(X * 1e150)
    cgp.StyleModel.from_bytes(m.to_bytes())


def test_a_novelty_radius_whose_square_overflows_is_refused(blob):
    """Attack pass 9: a NOVL radius of 1e200 (finite, positive) loaded, and the guard's exp(-over^2 / (2 R^2))
    was inf / inf = NaN on a frame at an infinite distance (a scale of 1e-300 beside it): every such frame's
    report said novelty NaN and the guard left its edit whole, where R = 1e150 shrinks it away. A radius whose
    2 R^2 overflows or underflows to 0 (1e-300: 0 / 0 the same way) is refused at the load."""
    header, secs = pieces(blob)
    i = [t for t, *_ in secs].index(b"NOVL")
    seq = sample.sequence(0, frames=20)
    for value, refused in ((1e200, True), (1e155, True), (1e-300, True), (-1.0, True), (0.0, True), (1e150, False),
                           (1e-150, False)):
        # the radius, and the first feature's scale 1e-300: distances beyond the double range
        style = loads_or_refused(with_doubles(header, secs, i, [(16, value), (24, 1e-300)]), refused,
                                 "NOVL: radius .* must be positive")
        if style is not None:
            r = style.apply(seq, mesh=False)
            assert not np.isnan(r.report["novelty"]).any() and not np.isnan(r.report["guard_factor"]).any()
