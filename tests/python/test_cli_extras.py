"""A command that needs a missing optional extra says which one in one line and exits 1 before writing anything.

Each case runs the real `cgp` entry point in a subprocess whose import of the extra's module fails
(sys.modules[name] = None makes `import name` raise ImportError), as in a plain `pip install cgp`.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

import cgp

ROOT = Path(__file__).resolve().parents[2]


def run_without(modules, argv, cwd):
    code = ("import sys\n"
            f"for m in {list(modules)!r}: sys.modules[m] = None\n"
            "from cgp.cli import main\n"
            f"sys.exit(main({list(argv)!r}))\n")
    env = dict(os.environ, CGP_DEBUG="")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    d = tmp_path_factory.mktemp("extras")
    cgp.sample.sequence(0, 40).save(d / "talk.npz")
    return d


def _one_line_naming(result, extra, command):
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"cgp {command}: ")
    assert f"needs the '{extra}' extra: pip install 'cgp[{extra}]'" in lines[0]
    return lines[0]


@pytest.mark.parametrize("out,module", [("x.c3d", "ezc3d"), ("x.glb", "pygltflib")])
def test_convert_to_a_format_of_the_files_extra(take, out, module):
    r = run_without([module], ["convert", str(take / "talk.npz"), str(take / out)], take)
    line = _one_line_naming(r, "files", "convert")
    assert f"writing {Path(out).suffix}" in line
    assert not (take / out).exists()


def test_reading_a_c3d_without_ezc3d(take):
    cgp.sample.sequence(0, 10, mesh=None).save(take / "t.c3d")
    r = run_without(["ezc3d"], ["info", str(take / "t.c3d")], take)
    assert "reading .c3d" in _one_line_naming(r, "files", "info")


def test_demo_refuses_before_its_first_output(take):
    out = take / "demo-no-gltf"
    r = run_without(["pygltflib"], ["demo", "--frames", "30", "--no-render", "--out", str(out)], take)
    _one_line_naming(r, "files", "demo")
    assert not out.exists()
    out = take / "demo-no-gl"
    r = run_without(["moderngl"], ["demo", "--frames", "30", "--out", str(out)], take)
    assert "--no-render" in _one_line_naming(r, "render", "demo")
    assert not out.exists()


def test_render_and_studio(take):
    r = run_without(["imageio_ffmpeg"], ["render", str(take / "talk.npz"), "-o", str(take / "v.mp4")], take)
    _one_line_naming(r, "render", "render")
    assert not (take / "v.mp4").exists()
    r = run_without(["starlette"], ["studio", str(take / "talk.npz")], take)
    _one_line_naming(r, "studio", "studio")


def test_edit_output_needs_files(take):
    import json
    (take / "e.json").write_text(json.dumps({"5": {"brow_inner_L": [0, 2, 0]}}))
    r = run_without(["pygltflib"], ["edit", str(take / "talk.npz"), "--edits", str(take / "e.json"),
                                    "-o", str(take / "e.glb")], take)
    _one_line_naming(r, "files", "edit")
    assert not (take / "e.glb").exists()


def test_all_extra_is_the_union_of_the_others():
    tomllib = pytest.importorskip("tomllib")
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    union = {r for name, reqs in extras.items() if name not in ("all", "test") for r in reqs}
    assert set(extras["all"]) == union
    # every module cgp._extras names belongs to the extra it names
    from cgp._extras import MODULE_EXTRA
    dist = {"PIL": "pillow", "imageio_ffmpeg": "imageio-ffmpeg", "distributed": "dask[distributed]",
            "dask": "dask[distributed]"}
    for module, extra in MODULE_EXTRA.items():
        names = {r.split(">")[0].split("=")[0].lower() for r in extras[extra]}
        assert dist.get(module, module).lower() in names, (module, extra)
    readme = (ROOT / "README.md").read_text()
    for name in ("files", "render", "studio", "batch", "all"):
        assert f"cgp[{name}]" in readme
