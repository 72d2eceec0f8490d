"""rodopt: self-contact of an elastic rod wound on a cylinder (Problem (A)), by direct transcription.

Public API
----------
Solve: :func:`solve`, :func:`run`; the problem (:class:`Problem`, :func:`make_model`,
:func:`make_mesh`, the constraints :class:`Windows`, :class:`Length`, :class:`Shortening`),
the methods (:class:`Direct`, :class:`Warm`, :class:`FromSimple`, :class:`Homotopy`,
:class:`Multistart`, :class:`Exact`, the active-set :class:`Corrector` and :class:`FromCoarse`,
:class:`ThicknessContinuation`) and the controls (:class:`SolverOptions`).
Analyse: :func:`analyze` (alias :func:`check`), :func:`crosscheck` (alias :func:`verify`).
Records: :class:`Solution`, :class:`Result`, :class:`Analysis`, :class:`Check`,
:class:`Diagnostics`, :class:`KKTPoint`, :class:`Prediction`, :class:`Tolerances`.
Files: :func:`load`, :func:`save`.  Configuration: :class:`Config`, :class:`ConfigError`.
"""

import os

# One BLAS thread unless the user chose otherwise: MUMPS and OpenBLAS threads spin on a
# small machine (T = 20, 200 per turn, 2 cores: 1.87 s solve with the default, 1.42 s with 1).
# Read when CasADi loads IPOPT, so setting it here, before any solve, is enough.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from ._version import __version__  # noqa: E402

from .analysis import Analysis, Check, Diagnostics  # noqa: E402
from .api import analyze, check, crosscheck, fit, run, solve, verify  # noqa: E402
from .runs import continue_branch, trace_event  # noqa: E402
from .build import Setup, build, build_problem  # noqa: E402
from .config import Config, ConfigError  # noqa: E402
from .constraints import Constraint, Length, Shortening, Windows  # noqa: E402
from .continuation import ContinuationResult, follow_branch, parameter_family, stability  # noqa: E402
from .corrector import Corrector, FromCoarse  # noqa: E402
from .fitted import Fitted, FitError, FittedPiece  # noqa: E402
from .io import load, write_results, write_solution  # noqa: E402
from .kkt import KKTPoint  # noqa: E402
from .mesh import Mesh, make_mesh  # noqa: E402
from .methods import Direct, Exact, FromSimple, Homotopy, Method, Multistart, Warm  # noqa: E402
from .models import Model, ModelError, make_model  # noqa: E402
from .solution import HomotopyPath, Minimum, MultistartRecord, Result, Solution, SolvePath  # noqa: E402
from .solve import SolverOptions  # noqa: E402
from .theory import Prediction  # noqa: E402
from .thickness import Thickness, ThicknessContinuation  # noqa: E402
from .tolerances import Tolerances  # noqa: E402
from .transcribe import Problem  # noqa: E402


def save(sol, path, analysis=None):
    """Write `sol` (and its `analysis`) to `path` as solution.nc; :func:`load` reads it back."""
    return write_solution(path, sol, analysis)


__all__ = ["solve", "run", "analyze", "check", "crosscheck", "verify", "load", "save", "write_results",
           "build", "build_problem", "Setup", "Config", "ConfigError",
           "Problem", "Model", "ModelError", "make_model", "Mesh", "make_mesh",
           "Constraint", "Windows", "Length", "Shortening", "Thickness", "ThicknessContinuation",
           "Method", "Direct", "Warm", "FromSimple", "Homotopy", "Multistart", "Exact", "Corrector", "FromCoarse",
           "SolverOptions",
           "Solution", "Result", "SolvePath", "HomotopyPath", "Minimum", "MultistartRecord",
           "Analysis", "Check", "Diagnostics", "KKTPoint", "Prediction", "Tolerances", "__version__",
           "ContinuationResult", "follow_branch", "parameter_family", "stability", "continue_branch",
           "trace_event", "fit", "Fitted", "FittedPiece", "FitError"]
