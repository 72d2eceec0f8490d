from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session", autouse=True)
def _ctrl_c_reaches_the_tests():
    """The suite's Ctrl-C tests need SIGINT to have its default meaning in this process and in the
    processes it starts.  A shell starts background jobs (``pytest &``, ``nohup``) with SIGINT
    ignored, and children inherit that: here the handler is put back for the session."""
    import signal
    saved = signal.getsignal(signal.SIGINT)
    if saved == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, saved)
