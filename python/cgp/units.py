"""Length units: the names a Sequence may declare and the factors between them.

glTF, Blender, ARKit and Unity work in metres, Maya and Unreal in centimetres, C3D usually in millimetres. The
library's results do not depend on the unit (every length constant is relative to the data's own scale); the
declared unit matters when data of two units meet: a style applied to a take in another unit converts the take
to the style's unit and the result back, and writers that have a fixed unit (glTF: metres) convert."""

from __future__ import annotations

from .errors import InvalidArgumentError

#: metres per unit, for every unit a Sequence may declare
METRES_PER_UNIT = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}

_ALIASES = {"meter": "m", "meters": "m", "metre": "m", "metres": "m",
            "decimeter": "dm", "decimeters": "dm", "decimetre": "dm", "decimetres": "dm",
            "centimeter": "cm", "centimeters": "cm", "centimetre": "cm", "centimetres": "cm",
            "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
            "inch": "in", "inches": "in", '"': "in", "foot": "ft", "feet": "ft", "'": "ft"}


def canonical_unit(units, name: str = "units") -> str:
    """The canonical name ("m", "cm", "mm", "in", "ft", "dm") of a length unit; names are case-insensitive and
    the spelled-out forms ("millimetres", "inches", ...) are accepted. Anything else is refused, naming the
    list."""
    if not isinstance(units, str):
        raise TypeError(f"{name} must be a string such as 'mm', got {type(units).__name__}")
    u = units.strip()
    key = u.lower()
    key = _ALIASES.get(key, key)
    if key not in METRES_PER_UNIT:
        raise InvalidArgumentError(f"{name} = {units!r} is not a length unit; use one of "
                                   f"{', '.join(METRES_PER_UNIT)}")
    return key


def unit_factor(from_units: str, to_units: str) -> float:
    """The factor that turns lengths in `from_units` into `to_units` (e.g. unit_factor("m", "mm") == 1000)."""
    a, b = canonical_unit(from_units, "from_units"), canonical_unit(to_units, "to_units")
    return 1.0 if a == b else METRES_PER_UNIT[a] / METRES_PER_UNIT[b]
