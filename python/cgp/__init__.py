"""libcgp: learn an animator's editing style from a few edited frames of a facial animation and apply it
to the rest of the sequence, to other sequences and to other faces (Ma, Le, Deng, SCA 2009)."""

from . import errors
from ._cgp import __version__
from .errors import Error
from .layout import REGIONS, MarkerLayout
from .sequence import Sequence

__all__ = ["__version__", "errors", "Error", "MarkerLayout", "REGIONS", "Sequence"]

# @@exports: one import line per concept, and its names added to __all__ on the line after it.
from .formats import load_rig, load_sequence, load_weights, save_sequence
__all__ += ["load_sequence", "save_sequence", "load_rig", "load_weights"]
from .region_model import RegionModel
from .stabilize import stabilize, unstabilize
__all__ += ["RegionModel", "stabilize", "unstabilize"]
from .gp import GaussianProcess
__all__ += ["GaussianProcess"]
