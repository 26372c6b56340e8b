"""Model files: the typed schema of ``models/*.toml`` and its strict loader.

A model file describes a truss structure in the units it declares; :func:`load_model` checks every key,
converts every number to SI and expands the generators (square trusses of cubic bays, cable chains) into
plain nodes and members. Unknown keys, missing keys, non-physical values, unknown node names and
duplicate ids are errors (:class:`~cemsim.errors.ModelFileError`) that name the file and the key.

Numbers may be given three ways, and every form is converted with the unit of the place it stands in:

- a bare number: ``mass = 0.25``;
- a reference to a declared physical parameter: ``mass = "$node_mass"``;
- a number with its provenance: ``mass = {value = 0.25, source = "report Table 4.6"}``.

Declared parameters live in ``[parameters.NAME]`` tables with ``value``, ``source`` (``report ...``,
``assumed: ...`` or ``tuned ...``) and optional ``bounds`` for calibration; :mod:`cemsim.calibrate` writes
tuned values back into them.

The file format is documented in ``models/README.md``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cemsim.errors import ModelFileError
from cemsim.io.checks import sane
from cemsim.io.files import check_regular, data_dir, read_toml
from cemsim.units import UnitSystem

__all__ = [
    "CableDef", "GroundSpringDef", "MemberDef", "ModelDefinition", "ParameterDef", "PayloadDef",
    "StationDef", "load_model", "model_from_dict", "resolve_model_path", "list_models",
]

_POSITION_TOLERANCE = 1e-6  # m, nodes closer than this are merged by the truss generator
#: Most nodes and members of a model (the CEM has 460 nodes and 1473 members; exudyn builds 20,000 nodes in about
#: 15 s): a generator asked for more (a truss of 10^6 bays, a cable of 10^9 elements) is refused when it reaches it.
MAX_NODES = 20_000
MAX_MEMBERS = 100_000
#: Most elements of one suspension cable, and cells across a truss section.
MAX_CABLE_ELEMENTS = 1000
MAX_CELLS = 50
MEMBER_KINDS = ("longeron", "batten", "batten_diagonal", "updown_diagonal", "side_diagonal")


# ----------------------------------------------------------------------------------------------------
# Definitions (all SI)
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParameterDef:
    """A declared physical parameter of a model file (value in the file's units)."""

    name: str
    value: float
    source: str
    bounds: tuple[float, float] | None = None
    description: str = ""
    #: what the model uses it as (``"mass"``, ``"length"``, ``"stiffness"``, ``"dimensionless"``, ...; None
    #: when unused or used where no dimension is declared), and its unit in the file's system
    dimension: str | None = None
    unit: str = ""


@dataclass(frozen=True)
class MemberDef:
    """An axial two-node member (strut, cable element, device spring) in SI.

    ``stiffness`` is the node-to-node axial stiffness (N/m), ``mass`` the member mass (kg, lumped half to
    each end node). ``prestress`` is ``"none"`` for members stress-free in the nominal geometry, or
    ``"cable"`` for members pretensioned to carry the structure's weight.
    """

    id: int
    group: str
    bay: int | None
    kind: str
    member_class: str
    nodes: tuple[str, str]
    stiffness: float
    mass: float
    component: str
    prestress: str = "none"


@dataclass(frozen=True)
class PayloadDef:
    """A rigid payload body (6 DOF), attached to truss nodes with stiff penalty springs."""

    name: str
    group: str
    mass: float
    inertia: np.ndarray  # 3x3 about the centre of mass, global axes (kg m^2)
    cg: np.ndarray  # centre of mass (m)
    attach: tuple[str, ...]
    attach_stiffness: float  # N/m per axis of each attachment spring


@dataclass(frozen=True)
class CableDef:
    """A suspension cable: a chain of axial elements from a truss node up to a suspension device."""

    name: str
    group: str
    first_id: int
    node: str
    length: float
    elements: int
    stiffness: float  # axial stiffness of the whole cable, N/m
    mass: float  # kg
    device_id: int
    device_group: str
    device_stiffness: float  # vertical, N/m
    device_lateral_stiffness: float  # N/m
    device_mass: float  # kg


@dataclass(frozen=True)
class GroundSpringDef:
    """A spring from a node to the ground with per-axis stiffness (global axes)."""

    id: int
    group: str
    node: str
    stiffness: np.ndarray  # N/m, x y z


@dataclass(frozen=True)
class StationDef:
    """A thruster or accelerometer station at a node, acting/measuring along ``direction``."""

    index: int
    node: str
    direction: np.ndarray
    mount_angle_deg: float = 0.0  # alpha of eq. 2.4: the axis' angle from the horizontal plane (deg)
    name: str = ""
    #: a station at the centroid of several nodes (e.g. the centre of a rigid plate, the centroid of its attach
    #: nodes): its force is shared equally among them and its motion is their average; ``node`` is the first
    #: of them (its payload gives the rotation of the gravity term). Empty: the station is at ``node``.
    nodes: tuple[str, ...] = ()

    @property
    def points(self):
        """((node, weight), ...): where the station acts and senses, weights summing to 1."""
        names = self.nodes or (self.node,)
        return tuple((n, 1.0 / len(names)) for n in names)


@dataclass(frozen=True)
class ModelDefinition:
    """A loaded model file, in SI: plain nodes, members and bodies ready for assembly."""

    name: str
    description: str
    source_path: str
    units: UnitSystem
    gravity: float  # m/s^2 along -z
    node_names: tuple[str, ...]
    node_xyz: np.ndarray  # (n, 3) nominal coordinates, m
    node_mass: np.ndarray  # (n,) lumped masses, kg (without member masses)
    node_component: tuple[str, ...]
    members: tuple[MemberDef, ...]
    payloads: tuple[PayloadDef, ...]
    cables: tuple[CableDef, ...]
    ground_springs: tuple[GroundSpringDef, ...]
    thrusters: tuple[StationDef, ...]
    accelerometers: tuple[StationDef, ...]
    parameters: dict = field(default_factory=dict)  # name -> ParameterDef
    provenance: dict = field(default_factory=dict)  # key path -> source (for literal numbers)
    aliases: dict = field(default_factory=dict)  # merged node name -> canonical name
    extras: dict = field(default_factory=dict)  # free-form data of later stages (e.g. report references)

    def node_index(self, name):
        """Index of a node by name (aliases of merged nodes are accepted)."""
        name = self.aliases.get(name, name)
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no node named {name!r} in model {self.name!r}") from None

    @property
    def _index(self):
        cached = self.__dict__.get("_index_cache")
        if cached is None:
            cached = {n: i for i, n in enumerate(self.node_names)}
            object.__setattr__(self, "_index_cache", cached)
        return cached

    def with_parameters(self, **values):
        """A copy of this model re-loaded with parameter values changed (in the file's units)."""
        raw = self.extras["raw"]
        params = dict(raw.get("parameters", {}))
        for key, value in values.items():
            if key not in params:
                raise KeyError(f"model {self.name!r} declares no parameter {key!r}")
            entry = dict(params[key])
            entry["value"] = float(value)
            params[key] = entry
        new_raw = dict(raw)
        new_raw["parameters"] = params
        return model_from_dict(new_raw, self.source_path)


# ----------------------------------------------------------------------------------------------------
# Strict table reading
# ----------------------------------------------------------------------------------------------------
class _Reader:
    """Reads one TOML table, remembering the keys used so that unknown keys can be reported."""

    def __init__(self, ctx, table, path):
        self.ctx, self.table, self.path = ctx, table, path
        if not isinstance(table, dict):
            self.fail(None, f"must be a table, not {type(table).__name__}")
        self.used = set()

    def key(self, name):
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name, reason):
        raise ModelFileError(self.ctx.file, self.key(name) if name else self.path, reason)

    def has(self, name):
        return name in self.table

    def raw(self, name, default=...):
        self.used.add(name)
        if name not in self.table:
            if default is ...:
                self.fail(name, "missing required key")
            return default
        return self.table[name]

    def str(self, name, default=...):
        value = self.raw(name, default)
        if value is not default and not isinstance(value, str):
            self.fail(name, f"must be a string, not {value!r}")
        return value

    def int(self, name, default=..., minimum=None, maximum=None):
        value = self.raw(name, default)
        if value is default:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(name, f"must be an integer, not {value!r}")
        if minimum is not None and value < minimum:
            self.fail(name, f"must be >= {minimum}, not {value}")
        if maximum is not None and value > maximum:
            self.fail(name, f"must be <= {maximum}, not {value}")
        return value

    def number(self, name, dimension, default=..., positive=False, nonnegative=False):
        """A number (bare, ``$param`` or ``{value, source}``) converted to SI."""
        value = self.raw(name, default)
        if value is default:
            return value
        x = self.ctx.number(value, self.key(name), dimension)
        if positive and not x > 0:
            self.fail(name, f"must be positive, not {x:g}")
        if nonnegative and not x >= 0:
            self.fail(name, f"must be non-negative, not {x:g}")
        return self.ctx.sane(x * self.ctx.units.scale(dimension), self.key(name), dimension)

    def vector(self, name, dimension="length", default=..., size=3, unit=False):
        value = self.raw(name, default)
        if value is default:
            return value
        if not isinstance(value, list) or len(value) != size:
            self.fail(name, f"must be a list of {size} numbers, not {value!r}")
        vec = np.array([self.ctx.number(v, f"{self.key(name)}[{i}]", None if unit else dimension)  # a direction
                        for i, v in enumerate(value)], float)  # is a ratio of any one dimension: not recorded
        if unit:
            vec = vec / np.max(np.abs(vec)) if np.any(vec) else vec  # no overflow in the norm of 1e308 entries
            norm = np.linalg.norm(vec)
            if norm == 0:
                self.fail(name, "direction must not be the zero vector")
            return vec / norm
        return np.array([self.ctx.sane(v, f"{self.key(name)}[{i}]", dimension)
                         for i, v in enumerate(vec * self.ctx.units.scale(dimension))])

    def sub(self, name, default=...):
        value = self.raw(name, default)
        if value is default:
            return value
        return _Reader(self.ctx, value, self.key(name))

    def subs(self, name):
        """The array of tables ``name`` (may be absent)."""
        value = self.raw(name, [])
        if not isinstance(value, list):
            self.fail(name, "must be an array of tables ([[...]])")
        return [_Reader(self.ctx, v, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]

    def done(self):
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            self.fail(unknown[0], f"unknown key (allowed here: {', '.join(sorted(self.used))})")


class _Context:
    def __init__(self, file):
        self.file = file
        self.units = UnitSystem()
        self.parameters = {}
        self.provenance = {}
        self.dimensions = {}  # parameter name -> (dimension, first key that used it)

    def number(self, value, key, dimension=None):
        if isinstance(value, bool):
            raise ModelFileError(self.file, key, f"must be a number, not {value!r}")
        if isinstance(value, (int, float)):
            x = float(value)
        elif isinstance(value, str):
            if not value.startswith("$"):
                raise ModelFileError(self.file, key, f"must be a number or a '$parameter' reference, "
                                                     f"not {value!r}")
            pname = value[1:]
            if pname not in self.parameters:
                known = ", ".join(sorted(self.parameters)) or "none declared"
                raise ModelFileError(self.file, key, f"unknown parameter {value!r} (declared: {known})")
            x = self.parameters[pname].value
            self.provenance[key] = f"parameter {pname}: {self.parameters[pname].source}"
            if dimension is not None:
                used = self.dimensions.setdefault(pname, (dimension, key))
                if used[0] != dimension:
                    raise ModelFileError(self.file, key, f"parameter {value!r} is used with dimension {dimension!r} "
                                                         f"here and {used[0]!r} at {used[1]}: one parameter, one "
                                                         "dimension")
        elif isinstance(value, dict):
            unknown = set(value) - {"value", "source"}
            if unknown or "value" not in value or "source" not in value:
                raise ModelFileError(self.file, key, "a number with provenance is {value = ..., source = "
                                                     "\"...\"} and nothing else")
            x = self.number(value["value"], key, dimension)
            self.provenance[key] = str(value["source"])
        else:
            raise ModelFileError(self.file, key, f"must be a number, not {value!r}")
        if not np.isfinite(x):
            raise ModelFileError(self.file, key, f"must be finite, not {x}")
        return x

    def sane(self, x_si, key, dimension):
        """``x_si`` unless its magnitude exceeds the sane bound of its dimension (:data:`cemsim.io.checks.SANE_SI`)."""
        limit = sane(dimension)
        if not abs(x_si) <= limit:
            raise ModelFileError(self.file, key, f"{x_si:g} (SI) is beyond the sane magnitude of a {dimension} "
                                                 f"({limit:g} SI)")
        return float(x_si)


# ----------------------------------------------------------------------------------------------------
# Public loaders
# ----------------------------------------------------------------------------------------------------
_data_dir = data_dir  # the old private name, for existing imports: use cemsim.io.data_dir


def models_dir():
    """The folder holding the shipped model files."""
    return _data_dir("models")


def list_models():
    """Names of the model files shipped in ``models/``."""
    return sorted(p.stem for p in models_dir().glob("*.toml"))


DEFAULT_MODEL = "cem_phase2"


def resolve_model_path(name_or_path=None):
    """Path of a model given by file path or by name (searched in ``models/``); None gives the default."""
    if name_or_path is None:
        name_or_path = DEFAULT_MODEL
    candidate = Path(name_or_path)
    from cemsim.structure.nastran import BDF_SUFFIXES  # NASTRAN decks are model files too

    if candidate.suffix == ".toml" or candidate.suffix.lower() in BDF_SUFFIXES or os.path.lexists(candidate):
        check_regular(candidate, what="model file")  # missing, a folder, a FIFO or a device: named
        return candidate
    path = models_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        raise ModelFileError(name_or_path, None, f"no model file of that name (shipped models: "
                                                 f"{', '.join(list_models()) or 'none'})")
    return path


def load_model(name_or_path=None):
    """Load a model file (a path, or a name looked up in ``models/``) into a :class:`ModelDefinition`.

    A path ending in ``.bdf``, ``.dat``, ``.nas``, ``.blk`` or ``.bulk`` is read as NASTRAN bulk data
    (:func:`cemsim.structure.nastran.read_bdf`).

    Raises
    ------
    ModelFileError
        For a missing file, invalid TOML, unknown or missing keys, non-physical values, or references
        to unknown nodes; the message names the file and the key.
    """
    path = resolve_model_path(name_or_path)
    from cemsim.structure.nastran import BDF_SUFFIXES, read_bdf

    if path.suffix.lower() in BDF_SUFFIXES:  # NASTRAN bulk data (cemsim.structure.nastran)
        return read_bdf(path)
    return model_from_dict(read_toml(path), str(path))


def model_from_dict(raw, file="<dict>"):
    """Build a :class:`ModelDefinition` from a parsed model-file dictionary (see :func:`load_model`)."""
    ctx = _Context(file)
    top = _Reader(ctx, raw, "")
    model = top.sub("model")
    name = model.str("name")
    description = model.str("description", "")
    units_r = model.sub("units", None)
    if units_r is not None:
        try:
            ctx.units = UnitSystem(units_r.str("length", "m"), units_r.str("force", "N"),
                                   units_r.str("mass", "kg"))
        except ModelFileError:
            raise
        except ValueError as exc:
            units_r.fail(None, str(exc))
        units_r.done()

    for table_name in ("parameters", "member_class"):
        if not isinstance(raw.get(table_name, {}), dict):
            raise ModelFileError(file, table_name, "must be a table of tables ([{0}.NAME])".format(table_name))
    for pname, ptable in raw.get("parameters", {}).items():
        pr = _Reader(ctx, ptable, f"parameters.{pname}")
        value = pr.raw("value")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            pr.fail("value", f"must be a number, not {value!r}")
        source = pr.str("source")
        if not re.match(r"^(report|assumed|tuned|derived)\b", source):
            pr.fail("source", "must start with 'report', 'assumed', 'tuned' or 'derived' (the provenance)")
        bounds = pr.raw("bounds", None)
        if bounds is not None:
            if (not isinstance(bounds, list) or len(bounds) != 2
                    or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)
                    or not bounds[0] < bounds[1]):
                pr.fail("bounds", f"must be [low, high] with low < high, not {bounds!r}")
            bounds = (float(bounds[0]), float(bounds[1]))
            if not bounds[0] <= value <= bounds[1]:
                pr.fail("value", f"{value} lies outside its bounds [{bounds[0]:g}, {bounds[1]:g}]")
        ctx.parameters[pname] = ParameterDef(pname, float(value), source, bounds, pr.str("description", ""))
        pr.done()
    top.raw("parameters", None)

    gravity = model.number("gravity", "acceleration", 0.0, nonnegative=True)
    extras = {"raw": raw}
    ref = model.raw("reference", None)
    if ref is not None:
        extras["reference"] = ref
    model.done()

    builder = _Builder(ctx)
    classes = {}
    for cname, ctable in raw.get("member_class", {}).items():
        classes[cname] = _read_member_class(_Reader(ctx, ctable, f"member_class.{cname}"))
    top.raw("member_class", None)
    builder.classes = classes

    for node in top.subs("node"):
        builder.add_node(node, node.str("name"), node.vector("xyz"), node.number("mass", "mass", 0.0,
                         nonnegative=True), node.str("component", "structure"))
        node.done()
    for truss in top.subs("truss"):
        builder.add_truss(truss)
    for member in top.subs("member"):
        builder.add_member_table(member)
    for lumped in top.subs("lumped_mass"):
        idx = builder.node(lumped, "node")
        builder.node_mass[idx] += lumped.number("mass", "mass", positive=True)
        lumped.str("name", "")
        lumped.str("group", "")
        lumped.done()
    payloads = [builder.payload(p) for p in top.subs("payload")]
    cables = [builder.cable(c) for c in top.subs("cable")]
    springs = []
    for s in top.subs("ground_spring"):
        idx = builder.node(s, "node")
        stiff = s.vector("stiffness", "stiffness")
        if np.any(stiff < 0) or not np.any(stiff > 0):
            s.fail("stiffness", "must be non-negative with at least one positive component")
        springs.append(GroundSpringDef(s.int("id", minimum=1), s.str("group", "Ground Springs"),
                                       builder.names[idx], stiff))
        builder.claim_id(s, springs[-1].id)
        s.done()
    thrusters = [builder.station(t) for t in top.subs("thruster")]
    accels = [builder.station(a, accelerometer=True) for a in top.subs("accelerometer")]
    for kind, stations in (("thruster", thrusters), ("accelerometer", accels)):
        seen = set()
        for i, st in enumerate(stations):
            if st.index in seen:
                raise ModelFileError(file, f"{kind}[{i}].index", f"duplicate {kind} index {st.index}")
            seen.add(st.index)
        stations.sort(key=lambda st: st.index)  # numbered stations: file order does not matter
    extra_tables = top.raw("extras", None)
    if extra_tables is not None:
        if not isinstance(extra_tables, dict):
            top.fail("extras", "must be a table")
        extras.update(extra_tables)
    top.done()

    if not builder.names:
        raise ModelFileError(file, None, "the model has no nodes")
    from cemsim.structure.extras import check_extras

    check_extras(ctx, extras, {m.group for m in builder.members}, {p.name: p.attach for p in payloads})
    return ModelDefinition(
        name=name, description=description, source_path=str(file), units=ctx.units, gravity=gravity,
        node_names=tuple(builder.names), node_xyz=np.array(builder.xyz, float).reshape(-1, 3),
        node_mass=np.array(builder.node_mass, float), node_component=tuple(builder.component),
        members=tuple(builder.members), payloads=tuple(payloads), cables=tuple(cables),
        ground_springs=tuple(springs), thrusters=tuple(thrusters), accelerometers=tuple(accels),
        parameters={n: replace(p, dimension=ctx.dimensions[n][0], unit=ctx.units.label(ctx.dimensions[n][0]))
                    if n in ctx.dimensions else p for n, p in ctx.parameters.items()},
        provenance=dict(ctx.provenance), aliases=dict(builder.aliases),
        extras=extras,
    )


# ----------------------------------------------------------------------------------------------------
# Member classes (eqs. 4.20-4.23)
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _MemberClass:
    stiffness: float | None  # N/m, node-to-node; None: from the section and length
    section: dict | None  # SI: area, modulus, end_stiffness, end_length
    mass: float | None  # kg per member
    linear_density: float | None  # kg/m (used when mass is not given)


def _read_member_class(r):
    stiffness = r.number("stiffness", "stiffness", None, positive=True)
    factor = 1.0
    if isinstance(r.table.get("stiffness_factor"), list):  # a product of factors
        r.used.add("stiffness_factor")
        for k, f in enumerate(r.table["stiffness_factor"]):
            value = r.ctx.number(f, f"{r.key('stiffness_factor')}[{k}]", "dimensionless")
            if not value > 0:
                r.fail("stiffness_factor", f"factor {k} must be positive, not {value:g}")
            factor *= value
    else:
        factor = r.number("stiffness_factor", "dimensionless", 1.0, positive=True)
    if stiffness is not None:
        stiffness = r.ctx.sane(stiffness * factor, r.key("stiffness"), "stiffness")
    section = None
    sec = r.sub("section", None)
    if sec is not None:
        od = sec.number("tube_od", "length", positive=True)
        wall_id = sec.number("tube_id", "length", 0.0, nonnegative=True)
        if wall_id >= od:
            sec.fail("tube_id", "must be smaller than tube_od")
        section = {
            "area": np.pi / 4 * (od ** 2 - wall_id ** 2) * factor,
            "modulus": sec.number("modulus", "modulus", positive=True),
            "end_stiffness": sec.number("end_stiffness", "stiffness", positive=True),
            "end_length": sec.number("end_length", "length", 0.0, nonnegative=True),
        }
        sec.done()
    if (stiffness is None) == (section is None):
        r.fail(None, "give exactly one of 'stiffness' (node-to-node, force/length) or 'section'")
    mass = r.number("mass", "mass", None, positive=True)
    density = r.number("linear_density", "linear_density", None, positive=True)
    if (mass is None) == (density is None):
        r.fail(None, "give exactly one of 'mass' (per member) or 'linear_density'")
    r.str("description", "")
    r.done()
    return _MemberClass(stiffness, section, mass, density)


def strut_stiffness(area, modulus, constant_length, end_stiffness):
    """Node-to-node stiffness of a tube with two end assemblies in series (eqs. 4.21, 4.22).

    Parameters
    ----------
    area : float
        Cross-section area of the constant-section tube (m^2).
    modulus : float
        Young's modulus of the tube (Pa).
    constant_length : float
        Length of the constant cross-section portion (m).
    end_stiffness : float
        Axial stiffness of one end assembly, k_e (N/m).

    Returns
    -------
    float
        k_eq (N/m) with 1/k_eq = 2/k_e + 1/k_c and k_c = A E / l_c.

    Examples
    --------
    >>> round(strut_stiffness(1.0, 2.0, 1.0, 4.0), 6)  # k_c = 2, k_e = 4 -> k_eq = 1
    1.0
    """
    k_c = area * modulus / constant_length
    return 1.0 / (2.0 / end_stiffness + 1.0 / k_c)


def end_assembly_stiffness(k_eq, k_c):
    """End-assembly stiffness from a measured node-to-node stiffness (eq. 4.23): 1/k_e = (1/k_eq - 1/k_c)/2.

    Examples
    --------
    >>> end_assembly_stiffness(1.0, 2.0)
    4.0
    """
    inverse = 0.5 * (1.0 / k_eq - 1.0 / k_c)
    if inverse <= 0:
        raise ValueError("k_eq must be smaller than k_c (the end assemblies are in series)")
    return 1.0 / inverse


# ----------------------------------------------------------------------------------------------------
# The builder: generators -> plain nodes and members
# ----------------------------------------------------------------------------------------------------
class _Builder:
    def __init__(self, ctx):
        self.ctx = ctx
        self.names, self.xyz, self.node_mass, self.component = [], [], [], []
        self.index, self.aliases = {}, {}
        self.members, self.ids, self.pairs = [], {}, {}
        self.classes = {}
        self._grid = {}

    # nodes
    def _grid_key(self, xyz):
        return tuple(np.round(np.asarray(xyz) / _POSITION_TOLERANCE / 10).astype(np.int64))

    def add_node(self, reader, name, xyz, mass, component, merge=False):
        if name in self.index or name in self.aliases:
            reader.fail("name", f"duplicate node name {name!r}")
        if merge:
            key = self._grid_key(xyz)
            existing = self._grid.get(key)
            if existing is not None and np.linalg.norm(self.xyz[existing] - xyz) < _POSITION_TOLERANCE:
                self.aliases[name] = self.names[existing]
                self.node_mass[existing] = max(self.node_mass[existing], mass)
                return existing
        idx = len(self.names)
        if idx >= MAX_NODES:
            reader.fail(None, f"the model reaches {MAX_NODES} nodes here, the most a model may have (the CEM has "
                              "460): fewer bays, cells or cable elements")
        self.names.append(name)
        self.xyz.append(np.asarray(xyz, float))
        self.node_mass.append(float(mass))
        self.component.append(component)
        self.index[name] = idx
        self._grid[self._grid_key(xyz)] = idx
        return idx

    def resolve(self, name):
        return self.index.get(self.aliases.get(name, name))

    def node(self, reader, key):
        name = reader.str(key)
        idx = self.resolve(name)
        if idx is None:
            reader.fail(key, f"unknown node {name!r}")
        return idx

    def claim_id(self, reader, member_id, key="id"):
        if member_id in self.ids:
            reader.fail(key, f"duplicate element id {member_id} (already used by {self.ids[member_id]})")
        self.ids[member_id] = reader.path

    # members
    def member(self, reader, member_id, group, bay, kind, cname, i, j, component, prestress="none",
               stiffness=None, mass=None, key="id"):
        if i == j:
            reader.fail(key, f"element {member_id} connects node {self.names[i]!r} to itself")
        if len(self.members) >= MAX_MEMBERS:
            reader.fail(None, f"the model reaches {MAX_MEMBERS} members here, the most a model may have (the CEM "
                              "has 1473)")
        self.claim_id(reader, member_id, key)
        pair = (min(i, j), max(i, j))
        if pair in self.pairs:
            reader.fail(key, f"element {member_id} duplicates element {self.pairs[pair]} "
                             f"(same nodes {self.names[i]!r}, {self.names[j]!r})")
        self.pairs[pair] = member_id
        length = float(np.linalg.norm(self.xyz[j] - self.xyz[i]))
        if length < _POSITION_TOLERANCE:
            reader.fail(key, f"element {member_id} has zero length")
        if stiffness is None or mass is None:
            if cname not in self.classes:
                known = ", ".join(sorted(self.classes)) or "none"
                reader.fail("class", f"unknown member class {cname!r} (defined: {known})")
            cls = self.classes[cname]
            if stiffness is None:
                if cls.stiffness is not None:
                    stiffness = cls.stiffness
                else:
                    sec = cls.section
                    constant_length = length - sec["end_length"]
                    if constant_length <= 0:
                        reader.fail(key, f"element {member_id}: end_length exceeds the member length")
                    stiffness = strut_stiffness(sec["area"], sec["modulus"], constant_length,
                                                sec["end_stiffness"])
            if mass is None:
                mass = cls.mass if cls.mass is not None else cls.linear_density * length
        self.members.append(MemberDef(member_id, group, bay, kind, cname, (self.names[i], self.names[j]),
                                      float(stiffness), float(mass), component, prestress))

    def add_member_table(self, r):
        i, j = self._pair(r)
        bay = r.int("bay", None)
        self.member(r, r.int("id", minimum=1), r.str("group"), bay, r.str("type", "strut"),
                    r.str("class"), i, j, r.str("component", self.component[i]))
        r.done()

    def _pair(self, r):
        nodes = r.raw("nodes")
        if not isinstance(nodes, list) or len(nodes) != 2 or not all(isinstance(n, str) for n in nodes):
            r.fail("nodes", f"must be a list of two node names, not {nodes!r}")
        out = []
        for n in nodes:
            idx = self.resolve(n)
            if idx is None:
                r.fail("nodes", f"unknown node {n!r}")
            out.append(idx)
        return out

    def add_truss(self, r):
        """Expand a truss of cubic bays with a rectangular grid of cells in its cross-section."""
        name = r.str("name")
        component = r.str("component", name)
        origin = r.vector("origin")
        axis = r.vector("axis", unit=True)
        up = r.vector("up", unit=True)
        if abs(axis @ up) > 1e-9:
            r.fail("up", "must be perpendicular to axis")
        side = np.cross(up, axis)
        bay_length = r.number("bay_length", "length", positive=True)
        width = r.number("width", "length", positive=True)
        bays = r.int("bays", minimum=1)
        cells = r.raw("cells", [1, 1])
        if (not isinstance(cells, list) or len(cells) != 2
                or not all(isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= MAX_CELLS for c in cells)):
            r.fail("cells", f"must be [cells along side, cells along up], integers 1-{MAX_CELLS}, not {cells!r}")
        node_mass = r.number("node_mass", "mass", 0.0, nonnegative=True)
        pattern = r.str("diagonals", "uniform")
        if pattern not in ("uniform", "alternating"):
            r.fail("diagonals", f"must be 'uniform' (every bay's face diagonals in the same sense) or "
                                f"'alternating' (the sense flips from bay to bay), not {pattern!r}")
        grid = _CellGrid(*cells, alternating=pattern == "alternating")
        frame_nodes = []
        for f in range(bays + 1):
            row = {}
            for c, (a, b) in enumerate(grid.nodes):
                xyz = (origin + f * bay_length * axis + (a - cells[0] / 2) * width * side
                       + (b - cells[1] / 2) * width * up)
                row[(a, b)] = self.add_node(r, f"{name}.{f}.{c}", xyz, node_mass, component, merge=True)
            frame_nodes.append(row)
        sections = r.subs("section")
        if not sections:
            r.fail("section", "a truss needs at least one [[truss.section]] with member numbering")
        for s in sections:
            self._truss_section(s, frame_nodes, grid, bays, component)
        r.done()

    def _truss_section(self, s, frame_nodes, grid, bays, component):
        first_bay, last_bay = self._range(s, "bays", 1, bays)
        bay_number_offset = s.int("first_bay_number", first_bay) - first_bay
        kinds = {}
        for kind in MEMBER_KINDS:
            k = s.sub(kind, None)
            if k is None:
                continue
            if kind in ("batten", "batten_diagonal"):
                lo, hi = self._range(k, "frames", 0, bays, default=(first_bay - 1, last_bay))
            else:
                lo, hi = self._range(k, "bays", first_bay, last_bay, default=(first_bay, last_bay))
            kinds[kind] = (k, lo, hi, k.int("first_id", minimum=1), k.str("group"), k.str("class"))
        s.done()
        for kind, (k, lo, hi, first_id, group, cname) in kinds.items():
            next_id = first_id
            for n in range(lo, hi + 1):
                bay_no = n + bay_number_offset  # frames: frame n closes bay n (frame 0 gives bay 0)
                for a, b in grid.pattern(kind, n, frame_nodes):
                    self.member(k, next_id, group, bay_no, kind, cname, a, b, component, key="first_id")
                    next_id += 1
            last = k.int("last_id", None)
            if last is not None and last != next_id - 1:
                k.fail("last_id", f"the generator numbers {first_id}..{next_id - 1}, not ..{last}")
            k.done()

    @staticmethod
    def _range(r, key, lo, hi, default=None):
        value = r.raw(key, default if default is not None else [lo, hi])
        if (not isinstance(value, (list, tuple)) or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            r.fail(key, f"must be [first, last] integers, not {value!r}")
        a, b = value
        if not lo <= a <= b <= hi:
            r.fail(key, f"must lie within [{lo}, {hi}] with first <= last, not {list(value)!r}")
        return a, b

    # bodies, cables, stations
    def payload(self, r):
        name = r.str("name")
        attach = r.raw("attach")
        if not isinstance(attach, list) or not attach:
            r.fail("attach", "must be a non-empty list of node names")
        idx = []
        for n in attach:
            i = self.resolve(n) if isinstance(n, str) else None
            if i is None:
                r.fail("attach", f"unknown node {n!r}")
            if i in idx:
                r.fail("attach", f"node {n!r} is listed twice (as {self.names[i]!r})")
            idx.append(i)
        mass = r.number("mass", "mass", positive=True)
        inertia_v = r.raw("inertia")
        if not isinstance(inertia_v, list) or len(inertia_v) not in (3, 6):
            r.fail("inertia", "must be [Ixx, Iyy, Izz] or [Ixx, Iyy, Izz, Ixy, Iyz, Ixz]")
        iv = [self.ctx.sane(self.ctx.number(v, f"{r.key('inertia')}[{k}]", "inertia") * self.ctx.units.scale("inertia"),
                            f"{r.key('inertia')}[{k}]", "inertia") for k, v in enumerate(inertia_v)]
        inertia = np.diag(iv[:3])
        if len(iv) == 6:
            inertia[0, 1] = inertia[1, 0] = iv[3]
            inertia[1, 2] = inertia[2, 1] = iv[4]
            inertia[0, 2] = inertia[2, 0] = iv[5]
        principal = np.linalg.eigvalsh(inertia)
        if np.any(principal <= 0):
            r.fail("inertia", "must be positive definite")
        if principal[2] > (principal[0] + principal[1]) * (1 + 1e-9):  # a rigid body's principal moments
            r.fail("inertia", f"principal moments {', '.join(f'{x:.4g}' for x in principal)} (SI) break the "
                              "triangle inequality I3 <= I1 + I2 of a rigid body")
        if r.has("cg") and r.has("cg_offset"):
            r.fail("cg", "give cg or cg_offset, not both")
        if r.has("cg"):
            cg = r.vector("cg")
        else:
            cg = np.mean([self.xyz[i] for i in idx], axis=0) + r.vector("cg_offset", default=np.zeros(3))
        k = r.number("attach_stiffness", "stiffness", positive=True)
        group = r.str("group", name)
        r.done()
        return PayloadDef(name, group, mass, inertia, cg, tuple(self.names[i] for i in idx), k)

    def cable(self, r):
        name = r.str("name")
        bottom = self.node(r, "node")
        length = r.number("length", "length", positive=True)
        elements = r.int("elements", 7, minimum=1, maximum=MAX_CABLE_ELEMENTS)
        stiffness = r.number("stiffness", "stiffness", positive=True)
        mass = r.number("mass", "mass", positive=True)
        group = r.str("group")
        first_id = r.int("first_id", minimum=1)
        dev = r.sub("device")
        device = dict(id=dev.int("id", minimum=1), group=dev.str("group", "Suspension Devices"),
                      stiffness=dev.number("stiffness", "stiffness", positive=True),
                      lateral=dev.number("lateral_stiffness", "stiffness", positive=True),
                      mass=dev.number("mass", "mass", positive=True))
        dev.done()
        r.done()
        # the chain: node bottom -> interior nodes -> device carriage node at the top
        chain = [bottom]
        element_mass = mass / elements
        for e in range(1, elements + 1):
            xyz = self.xyz[bottom] + np.array([0.0, 0.0, length * e / elements])
            nm = element_mass if e < elements else element_mass / 2 + device["mass"]
            chain.append(self.add_node(r, f"{name}.{e}", xyz, nm, "cable"))
        self.node_mass[bottom] += element_mass / 2
        for e in range(elements):
            self.member(r, first_id + e, group, None, "cable", "cable", chain[e], chain[e + 1], "cable",
                        prestress="cable", stiffness=stiffness * elements, mass=0.0, key="first_id")
        self.claim_id(r, device["id"], "device.id")
        return CableDef(name, group, first_id, self.names[bottom], length, elements, stiffness, mass,
                        device["id"], device["group"], device["stiffness"], device["lateral"], device["mass"])

    def station(self, r, accelerometer=False):
        nodes = ()
        if r.has("nodes"):  # at the centroid of several nodes (the centre of a plate)
            if r.has("node"):
                r.fail("nodes", "give node (one node) or nodes (their centroid), not both")
            names = r.raw("nodes")
            if not isinstance(names, list) or len(names) < 2 or not all(isinstance(n, str) for n in names):
                r.fail("nodes", "must be a list of at least two node names (the station is at their centroid)")
            index_of = []
            for n in names:
                i = self.resolve(n)
                if i is None:
                    r.fail("nodes", f"unknown node {n!r}")
                index_of.append(i)
            if len(set(index_of)) != len(index_of):
                r.fail("nodes", "names a node twice")
            idx, nodes = index_of[0], tuple(self.names[i] for i in index_of)
        else:
            idx = self.node(r, "node")
        index, direction = r.int("index", minimum=1), r.vector("direction", unit=True)
        # the mount angle alpha of eq. 2.4 is the output axis' angle from the horizontal plane (z is up):
        # the direction fixes it, so a given value must agree (the gravity term uses cos alpha)
        elevation = float(np.degrees(np.arcsin(np.clip(direction[2], -1.0, 1.0))))
        mount = elevation
        if accelerometer:
            mount = r.number("mount_angle_deg", "angle_deg", elevation)
            if not abs(mount) <= 90.0 or abs(abs(mount) - abs(elevation)) > 0.5:  # (up or down alike)
                r.fail("mount_angle_deg", f"{mount:g} deg disagrees with the direction {list(direction)}, whose "
                                          f"angle from the horizontal plane is {elevation:.1f} deg")
        st = StationDef(index, self.names[idx], direction, mount, r.str("name", ""), nodes)
        r.done()
        return st


class _CellGrid:
    """Node grid of a truss cross-section with ``ns`` x ``nu`` square cells.

    Nodes are numbered around the perimeter, counter-clockwise from (side, up) = (0, 0), then the
    interior; for one cell this is corner 0 (-side, -up), 1 (+side, -up), 2 (+side, +up), 3 (-side, +up).
    """

    def __init__(self, ns, nu, alternating=False):
        self.ns, self.nu, self.alternating = ns, nu, alternating
        perimeter = ([(a, 0) for a in range(ns)] + [(ns, b) for b in range(nu)]
                     + [(a, nu) for a in range(ns, 0, -1)] + [(0, b) for b in range(nu, 0, -1)])
        interior = [(a, b) for b in range(1, nu) for a in range(1, ns)]
        self.nodes = perimeter + interior
        edges = [(perimeter[i], perimeter[(i + 1) % len(perimeter)]) for i in range(len(perimeter))]
        inner = [((a, b), (a + 1, b)) for b in range(1, nu) for a in range(ns)]
        inner += [((a, b), (a, b + 1)) for a in range(1, ns) for b in range(nu)]
        self.edges = edges + inner

    def pattern(self, kind, n, fn):
        """Node pairs of one bay (n, 1-based) or one frame (n) for a member kind."""
        if kind == "longeron":
            return [(fn[n - 1][p], fn[n][p]) for p in self.nodes]
        if kind == "batten":
            return [(fn[n][p], fn[n][q]) for p, q in self.edges]
        if kind == "batten_diagonal":
            out = []
            for b in range(self.nu):
                for a in range(self.ns):
                    if (n + a + b) % 2 == 0:
                        out.append((fn[n][(a, b)], fn[n][(a + 1, b + 1)]))
                    else:
                        out.append((fn[n][(a + 1, b)], fn[n][(a, b + 1)]))
            return out
        flip = self.alternating and n % 2 == 0
        if kind == "updown_diagonal":  # faces normal to 'up', bottom plane first
            return [(fn[n - 1][(a + 1, b)], fn[n][(a, b)]) if flip else (fn[n - 1][(a, b)], fn[n][(a + 1, b)])
                    for b in range(self.nu + 1) for a in range(self.ns)]
        if kind == "side_diagonal":  # faces normal to 'side', the -side plane first
            return [(fn[n - 1][(a, b + 1)], fn[n][(a, b)]) if flip else (fn[n - 1][(a, b)], fn[n][(a, b + 1)])
                    for a in range(self.ns + 1) for b in range(self.nu)]
        raise AssertionError(kind)

