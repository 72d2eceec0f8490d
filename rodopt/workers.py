"""Worker processes and output folders, shared by sweeps and continuation runs.

What.  :func:`run_tasks` yields ``fn(*task)`` for every task as each finishes — in this
process, on a local pool of worker processes (one BLAS/OpenMP thread each, Ctrl-C left to
the parent, a lost worker survived and its unfinished tasks rerun) or on a Dask cluster
(``dask.distributed``, an extra); :func:`folder_lock` holds an output folder for one run at
a time.  :class:`Words` names the run in their messages.

Why a module of its own: :mod:`rodopt.sweep` and :mod:`rodopt.api` (``rodopt continue``'s
branch switches on the same workers) both use them, and the sweeps import the API.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .console import checkpoint
from .errors import FolderBusy, WorkersLost

__all__ = ["run_tasks", "folder_lock", "FolderBusy", "WorkersLost", "Words", "SWEEP", "LOCK_FILE",
           "MAX_POOL_LOSSES", "DASK_NO_WORKERS_SECONDS"]


@dataclass(frozen=True)
class Words:
    """How the messages of :func:`run_tasks` and :func:`folder_lock` name a run.

    Attributes
    ----------
    prefix : str
        Starts each message (``"sweep"``: ``sweep: a worker process was lost …``).
    noun : str
        The run (``the same command resumes the sweep``).
    tasks : str
        What a task is.
    kept : str
        What stays when the run stops.
    stored : str
        What stays when a Dask worker leaves.
    """

    prefix: str
    noun: str
    tasks: str
    kept: str
    stored: str


#: The sweeps' words.
SWEEP = Words("sweep", "sweep", "chains of points or event bisections", "the finished points are kept",
              "the points already stored are kept")


@contextmanager
def _one_thread_env():
    """OMP/OpenBLAS threads 1 in the environment the worker processes inherit.

    MUMPS and OpenBLAS otherwise spin a thread per core in every worker.
    """
    env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    os.environ.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    try:
        yield
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: A local pool whose workers died this many times in a row, with no point or trial
#: stored in between, is given up (a point that kills its worker each time, e.g. out of memory).
MAX_POOL_LOSSES = 3
#: The parent waiting for its workers looks for a requested stop this often (seconds).
STOP_POLL_SECONDS = 0.1
#: A dask cluster without a worker for this long is given up.
DASK_NO_WORKERS_SECONDS = 60.0


def _worker_init() -> None:
    """In a pool worker: Ctrl-C on a terminal reaches every process of the group; the
    parent stops the workers itself, so they ignore it (no traceback per worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_tasks(fn, tasks: list[tuple], workers: int, scheduler: str | None, log=None, stored=None,
              words: "Words | None" = None):
    """Yield ``fn(*task)`` for every task as each finishes: in this process, a local pool or Dask.

    `words` names the run in the messages (:data:`SWEEP`, the default, or the caller's).

    Only configs, rows and paths travel; each worker builds its own CasADi solvers.  A
    lost worker is survived (see :data:`MAX_POOL_LOSSES`): `log` hears of it, and
    `stored()` (the number of results on disk) tells progress from a loop.
    """
    if not tasks:
        return
    log = log or (lambda s: None)
    words = words or SWEEP
    if scheduler:
        yield from _run_dask(fn, tasks, scheduler, log, words)
    elif workers <= 1 or len(tasks) == 1:
        for t in tasks:
            yield fn(*t)
    else:
        yield from _run_pool(fn, tasks, workers, log, stored or (lambda: 0), words)


def _run_pool(fn, tasks: list[tuple], workers: int, log, stored, words: "Words"):
    """Local worker processes; after a worker died, the unfinished tasks go to a new pool."""
    import multiprocessing as mp
    from concurrent.futures.process import BrokenProcessPool
    pending = dict(enumerate(tasks))
    losses, mark = 0, stored()
    while pending:
        with _one_thread_env():        # workers start at submit and read the environment then
            pool = ProcessPoolExecutor(min(workers, len(pending)), mp_context=mp.get_context("spawn"),
                                       initializer=_worker_init)
            try:
                futures = {pool.submit(fn, *pending[k]): k for k in sorted(pending)}
                started = True
            except (BrokenProcessPool, OSError):
                # a worker died while the pool was still spawning the others (its pipe is
                # closed under the next spawn): the same loss as one during the run
                futures, started = {}, False
        procs = list((getattr(pool, "_processes", None) or {}).values())
        finished = False
        try:
            if not started:
                raise BrokenProcessPool("a worker process died while the pool was starting")
            waiting = set(futures)
            while waiting:
                # woken every STOP_POLL_SECONDS for a requested stop (the signal handler only records it)
                done, waiting = wait(waiting, timeout=STOP_POLL_SECONDS, return_when=FIRST_COMPLETED)
                checkpoint()
                for f in done:
                    result = f.result()
                    del pending[futures[f]]
                    yield result
            finished = True
        except BrokenProcessPool:
            _stop_pool(pool, procs, graceful=False)
            now = stored()
            losses = 1 if now > mark else losses + 1
            mark = now
            how = _how_it_died(procs)
            if losses >= MAX_POOL_LOSSES:
                raise WorkersLost(f"{words.prefix} stopped: the worker processes died {losses} times in a row ({how}) "
                                  f"with nothing stored in between; {words.kept}, and the same "
                                  f"command resumes the {words.noun} (with fewer --workers if memory ran out)") from None
            log(f"{words.prefix}: a worker process was lost ({how}); its {len(pending)} unfinished task(s) "
                f"({words.tasks}) go to new workers, what is stored is kept (loss {losses} of at most "
                f"{MAX_POOL_LOSSES} in a row)")
        finally:
            _stop_pool(pool, procs, graceful=finished)


def _how_it_died(procs) -> str:
    for p in procs:
        if p.exitcode is None:           # dead but not reaped yet: its signal is the story
            p.join(0.2)
    codes = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
    codes.sort(key=lambda c: c == -signal.SIGTERM)     # the pool terminates the others itself
    if not codes:
        return "it ended abruptly"
    if codes[0] < 0:
        try:
            return f"killed by {signal.Signals(-codes[0]).name}"
        except ValueError:
            return f"killed by signal {-codes[0]}"
    return f"exit code {codes[0]}"


def _stop_pool(pool, procs, graceful: bool) -> None:
    """Shut `pool` down and stop its workers.  After the last result (`graceful`) they are
    idle and get a moment to exit on their own (an interpreter with CasADi loaded takes
    1-2 s to tear down on a loaded machine: not waited for); otherwise they are stopped now."""
    procs = procs or list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    if graceful:
        for p in procs:
            p.join(0.2)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()
            p.join(1)


def _run_dask(fn, tasks: list[tuple], scheduler: str, log, words: "Words"):
    """Tasks on a dask.distributed cluster.  Dask reruns the task of a lost worker elsewhere
    itself; this notes the loss and gives up when no worker is left."""
    from distributed import Client
    with Client(scheduler) as client:
        pending = [client.submit(fn, *t, pure=False) for t in tasks]
        seen, alone_since, checked = set(client.nthreads()), None, time.monotonic()

        def check_workers(force: bool = False):
            nonlocal seen, alone_since, checked
            if not force and time.monotonic() - checked < 1.0:
                return
            checked = time.monotonic()
            now = set(client.nthreads())
            lost = seen - now
            if lost:
                log(f"{words.prefix}: dask worker(s) {', '.join(sorted(lost))} left the cluster; their tasks are rerun on "
                    f"the other workers, {words.stored}")
            seen = now
            if now:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > DASK_NO_WORKERS_SECONDS:
                raise WorkersLost(f"{words.prefix} stopped: the dask cluster at {scheduler} has had no worker for "
                                  f"{DASK_NO_WORKERS_SECONDS:g} s; {words.kept}, and the same "
                                  f"command resumes the {words.noun}")

        try:
            while pending:
                done = [f for f in pending if f.done()]
                for f in done:
                    pending.remove(f)
                    try:
                        result = f.result()
                    except Exception as exc:
                        if type(exc).__name__ == "KilledWorker":
                            raise WorkersLost(f"{words.prefix} stopped: a task was lost with every dask worker "
                                              f"that ran it ({exc}); {words.kept}, and the same command "
                                              f"resumes the {words.noun}") from None
                        raise
                    yield result
                if not done:
                    time.sleep(0.1)
                checkpoint()                # a requested stop: the finally cancels the tasks
                check_workers()
            check_workers(force=True)
        finally:
            if pending:
                client.cancel(pending)


# ---- the output folder: one sweep at a time ----------------------------------

#: The lock file of a sweep's output folder.
LOCK_FILE = ".rodopt.lock"


def _holder(fd: int) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 4096).decode("utf-8", "replace") or "{}")
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _alive(holder: dict) -> bool:
    """Whether the lock's holder may still run (another host: cannot tell, so yes)."""
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(holder.get("pid")), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError, TypeError, ValueError):
        return True
    return True


@contextmanager
def folder_lock(out: Path, log, words: "Words | None" = None):
    """Hold ``out/.rodopt.lock`` for the block: an flock (released by the kernel when the
    holder dies, however it dies) on a file that names the holder.

    Raises
    ------
    FolderBusy
        Naming the folder and the process (pid, host, start) holding it.
    """
    words = words or SWEEP
    path = out / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}
    try:
        import fcntl
    except ImportError:              # not POSIX: only the pid in the file decides
        fcntl = None
    for _ in range(20):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        locked = False
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                locked = True
            except BlockingIOError:
                holder = _holder(fd)
                for _ in range(10):          # the holder writes its name just after locking
                    if holder:
                        break
                    time.sleep(0.05)
                    holder = _holder(fd)
                os.close(fd)
                raise FolderBusy(_busy(out, holder, path, words)) from None
            except OSError:
                pass                         # no flock on this file system
        if not locked:
            holder = _holder(fd)
            if holder and holder.get("pid") != os.getpid() and _alive(holder):
                os.close(fd)
                raise FolderBusy(_busy(out, holder, path, words))
        try:                                 # the file may have been removed by its last holder meanwhile
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:
        raise FolderBusy(f"--out {str(out)!r}: could not take the lock {str(path)!r}")
    old = _holder(fd)
    if old and (old.get("pid"), old.get("host")) != (me["pid"], me["host"]):
        log(f"{words.prefix}: took over the lock of {out}: process {old.get('pid')} on {old.get('host')} "
            f"(since {old.get('since', '?')}) that held it is no longer running")
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(me).encode(), 0)
    try:
        yield
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass
        os.close(fd)


def _busy(out: Path, holder: dict, path: Path, words: "Words") -> str:
    from .folders import folder_kind, marked_kind
    who = (f"process {holder.get('pid')} on {holder.get('host')} (since {holder.get('since', '?')})"
           if holder else "another process")
    # the holder's kind, not this run's: the folder's marker, written first under the lock
    kind = marked_kind(out) or (folder_kind(out) or ("",))[0]
    noun = {"solve": "solve", "sweep": "sweep", "continuation": "continuation",
            "curve": "two-parameter continuation (continue --event)"}.get(kind, "run")
    return (f"--out {str(out)!r} is in use by another rodopt {noun}: {who}; wait for it to finish or stop it "
            f"(lock file {str(path)!r}, removed when that {noun.split(' (')[0]} ends)")
