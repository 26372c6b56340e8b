"""The one internal unit system (SI) and conversions at the boundaries.

cemsim computes in SI: metre, kilogram, second, newton, radian. Model files declare their units
(``[units] length = "in", force = "lbf", mass = "lb"``) and are converted when loaded; tables in
reports are written in the report's units (in, lb, lb/in, Hz, %, arc-sec).

Examples
--------
>>> round(to_si(175000.0, "lbf/in"), 1)
30647190.2
>>> round(from_si(9.80665, "in/s^2"), 3)
386.089
"""

import math

#: SI value of one unit of each name.
_FACTORS = {
    # length
    "m": 1.0,
    "mm": 1e-3,
    "cm": 1e-2,
    "in": 0.0254,
    "ft": 0.3048,
    # mass (lb is the pound-mass; slinch = lbf s^2 / in)
    "kg": 1.0,
    "g": 1e-3,
    "lb": 0.45359237,
    "slinch": 4.4482216152605 / 0.0254,
    "slug": 4.4482216152605 / 0.3048,
    # force
    "N": 1.0,
    "kN": 1e3,
    "lbf": 4.4482216152605,
    "kip": 4448.2216152605,
    # angle
    "rad": 1.0,
    "deg": math.pi / 180.0,
    "arcsec": math.pi / 180.0 / 3600.0,
    # time, frequency
    "s": 1.0,
    "Hz": 1.0,
}

#: Standard gravity in SI (m/s^2).
STANDARD_GRAVITY = 9.80665

LENGTH_UNITS = ("m", "mm", "cm", "in", "ft")
FORCE_UNITS = ("N", "kN", "lbf", "kip")
MASS_UNITS = ("kg", "g", "lb", "slinch", "slug")


def _parse(unit):
    """Return the SI factor of a compound unit such as ``"lbf/in"``, ``"lb*in^2"`` or ``"in/s^2"``."""
    factor = 1.0
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        if not part:
            continue
        for token in part.split("*"):
            name, _, power = token.strip().partition("^")
            if name not in _FACTORS:
                raise ValueError(f"unknown unit {name!r} in {unit!r}")
            factor *= _FACTORS[name] ** (sign * (int(power) if power else 1))
    return factor


def factor(unit):
    """SI value of one ``unit`` (a float); compound units like ``"lbf/in"`` are accepted."""
    return _parse(unit)


def to_si(value, unit):
    """Convert ``value`` given in ``unit`` to SI."""
    return value * _parse(unit)


def from_si(value, unit):
    """Convert an SI ``value`` to ``unit``."""
    return value / _parse(unit)


class UnitSystem:
    """The units a model file is written in, with conversions of each physical dimension to SI.

    Parameters
    ----------
    length, force, mass : str
        Unit names, e.g. ``"in"``, ``"lbf"``, ``"lb"`` (pound-mass). Time is always seconds.
    """

    def __init__(self, length="m", force="N", mass="kg"):
        for name, allowed, what in ((length, LENGTH_UNITS, "length"), (force, FORCE_UNITS, "force"),
                                    (mass, MASS_UNITS, "mass")):
            if name not in allowed:
                raise ValueError(f"{what} unit must be one of {', '.join(allowed)}, not {name!r}")
        self.length, self.force, self.mass = length, force, mass
        self.L = _FACTORS[length]
        self.F = _FACTORS[force]
        self.M = _FACTORS[mass]

    def scale(self, dimension):
        """SI factor for one of ``length, force, mass, stiffness, inertia, acceleration, linear_density, modulus,
        area, dimensionless`` (and ``angle_deg``: 1, degrees stay degrees)."""
        return {
            "length": self.L,
            "force": self.F,
            "mass": self.M,
            "stiffness": self.F / self.L,
            "inertia": self.M * self.L ** 2,
            "acceleration": self.L,
            "linear_density": self.M / self.L,
            "modulus": self.F / self.L ** 2,
            "area": self.L ** 2,
            "dimensionless": 1.0,
            "angle_deg": 1.0,  # angles are in degrees whatever the system (keys ending in _deg)
        }[dimension]

    def label(self, dimension):
        """The unit of ``dimension`` (as :meth:`scale` names them) in this system, e.g. ``"lbf/in"``; ``""`` for
        dimensionless."""
        L, F, M = self.length, self.force, self.mass
        return {"length": L, "force": F, "mass": M, "stiffness": f"{F}/{L}", "inertia": f"{M}*{L}^2",
                "acceleration": f"{L}/s^2", "linear_density": f"{M}/{L}", "modulus": f"{F}/{L}^2",
                "area": f"{L}^2", "dimensionless": "", "angle_deg": "deg"}[dimension]

    def __repr__(self):
        return f"UnitSystem(length={self.length!r}, force={self.force!r}, mass={self.mass!r})"
