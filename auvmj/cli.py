"""The ``auvmj`` command line: discovers sub-commands in :mod:`auvmj.commands`.

Errors we raise on purpose (:class:`auvmj.errors.AuvmjError`) print as one line on stderr and exit 2;
Ctrl-C exits 130. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
import warnings
from collections.abc import Sequence

from auvmj import __version__, commands
from auvmj.errors import AuvmjError, AuvmjWarning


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
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"{commands.__name__}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="auvmj",
        description="AUV pitch control: the paper's linear study and a calibrated MuJoCo testbed.",
    )
    parser.add_argument("--version", action="version", version=f"auvmj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _command_modules():
        # argparse %-formats a sub-command's help line (for %(default)s); HELP texts are plain prose
        p = sub.add_parser(module.NAME, help=module.HELP.replace("%", "%%"), description=module.HELP)
        module.register(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    show = warnings.showwarning

    def show_ours(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, AuvmjWarning):
            print(f"auvmj {args.command}: warning: {message}", file=sys.stderr, flush=True)
        else:
            show(message, category, filename, lineno, file, line)

    warnings.showwarning = show_ours
    try:
        return int(args._run(args) or 0)
    except AuvmjError as exc:
        print(f"auvmj {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"auvmj {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = show


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
