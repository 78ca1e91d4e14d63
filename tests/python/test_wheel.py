"""The manylinux wheel (`make wheel`, packaging/build_wheel.sh) installs and runs outside the checkout, needs
nothing from the system beyond the manylinux policy, and bundles no GPL-only CHOLMOD code.

The wheel is built once per session into a temporary dist/ (CGP_WHEEL=path.whl tests an existing one; the
NGPL CHOLMOD and scikit-build's build-dir are cached in CGP_WHEEL_CACHE, default ~/.cache/cgp-wheel, so a
rebuild is incremental). It is installed into fresh virtual environments (numpy and the `files` extra from
the package index) and run there with LD_LIBRARY_PATH empty, PYTHONPATH unset, the working directory outside
the checkout and `python -I`, so neither the checkout nor the development venv can be what gets imported.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHECK_SYMBOLS = ROOT / "tests" / "licence" / "check_symbols.py"
# glibc's dynamic loader: part of libc, which every manylinux policy assumes (auditwheel skips it the same way)
GLIBC_LOADER = {"ld-linux-x86-64.so.2"}
SYSTEM_CHOLMOD = Path("/usr/lib/x86_64-linux-gnu/libcholmod.so.3")


def _run(argv, cwd, env=None, timeout=900, check=True):
    r = subprocess.run([str(a) for a in argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, argv))} exited {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


def _clean_env(venv):
    """The environment of a user with only this venv: no LD_LIBRARY_PATH, PYTHONPATH or development venv."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "LD_PRELOAD", "CGP_DEBUG")}
    env["LD_LIBRARY_PATH"] = ""
    env["PATH"] = f"{venv}/bin:/usr/bin:/bin"
    env["VIRTUAL_ENV"] = str(venv)
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.fixture(scope="session")
def wheel(tmp_path_factory):
    given = os.environ.get("CGP_WHEEL")
    if given:
        return Path(given)
    dist = tmp_path_factory.mktemp("dist")
    env = dict(os.environ, CGP_WHEEL_DIST=str(dist))
    _run([ROOT / "packaging" / "build_wheel.sh", sys.executable], ROOT, env=env, timeout=1800)
    (w,) = dist.glob("cgp-*.whl")
    return w


def _fresh_venv(tmp_path_factory, name, wheel, spec):
    """A new venv (the interpreter the development venv was made from) with `spec` installed from the wheel."""
    d = tmp_path_factory.mktemp(name)
    venv = d / "venv"
    base = Path(sys.base_prefix) / "bin" / "python3"
    _run([base, "-m", "venv", venv], d)
    _run([venv / "bin" / "python", "-m", "pip", "install", "-q", "--disable-pip-version-check", spec], d,
         env=_clean_env(venv))
    work = d / "work"
    work.mkdir()
    return venv, work


@pytest.fixture(scope="session")
def base_venv(tmp_path_factory, wheel):
    """The wheel alone (numpy only): a plain `pip install cgp`."""
    return _fresh_venv(tmp_path_factory, "venv-base", wheel, str(wheel))


@pytest.fixture(scope="session")
def files_venv(tmp_path_factory, wheel):
    """The wheel with its `files` extra (ezc3d, pygltflib), what `cgp demo` needs."""
    return _fresh_venv(tmp_path_factory, "venv-files", wheel, f"cgp[files] @ {wheel.as_uri()}")


def _python(venv, work, code, timeout=900, check=True):
    return _run([venv / "bin" / "python", "-I", "-c", code], work, env=_clean_env(venv), timeout=timeout,
                check=check)


def _readme_five_lines():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python in five lines", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_wheel_name_and_contents(wheel, capsys):
    m = re.fullmatch(r"cgp-[0-9.]+-cp3\d+-cp3\d+-manylinux_(\d+)_(\d+)_x86_64\.whl", wheel.name)
    assert m, f"{wheel.name} has no manylinux tag"
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        bundled_txt = zf.read("cgp/licenses/BUNDLED.txt").decode()
    # the studio page, the extension, the project's licence and the notices of what is bundled
    for f in ("cgp/studio/static/app.js", "cgp/studio/static/index.html", "cgp/licenses/LGPL-2.1.txt"):
        assert f in names, f
    assert any(re.fullmatch(r"cgp/_cgp\.cpython-3\d+-x86_64-linux-gnu\.so", n) for n in names)
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    libs = sorted(Path(n).name for n in names if n.startswith("cgp.libs/") and ".so" in n)
    assert any(n.startswith("libcholmod-") for n in libs), libs
    for lib in libs:                              # every bundled library has its origin and licence listed
        assert lib in bundled_txt, lib
    with capsys.disabled():
        print(f"\n[wheel] {wheel.name}: {wheel.stat().st_size / 2**20:.1f} MiB, bundles {', '.join(libs)}")


def _policy(tag):
    import auditwheel
    policies = json.loads((Path(auditwheel.__file__).parent / "policy" / "manylinux-policy.json").read_text())
    return next(p for p in policies if p["name"] == tag)


def _wheel_policy(wheel):
    return _policy(re.search(r"manylinux_\d+_\d+", wheel.name).group(0))


def test_auditwheel_show_finds_the_wheel_consistent_with_its_tag(wheel):
    r = _run([sys.executable, "-m", "auditwheel", "show", wheel], wheel.parent)
    out = " ".join(r.stdout.split())
    tag = re.search(r"manylinux_\d+_\d+_x86_64", wheel.name).group(0)
    assert f'consistent with the following platform tag: "{tag}"' in out, out
    assert "external shared libraries are required" not in out, out


def test_dt_needed_stays_inside_the_policy_or_the_wheel(wheel, tmp_path):
    """Every DT_NEEDED of every ELF file in the wheel is a library the wheel bundles or one the manylinux
    policy of its tag lets it take from the system; RPATHs are relative to the file ($ORIGIN)."""
    from elftools.elf.dynamic import DynamicSection
    from elftools.elf.elffile import ELFFile

    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(tmp_path)
    allowed = set(_wheel_policy(wheel)["lib_whitelist"]) | GLIBC_LOADER
    elves = [p for p in tmp_path.rglob("*.so*") if p.is_file() and p.read_bytes()[:4] == b"\x7fELF"]
    bundled = {p.name for p in elves if p.parent.name == "cgp.libs"}
    assert len(elves) >= 2 and bundled
    outside = []
    for path in elves:
        with open(path, "rb") as f:
            dyn = next(s for s in ELFFile(f).iter_sections() if isinstance(s, DynamicSection))
            for tag_ in dyn.iter_tags():
                if tag_.entry.d_tag == "DT_NEEDED" and tag_.needed not in bundled | allowed:
                    outside.append(f"{path.name} needs {tag_.needed}")
                if tag_.entry.d_tag in ("DT_RPATH", "DT_RUNPATH"):
                    path_list = getattr(tag_, "rpath", None) or getattr(tag_, "runpath", "")
                    for entry in path_list.split(":"):
                        assert entry.startswith("$ORIGIN"), f"{path.name}: absolute RPATH entry {entry}"
    assert not outside, outside


def test_no_bundled_library_holds_gpl_only_cholmod_code(wheel, tmp_path):
    include = "/usr/include/suitesparse"
    if not Path(include, "cholmod_supernodal.h").exists():
        pytest.fail("CHOLMOD's headers (libsuitesparse-dev) are needed to derive the GPL-only names")
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(tmp_path)
    files = sorted(str(p) for p in tmp_path.rglob("*.so*") if p.is_file())
    # --gpl-only: the bundled libnlopt still holds NLopt's LGPL luksan code (shipped as its own shared library,
    # replaceable; libcgp calls none of it, see THIRD-PARTY.md), which LGPL allows; GPL-only code it does not.
    r = _run([sys.executable, CHECK_SYMBOLS, "--gpl-only", "--cholmod-include", include, *files], tmp_path,
             check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"checked \d+ file", r.stdout)
    # ... and the full check does see that LGPL code in the bundled libnlopt (the check looks at bundled files)
    nlopt = [f for f in files if "libnlopt" in Path(f).name]
    if nlopt:
        r = _run([sys.executable, CHECK_SYMBOLS, "--cholmod-include", include, *nlopt], tmp_path, check=False)
        assert r.returncode == 1 and "luksan" in r.stdout, r.stdout + r.stderr
    # The control: the same check on Debian's libcholmod.so.3 (all modules) finds the GPL-2+ code.
    if SYSTEM_CHOLMOD.exists():
        r = _run([sys.executable, CHECK_SYMBOLS, "--cholmod-include", include, SYSTEM_CHOLMOD], tmp_path,
                 check=False)
        assert r.returncode == 1 and "GPL-2+" in r.stdout + r.stderr, r.stdout + r.stderr


def _soname(path):
    from elftools.elf.dynamic import DynamicSection
    from elftools.elf.elffile import ELFFile
    with open(path, "rb") as f:
        for sec in ELFFile(f).iter_sections():
            if isinstance(sec, DynamicSection):
                for t in sec.iter_tags():
                    if t.entry.d_tag == "DT_SONAME":
                        return t.soname
    return Path(path).name


def test_import_loads_only_the_wheels_libraries(wheel, base_venv):
    """In the fresh venv, `import cgp` and a factorisation load CHOLMOD & co. from the wheel: every shared
    library that cgp brings into the process (mapped after the interpreter, its C stdlib modules and numpy)
    is inside the venv or, by its soname, one the manylinux policy lets it take from the system."""
    venv, work = base_venv
    code = textwrap.dedent(f"""
        import sys
        def mapped():
            return {{l.split()[-1] for l in open('/proc/self/maps') if '.so' in l.split()[-1]}}
        import bz2, lzma, zlib, ctypes, json, zipfile, hashlib, numpy as np   # the baseline: not cgp's doing
        before = mapped()
        import cgp
        assert cgp.__file__.startswith({str(venv)!r}), cgp.__file__
        assert not any(p.startswith({str(ROOT)!r}) for p in sys.path), sys.path
        seq = cgp.sample.sequence(seed=0, frames=20)
        d = cgp.ThinShellDeformer(seq.mesh_vertices, seq.faces, seq.marker_vertices)
        import sysconfig
        print('stdlib', sysconfig.get_config_var('DESTSHARED'))
        print('\\n'.join(sorted(mapped() - before)))
    """)
    r = _python(venv, work, code)
    # the interpreter's own C stdlib modules (lib-dynload, DESTSHARED) that cgp imports are the interpreter's, not cgp's
    stdlib = next(l.split(" ", 1)[1] for l in r.stdout.splitlines() if l.startswith("stdlib "))
    libs = [l for l in r.stdout.splitlines() if l.startswith("/") and not l.startswith(stdlib + "/")]
    allowed = set(_wheel_policy(wheel)["lib_whitelist"]) | GLIBC_LOADER
    foreign = [l for l in libs if not l.startswith(str(venv)) and _soname(l) not in allowed]
    assert not foreign, foreign
    assert any("/cgp.libs/libcholmod-" in l for l in libs), libs
    assert any("/cgp.libs/libnlopt-" in l for l in libs), libs


def test_bundled_cholmod_deforms_like_the_development_build(base_venv, tmp_path):
    """The same deformation (solve mode: CHOLMOD's analyse with AMD and METIS, simplicial factorisation and
    solves) through the wheel's bundled NGPL CHOLMOD and through the development build on the system's
    CHOLMOD agrees to round-off, and moves the handles where they were asked to go."""
    import numpy as np
    import cgp

    venv, work = base_venv
    seq = cgp.sample.sequence(seed=0, frames=3)
    V, F, h = seq.mesh_vertices, seq.faces, seq.marker_vertices
    scale = float(np.ptp(V, axis=0).max())
    target = V[h] + 0.02 * scale * np.sin(np.arange(h.size * 3, dtype=float)).reshape(-1, 3)
    np.savez(tmp_path / "in.npz", V=V, F=F, h=h, target=target)
    code = textwrap.dedent(f"""
        import numpy as np, cgp
        z = np.load({str(tmp_path / "in.npz")!r})
        d = cgp.ThinShellDeformer(z["V"], z["F"], z["h"], mode="solve", dtype="float64")
        np.save({str(tmp_path / "wheel.npy")!r}, np.asarray(d.deform(z["target"]), dtype=np.float64))
    """)
    _python(venv, work, code)
    from_wheel = np.load(tmp_path / "wheel.npy")
    dev = np.asarray(cgp.ThinShellDeformer(V, F, h, mode="solve", dtype="float64").deform(target), dtype=np.float64)
    assert from_wheel.shape == V.shape
    np.testing.assert_allclose(from_wheel, dev, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(from_wheel[h], target, rtol=0, atol=1e-6 * scale)
    assert np.abs(from_wheel - V).max() > 1e-3 * scale     # it did move the surface


def test_readme_five_line_example_in_a_fresh_venv(base_venv):
    venv, work = base_venv
    code = _readme_five_lines() + textwrap.dedent("""
        import numpy as np
        print("markers", result.markers.shape, bool(np.isfinite(result.markers).all()))
        back = cgp.StyleModel.load("sadder.cgp")
        print("loaded", type(back).__name__)
    """)
    r = _python(venv, work, code)
    assert "markers (500, " in r.stdout and "True" in r.stdout, r.stdout
    assert "loaded StyleModel" in r.stdout
    assert (work / "sadder.cgp").stat().st_size > 0


def _one_line(r, extra, command):
    assert r.returncode == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"cgp {command}: ") and f"pip install 'cgp[{extra}]'" in lines[0], lines[0]


def test_missing_extras_in_the_plain_install(base_venv):
    """The base install has no extra: each command that needs one names it in one line, exits 1 and writes
    nothing."""
    venv, work = base_venv
    env = _clean_env(venv)
    r = _python(venv, work, "import importlib.util as u; print([m for m in ('ezc3d', 'pygltflib', 'moderngl', "
                            "'starlette', 'dask') if u.find_spec(m)])")
    assert r.stdout.strip() == "[]", "the plain install has extras installed: " + r.stdout
    _python(venv, work, "import cgp; cgp.sample.sequence(seed=0, frames=30).save('talk.npz')")
    cgp_bin = venv / "bin" / "cgp"
    cases = [(["convert", "talk.npz", "out.c3d"], "files", "convert", "out.c3d"),
             (["convert", "talk.npz", "out.glb"], "files", "convert", "out.glb"),
             (["demo", "--no-render", "--frames", "30", "--out", "demo-out"], "files", "demo", "demo-out"),
             (["render", "talk.npz", "-o", "v.mp4"], "render", "render", "v.mp4"),
             (["studio", "talk.npz"], "studio", "studio", None),
             (["batch", "style.cgp", "talk.npz", "--out", "batch-out"], "batch", "batch", "batch-out")]
    for argv, extra, command, output in cases:
        r = _run([cgp_bin, *argv], work, env=env, timeout=300, check=False)
        _one_line(r, extra, command)
        if output:
            assert not (work / output).exists(), f"cgp {' '.join(argv)} wrote {output} before refusing"
    # and the core works without extras
    r = _run([cgp_bin, "info", "talk.npz"], work, env=env, timeout=300)
    assert "30" in r.stdout


def test_demo_no_render_in_a_fresh_venv(files_venv):
    venv, work = files_venv
    r = _run([venv / "bin" / "cgp", "demo", "--no-render", "--out", "demo-out"], work, env=_clean_env(venv),
             timeout=1200)
    out = work / "demo-out"
    written = sorted(p.name for p in out.iterdir())
    assert any(n.endswith(".glb") for n in written) and any(n.endswith(".npz") for n in written), written
    assert any(n.endswith(".cgp") for n in written), written
    # the glb the demo wrote reads back with the installed pygltflib, with the take's rate in asset.extras
    glb = next(out / n for n in written if n.endswith(".glb"))
    r = _python(venv, work, f"import pygltflib; g = pygltflib.GLTF2().load({str(glb)!r}); print(g.asset.extras)")
    assert "fps" in r.stdout
