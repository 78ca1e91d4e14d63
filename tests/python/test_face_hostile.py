"""cgp.Face / cgp.load_face under hostile use: a save that hits the file-size limit (a full disk) raises
FileError, leaves the previous file intact and no temporary behind; wrong argument types raise a TypeError
naming the argument instead of an AttributeError from inside the wrapper."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import cgp
from cgp import errors


def _grid_mesh(n=12):
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    V = np.stack([ii.ravel(), jj.ravel(), 0.1 * np.sin(ii.ravel() + jj.ravel())], 1).astype(float)
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            F += [[a, b, d], [a, d, c]]
    return V, np.array(F, dtype=np.int64)


def test_save_at_the_file_size_limit_keeps_the_old_file(tmp_path):
    V, F = _grid_mesh()
    small = cgp.Face((V, F), np.array([0, 11, 132, 143]))
    target = tmp_path / "head.cgpf"
    small.save(target)
    old = target.read_bytes()
    big_handles = np.arange(0, len(V), 3)
    limit = len(old) + 1000
    assert len(cgp.Face((V, F), big_handles).to_bytes()) > limit
    # in a child: RLIMIT_FSIZE makes write(2) fail with EFBIG (Python ignores SIGXFSZ), like a full disk
    code = textwrap.dedent(f"""
        import resource, numpy as np, cgp
        from cgp import errors
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        V = np.load({str(tmp_path / 'V.npy')!r}); F = np.load({str(tmp_path / 'F.npy')!r})
        face = cgp.Face((V, F), np.arange(0, len(V), 3))
        try:
            face.save({str(target)!r})
        except errors.FileError as e:
            print("FileError", e)
        else:
            print("saved")
    """)
    np.save(tmp_path / "V.npy", V)
    np.save(tmp_path / "F.npy", F)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("FileError") and "head.cgpf" in out.stdout, out.stdout
    assert target.read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["F.npy", "V.npy", "head.cgpf"]
    assert cgp.load_face(target).n_markers == 4


def test_wrong_argument_types_name_the_argument(tmp_path):
    V, F = _grid_mesh()
    face = cgp.Face((V, F), np.array([0, 11, 132, 143]))
    with pytest.raises(TypeError, match="style"):
        face.check_style(None)
    with pytest.raises(TypeError, match="mesh"):
        face.check_mesh(V, np.array([0, 11, 132, 143]))
    with pytest.raises(errors.FileError, match="not a regular file"):
        cgp.load_face(tmp_path)
    with pytest.raises(errors.FileFormatError):
        cgp.Face.from_bytes(b"")


def test_glb_write_at_the_file_size_limit_names_the_file(tmp_path):
    """pygltflib raises the OSError of a full disk itself: it must come out as a FileError naming the file
    (the CLI prints it as its one line), with the previous file kept."""
    pytest.importorskip("pygltflib")
    target = tmp_path / "take.glb"
    target.write_bytes(b"old")
    code = textwrap.dedent(f"""
        import resource, numpy as np
        from cgp import errors, formats
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
        rng = np.random.default_rng(0)
        V = rng.normal(size=(30, 400, 3)); F = rng.integers(0, 400, size=(200, 3))
        try:
            formats.save_glb({str(target)!r}, V, F, fps=30.0)
        except errors.FileError as e:
            print("FileError", e)
        except OSError as e:
            print("OSError", e)
        else:
            print("saved")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("FileError") and str(target) in out.stdout, out.stdout
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.glb"]
