"""Files a command reads: regular files only, opened without blocking, and text decoded as UTF-8.

A scenario, a campaign file or a run log given as a FIFO, a device (``/dev/zero`` never ends, and
reading it whole would fill the memory) or a directory is refused at once with one line, as is a
text file that is not UTF-8 (a binary file given where a TOML file goes). Every problem is an
:class:`~auvmj.errors.InputError` naming the file as ``what`` and what was expected.
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from auvmj.errors import InputError

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket"))


def kind_of(mode: int) -> str:
    """What a file of ``st_mode`` is, for a message: a directory, a FIFO, a device, a socket."""
    return next((k for test, k in _KINDS if test(mode)), "not a regular file")


@contextlib.contextmanager
def open_regular(path: str | os.PathLike, what: str, expected: str) -> Iterator[tuple[BinaryIO, int]]:
    """The open binary file and its size (bytes); anything but a regular file is refused before any
    read (a FIFO is opened non-blocking, so opening it does not wait for a writer). ``what`` names
    the file ("run log"), ``expected`` what it should be ("an MCAP file")."""
    if not str(os.fspath(path)).strip():  # Path("") is ".", which would be "a directory"
        raise InputError(f"{what} path is empty: expected {expected}")
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise InputError(f"{what} {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise InputError(f"{what} {str(p)!r} is a directory, not {expected}") from None
    except OSError as exc:
        raise InputError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{what} {str(p)!r} is a directory, not {expected}")
        kind = kind_of(st.st_mode)
        raise InputError(f"{what} {str(p)!r} is {kind}, not a regular file: expected {expected}")
    os.set_blocking(fd, True)
    with open(fd, "rb") as f:
        yield f, st.st_size


def read_text(path: str | os.PathLike, what: str, expected: str = "a text file") -> str:
    """The UTF-8 text of the regular file ``path``, or one line naming it as ``what``."""
    with open_regular(path, what, expected) as (f, _):
        try:
            data = f.read()
        except OSError as exc:
            raise InputError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")  # a byte-order mark, as some editors write, is not text
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}): expected {expected}"
        ) from None


def parse_toml(text: str, what: str) -> dict:
    """``tomllib.loads(text)``, or one line naming ``what`` ("campaign file"): invalid TOML, or
    arrays or tables nested deeper than the parser's recursion (``x = [[[...]]]`` 5000 deep is a
    RecursionError inside tomllib)."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} is not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"{what} nests arrays or tables too deeply for the TOML reader: expected a "
                         "few levels, as the documented keys have") from None


def resolve_path(path: str | os.PathLike, what: str) -> Path:
    """``Path(path).resolve()``, or one line naming ``what``: Python 3.11 raises RuntimeError on a
    symbolic-link loop (3.13 an OSError)."""
    try:
        return Path(path).resolve()
    except (RuntimeError, OSError) as exc:
        reason = getattr(exc, "strerror", None) or "a symbolic-link loop"
        raise InputError(f"{what} {str(path)!r} cannot be resolved: {reason}") from None


def mjcf_custom_text(path: str | os.PathLike, name: str) -> str | None:
    """The ``data`` of ``<custom><text name=NAME>`` in the MJCF file ``path``, read without MuJoCo (the scenario,
    which imports none, asks a vehicle file its mode this way); None if the file cannot be read or parsed or
    has no such text (it is then checked, in one line, where the vehicle is built)."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(read_text(path, "vehicle file", "an MJCF .xml file"))
    except (InputError, ET.ParseError):
        return None
    for element in root.iterfind("./custom/text"):
        if element.get("name") == name:
            return element.get("data")
    return None
