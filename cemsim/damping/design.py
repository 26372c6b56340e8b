"""Damper design equations of the report (§4.4.4: end assemblies eqs. 4.20-4.23, damper section eqs. 4.24-4.44)
and their back-fit to its tables.

A damper strut (Fig. 4.9) is two end assemblies ``k_e`` in series with the damper section: an inner tube
``k_it`` in parallel with the damping path, which is, in series, a ring (hub) ``k_r``, a VEM wrap ``k_v``
and the clamshell/sleeve on it ``k_clv`` at each end, and the clamshell/sleeve ``k_cl`` between the wraps.
:func:`damper_properties` gives the node-to-node stiffness and loss factor of a damper type for a
viscoelastic :class:`~cemsim.damping.vem.MaterialLaw` at a frequency and temperature.

The printed equations treat every stiffness as real. Here they are evaluated twice:

* with the complex modulus ``G* = G'(1 + i eta_v)`` of the VEM, which makes ``k_v`` and everything in
  series with it complex; the damper stiffness is ``k_eqd = Re k_eqd*`` (the "modulus (real part of the
  FRF)" the unit tests of App. I measure);
* with the storage modulus ``G'`` alone, for the strain energies of eqs. 4.38-4.43: eq. 4.44,
  ``eta_d = eta_v E_sv / E_s1``, is the modal strain energy ratio of the elastic (real) network.

The two routes agree to first order in ``eta_v``: ``Im k_eqd* / Re k_eqd*`` differs from eq. 4.44 by a
relative ``O(eta_v^2)`` (tests/test_damper_design.py checks it).

:func:`fit_vem` back-fits the DYAD 606 law and a declared set of unknown geometry so that the equations
reproduce report Table 4.10 (70 deg F) and the Table 4.4 point at 79.5 deg F.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cemsim.damping.data import KIP_PER_IN, dampers_dir, load_bands
from cemsim.damping.vem import FractionalDerivativeLaw, load_vem
from cemsim.damping.vem import quantity as _quantity
from cemsim.errors import CemsimError, ModelFileError
from cemsim.io.checks import check_keys as _check_keys
from cemsim.io.checks import sane, text
from cemsim.io.files import read_toml as _read
from cemsim.structure.schema import end_assembly_stiffness
from cemsim.units import UnitSystem, factor

__all__ = [
    "DamperProperties", "DamperSprings", "DamperType", "DamperTypes", "FitTarget", "VemFit",
    "compare_with_tables", "damper_properties", "fit_vem", "load_damper_types", "spring_network",
    "wrap_shear_stiffness", "write_fit", "LOSS_FACTOR_TOLERANCE", "STIFFNESS_TOLERANCE", "TUNED_SOURCE",
    "TUNED_GEOMETRY", "TABLE_4_10_TEMPERATURE_F",
]

#: Acceptance of the back-fit: relative tolerance on damper stiffness and on damper loss factor.
STIFFNESS_TOLERANCE = 0.10
LOSS_FACTOR_TOLERANCE = 0.15

#: Provenance written into the data files for the tuned values.
TUNED_SOURCE = "tuned: back-fit to report Table 4.10/4.4 by cemsim.damping.design.fit_vem"

#: The unknown geometry the back-fit tunes, (damper type, field), with bounds in inches (areas in^2).
#: vem_length <= 1.100 in: the Phase 2 wraps are narrower than the Phase 1 ones (§4.4.6, App. J).
#: inner_tube_area <= 0.26 in^2: the full hub section (0.762 OD on the 0.499 bore).
TUNED_GEOMETRY = (
    ("phase1_longeron", "inner_tube_area", (0.005, 0.26)),
    ("phase2_longeron", "inner_tube_area", (0.005, 0.26)),
    ("phase2_longeron", "vem_length", (0.3, 1.1)),
    ("phase2_diagonal", "vem_length", (0.3, 1.1)),
)

#: Temperature of the DYAD 606 data behind report Table 4.10 (deg F, §4.4.6).
TABLE_4_10_TEMPERATURE_F = 70.0

_IN = factor("in")
_PSI = factor("lbf/in^2")
_LBF_IN = factor("lbf/in")
_FILE_UNITS = {"inner_tube_area": _IN ** 2, "vem_length": _IN}  # SI value of one file unit (in^2, in)
_GEOMETRY = ("node_length", "constant_length", "vem_length", "vem_thickness", "hub_od", "inner_bore",
             "sleeve_od", "inner_tube_area")


# ----------------------------------------------------------------------------------------------------
# Damper types
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DamperType:
    """Geometry and materials of one damper type, in SI.

    Parameters
    ----------
    name, description : str
        Type name (e.g. ``"phase2_longeron"``) and a one-line description.
    node_length : float
        Node-to-node length L (m).
    constant_length : float
        Length l_c of the damper section between the two end assemblies (m).
    vem_length : float
        Length l_v of one VEM wrap (m); there are two.
    vem_thickness : float
        VEM thickness r_vo - r_vi (m).
    hub_od : float
        Outer diameter of the hub carrying the wrap, 2 r_vi (m).
    inner_bore : float
        Bore of the inner strut and hub, 2 r_ri (m).
    sleeve_od : float
        Outer diameter of the sleeve, 2 r_clo (m).
    inner_tube_area : float
        Cross-section A_it of the inner tube's thin section (m^2).
    youngs_modulus, shear_modulus : float
        Of the aluminium parts, E and G (Pa).
    end_stiffness : float
        k_e of one end assembly (N/m), eq. 4.23.
    sources : tuple of (str, str)
        Provenance of each number, ``(key, source)``.
    path : str
        The data file, or ``""``.
    """

    name: str
    description: str
    node_length: float
    constant_length: float
    vem_length: float
    vem_thickness: float
    hub_od: float
    inner_bore: float
    sleeve_od: float
    inner_tube_area: float
    youngs_modulus: float
    shear_modulus: float
    end_stiffness: float
    sources: tuple = ()
    path: str = ""

    @property
    def vem_inner_radius(self):
        """r_vi = hub_od / 2 (m)."""
        return 0.5 * self.hub_od

    @property
    def vem_outer_radius(self):
        """r_vo = r_vi + VEM thickness (m); also the clamshell inner radius r_cli."""
        return 0.5 * self.hub_od + self.vem_thickness

    @property
    def clamshell_outer_radius(self):
        """r_clo = sleeve_od / 2 (m): shell halves, bond and sleeve as one annulus."""
        return 0.5 * self.sleeve_od

    @property
    def ring_inner_radius(self):
        """r_ri = inner_bore / 2 (m)."""
        return 0.5 * self.inner_bore

    @property
    def clamshell_length(self):
        """l_cl = l_c - 2 l_v (m), eq. 4.32."""
        return self.constant_length - 2.0 * self.vem_length

    @property
    def clamshell_area(self):
        """A_cl = pi (r_clo^2 - r_vo^2) (m^2)."""
        return np.pi * (self.clamshell_outer_radius ** 2 - self.vem_outer_radius ** 2)

    @property
    def inner_tube_length(self):
        """l_it (m): the thin section between the two hubs, taken as l_c - 2 l_v like eq. 4.32."""
        return self.constant_length - 2.0 * self.vem_length

    def with_geometry(self, **changes):
        """A copy with some geometry fields changed (SI), checked like the loader checks the file."""
        new = dataclasses.replace(self, **changes)
        _check_geometry(new, new.path or "<DamperType>", f"type.{new.name}")
        return new


def _check_geometry(t, path, key):
    for name in _GEOMETRY + ("youngs_modulus", "shear_modulus", "end_stiffness"):
        value = getattr(t, name)
        if not (np.isfinite(value) and value > 0):
            raise ModelFileError(path, f"{key}.{name}", f"must be positive, not {value!r}")
    if not t.constant_length < t.node_length:
        raise ModelFileError(path, f"{key}.constant_length", "must be shorter than node_length")
    if not t.clamshell_length > 0:
        raise ModelFileError(path, f"{key}.vem_length", "two wraps must fit in constant_length (l_c - 2 l_v > 0)")
    if not t.inner_bore < t.hub_od:
        raise ModelFileError(path, f"{key}.inner_bore", "must be smaller than hub_od")
    if not t.clamshell_outer_radius > t.vem_outer_radius:
        raise ModelFileError(path, f"{key}.sleeve_od", "must exceed hub_od + 2 vem_thickness")


@dataclass(frozen=True)
class FitTarget:
    """A damper property of the report beyond Table 4.10 that the back-fit matches (SI, deg F)."""

    damper_type: str
    f_hz: float
    temperature_F: float
    stiffness: float  # N/m
    loss_factor: float
    source: str = ""


class UnknownDamperType(CemsimError, KeyError):
    """A damper type that the damper-type file does not define (a KeyError, and a cemsim input error)."""

    __str__ = Exception.__str__


@dataclass(frozen=True)
class DamperTypes:
    """The damper types of a data file, the end-assembly stiffness and the extra back-fit targets."""

    types: tuple
    end_stiffness: float
    fit_targets: tuple = ()
    sources: tuple = ()
    path: str = ""

    @property
    def names(self):
        return tuple(t.name for t in self.types)

    def __getitem__(self, name):
        for t in self.types:
            if t.name == name:
                return t
        raise UnknownDamperType(f"{self.path or 'damper types'}: no damper type {name!r} (defined: "
                                f"{', '.join(self.names)})")

    def __iter__(self):
        return iter(self.types)

    def with_type(self, damper_type):
        """A copy with the type of the same name replaced by ``damper_type``."""
        self[damper_type.name]  # KeyError for an unknown name
        return dataclasses.replace(self, types=tuple(damper_type if t.name == damper_type.name else t
                                                     for t in self.types))


def load_damper_types(path=None):
    """Load damper types (default ``dampers/types.toml``).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The data file.

    Returns
    -------
    DamperTypes
        In SI; ``end_stiffness`` k_e (N/m) from eq. 4.23 and the ``[end_assembly]`` table.

    Raises
    ------
    ModelFileError
        Naming the file and key: unknown or missing keys, non-positive dimensions, sources that do not
        begin with ``report``, ``assumed``, ``tuned`` or ``derived``, inconsistent geometry.

    Examples
    --------
    >>> types = load_damper_types()
    >>> types.names
    ('phase1_longeron', 'phase2_longeron', 'phase2_diagonal')
    >>> round(types.end_stiffness / 175.126835, -3)  # k_e in lb/in (1 lb/in = 175.126835 N/m)
    2144000.0
    """
    path = Path(path) if path is not None else dampers_dir() / "types.toml"
    raw = _read(path)
    _check_keys(path, "", raw, ("types", "aluminium", "end_assembly", "type", "fit_target"),
                ("types", "aluminium", "end_assembly", "type"))
    head = raw["types"]
    _check_keys(path, "types", head, ("source", "units"), ("units",))
    _check_keys(path, "types.units", head["units"], ("length", "force"), ("length", "force"))
    try:
        system = UnitSystem(text(head["units"]["length"], path, "types.units.length"),
                            text(head["units"]["force"], path, "types.units.force"))
    except ModelFileError:
        raise
    except ValueError as exc:
        raise ModelFileError(path, "types.units", str(exc)) from None
    length, area = system.scale("length"), system.scale("area")
    modulus, stiffness = system.scale("modulus"), system.scale("stiffness")
    sources = []

    def read(key, table, name, scale=1.0, dimension=None):
        value, source = _quantity(path, key, table, name, scale, magnitude=sane(dimension))
        sources.append((f"{key}.{name}", source))
        return value

    names = ("youngs_modulus", "shear_modulus")
    _check_keys(path, "aluminium", raw["aluminium"], names, names)
    youngs = read("aluminium", raw["aluminium"], "youngs_modulus", modulus, "modulus")
    shear = read("aluminium", raw["aluminium"], "shear_modulus", modulus, "modulus")

    names = ("nominal_stiffness", "tube_od", "tube_id", "tube_modulus", "constant_length")
    ends = raw["end_assembly"]
    _check_keys(path, "end_assembly", ends, names, names)
    k_nominal = read("end_assembly", ends, "nominal_stiffness", stiffness, "stiffness")
    od = read("end_assembly", ends, "tube_od", length, "length")
    inner = read("end_assembly", ends, "tube_id", length, "length")
    if not inner < od:
        raise ModelFileError(path, "end_assembly.tube_id", "must be smaller than tube_od")
    k_tube = (np.pi / 4.0 * (od ** 2 - inner ** 2) * read("end_assembly", ends, "tube_modulus", modulus, "modulus")
              / read("end_assembly", ends, "constant_length", length, "length"))  # eq. 4.21
    try:
        k_e = end_assembly_stiffness(k_nominal, k_tube)  # eq. 4.23
    except ValueError:
        raise ModelFileError(path, "end_assembly", f"the assumed tube ({k_tube / _LBF_IN:.0f} lb/in) must be "
                                                   f"stiffer than the whole strut (eq. 4.23)") from None

    if not isinstance(raw["type"], dict) or not raw["type"]:
        raise ModelFileError(path, "type", "must be a table of damper types [type.NAME]")
    scales = dict.fromkeys(_GEOMETRY, length) | {"inner_tube_area": area}
    dimensions = dict.fromkeys(_GEOMETRY, "length") | {"inner_tube_area": "area"}
    types = []
    for name, table in raw["type"].items():
        key = f"type.{name}"
        _check_keys(path, key, table, ("description",) + _GEOMETRY, _GEOMETRY)
        first = len(sources)
        values = {g: read(key, table, g, scales[g], dimensions[g]) for g in _GEOMETRY}
        description = text(table.get("description", ""), path, f"{key}.description")
        t = DamperType(name, description, **values, youngs_modulus=youngs,
                       shear_modulus=shear, end_stiffness=k_e, sources=tuple(sources[first:]), path=str(path))
        _check_geometry(t, path, key)
        types.append(t)

    targets = []
    raw_targets = raw.get("fit_target", [])
    if not isinstance(raw_targets, list):
        raise ModelFileError(path, "fit_target", "must be an array of tables [[fit_target]]")
    for i, table in enumerate(raw_targets):
        key = f"fit_target[{i}]"
        names = ("type", "f_hz", "temperature_F", "stiffness", "loss_factor")
        _check_keys(path, key, table, names, names)
        if text(table["type"], path, f"{key}.type") not in raw["type"]:
            raise ModelFileError(path, f"{key}.type", f"undefined damper type {table['type']!r}")
        values = [_quantity(path, key, table, n, s, magnitude=sane(d)) for n, s, d in
                  (("f_hz", 1.0, "frequency"), ("temperature_F", 1.0, "temperature_F"),
                   ("stiffness", stiffness, "stiffness"), ("loss_factor", 1.0, "dimensionless"))]
        targets.append(FitTarget(table["type"], *(v for v, _ in values),
                                 source="; ".join(s for _, s in values)))
    return DamperTypes(tuple(types), k_e, tuple(targets), tuple(sources), str(path))


# ----------------------------------------------------------------------------------------------------
# The design equations
# ----------------------------------------------------------------------------------------------------
def wrap_shear_stiffness(shear_modulus, length, r_inner, r_outer):
    """Axial stiffness of a cylinder in shear between its inner and outer surfaces (eqs. 4.29-4.31).

    ``k = 2 pi G l / ln(r_o / r_i)``: a uniform shear force over each radius (eq. 4.25) integrated
    through the thickness (eq. 4.27).

    Parameters
    ----------
    shear_modulus : float or complex or array_like
        G (Pa); complex for a viscoelastic material.
    length : float
        Axial length of the cylinder (m).
    r_inner, r_outer : float
        Radii (m).

    Returns
    -------
    float or complex or numpy.ndarray
        Stiffness (N/m), of the type of ``shear_modulus``.

    Examples
    --------
    >>> round(float(wrap_shear_stiffness(1.0, 1.0, 1.0, np.e)) / (2 * np.pi), 12)
    1.0
    """
    return 2.0 * np.pi * np.asarray(shear_modulus) * length / np.log(r_outer / r_inner)


@dataclass(frozen=True)
class DamperSprings:
    """The springs of Fig. 4.9 (N/m): complex where they depend on a complex VEM modulus.

    ``vem`` k_v (4.29), ``clamshell_on_vem`` k_clv (4.30), ``ring`` k_r (4.31), ``clamshell`` k_cl (4.33),
    ``damping_path`` k_dd (4.34), ``inner_tube`` k_it (4.35), ``section`` k_ddit (4.36), ``end`` k_e and
    ``strut`` k_eqd (4.37).
    """

    vem: np.ndarray
    clamshell_on_vem: float
    ring: float
    clamshell: float
    damping_path: np.ndarray
    inner_tube: float
    section: np.ndarray
    end: float
    strut: np.ndarray


def spring_network(damper_type, shear_modulus):
    """Evaluate eqs. 4.29-4.37 for a VEM shear modulus (Pa; real, complex or an array of either).

    Examples
    --------
    >>> t = load_damper_types()["phase1_longeron"]
    >>> s = spring_network(t, 1.0e7)
    >>> bool(np.isclose(1 / s.strut, 2 / s.end + 1 / (s.damping_path + s.inner_tube)))
    True
    """
    t = damper_type
    r_vi, r_vo, r_clo, r_ri = t.vem_inner_radius, t.vem_outer_radius, t.clamshell_outer_radius, t.ring_inner_radius
    k_v = wrap_shear_stiffness(shear_modulus, t.vem_length, r_vi, r_vo)  # eq. 4.29
    k_clv = wrap_shear_stiffness(t.shear_modulus, t.vem_length, r_vo, r_clo)  # eq. 4.30
    k_r = wrap_shear_stiffness(t.shear_modulus, t.vem_length, r_ri, r_vi)  # eq. 4.31
    k_cl = t.clamshell_area * t.youngs_modulus / t.clamshell_length  # eqs. 4.32, 4.33
    k_dd = 1.0 / (2.0 * (1.0 / k_clv + 1.0 / k_v + 1.0 / k_r) + 1.0 / k_cl)  # eq. 4.34
    k_it = t.inner_tube_area * t.youngs_modulus / t.inner_tube_length  # eq. 4.35
    k_ddit = k_dd + k_it  # eq. 4.36
    k_eqd = 1.0 / (2.0 / t.end_stiffness + 1.0 / k_ddit)  # eq. 4.37
    return DamperSprings(k_v, float(k_clv), float(k_r), float(k_cl), k_dd, float(k_it), k_ddit,
                         float(t.end_stiffness), k_eqd)


def _vem_energy_fraction(springs):
    """E_sv / E_s1 of eqs. 4.38-4.43 for a unit axial force on a real spring network."""
    e_s1 = 0.5 / springs.strut  # eqs. 4.38-4.40
    delta_ddit = 1.0 / (springs.damping_path + springs.inner_tube)  # eq. 4.41
    f_dd = springs.damping_path * delta_ddit  # eq. 4.42
    e_sv = f_dd ** 2 / springs.vem  # eq. 4.43 (both wraps)
    return e_sv / e_s1


@dataclass(frozen=True)
class DamperProperties:
    """Damper strut properties at given frequencies and temperatures.

    ``stiffness`` (N/m) is ``Re k_eqd*`` (eq. 4.37 with the complex VEM modulus), ``loss_factor`` is
    eq. 4.44 on the storage-modulus network, ``complex_stiffness`` the complex ``k_eqd*`` (N/m),
    ``vem_loss_factor`` eta_v and ``vem_energy_fraction`` E_sv / E_s1. Unpacks as
    ``stiffness, loss_factor = damper_properties(...)``.
    """

    damper_type: str
    f_hz: np.ndarray
    temperature_F: np.ndarray
    stiffness: np.ndarray
    loss_factor: np.ndarray
    complex_stiffness: np.ndarray
    vem_loss_factor: np.ndarray
    vem_energy_fraction: np.ndarray

    def __iter__(self):
        return iter((self.stiffness, self.loss_factor))


def damper_properties(damper_type, law, f_hz, temperature_F):
    """Node-to-node stiffness and loss factor of a damper strut (end assemblies eqs. 4.20-4.23, damper section
    eqs. 4.24-4.44).

    Parameters
    ----------
    damper_type : DamperType or str
        The damper, or the name of a type in ``dampers/types.toml``.
    law : MaterialLaw or None
        The VEM law ``(f_hz, temperature_F) -> G*`` (Pa); None loads DYAD 606 (``dampers/dyad606.toml``).
    f_hz : float or array_like
        Frequency (Hz).
    temperature_F : float or array_like
        Temperature (deg F), broadcast against ``f_hz``.

    Returns
    -------
    DamperProperties
        ``stiffness`` k_eqd (N/m) and ``loss_factor`` eta_d, arrays of the broadcast shape; unpacks as
        ``(k_eqd, eta_d)``.

    Raises
    ------
    OutOfRangeError
        From the law, when a frequency or temperature is outside its validity range.

    Examples
    --------
    >>> k, eta = damper_properties("phase1_longeron", None, 7.8, 70.0)
    >>> 0.9 < float(k) / 175.126835 / 212320.0 < 1.1, 0.85 < float(eta) / 0.224 < 1.15  # Table 4.4
    (True, True)
    """
    if isinstance(damper_type, str):
        damper_type = load_damper_types()[damper_type]
    if law is None:
        law = load_vem()
    f_hz, temperature_F = np.broadcast_arrays(np.asarray(f_hz, dtype=float), np.asarray(temperature_F, dtype=float))
    g = np.asarray(law(f_hz, temperature_F), dtype=complex)
    complex_springs = spring_network(damper_type, g)
    eta_v = g.imag / g.real
    fraction = _vem_energy_fraction(spring_network(damper_type, g.real))
    return DamperProperties(damper_type.name, f_hz, temperature_F, complex_springs.strut.real, eta_v * fraction,
                            complex_springs.strut, eta_v, fraction)  # eq. 4.44


# ----------------------------------------------------------------------------------------------------
# Comparison with the report's tables
# ----------------------------------------------------------------------------------------------------
def compare_with_tables(temperature_F=70.0, law=None, types=None, bands=None):
    """Design-equation properties at each band reference frequency beside Tables 4.10 and 4.12.

    Parameters
    ----------
    temperature_F : float
        Temperature of the design equations (deg F); the tables are at 70 (4.10) and 75 (4.12) deg F.
    law, types, bands : optional
        VEM law, :class:`DamperTypes` and :class:`~cemsim.damping.data.BandTable` (default: shipped files).

    Returns
    -------
    dict
        damper type -> list of rows ``{band, ref_hz, lo_hz, hi_hz, design, predicted, measured}``, each
        property a ``(stiffness N/m, loss factor)`` pair (``None`` where the table has no entry).
    """
    law = load_vem() if law is None else law
    types = load_damper_types() if types is None else types
    bands = load_bands() if bands is None else bands
    ref = np.array([b.ref_hz for b in bands.bands])
    out = {}
    for t in types:
        k, eta = damper_properties(t, law, ref, temperature_F)
        out[t.name] = [{"band": b.number, "ref_hz": b.ref_hz, "lo_hz": b.lo_hz, "hi_hz": b.hi_hz,
                        "design": (float(k[i]), float(eta[i])),
                        "predicted": b.properties.get("predicted", {}).get(t.name),
                        "measured": b.properties.get("measured", {}).get(t.name)}
                       for i, b in enumerate(bands.bands)]
    return out


# ----------------------------------------------------------------------------------------------------
# The back-fit
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VemFit:
    """Result of :func:`fit_vem`.

    ``law`` and ``types`` carry the fitted values; ``parameters`` lists ``(name, value, unit)`` in the
    data files' units; ``rows`` every matched point ``(type, f_hz, temperature_F, k design N/m, k target,
    eta design, eta target, source)``; ``max_stiffness_error`` and ``max_loss_factor_error`` the largest
    relative deviations; ``cost`` half the sum of squared tolerance-scaled log residuals.
    """

    law: FractionalDerivativeLaw
    types: DamperTypes
    parameters: tuple
    rows: tuple
    max_stiffness_error: float
    max_loss_factor_error: float
    cost: float
    evaluations: int
    success: bool
    message: str
    seconds: float

    @property
    def within_tolerance(self):
        return (self.max_stiffness_error <= STIFFNESS_TOLERANCE
                and self.max_loss_factor_error <= LOSS_FACTOR_TOLERANCE)

    def summary(self):
        lines = [f"fit_vem: cost {self.cost:.4g}, {self.evaluations} evaluations, {self.seconds:.2f} s; "
                 f"max |dk/k| {100 * self.max_stiffness_error:.1f} % (tolerance {100 * STIFFNESS_TOLERANCE:.0f} %), "
                 f"max |deta/eta| {100 * self.max_loss_factor_error:.1f} % "
                 f"(tolerance {100 * LOSS_FACTOR_TOLERANCE:.0f} %)"]
        lines += [f"  {name:<36} {value:12.6g} {unit}" for name, value, unit in self.parameters]
        lines.append(f"  {'type':<16} {'Hz':>5} {'F':>5} {'k (kip/in)':>10} {'target':>8} {'ratio':>6} "
                     f"{'eta':>6} {'target':>6} {'ratio':>6}  source")
        for name, f, temp, k, k_ref, eta, eta_ref, source in self.rows:
            lines.append(f"  {name:<16} {f:5.1f} {temp:5.1f} {k / KIP_PER_IN:10.1f} {k_ref / KIP_PER_IN:8.1f} "
                         f"{k / k_ref:6.3f} {eta:6.3f} {eta_ref:6.3f} {eta / eta_ref:6.3f}  {source}")
        return "\n".join(lines)


def _fit_points(types, bands):
    points = []
    for t in types:
        for b in bands.bands:
            ref = b.properties.get("predicted", {}).get(t.name)
            if ref is not None:
                points.append((t.name, b.ref_hz, TABLE_4_10_TEMPERATURE_F, ref[0], ref[1],
                               f"Table 4.10 band {b.number}"))
    for target in types.fit_targets:
        points.append((target.damper_type, target.f_hz, target.temperature_F, target.stiffness,
                       target.loss_factor, "Table 4.4"))
    return points


def _unpack(x, law, types):
    g0, ratio, tau = np.exp(x[:3])
    law = law.with_parameters(g0=g0, g_inf=g0 * ratio, tau=tau, alpha=x[3], shift_slope=x[4])
    for (name, field, _), value in zip(TUNED_GEOMETRY, np.exp(x[5:])):
        types = types.with_type(dataclasses.replace(types[name], **{field: value}))
    return law, types


def fit_vem(law=None, types=None, bands=None, write=False):
    """Back-fit the VEM law and the declared unknown geometry to report Tables 4.10 and 4.4.

    The unknowns are the four fractional-derivative parameters (G0, Ginf, tau, alpha), the temperature
    shift slope C and the geometry of :data:`TUNED_GEOMETRY` (the Phase 1 and Phase 2 longeron inner-tube
    areas, the Phase 2 wrap lengths); everything else is held at its file value. The residuals are
    ``ln(design / report)`` scaled by :data:`STIFFNESS_TOLERANCE` and :data:`LOSS_FACTOR_TOLERANCE`, for
    every damper type at the six band reference frequencies of Table 4.10 (70 deg F, the temperature of
    the DYAD 606 data behind it, §4.4.6) and for the ``[[fit_target]]`` points of the types file (Table
    4.4: the Phase 1 longeron at 7.8 Hz and 79.5 deg F, which fixes the temperature shift). Solved by
    :func:`scipy.optimize.least_squares` (trust region, bounded) from the values given.

    Parameters
    ----------
    law : FractionalDerivativeLaw, optional
        Starting law (default ``dampers/dyad606.toml``).
    types : DamperTypes, optional
        Starting damper types (default ``dampers/types.toml``).
    bands : BandTable, optional
        The band table with the Table 4.10 ``predicted`` properties (default ``dampers/bands_phase2.toml``).
    write : bool
        Write the fitted values, with provenance :data:`TUNED_SOURCE`, into the files ``law`` and
        ``types`` were loaded from.

    Returns
    -------
    VemFit
    """
    from scipy.optimize import least_squares

    start_time = time.perf_counter()
    law = load_vem() if law is None else law
    types = load_damper_types() if types is None else types
    bands = load_bands() if bands is None else bands
    points = _fit_points(types, bands)
    scale = np.array([1.0 / STIFFNESS_TOLERANCE, 1.0 / LOSS_FACTOR_TOLERANCE])

    def evaluate(x):
        fit_law, fit_types = _unpack(x, law, types)
        out = []
        for name, f, temp, *_ in points:
            k, eta = damper_properties(fit_types[name], fit_law, f, temp)
            out.append((float(k), float(eta)))
        return np.array(out)

    targets = np.array([(p[3], p[4]) for p in points])

    def residuals(x):
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.log(evaluate(x) / targets) * scale
        return np.where(np.isfinite(r), r, 1e3).ravel()

    x0 = np.concatenate([np.log([law.g0, law.g_inf / law.g0, law.tau]), [law.alpha, law.shift_slope],
                         np.log([getattr(types[n], f) for n, f, _ in TUNED_GEOMETRY])])
    lower = np.concatenate([np.log([1.0 * _PSI, 1.0 + 1e-6, 1e-7]), [0.05, 0.0],
                            [np.log(b[0] * _FILE_UNITS[f]) for _, f, b in TUNED_GEOMETRY]])
    upper = np.concatenate([np.log([1e5 * _PSI, 1e5, 10.0]), [1.0, 0.5],
                            [np.log(b[1] * _FILE_UNITS[f]) for _, f, b in TUNED_GEOMETRY]])
    x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)
    solution = least_squares(residuals, x0, bounds=(lower, upper), x_scale="jac")
    if not np.all(np.isfinite(solution.fun)) or np.max(np.abs(solution.fun)) >= 1e3:
        raise CemsimError(f"fit_vem: no valid design (the law left its range or a spring went negative): "
                          f"{solution.message}")
    fit_law, fit_types = _unpack(solution.x, law, types)
    values = evaluate(solution.x)
    rows = tuple((p[0], p[1], p[2], float(v[0]), p[3], float(v[1]), p[4], p[5]) for p, v in zip(points, values))
    relative = np.abs(values / targets - 1.0)
    parameters = (("fractional_derivative.G0", float(fit_law.g0 / _PSI), "psi"),
                  ("fractional_derivative.Ginf", float(fit_law.g_inf / _PSI), "psi"),
                  ("fractional_derivative.tau", float(fit_law.tau), "s"),
                  ("fractional_derivative.alpha", float(fit_law.alpha), "-"),
                  ("temperature_shift.C_per_F", float(fit_law.shift_slope), "1/deg F"))
    parameters += tuple((f"type.{n}.{f}", float(getattr(fit_types[n], f) / _FILE_UNITS[f]),
                         "in^2" if f == "inner_tube_area" else "in") for n, f, _ in TUNED_GEOMETRY)
    result = VemFit(fit_law, fit_types, parameters, rows, float(relative[:, 0].max()), float(relative[:, 1].max()),
                    float(solution.cost), int(solution.nfev), bool(solution.success), str(solution.message),
                    time.perf_counter() - start_time)
    if write:
        write_fit(result)
    return result


def _write_values(path, values):
    """Replace ``key = { value = ..., source = "..." }`` lines of TOML tables: {(table, key): value}."""
    from cemsim.io.atomic import write_text
    from cemsim.io.files import MAX_TOML_BYTES, read_text

    path = Path(path)
    text = read_text(path, MAX_TOML_BYTES, "damper data file")
    for (table, key), value in values.items():
        block = re.search(rf"^\[{re.escape(table)}\][ \t]*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
        if block is None:
            raise ModelFileError(path, table, "table not found for writing")
        body, count = re.subn(rf"^{re.escape(key)}[ \t]*=[ \t]*\{{.*\}}[ \t]*$",
                              f'{key} = {{ value = {value:.6g}, source = "{TUNED_SOURCE}" }}', block.group(1),
                              count=1, flags=re.M)
        if count != 1:
            raise ModelFileError(path, f"{table}.{key}", "line 'key = { value = ..., source = ... }' not found")
        text = text[:block.start(1)] + body + text[block.end(1):]
    write_text(path, text)  # atomic: an interrupted fit leaves the data file as it was


def write_fit(fit, vem_path=None, types_path=None):
    """Write the tuned values of a :class:`VemFit` into the data files (default: where they were loaded).

    Only the lines of the tuned quantities change; their source becomes :data:`TUNED_SOURCE`.
    """
    vem_path = vem_path or fit.law.path
    types_path = types_path or fit.types.path
    if not vem_path or not types_path:
        raise CemsimError("write_fit: the law and the types need data files to write into")
    _write_values(vem_path, {("fractional_derivative", "G0"): fit.law.g0 / _PSI,
                             ("fractional_derivative", "Ginf"): fit.law.g_inf / _PSI,
                             ("fractional_derivative", "tau"): fit.law.tau,
                             ("fractional_derivative", "alpha"): fit.law.alpha,
                             ("temperature_shift", "C_per_F"): fit.law.shift_slope})
    _write_values(types_path, {(f"type.{n}", f): getattr(fit.types[n], f) / _FILE_UNITS[f]
                               for n, f, _ in TUNED_GEOMETRY})
