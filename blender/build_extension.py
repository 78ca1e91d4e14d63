"""Build the Blender extension zip: blender/cgp_blender/ with the wheels it needs (cgp first, then e.g.
ezc3d for C3D takes) in wheels/ and their names in the manifest's `wheels` field. Written to a temporary file,
read back and checked, then renamed over the target.

    python3 blender/build_extension.py OUT.zip CGP_WHEEL [OTHER_WHEEL ...]
"""

from __future__ import annotations

import os
import sys
import tomllib
import zipfile
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "cgp_blender"
PLACEHOLDER = '["@WHEELS@"]'


def files_of(source: Path):
    for path in sorted(source.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            yield path


def build(out: Path, wheels: list[Path]) -> None:
    if not wheels or not wheels[0].name.startswith("cgp-"):
        raise SystemExit("build_extension: the first wheel must be cgp's")
    for wheel in wheels:
        if not wheel.is_file() or wheel.suffix != ".whl":
            raise SystemExit(f"build_extension: {wheel} is not a wheel file")
    manifest = (SOURCE / "blender_manifest.toml").read_text()
    if PLACEHOLDER not in manifest:
        raise SystemExit("build_extension: blender_manifest.toml has no wheels placeholder")
    listed = ", ".join(f'"./wheels/{w.name}"' for w in wheels)
    manifest = manifest.replace(PLACEHOLDER, f"[{listed}]")
    tmp = out.with_name(out.name + ".tmp")
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for path in files_of(SOURCE):
            rel = path.relative_to(SOURCE).as_posix()
            if rel == "blender_manifest.toml":
                z.writestr(rel, manifest)
            else:
                z.write(path, rel)
        for wheel in wheels:
            z.write(wheel, f"wheels/{wheel.name}")
    with zipfile.ZipFile(tmp) as z:  # verify before the rename: readable, manifest valid, wheel listed inside
        if z.testzip() is not None:
            raise SystemExit(f"build_extension: {tmp} is damaged")
        listed = tomllib.loads(z.read("blender_manifest.toml").decode())["wheels"]
        missing = [w for w in listed if w.removeprefix("./") not in z.namelist()]
        if missing:
            raise SystemExit(f"build_extension: the manifest lists {missing} but the zip lacks them")
    os.replace(tmp, out)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, bundles {', '.join(w.name for w in wheels)})")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    build(Path(sys.argv[1]), [Path(a) for a in sys.argv[2:]])
