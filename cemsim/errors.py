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


def check_writable(path):
    """Raise :class:`CemsimError` unless a file can be written at ``path``: not a folder, in an existing writable
    folder (a mistyped folder is not created). Callers check before a long run."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.is_dir() or not p.parent.is_dir() or not os.access(p.parent, os.W_OK):
        raise CemsimError(f"cannot write {path}: {'a directory' if p.is_dir() else 'no writable folder'}")
