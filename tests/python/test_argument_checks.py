"""One set of argument checks (cgp._arrays, issue 14): every public entry point refuses NaN with
NonFiniteError (what C raises for CGP_ERR_NONFINITE), a wrong shape with InvalidArgumentError and a
non-numeric value with TypeError, and each message starts with the name of the argument at fault."""
import json

import numpy as np
import pytest

import cgp
from cgp import sample
from cgp.errors import InvalidArgumentError, NonFiniteError
from cgp.formats.blendshapes import map_weights, write_arkit_csv
from cgp.formats.weight_tracks import write_weights_npz
from cgp.studio.session import Folders, StudioSession


@pytest.fixture(scope="module")
def world():
    seq = sample.sequence(0, frames=40)
    session = cgp.EditSession(seq)
    for f in (5, 20, 35):
        session.drag(f, {"mouth_corner_L": (0, -2, 0)})
    style = session.learn(max_iter=20)
    rng = np.random.default_rng(3)
    neutral = seq.rest_vertices
    deltas = rng.normal(scale=0.01, size=(2,) + neutral.shape)
    rig = cgp.Rig(neutral, seq.faces, ["a", "b"], deltas, marker_vertices=seq.marker_vertices, layout=seq.layout)
    return {"seq": seq, "session": session, "style": style, "rig": rig}


def nan_at(a, index):
    a = np.array(a, dtype=np.float64, copy=True)
    a[index] = np.nan
    return a


def _cases(w):
    """(label, argument name, call) triples: each call passes a NaN in that argument."""
    seq, session, style, rig = w["seq"], w["session"], w["style"], w["rig"]
    M, n = seq.n_markers, seq.rest_vertices.shape[0]
    m0, V = seq.markers[0], seq.rest_vertices
    model = style.region_model
    yield "Sequence", "markers", lambda bad: cgp.Sequence(bad(seq.markers), seq.layout, seq.fps)
    yield "EditSession.edit", "markers", lambda bad: session.edit(1, bad(m0))
    yield "EditSession.drag", "offsets", lambda bad: session.drag(1, {0: bad(np.zeros(3))})
    yield "RegionModel.encode", "markers", lambda bad: model.encode(bad(m0))
    yield "RegionModel.decode", "features", lambda bad: model.decode(bad(np.zeros(model.n_features)))
    yield "GaussianProcess.predict", "X", lambda bad: style.gp.predict(bad(np.zeros((1, model.n_features))))
    yield "MarkerPosition", "target", lambda bad: cgp.MarkerPosition(0, bad(np.zeros(3)))
    yield "stabilize", "markers", lambda bad: cgp.stabilize(bad(seq.markers), layout=seq.layout)
    yield "unstabilize", "transforms", lambda bad: cgp.unstabilize(seq.markers[:2], bad(np.tile(np.eye(4), (2, 1, 1))))
    yield "place_markers", "V", lambda bad: cgp.place_markers(bad(V), seq.faces, regions="openings")
    yield "Rig", "neutral", lambda bad: cgp.Rig(bad(V), seq.faces, ["a"], np.zeros((1, n, 3)))
    yield "Rig.mesh", "weights", lambda bad: rig.mesh(bad(np.zeros(2)))
    yield "write_obj", "vertices", lambda bad: cgp.write_obj(w["tmp"] / "x.obj", bad(V), seq.faces)
    yield "save_edits", "edits[3]", lambda bad: cgp.save_edits(w["tmp"] / "e.npz", {3: bad(m0)}, seq.layout)
    yield "map_weights", "weights", lambda bad: map_weights(["a"], bad(np.zeros((2, 1))), ["a"])
    yield "write_arkit_csv", "weights", lambda bad: write_arkit_csv(w["tmp"] / "w.csv", ["a"], bad(np.zeros((2, 1))), 30)
    yield "write_weights_npz", "weights", lambda bad: write_weights_npz(w["tmp"] / "w.npz", ["a"], bad(np.zeros((2, 1))), 30)
    yield "solve_features", "x", lambda bad: cgp.solve_features(model, bad(np.zeros(model.n_features)),
                                                                np.zeros(model.n_features), np.ones(1))


CASE_LABELS = ["Sequence", "EditSession.edit", "EditSession.drag", "RegionModel.encode", "RegionModel.decode",
               "GaussianProcess.predict", "MarkerPosition", "stabilize", "unstabilize", "place_markers", "Rig",
               "Rig.mesh", "write_obj", "save_edits", "map_weights", "write_arkit_csv", "write_weights_npz",
               "solve_features"]


def _case(world, tmp_path, label):
    world = dict(world, tmp=tmp_path)
    found = {lab: (arg, call) for lab, arg, call in _cases(world)}
    assert set(found) == set(CASE_LABELS)
    return found[label]


@pytest.mark.parametrize("label", CASE_LABELS)
def test_nan_is_nonfinite_error_naming_the_argument(world, tmp_path, label):
    arg, call = _case(world, tmp_path, label)
    with pytest.raises(NonFiniteError) as e:
        call(lambda a: nan_at(a, (0,) * np.ndim(a)))
    assert str(e.value).startswith(arg), str(e.value)


@pytest.mark.parametrize("label", CASE_LABELS)
def test_wrong_shape_is_invalid_argument_naming_it(world, tmp_path, label):
    arg, call = _case(world, tmp_path, label)
    with pytest.raises(InvalidArgumentError) as e:
        call(lambda a: np.zeros(np.shape(a) + (5,)))  # one axis too many
    assert not isinstance(e.value, NonFiniteError)
    assert arg in str(e.value), str(e.value)


@pytest.mark.parametrize("label", CASE_LABELS)
def test_text_is_type_error_naming_it(world, tmp_path, label):
    arg, call = _case(world, tmp_path, label)
    with pytest.raises(TypeError) as e:
        call(lambda a: np.full(np.shape(a), "x", dtype=object))
    assert arg in str(e.value), str(e.value)


@pytest.mark.parametrize("name, call", [
    ("smooth", lambda w: w["rig"].solve_weights(w["seq"].markers[:2], smooth=float("nan"))),
    ("sparsity", lambda w: w["rig"].solve_weights(w["seq"].markers[:2], sparsity=float("inf"))),
    ("noise", lambda w: cgp.GaussianProcess(noise=float("nan"))),
])
def test_nan_numbers_are_nonfinite_error(world, name, call):
    with pytest.raises(NonFiniteError, match=f"^{name}"):
        call(world)


def test_studio_request_with_nan_offset_is_nonfinite_error(world, tmp_path):
    studio = StudioSession(world["seq"], Folders([tmp_path]))
    with pytest.raises(NonFiniteError, match="^offset"):
        studio.handle({"id": 1, "op": "drag", "frame": 2, "marker": 0, "offset": [float("nan"), 0, 0]})
