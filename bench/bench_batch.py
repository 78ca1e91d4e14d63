"""Batch transfer benchmark (cgp.batch): 40 takes of 1,000 frames each on the sample face.

Cases, measured in the same run:
- plain loop: the batch's own per-take work (read, hash, apply the style, write atomically, read back) in a
  Python loop in this process, no Dask: the peer;
- cgp.batch.transfer on a LocalCluster of 1 worker process and of 2 (started before the clock; overwrite=True
  so every take is done).
Per case: takes per second (median of REPS runs), each take's own time on its worker (median, p99), the ratio
to the plain loop. Derived: the scheduling overhead per take, wall(1 worker) / N minus the mean time the takes
took on the worker in the same runs (what Dask and the client add around the work; goal <= 50 ms), the cost per
take against the plain loop, wall(1 worker) / N - wall(plain) / N (that overhead plus the work running slower in
a worker process), and the parallel efficiency 1 -> 2 workers, throughput(2) / (2 x throughput(1)) (goal
>= 0.8); then what they predict for 1,000 takes on 50 machines of this machine's core count. The load average
is printed before and after: on a shared machine the figures are only as good as the cores it had free.
Env CGP_BENCH_QUICK=1: 10 takes, one run each."""
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import cgp
from cgp import batch, sample
from cgp._threads import one_blas_thread

QUICK = os.environ.get("CGP_BENCH_QUICK") == "1"
TAKES = 10 if QUICK else 40
FRAMES = 1000
REPS = 1 if QUICK else 3


def learn_style():
    seq = sample.sequence(0, frames=400)
    s = cgp.EditSession(seq)
    for f in s.recommend_keyframes(4):
        s.drag(int(f), {"brow_inner_L": (0, 3, 0), "brow_inner_R": (0, 3, 0)}, follow="region")
    return s.learn()


def pct(values, q):
    return float(np.percentile(np.asarray(values), q))


def plain_loop(job, takes_dir, out_dir):
    out_dir.mkdir(exist_ok=True)
    found = batch._plan(batch._expand_inputs(takes_dir), str(out_dir), None)
    t0 = time.perf_counter()
    per = []
    for take in found:
        r = job.run(take)
        assert r.status == "done", r.error
        per.append(r.seconds)
    return time.perf_counter() - t0, per


def dask_run(client, style_path, takes_dir, out_dir):
    t0 = time.perf_counter()
    rep = batch.transfer(style_path, takes_dir, out_dir, client=client, overwrite=True, progress=False)
    wall = time.perf_counter() - t0
    assert rep.done == TAKES, [t.error for t in rep.takes if t.status != "done"]
    return wall, [t.seconds for t in rep.takes]


def line(name, walls, per, peer_rate=None):
    rate = TAKES / statistics.median(walls)
    ratio = "" if peer_rate is None else f"  {rate / peer_rate:5.2f}x the plain loop"
    print(f"{name:<22} {rate:7.2f} takes/s  (wall {statistics.median(walls):6.2f} s, runs "
          f"{', '.join(f'{w:.2f}' for w in walls)})  per take on its worker: median {1e3 * pct(per, 50):6.1f} ms, "
          f"p99 {1e3 * pct(per, 99):6.1f} ms{ratio}")
    return rate


def main():
    one_blas_thread()
    cores = os.cpu_count() or 1
    print(f"bench_batch: {TAKES} takes x {FRAMES} frames on the sample face, {cores} cores, "
          f"dask {__import__('dask').__version__}, {REPS} run(s) per case, load average "
          f"{os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="cgp-bench-batch-") as tmp:
        tmp = Path(tmp)
        style = learn_style()
        style_path = tmp / "style.cgp"
        style.save(style_path)
        takes_dir = tmp / "takes"
        takes_dir.mkdir()
        face = sample.face(0)
        for i in range(TAKES):
            sample.sequence(100 + i, frames=FRAMES, face=face).save(takes_dir / f"take{i:03d}.npz")

        take_mb = (takes_dir / "take000.npz").stat().st_size / 1e6
        data = style_path.read_bytes()
        job = batch._BatchJob(data, batch._sha256(data), batch._Options.make(None, None, (), None), True)
        job.setup()
        runs = [plain_loop(job, takes_dir, tmp / "plain") for _ in range(REPS)]
        plain_rate = line("plain loop", [w for w, _ in runs], [s for _, p in runs for s in p])
        out_mb = (tmp / "plain" / "take000.npz").stat().st_size / 1e6

        rates, walls_by, work_by = {}, {}, {}
        for n in (1, 2):
            t0 = time.perf_counter()
            with batch.local_client(n) as client:
                client.wait_for_workers(n, timeout=120)
                start = time.perf_counter() - t0
                runs = [dask_run(client, style_path, takes_dir, tmp / f"dask{n}") for _ in range(REPS)]
            walls_by[n] = [w for w, _ in runs]
            work_by[n] = [float(np.mean(p)) for _, p in runs]
            rates[n] = line(f"LocalCluster {n} worker{'s' if n > 1 else ' '}", walls_by[n],
                            [s for _, p in runs for s in p], plain_rate)
            print(f"{'':<22} (cluster start {start:.1f} s, not in the figures)")

    overhead = statistics.median([w / TAKES - m for w, m in zip(walls_by[1], work_by[1])])
    vs_plain = statistics.median(walls_by[1]) / TAKES - 1.0 / plain_rate
    eff = rates[2] / (2 * rates[1])
    print(f"scheduling overhead per take: {1e3 * overhead:.1f} ms (goal <= 50 ms: "
          f"{'met' if overhead <= 0.050 else 'NOT met'}); cost per take against the plain loop "
          f"{1e3 * vs_plain:.1f} ms")
    print(f"parallel efficiency 1 -> 2 workers: {eff:.2f} (goal >= 0.8: {'met' if eff >= 0.8 else 'NOT met'})")
    # 1,000 takes on 50 machines with this machine's cores, one worker per core: the work per take and the
    # overhead as measured; the efficiency of 2 workers on one machine assumed to hold per machine (machines
    # share only the scheduler, whose own cost per task is well under a millisecond, and the file system)
    per_take = 1.0 / plain_rate + vs_plain
    workers = 50 * cores
    waves = int(np.ceil(1000 / workers))
    predicted = waves * per_take / min(eff, 1.0)
    print(f"prediction, 1,000 takes on 50 machines x {cores} cores ({workers} workers, {waves} takes each): "
          f"~{predicted:.1f} s of transfer ({per_take * 1e3:.0f} ms per take / efficiency {eff:.2f}), "
          f"{1000 / predicted:.0f} takes/s, plus cluster start and the file system's bandwidth "
          f"({take_mb:.1f} MB read and {out_mb:.1f} MB written per take); load average now "
          f"{os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    sys.exit(main())
