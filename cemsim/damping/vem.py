"""Viscoelastic material (VEM) laws: complex shear modulus as a function of frequency and temperature.

A material law is any callable ``law(f_hz, temperature_F) -> G*`` (see :class:`MaterialLaw`). The shipped
law is :class:`FractionalDerivativeLaw`, a four-parameter fractional-derivative model with
time-temperature superposition, loaded from ``dampers/dyad606.toml`` for the DYAD 606 of the CEM dampers
(report §4.4.5).

The report prints no DYAD 606 data table (its Figures 4.13 and 4.14 did not survive), so the parameters
are back-fitted by :func:`cemsim.damping.design.fit_vem` to the damper properties the report predicted
with the real data (Table 4.10 at 70 °F, Table 4.4 at 79.5 °F). Every law states where it is valid and
raises :class:`OutOfRangeError` outside: the report warns against extrapolating VEM data (§4.4.6).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from cemsim import units
from cemsim.damping.data import dampers_dir
from cemsim.errors import CemsimError, ModelFileError
from cemsim.io.checks import MAX_MAGNITUDE, sane
from cemsim.io.checks import check_keys as _check_keys
from cemsim.io.files import read_toml as _read

__all__ = ["FractionalDerivativeLaw", "MaterialLaw", "OutOfRangeError", "load_vem", "check_range"]

_SOURCE = re.compile(r"^(report|assumed|tuned|derived)\b")
#: Sane bounds of the law's parameters: a relaxation time of at most 10^6 s (11 days; DYAD 606: 5 ms) and a
#: temperature shift of at most 2 decades per deg F (DYAD 606: 0.076), which keep w = 2 pi f a_T tau finite.
MAX_TAU_S = 1e6
MAX_SHIFT_PER_F = 2.0


class OutOfRangeError(CemsimError, ValueError):
    """A material law (or a design equation using it) was asked outside its validity range.

    The message names the quantity, the value asked for and the range.
    """


@runtime_checkable
class MaterialLaw(Protocol):
    """The type of a viscoelastic material law: a callable ``(f_hz, temperature_F) -> G*``.

    Parameters
    ----------
    f_hz : array_like
        Frequency (Hz); any shape.
    temperature_F : float or array_like
        Material temperature (deg F), broadcast against ``f_hz``.

    Returns
    -------
    numpy.ndarray
        Complex shear modulus ``G* = G' (1 + i eta)`` (Pa), of the broadcast shape: ``G'`` is the
        storage modulus, ``eta = Im G* / Re G*`` the material loss factor.

    Notes
    -----
    A law raises :class:`OutOfRangeError` where it is not valid. Any function of that signature is a law,
    e.g. a frequency-independent one for a closed-form check::

        law = lambda f_hz, temperature_F: np.full(np.shape(f_hz), 1.0e7 * (1 + 0.5j))
    """

    def __call__(self, f_hz, temperature_F): ...  # pragma: no cover - a protocol


def check_range(name, values, lo, hi, unit, what=""):
    """Raise :class:`OutOfRangeError` unless every value lies in ``[lo, hi]`` (NaN is out of range).

    Examples
    --------
    >>> check_range("temperature", 75.0, 70.0, 79.5, "deg F")
    >>> check_range("temperature", 85.0, 70.0, 79.5, "deg F")
    Traceback (most recent call last):
    ...
    cemsim.damping.vem.OutOfRangeError: temperature 85 deg F is outside the validity range 70-79.5 deg F
    """
    values = np.asarray(values, dtype=float)
    bad = ~((values >= lo) & (values <= hi))
    if np.any(bad):
        worst = values[bad].flat[0]
        suffix = f" of {what}" if what else ""
        raise OutOfRangeError(f"{name} {worst:g} {unit} is outside the validity range{suffix} "
                              f"{lo:g}-{hi:g} {unit}")


@dataclass(frozen=True)
class FractionalDerivativeLaw:
    """Four-parameter fractional-derivative shear modulus with a log-linear temperature shift.

    ``G*(f, T) = (g0 + g_inf (i w)^alpha) / (1 + (i w)^alpha)`` with ``w = 2 pi f a_T tau`` and
    ``log10 a_T = -shift_slope (T - reference_temperature_F)`` (time-temperature superposition: at a
    frequency f a warmer material behaves like the reference material at the lower frequency f a_T).

    Parameters
    ----------
    g0 : float
        Rubbery (static) shear modulus G0 (Pa).
    g_inf : float
        Glassy (high-frequency) shear modulus Ginf (Pa), > g0.
    tau : float
        Relaxation time at the reference temperature (s).
    alpha : float
        Fractional order, 0 < alpha <= 1 (1 is the standard linear solid).
    reference_temperature_F : float
        Temperature at which ``a_T = 1`` (deg F).
    shift_slope : float
        C in ``log10 a_T = -C (T - T_ref)`` (1/deg F).
    frequency_range_hz, temperature_range_F : tuple of float
        Validity ranges (Hz, deg F): :meth:`__call__` raises :class:`OutOfRangeError` outside.
    name : str
        Material name, for messages.
    sources : tuple of (str, str)
        Provenance of each number, ``(key, source)``.
    path : str
        The data file, or ``""``.

    Examples
    --------
    >>> law = FractionalDerivativeLaw(1.0e6, 1.0e8, 1.0e-2, 1.0, 70.0, 0.1)
    >>> g = law(1.0 / (2.0 * np.pi * 1.0e-2), 70.0)  # w = 1, alpha = 1: G* = (g0 + i g_inf) / (1 + i)
    >>> round(float(g.real) / 1e6, 6), round(float(g.imag) / 1e6, 6)
    (50.5, 49.5)
    """

    g0: float
    g_inf: float
    tau: float
    alpha: float
    reference_temperature_F: float
    shift_slope: float
    frequency_range_hz: tuple = (0.5, 50.0)
    temperature_range_F: tuple = (70.0, 79.5)
    name: str = "VEM"
    sources: tuple = ()
    path: str = ""

    def __post_init__(self):
        if not 0 < self.g0 < self.g_inf:
            raise ValueError(f"need 0 < g0 < g_inf, not g0 = {self.g0} Pa, g_inf = {self.g_inf} Pa")
        if not self.tau > 0:
            raise ValueError(f"tau must be positive, not {self.tau} s")
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha must lie in (0, 1], not {self.alpha}")

    def shift_factor(self, temperature_F):
        """Time-temperature shift factor a_T (dimensionless) at ``temperature_F`` (deg F), unchecked."""
        return 10.0 ** (-self.shift_slope * (np.asarray(temperature_F, dtype=float)
                                             - self.reference_temperature_F))

    def check(self, f_hz, temperature_F):
        """Raise :class:`OutOfRangeError` if a frequency (Hz) or temperature (deg F) is outside the ranges."""
        what = f"the {self.name} law" + (f" ({self.path})" if self.path else "")
        check_range("temperature", temperature_F, *self.temperature_range_F, "deg F", what)
        check_range("frequency", f_hz, *self.frequency_range_hz, "Hz", what)

    def modulus(self, f_hz, temperature_F):
        """Complex shear modulus (Pa) without the range check (for plots of the extrapolation)."""
        w = 2.0 * np.pi * np.asarray(f_hz, dtype=float) * self.shift_factor(temperature_F) * self.tau
        x = (1j * w) ** self.alpha
        return (self.g0 + self.g_inf * x) / (1.0 + x)

    def __call__(self, f_hz, temperature_F):
        """Complex shear modulus ``G* = G'(1 + i eta)`` (Pa) at ``f_hz`` (Hz) and ``temperature_F`` (deg F)."""
        self.check(f_hz, temperature_F)
        with np.errstate(all="ignore"):
            g = self.modulus(f_hz, temperature_F)
        if not np.all(np.isfinite(g)):
            where = f" ({self.path})" if self.path else ""
            raise CemsimError(f"the {self.name} law{where} gives a non-finite modulus at {temperature_F} deg F: its "
                              f"parameters (G0 {self.g0:g} Pa, Ginf {self.g_inf:g} Pa, tau {self.tau:g} s, shift "
                              f"{self.shift_slope:g}/deg F) overflow")
        return g

    def with_parameters(self, **changes):
        """A copy with some of ``g0, g_inf, tau, alpha, shift_slope, ...`` changed."""
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------------------------------
# The data file
# ----------------------------------------------------------------------------------------------------
def quantity(path, key, table, name, scale=1.0, positive=True, pair=False, magnitude=MAX_MAGNITUDE):
    """Read ``name = {value = ..., source = "..."}`` from ``table``: (SI value, source); the SI value's magnitude
    is at most ``magnitude`` (a sane bound of its dimension, :data:`cemsim.io.checks.SANE_SI`)."""
    full = f"{key}.{name}"
    item = table[name]
    _check_keys(path, full, item, ("value", "source"), ("value", "source"))
    source = item["source"]
    if not isinstance(source, str) or not _SOURCE.match(source):
        raise ModelFileError(path, f"{full}.source", "must begin with 'report', 'assumed', 'tuned' or 'derived'")
    value = item["value"]
    numbers = value if pair else [value]
    if (pair and (not isinstance(value, list) or len(value) != 2)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in numbers):
        raise ModelFileError(path, f"{full}.value", f"must be {'[low, high]' if pair else 'a number'}, "
                                                    f"not {value!r}")
    if positive and not all(v > 0 for v in numbers):
        raise ModelFileError(path, f"{full}.value", f"must be positive, not {value!r}")
    if not all(abs(v) * scale <= magnitude for v in numbers):
        raise ModelFileError(path, f"{full}.value", f"{value!r} is beyond the sane magnitude {magnitude / scale:g} "
                                                    "(in the file's units)")
    if pair:
        if not numbers[0] < numbers[1]:
            raise ModelFileError(path, f"{full}.value", f"needs low < high, not {value!r}")
        return (float(numbers[0]) * scale, float(numbers[1]) * scale), source
    return float(value) * scale, source


_quantity = quantity  # the old private name, for existing imports


def load_vem(path=None):
    """Load a viscoelastic material law (default ``dampers/dyad606.toml``).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The data file.

    Returns
    -------
    FractionalDerivativeLaw
        The law, in SI (moduli in Pa, tau in s), temperatures in deg F.

    Raises
    ------
    ModelFileError
        Naming the file and key: unknown or missing keys, non-numeric or non-positive values, a source
        that does not begin with ``report``, ``assumed``, ``tuned`` or ``derived``.

    Examples
    --------
    >>> law = load_vem()
    >>> law.name, law.temperature_range_F
    ('DYAD 606', (70.0, 79.5))
    """
    path = Path(path) if path is not None else dampers_dir() / "dyad606.toml"
    raw = _read(path)
    _check_keys(path, "", raw, ("material", "fractional_derivative", "temperature_shift", "validity"),
                ("material", "fractional_derivative", "temperature_shift", "validity"))
    material = raw["material"]
    _check_keys(path, "material", material, ("name", "law", "units", "source", "note"), ("name", "law", "units"))
    if material["law"] != "fractional_derivative":
        raise ModelFileError(path, "material.law", f"only 'fractional_derivative' is supported, not "
                                                   f"{material['law']!r}")
    _check_keys(path, "material.units", material["units"], ("modulus",), ("modulus",))
    try:
        pa = units.factor(material["units"]["modulus"])
    except (ValueError, AttributeError) as exc:
        raise ModelFileError(path, "material.units.modulus", str(exc)) from None
    sources = []

    def read(key, name, scale=1.0, positive=True, pair=False, magnitude=MAX_MAGNITUDE):
        value, source = quantity(path, key, raw[key], name, scale, positive, pair, magnitude)
        sources.append((f"{key}.{name}", source))
        return value

    names = ("G0", "Ginf", "tau", "alpha")
    _check_keys(path, "fractional_derivative", raw["fractional_derivative"], names, names)
    g0 = read("fractional_derivative", "G0", pa, magnitude=sane("modulus"))
    g_inf = read("fractional_derivative", "Ginf", pa, magnitude=sane("modulus"))
    tau = read("fractional_derivative", "tau", magnitude=MAX_TAU_S)
    alpha = read("fractional_derivative", "alpha")
    if not g0 < g_inf:
        raise ModelFileError(path, "fractional_derivative.Ginf", "must exceed G0")
    if not alpha <= 1:
        raise ModelFileError(path, "fractional_derivative.alpha.value", f"must lie in (0, 1], not {alpha}")
    shift = raw["temperature_shift"]
    _check_keys(path, "temperature_shift", shift, ("form", "reference_F", "C_per_F"),
                ("form", "reference_F", "C_per_F"))
    if shift["form"] != "log_linear":
        raise ModelFileError(path, "temperature_shift.form", f"only 'log_linear' (log10 a_T = -C (T - T_ref)) "
                                                             f"is supported, not {shift['form']!r}")
    reference = read("temperature_shift", "reference_F", positive=False, magnitude=sane("temperature_F"))
    slope = read("temperature_shift", "C_per_F", positive=False, magnitude=MAX_SHIFT_PER_F)
    _check_keys(path, "validity", raw["validity"], ("frequency_hz", "temperature_F"),
                ("frequency_hz", "temperature_F"))
    f_range = read("validity", "frequency_hz", pair=True, magnitude=sane("frequency"))
    t_range = read("validity", "temperature_F", positive=False, pair=True, magnitude=sane("temperature_F"))
    return FractionalDerivativeLaw(g0, g_inf, tau, alpha, reference, slope, f_range, t_range,
                                   str(material["name"]), tuple(sources), str(path))
