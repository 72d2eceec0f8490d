"""rodopt: self-contact of an elastic rod wound on a cylinder (Problem (A)), by direct transcription.

Public API
----------
solve, run, load, Config, ConfigError, Solution, Result, Problem, SolverOptions,
make_model, make_mesh
"""

from ._version import __version__

from .api import build_problem, run, solve
from .config import Config, ConfigError
from .mesh import Mesh, make_mesh
from .models import Model, ModelError, make_model
from .solution import Result, Solution, load
from .solve import SolverOptions
from .transcribe import Problem

__all__ = ["solve", "run", "load", "build_problem", "Config", "ConfigError", "Solution", "Result",
           "Problem", "SolverOptions", "Model", "ModelError", "make_model", "Mesh", "make_mesh",
           "__version__"]
