"""Controller specification files in ``models/controllers/``: finding, reading and checking them."""

from __future__ import annotations

import math
from pathlib import Path

from cemsim.errors import ModelFileError
from cemsim.io.checks import MAX_MAGNITUDE
from cemsim.io.files import data_dir, read_toml

__all__ = ["CONTROLLER_DIR", "SAMPLE_RATE_RANGE_HZ", "controller_path", "number", "read_controller", "sample_rate",
           "unknown_keys"]

CONTROLLER_DIR = data_dir("models") / "controllers"  # shipped in the wheel with models/
#: The sample rates a controller may run at (Hz): the CEM's real-time computer ran at 350 Hz.
SAMPLE_RATE_RANGE_HZ = (1.0, 1e5)
#: Largest pseudo-integrator break frequency (Hz) and damping ratio (eqs. 3.51, 3.53: 0.03-0.6 Hz, 0.707).
MAX_BREAK_HZ = 1e3
MAX_ZETA = 100.0


def controller_path(name_or_path):
    """Path of a controller file given by path or by name (``h2-a1.4`` or ``h2_a1_4``)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = CONTROLLER_DIR / (str(name_or_path).replace("-", "_").replace(".", "_") + ".toml")
    if not path.exists():
        known = sorted(p.stem for p in CONTROLLER_DIR.glob("*.toml")) if CONTROLLER_DIR.exists() else []
        raise ModelFileError(path, None, f"no such controller file (known: {', '.join(known)})")
    return path


def read_controller(name_or_path):
    """(file name, parsed TOML) of a controller file."""
    path = controller_path(name_or_path)
    return str(path), read_toml(path, what="controller file")


def unknown_keys(table, allowed, file, prefix):
    """Raise naming the first key of ``table`` not in ``allowed`` (and for a value that is not a table)."""
    if not isinstance(table, dict):
        raise ModelFileError(file, prefix.rstrip(".") or None, "must be a table")
    for k in table:
        if k not in allowed:
            raise ModelFileError(file, f"{prefix}{k}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def number(value, file, key, positive=False, nonnegative=False, *, maximum=MAX_MAGNITUDE):
    """A finite number (float) of magnitude at most ``maximum``, or ModelFileError naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelFileError(file, key, f"must be a number, got {value!r}")
    if positive and value <= 0:
        raise ModelFileError(file, key, f"must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ModelFileError(file, key, f"must be >= 0, got {value!r}")
    if abs(value) > maximum:
        raise ModelFileError(file, key, f"must be at most {maximum:g} in magnitude, got {value!r}")
    return float(value)


def sample_rate(value, file, key):
    """A controller sample rate (Hz) within :data:`SAMPLE_RATE_RANGE_HZ`."""
    lo, hi = SAMPLE_RATE_RANGE_HZ
    rate = number(value, file, key, positive=True)
    if not lo <= rate <= hi:
        raise ModelFileError(file, key, f"a sample rate must lie in {lo:g}-{hi:g} Hz, got {value!r}")
    return rate


def pseudo_integrator_entry(table, file, allowed, key="pseudo_integrator"):
    """(order, break_hz, zeta) of a ``[pseudo_integrator]`` table (eq. 3.51 order 1, eq. 3.53 order 2), checked;
    ``allowed`` is the set of keys the table may have."""
    if table is None:
        raise ModelFileError(file, key, "missing")
    unknown_keys(table, allowed, file, f"{key}.")
    order = table.get("order")
    if isinstance(order, bool) or order not in (1, 2):
        raise ModelFileError(file, f"{key}.order", f"must be 1 (eq. 3.51) or 2 (eq. 3.53), got {order!r}")
    if "break_hz" not in table:
        raise ModelFileError(file, f"{key}.break_hz", "missing")
    return (int(order), number(table["break_hz"], file, f"{key}.break_hz", positive=True, maximum=MAX_BREAK_HZ),
            number(table.get("zeta", 0.707), file, f"{key}.zeta", positive=True, maximum=MAX_ZETA))
