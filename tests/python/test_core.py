"""The package conventions: version agreement with the C library, errors, marker layouts."""
import json
import re

import numpy as np
import pytest

import cgp
from cgp import _cgp


def test_version_matches_c_library_and_cmake():
    assert cgp.__version__ == _cgp.version_string()
    major, minor, patch = (int(p) for p in cgp.__version__.split("."))
    assert _cgp.version() == (major << 16) | (minor << 8) | patch
    cmake = (cgp_root() / "CMakeLists.txt").read_text()
    assert re.search(r"project\(cgp VERSION ([0-9.]+)", cmake).group(1) == cgp.__version__


def cgp_root():
    import pathlib
    return pathlib.Path(__file__).resolve().parents[2]


def test_error_hierarchy_maps_bad_input_to_value_error():
    assert issubclass(cgp.errors.InvalidArgumentError, ValueError)
    assert issubclass(cgp.errors.NonFiniteError, ValueError)
    assert issubclass(cgp.errors.FileVersionError, cgp.errors.FileFormatError)
    for name in cgp.errors.__all__:
        assert issubclass(getattr(cgp.errors, name), cgp.Error)
    assert _cgp.status_string(-1) == "invalid argument"


def test_default_layout_has_90_markers_over_six_regions_and_all_roles():
    lay = cgp.MarkerLayout.default()
    assert len(lay) == 90
    assert lay.region_names == cgp.REGIONS
    counts = {r: len(lay.region_indices(r)) for r in cgp.REGIONS}
    assert counts == {"forehead": 14, "eyes": 16, "left_cheek": 14, "right_cheek": 14, "mouth": 20, "nose": 12}
    from cgp.layout import KNOWN_ROLES
    for role in KNOWN_ROLES:
        idx = lay.role(role)
        assert 0 <= idx < 90
    # a role's side matches the marker's side suffix
    assert lay.names[lay.role("mouth_corner_left")].endswith("_L")
    assert lay.names[lay.role("eye_upper_right")].endswith("_R")
    assert len(lay.stabilizers) >= 3


def test_layout_round_trips_through_json_and_reports_bad_input():
    lay = cgp.MarkerLayout.default()
    again = cgp.MarkerLayout.from_json(json.dumps(lay.to_dict()))
    assert again == lay
    with pytest.raises(ValueError, match="appears twice"):
        cgp.MarkerLayout(["a", "b", "a"], ["x", "x", "x"])
    with pytest.raises(ValueError, match="one region per marker"):
        cgp.MarkerLayout(["a", "b"], ["x"])
    with pytest.raises(ValueError, match="not in names"):
        cgp.MarkerLayout(["a"], ["x"], roles={"chin": "zz"})
    small = cgp.MarkerLayout(["a", "b"], ["mouth", "mouth"])
    with pytest.raises(ValueError, match="no role 'mouth_corner_left'"):
        small.role("mouth_corner_left")
    with pytest.raises(ValueError, match="unknown marker 'c'"):
        small.index("c")
    with pytest.raises(ValueError, match="unknown region"):
        small.region_indices("nose")
    with pytest.raises(ValueError, match="malformed"):
        cgp.MarkerLayout.from_json("{not json")
    np.testing.assert_array_equal(small.indices(["b", "a"]), [1, 0])


def test_layout_without_regions_can_be_completed():
    lay = cgp.MarkerLayout(["a", "b"])
    assert not lay.has_regions
    done = lay.with_regions({"a": "mouth", "b": "nose"})
    assert done.has_regions and done.regions == ("mouth", "nose")
    with pytest.raises(ValueError, match="no region given"):
        lay.with_regions({"a": "mouth"})


def test_sequence_validates_its_arguments():
    lay = cgp.MarkerLayout(["a", "b", "c"], ["mouth"] * 3)
    m = np.zeros((4, 3, 3))
    seq = cgp.Sequence(m, lay, 30)
    assert seq.n_frames == 4 and seq.n_markers == 3 and not seq.has_mesh
    with pytest.raises(ValueError, match="layout has 3"):
        cgp.Sequence(np.zeros((4, 2, 3)), lay, 30)
    bad = m.copy(); bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        cgp.Sequence(bad, lay, 30)
    with pytest.raises(ValueError, match="fps"):
        cgp.Sequence(m, lay, 0)
    with pytest.raises(ValueError, match="neutral"):
        cgp.Sequence(m, lay, 30, neutral=4)
    V = np.zeros((5, 3)); F = np.array([[0, 1, 2], [2, 3, 4]])
    with pytest.raises(ValueError, match="marker_vertices"):
        cgp.Sequence(m, lay, 30, mesh=(V, F))
    with pytest.raises(ValueError, match="outside"):
        cgp.Sequence(m, lay, 30, mesh=(V, F), marker_vertices=[0, 1, 5])
    s2 = cgp.Sequence(m, lay, 30, mesh=(np.zeros((4, 5, 3)), F), marker_vertices=[0, 1, 2])
    assert s2.is_mesh_sequence and s2.rest_vertices.shape == (5, 3)
