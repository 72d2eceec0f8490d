"""rodopt version (one place, read by the package and by result files)."""

import platform

__version__ = "0.2.0.dev0"


def versions() -> dict:
    """Versions of rodopt and of the libraries that determine its numbers (stored in every result file)."""
    import casadi
    import numpy
    import scipy
    return {"rodopt": __version__, "casadi": casadi.__version__, "numpy": numpy.__version__,
            "scipy": scipy.__version__, "python": platform.python_version()}
