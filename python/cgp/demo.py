"""The main job on the built-in sample (what `cgp demo` and `make demo` run).

Four key frames, chosen by `recommend_keyframes`, are edited by a scripted "sadder" drag (inner brows up,
mouth corners down, the neighbouring markers of each region following the thin-shell deformation); the style
is learnt and propagated over the whole sequence with keep-speech, then transferred to a second generated face
with another mesh. Every output is written atomically into the output folder.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import render as rendering
from . import sample
from ._extras import require, require_render
from .constraints import KeepSpeech
from .formats import save_glb, save_weights
from .errors import FileError
from .formats._io import atomic_path, verify_png
from .pipeline import EditSession
from .progress import progress_bar
from .sequence import Sequence

#: The scripted drag, in mm: (marker, offset).
SADDER_DRAG = {
    "brow_inner_L": (0.0, 3.0, 0.0), "brow_inner_R": (0.0, 3.0, 0.0),
    "mouth_corner_L": (0.0, -2.5, 0.0), "mouth_corner_R": (0.0, -2.5, 0.0),
}


@dataclass
class DemoSummary:
    out: Path
    files: dict = field(default_factory=dict)       # what -> path
    timings: dict = field(default_factory=dict)     # step -> seconds
    figures: dict = field(default_factory=dict)     # name -> value

    def text(self) -> str:
        lines = [f"cgp demo -> {self.out}"]
        for k, v in self.figures.items():
            lines.append(f"  {k}: {v}")
        lines.append("  timings:")
        w = max(map(len, self.timings), default=0)
        for k, v in self.timings.items():
            lines.append(f"    {k:<{w}s} {1000 * v:9.1f} ms")
        lines.append("  files:")
        w = max(map(len, self.files), default=0)
        for k, v in self.files.items():
            lines.append(f"    {k:<{w}s} {v}")
        if "sample rig" in self.files:
            lines.append("  the same from the command line, e.g.:")
            lines.append(f"    cgp edit {self.files['input take (Live Link CSV)']} --rig {self.files['sample rig']} "
                         f"--edits {self.files['key-frame edits']} -o edited.csv")
            lines.append(f"    cgp transfer {self.files['style model']} {self.files['input take (Live Link CSV)']} "
                         f"--rig {self.files['sample rig']} -o take_sadder.glb")
        return "\n".join(lines)


def _write_png(path: str, image: np.ndarray) -> None:
    """PNG through a temporary file, checked and renamed, like every other output."""
    from PIL import Image
    with atomic_path(path, verify=verify_png) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")


def run_demo(out: Path, seed: int = 0, frames: int = 500, quiet: bool = False, render: bool = True) -> DemoSummary:
    # every optional module the outputs need, checked before the first file is written
    require("pygltflib", "cgp demo: writing .glb")
    if render:
        require_render("cgp demo: the video and images (or pass --no-render)")
    progress = progress_bar("render", quiet)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileError(f"{out}: the demo's output folder is a file; give a folder (--out DIR)")
    s = DemoSummary(out)
    t = time.perf_counter()

    def lap(name):
        nonlocal t
        now = time.perf_counter()
        s.timings[name] = now - t
        t = now

    face = sample.face(seed)
    seq = sample.sequence(seed, frames, face=face)
    lap("sample face + sequence")

    session = EditSession(seq)
    keys = session.recommend_keyframes(4)
    for f in keys:
        session.drag(int(f), {k: v for k, v in SADDER_DRAG.items() if k.startswith("brow")}, follow="region")
        session.drag(int(f), {k: v for k, v in SADDER_DRAG.items() if k.startswith("mouth")}, follow="region")
    lap("key-frame drags")
    style = session.learn()
    lap("learn")
    result = session.apply([KeepSpeech(offset="style")])  # keep the lip motion; the frown still lowers the corners
    lap("apply (keep speech) + mesh")

    other = sample.face(seed + 1)
    seq2 = sample.sequence(seed + 1, frames, face=other)
    transferred = style.apply(seq2)
    lap("transfer to second face")

    # The edited sequence keeps the rest mesh (each frame's mesh follows from its markers, and the full
    # per-frame animation goes into the .glb), so the file stays small.
    edited = Sequence(result.markers, seq.layout, seq.fps, mesh=(seq.rest_vertices, seq.faces),
                      marker_vertices=seq.marker_vertices, neutral=seq.neutral)
    try:  # made only now, once everything above succeeded: a refused argument leaves no empty folder behind
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FileError(f"{out}: cannot create the demo's output folder: {e.strerror or e}") from None
    s.files["edited sequence"] = out / "edited.npz"
    edited.save(s.files["edited sequence"])
    s.files["style model"] = out / "sadder.cgp"
    style.save(s.files["style model"])
    s.files["edited mesh (glTF)"] = out / "edited.glb"
    # glTF is in metres; PCA morph targets to 1e-4 relative residual keep the file small (the mesh is a
    # linear function of the 90 markers, so the animation has low rank).
    s.figures["glTF morph targets"] = save_glb(s.files["edited mesh (glTF)"], result.mesh, seq.faces, fps=seq.fps,
                                               scale=0.001, units="mm", tol=1e-4)
    s.files["transferred sequence"] = out / "transferred.npz"
    Sequence(transferred.markers, seq2.layout, seq2.fps, mesh=(seq2.rest_vertices, seq2.faces),
             marker_vertices=seq2.marker_vertices, neutral=seq2.neutral).save(s.files["transferred sequence"])
    # the sample is a rig take: its rig, its take as the iPhone app writes it and the key-frame edits, so that
    # every `--rig` command of the README runs on the demo's folder (cgp edit take.csv --rig rig.npz ...)
    s.files["sample rig"] = out / "rig.npz"
    face.rig.save(s.files["sample rig"])
    s.files["input take (Live Link CSV)"] = out / "take.csv"
    save_weights(s.files["input take (Live Link CSV)"], seq.rig, seq.weights, seq.fps)
    s.files["key-frame edits"] = out / "take.edits.npz"
    session.save_edits(s.files["key-frame edits"])
    # the edit as rig weights too (solved by the inverse rig), for engines and DCCs
    s.files["edited take (Live Link CSV)"] = out / "edited_take.csv"
    save_weights(s.files["edited take (Live Link CSV)"], seq.rig, result.weights, seq.fps)
    s.files["edited take (glTF, rig targets)"] = out / "edited_take.glb"
    save_weights(s.files["edited take (glTF, rig targets)"], seq.rig, result.weights, seq.fps)
    s.files["transferred take (glTF, rig targets)"] = out / "transferred_take.glb"
    save_weights(s.files["transferred take (glTF, rig targets)"], seq2.rig, transferred.weights, seq2.fps)
    lap("write")

    if render:
        original_mesh = session.mesh_of(seq.markers)
        regions = np.array([seq.layout.region_names.index(r) for r in seq.layout.regions])
        s.files["side-by-side video"] = out / "side_by_side.mp4"
        rendering.render_frames(original_mesh, seq.faces, seq.markers, compare=(result.mesh, result.markers),
                                regions=regions, labels=("original", "edited"), fps=seq.fps,
                                out=str(s.files["side-by-side video"]), progress=progress)
        s.files["key-frame images"] = out / "keyframe_{:04d}.png"
        with rendering.Renderer(seq.faces) as r:
            r.frame(np.concatenate([original_mesh[keys], result.mesh[keys]]).reshape(-1, 3))
            colors = rendering.region_colors(list(seq.layout.regions))
            for f in keys:
                f = int(f)
                image = rendering.side_by_side(
                    r.render(original_mesh[f], seq.markers[f], colors, label=f"original, frame {f}"),
                    r.render(result.mesh[f], result.markers[f], colors, label=f"edited, frame {f}"))
                _write_png(str(s.files["key-frame images"]).format(f), image)
        lap("render")

    s.figures["key frames"] = " ".join(str(int(f)) for f in keys)
    s.figures["frames / markers / vertices"] = f"{seq.n_frames} / {seq.n_markers} / {face.n_vertices}"
    edit = np.linalg.norm(result.markers - seq.markers, axis=-1)
    s.figures["mean edit (mm)"] = f"{edit.mean():.3f} (max {edit.max():.2f})"
    s.figures["rig residual of the edited weights (median mm)"] = f"{np.median(result.report['rig_residual']):.3f}"
    s.figures["confidence (median / min)"] = f"{np.median(result.confidence):.3f} / {result.confidence.min():.3f}"
    s.timings["total"] = sum(s.timings.values())
    return s
