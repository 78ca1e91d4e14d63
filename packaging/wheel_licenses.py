#!/usr/bin/env python3
"""Adds the copyright and licence files of every library auditwheel bundled to a repaired wheel.

    wheel_licenses.py WHEEL --prefix CHOLMOD_PREFIX

For each file in <package>.libs/ (auditwheel names them <soname stem>-<hash>.so.N), the original library is
found: in CHOLMOD_PREFIX/lib (packaging/build_cholmod.sh: its licences are in CHOLMOD_PREFIX/licenses) or on
the system through ldconfig, whose Debian package gives /usr/share/doc/<package>/copyright. They go into
cgp/licenses/ with BUNDLED.txt (library -> origin -> licence file) and the LGPL-2.1's text; a bundled library
of unknown origin is an error, so nothing ships without its notice. The wheel is rewritten in place (new
RECORD, written beside it and renamed over it once it reads back).
"""
import argparse
import base64
import hashlib
import os
import re
import subprocess
import sys
import zipfile

LICENSE_DIR = "cgp/licenses"
COMMON_LICENSES = {"LGPL-2.1": "/usr/share/common-licenses/LGPL-2.1"}


def original_name(bundled_name):
    """The file name before auditwheel inserted its hash after the first dot-free part:
    libcholmod-1a2b3c4d.so.3.0.14 -> libcholmod.so.3.0.14, libopenblasp-r0-234bd196.3.21.so -> libopenblasp-r0.3.21.so."""
    return re.sub(r"-[0-9a-f]{8}\.", ".", bundled_name, count=1)


def system_libraries():
    """{file name: path} of every library in the dynamic linker's cache, by the name of the file its soname link
    resolves to (auditwheel copies that file under its own name) and by the soname itself."""
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, check=True).stdout
    libs = {}
    for line in out.splitlines():
        m = re.match(r"\s*(\S+) \(([^)]*)\) => (\S+)", line)
        if m and "x86-64" in m.group(2):
            libs.setdefault(os.path.basename(os.path.realpath(m.group(3))), m.group(3))
            libs.setdefault(m.group(1), m.group(3))
    return libs


def debian_package(path):
    real = os.path.realpath(path)
    for p in (path, real, real.replace("/usr/lib/", "/lib/", 1)):
        r = subprocess.run(["dpkg-query", "-S", p], capture_output=True, text=True)
        if r.returncode == 0:
            pkg = r.stdout.split(":")[0].strip()
            ver = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True,
                                 text=True).stdout.strip()
            return pkg, ver
    return None, None


def record_line(name, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("wheel")
    ap.add_argument("--prefix", required=True, help="the NGPL CHOLMOD build (packaging/build_cholmod.sh)")
    args = ap.parse_args()

    with zipfile.ZipFile(args.wheel) as zf:
        entries = [(i, zf.read(i.filename)) for i in zf.infolist()]
    names = [i.filename for i, _ in entries]
    bundled = sorted(os.path.basename(n) for n in names if re.match(r"[^/]+\.libs/[^/]+\.so", n))
    record = next(n for n in names if n.endswith(".dist-info/RECORD"))

    sys_libs = system_libraries()
    prefix_lib = os.path.join(args.prefix, "lib")
    added = {}
    lines = ["Libraries bundled in cgp.libs/ by auditwheel, where each came from, and its licence file here.",
             "Each is a separate shared library: it can be replaced by another build of the same soname.", ""]
    for b in bundled:
        so = original_name(b)
        if os.path.exists(os.path.join(prefix_lib, so)):
            origin = "SuiteSparse 5.12.0 built with -DNGPL (packaging/build_cholmod.sh)"
            lic_file = so.split(".so")[0] + ".txt"
            lic_path = os.path.join(args.prefix, "licenses", lic_file)
            if not os.path.exists(lic_path):
                sys.exit(f"wheel_licenses: {lic_path} missing for {b}")
            for f in (lic_file, "SuiteSparse-LICENSE.txt"):
                with open(os.path.join(args.prefix, "licenses", f), "rb") as fh:
                    added[f"{LICENSE_DIR}/suitesparse/{f}"] = fh.read()
            lic_names = f"suitesparse/{lic_file} (SuiteSparse as a whole: suitesparse/SuiteSparse-LICENSE.txt)"
        else:
            path = sys_libs.get(so)
            if path is None:
                sys.exit(f"wheel_licenses: cannot find where {b} ({so}) came from")
            pkg, ver = debian_package(path)
            if pkg is None:
                sys.exit(f"wheel_licenses: {path} (bundled as {b}) belongs to no Debian package")
            copyright_file = f"/usr/share/doc/{pkg}/copyright"
            if not os.path.exists(copyright_file):
                sys.exit(f"wheel_licenses: {copyright_file} missing for {b}")
            with open(copyright_file, "rb") as fh:
                added[f"{LICENSE_DIR}/{pkg}.copyright"] = fh.read()
            origin = f"Debian 12 package {pkg} {ver} ({path})"
            lic_names = f"{pkg}.copyright"
        lines.append(f"{b}\n    from: {origin}\n    licence: {lic_names}")
    for short, path in COMMON_LICENSES.items():
        with open(path, "rb") as fh:
            added[f"{LICENSE_DIR}/{short}.txt"] = fh.read()
    lines.append("\nThe LGPL-2.1 libraries' source: SuiteSparse at http://deb.debian.org/debian/pool/main/s/suitesparse/"
                 ", the others at http://deb.debian.org/debian/pool/main/ under their source package's name.")
    added[f"{LICENSE_DIR}/BUNDLED.txt"] = ("\n".join(lines) + "\n").encode()

    out = args.wheel + ".part"
    rec_lines = []
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zo:
        for info, data in entries:
            if info.filename == record or info.filename.startswith(LICENSE_DIR + "/"):
                continue
            zo.writestr(info, data)
            if not info.is_dir():             # RECORD lists files only
                rec_lines.append(record_line(info.filename, data))
        for name, data in sorted(added.items()):
            info = zipfile.ZipInfo(name, date_time=entries[0][0].date_time)
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zo.writestr(info, data)
            rec_lines.append(record_line(name, data))
        rec_lines.append(f"{record},,")
        zo.writestr(record, "\n".join(rec_lines) + "\n")
    with zipfile.ZipFile(out) as zc:          # verify before replacing the wheel
        bad = zc.testzip()
        if bad is not None or record not in zc.namelist():
            os.remove(out)
            sys.exit(f"wheel_licenses: the rewritten wheel does not read back ({bad})")
    os.replace(out, args.wheel)
    print(f"wheel_licenses: {len(bundled)} bundled libraries, {len(added)} licence files in {LICENSE_DIR}/")


if __name__ == "__main__":
    main()
