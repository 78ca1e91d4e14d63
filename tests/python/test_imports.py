"""Every module of the package imports first, alone, in a fresh interpreter (issue 14): an import cycle between
modules (formats <-> sequence <-> rig, pipeline <-> style, cli <-> demo) shows up as an ImportError or a
partially initialised module only when the cycle's other end has not been imported yet, which one shared
interpreter never sees."""
import pkgutil
import subprocess
import sys

import pytest

import cgp

MODULES = ["cgp"] + sorted(m.name for m in pkgutil.walk_packages(cgp.__path__, "cgp."))


def test_the_package_has_its_modules():
    assert len(MODULES) > 30 and "cgp.style" in MODULES and "cgp.formats.edits" in MODULES


@pytest.mark.parametrize("module", MODULES)
def test_module_imports_first_in_a_fresh_interpreter(module):
    r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"import {module} in a fresh interpreter failed:\n{r.stderr}"
