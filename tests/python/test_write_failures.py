"""Writers whose own numpy write or read-back fails (a full disk, a damaged write): one cgp error naming the
file, no temporary file left, an existing file kept. Simulated by monkeypatching numpy's writers."""
import os

import numpy as np
import pytest

import cgp
from cgp import formats as fm
from cgp.errors import FileError


def small_rig(rng, n=12, M=4):
    layout = cgp.MarkerLayout([f"m{i}" for i in range(M)])
    return cgp.Rig(rng.normal(size=(n, 3)), [[i, i + 1, i + 2] for i in range(n - 2)], ["jawOpen", "eyeBlink_L"],
                   rng.normal(size=(2, n, 3)), marker_vertices=np.arange(M), layout=layout)


def writers(rng):
    rig = small_rig(rng)
    W = rng.uniform(0, 1, size=(5, 2))
    return {"rig.npz": lambda p: rig.save(p),
            "weights.npz": lambda p: fm.write_weights_npz(p, rig.names, W, 30.0)}


def fails_keeping_the_old_file(tmp_path, monkeypatch, name, write, broken, match):
    """write(path) with numpy's savez and savez_compressed replaced by broken(real): one FileError matching
    `match`, the existing file as it was, nothing else left in the folder."""
    p = tmp_path / name
    p.write_bytes(b"old")
    monkeypatch.setattr(np, "savez", broken(np.savez))
    monkeypatch.setattr(np, "savez_compressed", broken(np.savez_compressed))
    with pytest.raises(FileError, match=match):
        write(p)
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == [name]


def _full_disk(real):
    def savez(file, *args, **kwargs):  # half the archive reaches the file, then the disk is full
        real(file, *args, **kwargs)
        file.truncate(file.tell() // 2)
        raise OSError(28, "No space left on device")
    return savez


@pytest.mark.parametrize("name", ["rig.npz", "weights.npz"])
def test_a_full_disk_during_np_savez_names_the_file(tmp_path, rng, monkeypatch, name):
    # attack 10: Rig.save and write_weights_npz write with np.savez inside atomic_path, which removed the
    # temporary file but let the bare OSError through: "[Errno 28] No space left on device" naming no file
    # (from the CLI: "cgp convert: [Errno 28] ..."), where every other writer says "PATH: cannot write: ..."
    fails_keeping_the_old_file(tmp_path, monkeypatch, name, writers(rng)[name], _full_disk,
                               f"{name}: cannot write: No space left on device")


def _damaged_write(real):
    def savez(file, *args, **kwargs):  # the archive reaches the file with one byte of its largest member flipped
        real(file, *args, **kwargs)
        import zipfile
        file.flush()
        with zipfile.ZipFile(file.name) as z:
            info = max(z.infolist(), key=lambda i: i.compress_size)
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
        with open(file.name, "r+b") as f:
            f.seek(start + info.compress_size - 1)
            b = f.read(1)
            f.seek(start + info.compress_size - 1)
            f.write(bytes([b[0] ^ 0xFF]))
    return savez


@pytest.mark.parametrize("name", ["rig.npz", "weights.npz", "seq.npz", "e.edits.npz"])
def test_a_damaged_npz_write_is_caught_before_the_rename(tmp_path, rng, monkeypatch, name):
    # attack 10: a sequence or edits .npz written with a damaged member (a bad CRC) passed verify_npz, which
    # read only the zip directory, and replaced the existing file; Rig.save's and write_weights_npz's own
    # read-backs, inside the block, raised a FileFormatError naming the temporary file ('.rig.npz.x1y2.tmp.npz:
    # damaged .npz member'), or for a member larger than its header's read a bare zipfile.BadZipFile (a
    # traceback from the CLI), instead of check_written's FileError naming the target
    seq = cgp.sample.sequence(0, 8)
    all_writers = dict(writers(rng), **{"seq.npz": lambda p: seq.save(p),
                                        "e.edits.npz": lambda p: fm.save_edits(p, {2: seq.markers[2] + 1.0},
                                                                               seq.layout)})
    fails_keeping_the_old_file(tmp_path, monkeypatch, name, all_writers[name], _damaged_write,
                               f"{name}: cannot write: the file written does not read back")


@pytest.mark.parametrize("ext", ["c3d", "glb"])
def test_values_beyond_float32_are_refused_not_written_as_inf(tmp_path, ext):
    # attack 10: markers of 1e38..1e150 pass the sequence's checks, but C3D and glTF store float32: save_c3d
    # wrote them as inf (the file then read back as "marker 'brow_inner_L' is missing at frame 0 (3099 gaps)",
    # its read-back check looking at the header only), save_glb failed inside pygltflib with "Out of range
    # float values are not JSON compliant", a ValueError naming no file
    pytest.importorskip("ezc3d" if ext == "c3d" else "pygltflib")
    seq = cgp.sample.sequence(0, 4)
    p = tmp_path / f"big.{ext}"
    p.write_bytes(b"old")
    with pytest.raises(cgp.errors.InvalidArgumentError, match=f"big.{ext}: .* is beyond the float32 range"):
        if ext == "c3d":
            cgp.Sequence(seq.markers * 1e37, seq.layout, seq.fps).save(p)
        else:
            fm.save_glb(p, seq.rest_vertices[None] * 1e37, seq.faces)
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == [p.name]
