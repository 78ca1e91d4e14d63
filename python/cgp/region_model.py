"""The region-based PCA + ICA face model (paper section 3.2) and its speech/expression labels.

Features
--------
Per region r (markers of one layout region), the C library keeps the mean E_r, a PCA basis P_r holding at
least `variance` of the region's training variance (or a fixed count) and a FastICA mixing A_r (symmetric
FastICA, logcosh contrast, started from a Gaussian matrix drawn from `seed`). A frame's features are the
concatenated ICA coefficients, regions in `region_names` order (REGIONS order first). Each component is scaled
to physical units: its decode column has unit norm in marker space, so one feature unit moves the region's
markers by one data unit (e.g. 1 mm) in total. Decoding is affine, ``x = offset + J @ y``
(`decode_affine`), and region r's features depend only on region r's markers.

Speech labels (after Cao et al. 2003, as in the paper)
------------------------------------------------------
Only components of the `speech_regions` (default: "mouth"; "global" in global mode) can be speech. For each
such component j with training series y_j (mean removed, Hann-windowed periodogram at `fps`):

- ``share_j = syl_j / (syl_j + low_j)``: the share of its power in the syllable band 2-8 Hz against the power
  below 1 Hz (slow, held expressions);
- ``rel_j = min(1, share_j / max(share_s, 0.1))`` where s is the region's strongest component (largest energy;
  features are in physical units). A fixed threshold on share_j is fragile: on a real speech track (ICT face
  driven by FACEGOOD 2_01) the jaw component had only 26 % of its power in 2-8 Hz, while a slow upper-lip
  raise had 10 %. The 0.1 floor keeps a track without speech-rate motion from having speech components;
- ``corr_j = |pearson(y_j, opening)|`` with the mouth opening ``|x[upper_lip_inner] - x[lower_lip_inner]|``
  (roles; `upper_lip`/`lower_lip` as a fallback), 0 when the layout has neither pair;
- ``score_j = max(rel_j, corr_j)``; the label is "speech" when ``score_j >= 0.5``.

Components outside the speech regions score 0 and are "expression". `speech_scores` exposes the scores;
`set_labels` / the `labels` setter override labels (they are saved with the model).
"""

from __future__ import annotations

import json
import os
import warnings
from typing import Mapping

import numpy as np

from . import _cgp, _json
from ._arrays import float_array, positive_number
from .errors import FileFormatError, InvalidArgumentError
from .formats._io import fspath, require_file
from .layout import MarkerLayout

SPEECH = "speech"
EXPRESSION = "expression"
_LABELS = (EXPRESSION, SPEECH)

#: The syllable band and the speech threshold of the labelling rule (see the module docstring).
SYLLABLE_BAND_HZ = (2.0, 8.0)
SLOW_BAND_HZ = 1.0
SHARE_FLOOR = 0.1
SPEECH_THRESHOLD = 0.5


def _markers_array(markers, name="markers"):
    if hasattr(markers, "markers") and not isinstance(markers, np.ndarray):  # a cgp.Sequence
        markers = markers.markers
    return float_array(markers, name)


def _mouth_opening(markers: np.ndarray, layout: MarkerLayout):
    roles = layout.roles
    for up, lo in (("upper_lip_inner", "lower_lip_inner"), ("upper_lip", "lower_lip")):
        if up in roles and lo in roles:
            return np.linalg.norm(markers[:, layout.role(up)] - markers[:, layout.role(lo)], axis=1)
    return None


def speech_scores(features: np.ndarray, feature_regions: np.ndarray, eligible_regions, fps: float,
                  opening: np.ndarray | None = None) -> np.ndarray:
    """The speech score of each feature by the rule of the module docstring.

    features (F, d) training features; feature_regions (d,) region index per feature; eligible_regions the
    region indices whose components may be speech; opening (F,) the mouth opening per frame or None.
    """
    features = np.asarray(features, dtype=np.float64)
    F, d = features.shape
    scores = np.zeros(d)
    if F < 4 or d == 0:
        return scores
    y = features - features.mean(axis=0)
    spec = np.abs(np.fft.rfft(y * np.hanning(F)[:, None], axis=0)) ** 2
    freq = np.fft.rfftfreq(F, d=1.0 / fps)
    syl = spec[(freq >= SYLLABLE_BAND_HZ[0]) & (freq <= SYLLABLE_BAND_HZ[1])].sum(axis=0)
    low = spec[(freq > 0) & (freq < SLOW_BAND_HZ)].sum(axis=0)
    tot = syl + low
    share = np.where(tot > 0, syl / np.where(tot > 0, tot, 1.0), 0.0)
    corr = np.zeros(d)
    if opening is not None and np.std(opening) > 0:
        o = opening - opening.mean()
        sd = np.sqrt((y ** 2).sum(axis=0) * (o ** 2).sum())
        corr = np.where(sd > 0, np.abs(o @ y) / np.where(sd > 0, sd, 1.0), 0.0)
    energy = (y ** 2).sum(axis=0)
    for r in eligible_regions:
        sel = np.flatnonzero(feature_regions == r)
        if sel.size == 0:
            continue
        ref = max(share[sel[int(np.argmax(energy[sel]))]], SHARE_FLOOR)
        rel = np.minimum(1.0, share[sel] / ref)
        scores[sel] = np.maximum(rel, corr[sel])
    return scores


#: Residual above which an edited frame adds a basis direction, relative to the model's length scale (the
#: face size): 8e-4, i.e. 0.05 mm on a 63 mm face (the ICT and facecap faces of bench/quality), the absolute value
#: measured good in millimetres before.
AUGMENT_THRESHOLD_REL = 8e-4

class RegionModel:
    """A fitted region-based PCA + ICA model. Make one with `RegionModel.fit` or `RegionModel.load`.

    Threads: encode, decode, augment (which returns a new model) and the properties read the C handle (const
    in cgp.h) and may be called from many threads at once. `set_labels` (and the `labels` setter) modify the
    model in place: not while another thread uses the same model (documented, not locked), and never on a
    style's model (`is_view`: a read-only view of the style's own; StateError).
    """

    def __init__(self, handle, layout: MarkerLayout, region_names, mode: str, fps: float, speech_regions):
        self._h = handle
        self._layout = layout
        self._region_names = tuple(region_names)
        self._mode = mode
        self._fps = float(fps)
        self._speech_regions = tuple(speech_regions)

    # ---- construction ----

    @classmethod
    def fit(cls, markers, layout: MarkerLayout, variance: float = 0.95, components=None, seed: int = 0,
            mode: str = "regions", fps: float = 30.0, speech_regions=None, max_iter: int = 200,
            tol: float = 1e-4, static_tol: float = 1e-6, threads: int = 0, progress=None) -> "RegionModel":
        """Fits the model to training markers (F, M, 3) (F >= 2) in the marker order of `layout`.

        components: None (keep >= `variance` per region), an int (the same count in every region), a dict
        region name -> count (other regions by variance), or a sequence with one count per region in
        `region_names` order (REGIONS order first, e.g. the paper's 4/8/3/3/6/3). mode: "regions" (one model
        per layout region) or "global" (one region, "global", holding every marker: the paper's Fig. 3
        comparison). fps: the frame rate of `markers`, used by the speech labels. speech_regions: the regions
        whose components may be speech (default ("mouth",), or ("global",) in global mode). A region that does
        not move (RMS motion <= static_tol x the face size) gets no components and a warning; `augment` can give it some.
        progress: None, or a callable taking the share of fit stages done (each region's PCA, the ICA, the
        assembly; cgp_region_model_opts.progress); a true return raises cgp.errors.CancelledError, an
        exception it raises propagates.
        """
        if not isinstance(layout, MarkerLayout):
            raise TypeError("layout must be a cgp.MarkerLayout")
        x = _markers_array(markers)
        if x.ndim != 3 or x.shape[2] != 3:
            raise InvalidArgumentError(f"markers must have shape (F, M, 3), got {x.shape}")
        if x.shape[1] != len(layout):
            raise InvalidArgumentError(
                f"markers has {x.shape[1]} markers per frame but the layout has {len(layout)}")
        if mode not in ("regions", "global"):
            raise InvalidArgumentError(f"mode must be 'regions' or 'global', got {mode!r}")
        fps = positive_number(fps, "fps")
        if mode == "regions":
            if not layout.has_regions:
                raise InvalidArgumentError("layout: every marker needs a region (use layout.with_regions)")
            names = layout.region_names
            lookup = {r: i for i, r in enumerate(names)}
            marker_regions = np.array([lookup[r] for r in layout.regions], dtype=np.int64)
        else:
            names = ("global",)
            marker_regions = np.zeros(len(layout), dtype=np.int64)
        comps = cls._components_array(components, names)
        if speech_regions is None:
            speech_regions = ("global",) if mode == "global" else ("mouth",)
        if isinstance(speech_regions, str):
            speech_regions = (speech_regions,)
        speech_regions = tuple(speech_regions)
        for s in speech_regions:
            if s not in names:
                if mode == "regions" and s == "mouth":
                    continue  # a layout without a mouth simply has no speech components
                raise InvalidArgumentError(f"speech_regions: unknown region '{s}'; the model has {list(names)}")
        h = _cgp.RegionModel.fit(x, marker_regions, len(names), variance=variance, components=comps,
                                 seed=int(seed), max_iter=int(max_iter), tol=float(tol),
                                 static_tol=float(static_tol), threads=int(threads), progress=progress)
        model = cls(h, layout, names, mode, fps, speech_regions)
        for r, name in enumerate(names):
            info = h.region_info(r)
            if info["n_components"] == 0 and (comps is None or comps[r] != 0):
                warnings.warn(f"region '{name}' does not move in the training frames: it gets no components "
                              f"(model.augment can add some)", stacklevel=2)
            elif not info["ica_converged"]:
                warnings.warn(f"FastICA of region '{name}' did not converge in {max_iter} iterations "
                              f"(tol {tol}); the features are still a valid basis", stacklevel=2)
        model._label_from(x)
        model._store_metadata()
        return model

    @staticmethod
    def _components_array(components, names):
        if components is None:
            return None
        if isinstance(components, bool):
            raise TypeError("components must be None, an int, a dict region -> count or a sequence of counts")
        if isinstance(components, (int, np.integer)):
            if components < 0:
                raise InvalidArgumentError(f"components = {components} must be >= 0")
            return np.full(len(names), int(components), dtype=np.int64)
        if isinstance(components, Mapping):
            out = np.full(len(names), -1, dtype=np.int64)
            for k, v in components.items():
                if k not in names:
                    raise InvalidArgumentError(f"components: unknown region '{k}'; the model has {list(names)}")
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                    raise InvalidArgumentError(f"components['{k}'] = {v!r} must be an integer >= 0")
                out[names.index(k)] = int(v)
            return out
        if isinstance(components, str):
            raise TypeError("components must be None, an int, a dict region -> count or a sequence of counts")
        seq = list(components)
        if len(seq) != len(names):
            raise InvalidArgumentError(
                f"components has {len(seq)} counts but the model has {len(names)} regions {list(names)}")
        for i, v in enumerate(seq):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InvalidArgumentError(f"components[{i}] ({names[i]}) = {v!r} must be an integer >= 0")
        return np.array(seq, dtype=np.int64)

    def copy(self) -> "RegionModel":
        """An independent model equal to this one (cgp_region_model_copy), e.g. of a style's read-only view to
        relabel."""
        return RegionModel(self._h.copy(), self._layout, self._region_names, self._mode, self._fps,
                           self._speech_regions)

    @property
    def is_view(self) -> bool:
        """True for a style's model (StyleModel.region_model): a read-only view of the C style's own, borrowed,
        not copied; set_labels raises StateError on it (copy() first)."""
        return bool(self._h.is_view)

    def _label_from(self, training: np.ndarray):
        y = self._h.encode(training)
        eligible = [self._region_names.index(s) for s in self._speech_regions if s in self._region_names]
        opening = _mouth_opening(training, self._layout)
        scores = speech_scores(y, self.feature_regions, eligible, self._fps, opening)
        labels = (scores >= SPEECH_THRESHOLD).astype(np.int64)
        self._h.set_labels(labels, scores)

    def _store_metadata(self):
        meta = {"layout": self._layout.to_dict(), "region_names": list(self._region_names), "mode": self._mode,
                "fps": self._fps, "speech_regions": list(self._speech_regions)}
        self._h.set_metadata(json.dumps(meta).encode())

    # ---- encode / decode ----

    def encode(self, markers, threads: int = 0) -> np.ndarray:
        """Features of markers: (M, 3) -> (d,), (F, M, 3) -> (F, d)."""
        x = _markers_array(markers)
        M = self.n_markers
        if x.ndim not in (2, 3) or x.shape[-2:] != (M, 3):
            raise InvalidArgumentError(f"markers must have shape ({M}, 3) or (F, {M}, 3), got {x.shape}")
        if x.ndim == 2:
            return self._h.encode(x[None], threads)[0]
        return self._h.encode(x, threads)

    def decode(self, features, threads: int = 0) -> np.ndarray:
        """Markers of features: (d,) -> (M, 3), (F, d) -> (F, M, 3). E_r + P_r A_r y_r per region (scaled)."""
        y = _markers_array(features, "features")
        d = self.n_features
        if y.ndim not in (1, 2) or y.shape[-1] != d:
            raise InvalidArgumentError(f"features must have shape ({d},) or (F, {d}), got {y.shape}")
        if y.ndim == 1:
            return self._h.decode(y[None], threads)[0]
        return self._h.decode(y, threads)

    def decode_affine(self):
        """(offset (3M,), J (3M, d)) with ``decode(y).reshape(-1) == offset + J @ y`` (J is constant)."""
        return self._h.decode_affine()

    # ---- augment ----

    @property
    def length_scale(self) -> float:
        """The model's length scale L in data units: the RMS distance of its mean face's markers from their
        centroid (the face size; cgp_region_model_length_scale). Every length constant of an editing session
        is relative to it, so results do not depend on the unit the markers are in."""
        return float(self._h.length_scale)

    def augment(self, frames, threshold: float | None = None) -> "RegionModel":
        """A NEW model (self is unchanged) whose regions also span the given frames (K, M, 3).

        Per region, the frames' residual outside the current basis is decomposed into principal directions and
        every direction along which some frame's residual exceeds `threshold` (data units; default None:
        AUGMENT_THRESHOLD_REL x length_scale, 0.05 mm on a 63 mm face; for one frame, the
        residual's norm) becomes a new unit-norm component appended at the end of that region's block, labelled "expression". Existing
        features keep their exact meaning (their encode/decode is unchanged), so a GP trained on old features
        can be refit after re-encoding; only the indices of later regions shift (see `slices`).
        `added` of the new model holds the count per region.
        """
        x = _markers_array(frames, "frames")
        if x.ndim == 2:
            x = x[None]
        M = self.n_markers
        if x.ndim != 3 or x.shape[1:] != (M, 3):
            raise InvalidArgumentError(f"frames must have shape (K, {M}, 3) or ({M}, 3), got {x.shape}")
        if threshold is None:
            threshold = AUGMENT_THRESHOLD_REL * self.length_scale
        try:
            threshold = float(threshold)
        except (TypeError, ValueError):
            raise TypeError("threshold must be a number") from None
        h = self._h.copy()
        added = h.augment(x, threshold)
        out = RegionModel(h, self._layout, self._region_names, self._mode, self._fps, self._speech_regions)
        out.added = {name: int(added[r]) for r, name in enumerate(self._region_names)}
        return out

    # ---- labels ----

    @property
    def labels(self) -> np.ndarray:
        """Per feature "speech" or "expression" (a copy; assign or call set_labels to override)."""
        lab, _ = self._h.labels()
        return np.array([_LABELS[v] for v in lab], dtype="<U10")

    @labels.setter
    def labels(self, value):
        self.set_labels(value)

    def set_labels(self, labels) -> "RegionModel":
        """Overrides labels: a sequence of d "speech"/"expression" strings, or a mapping feature index ->
        label (the others unchanged). Returns self."""
        current = self._h.labels()[0].astype(np.int64)
        if isinstance(labels, Mapping):
            items = labels.items()
        else:
            if isinstance(labels, str):
                raise TypeError("labels must be a sequence of 'speech'/'expression' strings or a mapping")
            seq = list(labels)
            if len(seq) != self.n_features:
                raise InvalidArgumentError(f"labels has {len(seq)} entries but the model has {self.n_features} "
                                           f"features")
            items = enumerate(seq)
        for j, v in items:
            if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 0 <= j < self.n_features:
                raise InvalidArgumentError(f"labels: feature index {j!r} is outside [0, {self.n_features})")
            if v not in _LABELS:
                raise InvalidArgumentError(f"labels[{j}] = {v!r} must be 'speech' or 'expression'")
            current[j] = _LABELS.index(v)
        self._h.set_labels(current, None)
        return self

    @property
    def speech_scores(self) -> np.ndarray:
        """Per feature speech score of the labelling rule (0 outside the speech regions and for augmented
        components)."""
        return self._h.labels()[1]

    # ---- structure ----

    @property
    def layout(self) -> MarkerLayout:
        return self._layout

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def region_names(self) -> tuple:
        """Regions in feature order (REGIONS order first; ("global",) in global mode)."""
        return self._region_names

    @property
    def n_features(self) -> int:
        return self._h.n_features

    @property
    def n_markers(self) -> int:
        return self._h.n_markers

    @property
    def n_components(self) -> dict:
        """Region name -> number of components (features)."""
        return {name: self._h.region_info(r)["n_components"] for r, name in enumerate(self._region_names)}

    @property
    def slices(self) -> dict:
        """Region name -> slice of the feature vector."""
        out = {}
        for r, name in enumerate(self._region_names):
            info = self._h.region_info(r)
            out[name] = slice(info["feature_offset"], info["feature_offset"] + info["n_components"])
        return out

    @property
    def explained_variance(self) -> dict:
        """Region name -> share of its training variance kept by the fitted PCA basis."""
        return {name: self._h.region_info(r)["explained_variance"] for r, name in enumerate(self._region_names)}

    def region_info(self, region: str) -> dict:
        """Facts of one region (markers, components, variance, FastICA iterations and convergence)."""
        if region not in self._region_names:
            raise InvalidArgumentError(f"unknown region '{region}'; the model has {list(self._region_names)}")
        return self._h.region_info(self._region_names.index(region))

    @property
    def feature_regions(self) -> np.ndarray:
        """(d,) region index (into region_names) of each feature."""
        return self._h.feature_regions()

    @property
    def marker_regions(self) -> np.ndarray:
        """(M,) region index (into region_names) of each marker."""
        return self._h.marker_regions()

    # ---- files ----

    def save(self, path) -> None:
        """Saves to a versioned, checksummed libcgp file (kind 'REGM'; written atomically)."""
        self._h.save(fspath(path))

    @classmethod
    def load(cls, path) -> "RegionModel":
        """Loads a file written by `save`; damaged, truncated or newer files raise cgp.errors.FileFormatError
        / FileVersionError."""
        path = fspath(path)
        require_file(path)  # before the C loader opens it: a FIFO would block, a device never end
        return cls._from_handle(_cgp.RegionModel.load(path), os.fspath(path))

    @classmethod
    def _from_handle(cls, h, where: str) -> "RegionModel":
        """The model of a C handle (a loaded file, or a copy of a style's: cgp_region_model_copy), its layout and
        names read from the model's own metadata."""
        try:
            meta = _json.loads(h.metadata().decode())
            layout = MarkerLayout.from_dict(meta["layout"])
            return cls(h, layout, meta["region_names"], meta["mode"], meta["fps"], meta["speech_regions"])
        except (ValueError, KeyError, TypeError) as e:
            raise FileFormatError(f"{where}: the model's metadata is damaged ({e})") from None

    def __repr__(self) -> str:
        comps = ", ".join(f"{k}={v}" for k, v in self.n_components.items())
        return f"RegionModel({self.n_markers} markers, {self.n_features} features: {comps})"
