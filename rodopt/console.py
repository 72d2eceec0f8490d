"""The terminal: output that degrades, and the stop a signal asks for.

Output.  rodopt's messages use a few non-ASCII signs (±, →, α, ≤, …).  A terminal or a pipe
whose encoding cannot hold one (``PYTHONIOENCODING=ascii``, a Windows console in cp1252)
gets the message in an ASCII form instead (``+-``, ``->``, ``alpha``, ``<=``, ``...``):
:func:`ascii_form`.  :class:`SafeStream` wraps ``sys.stdout`` / ``sys.stderr`` while a
command runs so that printing never raises: an encoding it cannot write is transliterated,
a reader that went away (``rodopt sweep … | head``) or a terminal that closed makes the
stream silent from then on.  A printing error never costs a result.

Stops.  A signal handler that raises can land in any frame: inside a weakref callback or a
``__del__`` the exception is reported as "ignored" and lost, the run goes on.  The command
line's handler therefore only records the signal (:func:`request_stop`); the work raises the
stop at its safe points (:func:`checkpoint`: between the points of a sweep, the steps of a
continuation, around each solve), where unwinding leaves every file either as it was or
complete.  A second signal raises at once (the user insists).  Outside the command line
nothing is installed and :func:`checkpoint` does nothing: the library keeps Python's own
handlers (Ctrl-C raises KeyboardInterrupt).
"""

from __future__ import annotations

import os
import signal
import unicodedata

__all__ = ["Terminated", "SafeStream", "ascii_form", "checkpoint", "request_stop", "stop_requested",
           "clear_stop", "stop_exception"]


class Terminated(BaseException):
    """SIGTERM (a batch scheduler stopping the job): unwinds like Ctrl-C, exit 143."""


# ---- output that degrades ------------------------------------------------------------------

#: ASCII forms of the signs rodopt's messages use (the rest: their decomposition, a Greek
#: letter's name, else "?").
ASCII = {"±": "+-", "∓": "-+", "→": "->", "←": "<-", "↦": "|->", "⇒": "=>", "≤": "<=", "≥": ">=", "≲": "<~",
         "≪": "<<", "≫": ">>", "≈": "~", "≡": "==", "≠": "!=", "−": "-", "–": "-", "—": "--", "…": "...",
         "×": "x", "·": "*", "√": "sqrt", "∫": "int", "∞": "inf", "∈": " in ", "∪": "u", "∩": "n",
         "∝": "~", "∂": "d", "∇": "grad", "Δ": "Delta", "Σ": "Sum", "‖": "||", "⟨": "<", "⟩": ">",
         "⌈": "ceil(", "⌉": ")", "½": "1/2", "ℓ": "l", "𝒜": "A", "°": " deg", "’": "'", "‘": "'",
         "“": '"', "”": '"', "²": "^2", "³": "^3", "¹": "^1", "⁴": "^4", "⁵": "^5", "⁻": "^-", "ᵀ": "^T",
         "ᵘ": "^u", "\u00a0": " "}


def _char(c: str) -> str:
    if c in ASCII:
        return ASCII[c]
    name = unicodedata.name(c, "")
    if name.startswith("GREEK "):
        word = name.split()[-1].lower()
        return word.capitalize() if "CAPITAL" in name else word
    plain = "".join(ch for ch in unicodedata.normalize("NFKD", c) if not unicodedata.combining(ch))
    return plain if plain.isascii() and plain else "?"


def ascii_form(text: str, encoding: str = "ascii") -> str:
    """`text` with every character that `encoding` cannot hold replaced by an ASCII form
    (``±`` → ``+-``, ``→`` → ``->``, ``α`` → ``alpha``, ``≤`` → ``<=``, ``ū`` → ``u``).

    Parameters
    ----------
    text : str
        A message.
    encoding : str
        The stream's encoding (default ascii: everything outside ASCII is replaced).

    Returns
    -------
    str
        The message, encodable in `encoding`.
    """
    out = []
    for c in text:
        try:
            c.encode(encoding)
            out.append(c)
        except (UnicodeEncodeError, LookupError):
            out.append(_char(c))
    return "".join(out)


class SafeStream:
    """A text stream that never raises on write.

    A character its encoding cannot hold is written in its ASCII form (:func:`ascii_form`);
    on a broken pipe or a closed terminal (BrokenPipeError, any OSError, a closed file) the
    descriptor is pointed at /dev/null and the run goes on, silently on that stream.

    Parameters
    ----------
    stream : text stream
        ``sys.stdout`` or ``sys.stderr``.
    """

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def write(self, text):
        if not self.broken:
            try:
                encoding = getattr(self._stream, "encoding", None) or "ascii"
                try:
                    # checked first: stderr's own errors="backslashreplace" would print "\u2192"
                    text.encode(encoding)
                except UnicodeEncodeError:
                    text = ascii_form(text, encoding)
                except LookupError:
                    pass
                try:
                    n = self._stream.write(text)
                except UnicodeEncodeError:
                    # TextIOWrapper encodes the whole text before writing any of it: nothing
                    # of the failed write reached the stream
                    n = self._stream.write(ascii_form(text))
                self._stream.flush()            # a closed pipe shows now, not at exit
                return n
            except (OSError, ValueError):
                self._drop()
        return len(text)

    def flush(self):
        if not self.broken:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self._drop()

    def _drop(self):
        self.broken = True
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())    # what is still buffered goes there too
            os.close(null)
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


# ---- the stop a signal asks for ------------------------------------------------------------

#: The signals received by the command line's handler (the first decides the exit code).
_stops: list[int] = []


def request_stop(signum: int) -> None:
    """Record that `signum` asks the run to stop (the command line's signal handler)."""
    _stops.append(int(signum))


def stop_requested() -> int | None:
    """The signal that asked for a stop, or None."""
    return _stops[0] if _stops else None


def clear_stop() -> None:
    """Forget the recorded signals (a command starts)."""
    _stops.clear()


def stop_exception(signum: int) -> BaseException:
    """The exception a stop by `signum` unwinds with: KeyboardInterrupt for SIGINT, else :class:`Terminated`."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def checkpoint() -> None:
    """A safe point: raise the requested stop (KeyboardInterrupt, :class:`Terminated`), if any.

    Called where unwinding leaves every file as it was or complete.  Raises again at every
    later safe point, so a stop caught and dropped somewhere is never lost.
    """
    if _stops:
        raise stop_exception(_stops[0])


# ---- lines a person reads ------------------------------------------------------------------

#: No line of a summary is longer than this (the details are in the JSON files).
MAX_LINE = 120


def short(line: str, width: int = MAX_LINE) -> str:
    """`line` cut to `width` characters, ending in "…" when cut."""
    return line if len(line) <= width else line[:width - 1] + "…"


def event_line(e: dict) -> str:
    """One event of a sweep's ``events.json`` in one line of at most :data:`MAX_LINE` characters."""
    if e.get("located_by") == "fitted":
        where = f"T = {e['T']:.7f} ± {e['error']:.1e} (fitted; Richardson {e['T_richardson']:.7f})"
    else:
        where = f"T = {e['T']:.4f} (bisection in [{e['T_low']:.4f}, {e['T_high']:.4f}])"
    chain = "" if e.get("params") in (None, "{}", {}) else f" {e['params']}"
    return short(f"  {e['event']:<26} {where}{chain}")


def point_line(row: dict) -> str:
    """One solved point of a sweep (``rodopt sweep --verbose``), at most :data:`MAX_LINE` characters."""
    chain = "" if row.get("params") in (None, "{}") else f" {row['params']}"
    if not row["success"]:
        return short(f"  T = {row['T']:<9.6g} FAILED: {row['status']}{chain}")
    P = row.get("P")
    contact = row["case"] if P is None or P == "" or P != P else f"{row['case']}, P = {P}"
    return short(f"  T = {row['T']:<9.6g} energy {row['energy']:.10g}  {contact}, {row['atoms']} atom{'' if row['atoms'] == 1 else 's'}  "
                 f"({row['path']}, {row['seconds']:.2f} s){chain}")
