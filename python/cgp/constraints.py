"""Multi-level editing constraints (paper section 3.3) and their plain-JSON form.

High level: `KeepSpeech`, `KeepExpression` (Eq. 5), `Timeline`, `Regions`. Mid level: `MarkerDistance` and the
presets `MouthWidth`, `MouthHeight`, `EyeOpenness`, `BrowHeight`, built on marker-layout roles. Low level:
`MarkerPosition` for one frame, every frame, or a trajectory over a frame range.

Every constraint except `Timeline` takes ``weight=1.0`` (>= 0; 0 disables it) and ``frames=None``: None means
every frame, an int ``f`` means that frame only, a pair ``(start, end)`` the half-open range ``start <= f < end``.
Frame numbers index the sequence passed to `cgp.solve_sequence`; `cgp.solve` with ``frame=None`` applies only
the constraints without a frame range.

Presets (two markers found through `MarkerLayout.role`):
  MouthWidth            mouth_corner_left  <-> mouth_corner_right
  MouthHeight           upper_lip_inner    <-> lower_lip_inner   (the inner lip opening)
  EyeOpenness(side)     eye_upper_<side>   <-> eye_lower_<side>
  BrowHeight(side)      brow_<side>        <-> eye_upper_<side>  (brow to upper eyelid)
with side "left" or "right" (the subject's own).
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import warnings
from typing import Any, Iterable, Sequence

import numpy as np

from . import _cgp, _json
from ._arrays import check_finite, float_array, number
from .errors import InvalidArgumentError, NonFiniteError

__all__ = ["Constraint", "KeepSpeech", "KeepExpression", "Timeline", "Regions", "MarkerDistance", "MouthWidth",
           "MouthHeight", "EyeOpenness", "BrowHeight", "MarkerPosition", "constraints_to_json",
           "constraints_from_json"]

JSON_FORMAT = "cgp.constraints"
JSON_VERSION = 1


def _check_weight(weight: Any, where: str = "weight") -> float:
    return number(weight, where, minimum=0)


def _check_int(v: Any, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (numbers.Integral, np.integer)):
        raise TypeError(f"{where} must be an integer, got {type(v).__name__}")
    return int(v)


def _check_frames(frames: Any, where: str = "frames") -> tuple[int, int] | None:
    """None, an int frame, or a half-open (start, end) pair -> None or (start, end)."""
    if frames is None:
        return None
    if isinstance(frames, (numbers.Integral, np.integer)) and not isinstance(frames, bool):
        f = int(frames)
        if f < 0:
            raise InvalidArgumentError(f"{where} = {f} is negative")
        return (f, f + 1)
    if isinstance(frames, (tuple, list)) and len(frames) == 2:
        start = _check_int(frames[0], f"{where}[0]")
        end = _check_int(frames[1], f"{where}[1]")
        if start < 0:
            raise InvalidArgumentError(f"{where}: start = {start} is negative")
        if end <= start:
            raise InvalidArgumentError(f"{where}: the range [{start}, {end}) is empty (end must be > start)")
        return (start, end)
    raise TypeError(f"{where} must be None, a frame index or a (start, end) pair, got {frames!r}")


def _check_side(side: Any) -> str:
    if side not in ("left", "right"):
        raise InvalidArgumentError(f"side must be 'left' or 'right', got {side!r}")
    return side


def _check_marker(m: Any, where: str):
    if isinstance(m, str):
        if not m:
            raise InvalidArgumentError(f"{where} is an empty marker name")
        return m
    if isinstance(m, (numbers.Integral, np.integer)) and not isinstance(m, bool):
        if int(m) < 0:
            raise InvalidArgumentError(f"{where} = {int(m)} is negative")
        return int(m)
    raise TypeError(f"{where} must be a marker name or index, got {type(m).__name__}")


class Constraint:
    """Base class. Subclasses define `_fields` (their JSON fields besides type/weight/frames) and `_add`."""

    _fields: tuple[str, ...] = ()
    _has_weight = True

    def __init__(self, weight: float = 1.0, frames=None):
        self.weight = _check_weight(weight)
        self.frames = _check_frames(frames)

    # ---- C list ----
    def _range(self) -> dict:
        start, end = self.frames if self.frames is not None else (0, -1)
        return {"weight": self.weight, "frame_begin": start, "frame_end": end}

    def _add(self, clist, model, mean_edit=None) -> None:  # pragma: no cover - abstract
        """Appends this constraint to the C list; mean_edit: the style's mean edit (d,) when one is known."""
        raise NotImplementedError

    # ---- JSON ----
    def to_dict(self) -> dict:
        d: dict[str, Any] = {"type": type(self).__name__}
        if self._has_weight:
            d["weight"] = self.weight
            d["frames"] = None if self.frames is None else list(self.frames)
        for f in self._fields:
            v = getattr(self, f)
            d[f] = v.tolist() if isinstance(v, np.ndarray) else v
        return d

    def __eq__(self, other) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        a, b = self.to_dict(), other.to_dict()
        return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)

    def __hash__(self):
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    def __repr__(self) -> str:
        d = self.to_dict()
        d.pop("type")
        args = ", ".join(f"{k}={v!r}" for k, v in d.items() if not (k == "frames" and v is None))
        return f"{type(self).__name__}({args})"


class _Keep(Constraint):
    _fields = ("offset",)
    _kind = ""

    def __init__(self, weight: float = 1.0, frames=None, offset=None):
        super().__init__(weight, frames)
        if offset is None or (isinstance(offset, str) and offset == "style"):
            self.offset = offset
        elif isinstance(offset, str):
            raise InvalidArgumentError(f"offset must be None, 'style' or an array of feature values, got {offset!r}")
        else:
            o = float_array(offset, "offset", ndim=1).copy()
            if o.size == 0:
                raise InvalidArgumentError("offset must hold one value per feature, got none")
            self.offset = check_finite(o, "offset")

    def to_dict(self) -> dict:
        d = super().to_dict()
        if self.offset is None:
            del d["offset"]  # Eq. 5 as written: the JSON of earlier versions
        return d

    def _add(self, clist, model, mean_edit=None):
        offset = self.offset
        if isinstance(offset, str):  # "style": the mean edit of the style's editing pairs
            if mean_edit is None:
                raise InvalidArgumentError("offset='style' needs a learnt style: use it in EditSession.apply, "
                                           "StyleModel.apply or cgp.Editor, or give the offset array")
            offset = mean_edit
        if offset is not None and len(offset) != model.n_features:
            raise InvalidArgumentError(f"offset has {len(offset)} values; the region model has "
                                       f"{model.n_features} features")
        clist.add_keep(self._kind, offset, **self._range())


class KeepSpeech(_Keep):
    """The speech-labelled feature components stay at their input values (Eq. 5: C = y_s - x_s).

    offset: None (Eq. 5 as written); "style", the mean edit of the style's editing pairs on those components
    (C = y_s - (x_s + mean edit_s)): the lips keep their input motion, so the lip-sync, while a change of
    mood, such as sadder, still moves their rest pose; or an array of d feature values. The offset is the same
    on every frame (the guard does not shrink it)."""

    _kind = "speech"


class KeepExpression(_Keep):
    """The expression-labelled feature components stay at their input values (C = y_e - x_e); offset as in
    KeepSpeech."""

    _kind = "expression"


class Timeline(Constraint):
    """The edit acts on frames start <= f < end only, blended in and out over `ease` frames at each border
    (smoothstep), so there is no pop. Outside the range the output is the input. Several timelines: union."""

    _fields = ("start", "end", "ease")
    _has_weight = False

    def __init__(self, start: int, end: int, ease: int = 0):
        super().__init__()
        self.start = _check_int(start, "start")
        self.end = _check_int(end, "end")
        self.ease = _check_int(ease, "ease")
        if self.start < 0:
            raise InvalidArgumentError(f"start = {self.start} is negative")
        if self.end <= self.start:
            raise InvalidArgumentError(f"end = {self.end} must be > start = {self.start}")
        if self.ease < 0:
            raise InvalidArgumentError(f"ease = {self.ease} is negative")

    def _add(self, clist, model, mean_edit=None):
        clist.add_timeline(self.start, self.end, self.ease)


class Regions(Constraint):
    """Only the named regions may change; every other region keeps its input features (so its markers are
    bit-identical to the input's when nothing else asks them to move)."""

    _fields = ("regions",)

    def __init__(self, regions: Iterable[str], weight: float = 1.0, frames=None):
        super().__init__(weight, frames)
        if isinstance(regions, str):
            regions = [regions]
        regions = list(regions)
        for i, r in enumerate(regions):
            if not isinstance(r, str):
                raise TypeError(f"regions[{i}] must be a region name, got {type(r).__name__}")
        self.regions = regions

    def _add(self, clist, model, mean_edit=None):
        names = tuple(model.region_names)
        for r in self.regions:
            if r not in names:
                raise InvalidArgumentError(f"Regions: unknown region '{r}'; the model has {list(names)}")
        clist.add_regions([1 if n in self.regions else 0 for n in names], **self._range())


class MarkerDistance(Constraint):
    """Distance between markers a and b (names or indices) reconstructed through the region model:
    ``value`` sets an absolute target (marker units), ``scale`` a target relative to the input frame's
    distance (``scale=1.1``: 10% wider). Neither: keep the input's distance (scale 1)."""

    _fields = ("a", "b", "value", "scale")

    def __init__(self, a, b, value: float | None = None, scale: float | None = None, weight: float = 1.0,
                 frames=None):
        super().__init__(weight, frames)
        self.a = _check_marker(a, "a")
        self.b = _check_marker(b, "b")
        self._init_target(value, scale)

    def _init_target(self, value, scale):
        if value is not None and scale is not None:
            raise InvalidArgumentError("give value (absolute) or scale (relative), not both")
        for name, v in (("value", value), ("scale", scale)):
            if v is not None:
                if isinstance(v, bool) or not isinstance(v, numbers.Real):
                    raise TypeError(f"{name} must be a number, got {type(v).__name__}")
                if not math.isfinite(float(v)):
                    raise NonFiniteError(f"{name} is {float(v)}; it must be finite")
                if float(v) < 0:
                    raise InvalidArgumentError(f"{name} = {float(v)} is negative")
        self.value = None if value is None else float(value)
        self.scale = None if scale is None else float(scale)

    def _markers(self, layout) -> tuple[int, int]:
        return layout.index(self.a), layout.index(self.b)

    def _add(self, clist, model, mean_edit=None):
        a, b = self._markers(model.layout)
        if a == b:
            raise InvalidArgumentError(f"{type(self).__name__}: both ends are marker {a}")
        if self.value is not None:
            clist.add_marker_distance(a, b, self.value, relative=False, **self._range())
        else:
            clist.add_marker_distance(a, b, 1.0 if self.scale is None else self.scale, relative=True,
                                      **self._range())


class _RoleDistance(MarkerDistance):
    _fields = ("value", "scale")
    _roles: tuple[str, str] = ("", "")

    def __init__(self, value: float | None = None, scale: float | None = None, weight: float = 1.0, frames=None):
        Constraint.__init__(self, weight, frames)
        self._init_target(value, scale)

    def roles(self) -> tuple[str, str]:
        return self._roles

    def _markers(self, layout):
        ra, rb = self.roles()
        return layout.role(ra), layout.role(rb)


class MouthWidth(_RoleDistance):
    """Distance mouth_corner_left <-> mouth_corner_right (the paper's example)."""
    _roles = ("mouth_corner_left", "mouth_corner_right")


class MouthHeight(_RoleDistance):
    """Distance upper_lip_inner <-> lower_lip_inner (the mouth opening)."""
    _roles = ("upper_lip_inner", "lower_lip_inner")


class _SidedDistance(_RoleDistance):
    _fields = ("side", "value", "scale")

    def __init__(self, side: str, value: float | None = None, scale: float | None = None, weight: float = 1.0,
                 frames=None):
        self.side = _check_side(side)
        super().__init__(value, scale, weight, frames)


class EyeOpenness(_SidedDistance):
    """Distance eye_upper_<side> <-> eye_lower_<side>."""

    def roles(self):
        return (f"eye_upper_{self.side}", f"eye_lower_{self.side}")


class BrowHeight(_SidedDistance):
    """Distance brow_<side> <-> eye_upper_<side> (brow to upper eyelid)."""

    def roles(self):
        return (f"brow_{self.side}", f"eye_upper_{self.side}")


class MarkerPosition(Constraint):
    """Position of one marker: ``target`` (3,) for the frames given (None: every frame; an int: one frame),
    or a trajectory (F', 3) over frames ``start .. start + F'`` (``frames`` = start, or (start, end) with
    end - start == F'; None: start 0)."""

    _fields = ("marker", "target")

    def __init__(self, marker, target, weight: float = 1.0, frames=None):
        self.marker = _check_marker(marker, "marker")
        t = float_array(target, "target")
        if not (t.shape == (3,) or (t.ndim == 2 and t.shape[1] == 3 and t.shape[0] >= 1)):
            raise InvalidArgumentError(f"target must have shape (3,) or (F', 3), got {t.shape}")
        self.target = check_finite(t, "target")
        if t.ndim == 2 and frames is not None and not isinstance(frames, (tuple, list)):
            frames = (_check_int(frames, "frames"), _check_int(frames, "frames") + t.shape[0])
        super().__init__(weight, frames)
        if t.ndim == 2:
            if self.frames is None:
                self.frames = (0, t.shape[0])
            if self.frames[1] - self.frames[0] != t.shape[0]:
                raise InvalidArgumentError(
                    f"frames {self.frames} span {self.frames[1] - self.frames[0]} frames but target has "
                    f"{t.shape[0]} rows")

    @property
    def is_trajectory(self) -> bool:
        return self.target.ndim == 2

    def _add(self, clist, model, mean_edit=None):
        m = model.layout.index(self.marker)
        if self.is_trajectory:
            clist.add_marker_trajectory(m, self.frames[0], self.target, weight=self.weight)
        else:
            clist.add_marker_position(m, self.target, **self._range())


_TYPES = {cls.__name__: cls for cls in (KeepSpeech, KeepExpression, Timeline, Regions, MarkerDistance, MouthWidth,
                                        MouthHeight, EyeOpenness, BrowHeight, MarkerPosition)}
# JSON fields of each type: required and optional (besides "type").
_SCHEMA = {
    "KeepSpeech": ((), ("weight", "frames", "offset")),
    "KeepExpression": ((), ("weight", "frames", "offset")),
    "Timeline": (("start", "end"), ("ease",)),
    "Regions": (("regions",), ("weight", "frames")),
    "MarkerDistance": (("a", "b"), ("value", "scale", "weight", "frames")),
    "MouthWidth": ((), ("value", "scale", "weight", "frames")),
    "MouthHeight": ((), ("value", "scale", "weight", "frames")),
    "EyeOpenness": (("side",), ("value", "scale", "weight", "frames")),
    "BrowHeight": (("side",), ("value", "scale", "weight", "frames")),
    "MarkerPosition": (("marker", "target"), ("weight", "frames")),
}


def build_c_list(constraints: Sequence[Constraint], model, mean_edit=None):
    """The C constraint list (cgp._cgp.Constraints) for `constraints` on `model` (one C entry each).
    mean_edit: the style's mean edit (d,), for KeepSpeech / KeepExpression with offset="style"."""
    clist = _cgp.Constraints()
    for i, c in enumerate(constraints):
        if not isinstance(c, Constraint):
            raise TypeError(f"constraints[{i}] is a {type(c).__name__}, not a cgp constraint")
        if isinstance(c, _Keep) and c._kind not in list(getattr(model, "labels", (c._kind,))):
            # a jaw-exercise take rightly has no speech components: the constraint holds nothing, say so once
            warnings.warn(f"constraints[{i}] ({type(c).__name__}) holds nothing: the region model has no component "
                          f"labelled {c._kind!r}; label components with RegionModel.set_labels(...) or the "
                          "labels property (see cgp.RegionModel)", UserWarning, stacklevel=3)
        try:
            c._add(clist, model, mean_edit)
        except InvalidArgumentError as e:
            raise type(e)(f"constraints[{i}] ({type(c).__name__}): {e}") from None
    return clist


def in_units(constraints, factor: float) -> tuple:
    """The constraints with their absolute lengths (MarkerDistance value, MarkerPosition target) multiplied by
    factor (copies; the others as they are): a take's constraints carried into a style's unit."""
    out = []
    for c in constraints:
        if isinstance(c, MarkerDistance) and c.value is not None:
            c = copy.copy(c)
            c.value = c.value * factor
        elif isinstance(c, MarkerPosition):
            c = copy.copy(c)
            c.target = c.target * factor
        out.append(c)
    return tuple(out)


def warn_unmet(constraints, reports, units: str = "data units") -> None:
    """One UserWarning per constraint that some frame could not meet (not one per frame): how many frames,
    the worst residual in data units and as a share of the change it asked for. A target outside what the
    region basis can reach is not met whatever the weight. reports: a sequence call's SolveReports (its
    columns read at once) or a list of SolveReport."""
    if not reports:
        return
    if hasattr(reports, "column"):
        active, met, residual, requested = (reports.column(k) for k in ("active", "met", "residual", "requested"))
    else:
        active, met, residual, requested = (np.array([getattr(r, k) for r in reports])
                                            for k in ("active", "met", "residual", "requested"))
    for i, c in enumerate(constraints):
        bad = np.flatnonzero(np.asarray(active[:, i], bool) & ~np.asarray(met[:, i], bool))
        if bad.size == 0:
            continue
        w = bad[np.argmax(residual[bad, i])]  # the first of the worst, as max() over the frames in order
        res, req = float(residual[w, i]), float(requested[w, i])
        share = res / req if req > 0 else float("inf")
        warnings.warn(f"constraints[{i}] ({type(c).__name__}) not met on {bad.size} of {len(reports)} frames: "
                      f"worst residual {res:.3g} {units} ({share:.1%} of the requested change "
                      f"{req:.3g}); the region basis cannot reach the target there",
                      UserWarning, stacklevel=3)


def constraints_to_json(constraints: Sequence[Constraint]) -> str:
    """Plain JSON for a list of constraints; `constraints_from_json` reads it back."""
    items = []
    for i, c in enumerate(constraints):
        if not isinstance(c, Constraint):
            raise TypeError(f"constraints[{i}] is a {type(c).__name__}, not a cgp constraint")
        items.append(c.to_dict())
    return json.dumps({"format": JSON_FORMAT, "version": JSON_VERSION, "constraints": items})


def constraints_from_json(text: str) -> list[Constraint]:
    """Parses `constraints_to_json` output, checking the schema; errors name the offending field."""
    if not isinstance(text, (str, bytes)):
        raise TypeError(f"text must be a JSON string, got {type(text).__name__}")
    try:
        doc = _json.loads(text)
    except json.JSONDecodeError as e:
        raise InvalidArgumentError(f"constraints JSON is malformed: {e}") from None
    if not isinstance(doc, dict):
        raise InvalidArgumentError("constraints JSON: expected an object with 'format', 'version', 'constraints'")
    if doc.get("format") != JSON_FORMAT:
        raise InvalidArgumentError(f"format: expected '{JSON_FORMAT}', got {doc.get('format')!r}")
    if doc.get("version") != JSON_VERSION:
        raise InvalidArgumentError(f"version: expected {JSON_VERSION}, got {doc.get('version')!r}")
    extra = set(doc) - {"format", "version", "constraints"}
    if extra:
        raise InvalidArgumentError(f"{sorted(extra)[0]}: unknown top-level field")
    items = doc.get("constraints")
    if not isinstance(items, list):
        raise InvalidArgumentError("constraints: expected a list")
    out = []
    for i, d in enumerate(items):
        where = f"constraints[{i}]"
        if not isinstance(d, dict):
            raise InvalidArgumentError(f"{where}: expected an object")
        t = d.get("type")
        if not isinstance(t, str) or t not in _SCHEMA:
            raise InvalidArgumentError(f"{where}.type: unknown constraint type {t!r} (known: {sorted(_SCHEMA)})")
        required, optional = _SCHEMA[t]
        for f in required:
            if f not in d:
                raise InvalidArgumentError(f"{where}.{f}: missing (required for {t})")
        for f in d:
            if f != "type" and f not in required and f not in optional:
                raise InvalidArgumentError(f"{where}.{f}: unknown field for {t}")
        kwargs = {k: v for k, v in d.items() if k != "type"}
        if "frames" in kwargs and isinstance(kwargs["frames"], list):
            kwargs["frames"] = tuple(kwargs["frames"])
        try:
            out.append(_TYPES[t](**kwargs))
        except (InvalidArgumentError, TypeError) as e:
            field = _guess_field(str(e), list(kwargs))
            raise InvalidArgumentError(f"{where}.{field}: {e}") from None
    return out


def _guess_field(msg: str, fields: list[str]) -> str:
    for f in sorted(fields, key=len, reverse=True):
        if msg.startswith(f) or f" {f} " in msg or f"{f}[" in msg or f"{f}:" in msg or f"{f} =" in msg:
            return f
    for f in ("target", "value", "scale", "side"):
        if f in msg:
            return f
    return fields[0] if fields else "type"
