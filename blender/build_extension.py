"""Build the Blender extension zip: blender/cgp_blender/ with the cgp wheel in wheels/ and its name in the
manifest's `wheels` field. Written to a temporary file, read back and checked, then renamed over the target.

    python3 blender/build_extension.py WHEEL OUT.zip
"""

from __future__ import annotations

import os
import sys
import tomllib
import zipfile
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "cgp_blender"
PLACEHOLDER = "@CGP_WHEEL@"


def files_of(source: Path):
    for path in sorted(source.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            yield path


def build(wheel: Path, out: Path) -> None:
    if not wheel.is_file() or not wheel.name.startswith("cgp-") or wheel.suffix != ".whl":
        raise SystemExit(f"build_extension: {wheel} is not a cgp wheel")
    manifest = (SOURCE / "blender_manifest.toml").read_text()
    if PLACEHOLDER not in manifest:
        raise SystemExit("build_extension: blender_manifest.toml has no wheels placeholder")
    manifest = manifest.replace(PLACEHOLDER, f"./wheels/{wheel.name}")
    tmp = out.with_name(out.name + ".tmp")
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for path in files_of(SOURCE):
            rel = path.relative_to(SOURCE).as_posix()
            if rel == "blender_manifest.toml":
                z.writestr(rel, manifest)
            else:
                z.write(path, rel)
        z.write(wheel, f"wheels/{wheel.name}")
    with zipfile.ZipFile(tmp) as z:  # verify before the rename: readable, manifest valid, wheel listed inside
        if z.testzip() is not None:
            raise SystemExit(f"build_extension: {tmp} is damaged")
        listed = tomllib.loads(z.read("blender_manifest.toml").decode())["wheels"]
        missing = [w for w in listed if w.removeprefix("./") not in z.namelist()]
        if missing:
            raise SystemExit(f"build_extension: the manifest lists {missing} but the zip lacks them")
    os.replace(tmp, out)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, bundles {wheel.name})")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    build(Path(sys.argv[1]), Path(sys.argv[2]))
