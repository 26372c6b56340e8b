"""Atomic outputs: a file appears complete or not at all, and an earlier file at the path survives a failed run.

Every file cemsim writes (reports, pictures, saved controllers, recordings, model files rewritten by calibration,
GLB meshes, HTML pages) is written to a temporary file in the same folder and renamed onto its path
(``os.replace``, atomic on POSIX and Windows) when it is complete. On any exception, including the
:class:`~cemsim.errors.Interrupted` of SIGINT/SIGTERM (:mod:`cemsim.io.signals`), the temporary file is removed
and the earlier file at the path is left as it was. (SIGKILL or a power cut can leave a temporary file, named
``.NAME.XXXXXXXX.partial.SUFFIX``, beside the intact earlier file.)

- :func:`atomic_open` yields a file object (``np.savez(fh)``, an MCAP writer, text);
- :func:`atomic_path` yields a temporary path with the target's suffix, for writers that want a file name
  (``matplotlib``'s ``savefig`` picks the format from it);
- :func:`write_bytes`, :func:`write_text` write a whole file;
- :func:`staged_folder` collects a set of files (the reproduction report and its pictures) in a temporary folder
  and moves them into place together at the end, the report last, so that an interrupted run never leaves an old
  report beside new pictures.

Examples
--------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> _ = write_text(folder / "a.txt", "first")
>>> try:
...     with atomic_open(folder / "a.txt", "w") as fh:
...         _ = fh.write("half of a second vers")
...         raise RuntimeError("cut")
... except RuntimeError:
...     pass
>>> (folder / "a.txt").read_text(), sorted(p.name for p in folder.iterdir())
('first', ['a.txt'])
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path

from cemsim.errors import CemsimError

__all__ = ["atomic_open", "atomic_path", "staged_folder", "temporary_name", "write_bytes", "write_text"]

PARTIAL = ".partial"


def temporary_name(path):
    """A fresh temporary file name beside ``path`` that keeps its suffix: ``.NAME.XXXXXXXX.partial.SUFFIX``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{secrets.token_hex(4)}{PARTIAL}{path.suffix}")


def _target(path):
    """The file a write to ``path`` replaces: the target of a symbolic link (the link stays a link)."""
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _cannot(path, exc):
    return CemsimError(f"cannot write {path}: {exc.strerror or exc}")


def _create(path):
    """Create the temporary file of ``path`` (mode of the file it replaces, else 0o666 less the umask)."""
    try:
        mode = os.stat(path).st_mode & 0o7777
    except OSError:
        mode = 0o666
    for _ in range(8):
        tmp = temporary_name(path)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), mode)
        except FileExistsError:
            continue
        except OSError as exc:
            raise _cannot(path, exc) from None
        if mode != 0o666:
            with contextlib.suppress(OSError):
                os.chmod(tmp, mode)  # the umask may have cut the old file's mode
        return fd, tmp
    raise CemsimError(f"cannot write {path}: no free temporary name")  # pragma: no cover


def _fsync_dir(folder):
    with contextlib.suppress(OSError, AttributeError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _commit(tmp, path):
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (same suffix); on success it is renamed onto ``path``.

    The writer may create the temporary file or overwrite the empty one given. On any exception the temporary
    file is removed and ``path`` is untouched; an ``OSError`` becomes a :class:`~cemsim.errors.CemsimError`
    naming ``path``.
    """
    path = _target(path)
    fd, tmp = _create(path)
    os.close(fd)
    try:
        yield tmp
        if not tmp.is_file():
            raise CemsimError(f"cannot write {path}: the writer left no file")
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        _commit(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise _cannot(path, exc) from None
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path, mode="wb", encoding=None):
    """Yield a file object open on a temporary file beside ``path``; on success it is flushed, synced and renamed
    onto ``path``. ``mode`` is ``"wb"`` or ``"w"`` (text, ``encoding`` default UTF-8). Exceptions as
    :func:`atomic_path`."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb', not {mode!r}")
    path = _target(path)
    fd, tmp = _create(path)
    try:
        fh = os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": encoding or "utf-8"}))
    except BaseException:
        os.close(fd)
        _remove(tmp)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _commit(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise _cannot(path, exc) from None
    except BaseException:
        _remove(tmp)
        raise


def write_bytes(path, data):
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path, text, encoding="utf-8"):
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def _remove(tmp):
    with contextlib.suppress(OSError):
        os.unlink(tmp)


@contextlib.contextmanager
def staged_folder(out, last=(), replaces=()):
    """Yield a temporary folder inside ``out``; on success its files are moved into ``out`` together.

    Parameters
    ----------
    out : path
        The output folder (it must exist).
    last : sequence of str
        Names moved after all others (the report that refers to the pictures), in this order.
    replaces : sequence of str
        Names of files an earlier run may have left in ``out``: those this run did not write are removed when the
        new files are moved in, so that no stale picture stays beside the new report.

    The move runs with SIGINT/SIGTERM held back (:func:`cemsim.io.signals.deferred`): it is a few renames within one
    file system. On any exception the temporary folder is removed and ``out`` is left as it was.
    """
    from cemsim.io.signals import deferred

    out = Path(out)
    try:
        stage = out / f".{out.name or 'out'}.{secrets.token_hex(4)}{PARTIAL}"
        stage.mkdir()
    except OSError as exc:
        raise _cannot(out, exc) from None
    try:
        yield stage
        written = [p.name for p in stage.iterdir() if p.is_file()]
        order = sorted(n for n in written if n not in last) + [n for n in last if n in written]
        with deferred():
            for name in order:
                os.replace(stage / name, out / name)
            for name in replaces:
                if name not in written:
                    with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                        os.unlink(out / name)
        _fsync_dir(out)
    except OSError as exc:
        raise _cannot(out, exc) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
