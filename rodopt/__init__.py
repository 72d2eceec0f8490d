"""rodopt: self-contact of an elastic rod wound on a cylinder (Problem (A)), by direct transcription.

Public API
----------
solve, check, verify, run, load, Config, ConfigError, Solution, Result, Problem,
SolverOptions, make_model, make_mesh
"""

import os

# One BLAS thread unless the user chose otherwise: MUMPS and OpenBLAS threads spin on a
# small machine (T = 20, 200 per turn, 2 cores: 1.87 s solve with the default, 1.42 s with 1).
# Read when CasADi loads IPOPT, so setting it here, before any solve, is enough.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from ._version import __version__  # noqa: E402

from .api import build_problem, check, run, solve, verify
from .config import Config, ConfigError
from .mesh import Mesh, make_mesh
from .models import Model, ModelError, make_model
from .solution import Result, Solution, load
from .solve import SolverOptions
from .transcribe import Problem

__all__ = ["solve", "check", "verify", "run", "load", "build_problem", "Config", "ConfigError", "Solution", "Result",
           "Problem", "SolverOptions", "Model", "ModelError", "make_model", "Mesh", "make_mesh",
           "__version__"]
