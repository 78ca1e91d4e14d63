"""libcgp: learn an animator's editing style from a few edited frames of a facial animation and apply it
to the rest of the sequence, to other sequences and to other faces (Ma, Le, Deng, SCA 2009)."""

from . import errors, units
from ._cgp import __version__
from .errors import Error
from .layout import REGIONS, MarkerLayout
from .sequence import Sequence

__all__ = ["__version__", "errors", "Error", "MarkerLayout", "REGIONS", "Sequence"]

# @@exports: one import line per concept, and its names added to __all__ on the line after it.
from .formats import load_edits, load_rig, load_sequence, load_weights, save_edits, save_sequence
__all__ += ["load_sequence", "save_sequence", "load_rig", "load_weights", "load_edits", "save_edits"]
from .region_model import RegionModel
from .stabilize import stabilize, unstabilize
__all__ += ["RegionModel", "stabilize", "unstabilize"]
from . import sample
from .rig import Rig
from .placement import PlacedMarkers, place_markers
__all__ += ["sample", "Rig", "place_markers", "PlacedMarkers"]
from .constraints import (BrowHeight, Constraint, EyeOpenness, KeepExpression, KeepSpeech, MarkerDistance,
                          MarkerPosition, MouthHeight, MouthWidth, Regions, Timeline, constraints_from_json,
                          constraints_to_json)
from .solver import SolveReport, SolveReports, solve, solve_features, solve_features_sequence, solve_sequence
__all__ += ["Constraint", "KeepSpeech", "KeepExpression", "Timeline", "Regions", "MarkerDistance", "MouthWidth",
            "MouthHeight", "EyeOpenness", "BrowHeight", "MarkerPosition", "constraints_to_json",
            "constraints_from_json", "SolveReport", "SolveReports", "solve", "solve_sequence", "solve_features",
            "solve_features_sequence"]
from .deformer import ThinShellDeformer
from .formats import read_obj, write_obj
__all__ += ["ThinShellDeformer", "read_obj", "write_obj"]
from .gp import GaussianProcess
__all__ += ["GaussianProcess"]
from .pipeline import EditResult, EditSession, Result
from .style import StyleModel
__all__ += ["EditSession", "EditResult", "Result", "StyleModel"]
from .editor import Editor
__all__ += ["Editor"]
from .face import Face, load_face
__all__ += ["Face", "load_face"]
