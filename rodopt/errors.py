"""The errors rodopt raises on purpose, in one hierarchy.

Every error rodopt means to raise is a :class:`RodoptError`; the class says what went wrong
and carries the command line's exit code (:attr:`RodoptError.exit_code`) and the words its
one-line message starts with (:attr:`RodoptError.prefix`), so that ``rodopt`` maps an error
to its exit by class.  Anything else that escapes a command is a bug in rodopt (exit 1, an
internal error with its traceback in a log).

::

    RodoptError                          exit 1
    ├── ConfigError (ValueError)         exit 2   a bad configuration key or value
    │   ├── UsageError                   exit 2   a bad command line or request
    │   │   ├── InputFileError           exit 2   a file that is not a valid rodopt file
    │   │   └── FolderError              exit 2   an output folder of another run
    │   │       ├── FolderKindError      exit 2   ... of another kind (a sweep, a continuation, ...)
    │   │       └── FolderBusy           exit 2   ... held by a running rodopt
    │   └── InfeasibleError              exit 3   constraints no u satisfies (rodopt.build)
    ├── ModelError (ValueError)          exit 2   a model that cannot be built (rodopt.models)
    ├── SolveError (RuntimeError)        exit 1   a solve that failed (a continuation's start, ...)
    ├── FitError (ValueError)            exit 1   a refit that failed (rodopt.fitted)
    ├── WorkersLost (RuntimeError)       exit 1   worker processes that keep dying
    └── EnvironmentFault (OSError)       exit 2   the operating system refused: permission,
                                                  no space, file too large, read-only, missing

Each is importable from here and, under its old name, from the module that raised it first
(``rodopt.config.ConfigError``, ``rodopt.workers.FolderBusy``, ...); each stays an instance of
the built-in class it was (a ConfigError is a ValueError), so existing ``except`` clauses hold.
"""

from __future__ import annotations

import errno as _errno
import os

__all__ = ["RodoptError", "ConfigError", "UsageError", "InputFileError", "FolderError", "FolderKindError",
           "FolderBusy", "InfeasibleError", "ModelError", "SolveError", "FitError", "WorkersLost",
           "EnvironmentFault", "ENVIRONMENT_ERRNOS", "environment_fault", "exit_code"]


class RodoptError(Exception):
    """An error rodopt raises on purpose.

    Attributes
    ----------
    exit_code : int
        The exit code of ``rodopt`` when a command ends on it (class attribute).
    prefix : str
        What its one-line message on stderr starts with, after ``rodopt:`` (class attribute).
    """

    exit_code = 1
    prefix = ""


class ConfigError(RodoptError, ValueError):
    """A bad configuration: the message names the key and the bad value.  Nothing is written."""

    exit_code = 2
    prefix = "config error: "


class UsageError(ConfigError):
    """A bad command line or request (an option, an output folder): no 'config error' prefix."""

    prefix = ""


class InputFileError(UsageError):
    """A file rodopt reads back (a solution, a table, a run record, a journal) that is not a valid
    rodopt file: missing, truncated, edited or foreign.  The message names the file."""


class FolderError(UsageError):
    """An output folder this run must not write: it holds another run."""


class FolderKindError(FolderError):
    """An output folder holding a run of another kind (a sweep, a continuation, a curve, a solve);
    the message names both kinds."""


class FolderBusy(FolderError):
    """Another rodopt run is working in the output folder (it holds the folder's lock)."""


class InfeasibleError(ConfigError):
    """The constraints cannot be satisfied by any u (detected before solving)."""

    exit_code = 3
    prefix = "infeasible: "


class ModelError(RodoptError, ValueError):
    """A model that cannot be built, or parameters it does not accept."""

    exit_code = 2
    prefix = "model error: "


class SolveError(RodoptError, RuntimeError):
    """A solve that failed where a run cannot go on without it (a continuation's start)."""


class FitError(RodoptError, ValueError):
    """The structure-fitted refit does not apply or did not converge."""

    prefix = "fit: "


class WorkersLost(RodoptError, RuntimeError):
    """The worker processes of a run died again and again (or a cluster has none left): the run
    stops; what is stored stays, and the same command resumes it."""


class EnvironmentFault(RodoptError, OSError):
    """The operating system refused a file operation: a permission, a full disk or quota, the file
    size limit, a read-only file system, a missing file or folder.  The user's environment, not a
    bug: the message is one line naming the path and the system's reason.

    Attributes
    ----------
    path : str or None
        The file or folder concerned.
    reason : str
        The operating system's words (``No space left on device``).
    """

    exit_code = 2

    def __init__(self, message: str, path: str | None = None, reason: str = "", code: int | None = None):
        super().__init__(message)
        self.path, self.reason, self.code = path, reason, code

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


#: The errno values that are the environment's, not rodopt's: reported as :class:`EnvironmentFault`.
ENVIRONMENT_ERRNOS = frozenset(getattr(_errno, n) for n in (
    "EACCES", "EPERM", "ENOSPC", "EDQUOT", "EFBIG", "EROFS", "ENOENT", "ENOTDIR", "EISDIR", "EIO",
    "ENAMETOOLONG", "ELOOP", "EMFILE", "ENFILE") if hasattr(_errno, n))


def _code_of(exc: OSError) -> int | None:
    """The errno of an OSError, also when a library (h5py) put it only in its message."""
    if isinstance(exc.errno, int):
        return exc.errno
    import re
    m = re.search(r"errno\s*=?\s*(\d+)", str(exc), re.IGNORECASE)
    return int(m.group(1)) if m else None


def environment_fault(exc: OSError, path=None, doing: str = "") -> EnvironmentFault | None:
    """`exc` as an :class:`EnvironmentFault` naming `path` (default: the error's own file name),
    or None when its errno is not one of :data:`ENVIRONMENT_ERRNOS` (then it may be a bug).

    `doing` says what was tried (``"cannot write"``); the message reads
    ``cannot write '/data/run/solution.nc': No space left on device``.
    """
    if isinstance(exc, EnvironmentFault):
        return exc
    code = _code_of(exc)
    if code not in ENVIRONMENT_ERRNOS:
        return None
    where = path if path is not None else (exc.filename if exc.filename is not None else None)
    reason = os.strerror(code)          # h5py puts a page of HDF5 detail into strerror
    head = f"{doing} " if doing else ""
    message = f"{head}{str(os.fspath(where))!r}: {reason}" if where is not None else f"{head}{reason}".strip()
    if exc.filename2 is not None and path is None:
        message += f" (and {str(exc.filename2)!r})"
    return EnvironmentFault(message, None if where is None else str(os.fspath(where)), reason, code)


def exit_code(exc: BaseException) -> int | None:
    """The exit code of an error rodopt raised on purpose (its class's), else None."""
    return exc.exit_code if isinstance(exc, RodoptError) else None
