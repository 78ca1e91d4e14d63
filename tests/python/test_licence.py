"""Licences (THIRD-PARTY.md): the built Python extension references no GPL-only CHOLMOD function, and the
repository carries the licence files the package metadata points at."""
import pathlib
import shutil
import subprocess
import sys

import pytest

import cgp
from cgp import _cgp

REPO = pathlib.Path(__file__).resolve().parents[2]
CHECK = REPO / "tests" / "licence" / "check_symbols.py"


def test_extension_references_no_gpl_only_cholmod_function():
    if shutil.which("nm") is None:
        pytest.skip("nm (binutils) not found")
    ext = pathlib.Path(_cgp.__file__)
    r = subprocess.run([sys.executable, str(CHECK), str(ext)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    # The check saw the extension's CHOLMOD calls (it is not passing on an empty symbol table).
    assert "cholmod_l_factorize" in r.stdout and "cholmod_l_solve2" in r.stdout, r.stdout


def test_deformer_reports_simplicial_for_every_factor_request():
    V = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [2, 1, 0]]
    F = [[0, 1, 2], [1, 3, 2], [1, 4, 3], [4, 5, 3]]
    for factor in ("auto", "simplicial", "supernodal"):
        for mode in ("solve", "basis"):
            d = cgp.ThinShellDeformer(V, F, [0, 5], mode=mode, factor=factor)
            assert d.info["supernodal"] is False, (factor, mode)


def test_libcgp_sources_use_no_lgpl_nlopt_algorithm():
    """NLopt's luksan algorithms are LGPL-2.1+: the GP fit uses libcgp's own L-BFGS (lbfgs.c) and the solver
    only SLSQP (BSD). No libcgp source or binding names one (the run-time trap in tests/licence catches a call)."""
    import re
    luksan = re.compile(r"NLOPT_L[DN]_(LBFGS|VAR1|VAR2|TNEWTON\w*)\b")
    sources = [p for d in ("libcgp", "bindings") for p in (REPO / d).rglob("*") if p.suffix in (".c", ".h", ".cpp", ".hpp")]
    assert len(sources) > 10
    def code(p):  # comments may name the algorithm (to say it is not used); code may not
        return re.sub(r"//[^\n]*", " ", re.sub(r"/\*.*?\*/", " ", p.read_text(), flags=re.S))
    offenders = [f"{p.relative_to(REPO)}: {m.group(0)}" for p in sources for m in luksan.finditer(code(p))]
    assert offenders == []
    assert luksan.search("nlopt_create(NLOPT_LD_LBFGS, n)")  # the pattern itself catches the old call
    assert "cgp_lbfgs_minimize" in (REPO / "libcgp" / "src" / "gp.c").read_text()


def test_licence_files():
    lic = (REPO / "LICENSE").read_text()
    assert lic.startswith("MIT License")
    third = (REPO / "THIRD-PARTY.md").read_text()
    for dep in ("CHOLMOD", "METIS", "NLopt", "OpenBLAS", "LAPACK", "pybind11", "numpy", "three"):
        assert dep in third, dep
