"""Headless tests of the Blender extension, run by `make test-blender` in .venv-blender (PyPI bpy, numpy<2).

The add-on under test is the one in the extension zip (CGP_BLENDER_ZIP, built by `make blender-extension`),
extracted to a temporary folder; without the variable, the sources in blender/cgp_blender/. The cgp package is
the wheel the zip bundles, installed into the venv by the Makefile.
"""

from __future__ import annotations

import os
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy (Blender as a Python module) is not installed: run make test-blender")
import cgp  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 500


@pytest.fixture(scope="session")
def addon_dir(tmp_path_factory) -> Path:
    zpath = os.environ.get("CGP_BLENDER_ZIP")
    if not zpath:
        return ROOT / "blender"
    out = tmp_path_factory.mktemp("extension") / "cgp_blender"
    with zipfile.ZipFile(zpath) as z:
        z.extractall(out)
    return out.parent


@pytest.fixture(scope="session")
def addon(addon_dir):
    sys.path.insert(0, str(addon_dir))
    import cgp_blender
    assert Path(cgp_blender.__file__).resolve().is_relative_to(addon_dir.resolve())
    cgp_blender.register()
    yield cgp_blender
    cgp_blender.unregister()


@pytest.fixture(scope="session")
def takes(tmp_path_factory) -> dict:
    """The sample rig, two weight takes on it (seeds 0 and 1) and the seed-0 take as markers on the rest mesh."""
    d = tmp_path_factory.mktemp("takes")
    face = cgp.sample.face(0)
    face.rig.save(d / "rig.npz")
    paths = {"rig": d / "rig.npz"}
    for seed in (0, 1):
        perf = cgp.sample.performance(seed, FRAMES)
        paths[f"weights{seed}"] = d / f"take{seed}.npz"
        np.savez(paths[f"weights{seed}"], weights=perf.weights, names=np.array(perf.names), fps=perf.fps)
    seq = cgp.sample.sequence(0, FRAMES, face=face)
    seq.save(d / "markers.npz")
    paths["markers"] = d / "markers.npz"
    return {k: str(v) for k, v in paths.items()}


@pytest.fixture
def scene(addon):
    """An empty scene with the add-on registered."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene
