"""Checking the values of a parsed data file: keys, numbers, integers, booleans and text, each error naming the
file and the key (:class:`~cemsim.errors.ModelFileError`).

Numbers are finite and within a declared sane magnitude (:data:`SANE_SI` per physical dimension, SI): a value far
beyond anything physical (``1e308``) would overflow later, far from the key that caused it. Booleans are TOML
booleans (``"false"`` is text, not False); integers are TOML integers (``1.7`` is not truncated to 1); text is a
string (not an array or a table).

Examples
--------
>>> number(2.5, "f.toml", "a.b", positive=True)
2.5
>>> integer(1.7, "f.toml", "band[0].number")
Traceback (most recent call last):
...
cemsim.errors.ModelFileError: f.toml: band[0].number: must be an integer, not 1.7
"""

from __future__ import annotations

import math

from cemsim.errors import ModelFileError

__all__ = ["MAX_MAGNITUDE", "SANE_SI", "boolean", "check_keys", "integer", "number", "sane", "text"]

#: Largest magnitude of a number in a data file without a declared dimension.
MAX_MAGNITUDE = 1e15

#: Largest magnitude of a quantity in SI per physical dimension: far beyond the CEM and anything physical on the
#: ground (stiffness: penalty springs that clamp a node are 1e9 times a strut), a bound that keeps products and
#: squares of the numbers finite, not a model limit.
SANE_SI = {
    "length": 1e4,  # m: a 10-km structure
    "mass": 1e9,  # kg
    "inertia": 1e12,  # kg m^2
    "stiffness": 1e20,  # N/m (struts 1e7-1e8)
    "modulus": 1e13,  # Pa (diamond: 1.2e12)
    "force": 1e12,  # N
    "acceleration": 1e3,  # m/s^2 (gravity: 9.81)
    "linear_density": 1e7,  # kg/m
    "area": 1e4,  # m^2
    "frequency": 1e6,  # Hz
    "time": 1e7,  # s
    "angle_deg": 360.0,  # deg
    "dimensionless": 1e12,
    "temperature_F": 1e4,  # deg F
}


def sane(dimension):
    """The largest SI magnitude allowed for ``dimension`` (:data:`SANE_SI`; :data:`MAX_MAGNITUDE` if unlisted)."""
    return SANE_SI.get(dimension, MAX_MAGNITUDE)


def check_keys(file, key, table, allowed, required=()):
    """Raise naming the first unknown key of ``table`` (or a missing required one); ``table`` must be a table."""
    if not isinstance(table, dict):
        raise ModelFileError(file, key or None, f"must be a table, not {_show(table)}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ModelFileError(file, f"{key}.{unknown[0]}" if key else unknown[0],
                             f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for r in required:
        if r not in table:
            raise ModelFileError(file, f"{key}.{r}" if key else r, "missing required key")


def _show(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def number(value, file, key, *, positive=False, nonnegative=False, minimum=None, maximum=None,
           magnitude=MAX_MAGNITUDE, unit=""):
    """A finite number (float) of magnitude at most ``magnitude``, optionally positive / non-negative / within
    [minimum, maximum]; else :class:`~cemsim.errors.ModelFileError` naming the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(file, key, f"must be a number, not {_show(value)}")
    try:
        x = float(value)
    except OverflowError:  # an integer beyond the float range
        x = math.inf
    if not math.isfinite(x):
        raise ModelFileError(file, key, f"must be a finite number, not {_show(value)}")
    u = f" {unit}" if unit else ""
    if abs(x) > magnitude:
        raise ModelFileError(file, key, f"{x:g}{u} is beyond the sane magnitude {magnitude:g}{u}")
    if positive and not x > 0:
        raise ModelFileError(file, key, f"must be positive, not {x:g}")
    if nonnegative and not x >= 0:
        raise ModelFileError(file, key, f"must be non-negative, not {x:g}")
    if minimum is not None and x < minimum:
        raise ModelFileError(file, key, f"must be >= {minimum:g}{u}, not {x:g}")
    if maximum is not None and x > maximum:
        raise ModelFileError(file, key, f"must be <= {maximum:g}{u}, not {x:g}")
    return x


def integer(value, file, key, *, minimum=None, maximum=None):
    """A TOML integer (not a bool, not a float) within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelFileError(file, key, f"must be an integer, not {_show(value)}")
    if minimum is not None and value < minimum:
        raise ModelFileError(file, key, f"must be >= {minimum}, not {value}")
    if maximum is not None and value > maximum:
        raise ModelFileError(file, key, f"must be <= {maximum}, not {value}")
    return value


def boolean(value, file, key):
    """A TOML boolean (``true``/``false``; the text ``"false"`` is refused, not read as True)."""
    if not isinstance(value, bool):
        raise ModelFileError(file, key, f"must be true or false, not {_show(value)}")
    return value


def text(value, file, key, *, nonempty=False):
    """A string (not an array, a table or a number)."""
    if not isinstance(value, str):
        raise ModelFileError(file, key, f"must be text (a string), not {_show(value)}")
    if nonempty and not value.strip():
        raise ModelFileError(file, key, "must not be empty")
    return value
