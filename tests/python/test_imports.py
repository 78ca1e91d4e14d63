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


# The function-level imports of package modules that stay, each for a stated reason (issue 14: the ~130 that only
# broke cycles are gone). module -> the modules it still imports inside a function.
LAZY_PACKAGE_IMPORTS = {
    "cgp.sequence": {"cgp.formats"},            # Sequence.save delegates to the formats, which import Sequence
    "cgp.results": {"cgp.formats"},             # Result.save likewise (results imports no other module of cgp)
    "cgp.rig": {"cgp.formats.rig_file"},        # Rig.save likewise: rig_file (and gltf, blendshapes) import Rig
    "cgp.studio": {"cgp.studio.app"},           # app imports starlette, an optional extra checked first
}


def _function_level_package_imports(path, module):
    import ast
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level and id(node) not in top:
            base = package.split(".")[:len(package.split(".")) - node.level + 1]
            found.add(".".join(base + ([node.module] if node.module else [])))
        elif isinstance(node, ast.Import) and id(node) not in top:
            found.update(a.name for a in node.names if a.name.split(".")[0] == "cgp")
    return found


def test_no_function_level_imports_left_that_only_broke_cycles():
    import pathlib
    root = pathlib.Path(cgp.__file__).parent
    got = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root.parent).with_suffix("")
        module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        lazy = _function_level_package_imports(path, module)
        if lazy:
            got[module] = lazy
    assert got == LAZY_PACKAGE_IMPORTS
