"""libcgp: learn an animator's editing style from a few edited frames of a facial animation and apply it
to the rest of the sequence, to other sequences and to other faces (Ma, Le, Deng, SCA 2009)."""

from . import errors
from ._cgp import __version__
from .errors import Error
from .layout import REGIONS, MarkerLayout
from .sequence import Sequence

# @@exports: one import line per concept, below.
from .gp import GaussianProcess

__all__ = ["__version__", "errors", "Error", "MarkerLayout", "REGIONS", "Sequence", "GaussianProcess"]
