"""Batch transfer: one learnt style applied to many takes, one output file per take, on Dask.

The job is embarrassingly parallel, so it runs on `dask.distributed`: a LocalCluster of worker processes on
this machine by default, or any cluster the caller has a `Client` for (dask-jobqueue, dask-kubernetes, a
scheduler address). What makes it safe to run at scale:

- every output is written atomically (cgp.formats' writer: a temporary file in the same folder, read back and
  checked, then renamed), so a reader sees no file or a complete one;
- `manifest.json` in the output folder, written atomically by the client process alone as takes finish,
  records each take's input hash, the style's hash, the hash of the options (layout, rig, constraints,
  format), the output's hash and the result; a rerun skips the takes whose output and entry still match, so
  an interrupted batch resumes where it stopped;
- a take that fails (a damaged file, another layout) is recorded with its one-line message and the rest go
  on; a worker that dies mid-take is survived (Dask runs the take again elsewhere; the manifest, written only
  here, gets one entry per take);
- the style travels to each worker once, as the bytes of its file, inside a worker plugin that loads it from
  memory (cgp_style_load_memory), never pickled per task.

Outputs go to `out_dir/<input name><ext>`: markers as edited, with the take's rest mesh when it has one
(.npz); `.glb` gets the deformed mesh of every frame, and a take given as a mesh sequence keeps one (edited).
An output file that exists and that no batch recorded in the manifest is not replaced unless `overwrite`.
Outputs and the manifest need a folder every worker can write (a shared file system on a multi-machine
cluster); inputs are read by the workers (local paths, s3:// or gs:// with s3fs / gcsfs), except those of
process-local file systems (memory://), which the client reads and sends with the take.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
import time
import uuid

import numpy as np

from .constraints import Constraint, constraints_from_json, constraints_to_json
from .errors import Error, FileError, FileFormatError, FileVersionError, InvalidArgumentError
from .formats import (WEIGHT_EXTENSIONS, load_glb, load_rig, load_sequence, result_sequence, save_result,
                      save_sequence)
from .formats.blendshapes import read_arkit_csv, read_weights_npz
from .formats._io import atomic_open, atomic_path
from .formats.npz import as_layout
from .layout import MarkerLayout
from .progress import counting_bar
from .rig import Rig
from .style import StyleModel

MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "cgp-batch-manifest"
MANIFEST_VERSION = 1
OUTPUT_FORMATS = ("npz", "c3d", "csv", "glb")
_READ_EXTENSIONS = (".npz", ".c3d", ".csv")
_CLIENT_READ_PROTOCOLS = ("memory",)   # file systems that live in one process: the client reads them
_MANIFEST_FLUSH_SECONDS = 1.0          # at most one manifest write per second while takes finish (and at the end)


# ------------------------------------------------------------------------------------------------ reports

@dataclasses.dataclass
class TakeReport:
    """One take of a batch. status: "done", "skipped" (output and manifest entry matched) or "failed" (error
    holds the one-line message). seconds: the worker's time on the take; min_confidence / min_novelty: the
    lowest per-frame GP confidence and novelty (cgp.Result) of the take, None when it failed."""
    input: str
    output: str
    status: str
    frames: int = 0
    seconds: float = 0.0
    min_confidence: float | None = None
    min_novelty: float | None = None
    error: str | None = None
    input_sha256: str | None = None
    output_sha256: str | None = None


@dataclasses.dataclass
class BatchReport:
    """Per take a TakeReport (in the order of the inputs), plus totals; `ok` when none failed."""
    takes: list
    seconds: float
    style_sha256: str
    manifest: str

    def _count(self, status: str) -> int:
        return sum(1 for t in self.takes if t.status == status)

    @property
    def done(self) -> int:
        return self._count("done")

    @property
    def skipped(self) -> int:
        return self._count("skipped")

    @property
    def failed(self) -> int:
        return self._count("failed")

    @property
    def frames(self) -> int:
        """Frames of the takes done in this run."""
        return sum(t.frames for t in self.takes if t.status == "done")

    @property
    def ok(self) -> bool:
        return self.failed == 0

    def summary(self) -> str:
        return (f"{len(self.takes)} takes: {self.done} done, {self.skipped} skipped, {self.failed} failed; "
                f"{self.frames} frames in {self.seconds:.1f} s")

    def __str__(self) -> str:
        return self.summary()


# ------------------------------------------------------------------------------------------------ the entry point

def transfer(style, inputs, out_dir, *, client=None, workers=None, rig=None, layout=None, constraints=(),
             output_format=None, overwrite=False, progress=True) -> BatchReport:
    """Apply `style` to every take of `inputs`, writing one file per take into `out_dir` (see the module doc).

    style : a cgp.StyleModel or the path / fsspec URL of a style file (.cgp).
    inputs : a path, glob, folder (its .npz/.c3d/.csv files) or fsspec URL (memory://, s3://, ...), or a list
        of them.
    client : a dask.distributed Client; None starts a LocalCluster of `workers` worker processes (default: one
        per core), one thread each with BLAS on one thread, and closes it at the end.
    rig : a cgp.Rig (or the path of a rig file cgp.load_rig reads) through which weight-track takes are read.
    layout : a MarkerLayout, dict or layout JSON path given to every take (cgp.load_sequence's `layout`).
    constraints : cgp constraints applied on every take (as StyleModel.apply).
    output_format : "npz", "c3d", "csv" or "glb"; None keeps each input's extension.
    overwrite : redo every take and replace outputs, including files no batch recorded.
    progress : a tqdm bar over takes (on a terminal).
    """
    if client is not None and workers is not None:
        raise InvalidArgumentError("give either client or workers, not both (workers sizes the LocalCluster "
                                   "started when client is None)")
    t0 = time.perf_counter()
    style_bytes = _style_bytes(style)
    style_sha = _sha256(style_bytes)
    ext = _output_extension(output_format)
    options = _Options.make(layout, rig, constraints, ext)
    out_dir = _out_folder(out_dir, create=False)
    takes = _plan(_expand_inputs(inputs), out_dir, ext)
    _out_folder(out_dir)  # made once the inputs are known good: a refused batch leaves no empty folder behind
    reports: list[TakeReport | None] = [None] * len(takes)
    with _folder_lock(out_dir):
        manifest = _Manifest.open(out_dir, overwrite)
        todo = []
        for i, take in enumerate(takes):
            entry = manifest.entry(take["name"])
            if entry is None and not overwrite and os.path.exists(take["output"]):
                reports[i] = TakeReport(take["input"], take["output"], "failed", error=(
                    f"{take['output']} exists and no batch recorded it in {MANIFEST_NAME}; "
                    "pass overwrite=True (--overwrite) to replace it"))
                continue
            if entry is None:
                manifest.claim(take, style_sha, options.sha256)
            take["entry"] = None if overwrite else entry
            todo.append(take)
        manifest.flush()
        job = _BatchJob(style_bytes, style_sha, options, overwrite)
        bar = _progress_bar(len(takes), progress)
        if bar is not None:
            bar.update(len(takes) - len(todo))
        try:
            with _client_or_local(client, workers) as c:
                for take, report in _run(c, job, todo):
                    reports[take["index"]] = report
                    manifest.record(take, report, style_sha, options.sha256)
                    manifest.flush(throttle=True)
                    if bar is not None:
                        bar.update(1)
        finally:
            manifest.flush()
            if bar is not None:
                bar.close()
    return BatchReport(reports, time.perf_counter() - t0, style_sha, manifest.path)


@contextlib.contextmanager
def local_client(workers=None):
    """A Client on a new LocalCluster of `workers` worker processes (default: one per core), one thread
    each, OpenMP and BLAS on one thread (the parallelism is across takes); closed on exit. Its dashboard is
    on a free port (pages need bokeh installed; see dashboard_link)."""
    _require_dask()
    import logging
    from distributed import Client, LocalCluster
    n = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InvalidArgumentError(f"workers must be None or an int >= 1, got {workers!r}")
    one = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cluster = LocalCluster(n_workers=int(n), threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR, env=one)
    try:
        with Client(cluster) as c:
            yield c
    finally:
        cluster.close()


def dashboard_link(client) -> str | None:
    """The Dask dashboard's address of `client`'s scheduler, or None when it serves none (its pages need
    bokeh where the scheduler runs)."""
    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        if not client.run_on_scheduler(_has_bokeh):
            return None
    except Exception:  # noqa: BLE001 - a scheduler that cannot say has none to show
        return None
    return client.dashboard_link


def _has_bokeh() -> bool:
    import importlib.util
    return importlib.util.find_spec("bokeh") is not None


# ------------------------------------------------------------------------------------------------ client side

def _require_dask():
    try:
        import distributed  # noqa: F401
        import fsspec  # noqa: F401
    except ImportError as e:
        raise ImportError(f"cgp.batch needs the optional packages: pip install 'cgp[batch]' ({e})") from None


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _style_bytes(style) -> bytes:
    """The style file's image: a StyleModel's (cgp_style_save_memory), or a file's bytes, checked by loading."""
    if isinstance(style, StyleModel):
        return style.to_bytes()
    if not isinstance(style, (str, os.PathLike)):
        raise TypeError(f"style must be a cgp.StyleModel or the path of a style file, got {type(style).__name__}")
    p = os.fspath(style)
    _require_dask()
    import fsspec
    try:
        with fsspec.open(p, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise FileError(f"{p}: no such style file") from None
    except OSError as e:
        raise FileError(f"{p}: cannot read: {e}") from None
    try:
        StyleModel.from_bytes(data)
    except FileFormatError as e:
        raise type(e)(f"{p}: {str(e).replace('style bytes: ', '')}") from None
    return data


def _output_extension(output_format) -> str | None:
    if output_format is None:
        return None
    f = str(output_format).lower().lstrip(".")
    if f not in OUTPUT_FORMATS:
        raise InvalidArgumentError(f"output_format must be one of {list(OUTPUT_FORMATS)} or None, "
                                   f"got {output_format!r}")
    return "." + f


def _out_folder(out_dir, create: bool = True) -> str:
    if not isinstance(out_dir, (str, os.PathLike)):
        raise TypeError(f"out_dir must be a folder path, got {type(out_dir).__name__}")
    p = os.fspath(out_dir)
    if "://" in p and not p.startswith("file://"):
        raise InvalidArgumentError(f"out_dir must be a folder on a file system (shared by the workers), got {p}")
    p = os.path.abspath(p.removeprefix("file://"))
    if os.path.exists(p) and not os.path.isdir(p):
        raise FileError(f"{p}: out_dir is a file, not a folder")
    if not create:
        return p
    try:
        os.makedirs(p, exist_ok=True)
    except OSError as e:
        raise FileError(f"{p}: cannot create the output folder: {e.strerror or e}") from None
    return p


def _expand_inputs(inputs) -> list[dict]:
    """Inputs -> [{input, url, local, data}] in the given order (duplicates dropped): globs expanded, folders
    listed (their sequence files, not recursive), every name checked to exist."""
    _require_dask()
    import glob as globmod
    import fsspec
    from fsspec.implementations.local import LocalFileSystem
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    try:
        items = list(inputs)
    except TypeError:
        raise TypeError(f"inputs must be a path, glob, folder or URL, or a list of them, got "
                        f"{type(inputs).__name__}") from None
    if not items:
        raise InvalidArgumentError("inputs is empty")
    found, seen = [], set()
    for i, item in enumerate(items):
        if not isinstance(item, (str, os.PathLike)):
            raise TypeError(f"inputs[{i}] must be a path or URL, got {type(item).__name__}")
        s = os.fspath(item)
        try:
            fs, root = fsspec.core.url_to_fs(s)
        except (ValueError, ImportError) as e:
            raise InvalidArgumentError(f"inputs[{i}]: {s}: {e}") from None
        if globmod.has_magic(s):
            paths = [p for p in sorted(fs.glob(root)) if _is_take(p) and fs.isfile(p)]
            if not paths:
                raise InvalidArgumentError(f"inputs[{i}]: {s} matches no .npz, .c3d or .csv file")
        elif fs.isdir(root):
            paths = [p for p in sorted(fs.ls(root, detail=False)) if _is_take(p) and fs.isfile(p)]
            if not paths:
                raise InvalidArgumentError(f"inputs[{i}]: the folder {s} holds no .npz, .c3d or .csv file")
        elif fs.isfile(root):
            paths = [root]
        else:
            raise InvalidArgumentError(f"inputs[{i}]: {s}: no such file or folder")
        local = isinstance(fs, LocalFileSystem)
        protocol = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
        for p in paths:
            url = os.path.abspath(p) if local else fs.unstrip_protocol(p)
            if url in seen:
                continue
            seen.add(url)
            data = None
            if protocol in _CLIENT_READ_PROTOCOLS:
                with fs.open(p, "rb") as f:
                    data = f.read()
            found.append({"input": url, "url": url, "local": local, "data": data})
    return found


def _is_take(path: str) -> bool:
    return os.path.splitext(path)[1].lower() in _READ_EXTENSIONS


def _plan(found: list[dict], out_dir: str, ext: str | None) -> list[dict]:
    """Each take's output name and path; two takes may not share one."""
    by_name = {}
    for i, take in enumerate(found):
        base = os.path.basename(take["url"].rstrip("/"))
        stem, in_ext = os.path.splitext(base)
        name = stem + (ext or in_ext.lower())
        if name == MANIFEST_NAME:
            raise InvalidArgumentError(f"{take['input']}: its output would be the batch's own {MANIFEST_NAME}")
        if name in by_name:
            raise InvalidArgumentError(f"{by_name[name]} and {take['input']} would both write "
                                       f"{os.path.join(out_dir, name)}; rename one or run them into separate "
                                       "folders")
        output = os.path.join(out_dir, name)
        if take["local"] and os.path.abspath(take["url"]) == output:
            raise InvalidArgumentError(f"{take['input']}: its output would replace it; give another out_dir")
        by_name[name] = take["input"]
        take.update(index=i, name=name, output=output)
    return found


@dataclasses.dataclass
class _Options:
    """What, besides the style and the input, decides a take's output: sent to the workers once."""
    layout: dict | None
    rig: object
    constraints_json: str | None
    ext: str | None
    sha256: str

    @classmethod
    def make(cls, layout, rig, constraints, ext):
        lay = None if layout is None else as_layout(layout).to_dict()
        rig = _as_rig(rig)
        if isinstance(constraints, Constraint):
            constraints = [constraints]
        constraints = list(constraints or ())
        cj = constraints_to_json(constraints) if constraints else None
        key = json.dumps({"layout": lay, "rig": None if rig is None else _rig_sha256(rig), "constraints": cj,
                          "ext": ext}, sort_keys=True)
        return cls(lay, rig, cj, ext, _sha256(key.encode()))


def _as_rig(rig):
    if rig is None or isinstance(rig, Rig):
        return rig
    if isinstance(rig, (str, os.PathLike)):
        p = os.fspath(rig)
        if not os.path.isfile(p):
            raise FileError(f"{p}: no such rig file")
        try:
            return load_rig(p)
        except (InvalidArgumentError, TypeError) as e:
            raise InvalidArgumentError(f"rig: {p}: {e}") from None
    raise TypeError(f"rig must be a cgp.Rig or the path of a rig file, got {type(rig).__name__}")


def _rig_sha256(rig) -> str:
    h = hashlib.sha256()
    for a in (rig.neutral, rig.faces, rig.deltas, rig.marker_vertices):
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps([list(rig.names), None if rig.layout is None else rig.layout.to_dict()]).encode())
    return h.hexdigest()


class _Manifest:
    """manifest.json of an output folder: {format, version, takes: {output name: entry}}. Written atomically,
    by this (the client) process only. An entry exists from the moment a batch claims the output name
    ("pending"), so a file at that name is known to be a batch's own."""

    def __init__(self, path: str, takes: dict):
        self.path = path
        self._takes = takes
        self._dirty = False
        self._written = 0.0

    @classmethod
    def open(cls, out_dir: str, overwrite: bool) -> "_Manifest":
        path = os.path.join(out_dir, MANIFEST_NAME)
        if not os.path.exists(path):
            return cls(path, {})
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
            if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT:
                raise ValueError(f"not a {MANIFEST_FORMAT} file")
            version = doc.get("version")
            if not isinstance(version, int) or version < 1:
                raise ValueError(f"field 'version' = {version!r} is invalid")
            if version > MANIFEST_VERSION:
                raise FileVersionError(f"{path}: manifest version {version} is newer than this libcgp supports "
                                       f"({MANIFEST_VERSION}); upgrade libcgp")
            takes = doc.get("takes")
            if not isinstance(takes, dict) or not all(isinstance(e, dict) for e in takes.values()):
                raise ValueError("field 'takes' must map output names to entries")
        except FileVersionError:
            raise
        except (OSError, ValueError, UnicodeDecodeError) as e:
            if overwrite:
                return cls(path, {})
            raise FileFormatError(f"{path}: damaged batch manifest ({e}); delete it or pass overwrite=True "
                                  "(--overwrite)") from None
        return cls(path, takes)

    def entry(self, name: str):
        return self._takes.get(name)

    def claim(self, take: dict, style_sha: str, options_sha: str) -> None:
        self._takes[take["name"]] = {"input": take["input"], "status": "pending", "style_sha256": style_sha,
                                     "options_sha256": options_sha}
        self._dirty = True

    def record(self, take: dict, r: TakeReport, style_sha: str, options_sha: str) -> None:
        if r.status == "skipped":
            return
        self._takes[take["name"]] = {
            "input": r.input, "status": r.status, "input_sha256": r.input_sha256, "style_sha256": style_sha,
            "options_sha256": options_sha, "output_sha256": r.output_sha256, "frames": r.frames,
            "seconds": round(r.seconds, 6), "min_confidence": r.min_confidence, "min_novelty": r.min_novelty,
            "error": r.error, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        self._dirty = True

    def flush(self, throttle: bool = False) -> None:
        if not self._dirty or (throttle and time.monotonic() - self._written < _MANIFEST_FLUSH_SECONDS):
            return
        doc = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "takes": self._takes}
        with atomic_open(self.path, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1, sort_keys=True)
        self._dirty = False
        self._written = time.monotonic()


@contextlib.contextmanager
def _folder_lock(out_dir: str):
    """One batch at a time writes into a folder (its manifest would lose the other's entries)."""
    import fcntl
    path = os.path.join(out_dir, ".cgp-batch.lock")
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise FileError(f"{out_dir}: another cgp batch is writing into this folder") from None
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def _client_or_local(client, workers):
    if client is not None:
        yield client
        return
    with local_client(workers) as c:
        yield c


def _progress_bar(total: int, progress: bool):
    return counting_bar(total, "batch", "take", enabled=progress)


def _run(client, job, todo):
    """Yields (take, TakeReport) as takes finish, in completion order."""
    if not todo:
        return
    from distributed import as_completed
    client.register_plugin(job, name=job.name)
    futures = {}
    try:
        for take in todo:
            futures[client.submit(_run_take, job.name, take, key=f"cgp-take-{job.token}-{take['index']}",
                                  pure=False)] = take
        for fut in as_completed(list(futures)):
            take = futures.pop(fut)
            try:
                report = fut.result()
            except Exception as e:  # noqa: BLE001 - e.g. KilledWorker: the take failed, the batch goes on
                report = TakeReport(take["input"], take["output"], "failed", error=_one_line(e))
            # released at once: a result kept on a worker that then dies would make Dask run the take again
            fut.release()
            yield take, report
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
        with contextlib.suppress(Exception):
            client.unregister_worker_plugin(job.name)


def _one_line(e: BaseException) -> str:
    msg = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if isinstance(e, Error):
        return msg or type(e).__name__
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


# ------------------------------------------------------------------------------------------------ worker side

try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # cgp without the batch extra: the module imports, transfer says what to install
    _WorkerPlugin = object


class _BatchJob(_WorkerPlugin):
    """The part of a batch every take shares, installed once on each worker (and on any worker that joins
    later): the style's bytes, loaded from memory there, and the options."""

    def __init__(self, style_bytes: bytes, style_sha: str, options: _Options, overwrite: bool):
        self.token = uuid.uuid4().hex[:12]
        self.name = f"cgp-batch-{self.token}"
        self.style_bytes = style_bytes
        self.style_sha = style_sha
        self.options = options
        self.overwrite = bool(overwrite)
        self._style = None
        self._constraints = ()

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_style"] = None
        state["_constraints"] = ()
        return state

    def setup(self, worker=None):
        self._style = StyleModel.from_bytes(self.style_bytes)
        cj = self.options.constraints_json
        self._constraints = tuple(constraints_from_json(cj)) if cj else ()

    def run(self, take: dict, ledger=None) -> TakeReport:
        """One take: read, hash, skip when the manifest entry still matches, else load, apply, write. With a
        `ledger` (the scheduler's record of this task, which outlives its workers), a take an earlier
        attempt already published is reported from that record, not written again."""
        t0 = time.perf_counter()
        r = TakeReport(take["input"], take["output"], "failed")
        try:
            earlier = None if ledger is None else ledger.earlier()
            if earlier and os.path.isfile(take["output"]) and _file_sha256(take["output"]) == earlier[
                    "output_sha256"]:
                return TakeReport(**earlier)
            data = _read_input(take)
            r.input_sha256 = _sha256(data)
            entry = take.get("entry")
            if not self.overwrite and self._matches(entry, r.input_sha256, take["output"]):
                r.status, r.frames, r.output_sha256 = "skipped", int(entry.get("frames") or 0), entry["output_sha256"]
                r.min_confidence, r.min_novelty = entry.get("min_confidence"), entry.get("min_novelty")
            else:
                seq = _load_take(take, data, self.options)
                ext = os.path.splitext(take["output"])[1]
                weights_out = seq.rig is not None and ext.lower() in WEIGHT_OUTPUTS
                mesh = not weights_out and (ext == ".glb" or seq.is_mesh_sequence)
                result = self._style.apply(seq, self._constraints, threads=1, mesh=mesh)
                r.frames = seq.n_frames
                r.min_confidence = float(np.min(result.confidence))
                r.min_novelty = float(np.min(result.report["novelty"]))

                def before_publish(digest):
                    if ledger is not None:
                        ledger.note(dataclasses.asdict(dataclasses.replace(
                            r, status="done", output_sha256=digest, seconds=time.perf_counter() - t0)))
                if weights_out:
                    r.output_sha256 = _write_weights_output(seq, result, take["output"], before_publish)
                else:
                    r.output_sha256 = _write_output(result_sequence(seq, result), take["output"], before_publish)
                r.status = "done"
        except Exception as e:  # noqa: BLE001 - any failure of one take is that take's, reported, not raised
            r.status, r.error = "failed", _one_line(e)
        r.seconds = time.perf_counter() - t0
        return r

    def _matches(self, entry, input_sha: str, output: str) -> bool:
        if not entry or entry.get("status") != "done":
            return False
        if (entry.get("input_sha256"), entry.get("style_sha256"), entry.get("options_sha256")) != (
                input_sha, self.style_sha, self.options.sha256):
            return False
        return os.path.isfile(output) and _file_sha256(output) == entry.get("output_sha256")


def _run_take(job_name: str, take: dict) -> TakeReport:
    """The Dask task: the take run by this worker's installed _BatchJob."""
    from distributed import get_client, get_worker
    worker = get_worker()
    return worker.plugins[job_name].run(take, _Ledger(get_client(), worker.get_current_task()))


class _Ledger:
    """The scheduler's metadata under this task's key (dropped with the task): an attempt notes the output
    it is about to publish, so an attempt rerun after its worker died (the result lost with it) finds the
    output already there and does not write it twice."""

    def __init__(self, client, key):
        self._client, self._key = client, key

    def earlier(self):
        return self._client.get_metadata(self._key, default=None)

    def note(self, record: dict) -> None:
        self._client.set_metadata(self._key, record)


def _read_input(take: dict) -> bytes:
    if take.get("data") is not None:
        return take["data"]
    if take["local"]:
        with open(take["url"], "rb") as f:
            return f.read()
    import fsspec
    with fsspec.open(take["url"], "rb") as f:
        return f.read()


def _load_take(take: dict, data: bytes, options: _Options):
    """The take as a cgp.Sequence: local files in place, others from their bytes in a temporary folder."""
    kw = {}
    if options.layout is not None:
        kw["layout"] = MarkerLayout.from_dict(options.layout)
    if options.rig is not None:
        kw["rig"] = options.rig
    if take["local"]:
        return load_sequence(take["url"], **kw)
    with tempfile.TemporaryDirectory(prefix="cgp-batch-") as tmp:
        path = os.path.join(tmp, os.path.basename(take["url"].rstrip("/")))
        with open(path, "wb") as f:
            f.write(data)
        try:
            return load_sequence(path, **kw)
        except Error as e:  # name the take, not the temporary copy
            raise type(e)(str(e).replace(path, take["input"])) from None


def _write_output(seq, path: str, before_publish=None) -> str:
    """Writes `seq` to `path` atomically, read back and checked before the rename; returns its sha256
    (given to `before_publish` just before the rename)."""
    with atomic_path(path) as tmp:
        save_sequence(seq, tmp)
        _verify_output(tmp, seq, path)
        digest = _file_sha256(tmp)
        if before_publish is not None:
            before_publish(digest)
    return digest


#: the outputs of a rig take (read through `rig`) that hold its edited weights, as `cgp transfer --rig` writes
#: them: a Live Link CSV over the take, a weights .npz, a .glb with the rig's own morph targets
WEIGHT_OUTPUTS = WEIGHT_EXTENSIONS


def _write_weights_output(seq, result, path: str, before_publish=None) -> str:
    """A rig take's edited weights written to `path` (formats.save_weights, a .csv over the input take so its
    timecode, pose columns and unedited cells stay its bytes), atomically, read back and checked before the
    rename; returns its sha256 (given to `before_publish` just before the rename)."""
    ext = os.path.splitext(path)[1].lower()
    with atomic_path(path) as tmp:
        save_result(result, tmp, sequence=seq, weights=True)  # as Result.save and `cgp transfer --rig`
        if ext == ".glb":
            frames = load_glb(tmp)[0].shape[0]
        elif ext == ".npz":
            names, W, _ = read_weights_npz(tmp)
            if names != list(seq.rig.names) or not np.array_equal(W, result.weights):
                raise FileError(f"{path}: the written file does not read back as the weights written")
            frames = W.shape[0]
        else:
            frames = read_arkit_csv(tmp)[1].shape[0]
        if frames != seq.n_frames:
            raise FileError(f"{path}: the written file has {frames} frames, not {seq.n_frames}")
        digest = _file_sha256(tmp)
        if before_publish is not None:
            before_publish(digest)
    return digest


def _verify_output(tmp: str, seq, path: str) -> None:
    if path.lower().endswith(".glb"):
        frames = load_glb(tmp)[0].shape[0]
        if frames != seq.n_frames:
            raise FileError(f"{path}: the written file has {frames} frames, not {seq.n_frames}")
        return
    back = load_sequence(tmp).markers
    if back.shape != seq.markers.shape:
        raise FileError(f"{path}: the written file reads back as {back.shape}, not {seq.markers.shape}")
    # float32 storage (C3D) keeps ~7 digits of the data's own scale
    scale = float(np.max(np.abs(seq.markers))) or 1.0
    if not np.all(np.abs(back - seq.markers) <= 1e-6 * scale):
        raise FileError(f"{path}: the written file does not read back as the markers written")


def _file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
