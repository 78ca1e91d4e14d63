"""Marker layouts: marker names, the face region of each marker, and semantic roles (paper section 3.2).

`_L` / `_R` and `left` / `right` always mean the subject's own left and right (+x when the face looks
along +z with +y up, as in the ICT data).
"""

from __future__ import annotations

import json

from . import _json
from typing import Iterable, Mapping, Sequence

import numpy as np

from .errors import InvalidArgumentError

#: The six regions of the paper, in the order their features are concatenated.
REGIONS = ("forehead", "eyes", "left_cheek", "right_cheek", "mouth", "nose")

#: Roles that constraints and presets look up (a layout may define any subset, and more).
KNOWN_ROLES = (
    "mouth_corner_left", "mouth_corner_right", "upper_lip", "lower_lip", "upper_lip_inner",
    "lower_lip_inner", "chin",
    "eye_upper_left", "eye_lower_left", "eye_inner_left", "eye_outer_left",
    "eye_upper_right", "eye_lower_right", "eye_inner_right", "eye_outer_right",
    "brow_left", "brow_inner_left", "brow_outer_left", "brow_right", "brow_inner_right", "brow_outer_right",
    "nose_tip", "nose_bridge", "forehead_center", "jaw_left", "jaw_right",
)

UNASSIGNED = ""


def _side_pair(stem_names: Iterable[str]) -> list[str]:
    names = []
    for side in ("L", "R"):
        names += [f"{stem}_{side}" for stem in stem_names]
    return names


def _default_markers() -> list[tuple[str, str]]:
    forehead = _side_pair(["brow_inner", "brow_mid", "brow_outer"]) + [
        "forehead_center_low", "forehead_center_high", "forehead_low_L", "forehead_high_L",
        "forehead_low_R", "forehead_high_R", "temple_L", "temple_R"]
    eyes = _side_pair(["lid_upper_inner", "lid_upper_mid", "lid_upper_outer", "lid_lower_inner",
                       "lid_lower_mid", "lid_lower_outer", "eye_corner_inner", "eye_corner_outer"])
    cheek_stems = ["cheekbone_inner", "cheekbone_mid", "cheekbone_outer", "cheek_upper_inner",
                   "cheek_upper_outer", "cheek_mid_inner", "cheek_mid_outer", "nasolabial_upper",
                   "nasolabial_lower", "cheek_lower_inner", "cheek_lower_outer", "jaw_front", "jaw_mid",
                   "jaw_back"]
    mouth = ["mouth_corner_L", "mouth_corner_R"]
    mouth += [f"lip_upper_outer_{p}" for p in ("L2", "L1", "C", "R1", "R2")]
    mouth += [f"lip_lower_outer_{p}" for p in ("L2", "L1", "C", "R1", "R2")]
    mouth += [f"lip_upper_inner_{p}" for p in ("L", "C", "R")]
    mouth += [f"lip_lower_inner_{p}" for p in ("L", "C", "R")]
    mouth += ["chin_upper_C", "chin_C"]
    nose = ["nose_bridge_upper", "nose_bridge_lower", "nose_tip", "subnasale", "nostril_L", "nostril_R",
            "alar_L", "alar_R", "nose_side_upper_L", "nose_side_upper_R", "nose_side_lower_L",
            "nose_side_lower_R"]
    out = [(n, "forehead") for n in forehead] + [(n, "eyes") for n in eyes]
    out += [(f"{s}_L", "left_cheek") for s in cheek_stems] + [(f"{s}_R", "right_cheek") for s in cheek_stems]
    out += [(n, "mouth") for n in mouth] + [(n, "nose") for n in nose]
    return out


_DEFAULT_ROLES = {
    "mouth_corner_left": "mouth_corner_L", "mouth_corner_right": "mouth_corner_R",
    "upper_lip": "lip_upper_outer_C", "lower_lip": "lip_lower_outer_C",
    "upper_lip_inner": "lip_upper_inner_C", "lower_lip_inner": "lip_lower_inner_C", "chin": "chin_C",
    "eye_upper_left": "lid_upper_mid_L", "eye_lower_left": "lid_lower_mid_L",
    "eye_inner_left": "eye_corner_inner_L", "eye_outer_left": "eye_corner_outer_L",
    "eye_upper_right": "lid_upper_mid_R", "eye_lower_right": "lid_lower_mid_R",
    "eye_inner_right": "eye_corner_inner_R", "eye_outer_right": "eye_corner_outer_R",
    "brow_left": "brow_mid_L", "brow_inner_left": "brow_inner_L", "brow_outer_left": "brow_outer_L",
    "brow_right": "brow_mid_R", "brow_inner_right": "brow_inner_R", "brow_outer_right": "brow_outer_R",
    "nose_tip": "nose_tip", "nose_bridge": "nose_bridge_upper", "forehead_center": "forehead_center_high",
    "jaw_left": "jaw_mid_L", "jaw_right": "jaw_mid_R",
}

# Markers on skin that barely moves with expression: the usual choice for removing head motion.
_DEFAULT_STABILIZERS = ("forehead_center_high", "forehead_high_L", "forehead_high_R", "temple_L", "temple_R",
                        "nose_bridge_upper")


class MarkerLayout:
    """Marker names, the region of each marker and named roles.

    Parameters
    ----------
    names : sequence of str
        One unique name per marker, in the marker order of every (F, M, 3) array.
    regions : sequence of str, or None
        The region of each marker. None leaves the regions unassigned (a C3D or CSV file carries names only);
        learning then asks for them.
    roles : mapping role -> marker name, optional
        Semantic roles used by constraints (`mouth_corner_left`, ...; see KNOWN_ROLES).
    stabilizers : sequence of marker names, optional
        Markers that move rigidly with the head, used by default by `cgp.stabilize`.
    """

    def __init__(self, names: Sequence[str], regions: Sequence[str] | None = None,
                 roles: Mapping[str, str] | None = None, stabilizers: Sequence[str] | None = None):
        if isinstance(names, str):
            raise TypeError("names must be a sequence of marker names, not a single string")
        names = tuple(str(n) for n in names)
        if len(names) == 0:
            raise InvalidArgumentError("names: a layout needs at least one marker")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if not n:
                raise InvalidArgumentError(f"names[{i}] is empty")
            if n in seen:
                raise InvalidArgumentError(f"names: marker '{n}' appears twice (at {seen[n]} and {i})")
            seen[n] = i
        if regions is None:
            regions = (UNASSIGNED,) * len(names)
        else:
            if isinstance(regions, str):
                raise TypeError("regions must be a sequence with one region name per marker")
            regions = tuple(str(r) for r in regions)
            if len(regions) != len(names):
                raise InvalidArgumentError(
                    f"regions has {len(regions)} entries but names has {len(names)}: one region per marker")
        roles = dict(roles or {})
        for role, marker in roles.items():
            if marker not in seen:
                raise InvalidArgumentError(f"roles['{role}'] names marker '{marker}', which is not in names")
        stabilizers = tuple(stabilizers or ())
        for s in stabilizers:
            if s not in seen:
                raise InvalidArgumentError(f"stabilizers: marker '{s}' is not in names")
        self._names = names
        self._regions = regions
        self._roles = roles
        self._stabilizers = stabilizers
        self._index = seen

    # ---- construction ----

    @classmethod
    def default(cls) -> "MarkerLayout":
        """The project's 90-marker layout over the six regions REGIONS (14 forehead incl. brows, 16 eyes,
        14 per cheek, 20 mouth, 12 nose), with every role of KNOWN_ROLES and six stabilisers."""
        markers = _default_markers()
        return cls([n for n, _ in markers], [r for _, r in markers], _DEFAULT_ROLES, _DEFAULT_STABILIZERS)

    def to_dict(self) -> dict:
        """A plain, JSON-serialisable description (names, regions, roles, stabilizers)."""
        return {"names": list(self._names),
                "regions": None if not self.has_regions else list(self._regions),
                "roles": dict(self._roles), "stabilizers": list(self._stabilizers)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "MarkerLayout":
        if not isinstance(d, Mapping) or "names" not in d:
            raise InvalidArgumentError("layout: expected a mapping with at least a 'names' field")
        return cls(d["names"], d.get("regions"), d.get("roles"), d.get("stabilizers"))

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "MarkerLayout":
        try:
            d = _json.loads(text)
        except json.JSONDecodeError as e:
            raise InvalidArgumentError(f"layout JSON is malformed: {e}") from None
        try:
            return cls.from_dict(d)
        except InvalidArgumentError:
            raise
        except (TypeError, ValueError, AttributeError) as e:  # a field of the wrong JSON type
            raise InvalidArgumentError(f"layout JSON: {e}") from None

    def with_regions(self, regions: Sequence[str] | Mapping[str, str]) -> "MarkerLayout":
        """A copy with regions assigned: a sequence (one per marker) or a mapping marker name -> region."""
        if isinstance(regions, Mapping):
            missing = [n for n in self._names if n not in regions]
            if missing:
                raise InvalidArgumentError(f"regions: no region given for marker(s) {missing[:5]}")
            regions = [regions[n] for n in self._names]
        return MarkerLayout(self._names, regions, self._roles, self._stabilizers)

    # ---- queries ----

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def regions(self) -> tuple[str, ...]:
        """The region of each marker ('' where unassigned)."""
        return self._regions

    @property
    def roles(self) -> dict[str, str]:
        return dict(self._roles)

    @property
    def stabilizers(self) -> tuple[str, ...]:
        return self._stabilizers

    @property
    def has_regions(self) -> bool:
        return all(r != UNASSIGNED for r in self._regions)

    @property
    def region_names(self) -> tuple[str, ...]:
        """The distinct regions: those of REGIONS first in that order, then others in order of appearance."""
        present = list(dict.fromkeys(r for r in self._regions if r != UNASSIGNED))
        known = [r for r in REGIONS if r in present]
        return tuple(known + [r for r in present if r not in REGIONS])

    def __len__(self) -> int:
        return len(self._names)

    @property
    def n_markers(self) -> int:
        return len(self._names)

    def index(self, name: str) -> int:
        """The index of a marker by name (an int is passed through after a range check)."""
        if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
            if not 0 <= int(name) < len(self._names):
                raise InvalidArgumentError(f"marker index {int(name)} is outside [0, {len(self._names)})")
            return int(name)
        try:
            return self._index[name]
        except KeyError:
            raise InvalidArgumentError(f"unknown marker '{name}' (the layout has {len(self._names)} markers)") \
                from None

    def indices(self, names: Iterable) -> np.ndarray:
        return np.array([self.index(n) for n in names], dtype=np.int64)

    def region_indices(self, region: str) -> np.ndarray:
        """Indices of the markers of a region, in marker order."""
        if region not in self.region_names:
            raise InvalidArgumentError(f"unknown region '{region}'; the layout has {list(self.region_names)}")
        return np.array([i for i, r in enumerate(self._regions) if r == region], dtype=np.int64)

    def role(self, role: str) -> int:
        """The marker index that plays `role`; a clear error naming the role when the layout lacks it."""
        if role not in self._roles:
            raise InvalidArgumentError(
                f"the marker layout has no role '{role}' (it defines: {sorted(self._roles) or 'none'}); "
                f"pass roles={{'{role}': <marker name>}} to MarkerLayout")
        return self._index[self._roles[role]]

    def __eq__(self, other) -> bool:
        return (isinstance(other, MarkerLayout) and self._names == other._names
                and self._regions == other._regions and self._roles == other._roles
                and self._stabilizers == other._stabilizers)

    def __hash__(self):
        return hash((self._names, self._regions))

    def __repr__(self) -> str:
        counts = ", ".join(f"{r}={sum(1 for x in self._regions if x == r)}" for r in self.region_names)
        return f"MarkerLayout({len(self._names)} markers{': ' + counts if counts else ', regions unassigned'})"
