"""Reading the project's TOML data files (models, controllers, damper data) with errors that name the file.

Kept for existing imports: the reading lives in :mod:`cemsim.io.files` (bounded size, regular files only, bounded
nesting).
"""

from __future__ import annotations

from cemsim.io.files import read_toml, tomllib

__all__ = ["read_toml", "tomllib"]
