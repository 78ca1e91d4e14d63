"""Editing styles as functions of the rig weights W (F, K) -> edited weights, so the edited face is known on
every frame. `names` are the rig's shape names (ICT: browInnerUp_L/_R; facecap: one browInnerUp).

- sadder (constant): inner brows up (+0.6), mouth corners down (mouthFrown +0.5); the speech channels (jaw,
  lips) are untouched, so keep-speech should hold.
- exaggerate_open (context-dependent): every mouth*/jaw* shape x (1 + 0.8 o), o = smoothstep of
  (jawOpen - 0.05) / 0.15: only while the mouth is open.
- brows_with_jaw (cross-region): brows rise with the jaw opening (browInnerUp/browOuterUp += 1.2 jawOpen).
- frown_mouth (for the leak test, Fig. 3): mouthFrown +0.6 only, an edit of the mouth region alone.
All results are clipped to [0, 1].
"""

from __future__ import annotations

import numpy as np


def _cols(names, stems):
    return [i for i, n in enumerate(names) if any(n == s or n.startswith(s + "_") for s in stems)]


def sadder(W, names):
    W = np.array(W, dtype=np.float64, copy=True)
    W[:, _cols(names, ["browInnerUp"])] += 0.6
    W[:, _cols(names, ["mouthFrown"])] += 0.5
    return np.clip(W, 0, 1)


def exaggerate_open(W, names):
    W = np.array(W, dtype=np.float64, copy=True)
    jaw = W[:, names.index("jawOpen")]
    x = np.clip((jaw - 0.05) / 0.15, 0, 1)
    o = x * x * (3 - 2 * x)
    cols = [i for i, n in enumerate(names) if n.startswith("mouth") or n.startswith("jaw")]
    W[:, cols] *= (1 + 0.8 * o)[:, None]
    return np.clip(W, 0, 1)


def brows_with_jaw(W, names):
    W = np.array(W, dtype=np.float64, copy=True)
    jaw = W[:, names.index("jawOpen")]
    W[:, _cols(names, ["browInnerUp", "browOuterUp"])] += 1.2 * jaw[:, None]
    return np.clip(W, 0, 1)


def frown_mouth(W, names):
    W = np.array(W, dtype=np.float64, copy=True)
    W[:, _cols(names, ["mouthFrown"])] += 0.6
    return np.clip(W, 0, 1)


STYLES = {"sadder": sadder, "exaggerate_open": exaggerate_open, "brows_with_jaw": brows_with_jaw}
