"""fpmflow's solver: the Finite Particle Method of Liu, Xie & Liu (2005) for weakly compressible flow."""

import os

__version__ = "0.1.0"

# A solver step is a handful of short parallel regions. GNU OpenMP's default lets idle workers
# spin between them, which on a shared machine steals the cores the other threads are waiting
# for: a 0.4 ms region took 16 ms (median) with spinning and 0.7 ms passive (2 threads, 1e5
# particles, two other jobs running). Must be set before Numba first loads libgomp; a value
# in the environment wins. ENVIRONMENT_SET_ON_IMPORT holds what this import added, so that a
# benchmark can start another code (PySPH) with the environment it would have had without us.
ENVIRONMENT_SET_ON_IMPORT = {k: v for k, v in {"OMP_WAIT_POLICY": "PASSIVE"}.items() if k not in os.environ}
os.environ.update(ENVIRONMENT_SET_ON_IMPORT)

from .kernels import kernel_derivative, kernel_value  # noqa: E402
from .neighbours import Neighbours, find_neighbours  # noqa: E402
from .operators import LocalOperators, approximate, local_operators  # noqa: E402
from .output import Result  # noqa: E402
from .presets import preset, preset_names, preset_parameters  # noqa: E402
from .solver import CaseSize, Progress, RunError, case_size, run  # noqa: E402
from .spec import CaseSpec  # noqa: E402

__all__ = [
    "CaseSize",
    "CaseSpec",
    "LocalOperators",
    "Neighbours",
    "Progress",
    "Result",
    "RunError",
    "approximate",
    "case_size",
    "find_neighbours",
    "kernel_derivative",
    "kernel_value",
    "local_operators",
    "preset",
    "preset_names",
    "preset_parameters",
    "run",
]
