#!/usr/bin/env python3
"""Fails when a built library references a symbol of a forbidden module of a dependency (CHOLMOD's GPL-only
modules; NLopt's LGPL luksan algorithms, which libcgp replaced by its own L-BFGS).

    check_symbols.py [--cholmod-include DIR] [--expect-violation NAME] FILE...
    check_symbols.py [--cholmod-include DIR] --emit-trap OUT.c

FILE: static archives, objects or shared objects (libcgp.a, the Python extension _cgp*.so). Every symbol they
name (undefined ones: what they call; defined ones: what they would carry if such code were linked in
statically) is looked up with nm and compared with FORBIDDEN_MODULES. Exit 0 when none is found, 1 with one
line per offending symbol otherwise. --expect-violation NAME inverts this for the negative control: exit 0 only
when NAME, and nothing else, is found.

--emit-trap writes a C source defining every forbidden function as one that prints "forbidden <module>
(<licence>) function <name> was called" and exits 86. Preloaded (LD_PRELOAD) into a test, it catches calls made *inside*
the dependency at run time (CHOLMOD's analyse and factorise call Supernodal code through the PLT when
Common->supernodal is not CHOLMOD_SIMPLICIAL), which no symbol table shows.

The names are derived, not typed: CHOLMOD declares each module's functions in its own header, and Debian's
copyright file for libcholmod3 lists these headers (and the modules' sources) as GPL-2+, while Core,
Cholesky, Check and Partition are LGPL-2.1+. To forbid more, add a module to FORBIDDEN_MODULES: a header to
derive names from, or an explicit tuple of names.
"""
import argparse
import os
import re
import subprocess
import sys

# (module, licence, header in the CHOLMOD include directory or None, explicit names)
FORBIDDEN_MODULES = [
    ("CHOLMOD Supernodal", "GPL-2+", "cholmod_supernodal.h", ()),
    ("CHOLMOD MatrixOps", "GPL-2+", "cholmod_matrixops.h", ()),
    ("CHOLMOD Modify", "GPL-2+", "cholmod_modify.h", ()),
    ("CHOLMOD GPU", "GPL-2+", "cholmod_gpu.h", ()),
    # NLopt's luksan algorithms (NLOPT_LD_LBFGS, NLOPT_LD_VAR1/2, NLOPT_LD_TNEWTON*) are LGPL-2.1+: the GP fit
    # uses libcgp's own L-BFGS (lbfgs.c). Their drivers, exported by libnlopt.so.0 and called through its PLT.
    ("NLopt luksan", "LGPL-2.1+", None, ("luksan_plis", "luksan_plip", "luksan_pnet")),
]
# Names that must come out of the headers: if a CHOLMOD release moved or renamed them, the derivation is
# wrong and the check would pass vacuously, so it stops instead.
MUST_DERIVE = ("cholmod_l_super_numeric", "cholmod_l_super_symbolic", "cholmod_l_super_lsolve",
               "cholmod_l_ssmult", "cholmod_l_submatrix", "cholmod_l_scale", "cholmod_l_sdmult",
               "cholmod_l_updown", "cholmod_l_rowadd", "cholmod_l_rowdel", "cholmod_super_numeric",
               "cholmod_ssmult")
TRAP_EXIT = 86


def default_include():
    for d in ("/usr/include/suitesparse", "/usr/local/include/suitesparse", "/usr/include", "/usr/local/include"):
        if os.path.exists(os.path.join(d, "cholmod_supernodal.h")):
            return d
    return None


def header_functions(path):
    """Names of the functions a C header declares (comments removed; a name followed by '(')."""
    with open(path, encoding="utf-8", errors="replace") as f:
        text = f.read()
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    return set(re.findall(r"\b(cholmod_\w+)\s*\(", text))


def forbidden_names(include_dir):
    """{symbol: (module, licence)} for every module of FORBIDDEN_MODULES."""
    names = {}
    for module, licence, header, explicit in FORBIDDEN_MODULES:
        found = set(explicit)
        if header:
            path = os.path.join(include_dir, header)
            if not os.path.exists(path):
                sys.exit(f"check_symbols: {path} not found (the {module} header; pass --cholmod-include)")
            found |= header_functions(path)
        if not found:
            sys.exit(f"check_symbols: no function names found for {module}")
        for n in found:
            names[n] = (module, licence)
    missing = [n for n in MUST_DERIVE if n not in names]
    if missing:
        sys.exit("check_symbols: the headers no longer declare " + ", ".join(missing) + "; fix the derivation")
    return names


def symbols(path):
    """{name: nm type letter} of the regular and the dynamic symbol table of path (versions stripped)."""
    out = {}
    tables = [["nm", "-P", "-A", path]]
    if not path.endswith((".a", ".o")):
        tables.append(["nm", "-D", "-P", "-A", path])
    ran = False
    for cmd in tables:
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0 and "no symbols" not in r.stderr:
            continue
        ran = True
        for line in r.stdout.splitlines():
            # "file[member]: name type value size" (-A prefixes the file name)
            parts = line.split(": ", 1)[-1].split()
            if len(parts) >= 2:
                name = parts[0].split("@")[0]
                out[name] = "U" if "U" in (parts[1], out.get(name)) else parts[1]
    if not ran:
        sys.exit(f"check_symbols: nm could not read {path}")
    return out


def emit_trap(names, out_path):
    lines = ["/* Generated by tests/licence/check_symbols.py --emit-trap: every function of a forbidden module, */",
             "/* defined to report the call and exit. Preloaded into tests with LD_PRELOAD. */",
             "#include <stdio.h>", "#include <unistd.h>", "",
             "static void gpl_trap(const char *name, const char *module) {",
             "    fprintf(stderr, \"forbidden %s function %s was called\\n\", module, name);",
             "    fflush(stderr);",
             f"    _exit({TRAP_EXIT});", "}", ""]
    for n in sorted(names):
        module = f"{names[n][0]} ({names[n][1]})"
        lines.append(f"void {n}(void);")
        lines.append(f"void {n}(void) {{ gpl_trap(\"{n}\", \"{module}\"); }}")
    with open(out_path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*")
    ap.add_argument("--cholmod-include", default=None)
    ap.add_argument("--expect-violation", default=None, metavar="NAME")
    ap.add_argument("--emit-trap", default=None, metavar="OUT.c")
    ap.add_argument("--gpl-only", action="store_true",
                    help="check only the GPL-only modules (for libraries shipped dynamically linked, where LGPL "
                         "code such as NLopt's luksan inside a bundled libnlopt is allowed)")
    a = ap.parse_args()
    inc = a.cholmod_include or default_include()
    if not inc:
        sys.exit("check_symbols: CHOLMOD headers not found; pass --cholmod-include")
    names = forbidden_names(inc)
    if a.gpl_only:
        names = {n: ml for n, ml in names.items() if ml[1].startswith("GPL")}
    if a.emit_trap:
        emit_trap(names, a.emit_trap)
        return 0
    if not a.files:
        ap.error("no files to check")
    bad = []
    used = set()
    for path in a.files:
        if not os.path.exists(path):
            sys.exit(f"check_symbols: {path} not found")
        syms = symbols(path)
        used |= {s for s, t in syms.items() if s.startswith("cholmod_") and t == "U"}
        bad += [(path, s) for s in sorted(syms) if s in names]
    print(f"checked {len(a.files)} file(s) against {len(names)} forbidden names "
          f"({', '.join(m for m, lic, *_ in FORBIDDEN_MODULES if not a.gpl_only or lic.startswith('GPL'))})")
    print("CHOLMOD functions called: " + (" ".join(sorted(used)) or "(none)"))
    for path, s in bad:
        module, licence = names[s]
        print(f"{path}: {s} is in {module} ({licence})")
    if a.expect_violation:
        ok = [s for _, s in bad] == [a.expect_violation] * len(bad) and bad
        print("negative control " + ("passed: the check finds " if ok else "FAILED: expected exactly ")
              + a.expect_violation)
        return 0 if ok else 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
