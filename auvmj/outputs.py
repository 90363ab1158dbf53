"""Files a command writes: one check of every output path, run before any work starts, one atomic
writer, and one translation of the operating system's errors into a line naming the path and cause.

Every file is written to its own temporary file in the target directory,
``.NAME.<random>.partial`` (:func:`tempfile.mkstemp`, so two writers never share one), and renamed
over NAME with :func:`os.replace` only when complete: NAME is never half-written, and whoever
finishes last wins with a complete file. The temporary file gets the permissions a plain
``open()`` would give (0666 less the umask), not mkstemp's 0600.

Signals as exceptions, and the few places where one has to wait (so that no signal leaves a file
behind either). Inside :func:`signals_unwind` (the CLI's whole run), SIGINT raises
:class:`KeyboardInterrupt` as usual and SIGTERM and SIGHUP raise :class:`auvmj.errors.Interrupted` (a
KeyboardInterrupt), so all three unwind the same way: ``finally`` blocks run and an unfinished log is
removed.

Some calls must not be interrupted half-way: the Foxglove SDK's writer calls back into Python to
write its file, and an exception raised there (Python runs signal handlers in whatever Python code
runs next) leaves the SDK broken (an "I/O error" in its place, or a crash), and a temporary file
created but not yet recorded would be left behind. Inside :func:`deferred` a signal is only noted,
and raised when the outermost deferred block is left. Outside :func:`signals_unwind` (auvmj used as
a library) the handlers are the caller's and :func:`deferred` does nothing.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO, ContextManager, TypeVar

from auvmj.errors import InputError, Interrupted, OutputError

PARTIAL_SUFFIX = ".partial"
# ".NAME." + 8 random characters + ".partial": what a temporary file adds to NAME.
_TEMPORARY_EXTRA = 2 + 8 + len(PARTIAL_SUFFIX)

# The operating system's errors that the user can fix (a path, a disk, a permission), so the CLI
# reports them as bad input (exit 2) rather than as an internal error.
USER_ERRNOS = frozenset(
    getattr(errno, name)
    for name in (
        "ENOSPC", "EDQUOT", "EFBIG", "EROFS", "EACCES", "EPERM", "ENAMETOOLONG", "ENOTDIR", "EISDIR",
        "ENOENT", "EEXIST", "ELOOP", "EXDEV", "ENXIO", "ENODEV", "EBUSY", "ETXTBSY", "EMLINK", "ESTALE",
    )
    if hasattr(errno, name)
)


def cause(exc: OSError) -> str:
    """The operating system's reason, as a short phrase ("No space left on device")."""
    return exc.strerror or str(exc) or type(exc).__name__


def output_error(path: str | os.PathLike, exc: OSError, what: str = "") -> OutputError:
    """``cannot write <what> 'PATH': <cause>``; a vanished directory is said as such."""
    p = Path(path)
    reason = cause(exc)
    if exc.errno == errno.ENOENT and not p.parent.is_dir():
        reason = f"its directory {str(p.parent)!r} no longer exists"
    return OutputError(f"cannot write {what + ' ' if what else ''}{str(p)!r}: {reason}")


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _probe(directory: Path, flag: str, path: Path) -> None:
    """Create and remove a file in ``directory``: the one test that catches every reason (read-only
    file systems, permissions, /proc and /sys) without guessing. Signals wait until the file is gone
    (a Ctrl-C between its creation and its removal left it behind)."""
    with deferred():
        try:
            fd, probe = tempfile.mkstemp(dir=directory, prefix=".auvmj-probe-", suffix=".tmp")
        except OSError as exc:
            reason = cause(exc)
            if exc.errno == errno.ENOENT:  # the directory exists: its file system takes no new files
                reason = "the file system there does not accept new files"
            raise InputError(f"{flag} {str(path)!r}: cannot create files in {str(directory)!r}: {reason}") from None
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(probe)


def _check_directory(directory: Path, flag: str, path: Path, *, create: bool) -> None:
    """Create ``directory`` and its parents (or, without ``create``, check that they could be: the
    nearest existing ancestor is a directory that takes new files); one line naming what is in the way."""
    for ancestor in (directory, *directory.parents):
        if ancestor.exists() or ancestor.is_symlink():
            if not ancestor.is_dir():
                raise InputError(f"{flag} {str(path)!r}: {str(ancestor)!r} is a file, not a directory")
            break
    if not create:
        _probe(ancestor, flag, path)
        return
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = cause(exc)
        if exc.errno == errno.ENOENT:  # its parent exists: that file system takes no new directories
            reason = "the file system there does not accept new directories"
        raise InputError(f"{flag} {str(path)!r}: cannot create the directory {str(directory)!r}: {reason}") from None


def check_output_name(flag: str, value: object, suffix: str) -> str:
    """The shape of an output file name given by ``flag``: not empty, a name before ``suffix``, not a
    directory's name (a trailing slash); the name as text. Looks at no file system."""
    text = os.fspath(value) if isinstance(value, (str, os.PathLike)) else None
    if not isinstance(text, str):
        raise InputError(f"{flag} must be a file path, got {value!r}")
    if not text:
        raise InputError(f"{flag} is empty: give a file name ending in {suffix}")
    name = os.path.basename(text)
    if not name:
        raise InputError(f"{flag} {text!r} names a directory: give a file name ending in {suffix}")
    if not name.lower().endswith(suffix):
        raise InputError(f"{flag} {text!r} must end in {suffix}")
    if name.lower() == suffix:
        raise InputError(f"{flag} {text!r} has no name before {suffix}")
    return text


def check_output_file(
    path: str | os.PathLike,
    *,
    flag: str,
    suffix: str,
    overwrite: bool = False,
    make_parents: bool = False,
) -> Path:
    """Check that a file can be written at ``path`` before any work starts; return it as a Path.

    ``flag`` is what the user typed (``--log``), named in every message. One policy for every
    output (``--log``, ``--out``, ``--plot``, ``--export``): an existing file is refused unless
    ``overwrite`` (the command's ``--overwrite``), and a missing directory is refused (``make_parents``
    only for a command's own default path, such as ``plot``'s logs/). Refused: a name of the
    wrong shape (:func:`check_output_name`), a name too long for the file system (with room for
    the temporary file), a directory or another non-regular file (a device, a FIFO) at ``path``, an
    existing file unless ``overwrite``, a parent that is a file, a missing directory (unless
    ``make_parents``: then it must be one that can be made, and the writer makes it), and a
    directory where no file can be created.
    """
    text = check_output_name(flag, path, suffix)
    p = Path(text)
    if p.is_dir():
        raise InputError(f"{flag} {text!r} is a directory; expected a file name ending in {suffix}")
    parent = p.parent
    if not parent.is_dir():
        _check_directory(parent, flag, p, create=False)  # a file in the way is said as such
        if not make_parents:
            raise InputError(f"{flag} {text!r}: the directory {str(parent)!r} does not exist")
        return p  # its directories can be made: the writer makes them (nothing is made before the work)
    limit = _name_max(parent) - _TEMPORARY_EXTRA
    length = len(os.fsencode(p.name))
    if length > limit:
        raise InputError(
            f"{flag} {text!r}: the file name is {length} bytes; this file system allows {limit} here "
            f"({_TEMPORARY_EXTRA} fewer than its limit, for the temporary file written first)"
        )
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{flag} {text!r}: {cause(exc)}") from None
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{flag} {text!r} exists and is not a regular file; choose another name")
        if not overwrite:
            raise InputError(f"{flag} {text!r} exists; use --overwrite to replace it")
    _probe(parent, flag, p)
    return p


def check_output_dir(path: str | os.PathLike, *, flag: str, create: bool = True) -> Path:
    """Create the directory ``path`` if needed and check that files can be created in it; without
    ``create``, only check that it exists as such or could be made (for checks before the work)."""
    text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else None
    if not isinstance(text, str) or not text:
        raise InputError(f"{flag} needs a directory, got {path!r}")
    p = Path(text)
    if not create and not p.is_dir():
        _check_directory(p, flag, p, create=False)
        return p
    _check_directory(p, flag, p, create=True)
    _probe(p, flag, p)
    return p


def temporary_file(path: Path) -> tuple[int, Path]:
    """A new temporary file beside ``path`` (see the module docstring): (open fd, its path)."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=PARTIAL_SUFFIX)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)
    except OSError:
        os.close(fd)
        os.unlink(name)
        raise
    return fd, Path(name)


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None], *, what: str = "") -> Path:
    """Write a file through ``write(binary_file)`` to its own temporary file (its directory made if
    missing), then rename it to ``path``. On any error or interruption the temporary file is removed and ``path`` is untouched;
    an OSError becomes an :class:`OutputError` naming ``path`` and the cause."""
    p = Path(path)
    tmp: Path | None = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        with deferred():  # the temporary file is recorded before a signal can unwind
            fd, tmp = temporary_file(p)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
        tmp = None
    except OSError as exc:
        raise output_error(p, exc, what) from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
    return p


# --- signals (see the module docstring) ---------------------------------------------------------

UNWIND_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

T = TypeVar("T")

_depth = 0  # nesting of deferred() blocks
_pending: int | None = None  # a signal that arrived inside one


def _raise_for(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum, signal.Signals(signum).name)


_raised: int | None = None  # the last signal the handler raised: a wait loop raises it again if it was lost


def _handler(signum: int, frame) -> None:
    global _pending, _raised
    if _depth:
        if _pending is None:
            _pending = signum
        return
    _raised = signum
    _raise_for(signum)


def raise_lost_signal() -> None:
    """Raise again a signal whose exception was swallowed: Python runs a handler between any two bytecodes,
    and where the main thread was inside C code that ignores errors (an ``isinstance`` hook, a finaliser:
    "Exception ignored in ..." on stderr) the exception never reached the caller. A wait loop calls this
    each turn, so SIGTERM or SIGINT ends the wait whatever it interrupted."""
    global _raised
    if _raised is not None:
        signum, _raised = _raised, None
        _raise_for(signum)


@contextlib.contextmanager
def signals_unwind() -> Iterator[None]:
    """While inside, SIGINT, SIGTERM and SIGHUP raise (see the module docstring); the previous
    handlers come back on leaving (tests call the CLI in-process)."""
    global _raised
    previous = {}
    _raised = None  # a signal of an earlier block (tests call the CLI in-process) is not this one's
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
        _raised = None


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
