"""fpmflow's solver: the Finite Particle Method of Liu, Xie & Liu (2005) for weakly compressible flow."""

from .kernels import kernel_derivative, kernel_value
from .neighbours import Neighbours, find_neighbours
from .operators import LocalOperators, approximate, local_operators
from .spec import CaseSpec

__version__ = "0.1.0"

__all__ = [
    "CaseSpec",
    "LocalOperators",
    "Neighbours",
    "approximate",
    "find_neighbours",
    "kernel_derivative",
    "kernel_value",
    "local_operators",
]
