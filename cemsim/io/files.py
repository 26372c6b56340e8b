"""Reading input files at the boundary: shipped data, bounded regular files, bounded TOML.

Every file cemsim reads passes :func:`read_bytes` (or :func:`read_text`, :func:`read_toml`, :func:`check_regular`)
first: it must be a regular file (a FIFO, a device such as ``/dev/zero`` or a link to one would block or never end)
of bounded size, and a TOML file's tables and arrays must be of bounded nesting and count (a deeply nested file
makes Python's TOML parser recurse without limit). Whatever is wrong is a :class:`~cemsim.errors.ModelFileError`
naming the file.

Examples
--------
>>> sorted(p.name for p in data_dir("dampers").glob("*.toml"))[:2]
['bands_phase2.toml', 'dyad606.toml']
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from cemsim.errors import ModelFileError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["MAX_TOML_BYTES", "MAX_TOML_NESTING", "MAX_TOML_VALUES", "check_nesting", "check_regular", "data_dir",
           "read_bytes", "read_text", "read_toml", "tomllib"]

#: Largest TOML data file read (bytes): the shipped model is 32 kB and parses in 8 ms; 4 MiB parse in about 1 s.
MAX_TOML_BYTES = 4 * 1024 * 1024
#: Deepest nesting of tables and arrays in a TOML data file (the shipped files nest at most 4 deep).
MAX_TOML_NESTING = 16
#: Most values (tables, arrays and scalars) in a TOML data file (the shipped model holds about 3,000).
MAX_TOML_VALUES = 200_000

_KINDS = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def data_dir(kind):
    """The folder of shipped data files ``"models"`` or ``"dampers"`` (a source checkout or the installed wheel)."""
    here = Path(__file__).resolve().parent.parent  # cemsim/
    for candidate in (here.parent / kind, here / "_data" / kind):
        if candidate.is_dir():
            return candidate
    return here.parent / kind


def _size(n):
    return f"{n / 2 ** 20:.1f} MiB" if n >= 2 ** 20 else f"{n} bytes"


def _kind(mode):
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path, max_bytes=None, what="file"):
    """The ``os.stat_result`` of ``path`` if it is a regular file (a link to one counts) of at most ``max_bytes``.

    Raises
    ------
    ModelFileError
        Naming the file: missing, a folder, a FIFO, a device or a socket, unreadable, or larger than ``max_bytes``.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ModelFileError(path, None, "no such file") from None
    except OSError as exc:
        raise ModelFileError(path, None, f"cannot read: {exc.strerror or exc}") from None
    _check_stat(path, st, max_bytes, what)
    return st


def _check_stat(path, st, max_bytes, what):
    if not stat.S_ISREG(st.st_mode):
        raise ModelFileError(path, None, f"is {_kind(st.st_mode)}, not a regular file (a {what} is read from a file)")
    if max_bytes is not None and st.st_size > max_bytes:
        raise ModelFileError(path, None, f"is {_size(st.st_size)}, more than the {_size(max_bytes)} a {what} may have")


def read_bytes(path, max_bytes, what="file"):
    """The contents of the regular file ``path``, at most ``max_bytes`` long (see :func:`check_regular`).

    The file is opened without blocking and checked again on its descriptor, so that a FIFO put in its place after
    the check does not hang the read.
    """
    check_regular(path, max_bytes, what)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ModelFileError(path, None, f"cannot read: {exc.strerror or exc}") from None
    try:
        _check_stat(path, os.fstat(fd), max_bytes, what)
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = None
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ModelFileError(path, None, f"cannot read: {exc.strerror or exc}") from None
    finally:
        if fd is not None:
            os.close(fd)
    if len(data) > max_bytes:  # it grew after the check
        raise ModelFileError(path, None, f"is more than the {_size(max_bytes)} a {what} may have")
    return data


def read_text(path, max_bytes, what="file"):
    """The UTF-8 text of the regular file ``path`` (see :func:`read_bytes`)."""
    data = read_bytes(path, max_bytes, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(path, None, f"not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None


def check_nesting(value, file, max_depth=MAX_TOML_NESTING, max_values=MAX_TOML_VALUES):
    """Raise :class:`~cemsim.errors.ModelFileError` if tables/arrays in ``value`` nest deeper than ``max_depth`` or
    hold more than ``max_values`` values in all (an iterative walk: no recursion)."""
    stack, count = [(value, 0, "")], 0
    while stack:
        item, depth, key = stack.pop()
        count += 1
        if count > max_values:
            raise ModelFileError(file, None, f"holds more than {max_values} values (the limit of a data file)")
        if isinstance(item, dict):
            children = ((f"{key}.{k}" if key else str(k), v) for k, v in item.items())
        elif isinstance(item, list):
            children = ((f"{key}[{i}]", v) for i, v in enumerate(item))
        else:
            continue
        if depth >= max_depth:
            raise ModelFileError(file, key or None, f"tables and arrays nest more than {max_depth} deep")
        stack.extend((v, depth + 1, k) for k, v in children)


def read_toml(path, max_bytes=MAX_TOML_BYTES, what="data file"):
    """The parsed TOML of ``path`` (a dict), after the file checks of :func:`read_bytes` and :func:`check_nesting`.

    Raises
    ------
    ModelFileError
        Naming the file, when it cannot be read (missing, a folder, a FIFO or device, no permission, too large),
        is not UTF-8 text, is not valid TOML, or nests too deep / holds too many values.
    """
    text = read_text(path, max_bytes, what)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(path, None, f"invalid TOML: {exc}") from None
    except RecursionError:
        raise ModelFileError(path, None, f"tables and arrays nest too deep (more than {MAX_TOML_NESTING} levels "
                                         "are refused)") from None
    check_nesting(raw, path)
    return raw
