"""The result types of an edit (EditResult, Result) and what completes one for its sequence: the one mesh
path of results (result_meshes) and the rig weights of a weight-track take (attach_rig_weights). Plain data:
this module imports no other part of the package, so the modules that make results (pipeline, style, batch,
the studio) import it without a cycle."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class EditResult:
    """One edited frame: its markers (M, 3) and, when the sequence has a mesh, its mesh vertices (n, 3)."""

    frame: int
    markers: np.ndarray
    mesh: np.ndarray | None = None


@dataclass
class Result:
    """A whole edited sequence.

    markers (F, M, 3); mesh (F, n, 3) or None; confidence (F,) in [0, 1] (1 = like an edited frame, toward 0
    = unlike any); report: "frames", per-frame constraint reports (or None without constraints), "timings" in
    seconds, and per frame (F,) "guard_factor" (the share of the predicted edit kept: 1 with the guard off) and
    "novelty" (1 on frames like the sequence the style was learnt on, toward 0 on frames unlike all of it; 1 with
    the guard off). On a sequence made from a weight track (``sequence.rig`` set): weights (F, K), the
    edited weights (in the space cgp.weight_space describes; report "weight_space" says which), and report
    "rig_residual" (F,), the RMS marker distance those weights leave from the edited markers, in the rig's units.
    sequence: the cgp.Sequence it was made from (set by EditSession.apply and StyleModel.apply), for `save`.
    """

    markers: np.ndarray
    mesh: np.ndarray | None
    confidence: np.ndarray
    report: dict = field(default_factory=dict)
    weights: np.ndarray | None = None
    sequence: object = field(default=None, repr=False, compare=False)

    def save(self, path, weights: bool | None = None, frames_mesh: bool = False, **options) -> None:
        """Write the result by extension, as `cgp edit` / `cgp transfer` do (cgp.formats.save_result): for a
        sequence read from a weight track with ``rig=``, its edited weights (``.csv`` a Live Link Face CSV over
        the input take, ``.npz`` a weight track, ``.glb`` the rig's morph targets), as Sequence.save writes the
        sequence's; otherwise, or with weights=False, the edited sequence (``.npz`` markers with the rest mesh,
        or the per-frame meshes with frames_mesh=True; ``.glb`` the mesh animation; ``.c3d`` / ``.csv``
        markers; an ``.obj`` pattern one mesh per frame)."""
        from .formats import save_result  # formats imports the sequence module; results stays import-free
        save_result(self, path, weights=weights, frames_mesh=frames_mesh, **options)


def _has_rig(result: Result, sequence) -> bool:
    rig = getattr(sequence, "rig", None)
    return rig is not None and rig.marker_vertices is not None and result.markers.shape[1] == len(rig.marker_vertices)


def attach_rig_weights(result: Result, sequence, threads: int | None = None) -> Result:
    """result.weights and result.report["rig_residual"] when `sequence` came from a rig (else unchanged)."""
    rig = getattr(sequence, "rig", None)
    if rig is not None and rig.marker_vertices is not None and result.markers.shape[1] == len(rig.marker_vertices):
        t0 = time.perf_counter()
        result.weights, rep = rig.solve_weights(result.markers, threads=int(threads or 0), return_report=True)
        result.report["rig_residual"] = rep["rig_residual"]
        result.report.setdefault("timings", {})["rig"] = time.perf_counter() - t0
    return result


def result_meshes(seq, deformer, markers: np.ndarray, frames=slice(None), dtype="float32", progress=None, out=None):
    """The one mesh path of results (sessions, transfer, CLI, studio export): meshes (K, n, 3) for edited
    markers (K, M, 3) of the given frames, with `deformer` the sequence's marker deformer (every marker a handle;
    built once per face and reused). From a rest mesh, the thin-shell deformation that puts the handles on the
    markers; for a mesh sequence, each frame's own mesh plus the deformation of the marker edit, so detail the
    markers never saw is kept. progress: as ThinShellDeformer.deform_sequence's (the share of frames deformed).
    out: None, or a C-contiguous (K, n, 3) array of `dtype` the rest-mesh meshes are written into (returned)."""
    if seq.is_mesh_sequence:
        rest_h = seq.rest_vertices[seq.marker_vertices]
        disp = deformer.deform_sequence(rest_h[None] + (markers - seq.markers[frames]),
                                        progress=progress) - seq.rest_vertices[None]
        return (seq.mesh_vertices[frames] + disp).astype(dtype, copy=False)
    return deformer.deform_sequence(markers, out=out, dtype=dtype, progress=progress)
