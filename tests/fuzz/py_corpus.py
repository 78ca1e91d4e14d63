"""The Python-level attack harness (issue 21): mutations of valid files of every format libcgp reads, through
every cgp.load_* and the command line, each input run in a child process with a memory limit (RLIMIT_AS) and
a time limit.

    .venv/bin/python tests/fuzz/py_corpus.py --seconds 50 [--seed 1] [--out build-fuzz/py-corpus]

A run fails on a crash (the child killed by a signal), a hang (no answer within --timeout seconds), or a
traceback that is not one of cgp's error types (cgp.errors.Error and its subclasses; for the command line:
exit code 0 or 1 with at most one line on stderr). Failing inputs are kept under OUT/failures/ with the
target that failed, for a regression test. `make test` runs it for a short fixed budget, `make fuzz` longer.

The seed files are written by libcgp's own writers (and pygltflib / ezc3d through them) on the built-in
sample; mutations are byte-level (bit flips, interesting bytes, truncation, insertion, duplication, deletion),
text-level for the text formats (numbers replaced by huge, NaN, negative or malformed values, lines dropped
or repeated, deep nesting, giant cells; JSON leaves replaced or dropped) and structure-level for the containers (npz members re-zipped with a
mutated array so the CRC is right; libcgp's .cgp / .cgpr containers with their CRC-32 recomputed; .glb JSON
fields replaced with hostile values, the binary chunk kept).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import random
import re
import resource
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile

MEMORY_LIMIT = 3 << 30  # bytes of address space per child (numpy + OpenBLAS + the inputs need ~1 GiB)

# --------------------------------------------------------------------------------------------- the child

def _child_targets(base):
    """name -> fn(path) run in the child; `base` holds the valid companion files."""
    import numpy as np
    import cgp
    from cgp import formats as fm

    seq = cgp.load_sequence(base["npz"])

    def cli(*argv):
        def run(path):
            from cgp.cli import main
            out = os.path.join(base["tmp"], "out.npz")
            args = [a.replace("{path}", path).replace("{out}", out) for a in argv]
            err = io.StringIO()
            old, sys.stderr = sys.stderr, err
            try:
                rc = main(args)
            finally:
                sys.stderr = old
            text = err.getvalue().strip()
            if rc not in (0, 1) or (rc == 1 and (not text or "\n" in text)):
                raise AssertionError(f"cgp {argv[0]}: exit {rc}, stderr {text[:500]!r}")
            return f"exit {rc}"
        return run

    def region_model(path):
        m = cgp.RegionModel.load(path)
        m.decode(m.encode(seq.markers[:4]))

    def style(path):
        s = cgp.StyleModel.load(path)
        if s.layout.names == seq.layout.names:
            s.apply(cgp.Sequence(seq.markers[:6], seq.layout, seq.fps))

    def face_file(path):
        f = cgp.load_face(path)
        if f.n_vertices < 100000:
            f.deform(np.zeros((f.n_markers, 3)))

    def layout_json(path):
        fm.with_layout(seq, path)

    def constraints_json(path):
        from cgp.formats._io import read_text
        cgp.constraints_from_json(read_text(path))

    return {
        "sequence.npz": [lambda p: cgp.load_sequence(p), cli("info", "{path}"), cli("convert", "{path}", "{out}")],
        "edits.npz": [lambda p: fm.load_edits(p, seq.layout, seq.n_frames),
                      lambda p: cgp.EditSession(seq).load_edits(p),
                      cli("edit", base["npz"], "--edits", "{path}", "-o", "{out}")],
        "style.cgp": [style, cli("info", "{path}"), cli("transfer", "{path}", base["npz"], "-o", "{out}")],
        "model.cgpr": [region_model],
        "head.cgpf": [face_file],
        "take.c3d": [lambda p: cgp.load_sequence(p), cli("convert", "{path}", "{out}")],
        "markers.csv": [lambda p: cgp.load_sequence(p), cli("info", "{path}")],
        "livelink.csv": [lambda p: fm.read_arkit_csv(p), lambda p: fm.load_weights(p, fps=30.0)],
        "anim.glb": [lambda p: fm.load_glb(p)],
        "face.obj": [lambda p: cgp.read_obj(p)],
        "layout.json": [layout_json, lambda p: cgp.MarkerLayout.from_json(open(p, "rb").read().decode("utf-8",
                                                                                                     "replace")),
                        cli("convert", base["csv"], "{out}", "--layout", "{path}")],
        "constraints.json": [constraints_json,
                             cli("edit", base["npz"], "--edits", base["drags"], "--constraints", "{path}", "-o",
                                 "{out}")],
        "drags.json": [cli("edit", base["npz"], "--edits", "{path}", "-o", "{out}")],
    }


def child_main(base_json: str) -> None:
    """Read jobs {"kind", "target", "path"} from stdin, answer one JSON line each on stdout."""
    import warnings
    warnings.simplefilter("ignore")
    base = json.loads(base_json)
    import cgp.errors
    targets = _child_targets(base)
    out = sys.stdout
    sys.stdout = open(os.devnull, "w")  # the CLI's summaries; the answers go to the real stdout
    for line in sys.stdin:
        job = json.loads(line)
        fn = targets[job["kind"]][job["target"]]
        try:
            res = fn(job["path"])
            answer = {"status": "refused" if res == "exit 1" else "ok", "detail": str(res) if res else ""}
        except cgp.errors.Error as e:
            answer = {"status": "refused", "detail": f"{type(e).__name__}: {str(e)[:200]}"}
        except BaseException as e:  # noqa: BLE001 - what the harness is looking for
            answer = {"status": "bad", "detail": f"{type(e).__name__}: {str(e)[:300]}",
                      "traceback": traceback.format_exc()[-3000:]}
        out.write(json.dumps(answer) + "\n")
        out.flush()


# --------------------------------------------------------------------------------------------- seed files

def make_seeds(folder: str) -> dict:
    """Valid files of every format, written by libcgp's writers; returns kind -> path (plus companions)."""
    import numpy as np
    import cgp
    from cgp import formats as fm
    seq = cgp.sample.sequence(seed=0, frames=24)
    paths = {}

    def p(name):
        paths[name] = os.path.join(folder, name)
        return paths[name]
    seq.save(p("sequence.npz"))
    s = cgp.EditSession(seq)
    s.drag(3, {"brow_inner_L": (0, 2, 0), "brow_inner_R": (0, 2, 0)})
    s.drag(15, {"mouth_corner_L": (0, -1.5, 0)})
    s.save_edits(p("edits.npz"))
    style = s.learn(max_iter=10, ard=False)
    style.save(p("style.cgp"))
    style.region_model.save(p("model.cgpr"))
    g = np.arange(5.0)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    gv = np.c_[grid, 0.1 * np.sin(grid.sum(1))]
    gf = np.array([[r * 5 + c, r * 5 + c + 1, r * 5 + c + 6] for r in range(4) for c in range(4)] +
                  [[r * 5 + c, r * 5 + c + 6, r * 5 + c + 5] for r in range(4) for c in range(4)])
    cgp.Face((gv, gf), [0, 7, 24]).save(p("head.cgpf"))
    small = cgp.Sequence(seq.markers[:8], seq.layout, seq.fps, units="mm")
    small.save(p("take.c3d"))
    small.save(p("markers.csv"))
    names = ["EyeBlinkLeft", "JawOpen", "MouthSmileLeft"]
    rng = np.random.default_rng(0)
    fm.write_arkit_csv(p("livelink.csv"), names, rng.uniform(0, 1, (6, 3)), fps=30.0)
    V = np.repeat(seq.rest_vertices[None, :60], 3, axis=0) + rng.normal(size=(3, 60, 3)) * 0.1
    faces = np.array([[i, i + 1, i + 2] for i in range(40)])
    fm.save_glb(p("anim.glb"), V, faces)
    cgp.write_obj(p("face.obj"), seq.rest_vertices[:60], faces, precision=6)
    with open(p("layout.json"), "w") as f:
        f.write(seq.layout.to_json())
    with open(p("constraints.json"), "w") as f:
        f.write(cgp.constraints_to_json([cgp.KeepSpeech(), cgp.Timeline(0, 12, ease=2)]))
    with open(p("drags.json"), "w") as f:
        json.dump({"follow": "region", "drags": {"3": {"brow_inner_L": [0, 2, 0]}, "15": {"mouth_corner_L": [0, -1, 0]}}},
                  f)
    base = {"npz": paths["sequence.npz"], "csv": paths["markers.csv"], "drags": paths["drags.json"]}
    return paths, base


# --------------------------------------------------------------------------------------------- mutations

INTERESTING_BYTES = (0x00, 0xFF, 0x7F, 0x80, 0x01, 0xFE, 0x41)
HOSTILE_NUMBERS = ("1e160", "-1e160", "1e309", "nan", "-inf", "-1", "0", "-0", "4294967296", "-2147483649",
                   "99999999999999999999", "1.5", "", "\"x\"", "null", "[]", "{}", "true")
TEXT_KINDS = {"markers.csv", "livelink.csv", "face.obj", "layout.json", "constraints.json", "drags.json"}
NPZ_KINDS = {"sequence.npz", "edits.npz"}


def mutate_bytes(data: bytes, rnd: random.Random) -> bytes:
    b = bytearray(data)
    op = rnd.randrange(7)
    n = len(b)
    if n == 0:
        return bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 64)))
    if op == 0:  # bit flips
        for _ in range(rnd.randint(1, 8)):
            i = rnd.randrange(n)
            b[i] ^= 1 << rnd.randrange(8)
    elif op == 1:  # interesting bytes, sometimes a 4-byte run (lengths, counts)
        for _ in range(rnd.randint(1, 4)):
            i = rnd.randrange(n)
            v = rnd.choice(INTERESTING_BYTES)
            for k in range(rnd.choice((1, 4))):
                if i + k < n:
                    b[i + k] = v
    elif op == 2:  # truncation
        b = b[:rnd.randrange(n)]
    elif op == 3:  # insertion of random bytes
        i = rnd.randrange(n)
        b[i:i] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 32)))
    elif op == 4:  # a slice duplicated
        i = rnd.randrange(n)
        j = min(n, i + rnd.randint(1, 256))
        b[i:i] = b[i:j]
    elif op == 5:  # a slice deleted
        i = rnd.randrange(n)
        del b[i:i + rnd.randint(1, 256)]
    else:  # a little-endian 32/64-bit field replaced by an extreme value
        i = rnd.randrange(max(1, n - 8))
        width = rnd.choice((4, 8))
        v = rnd.choice((0, 1, 2 ** (8 * width) - 1, 2 ** (8 * width - 1), 2 ** (8 * width - 1) - 1, n, n + 1))
        b[i:i + width] = v.to_bytes(width, "little")[:len(b[i:i + width])]
    return bytes(b)


_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def mutate_text(data: bytes, rnd: random.Random, kind: str) -> bytes:
    op = rnd.randrange(6)
    if op == 0:  # a number replaced by a hostile value
        nums = list(_NUMBER.finditer(data))
        if nums:
            m = rnd.choice(nums)
            return data[:m.start()] + rnd.choice(HOSTILE_NUMBERS).encode() + data[m.end():]
    lines = data.split(b"\n")
    if op == 1 and len(lines) > 1:
        del lines[rnd.randrange(len(lines))]
        return b"\n".join(lines)
    if op == 2:
        i = rnd.randrange(len(lines))
        lines[i:i] = [lines[i]] * rnd.randint(1, 3)
        return b"\n".join(lines)
    if op == 3:  # deep nesting (JSON) or brackets in text
        depth = rnd.choice((100, 1000, 100_000))
        if kind.endswith(".json"):
            i = data.find(b"[")
            i = i if i >= 0 else data.find(b"{") + 1
            return data[:i] + b"[" * depth + b"1" + b"]" * depth + b"," + data[i:] if rnd.random() < 0.5 else \
                data[:i] + b"[" * depth + data[i:]
        return data + b"[" * depth
    if op == 4:  # a giant cell / token
        i = rnd.randrange(len(data) + 1)
        return data[:i] + b"\"" + b"9" * rnd.choice((1000, 200_000)) + b"\"" + data[i:]
    return mutate_bytes(data, rnd)


def mutate_npz(data: bytes, rnd: random.Random) -> bytes:
    """A member's array changed and the archive re-zipped (so the CRC matches), or a byte-level mutation."""
    import numpy as np
    if rnd.random() < 0.3:
        return mutate_bytes(data, rnd)
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = rnd.choice(sorted(arrays))
    a = arrays[key]
    op = rnd.randrange(8)
    if op == 0:
        del arrays[key]
    elif op == 1 and a.dtype.kind == "f":
        arrays[key] = a * rnd.choice((1e160, -1e300, 0.0, 1e-320))
    elif op == 2 and a.dtype.kind in "fiu" and a.size:
        b = a.astype(np.float64).copy()
        b.flat[rnd.randrange(b.size)] = rnd.choice((np.nan, np.inf, -np.inf, 1e308))
        arrays[key] = b
    elif op == 3:
        arrays[key] = a.reshape(-1)[: max(0, a.size - rnd.randint(0, 3))]
    elif op == 4:
        arrays[key] = np.array(rnd.choice(("x", 7, -1, 2 ** 40, 3.5, "cgp.sequence", "")))
    elif op == 5 and a.dtype.kind in "iu":
        b = a.copy()
        if b.size:
            b.flat[rnd.randrange(b.size)] = rnd.choice((-1, 2 ** 31, 10 ** 6, -(2 ** 62)))
        arrays[key] = b
    elif op == 6:
        arrays[key] = np.zeros((0,) + a.shape[1:], a.dtype) if a.ndim else np.zeros(0)
    else:
        arrays[key] = a.astype(rnd.choice((np.int8, np.float32, np.complex128, "<U4", bool)))
    out = io.BytesIO()
    (np.savez_compressed if rnd.random() < 0.3 else np.savez)(out, **arrays)
    return out.getvalue()


HOSTILE_JSON_VALUES = (-1, -100000, 0, 2, 3, 6, 13, 255, 256, 2 ** 31, 2 ** 53, 10 ** 30, -0.5, 1.5, None, "1",
                       [], {}, True)


def mutate_glb(data: bytes, rnd: random.Random) -> bytes:
    """A numeric field of the GLB's JSON replaced by a hostile value (the binary chunk kept byte for byte)."""
    if rnd.random() < 0.3 or len(data) < 20:
        return mutate_bytes(data, rnd)
    jlen, _ = struct.unpack_from("<II", data, 12)
    try:
        doc = json.loads(data[20:20 + jlen])
    except ValueError:
        return mutate_bytes(data, rnd)
    slots = []

    def walk(node):
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for k, v in items:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                slots.append((node, k))
            else:
                walk(v)
    walk(doc)
    for _ in range(rnd.randint(1, 3)):
        if slots:
            node, k = rnd.choice(slots)
            node[k] = rnd.choice(HOSTILE_JSON_VALUES)
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + data[20 + jlen:]
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


CONTAINER_KINDS = {"style.cgp", "model.cgpr"}


def mutate_container(data: bytes, rnd: random.Random) -> bytes:
    """libcgp's container ("CGPF" ... u32 CRC-32 of everything before it, libcgp/src/serial.h): the body
    mutated and, most of the time, the CRC recomputed so the mutation reaches the section parsers."""
    import zlib
    if len(data) < 8 or rnd.random() < 0.2:
        return mutate_bytes(data, rnd)
    body = mutate_bytes(data[:-4], rnd)
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def mutate_json(data: bytes, rnd: random.Random) -> bytes:
    """A parsed JSON document with a leaf replaced by a hostile value, or a key or list item dropped."""
    doc = json.loads(data)
    slots = []

    def walk(node):
        items = list(node.items()) if isinstance(node, dict) else list(enumerate(node)) \
            if isinstance(node, list) else []
        for k, v in items:
            slots.append((node, k))
            walk(v)
    walk(doc)
    for _ in range(rnd.randint(1, 2)):
        if not slots:
            break
        node, k = rnd.choice(slots)
        if rnd.random() < 0.25:
            with_key = node if isinstance(node, dict) else None
            if with_key is not None and k in with_key:
                del with_key[k]
            elif isinstance(node, list) and k < len(node):
                del node[k]
            slots = []
            walk(doc)
        elif (isinstance(node, dict) and k in node) or (isinstance(node, list) and k < len(node)):
            node[k] = rnd.choice(HOSTILE_JSON_VALUES + (1e160, -1e300, "x" * 10, "", "brow_inner_L", "nan"))
    return json.dumps(doc).encode()


def mutate(kind: str, data: bytes, rnd: random.Random) -> bytes:
    try:  # a structure-level mutation needs a parseable input (an earlier mutation may have broken it)
        if kind in NPZ_KINDS:
            return mutate_npz(data, rnd)
        if kind == "anim.glb":
            return mutate_glb(data, rnd)
        if kind.endswith(".json") and rnd.random() < 0.6:
            return mutate_json(data, rnd)
    except Exception:  # noqa: BLE001 - fall back to bytes
        return mutate_bytes(data, rnd)
    if kind in TEXT_KINDS:
        return mutate_text(data, rnd, kind)
    if kind in CONTAINER_KINDS:
        return mutate_container(data, rnd)
    return mutate_bytes(data, rnd)


# --------------------------------------------------------------------------------------------- the parent

class Child:
    """The child process running jobs, restarted after a crash or a hang."""

    def __init__(self, base: dict, timeout: float):
        self.base, self.timeout = base, timeout
        self.proc = None

    def _start(self):
        def limits():
            resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
            resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONFAULTHANDLER="1")
        self.proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--child", json.dumps(self.base)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     preexec_fn=limits, env=env, text=True, bufsize=1)

    def run(self, job: dict) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        try:
            self.proc.stdin.write(json.dumps(job) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            return self._died()
        ready, _, _ = select.select([self.proc.stdout], [], [], self.timeout)
        if not ready:
            self.kill()
            return {"status": "hang", "detail": f"no answer within {self.timeout} s"}
        line = self.proc.stdout.readline()
        if not line:
            return self._died()
        return json.loads(line)

    def _died(self):
        rc = self.proc.wait()
        err = self.proc.stderr.read()[-3000:]
        self.proc = None
        kind = f"signal {-rc} ({signal.Signals(-rc).name})" if rc < 0 else f"exit {rc}"
        return {"status": "crash", "detail": kind, "traceback": err}

    def kill(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=50.0, help="total budget of the mutation runs")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds one input may take")
    ap.add_argument("--out", default="build-fuzz/py-corpus", help="seed files and failing inputs go here")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child_main(args.child)
        return 0
    import warnings
    warnings.simplefilter("ignore")  # the mutations' own casts (NaN to int, complex to real)
    t_start = time.monotonic()
    out = os.path.abspath(args.out)
    shutil.rmtree(out, ignore_errors=True)
    seeds_dir, work, failures_dir = (os.path.join(out, d) for d in ("seeds", "work", "failures"))
    for d in (seeds_dir, work, failures_dir):
        os.makedirs(d)
    paths, base = make_seeds(seeds_dir)
    base["tmp"] = work
    rnd = random.Random(args.seed)
    child = Child(base, args.timeout)
    n_targets = {}
    # the seeds themselves must load: a harness whose seeds are refused finds nothing
    counts = {"tried": 0, "ok": 0, "refused": 0}
    failures = []
    kinds = sorted(paths)
    seed_jobs = [(k, t) for k in kinds for t in range(_target_count(k))]
    for kind, t in seed_jobs:
        r = child.run({"kind": kind, "target": t, "path": paths[kind]})
        if r["status"] != "ok":
            failures.append((kind, t, paths[kind], r))
    setup = time.monotonic() - t_start
    deadline = time.monotonic() + args.seconds
    i = 0
    per_kind = {}
    while time.monotonic() < deadline:
        kind = kinds[i % len(kinds)]
        t = rnd.randrange(_target_count(kind))
        i += 1
        data = open(paths[kind], "rb").read()
        for _ in range(rnd.choice((1, 1, 2, 3))):
            data = mutate(kind, data, rnd)
        path = os.path.join(work, f"m{i:06d}_{kind}")
        with open(path, "wb") as f:
            f.write(data)
        r = child.run({"kind": kind, "target": t, "path": path})
        counts["tried"] += 1
        n_targets[(kind, t)] = n_targets.get((kind, t), 0) + 1
        per_kind.setdefault(kind, {"ok": 0, "refused": 0, "failed": 0})
        per_kind[kind][r["status"] if r["status"] in ("ok", "refused") else "failed"] += 1
        if r["status"] in ("ok", "refused"):
            counts[r["status"]] += 1
            os.unlink(path)
        else:
            keep = os.path.join(failures_dir, os.path.basename(path))
            shutil.move(path, keep)
            failures.append((kind, t, keep, r))
    child.kill()
    print(f"py_corpus: {counts['tried']} mutated files through {len(n_targets)} loader/CLI targets in "
          f"{args.seconds:g} s (+{setup:.1f} s seeds): {counts['ok']} read, {counts['refused']} refused with a "
          f"cgp error, {len(failures)} failures (seed {args.seed})")
    print("  " + ", ".join(f"{k} {v['ok']}/{v['refused']}/{v['failed']}" for k, v in sorted(per_kind.items()))
          + "  (read/refused/failed)")
    for kind, t, path, r in failures[:20]:
        print(f"  FAIL {r['status']}: {kind} target {t}: {r['detail']}\n    input: {path}")
        if r.get("traceback"):
            print("    " + r["traceback"].strip().replace("\n", "\n    ")[-1500:])
    return 1 if failures else 0


_TARGET_COUNTS = {"sequence.npz": 3, "edits.npz": 3, "style.cgp": 3, "model.cgpr": 1, "head.cgpf": 1, "take.c3d": 2,
                  "markers.csv": 2, "livelink.csv": 2, "anim.glb": 1, "face.obj": 1, "layout.json": 3,
                  "constraints.json": 2, "drags.json": 1}


def _target_count(kind: str) -> int:
    return _TARGET_COUNTS[kind]


if __name__ == "__main__":
    sys.exit(main())
