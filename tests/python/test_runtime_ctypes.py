"""Python (the full library, through cgp._cgp) against the engine runtime (libcgp_runtime.so, loaded with
ctypes as an engine would): a style and a face saved from Python, applied by both to a sequence with the
mesh, give the same markers, vertices and confidences bit for bit.

The runtime is the one `make test-runtime` builds (build-runtime/), or CGP_RUNTIME_LIB; the test is skipped,
saying so, when neither exists."""
import ctypes
import os
from pathlib import Path

import numpy as np
import pytest

import cgp
from cgp import sample

ROOT = Path(__file__).resolve().parents[2]
LIB = Path(os.environ.get("CGP_RUNTIME_LIB", ROOT / "build-runtime" / "libcgp" / "libcgp_runtime.so"))


class Err(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("msg", ctypes.c_char * 256)]


@pytest.fixture(scope="module")
def rt():
    if not LIB.exists():
        pytest.skip(f"no engine runtime at {LIB} (make test-runtime builds it; or set CGP_RUNTIME_LIB)")
    lib = ctypes.CDLL(str(LIB))
    P = ctypes.c_void_p
    lib.cgp_style_load_memory.argtypes = [ctypes.c_char_p, ctypes.c_size_t, P, ctypes.POINTER(P), ctypes.POINTER(Err)]
    lib.cgp_face_load.argtypes = [ctypes.c_char_p, P, ctypes.POINTER(P), ctypes.POINTER(Err)]
    lib.cgp_editor_create_face.argtypes = [P, P, P, P, ctypes.POINTER(P), ctypes.POINTER(Err)]
    lib.cgp_editor_edit_sequence.argtypes = [P, ctypes.c_int64, ctypes.c_size_t, P, P, P, P, P, ctypes.c_int,
                                             ctypes.POINTER(Err)]
    lib.cgp_editor_n_vertices.restype = ctypes.c_size_t
    lib.cgp_editor_n_vertices.argtypes = [P]
    for f in ("cgp_editor_destroy", "cgp_face_destroy", "cgp_style_destroy"):
        getattr(lib, f).argtypes = [P]
    return lib


def test_python_equals_runtime(rt, tmp_path):
    F = 30
    seq = sample.sequence(0, frames=F)
    s = cgp.EditSession(seq)
    wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
    for f in range(0, F, 10):
        s.edit(f, seq.markers[f] + wave)
    style = s.learn(max_iter=40)
    face = cgp.Face((seq.rest_vertices, seq.faces), seq.marker_vertices, style=style)
    face.save(tmp_path / "head.cgpf")
    m_py, v_py, c_py, _ = cgp.Editor(style, face=face).edit_sequence(seq.markers, mesh=True)

    e = Err()
    st, fc, ed = ctypes.c_void_p(), ctypes.c_void_p(), ctypes.c_void_p()
    data = style.to_bytes()
    assert rt.cgp_style_load_memory(data, len(data), None, ctypes.byref(st), ctypes.byref(e)) == 0, e.msg
    assert rt.cgp_face_load(str(tmp_path / "head.cgpf").encode(), None, ctypes.byref(fc), ctypes.byref(e)) == 0, e.msg
    assert rt.cgp_editor_create_face(st, fc, None, None, ctypes.byref(ed), ctypes.byref(e)) == 0, e.msg
    n = rt.cgp_editor_n_vertices(ed)
    assert n == len(seq.rest_vertices)
    m_in = np.ascontiguousarray(seq.markers, np.float64)
    m_rt = np.empty_like(m_in)
    v_rt = np.empty((F, n, 3))
    c_rt = np.empty(F)
    rc = rt.cgp_editor_edit_sequence(ed, 0, F, m_in.ctypes.data, m_rt.ctypes.data, v_rt.ctypes.data,
                                     c_rt.ctypes.data, None, 0, ctypes.byref(e))
    assert rc == 0, e.msg
    rt.cgp_editor_destroy(ed)
    rt.cgp_face_destroy(fc)
    rt.cgp_style_destroy(st)
    assert np.abs(m_py - seq.markers).max() > 1e-6  # the style edits
    np.testing.assert_array_equal(m_rt, m_py)
    np.testing.assert_array_equal(v_rt, v_py)
    np.testing.assert_array_equal(c_rt, c_py)
