"""Exceptions raised by cemsim.

Every error a user can provoke with bad input derives from :class:`CemsimError`; the command line turns
them into a one-line message on stderr and exit status 2.
"""


class CemsimError(Exception):
    """Base class of the errors that bad input can cause (the CLI reports them with exit status 2)."""


class ModelFileError(CemsimError, ValueError):
    """A model or data file is malformed: the message names the file, the key and the reason."""

    def __init__(self, file, key, reason):
        self.file = str(file)
        self.key = key
        self.reason = reason
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(f"{where}: {reason}")


class StructureError(CemsimError, ValueError):
    """The structure is ill-posed: not supported, static equilibrium not found, singular stiffness."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal (SIGINT or SIGTERM, see :mod:`cemsim.io.signals`): a KeyboardInterrupt, so that
    ``finally`` blocks and libraries' interrupt handling run as for Ctrl-C. ``exit_status`` is 128 + the signal
    number (130 for SIGINT, 143 for SIGTERM), as a shell reports a process killed by it."""

    def __init__(self, signum, name=None):
        self.signum = int(signum)
        self.signal_name = name or {2: "SIGINT", 15: "SIGTERM"}.get(self.signum, f"signal {self.signum}")
        self.exit_status = 128 + self.signum
        super().__init__(self.signal_name)


def naming(exc, source):
    """``exc`` with its message led by ``source`` (the file or option that caused it) unless it already names it;
    the same exception object (type and attributes kept), for ``raise naming(exc, spec.file) from None``."""
    source = str(source)
    message = str(exc)
    if source and source not in message:
        exc.args = (f"{source}: {message}",)
    return exc


def check_writable(path):
    """Raise :class:`CemsimError` unless a file can be written at ``path``: not a folder, in an existing writable
    folder (a mistyped folder is not created). Callers check before a long run."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.is_dir() or not p.parent.is_dir() or not os.access(p.parent, os.W_OK):
        raise CemsimError(f"cannot write {path}: {'a directory' if p.is_dir() else 'no writable folder'}")
