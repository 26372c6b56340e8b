"""Reading the project's TOML data files (models, controllers, damper data) with errors that name the file."""

from __future__ import annotations

from pathlib import Path

from cemsim.errors import ModelFileError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["read_toml", "tomllib"]


def read_toml(path):
    """The parsed TOML of ``path`` (a dict).

    Raises
    ------
    ModelFileError
        Naming the file, when it cannot be read (missing, a folder, no permission), is not UTF-8 text, or is
        not valid TOML.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise ModelFileError(path, None, "is a folder, not a file") from None
    except OSError as exc:
        raise ModelFileError(path, None, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ModelFileError(path, None, f"not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(path, None, f"invalid TOML: {exc}") from None
