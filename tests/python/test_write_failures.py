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
    write = writers(rng)[name]
    p = tmp_path / name
    p.write_bytes(b"old")
    monkeypatch.setattr(np, "savez", _full_disk(np.savez))
    monkeypatch.setattr(np, "savez_compressed", _full_disk(np.savez_compressed))
    with pytest.raises(FileError, match=f"{name}: cannot write: No space left on device"):
        write(p)
    assert p.read_bytes() == b"old" and os.listdir(tmp_path) == [name]
