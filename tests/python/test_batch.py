"""cgp.batch and `cgp batch` against a real LocalCluster of 2 worker processes: outputs equal StyleModel.apply,
damaged takes reported while the others are done, reruns skip, a killed worker is survived, memory:// inputs,
the command line's exit codes and messages."""
import hashlib
import importlib.util
import json
import os
import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("distributed")
fsspec = pytest.importorskip("fsspec")

import cgp  # noqa: E402
from cgp import batch, sample  # noqa: E402
from cgp.cli import main  # noqa: E402
from distributed import WorkerPlugin  # noqa: E402

F = 60
SEEDS = (0, 1, 2, 3)   # seed 0 is the style's own face; the others are other faces (retargeted)


@pytest.fixture(scope="module")
def client():
    with batch.local_client(2) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


@pytest.fixture(scope="module")
def style_path(tmp_path_factory):
    seq = sample.sequence(0, frames=F)
    s = cgp.EditSession(seq)
    for f in (0, 20, 40, 59):
        e = seq.markers[f].copy()
        e[:30, 1] += 0.8
        s.edit(f, e)
    path = tmp_path_factory.mktemp("style") / "style.cgp"
    s.learn(max_iter=40).save(path)
    return path


def sha256(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def write_takes(folder, seeds=SEEDS, frames=F):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in seeds:
        p = folder / f"take{s}.npz"
        sample.sequence(s, frames=frames + 7 * s).save(p)
        paths.append(p)
    return paths


def reference(style_path, take_path):
    return cgp.StyleModel.load(style_path).apply(cgp.load_sequence(take_path), threads=1)


def manifest(out):
    return json.loads((out / "manifest.json").read_text())


def test_outputs_equal_style_apply_and_manifest_records_hashes(client, style_path, tmp_path):
    takes = write_takes(tmp_path / "in")
    out = tmp_path / "out"
    report = batch.transfer(style_path, tmp_path / "in", out, client=client, progress=False)
    assert [t.status for t in report.takes] == ["done"] * len(takes), [t.error for t in report.takes]
    assert report.done == len(takes) and report.ok and report.failed == 0
    assert report.frames == sum(F + 7 * s for s in SEEDS)
    doc = manifest(out)
    assert doc["format"] == "cgp-batch-manifest" and doc["version"] == 1
    for p, t in zip(takes, report.takes):
        ref = reference(style_path, p)
        got = cgp.load_sequence(out / p.name)
        assert np.max(np.abs(got.markers - ref.markers)) <= 1e-12
        assert np.max(np.abs(got.markers - cgp.load_sequence(p).markers)) > 0.1  # the style did edit
        np.testing.assert_array_equal(got.rest_vertices, cgp.load_sequence(p).rest_vertices)  # rest mesh kept
        assert t.frames == ref.markers.shape[0]
        assert t.min_confidence == pytest.approx(float(ref.confidence.min()), abs=1e-12)
        assert t.min_novelty == pytest.approx(float(ref.report["novelty"].min()), abs=1e-12)
        e = doc["takes"][p.name]
        assert e["status"] == "done" and e["input"] == str(p)
        assert e["input_sha256"] == sha256(p) == t.input_sha256
        assert e["output_sha256"] == sha256(out / p.name) == t.output_sha256
        assert e["style_sha256"] == sha256(style_path) == report.style_sha256
    assert sorted(os.listdir(out)) == sorted([p.name for p in takes] + ["manifest.json", ".cgp-batch.lock"])


def test_a_damaged_take_and_a_wrong_layout_are_reported_the_others_done(client, style_path, tmp_path):
    takes = write_takes(tmp_path / "in", seeds=(0, 1))
    (tmp_path / "in" / "damaged.npz").write_bytes(b"PK\x03\x04 not a zip archive at all")
    good = cgp.load_sequence(takes[0])
    lay = good.layout.to_dict()
    lay["names"] = [f"m{i}" for i in range(len(lay["names"]))]
    lay["roles"], lay["stabilizers"] = {}, []
    other = cgp.Sequence(good.markers, cgp.MarkerLayout.from_dict(lay), good.fps)
    other.save(tmp_path / "in" / "other_layout.npz")
    out = tmp_path / "out"
    report = batch.transfer(style_path, tmp_path / "in", out, client=client, progress=False)
    by = {os.path.basename(t.input): t for t in report.takes}
    assert (report.done, report.failed) == (2, 2) and not report.ok
    assert by["take0.npz"].status == by["take1.npz"].status == "done"
    assert by["damaged.npz"].status == "failed" and "damaged.npz" in by["damaged.npz"].error
    assert "\n" not in by["damaged.npz"].error
    assert by["other_layout.npz"].status == "failed" and "layout" in by["other_layout.npz"].error
    assert not (out / "damaged.npz").exists() and not (out / "other_layout.npz").exists()
    doc = manifest(out)
    assert doc["takes"]["damaged.npz"]["status"] == "failed"
    assert doc["takes"]["damaged.npz"]["error"] == by["damaged.npz"].error
    ref = reference(style_path, takes[1])
    assert np.max(np.abs(cgp.load_sequence(out / "take1.npz").markers - ref.markers)) <= 1e-12
    # a rerun tries the failed ones again and skips the others
    again = batch.transfer(style_path, tmp_path / "in", out, client=client, progress=False)
    assert (again.skipped, again.failed, again.done) == (2, 2, 0)


def test_rerun_skips_everything_and_redoes_what_changed(client, style_path, tmp_path):
    takes = write_takes(tmp_path / "in", seeds=(0, 1, 2))
    out = tmp_path / "out"
    first = batch.transfer(style_path, [str(p) for p in takes], out, client=client, progress=False)
    assert first.done == 3
    stamps = {p.name: os.stat(out / p.name).st_mtime_ns for p in takes}
    before = manifest(out)
    again = batch.transfer(style_path, [str(p) for p in takes], out, client=client, progress=False)
    assert [t.status for t in again.takes] == ["skipped"] * 3 and again.ok
    assert [t.output_sha256 for t in again.takes] == [t.output_sha256 for t in first.takes]
    assert {p.name: os.stat(out / p.name).st_mtime_ns for p in takes} == stamps
    assert manifest(out) == before
    # a changed input is redone, the others skipped; a damaged output is redone
    sample.sequence(5, frames=F).save(takes[1])
    (out / takes[2].name).write_bytes(b"truncated")
    third = batch.transfer(style_path, [str(p) for p in takes], out, client=client, progress=False)
    assert [t.status for t in third.takes] == ["skipped", "done", "done"]
    ref = reference(style_path, takes[1])
    assert np.max(np.abs(cgp.load_sequence(out / takes[1].name).markers - ref.markers)) <= 1e-12
    assert manifest(out)["takes"][takes[1].name]["input_sha256"] == sha256(takes[1])
    # other constraints: every take is redone
    fourth = batch.transfer(style_path, [str(p) for p in takes], out, client=client, progress=False,
                            constraints=[cgp.KeepSpeech()])
    assert fourth.done == 3
    ref = cgp.StyleModel.load(style_path).apply(cgp.load_sequence(takes[0]), [cgp.KeepSpeech()])
    assert np.max(np.abs(cgp.load_sequence(out / takes[0].name).markers - ref.markers)) <= 1e-12


def test_a_file_no_batch_wrote_is_not_replaced_without_overwrite(client, style_path, tmp_path):
    takes = write_takes(tmp_path / "in", seeds=(1,))
    out = tmp_path / "out"
    out.mkdir()
    (out / takes[0].name).write_bytes(b"the animator's own file")
    report = batch.transfer(style_path, takes[0], out, client=client, progress=False)
    assert report.takes[0].status == "failed" and "overwrite" in report.takes[0].error
    assert (out / takes[0].name).read_bytes() == b"the animator's own file"
    report = batch.transfer(style_path, takes[0], out, client=client, progress=False, overwrite=True)
    assert report.takes[0].status == "done"
    ref = reference(style_path, takes[0])
    assert np.max(np.abs(cgp.load_sequence(out / takes[0].name).markers - ref.markers)) <= 1e-12


def test_memory_urls_and_other_formats(client, style_path, tmp_path):
    mem = fsspec.filesystem("memory")
    src = write_takes(tmp_path / "in", seeds=(0, 2))
    for p in src:
        mem.pipe(f"/cgp-batch-test/{p.name}", p.read_bytes())
    try:
        out = tmp_path / "out"
        report = batch.transfer(style_path, "memory://cgp-batch-test/*.npz", out, client=client,
                                progress=False, output_format="csv")
        assert report.done == 2, [t.error for t in report.takes]
        assert report.takes[0].input == "memory:///cgp-batch-test/take0.npz"
        for p in src:
            ref = reference(style_path, p)
            got = cgp.load_sequence(out / (p.stem + ".csv"))  # 17 significant digits: float64 exactly
            assert np.max(np.abs(got.markers - ref.markers)) <= 1e-12
        assert manifest(out)["takes"]["take0.csv"]["input_sha256"] == sha256(src[0])
        glb = batch.transfer(style_path, src[1], tmp_path / "glb", client=client, progress=False,
                             output_format="glb")
        assert glb.done == 1, glb.takes[0].error
        V, _, times = cgp.formats.load_glb(tmp_path / "glb" / "take2.glb")
        ref = cgp.StyleModel.load(style_path).apply(cgp.load_sequence(src[1]))
        assert V.shape == ref.mesh.shape and len(times) == ref.mesh.shape[0]
        scale = np.ptp(ref.mesh[0], axis=0).max()
        assert np.max(np.abs(V / 1e-3 - ref.mesh)) < 1e-2 * scale  # metres; PCA morph targets of the mesh
    finally:
        mem.rm("/cgp-batch-test", recursive=True)


class _Hooks(WorkerPlugin):
    """Test hooks on every worker (also one that restarts): the first attempt at 'slow.npz' records its
    process id and sleeps (the test kills that process); every output written is logged."""

    name = "cgp-batch-test-hooks"

    def __init__(self, folder):
        self.folder = str(folder)

    def setup(self, worker):
        read, write = batch._read_input, batch._write_output
        folder = self.folder

        def slow_read(take):
            marker = os.path.join(folder, "slow-started")
            if take["name"] == "slow.npz" and not os.path.exists(marker):
                with open(marker + ".tmp", "w") as f:
                    f.write(str(os.getpid()))
                os.replace(marker + ".tmp", marker)
                time.sleep(60)
            return read(take)

        def logged_write(seq, path, *args):
            digest = write(seq, path, *args)
            fd = os.open(os.path.join(folder, "writes.log"), os.O_WRONLY | os.O_APPEND | os.O_CREAT)
            os.write(fd, (os.path.basename(path) + "\n").encode())
            os.close(fd)
            return digest

        batch._read_input, batch._write_output = slow_read, logged_write
        self._saved = (read, write)

    def teardown(self, worker):
        batch._read_input, batch._write_output = self._saved


def test_a_worker_killed_mid_take_is_survived(client, style_path, tmp_path):
    takes = write_takes(tmp_path / "in", seeds=(0, 1, 2, 3))
    slow = tmp_path / "in" / "slow.npz"
    sample.sequence(4, frames=F).save(slow)
    takes.insert(2, slow)
    hooks = tmp_path / "hooks"
    hooks.mkdir()
    pids_before = set(client.run(os.getpid).values())
    client.register_plugin(_Hooks(hooks))
    killed = {}

    def killer():
        marker = hooks / "slow-started"
        deadline = time.monotonic() + 40
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if marker.exists():
            pid = int(marker.read_text())
            killed["pid"] = pid
            os.kill(pid, signal.SIGKILL)

    t = threading.Thread(target=killer)
    t.start()
    try:
        report = batch.transfer(style_path, [str(p) for p in takes], tmp_path / "out", client=client,
                                progress=False)
    finally:
        t.join()
        client.unregister_worker_plugin(_Hooks.name)
    assert killed.get("pid") in pids_before  # a worker process of the cluster was killed while on the take
    assert [x.status for x in report.takes] == ["done"] * len(takes), [x.error for x in report.takes]
    for p in takes:
        ref = reference(style_path, p)
        assert np.max(np.abs(cgp.load_sequence(tmp_path / "out" / p.name).markers - ref.markers)) <= 1e-12
    writes = (hooks / "writes.log").read_text().split()
    assert sorted(writes) == sorted(p.name for p in takes)  # each output written exactly once
    assert sorted(manifest(tmp_path / "out")["takes"]) == sorted(p.name for p in takes)
    assert not [f for f in os.listdir(tmp_path / "out") if ".tmp" in f]
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker


def test_bad_arguments_raise_before_any_work(style_path, tmp_path):
    takes = write_takes(tmp_path / "in", seeds=(1,))
    with pytest.raises(cgp.errors.InvalidArgumentError, match="output_format"):
        batch.transfer(style_path, takes, tmp_path / "out", output_format="fbx")
    with pytest.raises(cgp.errors.InvalidArgumentError, match="no such file"):
        batch.transfer(style_path, tmp_path / "missing.npz", tmp_path / "out")
    with pytest.raises(cgp.errors.InvalidArgumentError, match="matches no"):
        batch.transfer(style_path, str(tmp_path / "in" / "*.c3d"), tmp_path / "out")
    with pytest.raises(cgp.errors.FileError, match="no such style file"):
        batch.transfer(tmp_path / "none.cgp", takes, tmp_path / "out")
    (tmp_path / "bad.cgp").write_bytes(b"CGPF" + b"\0" * 40)
    with pytest.raises(cgp.errors.FileFormatError, match="bad.cgp"):
        batch.transfer(tmp_path / "bad.cgp", takes, tmp_path / "out")
    (tmp_path / "b").mkdir()
    sample.sequence(1, frames=F).save(tmp_path / "b" / takes[0].name)
    with pytest.raises(cgp.errors.InvalidArgumentError, match="would both write"):
        batch.transfer(style_path, [takes[0], tmp_path / "b"], tmp_path / "out")
    with pytest.raises(cgp.errors.InvalidArgumentError, match="would replace it"):
        batch.transfer(style_path, takes, tmp_path / "in")
    with pytest.raises(cgp.errors.InvalidArgumentError, match="not both"):
        batch.transfer(style_path, takes, tmp_path / "out", client=object(), workers=2)
    (tmp_path / "out").mkdir(exist_ok=True)
    (tmp_path / "out" / "manifest.json").write_text("{not json")
    with pytest.raises(cgp.errors.FileFormatError, match="damaged batch manifest"):
        batch.transfer(style_path, takes, tmp_path / "out")
    (tmp_path / "out" / "manifest.json").write_text(json.dumps({"format": "cgp-batch-manifest", "version": 9,
                                                                "takes": {}}))
    with pytest.raises(cgp.errors.FileVersionError, match="newer"):
        batch.transfer(style_path, takes, tmp_path / "out")


def test_a_refused_batch_leaves_no_output_folder(style_path, tmp_path):
    # attack 10: a batch refused for its inputs (a missing file, a glob matching nothing, two takes writing one
    # name) had already made out_dir (and its parents): an empty folder left behind by a run that did nothing
    takes = write_takes(tmp_path / "in", seeds=(1,))
    (tmp_path / "b").mkdir()
    sample.sequence(1, frames=F).save(tmp_path / "b" / takes[0].name)
    out = tmp_path / "new" / "out"
    for inputs in (tmp_path / "missing.npz", str(tmp_path / "in" / "*.c3d"), [takes[0], tmp_path / "b"]):
        with pytest.raises(cgp.errors.InvalidArgumentError):
            batch.transfer(style_path, inputs, out)
        assert not (tmp_path / "new").exists()


def test_cli_exit_codes_and_messages(client, style_path, tmp_path, capsys):
    takes = write_takes(tmp_path / "in", seeds=(0, 1))
    addr = client.scheduler.address
    out = tmp_path / "out"
    assert main(["batch", str(style_path), *map(str, takes), "--out", str(out), "--scheduler", addr]) == 0
    o = capsys.readouterr().out
    assert "2 takes: 2 done, 0 skipped, 0 failed" in o
    # the dashboard's address when the scheduler serves its pages (they need bokeh)
    assert ("dashboard: http" in o) == (importlib.util.find_spec("bokeh") is not None)
    assert main(["batch", str(style_path), str(tmp_path / "in"), "--out", str(out), "--scheduler", addr]) == 0
    assert "0 done, 2 skipped" in capsys.readouterr().out
    (tmp_path / "in" / "broken.c3d").write_bytes(b"\x02\x50" + b"\xff" * 30)
    assert main(["batch", str(style_path), str(tmp_path / "in"), "--out", str(out), "--scheduler", addr,
                 "--format", "npz"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cgp batch: ") and "broken.c3d" in err[0]
    assert err[0].count("broken.c3d") == 1
    assert main(["batch", str(tmp_path / "none.cgp"), str(takes[0]), "--out", str(out)]) == 1
    assert capsys.readouterr().err.strip() == f"cgp batch: {tmp_path / 'none.cgp'}: no such style file"
    assert main(["batch", str(style_path), str(takes[0]), "--out", str(out), "--workers", "2",
                 "--scheduler", addr]) == 1
    assert "not both" in capsys.readouterr().err
    assert main(["batch", str(style_path), str(takes[0]), "--out", str(out), "--format", "fbx"]) == 2
    assert main(["batch", str(style_path), str(takes[0]), "--out", str(out), "--scheduler",
                 "tcp://127.0.0.1:9"]) == 1
    assert "cannot connect" in capsys.readouterr().err


def test_cli_local_cluster(style_path, tmp_path, capsys):
    """Without --scheduler the command starts (and closes) its own LocalCluster."""
    takes = write_takes(tmp_path / "in", seeds=(2,))
    out = tmp_path / "out"
    assert main(["batch", str(style_path), str(takes[0]), "--out", str(out), "--workers", "1"]) == 0
    assert "1 done" in capsys.readouterr().out
    ref = reference(style_path, takes[0])
    assert np.max(np.abs(cgp.load_sequence(out / takes[0].name).markers - ref.markers)) <= 1e-12


class _Ledger:
    """The scheduler's per-task record, in memory."""

    def __init__(self):
        self.record = None

    def earlier(self):
        return self.record

    def note(self, record):
        self.record = record


def test_an_attempt_rerun_after_its_result_was_lost_does_not_write_again(style_path, tmp_path):
    """What Dask does when a worker dies holding a finished take's result: the task runs again. The record
    noted before the first attempt's rename makes the second report that output instead of writing it."""
    takes = write_takes(tmp_path / "in", seeds=(1,))
    style = open(style_path, "rb").read()
    job = batch._BatchJob(style, sha256(style_path), batch._Options.make(None, None, (), None), False)
    job.setup()
    found = batch._plan(batch._expand_inputs(takes), str(tmp_path), None)
    ledger = _Ledger()
    first = job.run(found[0], ledger)
    assert first.status == "done" and ledger.record["output_sha256"] == sha256(tmp_path / takes[0].name)
    stamp = os.stat(tmp_path / takes[0].name).st_mtime_ns
    second = job.run(found[0], ledger)
    assert second == batch.TakeReport(**ledger.record)
    assert os.stat(tmp_path / takes[0].name).st_mtime_ns == stamp
    # a record whose output never got renamed into place (killed in between): the take is done again
    (tmp_path / takes[0].name).unlink()
    third = job.run(found[0], ledger)
    assert third.status == "done" and (tmp_path / takes[0].name).exists()


def test_weight_tracks_through_a_rig(client, style_path, tmp_path):
    """rig=: weight-track takes (.npz weights, names, fps) become sequences through the rig on the workers,
    as cgp.load_sequence(path, rig=rig) does."""
    face = sample.face(0)
    (tmp_path / "in").mkdir()
    for s in (7, 8):
        perf = sample.performance(s, frames=F)
        np.savez(tmp_path / "in" / f"weights{s}.npz", weights=perf.weights, names=np.array(face.rig.names),
                 fps=np.array(30.0))
    out = tmp_path / "out"
    report = batch.transfer(style_path, tmp_path / "in", out, client=client, rig=face.rig, progress=False)
    assert report.done == 2, [t.error for t in report.takes]
    for s in (7, 8):
        seq = cgp.load_sequence(tmp_path / "in" / f"weights{s}.npz", rig=face.rig)
        ref = cgp.StyleModel.load(style_path).apply(seq)
        names, got, fps = cgp.formats.read_weights_npz(out / f"weights{s}.npz")  # the edited weights, as
        assert names == list(face.rig.names) and fps == 30.0       # `cgp transfer --rig -o x.npz` writes
        assert np.max(np.abs(got - ref.weights)) <= 1e-12
    same = batch.transfer(style_path, tmp_path / "in", out, client=client, rig=face.rig, progress=False)
    assert same.skipped == 2
    # the rig is part of the options' hash: without it nothing is skipped, and the loader says what is missing
    again = batch.transfer(style_path, tmp_path / "in", out, client=client, progress=False)
    assert again.failed == 2 and "rig" in again.takes[0].error


def test_live_link_takes_give_live_link_csvs(client, style_path, tmp_path):
    """A day of Live Link Face takes through a rig: each output is the edited take as a Live Link CSV over
    its input (timecode and pose columns its bytes), byte for byte what `cgp transfer --rig -o x.csv` writes;
    .glb outputs carry the rig's own morph targets. (They were marker CSVs named like the take.)"""
    from test_formats_weights import live_link_take
    from cgp.cli import main
    face = sample.face(0)
    face.rig.save(tmp_path / "rig.npz")
    (tmp_path / "in").mkdir()
    for s in (1, 2):
        live_link_take(tmp_path / "in" / f"take{s}.csv", np.random.default_rng(s), F=F)
    out = tmp_path / "out"
    report = batch.transfer(style_path, tmp_path / "in", out, client=client, rig=face.rig, progress=False)
    assert report.done == 2, [t.error for t in report.takes]
    for s in (1, 2):
        assert main(["transfer", str(style_path), str(tmp_path / "in" / f"take{s}.csv"), "--rig",
                     str(tmp_path / "rig.npz"), "-o", str(tmp_path / f"ref{s}.csv"), "-q"]) == 0
        assert (out / f"take{s}.csv").read_bytes() == (tmp_path / f"ref{s}.csv").read_bytes()
        a = (tmp_path / "in" / f"take{s}.csv").read_text().splitlines()
        b = (out / f"take{s}.csv").read_text().splitlines()
        assert [r.split(",")[0] for r in a] == [r.split(",")[0] for r in b] and a != b
    glb = batch.transfer(style_path, tmp_path / "in", tmp_path / "glb", client=client, rig=face.rig,
                         output_format="glb", progress=False)
    assert glb.done == 2
    V, _, times = cgp.formats.load_glb(tmp_path / "glb" / "take1.glb")
    assert V.shape == (F, face.rig.n_vertices, 3) and len(times) == F
