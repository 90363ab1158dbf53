"""Signals as exceptions, and the few places where one has to wait.

Inside :func:`signals_unwind` (the CLI's whole run), SIGINT raises :class:`KeyboardInterrupt` as
usual and SIGTERM and SIGHUP raise :class:`auvmj.errors.Interrupted` (a KeyboardInterrupt), so all
three unwind the same way: ``finally`` blocks run and an unfinished log is removed.

Some calls must not be interrupted half-way: the Foxglove SDK's writer calls back into Python to
write its file, and an exception raised there (Python runs signal handlers in whatever Python code
runs next) leaves the SDK broken (an "I/O error" in its place, or a crash), and a temporary file
created but not yet recorded would be left behind. Inside :func:`deferred` a signal is only noted,
and raised when the outermost deferred block is left. Outside :func:`signals_unwind` (auvmj used as
a library) the handlers are the caller's and :func:`deferred` does nothing.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator
from typing import ContextManager, TypeVar

from auvmj.errors import Interrupted

UNWIND_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

T = TypeVar("T")

_depth = 0  # nesting of deferred() blocks
_pending: int | None = None  # a signal that arrived inside one


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum, signal.Signals(signum).name)


def _handler(signum: int, frame) -> None:
    global _pending
    if _depth:
        if _pending is None:
            _pending = signum
        return
    _raise_for(signum)


@contextlib.contextmanager
def signals_unwind() -> Iterator[None]:
    """While inside, SIGINT, SIGTERM and SIGHUP raise (see the module docstring); the previous
    handlers come back on leaving (tests call the CLI in-process)."""
    previous = {}
    try:
        for signum in UNWIND_SIGNALS:
            previous[signum] = signal.signal(signum, _handler)
    except ValueError:  # not the main thread: signals stay as they are
        pass
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A signal that arrives inside waits until the outermost deferred block is left, then raises."""
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0 and _pending is not None:
            signum, _pending = _pending, None
            _raise_for(signum)


def enter_held(stack: contextlib.ExitStack, make: Callable[[], ContextManager[T]]) -> T:
    """``make()`` entered on ``stack``, signals held (:func:`deferred`) from before it is made until the
    stack owns its exit. A writer whose constructor creates a temporary file (the run log) is then
    always cleaned up: ``w = Writer(...)`` followed by ``with w:`` leaves a window after the
    constructor returns in which a signal unwinds past both, and the file stays behind."""
    with deferred():
        return stack.enter_context(make())
