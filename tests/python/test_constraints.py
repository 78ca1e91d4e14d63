"""Constraint classes: validation, presets on layout roles, JSON round-trip and schema errors."""
import json

import numpy as np
import pytest

import cgp
from cgp import errors as E
from cgp.constraints import build_c_list


def all_kinds():
    return [
        cgp.KeepSpeech(), cgp.KeepExpression(weight=2.5, frames=(3, 9)), cgp.Timeline(4, 40, ease=5),
        cgp.Regions(["mouth", "eyes"], weight=0.5), cgp.MarkerDistance("nose_tip", 3, value=12.5, frames=7),
        cgp.MarkerDistance(0, 1, scale=1.1), cgp.MarkerDistance("chin_C", "nose_tip"),
        cgp.MouthWidth(scale=1.1), cgp.MouthHeight(value=8.0, weight=3.0), cgp.EyeOpenness("left", scale=0.5),
        cgp.BrowHeight("right", value=14.0, frames=(0, 20)),
        cgp.MarkerPosition("chin_C", [1.0, 2.0, 3.0], frames=12),
        cgp.MarkerPosition(5, np.arange(12.0).reshape(4, 3), frames=20),
        cgp.MarkerPosition(6, np.ones((2, 3)), frames=(1, 3), weight=0.0),
    ]


def test_json_round_trip():
    cons = all_kinds()
    text = cgp.constraints_to_json(cons)
    doc = json.loads(text)
    assert doc["format"] == "cgp.constraints" and doc["version"] == 1
    assert [d["type"] for d in doc["constraints"]] == [type(c).__name__ for c in cons]
    back = cgp.constraints_from_json(text)
    assert back == cons
    assert cgp.constraints_to_json(back) == text
    # the fields a reader sees
    d = doc["constraints"][12]
    assert d["frames"] == [20, 24] and np.array_equal(np.array(d["target"]), np.arange(12.0).reshape(4, 3))
    assert doc["constraints"][9] == {"type": "EyeOpenness", "weight": 1.0, "frames": None, "side": "left",
                                     "value": None, "scale": 0.5}
    assert back[12].is_trajectory and not back[11].is_trajectory


def wrap(*items):
    return json.dumps({"format": "cgp.constraints", "version": 1, "constraints": list(items)})


@pytest.mark.parametrize("text, where", [
    ("{not json", "malformed"),
    (json.dumps({"format": "other", "version": 1, "constraints": []}), "format"),
    (json.dumps({"format": "cgp.constraints", "version": 9, "constraints": []}), "version"),
    (json.dumps({"format": "cgp.constraints", "version": 1, "constraints": {}}), "constraints"),
    (wrap({"type": "Nope"}), r"constraints\[0\]\.type"),
    (wrap({"type": "KeepSpeech"}, {"type": "Timeline", "start": 3}), r"constraints\[1\]\.end"),
    (wrap({"type": "KeepSpeech", "weight": -2}), r"constraints\[0\]\.weight"),
    (wrap({"type": "KeepSpeech", "weight": "heavy"}), r"constraints\[0\]\.weight"),
    (wrap({"type": "KeepSpeech", "colour": 1}), r"constraints\[0\]\.colour"),
    (wrap({"type": "KeepSpeech", "frames": [5, 2]}), r"constraints\[0\]\.frames"),
    (wrap({"type": "MarkerPosition", "marker": 1, "target": [1, 2]}), r"constraints\[0\]\.target"),
    (wrap({"type": "MarkerDistance", "a": 1, "b": 2, "value": 1, "scale": 2}), r"constraints\[0\]\.value"),
    (wrap({"type": "EyeOpenness", "side": "up"}), r"constraints\[0\]\.side"),
    (wrap({"type": "Regions", "regions": [1, 2]}), r"constraints\[0\]\.regions"),
    (wrap(["KeepSpeech"]), r"constraints\[0\]"),
])
def test_json_schema_errors_name_the_field(text, where):
    with pytest.raises(E.InvalidArgumentError, match=where):
        cgp.constraints_from_json(text)


def test_constructor_validation():
    with pytest.raises(E.InvalidArgumentError, match="weight"):
        cgp.MouthWidth(weight=-0.1)
    with pytest.raises(E.NonFiniteError, match="weight"):
        cgp.KeepSpeech(weight=float("inf"))
    with pytest.raises(TypeError, match="weight"):
        cgp.KeepSpeech(weight="1")
    with pytest.raises(E.InvalidArgumentError, match="frames"):
        cgp.KeepSpeech(frames=-1)
    with pytest.raises(TypeError, match="frames"):
        cgp.KeepSpeech(frames=(1, 2, 3))
    with pytest.raises(E.InvalidArgumentError, match="end"):
        cgp.Timeline(5, 5)
    with pytest.raises(E.InvalidArgumentError, match="ease"):
        cgp.Timeline(0, 5, ease=-1)
    with pytest.raises(E.InvalidArgumentError, match="not both"):
        cgp.MarkerDistance(0, 1, value=1.0, scale=1.0)
    with pytest.raises(E.NonFiniteError, match="scale"):
        cgp.MouthWidth(scale=float("nan"))
    with pytest.raises(E.InvalidArgumentError, match="value"):
        cgp.MouthHeight(value=-3)
    with pytest.raises(E.InvalidArgumentError, match="shape"):
        cgp.MarkerPosition(0, [[1, 2]])
    with pytest.raises(E.InvalidArgumentError, match="rows"):
        cgp.MarkerPosition(0, np.zeros((4, 3)), frames=(0, 3))
    with pytest.raises(E.NonFiniteError, match="target"):
        cgp.MarkerPosition(0, np.array([[1, 2, 3], [4, np.inf, 6]]))
    with pytest.raises(TypeError, match="marker"):
        cgp.MarkerPosition(1.5, [0, 0, 0])


class _Model:
    def __init__(self, layout):
        self.layout = layout
        self.region_names = layout.region_names


def test_presets_resolve_to_layout_roles():
    L = cgp.MarkerLayout.default()
    m = _Model(L)
    assert cgp.MouthWidth()._markers(L) == (L.index("mouth_corner_L"), L.index("mouth_corner_R"))
    assert cgp.MouthHeight()._markers(L) == (L.role("upper_lip_inner"), L.role("lower_lip_inner"))
    assert cgp.EyeOpenness("right")._markers(L) == (L.index("lid_upper_mid_R"), L.index("lid_lower_mid_R"))
    assert cgp.BrowHeight("left")._markers(L) == (L.index("brow_mid_L"), L.index("lid_upper_mid_L"))
    clist = build_c_list(all_kinds(), m)
    assert len(clist) == len(all_kinds())
    with pytest.raises(E.InvalidArgumentError, match=r"constraints\[1\].*no role 'mouth_corner_left'"):
        build_c_list([cgp.KeepSpeech(), cgp.MouthWidth()],
                     _Model(cgp.MarkerLayout(L.names, L.regions, roles={})))
    with pytest.raises(E.InvalidArgumentError, match="unknown marker 'eyebrow'"):
        build_c_list([cgp.MarkerDistance("eyebrow", 0)], m)
    with pytest.raises(E.InvalidArgumentError, match="outside"):
        build_c_list([cgp.MarkerPosition(10_000, [0, 0, 0])], m)
    with pytest.raises(E.InvalidArgumentError, match="both ends"):
        build_c_list([cgp.MarkerDistance("nose_tip", L.index("nose_tip"))], m)
