"""cgp.read_obj / cgp.write_obj (cgp.formats.obj): the one OBJ reader and writer of the package."""
import os

import numpy as np
import pytest

import cgp
from cgp.errors import FileError, FileFormatError, InvalidArgumentError, NonFiniteError


def write(tmp_path, text, name="m.obj"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_polygons_forms_and_negative_indices(tmp_path):
    p = write(tmp_path, """# a quad, a pentagon and a triangle with relative indices
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0 1.0
vt 0 0
vn 0 0 1
o thing
g grp
usemtl skin
s 1
f 1/1/1 2/1/1 3/1/1 4/1/1
v 2 0 0
v 2 1 0.5
f 2//1 5//1 6//1 3//1 -6
f -3/1 -2/1 -1/1
l 1 2
""")
    V, F = cgp.read_obj(p)
    assert V.dtype == np.float64 and F.dtype == np.int64
    np.testing.assert_array_equal(V[5], [2, 1, 0.5])
    # quad 0 1 2 3 -> fan; pentagon 1 4 5 2 0 -> 3 triangles; the last face is (3, 4, 5)
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2], [1, 2, 0], [3, 4, 5]])


def test_round_trip_and_atomic_write(tmp_path, rng):
    V = rng.normal(size=(20, 3)) * 1e3
    F = rng.integers(0, 20, size=(15, 3))
    p = tmp_path / "out.obj"
    p.write_text("old contents")
    cgp.write_obj(p, V, F)
    V2, F2 = cgp.read_obj(p)
    np.testing.assert_array_equal(V2, V)  # 17 significant digits round-trip exactly
    np.testing.assert_array_equal(F2, F)
    assert sorted(os.listdir(tmp_path)) == ["out.obj"]  # no temporary left behind
    with pytest.raises(FileError):
        cgp.write_obj(tmp_path / "missing-dir" / "x.obj", V, F)
    with pytest.raises(InvalidArgumentError, match=r"^faces\[0\]"):
        cgp.write_obj(p, V, [[0, 1, 20]])
    with pytest.raises(NonFiniteError, match=r"^vertices\[3, 1\]"):
        V3 = V.copy()
        V3[3, 1] = np.nan
        cgp.write_obj(p, V3, F)
    np.testing.assert_array_equal(cgp.read_obj(p)[0], V)  # failed writes left the file intact


@pytest.mark.parametrize("text,message", [
    ("v 0 0 0\nv 1 0 0\nf 1 2\n", r"m.obj:3: a face needs at least 3"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", r"m.obj:4: face index 4 refers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", r"m.obj:4: face index 0"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", r"m.obj:4: face index -4"),
    ("v 0 0\n", r"m.obj:1: a vertex needs 3"),
    ("v 0 x 0\n", r"m.obj:1: bad vertex coordinate"),
    ("v 0 nan 0\n", r"m.obj:1: non-finite"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 a 3\n", r"m.obj:4: bad face index"),
    ("# nothing\n", r"no vertices"),
])
def test_errors_name_the_line(tmp_path, text, message):
    with pytest.raises(FileFormatError, match=message):
        cgp.read_obj(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(FileError, match="no such file"):
        cgp.read_obj(tmp_path / "nope.obj")


def test_ict_face(shared_data):
    path = shared_data / "ict" / "neutral.obj"
    if not path.exists():
        pytest.skip(f"{path} not found")
    V, F = cgp.read_obj(path)
    assert V.shape == (9409, 3) and F.shape == (18460, 3)
    assert F.min() == 0 and F.max() == 9408
