"""Weight space (issue 15), the adoption check of the low-rank models: the library's "auto" (nine candidates)
against the "auto" of before them (the same run's leave-one-out errors, restricted to the five candidates of
the per-shape models: markers, weights / both x additive / gain), held-out weight rel, on the 20 recommended
key frames and on 5 random sets of 20 key frames per data set (seed 7), every style. Where the two choose
differently, the old choice is learnt and applied by the library's own path (cgp.weight_space.learn with its
space and model). `python -m bench.quality --weight-space-random-keys` (about 2 minutes) writes
bench/results/quality_weight_space_random_keys.md."""

from __future__ import annotations

import time
import warnings

import numpy as np

import cgp
from cgp import weight_space as lib_weight_space

from . import libcgp_method, styles
from .weight_space_ideas import N_KEYS, Setup

OLD = ("markers", "weights_additive", "weights_gain", "both_additive", "both_gain")
N_RANDOM_KEY_SETS = 5
SAME = 5e-4  # |difference| below this: the same


def _old_choice(ctx, p, keys, old):
    """Held-out weight rel of the pre-low-rank choice `old` ("space_model" or "markers") on p's key frames."""
    session = cgp.EditSession(ctx.seq, region_model=ctx.model)
    truth = p.rig.markers(p.Wt)
    libcgp_method.run(ctx.seq, keys, truth[keys], p.cons, session=session, space="auto")
    space, _, model = old.partition("_")
    frames = np.array(sorted(session.edits))
    edited = np.stack([session.edits[int(f)] for f in frames])
    if model:
        lib_weight_space.learn(session.style, ctx.seq, frames, edited, space, model=model)
    return p.rel(session.apply(p.cons, space=space).weights)


def main(data_mod, run_mod, results) -> None:
    t0 = time.perf_counter()
    rng = np.random.default_rng(7)
    rows = []
    for face, motion in [("ict", "facecap"), ("ict", "facegood_2_01"), ("facecap", "facecap")]:
        ctx = run_mod.Context(data_mod.load(face, motion, 3300), with_mesh=False)
        sets = [("recommended", ctx.keys[("recommended", N_KEYS)])] + [
            (f"random {i + 1}", np.sort(rng.choice(len(ctx.ds.W), N_KEYS, replace=False)))
            for i in range(N_RANDOM_KEY_SETS)]
        for sname, sfn in styles.STYLES.items():
            for tag, keys in sets:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p = Setup(ctx, sname, sfn, keys)
                    info = p.auto.report["weight_space"]
                    loo = info["loo_error"]
                    old = min(OLD, key=lambda k: loo[k])
                    new = info["space"] + ("" if info["space"] == "markers" else "_" + info["weight_model"])
                    old_rel = p.auto_rel if old == new else _old_choice(ctx, p, keys, old)
                rows.append((ctx.ds.name, sname, tag, old, old_rel, new, p.auto_rel))
            print(ctx.ds.name, sname, flush=True)
    before, now = np.array([r[4] for r in rows]), np.array([r[6] for r in rows])
    better, worse = int((now < before - SAME).sum()), int((now > before + SAME).sum())
    lines = ["# Weight space (issue 15): auto with the low-rank models against auto without them\n",
             (__doc__.split("\n\n", 1)[0]).strip() + "\n",
             f"Better in {better}, worse in {worse}, the same (within {SAME}) in {len(rows) - better - worse} of "
             f"{len(rows)}; mean held-out weight rel {before.mean():.4f} -> {now.mean():.4f}, median "
             f"{np.median(before):.4f} -> {np.median(now):.4f}.\n",
             "| data | style | key frames | before: choice | before: weight rel | now: choice | now: weight rel |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {ds} | {st} | {tag} | {o} | {ob:.4f} | {n} | {nb:.4f} |" for ds, st, tag, o, ob, n, nb in rows]
    lines.append(f"\n{time.perf_counter() - t0:.0f} s.\n")
    text = "\n".join(lines)
    (results / "quality_weight_space_random_keys.md").write_text(text)
    print(text)
