"""Errors gkb raises for bad input.

Every error carries a one-line message that names the input and the problem; the command
line prints it without a traceback (``hydra.verbose=true`` shows one) and exits non-zero.
"""

from __future__ import annotations

#: Set when Ctrl-C (SIGINT) arrived during this run (gkb.app's handler sets it).
SIGINT_SEEN: list[bool] = [False]


def is_interrupt(exc: BaseException | None) -> bool:
    """Ctrl-C: SIGINT arrived during this run, or ``exc``'s chain of causes holds a
    KeyboardInterrupt. Compiled code reports an interrupt as another error (numba's
    dispatcher as a ``SystemError`` whose cause is the interrupt; its compiler as whatever
    the interrupted step raised), which a handler of that error must not take for its own."""
    if SIGINT_SEEN[0]:
        return True
    seen: set[int] = set()
    e = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def one_line(text) -> str:
    """``text`` (an exception's message, say) on one line, its whitespace runs as one space."""
    return " ".join(str(text).split())


def did_you_mean(name, options) -> str:
    """`` (did you mean 'X'?)`` for the option nearest a misspelt ``name``, or ''."""
    import difflib

    near = difflib.get_close_matches(str(name), sorted(options or []), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""


def finite_number(x) -> bool:
    """Whether ``x`` is what a numeric setting must be: a real number (Python's or numpy's, not
    a truth value nor text) and finite."""
    import math
    import numbers

    return isinstance(x, numbers.Real) and not isinstance(x, bool) and type(x).__name__ != "bool_" \
        and math.isfinite(x)


def whole_number(x) -> bool:
    """Whether ``x`` is an integer (Python's or numpy's), not a truth value."""
    import numbers

    return isinstance(x, numbers.Integral) and not isinstance(x, bool) and type(x).__name__ != "bool_"


class GkbError(Exception):
    """Base of every error gkb reports to its user as one line."""

    exit_code = 2


class ConfigError(GkbError):
    """A configuration value is invalid (negative force, unknown name, ...)."""


class MeshError(GkbError):
    """A mesh is missing, unreadable, empty, non-finite, degenerate or not in metres."""


class MaterialError(GkbError):
    """A material name is not in the material table."""


class BackendError(GkbError):
    """A simulator backend is unknown, unavailable or failed."""


class DecompositionError(GkbError):
    """Convex decomposition of a mesh failed."""
