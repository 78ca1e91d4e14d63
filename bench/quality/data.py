"""Ground-truth datasets: blendshape rigs with markers placed by cgp.place_markers, driven by real weight tracks.

Each `Dataset` holds a rig (mm for the ICT face; the facecap head's own "cm-like" units x 10, called mm here
for uniformity), its marker layout, a weight track (F, K) and the rig's shape names. Edited faces are made
by styles (bench.quality.styles) acting on the weights, so the truth is known on every frame.
"""

from __future__ import annotations

import json
import os
import pathlib
from dataclasses import dataclass

import numpy as np

import cgp

REPO = pathlib.Path(__file__).resolve().parents[2]
SHARED = pathlib.Path(os.environ.get("CGP_SHARED_DATA", REPO.parent / "shared" / "data"))
FACECAP_FRAME = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # rows: subject's left, up, forward


@dataclass
class Dataset:
    name: str            # e.g. "ict+facegood_2_01"
    face: str            # "ict" or "facecap"
    motion: str          # "facecap" or "facegood_2_01", ...
    rig: cgp.Rig
    W: np.ndarray        # (F, K) weights
    fps: float
    frames: np.ndarray   # the source frame index of each row (after subsampling)

    @property
    def names(self):
        return list(self.rig.names)

    @property
    def neutral(self) -> int:
        """The least-active frame (smallest total weight): the sequence's neutral frame, which the transfer's
        retargeting measures motion from."""
        return int(np.argmin(self.W.sum(1)))

    def sequence(self, W=None, mesh=None):
        return self.rig.sequence(self.W if W is None else W, self.fps, mesh=mesh, neutral=self.neutral)


_cache = {}


def ict_rig():
    if "ict" not in _cache:
        d = np.load(SHARED / "ict" / "blendshapes.npz")
        V = d["neutral"].astype(np.float64)
        placed = cgp.place_markers(V, d["faces"], landmarks=d["landmarks"])
        _cache["ict"] = cgp.Rig(V * 10.0, d["faces"], [str(n) for n in d["names"]],
                                d["deltas"].astype(np.float64) * 10.0,
                                marker_vertices=placed.vertices, layout=placed.layout)
    return _cache["ict"]


def facecap_rig():
    """The facecap head's welded skin part (1,919 vertices) with its own 52 targets, markers by openings."""
    if "facecap" not in _cache:
        d = np.load(SHARED / "facecap" / "facecap.npz")
        faces = d["faces"][d["component"][d["faces"][:, 0]] == 0]
        F = d["weld_index"][faces]
        keep = np.unique(F)
        remap = -np.ones(len(d["neutral"]), dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        F = remap[F]
        V = d["neutral"].astype(np.float64)[keep] * 10.0
        D = d["deltas"].astype(np.float64)[:, keep] * 10.0
        placed = cgp.place_markers(V, F, regions="openings", frame=FACECAP_FRAME)
        _cache["facecap"] = cgp.Rig(V, F, [str(n) for n in d["names"]], D,
                                    marker_vertices=placed.vertices, layout=placed.layout)
    return _cache["facecap"]


def facecap_weights(target_names):
    d = np.load(SHARED / "facecap" / "facecap.npz")
    src = [str(n) for n in d["names"]]
    W = cgp.formats.blendshapes.map_weights(src, d["weights"].astype(np.float64), list(target_names))
    return W, float(d["fps"])


def facegood_weights(track, target_names):
    mapping = json.loads((SHARED / "facegood" / "facs_to_arkit.json").read_text())
    _, W, fps = cgp.load_weights(SHARED / "facegood" / f"track_{track}.npz", target_names=list(target_names),
                                 mapping=mapping)
    return np.asarray(W, dtype=np.float64), fps


def subsample(W, max_frames, start=0):
    """A contiguous window of at most max_frames frames (keeps the temporal structure the jitter and the
    time-interpolation baseline need). The default cap (3300) keeps every frame of the tracks used."""
    idx = np.arange(start, min(len(W), start + max_frames))
    return W[idx], idx


def load(face: str, motion: str, max_frames: int = 900) -> Dataset:
    rig = ict_rig() if face == "ict" else facecap_rig()
    if motion == "facecap":
        W, fps = facecap_weights(rig.names)
    else:
        W, fps = facegood_weights(motion.split("_", 1)[1], rig.names)
    W, idx = subsample(W, max_frames)
    return Dataset(f"{face}+{motion}", face, motion, rig, W, fps, idx)


def available() -> bool:
    return (SHARED / "ict" / "blendshapes.npz").exists() and (SHARED / "facecap" / "facecap.npz").exists() \
        and (SHARED / "facegood" / "track_2_01.npz").exists()
