"""The ``auvmj`` command line: discovers sub-commands in :mod:`auvmj.commands`.

One error policy for every command, as exit statuses:

- 0 success; 1 a check the user asked for failed (fidelity out of tolerance, a written model that
  misses its tolerances, an infeasible tuning); the command says which on stderr.
- 2 bad input or a fault the user can fix: an :class:`auvmj.errors.AuvmjError` (bad values, an
  unwritable or odd path, a full disk, a corrupt log), an operating-system error about a path
  (see :data:`auvmj.outputs.USER_ERRNOS`), or standard output that cannot be written. One line on
  stderr, ``auvmj COMMAND: error: ...``.
- 128 + the signal when interrupted: 130 for SIGINT (Ctrl-C), 143 for SIGTERM, 129 for SIGHUP.
  SIGTERM and SIGHUP raise :class:`auvmj.errors.Interrupted` (a KeyboardInterrupt), so they unwind
  as Ctrl-C does: ``finally`` blocks run and an unfinished log is removed (see
  :mod:`auvmj.outputs`). 141 (SIGPIPE) when the
  reader of standard output went away (``auvmj table --json | head -1``): quietly, like Unix tools.
- 3 a bug: one line, ``auvmj: internal error: TYPE: MESSAGE``; ``AUVMJ_DEBUG=1`` adds the traceback.

A user never sees a traceback otherwise. This module imports only the standard library at the top,
so that Ctrl-C during start-up lands in :func:`main`'s handler (the commands import the rest).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import logging
import os
import re
import signal
import sys
from collections.abc import Sequence

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE
DEBUG_VARIABLE = "AUVMJ_DEBUG"


# argparse takes only -5 and -.5 for negative numbers (its _negative_number_matcher); anything else
# that starts with '-' (-1e-12, -inf, -1E3) it reads as an unknown option, so `--num -1e-12` fails with
# "expected one argument". Every number Python's float() reads with a leading '-' is a value here.
NEGATIVE_NUMBER = re.compile(r"^-(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)([eE][+-]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` (and, through ``add_subparsers``, its sub-parsers) that reads every negative
    number as a value, so ``--num -1e-12`` and ``--den 1 -1e1 14.8`` work without ``=``."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER


def _command_modules():
    import importlib
    import pkgutil

    from auvmj import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{commands.__name__}.{info.name}")


class _PrintCompletion(argparse.Action):
    """``--completion SHELL``: print the script (:mod:`auvmj.completion`) and exit, as ``--version``
    does, before the sub-command that would otherwise be required."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from auvmj.completion import script

        sys.stdout.write(script(parser, values))
        sys.stdout.flush()
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    from auvmj import __version__
    from auvmj.completion import SHELLS

    parser = Parser(
        prog="auvmj",
        description="AUV pitch control: the paper's linear study and a calibrated MuJoCo testbed.",
    )
    parser.add_argument("--version", action="version", version=f"auvmj {__version__}")
    parser.add_argument("--completion", action=_PrintCompletion, choices=SHELLS, metavar="SHELL",
                        help=f"print a completion script for {', '.join(SHELLS)} (from this parser) and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _command_modules():
        # argparse %-formats a sub-command's help line (for %(default)s); HELP texts are plain prose
        p = sub.add_parser(module.NAME, help=module.HELP.replace("%", "%%"), description=module.HELP)
        module.register(p)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def parse_arguments(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, except that arguments the command does not know are refused by the
    command's own parser (``auvmj run: error: unrecognized arguments: ...`` under ``auvmj run``'s
    usage), not by the top-level one, which would name no command."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def _silence_stdout() -> None:
    """Point standard output at /dev/null, so the interpreter's last flush of what could not be
    written does not print "Exception ignored ..." at exit."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


class _ClosedStdout(io.TextIOWrapper):
    """Standard output when it was closed before auvmj started (``auvmj table >&-``; Python then sets
    ``sys.stdout`` to None): writing to it is the OSError a closed descriptor gives, so a command that
    prints fails as on an unwritable one (exit 2, one line), and one that prints nothing succeeds.
    Descriptor 1 is held open on /dev/null meanwhile, so that no file the command opens (a log) takes
    descriptor 1 and receives what a library or a child process writes to standard output."""

    def __init__(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        if devnull != 1:
            os.dup2(devnull, 1)
            os.close(devnull)
        super().__init__(io.FileIO(1, "w", closefd=False), encoding="utf-8")

    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "it was closed when auvmj started")


def _standard_output():
    if sys.stdout is not None:
        return sys.stdout
    try:
        return _ClosedStdout()
    except OSError:  # no /dev/null: a stream that refuses every write all the same
        return _Unwritable()


class _Unwritable(io.TextIOBase):
    def write(self, text: str) -> int:
        raise OSError(errno.EBADF, "it was closed when auvmj started")


class _WatchedStream:
    """Standard output as the command sees it, remembering the error a write or flush raised, so
    that the error is reported as being about standard output."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.failure: OSError | None = None

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            self.failure = exc
            raise

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            self.failure = exc
            raise

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _say(line: str) -> None:
    if sys.stderr is None:  # closed too (2>&-): nowhere to say it; print(file=None) would use stdout
        return
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: Sequence[str] | None = None) -> int:
    from auvmj.outputs import deferred, signals_unwind

    prefix = "auvmj"
    stdout = sys.stdout = _WatchedStream(_standard_output())
    try:
        with signals_unwind():
            try:
                with deferred():  # Ctrl-C while the commands import waits for the imports to end
                    parser = build_parser()
                args = parse_arguments(parser, argv)
                with deferred():  # numpy turns an interrupted import of its C extension into an
                    import numpy  # noqa: F401  ImportError; every command needs it, --help does not
                prefix = f"auvmj {args.command}"
                code = _run_command(args, prefix)
                stdout.flush()
                return code
            except SystemExit:  # argparse: --help, --version, a usage error (exit 2, its own message)
                raise
            except BaseException as exc:  # noqa: BLE001 - this is the one place that decides
                return _report(exc, prefix, stdout)
    finally:
        sys.stdout = stdout._stream


class _BelowErrors(logging.Filter):
    """Drops a library logger's records below ERROR (see :func:`_run_command`)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def _debugging() -> bool:
    return os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")


def _run_command(args: argparse.Namespace, prefix: str) -> int:
    """Run the command with auvmj's warnings as one line each, and the libraries' noise kept off
    stderr (``AUVMJ_DEBUG=1`` shows it), so that a refusal is the one line the policy promises:

    - RuntimeWarning (numpy's floating-point warnings, "overflow encountered in scalar multiply" from
      a user's law that returns 1e308 * 10, and scipy's): the value it warns of is checked where it
      is used, and a non-finite one refused in one line naming it.
    - absl's WARNING records: dm_control sends every MuJoCo warning ("Nan, Inf or huge value in CTRL
      at ACTUATOR 1") through absl.logging (dm_control/mujoco/wrapper/core.py, _warning_callback);
      auvmj reads MuJoCo's warning counters after each step and stops the run with one line naming
      the warning (auvmj.sim.physics, auvmj.sim.batch), so absl's line only came before that one.
    """
    import warnings

    from auvmj.errors import AuvmjWarning

    show = warnings.showwarning
    quiet = not _debugging()

    def show_ours(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, AuvmjWarning):
            _say(f"{prefix}: warning: {message}")
        elif not (quiet and issubclass(category, RuntimeWarning)):
            show(message, category, filename, lineno, file, line)

    absl = logging.getLogger("absl")
    below_errors = _BelowErrors()
    if quiet:
        absl.addFilter(below_errors)
    warnings.showwarning = show_ours
    try:
        return int(args._run(args) or 0)
    finally:
        warnings.showwarning = show
        absl.removeFilter(below_errors)


def _interruption_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The interrupt that an exception stands for: some libraries turn a KeyboardInterrupt raised in
    their import or callback into their own error (numpy: an ImportError)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _report(exc: BaseException, prefix: str, stdout: _WatchedStream) -> int:
    """Print the one line for ``exc`` and return the exit status (see the module docstring)."""
    from auvmj.errors import AuvmjError, Interrupted
    from auvmj.outputs import USER_ERRNOS, cause

    exc = _interruption_behind(exc) or exc
    notes = "; ".join(getattr(exc, "__notes__", ()))  # what the command adds (campaign: how to resume)
    if isinstance(exc, Interrupted):
        _say(f"{prefix}: interrupted ({'; '.join(filter(None, (exc.name, notes)))})")
        return 128 + exc.signum
    if isinstance(exc, KeyboardInterrupt):
        _say(f"{prefix}: interrupted" + (f" ({notes})" if notes else ""))
        return 128 + signal.SIGINT
    if isinstance(exc, BrokenPipeError):
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    if isinstance(exc, AuvmjError):
        _say(_one_line(f"{prefix}: error: {exc}" + (f" ({notes})" if notes else "")))
        return EXIT_BAD_INPUT
    if isinstance(exc, OSError):
        if exc is stdout.failure:
            _silence_stdout()
            _say(_one_line(f"{prefix}: error: cannot write to standard output: {cause(exc)}"))
            return EXIT_BAD_INPUT
        if exc.errno in USER_ERRNOS:
            where = "" if exc.filename is None else f"{exc.filename!s}: "
            _say(_one_line(f"{prefix}: error: {where}{cause(exc)}"))
            return EXIT_BAD_INPUT
    if not isinstance(exc, Exception):  # SystemExit is re-raised above; GeneratorExit and the like
        raise exc
    if _debugging():
        import traceback

        with contextlib.suppress(OSError, ValueError):
            traceback.print_exception(exc, file=sys.stderr)
    _say(_one_line(
        f"auvmj: internal error: {type(exc).__name__}: {exc} ({DEBUG_VARIABLE}=1 shows the traceback)"
    ))
    return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
