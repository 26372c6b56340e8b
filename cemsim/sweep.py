"""Sweeps and Monte Carlo studies described in a spec file, resumable, results in SQLite, serial or on dask.

A spec file (TOML, every key checked: an unknown key is refused naming the file and the key) says what varies,
how, and what each case computes::

    [sweep]
    name = "smoke"                 # required
    description = "..."
    model = "cem_phase2"           # a model name or file (relative to the spec's folder); default cem_phase2
    cases = 12                     # Monte Carlo draws (per grid point; default 1 when a grid is given)
    seed = 1                       # every case draws from its own generator, seeded by (seed, case index)

    [compute]                      # per case; defaults: modes only
    modes = true                   # the Table 2.1 frequencies, modes matched by name (cemsim modes)
    mse = true                     # banded MSE added damping of report modes 7-11, 20-23 (Table 4.13 route)
    exact = false                  # with mse: the exact complex-mode damping of the same modes
    openloop = true                # open-loop RMS LOS, undamped (Table 3.1) and, with mse, damped (Table 4.17)
    controller = "h2-a1.4"         # an H2 controller re-designed on the case's model and closed on it

    [dampers]                      # the damper treatment of mse (and of a damped controller)
    layout = "phase2_60"
    properties = "measured"        # Table 4.12 (75 F), "predicted" (Table 4.10, 70 F) or "design" (eqs. 4.20-4.44)
    unit_stiffness_sigma = 0.05    # unit-to-unit scatter: each damper's k times exp(N(0, sigma)), one per unit
    unit_loss_sigma = 0.05         # the same for each damper's loss factor
    vem_batch = { distribution = "lognormal", median = 1.0, sigma = 0.1 }   # a factor on the VEM's G*
    temperature_F = { distribution = "uniform", low = 70.0, high = 79.5 }    # the VEM temperature

    [parameters.gimbal_mass]       # any declared model parameter, in the model file's unit
    distribution = "lognormal"     # uniform | loguniform (low, high) | normal (mean, std) | lognormal
    sigma = 0.1                    # (median, sigma of ln) | grid (values); mean / median default to the
    relative = false               # model's value; relative = true: every number is a factor on it

A parameter's values lie within its declared bounds (a uniform range or grid value outside them is refused; a
normal or lognormal is truncated to them); one without bounds must stay positive. The VEM temperature lies in the
DYAD 606 law's range (70-79.5 deg F). The band-table properties move with temperature and VEM batch by the design
equations' ratio: k(T, b) = k_table * k_design(T, b G*) / k_design(T_table, G*), and eta likewise.

Each case has an id derived from everything that fixes its result (the model's content, its parameter values,
the damper draws, the damper treatment and the computations), so a restarted sweep skips the cases the database
holds and no case is stored twice; every finished case is committed at once (a killed sweep loses at most the
cases in flight). :func:`run_sweep` runs the cases serially or on a dask.distributed client, with progress on
stderr; :func:`summarize` gives quantiles of each result column and where the report's value falls;
:func:`plot_summary` draws histograms with the report's value marked.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cemsim.errors import CemsimError, ModelFileError

__all__ = ["Case", "SweepSpec", "generate_cases", "load_sweep_spec", "metric_names", "open_store", "pending_cases",
           "plot_summary", "report_values", "run_case", "run_sweep", "summarize", "summary_table"]

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "lognormal", "grid")
#: report modes whose added damping a case reports (Table 4.13's dominant modes, as cemsim whatif)
DAMPED_MODES = (7, 8, 9, 10, 11, 20, 21, 22, 23)
#: temperature (deg F) of each band table (Table 4.12 measured at 75 deg F, Table 4.10 predicted at 70 deg F)
TABLE_TEMPERATURE_F = {"measured": 75.0, "predicted": 70.0}
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


# ----------------------------------------------------------------------------------------------------------------
# The spec file
# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Distribution:
    """One varied quantity: ``kind`` (see :data:`DISTRIBUTIONS`) and its numbers in the quantity's unit (absolute,
    relative factors already applied), truncated to ``support`` = (low, high)."""

    kind: str
    a: float = math.nan  # low / mean / median
    b: float = math.nan  # high / std / sigma
    values: tuple = ()
    support: tuple = (0.0, math.inf)

    def sample(self, u):
        """The value at the probability ``u`` in (0, 1) (inverse CDF, truncated to the support)."""
        from scipy import stats

        lo, hi = self.support
        if self.kind == "uniform":
            return self.a + u * (self.b - self.a)
        if self.kind == "loguniform":
            return math.exp(math.log(self.a) + u * (math.log(self.b) - math.log(self.a)))
        if self.kind == "normal":
            dist, x_lo, x_hi = stats.norm(self.a, self.b), lo, hi
        else:  # lognormal: ln x ~ N(ln median, sigma)
            dist = stats.norm(math.log(self.a), self.b)
            x_lo, x_hi = (math.log(lo) if lo > 0 else -math.inf), (math.log(hi) if hi < math.inf else math.inf)
        p_lo, p_hi = dist.cdf(x_lo), dist.cdf(x_hi)
        x = float(dist.ppf(p_lo + u * (p_hi - p_lo)))
        x = min(max(x, x_lo), x_hi)
        value = x if self.kind == "normal" else math.exp(x)
        if self.kind == "normal" and lo == 0.0 and value <= 0.0:  # a positive quantity: the open bound
            value = np.nextafter(0.0, 1.0)
        return value

    def as_dict(self):
        d = {"distribution": self.kind}
        if self.kind == "grid":
            d["values"] = list(self.values)
        else:
            names = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
                     "lognormal": ("median", "sigma")}[self.kind]
            d.update({names[0]: self.a, names[1]: self.b})
        return d


@dataclass(frozen=True)
class SweepSpec:
    """A loaded sweep specification (see the module docstring for the file format)."""

    name: str
    description: str
    path: str
    model: str | None
    cases: int
    seed: int
    compute: dict  # modes, mse, exact, openloop: bool; controller: str or None
    layout: str
    properties: str
    unit_stiffness_sigma: float
    unit_loss_sigma: float
    parameters: dict  # model parameter -> Distribution (file units)
    vem_batch: Distribution | None
    temperature_F: Distribution | None
    raw: dict = field(repr=False, default_factory=dict)

    @property
    def varied(self):
        """Every varied quantity: ``{name: Distribution}`` (model parameters, then vem_batch, temperature_F)."""
        out = dict(self.parameters)
        if self.vem_batch is not None:
            out["vem_batch"] = self.vem_batch
        if self.temperature_F is not None:
            out["temperature_F"] = self.temperature_F
        return out

    @property
    def uses_dampers(self):
        return bool(self.compute["mse"])


def _check_keys(path, key, table, allowed, required=()):
    if not isinstance(table, dict):
        raise ModelFileError(path, key, "must be a table")
    for k in table:
        if k not in allowed:
            raise ModelFileError(path, f"{key}.{k}" if key else k, f"unknown key (allowed: {', '.join(allowed)})")
    for r in required:
        if r not in table:
            raise ModelFileError(path, f"{key}.{r}" if key else r, "missing required key")


def _number(path, key, v, positive=False, nonnegative=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ModelFileError(path, key, f"must be a finite number, not {v!r}")
    if positive and not v > 0:
        raise ModelFileError(path, key, f"must be > 0, not {v!r}")
    if nonnegative and not v >= 0:
        raise ModelFileError(path, key, f"must be >= 0, not {v!r}")
    return float(v)


def _integer(path, key, v, minimum):
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ModelFileError(path, key, f"must be a whole number >= {minimum}, not {v!r}")
    return int(v)


def _distribution(path, key, table, nominal, support, what, unit=""):
    """A :class:`Distribution` from a spec table; ``support`` = (low, high) the quantity must lie in (bounds)."""
    _check_keys(path, key, table, ("distribution", "low", "high", "mean", "std", "median", "sigma", "values",
                                   "relative"), ("distribution",))
    kind = table["distribution"]
    if kind not in DISTRIBUTIONS:
        raise ModelFileError(path, f"{key}.distribution", f"must be one of {', '.join(DISTRIBUTIONS)}, not {kind!r}")
    needs = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("std",),
             "lognormal": ("sigma",), "grid": ("values",)}[kind]
    optional = {"normal": ("mean",), "lognormal": ("median",)}.get(kind, ())
    for k in table:
        if k not in needs + optional + ("distribution", "relative"):
            raise ModelFileError(path, f"{key}.{k}", f"is not a number of a {kind} distribution (it takes "
                                                     f"{', '.join(needs + optional)})")
    for k in needs:
        if k not in table:
            raise ModelFileError(path, f"{key}.{k}", f"missing: a {kind} distribution needs {', '.join(needs)}")
    relative = table.get("relative", False)
    if not isinstance(relative, bool):
        raise ModelFileError(path, f"{key}.relative", f"must be true or false, not {relative!r}")
    if relative and nominal is None:
        raise ModelFileError(path, f"{key}.relative", f"{what} has no nominal value to be relative to")
    scale = nominal if relative else 1.0
    lo, hi = support
    where = f"{what} lies in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}" if math.isfinite(hi) or lo > 0 \
        else f"{what} must be positive"

    def inside(k, v):
        ok = (lo < v < hi) if lo == 0.0 else (lo <= v <= hi)
        if not ok:
            raise ModelFileError(path, k, f"{v:g}{' ' + unit if unit else ''} is outside the allowed range: {where}")
        return v

    if kind == "grid":
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise ModelFileError(path, f"{key}.values", "must be a non-empty array of numbers")
        vals = tuple(inside(f"{key}.values[{i}]", scale * _number(path, f"{key}.values[{i}]", v))
                     for i, v in enumerate(values))
        return Distribution("grid", values=vals, support=support)
    if kind in ("uniform", "loguniform"):
        a = inside(f"{key}.low", scale * _number(path, f"{key}.low", table["low"], positive=kind == "loguniform"))
        b = inside(f"{key}.high", scale * _number(path, f"{key}.high", table["high"], positive=kind == "loguniform"))
        if not a < b:
            raise ModelFileError(path, f"{key}.high", f"must be above low ({a:g}), not {b:g}")
        return Distribution(kind, a, b, support=support)
    if kind == "normal":
        mean = scale * _number(path, f"{key}.mean", table["mean"]) if "mean" in table else nominal
        std = scale * _number(path, f"{key}.std", table["std"], positive=True)
        if mean is None:
            raise ModelFileError(path, f"{key}.mean", f"missing: {what} has no nominal value")
        inside(f"{key}.mean", mean)
        return Distribution(kind, mean, std, support=support)
    median = scale * _number(path, f"{key}.median", table["median"], positive=True) if "median" in table else nominal
    if median is None:
        raise ModelFileError(path, f"{key}.median", f"missing: {what} has no nominal value")
    inside(f"{key}.median", median)
    sigma = _number(path, f"{key}.sigma", table["sigma"], positive=True)  # of ln x: no unit, not scaled
    return Distribution(kind, median, sigma, support=support)


def load_sweep_spec(path):
    """Load and check a sweep spec file (TOML): a :class:`SweepSpec`; a bad file raises
    :class:`~cemsim.errors.ModelFileError` naming the file and the key."""
    from cemsim.control import controller_kind
    from cemsim.damping.data import load_layout
    from cemsim.structure import load_model
    from cemsim.tomlio import read_toml

    path = Path(path)
    raw = read_toml(path)
    _check_keys(path, "", raw, ("sweep", "compute", "dampers", "parameters"), ("sweep",))
    head = raw["sweep"]
    _check_keys(path, "sweep", head, ("name", "description", "model", "cases", "seed"), ("name",))
    name = head["name"]
    if not isinstance(name, str) or not name.strip():
        raise ModelFileError(path, "sweep.name", f"must be a non-empty string, not {name!r}")
    for k in ("description", "model"):
        if k in head and not isinstance(head[k], str):
            raise ModelFileError(path, f"sweep.{k}", f"must be a string, not {head[k]!r}")
    model = head.get("model")
    if model is not None and (model.endswith(".toml") or "/" in model) and not Path(model).is_absolute():
        model = str(path.parent / model)
    try:
        definition = load_model(model)
    except ModelFileError as exc:
        raise ModelFileError(path, "sweep.model", str(exc)) from None
    seed = _integer(path, "sweep.seed", head.get("seed", 0), 0)
    comp = raw.get("compute", {})
    _check_keys(path, "compute", comp, ("modes", "mse", "exact", "openloop", "controller"))
    compute = {"modes": True, "mse": False, "exact": False, "openloop": False, "controller": None}
    for k in ("modes", "mse", "exact", "openloop"):
        if k in comp:
            if not isinstance(comp[k], bool):
                raise ModelFileError(path, f"compute.{k}", f"must be true or false, not {comp[k]!r}")
            compute[k] = comp[k]
    if compute["exact"] and not compute["mse"]:
        raise ModelFileError(path, "compute.exact", "the exact check is of the MSE modes: set compute.mse = true")
    ctrl = comp.get("controller", False)
    if ctrl is not False:
        if not isinstance(ctrl, str) or not ctrl.strip():
            raise ModelFileError(path, "compute.controller", f"must be an H2 controller name or file, or false, "
                                                             f"not {ctrl!r}")
        try:
            kind = controller_kind(ctrl)
        except CemsimError as exc:
            raise ModelFileError(path, "compute.controller", str(exc)) from None
        if kind != "h2":
            raise ModelFileError(path, "compute.controller", f"{ctrl} is {kind!r}: a sweep re-designs an H2 "
                                                             "controller on every case's model")
        compute["controller"] = ctrl
    if not any(compute[k] for k in ("modes", "mse", "openloop", "controller")):
        raise ModelFileError(path, "compute", "computes nothing: set modes, mse, openloop or controller")
    damp = raw.get("dampers", {})
    _check_keys(path, "dampers", damp, ("layout", "properties", "unit_stiffness_sigma", "unit_loss_sigma",
                                        "vem_batch", "temperature_F"))
    if damp and not compute["mse"]:
        raise ModelFileError(path, "dampers", "damper properties enter the MSE computation: set compute.mse = true")
    layout = damp.get("layout", "phase2_60")
    if not isinstance(layout, str):
        raise ModelFileError(path, "dampers.layout", f"must be a layout name or file, not {layout!r}")
    if (layout.endswith(".toml") or "/" in layout) and not Path(layout).is_absolute():
        layout = str(path.parent / layout)
    try:
        load_layout(layout).check_against(definition, sorted({t for _, t in load_layout(layout).members}))
    except ModelFileError as exc:
        raise ModelFileError(path, "dampers.layout", str(exc)) from None
    properties = damp.get("properties", "measured")
    if properties not in ("measured", "predicted", "design"):
        raise ModelFileError(path, "dampers.properties", f"must be measured, predicted or design, not {properties!r}")
    sig = {k: _number(path, f"dampers.{k}", damp.get(k, 0.0), nonnegative=True)
           for k in ("unit_stiffness_sigma", "unit_loss_sigma")}
    vem = None
    if "vem_batch" in damp:
        vem = _distribution(path, "dampers.vem_batch", damp["vem_batch"], 1.0, (0.0, math.inf), "the VEM batch factor")
    temp = None
    if "temperature_F" in damp:
        from cemsim.damping.vem import load_vem

        t_lo, t_hi = load_vem().temperature_range_F
        temp = _distribution(path, "dampers.temperature_F", damp["temperature_F"],
                             TABLE_TEMPERATURE_F.get(properties, 70.0), (t_lo, t_hi),
                             "the VEM temperature (DYAD 606 law)", "deg F")
    params = {}
    declared = definition.parameters
    table = raw.get("parameters", {})
    if not isinstance(table, dict):
        raise ModelFileError(path, "parameters", "must be a table of [parameters.NAME] tables")
    for pname, entry in table.items():
        key = f"parameters.{pname}"
        if pname not in declared:
            raise ModelFileError(path, key, f"model {definition.name!r} declares no parameter {pname!r} (its "
                                            f"parameters: {', '.join(declared)})")
        p = declared[pname]
        support = tuple(float(b) for b in p.bounds) if p.bounds is not None else (0.0, math.inf)
        if not p.value > 0 and p.bounds is None:
            raise ModelFileError(path, key, f"{pname} = {p.value:g} has no bounds and is not positive: declare bounds "
                                            "in the model file to vary it")
        what = f"{pname} ({'its declared bounds' if p.bounds is not None else 'positive'})"
        params[pname] = _distribution(path, key, entry, float(p.value), support, what, p.unit)
    varied = {**params, **({"vem_batch": vem} if vem else {}), **({"temperature_F": temp} if temp else {})}
    grids = [d for d in varied.values() if d.kind == "grid"]
    randoms = [d for d in varied.values() if d.kind != "grid"] or sig["unit_stiffness_sigma"] or \
        sig["unit_loss_sigma"]
    if "cases" in head:
        cases = _integer(path, "sweep.cases", head["cases"], 1)
    elif grids:
        cases = 1
    else:
        raise ModelFileError(path, "sweep.cases", "missing: a Monte Carlo needs the number of cases")
    if grids and cases > 1 and not randoms:
        raise ModelFileError(path, "sweep.cases", f"{cases} cases per grid point with nothing random would repeat "
                                                  "every point: leave cases out (1) or add a random quantity")
    if not varied and not randoms:
        raise ModelFileError(path, "parameters", "nothing varies: give [parameters.NAME] tables or damper scatter")
    return SweepSpec(name.strip(), str(head.get("description", "")), str(path), model, cases, seed, compute, layout,
                     properties, sig["unit_stiffness_sigma"], sig["unit_loss_sigma"], params, vem, temp, raw)


# ----------------------------------------------------------------------------------------------------------------
# Cases
# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One case: ``index`` (0-based), its ``values`` (model parameters in file units, ``vem_batch``,
    ``temperature_F``), the per-unit damper factors (``unit_stiffness``, ``unit_loss``, one per damper of the
    layout in member order, or empty) and ``case_id``."""

    index: int
    values: dict
    unit_stiffness: tuple
    unit_loss: tuple
    case_id: str

    def parameters(self):
        """The parameters of the case as JSON-ready data (what its id is derived from, with the study's key)."""
        return {"values": self.values, "unit_stiffness": list(self.unit_stiffness), "unit_loss": list(self.unit_loss)}


def _model_digest(definition):
    text = json.dumps(definition.extras["raw"], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def study_key(spec, definition=None):
    """What every case of a spec shares and its result depends on: the model's content, the computations and the
    damper treatment (a dict); two specs with the same key may share one database."""
    from cemsim.structure import load_model

    definition = load_model(spec.model) if definition is None else definition
    key = {"model": definition.name, "model_digest": _model_digest(definition), "compute": spec.compute}
    if spec.uses_dampers:
        from cemsim.damping.data import load_layout

        lay = load_layout(spec.layout)
        key["dampers"] = {"layout": [list(m) for m in lay.members], "properties": spec.properties}
    return key


def _case_id(key_digest, case_parameters):
    text = json.dumps({"study": key_digest, **case_parameters}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def generate_cases(spec, definition=None):
    """The cases of a spec, in order: the grid points (Cartesian product, spec order) times ``spec.cases`` draws of
    the random quantities; case i draws from ``numpy.random.default_rng([seed, i])`` (so the first cases do not
    change when ``cases`` grows). Cases with equal parameters (a repeated grid value) are kept once."""
    from cemsim.damping.data import load_layout

    key_digest = hashlib.sha256(json.dumps(study_key(spec, definition), sort_keys=True).encode()).hexdigest()
    varied = spec.varied
    grid_names = [n for n, d in varied.items() if d.kind == "grid"]
    random_names = [n for n, d in varied.items() if d.kind != "grid"]
    n_dampers = len(load_layout(spec.layout).members) if spec.uses_dampers else 0
    out, seen = [], set()
    index = 0
    for point in itertools.product(*[varied[n].values for n in grid_names]):
        for _draw in range(spec.cases):
            rng = np.random.default_rng([spec.seed, index])
            values = dict(zip(grid_names, (float(v) for v in point)))
            for n in random_names:
                values[n] = float(varied[n].sample(float(rng.random())))
            values = {n: values[n] for n in varied}  # spec order
            k = tuple(float(x) for x in np.exp(spec.unit_stiffness_sigma * rng.standard_normal(n_dampers))) \
                if spec.unit_stiffness_sigma > 0 else ()
            e = tuple(float(x) for x in np.exp(spec.unit_loss_sigma * rng.standard_normal(n_dampers))) \
                if spec.unit_loss_sigma > 0 else ()
            params = {"values": values, "unit_stiffness": list(k), "unit_loss": list(e)}
            cid = _case_id(key_digest, params)
            if cid not in seen:
                seen.add(cid)
                out.append(Case(index, values, k, e, cid))
            index += 1
    return out


# ----------------------------------------------------------------------------------------------------------------
# One case
# ----------------------------------------------------------------------------------------------------------------
class _ScaledLaw:
    """A VEM law with the complex shear modulus scaled by a batch factor (the other attributes the law's)."""

    def __init__(self, law, factor):
        self._law, self.factor = law, float(factor)

    def __call__(self, f_hz, temperature_F):
        return self.factor * np.asarray(self._law(f_hz, temperature_F))

    def __getattr__(self, name):
        if name.startswith("_"):  # not found on the instance (e.g. while unpickling): not the law's either
            raise AttributeError(name)
        return getattr(self._law, name)


class CaseProperties:
    """Damper properties of a case: a band table (or the design equations) moved to the case's VEM temperature and
    batch by the design equations' ratio, with per-unit factors (``unit_factors``, read by banded MSE and the
    exact check)."""

    def __init__(self, bands, source, temperature_F=None, vem_batch=1.0, unit_stiffness=(), unit_loss=()):
        from cemsim.damping.mse import BandProperties, DesignProperties
        from cemsim.damping.vem import load_vem

        law = load_vem()
        self.source = source
        self.temperature_F = TABLE_TEMPERATURE_F.get(source, 70.0) if temperature_F is None else float(temperature_F)
        self.vem_batch = float(vem_batch)
        self.design = DesignProperties(self.temperature_F, law=_ScaledLaw(law, self.vem_batch))
        self.table = None if source == "design" else BandProperties(bands, source)
        self.reference = None if source == "design" else DesignProperties(TABLE_TEMPERATURE_F[source], law=law)
        n = max(len(unit_stiffness), len(unit_loss))
        if n:
            self.unit_factors = (np.asarray(unit_stiffness, float) if len(unit_stiffness) else np.ones(n),
                                 np.asarray(unit_loss, float) if len(unit_loss) else np.ones(n))
        self.name = f"{source} at {self.temperature_F:.2f} F, VEM batch x{self.vem_batch:.4g}" + \
            (", unit scatter" if n else "")

    def _moved(self, damper_type, value, f_hz):
        if self.table is None:
            return value
        k, eta = value
        k1, e1 = self.design.at_frequency(damper_type, f_hz)
        k0, e0 = self.reference.at_frequency(damper_type, f_hz)
        return k * k1 / k0, eta * e1 / e0

    def at_band(self, damper_type, band):
        if self.table is None:
            return self.design.at_band(damper_type, band)
        return self._moved(damper_type, self.table.at_band(damper_type, band), band.ref_hz)

    def at_frequency(self, damper_type, f_hz):
        if self.table is None:
            return self.design.at_frequency(damper_type, f_hz)
        return self._moved(damper_type, self.table.at_frequency(damper_type, f_hz), f_hz)


class _Base:
    """What every case of a sweep shares (scattered once to every worker): the spec, the model definition, the
    nominal structure and modes (used by cases that leave the model as it is), the disturbance intensity
    calibrated on the nominal model (OSS #1 x = 167.3 arc-sec, Table 3.1), the bands and the controller spec."""

    def __init__(self, spec):
        from cemsim.control.evaluate import single_thread_blas
        from cemsim.damping.data import load_bands, load_layout
        from cemsim.modal import solve_modes
        from cemsim.openloop import open_loop_rms
        from cemsim.structure import build_structure, load_model

        self.spec = spec
        self.definition = load_model(spec.model)
        with single_thread_blas():
            self.structure = build_structure(self.definition, cross_check=False)
            self.modes = solve_modes(self.structure)
            self.intensity = open_loop_rms(self.structure, modes=self.modes)["disturbance_intensity"] \
                if spec.compute["openloop"] or spec.compute["controller"] else None
        self.bands = load_bands() if spec.uses_dampers else None
        self.layout = load_layout(spec.layout) if spec.uses_dampers else None
        self.h2 = None
        if spec.compute["controller"]:
            from cemsim.control import load_h2_spec

            self.h2 = load_h2_spec(spec.compute["controller"])


def metric_names(spec, definition=None):
    """The result columns of a spec's cases, in order (units: Hz, %, arc-sec, fractions)."""
    from cemsim.openloop import KEYS
    from cemsim.reference import reference_modes
    from cemsim.structure import load_model

    definition = load_model(spec.model) if definition is None else definition
    names = []
    if spec.compute["modes"]:
        names += [f"f_{int(r['index'])}" for r in reference_modes(definition)]
    if spec.compute["mse"]:
        names += [f"added_{m}" for m in DAMPED_MODES]
        if spec.compute["exact"]:
            names += [f"exact_{m}" for m in DAMPED_MODES]
    if spec.compute["openloop"]:
        names += [f"los_{k}" for k in KEYS]
        if spec.compute["mse"]:
            names += [f"los_damped_{k}" for k in KEYS] + ["damped_reduction_x", "damped_reduction_y"]
    if spec.compute["controller"]:
        names += ["controller_stable", "controller_reduction_x", "controller_reduction_y"]
    return names


def run_case(base, case):
    """Evaluate one case: a dict ``{"case_id", "status" ("done" or "failed"), "error", "results" {metric: value},
    "wall_s", "cpu_s", "worker"}``. A case whose model or controller cannot be built or solved (a cemsim error, a
    numerical error of numpy/scipy) is ``failed`` with the message, and stored as such (a restart does not retry it);
    anything else raises."""
    import os
    import socket

    from cemsim.control.evaluate import single_thread_blas

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with single_thread_blas():
            results = _evaluate(base, case)
        status, error = "done", None
    except (CemsimError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:  # the case's model, not a bug
        results, status, error = {}, "failed", f"{type(exc).__name__}: {exc}"
    return {"case_id": case.case_id, "status": status, "error": error, "results": results,
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


def _evaluate(base, case):
    from cemsim.modal import solve_modes
    from cemsim.openloop import KEYS, _los_rms, open_loop_rms
    from cemsim.plant.build import identified_overrides
    from cemsim.reference import match_modes, reference_modes
    from cemsim.structure import build_structure

    spec = base.spec
    model_values = {n: v for n, v in case.values.items() if n in spec.parameters}
    if model_values:
        definition = base.definition.with_parameters(**model_values)
        structure = build_structure(definition, cross_check=False)
        modes = solve_modes(structure, expected_modes=len(base.modes))
    else:
        definition, structure, modes = base.definition, base.structure, base.modes
    out = {}
    if spec.compute["modes"]:
        for m in match_modes(modes.table(), reference_modes(definition)):
            out[f"f_{m.index}"] = m.matched_freq_hz if m.by_name else None
    props = modal_data = tracked = None
    if spec.compute["mse"]:
        from cemsim.damping.complex_modes import exact_damping
        from cemsim.damping.mse import banded_mse
        from cemsim.plant.build import DEFAULT_DAMPING, track_modes

        props = CaseProperties(base.bands, spec.properties, case.values.get("temperature_F"),
                               case.values.get("vem_batch", 1.0), case.unit_stiffness, case.unit_loss)
        result = banded_mse(structure, base.layout, base.bands, props)
        phi = np.column_stack([result.mode_shape(r) for r in result.rows])
        modal_data = (result.freq_hz, DEFAULT_DAMPING + result.added_damping_pct / 100.0, phi)
        tracked = track_modes(structure, phi, modes, return_mac=True)
        report_of = {int(o["mode"]) - 1: int(o["report_mode"]) for o in identified_overrides(modes)
                     if o["matched_by_name"]}
        rows = {report_of[int(u)]: j for j, u in enumerate(tracked[0]) if int(u) in report_of}
        for m in DAMPED_MODES:
            out[f"added_{m}"] = float(result.rows[rows[m]]["added_damping_pct"]) if m in rows else None
        if spec.compute["exact"]:
            want = [rows[m] for m in DAMPED_MODES if m in rows]
            ex = exact_damping(structure, result, props, indices=[j + 1 for j in want]) if want else None
            exact_of = {j: float(ex.damping_pct[k]) for k, j in enumerate(want)} if want else {}
            for m in DAMPED_MODES:
                out[f"exact_{m}"] = exact_of.get(rows.get(m))
    ol = None
    if spec.compute["openloop"] or spec.compute["controller"]:
        ol = open_loop_rms(structure, modes=modes, intensity=base.intensity)
    if spec.compute["openloop"]:
        for k in KEYS:
            out[f"los_{k}"] = ol["rms_arcsec"][k]
        if spec.compute["mse"]:
            from cemsim.plant import damped_plant

            plant = damped_plant(structure, base.layout, properties=props, undamped_modes=modes, inherent=True,
                                 modal_data=modal_data, tracked=tracked, source=f"sweep case {case.index}")
            rms = _los_rms(plant, base.intensity, 4)
            for k in KEYS:
                out[f"los_damped_{k}"] = rms[k]
            red = {k: 1.0 - rms[k] / ol["rms_arcsec"][k] for k in KEYS}
            out["damped_reduction_x"] = float(np.mean([red[k] for k in KEYS if k.endswith("x")]))
            out["damped_reduction_y"] = float(np.mean([red[k] for k in KEYS if k.endswith("y")]))
    if spec.compute["controller"]:
        out.update(_controller(base, structure, modes, ol, props))
    return out


def _controller(base, structure, modes, ol, props):
    from cemsim.control import design_h2
    from cemsim.control.evaluate import closed_loop_rms, evaluation_plant
    from cemsim.plant import damped_plant

    h2 = base.h2
    try:
        if h2.plant == "damped":  # HAC/PAS: the case's damper properties in the design and the evaluation plant
            properties = props if props is not None else "measured"
            design = damped_plant(structure, h2.layout, identified=h2.identified, properties=properties,
                                  undamped_modes=modes, keep_modes=list(h2.keep_modes), modal_outputs=True,
                                  dynamics=False)
            ctrl = design_h2(h2, design_plant=design)
            plant = damped_plant(structure, h2.layout, identified=True, properties=properties, undamped_modes=modes)
            plant = plant.with_options(sample_rate_hz=h2.sample_rate_hz)
        else:
            ctrl = design_h2(h2, modes)
            plant = evaluation_plant(modes, "undamped", None, h2.sample_rate_hz)
    except CemsimError:
        return {"controller_stable": 0.0, "controller_reduction_x": None, "controller_reduction_y": None}
    cl = closed_loop_rms(ctrl, plant, base.intensity, ol["rms_arcsec"])
    red = cl["reduction"]
    return {"controller_stable": 1.0 if cl["stable"] else 0.0,
            "controller_reduction_x": red["average_x"] if cl["stable"] else None,
            "controller_reduction_y": red["average_y"] if cl["stable"] else None}


# ----------------------------------------------------------------------------------------------------------------
# The result store
# ----------------------------------------------------------------------------------------------------------------
def _column(prefix, name):
    if not _NAME.match(name):
        raise CemsimError(f"{name!r} cannot name a database column")
    return f'"{prefix}{name}"'


class ResultStore:
    """The SQLite database of a sweep: table ``cases`` (one row per case, unique ``case_id``; parameters and results
    as JSON and as one REAL column each, ``p_NAME`` and ``m_METRIC``; status, error, timing, worker) and table
    ``meta`` (the spec's name, its study key, the column lists)."""

    def __init__(self, path, spec=None, definition=None):
        self.path = Path(path)
        try:
            self.db = sqlite3.connect(str(self.path), timeout=30.0)
            self.db.execute("PRAGMA foreign_keys = ON")
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            raise CemsimError(f"{self.path}: not a sweep database ({exc})") from None
        if spec is None:  # reading
            if "cases" not in tables or "meta" not in tables:
                raise CemsimError(f"{self.path}: not a sweep database (no cases and meta tables)")
        else:
            self._prepare(spec, definition, tables)
        meta = dict(self.db.execute("SELECT key, value FROM meta"))
        self.meta = {k: json.loads(v) for k, v in meta.items()}

    def _prepare(self, spec, definition, tables):
        key = study_key(spec, definition)
        params, metrics = list(spec.varied), metric_names(spec, definition)
        if "meta" in tables:
            meta = {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM meta")}
            if meta.get("study_key") != json.loads(json.dumps(key)) or meta.get("parameters") != params:
                raise CemsimError(f"{self.path} holds the sweep {meta.get('name')!r} of another model, computation, "
                                  f"damper treatment or set of varied quantities than {spec.path}: give another --out")
            return
        if tables:
            raise CemsimError(f"{self.path}: an SQLite database that is not a sweep's (tables: "
                              f"{', '.join(sorted(tables))}): give another --out")
        cols = ", ".join([f"{_column('p_', p)} REAL" for p in params] + [f"{_column('m_', m)} REAL" for m in metrics])
        with self.db:
            self.db.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self.db.execute(
                "CREATE TABLE cases (case_id TEXT PRIMARY KEY NOT NULL, case_index INTEGER NOT NULL, "
                "seed INTEGER NOT NULL, status TEXT NOT NULL CHECK (status IN ('done', 'failed')), error TEXT, "
                "parameters TEXT NOT NULL, results TEXT NOT NULL, wall_s REAL, cpu_s REAL, worker TEXT, "
                f"finished_at TEXT NOT NULL{', ' + cols if cols else ''})")
            for k, v in (("name", spec.name), ("description", spec.description), ("spec_path", spec.path),
                         ("model", spec.model),
                         ("study_key", key), ("parameters", params), ("metrics", metrics),
                         ("units", _units(spec, definition)), ("created", time.strftime("%Y-%m-%d %H:%M:%S"))):
                self.db.execute("INSERT INTO meta VALUES (?, ?)", (k, json.dumps(v)))

    def done_ids(self):
        return {r[0] for r in self.db.execute("SELECT case_id FROM cases")}

    def add(self, case, seed, outcome):
        """Store a finished case and commit (a case already stored raises: ids are unique)."""
        params, metrics = self.meta["parameters"], self.meta["metrics"]
        res = outcome["results"]
        row = [case.case_id, case.index, seed, outcome["status"], outcome["error"], json.dumps(case.parameters()),
               json.dumps(_finite(res)), outcome["wall_s"], outcome["cpu_s"], outcome["worker"],
               time.strftime("%Y-%m-%d %H:%M:%S")]
        row += [case.values.get(p) for p in params] + [_real(res.get(m)) for m in metrics]
        names = ["case_id", "case_index", "seed", "status", "error", "parameters", "results", "wall_s", "cpu_s",
                 "worker", "finished_at"] + [_column("p_", p) for p in params] + [_column("m_", m) for m in metrics]
        with self.db:
            self.db.execute(f"INSERT INTO cases ({', '.join(names)}) VALUES ({', '.join('?' * len(names))})", row)

    def rows(self):
        """Every stored case as a dict (parameters and results decoded)."""
        cur = self.db.execute("SELECT case_id, case_index, seed, status, error, parameters, results, wall_s, cpu_s, "
                              "worker FROM cases ORDER BY case_index")
        keys = ("case_id", "case_index", "seed", "status", "error", "parameters", "results", "wall_s", "cpu_s",
                "worker")
        out = []
        for r in cur:
            d = dict(zip(keys, r))
            d["parameters"], d["results"] = json.loads(d["parameters"]), json.loads(d["results"])
            out.append(d)
        return out

    def close(self):
        self.db.close()


def open_store(path, spec=None):
    """The :class:`ResultStore` at ``path``: created (or checked against) ``spec``, or read when spec is None."""
    return ResultStore(path, spec)


def _real(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _finite(d):
    return {k: _real(v) for k, v in d.items()}


def _units(spec, definition=None):
    from cemsim.structure import load_model

    definition = load_model(spec.model) if definition is None else definition
    out = {n: definition.parameters[n].unit or "-" for n in spec.parameters}
    out.update({"vem_batch": "-", "temperature_F": "deg F"})
    for m in metric_names(spec, definition):
        out[m] = ("Hz" if m.startswith("f_") else "%" if m.startswith(("added_", "exact_")) else
                  "arc-sec" if m.startswith("los_") else "-")
    return out


# ----------------------------------------------------------------------------------------------------------------
# Running
# ----------------------------------------------------------------------------------------------------------------
def pending_cases(spec, out, done=False):
    """The cases of ``spec`` that the database ``out`` does not hold yet (with ``done``: those it holds); a missing
    database holds none (it is not created here)."""
    from cemsim.structure import load_model

    spec = load_sweep_spec(spec) if not isinstance(spec, SweepSpec) else spec
    definition = load_model(spec.model)
    cases = generate_cases(spec, definition)
    if not Path(out).exists():
        return [] if done else cases
    store = ResultStore(out, spec, definition)
    try:
        held = store.done_ids()
    finally:
        store.close()
    return [c for c in cases if (c.case_id in held) == done]


@dataclass(frozen=True)
class SweepRun:
    """What :func:`run_sweep` did: case counts, the backend and the time (s)."""

    name: str
    database: str
    total: int
    skipped: int
    run: int
    failed: int
    backend: str
    wall_s: float
    cases_per_s: float
    lost: int = 0  # cases whose worker died (not stored: a restart runs them)

    def as_dict(self):
        return dict(self.__dict__)


def run_sweep(spec, out, *, client=None, progress=True, limit=None):
    """Run the cases of ``spec`` (a :class:`SweepSpec` or a path) that the database ``out`` does not hold yet.

    Parameters
    ----------
    spec : SweepSpec or path
    out : path
        The SQLite database (created when missing; checked against the spec when it exists).
    client : dask.distributed.Client, optional
        Run the cases on this cluster (the shared model and modes scattered once); serially without.
    progress : bool
        A progress bar on stderr.
    limit : int, optional
        Run at most this many of the pending cases (the rest stay pending).

    Returns
    -------
    SweepRun
    """
    from cemsim.progress import progress_bar
    from cemsim.structure import load_model

    spec = load_sweep_spec(spec) if not isinstance(spec, SweepSpec) else spec
    definition = load_model(spec.model)
    cases = generate_cases(spec, definition)
    store = ResultStore(out, spec, definition)
    try:
        done = store.done_ids()
        pending = [c for c in cases if c.case_id not in done]
        skipped = len(cases) - len(pending)
        if limit is not None:
            pending = pending[:max(0, int(limit))]
        t0 = time.perf_counter()
        failed = lost = 0
        bar = progress_bar(len(cases), f"sweep {spec.name}", "case", progress, initial=skipped)
        backend = "serial" if client is None else str(client.scheduler.address)
        if pending:
            base = _Base(spec)
            by_id = {c.case_id: c for c in pending}
            if client is None:
                for c in pending:
                    outcome = run_case(base, c)
                    store.add(c, spec.seed, outcome)
                    failed += outcome["status"] == "failed"
                    bar.update(1)
            else:
                from distributed import KilledWorker, as_completed

                shared = client.scatter(base, broadcast=True)
                futures = client.map(run_case, [shared] * len(pending), pending, pure=False)
                try:
                    for fut in as_completed(futures):
                        try:
                            outcome = fut.result()
                        except KilledWorker:  # the case took its worker down (each time it was tried): not stored
                            lost += 1
                            continue
                        store.add(by_id[outcome["case_id"]], spec.seed, outcome)
                        failed += outcome["status"] == "failed"
                        bar.update(1)
                finally:
                    client.cancel(futures)
        bar.close()
        wall = time.perf_counter() - t0
        ran = len(pending) - lost
        return SweepRun(spec.name, str(out), len(cases), skipped, ran, failed, backend, wall,
                        ran / wall if ran and wall > 0 else math.nan, lost)
    finally:
        store.close()


# ----------------------------------------------------------------------------------------------------------------
# Summary and plots
# ----------------------------------------------------------------------------------------------------------------
def report_values(meta):
    """The report's value of each result column of a sweep database (those the report has): {metric: (value,
    source)}: Table 2.1 FEM frequencies, Table 4.13 (measured) or 4.11 (predicted) added damping, Table 3.1 and
    4.17 predicted RMS LOS, and the controller's predicted reductions (report §3.3.4 and the tables of
    :data:`cemsim.control.evaluate.REPORT`)."""
    from cemsim.damping.study import report_damping
    from cemsim.openloop import KEYS, TABLE_3_1, TABLE_4_17
    from cemsim.structure import load_model

    key = meta.get("study_key", {})
    compute = key.get("compute", {})
    out = {}
    metrics = set(meta.get("metrics", []))
    try:  # the spec's model (a name or a file), else the model of that name
        definition = load_model(meta.get("model") or key.get("model"))
        refs = {int(r["index"]): r for r in definition.extras.get("reference_modes", [])}
    except CemsimError:
        refs = {}
    for m, r in refs.items():
        if f"f_{m}" in metrics:
            out[f"f_{m}"] = (float(r["freq_hz"]), "Table 2.1 FEM")
    props = key.get("dampers", {}).get("properties")
    if props in ("measured", "predicted"):
        source, _f, pct = report_damping(props)
        for m in DAMPED_MODES:
            for prefix in ("added", "exact"):
                if f"{prefix}_{m}" in metrics and m <= len(pct):
                    out[f"{prefix}_{m}"] = (float(pct[m - 1]), f"Table {'4.13' if props == 'measured' else '4.11'}")
    for k in KEYS:
        if f"los_{k}" in metrics:
            out[f"los_{k}"] = (TABLE_3_1["predicted"][k], "Table 3.1 predicted")
        if f"los_damped_{k}" in metrics:
            out[f"los_damped_{k}"] = (TABLE_4_17["predicted_damped"][k], "Table 4.17 predicted")
    if "damped_reduction_x" in metrics:
        red = {k: 1.0 - TABLE_4_17["predicted_damped"][k] / TABLE_3_1["predicted"][k] for k in KEYS}
        out["damped_reduction_x"] = (float(np.mean([red[k] for k in KEYS if k.endswith("x")])),
                                     "Tables 4.17 / 3.1 predicted")
        out["damped_reduction_y"] = (float(np.mean([red[k] for k in KEYS if k.endswith("y")])),
                                     "Tables 4.17 / 3.1 predicted")
    ctrl = compute.get("controller")
    if ctrl and "controller_reduction_x" in metrics:
        from cemsim.control import load_h2_spec
        from cemsim.control.evaluate import report_reductions

        try:
            name = load_h2_spec(ctrl).name
        except CemsimError:
            name = ctrl
        red = report_reductions(name)
        if red is not None:
            for axis in ("x", "y"):
                out[f"controller_reduction_{axis}"] = (float(red["predicted"][f"average_{axis}"]),
                                                       f"report {name} predicted")
    return out


def summarize(path):
    """Quantiles of each result column of a sweep database and where the report's value falls in them.

    Returns
    -------
    dict
        ``{"name", "database", "cases", "done", "failed", "units", "parameters": {name: stats},
        "metrics": {name: stats}}`` with stats ``{"n", "mean", "std", "min", "max", "quantiles": {"5": ..},
        "report", "report_source", "report_percentile"}`` (the share of cases at or below the report's value, %).
    """
    store = ResultStore(path)
    try:
        meta = store.meta
        rows = store.rows()
    finally:
        store.close()
    done = [r for r in rows if r["status"] == "done"]
    refs = report_values(meta)

    def stats(values, ref=None):
        v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
        s = {"n": int(v.size)}
        if v.size:
            s.update({"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
                      "min": float(v.min()), "max": float(v.max()),
                      "quantiles": {f"{100 * q:g}": float(np.quantile(v, q)) for q in QUANTILES}})
        if ref is not None:
            s["report"], s["report_source"] = ref
            s["report_percentile"] = float(100.0 * np.mean(v <= ref[0])) if v.size else None
        return s

    params = {p: stats([r["parameters"]["values"].get(p) for r in done]) for p in meta["parameters"]}
    metrics = {m: stats([r["results"].get(m) for r in done], refs.get(m)) for m in meta["metrics"]}
    return {"name": meta.get("name"), "database": str(path), "cases": len(rows), "done": len(done),
            "failed": len(rows) - len(done), "units": meta.get("units", {}), "parameters": params,
            "metrics": metrics, "wall_s_per_case": float(np.mean([r["wall_s"] for r in rows])) if rows else None}


def summary_table(summary):
    """A text table of :func:`summarize`'s result."""
    units = summary["units"]
    head = f"{'quantity':<26} {'unit':<8} {'n':>4} {'5 %':>9} {'25 %':>9} {'median':>9} {'75 %':>9} {'95 %':>9}   " \
           f"{'report':>9}  {'at':>6}"
    lines = [f"Sweep {summary['name']!r}: {summary['done']} cases done, {summary['failed']} failed "
             f"({summary['database']})", head]

    def line(name, s):
        if not s.get("n"):
            return f"{name:<26} {units.get(name, '-'):<8} {0:>4}"
        q = s["quantiles"]
        unit = units.get(name, "-")
        scale = 100.0 if name.endswith(("reduction_x", "reduction_y")) else 1.0
        unit = "%" if scale == 100.0 else unit
        cells = " ".join(f"{scale * q[k]:>9.4g}" for k in ("5", "25", "50", "75", "95"))
        ref = f"{scale * s['report']:>9.4g}  {s['report_percentile']:>5.0f}%" if s.get("report") is not None else ""
        return f"{name:<26} {unit:<8} {s['n']:>4} {cells}   {ref}"

    lines.append("varied:")
    lines += [line(n, s) for n, s in summary["parameters"].items()]
    lines.append("results (report value, and the share of cases at or below it):")
    lines += [line(n, s) for n, s in summary["metrics"].items()]
    return "\n".join(lines)


def plot_summary(path, out, metrics=None, max_panels=48):
    """Histograms of a sweep database's result columns, each with the report's value marked (a red line) and the
    median (dashed); ``metrics``: the columns to draw (default: those the report has a value for, then the rest),
    at most ``max_panels``. Written atomically to ``out`` (PNG, SVG or PDF)."""

    from cemsim.viz.plots import _pyplot

    summary = summarize(path)
    store = ResultStore(path)
    try:
        rows = [r for r in store.rows() if r["status"] == "done"]
    finally:
        store.close()
    all_metrics = list(summary["metrics"])
    if metrics is None:
        with_ref = [m for m in all_metrics if summary["metrics"][m].get("report") is not None]
        metrics = with_ref + [m for m in all_metrics if m not in with_ref and m != "controller_stable"]
    metrics = [m for m in metrics if summary["metrics"].get(m, {}).get("n")][:max_panels]
    if not metrics:
        raise CemsimError(f"{path}: no finished case has results to plot")
    plt = _pyplot()
    ncol = min(4 if len(metrics) <= 24 else 6, len(metrics))
    nrow = math.ceil(len(metrics) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.5 * nrow), squeeze=False)
    units = summary["units"]
    for ax, m in zip(axes.ravel(), metrics):
        s = summary["metrics"][m]
        scale = 100.0 if m.endswith(("reduction_x", "reduction_y")) else 1.0
        v = scale * np.array([r["results"][m] for r in rows if r["results"].get(m) is not None], float)
        ax.hist(v, bins=min(30, max(5, int(np.sqrt(v.size)) + 1)), color="tab:blue", alpha=0.8)
        ax.axvline(scale * s["quantiles"]["50"], color="k", ls="--", lw=1)
        title = m
        if s.get("report") is not None:
            ax.axvline(scale * s["report"], color="tab:red", lw=2)
            title += f"\nreport {scale * s['report']:.4g}: {s['report_percentile']:.0f} % of cases below"
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("%" if scale == 100.0 else units.get(m, ""), fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(metrics):]:
        ax.axis("off")
    fig.suptitle(f"sweep {summary['name']}: {summary['done']} cases (red: the report's value, dashed: the median)",
                 fontsize=10)
    fig.tight_layout()
    from cemsim.io.atomic import atomic_path

    out = Path(out)
    try:
        with atomic_path(out) as tmp:  # an interrupted run leaves an earlier picture intact
            fig.savefig(tmp, dpi=100)
    finally:
        plt.close(fig)
    return out
