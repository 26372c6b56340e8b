"""Sensitivity of the report comparisons to the model's declared physical parameters (beyond the report).

The report gives no finite element deck: every mass, stiffness factor and length of ``models/cem_phase2.toml``
is assumed or tuned (models/README.md). A user who questions a comparison wants to know which of them moves it.
:func:`parameter_sensitivity` rebuilds the model with each parameter moved alone to ``1 - step`` and
``1 + step`` times its value (clipped to its declared bounds) and evaluates, on each side, the whole chain the
report ran on its own model:

- the Table 2.1 frequency errors (%) of report modes 7-11 (modes matched by name, as ``cemsim modes``);
- the undamped open-loop RMS LOS (Table 3.1 route, OSS #1 x calibrated to 167.3 arc-sec on each model) as
  ratios to Table 3.1's predicted column;
- a controller (default H2/LQG A1.4 with the report's printed weights) **re-synthesized on the perturbed
  model** and closed on that model's evaluation plant: its average x / y RMS LOS reduction from the open loop
  (:func:`cemsim.control.evaluate.closed_loop_rms`, the RMS part of ``cemsim design``).

The normalized sensitivity of a metric m is the difference dm / d(ln p) over the two sides (a central
difference, one-sided where a bound clips a side); for the frequencies it is d(ln f) / d(ln p). To first order
(eigenvalue perturbation of a mass-normalized mode) that is 0.5 times the mode's elastic strain-energy share in
the members a stiffness parameter scales, and for a mass -0.5 times its kinetic-energy share plus half the share
of the geometric stiffness its gravity load adds (tests/test_sensitivity.py checks both against the re-solved
modes).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path

from cemsim.errors import CemsimError

__all__ = ["SensitivityResult", "evaluate_point", "parameter_sensitivity", "tuned_parameters"]

FREQ_MODES = (7, 8, 9, 10, 11)


def tuned_parameters(definition):
    """Names of the parameters the calibration tunes (those declared with ``bounds``), in file order."""
    raw = definition.extras["raw"].get("parameters", {})
    return [name for name, entry in raw.items() if isinstance(entry, dict) and "bounds" in entry]


def evaluate_point(definition, controller="h2-a1.4"):
    """The sensitivity metrics of one model definition (a JSON-ready dict).

    ``controller``: an :class:`~cemsim.control.h2.H2Spec` or its name/path, synthesized on this model's modes
    and closed on its evaluation plant (the damped one of its layout for a damped specification, HAC/PAS).

    Returns ``{"freq_hz": {mode: f}, "freq_error_pct": {mode: %}, "los_ratio": {output: ratio to Table 3.1},
    "controller": {"stable", "reduction_x", "reduction_y", "reduction": {output: ...}}}``; report modes that
    are not matched are left out, and a controller that cannot be synthesized on this model gives
    ``{"error": message}``.
    """
    from cemsim.calibrate import calibration_targets
    from cemsim.control import design_h2, load_h2_spec
    from cemsim.control.evaluate import closed_loop_rms, evaluation_plant
    from cemsim.modal import solve_modes
    from cemsim.openloop import KEYS, TABLE_3_1, open_loop_rms
    from cemsim.reference import match_modes
    from cemsim.structure import build_structure

    structure = build_structure(definition, cross_check=False)
    modes = solve_modes(structure)
    refs = {int(t["index"]): t for t in calibration_targets(definition)}
    matches = match_modes(modes.table(), [refs[m] for m in FREQ_MODES if m in refs])
    freq = {str(m.index): float(m.matched_freq_hz) for m in matches if m.matched_index is not None}
    err = {k: 100.0 * (f / float(refs[int(k)]["freq_hz"]) - 1.0) for k, f in freq.items()}
    ol = open_loop_rms(structure, modes=modes)
    ratio = {k: ol["rms_arcsec"][k] / TABLE_3_1["predicted"][k] for k in KEYS}
    out = {"freq_hz": freq, "freq_error_pct": err, "los_ratio": ratio}
    spec = load_h2_spec(controller) if isinstance(controller, (str, Path)) else controller
    try:
        ctrl = design_h2(spec, modes)
        plant = evaluation_plant(modes, spec.plant, spec.layout, spec.sample_rate_hz)
    except CemsimError as exc:
        out["controller"] = {"name": spec.name, "error": str(exc)}
        return out
    cl = closed_loop_rms(ctrl, plant, ol["disturbance_intensity"], ol["rms_arcsec"])
    red = cl["reduction"]
    out["controller"] = {"name": spec.name, "stable": cl["stable"], "reduction_x": red["average_x"],
                         "reduction_y": red["average_y"], "reduction": red["per_output"]}
    return out


def _side_values(definition, name, step):
    """The low and high values of parameter ``name`` (1 -+ step times its value, clipped to its bounds)."""
    raw = definition.extras["raw"]["parameters"][name]
    value = raw.get("value") if isinstance(raw, dict) else raw
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise CemsimError(f"model {definition.name!r}: parameter {name!r} = {value!r}; a relative sensitivity "
                          "needs a positive value")
    value = float(value)
    lo, hi = value * (1.0 - step), value * (1.0 + step)
    if "bounds" in raw:  # the model loader has checked low < high and the value inside: hi > lo stays
        b_lo, b_hi = (float(b) for b in raw["bounds"])
        lo, hi = max(lo, b_lo), min(hi, b_hi)
    return value, lo, hi


@dataclass(frozen=True)
class SensitivityResult:
    """Results of :func:`parameter_sensitivity`.

    ``base``: the metrics of the unperturbed model (:func:`evaluate_point`); ``parameters``: per parameter
    ``{"name", "value", "low", "high", "unit", "at_low", "at_high", "sensitivity"}`` (values in ``unit``, the model
    file's unit of the parameter, "" for a factor) with ``sensitivity`` the central
    differences per unit ln p over the two sides (``"d_ln_f"`` per report mode, ``"reduction_x"``, ``"reduction_y"`` and
    ``"los_ratio"`` per output); ``step``, ``controller``, ``model``, ``backend``.
    """

    model: str
    controller: str
    step: float
    base: dict
    parameters: list
    backend: str

    def as_dict(self):
        from cemsim.jsonable import jsonable

        return jsonable(self.__dict__)

    def reduction_range(self, axis="y"):
        """(smallest, largest) average ``axis`` LOS reduction over every evaluated model, base included."""
        key = f"reduction_{axis}"
        values = [self.base["controller"].get(key)]
        for p in self.parameters:
            values += [p["at_low"]["controller"].get(key), p["at_high"]["controller"].get(key)]
        values = [v for v in values if v is not None and math.isfinite(v)]
        return (min(values), max(values)) if values else (math.nan, math.nan)

    def table(self):
        """A text table: per parameter its range, the controller's x / y reductions at the two ends and the
        frequency sensitivities d ln f / d ln p of report modes 7-11."""
        fcols = " ".join(f"{'f' + str(m):>7}" for m in FREQ_MODES)
        title = f"{self.controller} reduction (%)"
        head = [f"{'':<28} {'':>10} {'':>8} {'':>21}   {title:^35}   d ln f / d ln p of report mode",
                f"{'parameter':<28} {'value':>10} {'unit':<8} {'low .. high':>21}   {'x low / high':>17} "
                f"{'y low / high':>17}   " + fcols]
        b = self.base["controller"]
        lines = head + [f"{'(base)':<28} {'':>10} {'':<8} {'':>21}   {_pct(b.get('reduction_x')):>17} "
                        f"{_pct(b.get('reduction_y')):>17}"]
        for p in self.parameters:
            lo, hi = p["at_low"]["controller"], p["at_high"]["controller"]
            s = p["sensitivity"]["d_ln_f"]
            lines.append(f"{p['name']:<28} {p['value']:>10.4g} {p.get('unit') or '-':<8} "
                         f"{p['low']:>10.4g} .. {p['high']:<9.4g}  "
                         f"{_pct(lo.get('reduction_x')) + ' / ' + _pct(hi.get('reduction_x')):>17} "
                         f"{_pct(lo.get('reduction_y')) + ' / ' + _pct(hi.get('reduction_y')):>17}   "
                         + " ".join(f"{s.get(str(m), math.nan):>+7.3f}" for m in FREQ_MODES))
        return "\n".join(lines)

    def plot(self, path, axis="y", requirement=None):
        """A tornado chart of the controller's average ``axis`` reduction at the two ends of each parameter's
        range, the base value as a line (and ``requirement``, a fraction, as a dashed line)."""
        from cemsim.viz.plots import _pyplot

        plt = _pyplot()
        key = f"reduction_{axis}"
        base = self.base["controller"].get(key, math.nan)
        rows = sorted(self.parameters, key=lambda p: _spread(p, key))
        fig, ax = plt.subplots(figsize=(7.5, 0.32 * len(rows) + 1.6))
        for i, p in enumerate(rows):
            lo = 100 * p["at_low"]["controller"].get(key, math.nan)
            hi = 100 * p["at_high"]["controller"].get(key, math.nan)
            ax.barh(i, lo - 100 * base, left=100 * base, color="tab:blue", height=0.6,
                    label=f"low side (-{100 * self.step:g} % or its bound)" if i == 0 else None)
            ax.barh(i, hi - 100 * base, left=100 * base, color="tab:orange", height=0.6,
                    label=f"high side (+{100 * self.step:g} % or its bound)" if i == 0 else None)
        ax.axvline(100 * base, color="k", lw=1)
        if requirement is not None:
            ax.axvline(100 * requirement, color="tab:red", ls="--", lw=1, label=f"acceptance {100 * requirement:g} %")
        ax.set_yticks(range(len(rows)), [p["name"] for p in rows])
        ax.set_xlabel(f"{self.controller}: average {axis} RMS LOS reduction from open loop (%)")
        ax.set_title(f"{self.model}: each parameter moved alone (bounds clip the step)", fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
        fig.tight_layout()
        from cemsim.io.atomic import atomic_path

        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110)
        finally:
            plt.close(fig)
        return path


def _pct(x):
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def _spread(p, key):
    a, b = p["at_low"]["controller"].get(key, math.nan), p["at_high"]["controller"].get(key, math.nan)
    return abs(b - a) if math.isfinite(a) and math.isfinite(b) else -1.0


def _differences(name, value, lo, hi, at_lo, at_hi):
    d = math.log(hi / lo)
    sens = {"d_ln_f": {k: math.log(at_hi["freq_hz"][k] / f) / d for k, f in at_lo["freq_hz"].items()
                       if k in at_hi["freq_hz"]},
            "los_ratio": {k: (at_hi["los_ratio"][k] - r) / d for k, r in at_lo["los_ratio"].items()}}
    c_lo, c_hi = at_lo["controller"], at_hi["controller"]
    for key in ("reduction_x", "reduction_y"):
        a, b = c_lo.get(key), c_hi.get(key)
        sens[key] = (b - a) / d if a is not None and b is not None and math.isfinite(a) and math.isfinite(b) \
            else None
    return {"name": name, "value": value, "low": lo, "high": hi, "at_low": at_lo, "at_high": at_hi,
            "sensitivity": sens}


def parameter_sensitivity(model=None, parameters=None, step=0.1, controller="h2-a1.4", client=None, progress=True):
    """One-at-a-time sensitivity of the report comparisons to the model's declared parameters.

    Parameters
    ----------
    model : ModelDefinition, str, path or None
        The model (default: cem_phase2).
    parameters : sequence of str, optional
        Parameter names of the model file; default: the ones the calibration tunes (declared with ``bounds``).
    step : float
        Relative step, 0 < step < 1 (default 0.1: each parameter at 0.9 and 1.1 times its value, clipped to
        its bounds).
    controller : str
        An H2 controller specification (name or path), re-synthesized on every model (default h2-a1.4 with
        the printed weights).
    client : dask.distributed.Client, optional
        Evaluate the models on this cluster; serial without.
    progress : bool
        A tqdm bar on stderr with the number of cases as total (serial or on the cluster).

    Returns
    -------
    SensitivityResult
    """
    from cemsim.control import controller_kind, load_h2_spec
    from cemsim.parallel import evaluate_cases
    from cemsim.structure import ModelDefinition, load_model

    if not (isinstance(step, numbers.Real) and math.isfinite(step) and 0.0 < step < 1.0):
        raise CemsimError(f"step must be a number between 0 and 1 (a relative change), got {step!r}")
    if controller_kind(controller) != "h2":
        raise CemsimError(f"{controller}: the sensitivity study re-synthesizes an H2 controller on every model; "
                          "an LVF law is not designed on the model")
    spec = load_h2_spec(controller)  # a bad file fails here, before any model is built (and loads nowhere else)
    definition = model if isinstance(model, ModelDefinition) else load_model(model)
    declared = definition.extras["raw"].get("parameters", {})
    names = tuned_parameters(definition) if parameters is None else list(parameters)
    unknown = [n for n in names if n not in declared]
    if unknown:
        raise CemsimError(f"model {definition.name!r} declares no parameter {unknown[0]!r} "
                          f"(its parameters: {', '.join(declared)})")
    if not names:
        raise CemsimError(f"model {definition.name!r}: no parameters to study (none is declared with bounds)")
    sides = [(n, *_side_values(definition, n, step)) for n in names]
    variants = [definition]
    for n, _value, lo, hi in sides:
        variants += [definition.with_parameters(**{n: lo}), definition.with_parameters(**{n: hi})]
    points, backend = evaluate_cases(evaluate_point, variants, extra=(spec,), client=client, progress=progress,
                                     desc="sensitivity", unit="model")
    if "error" in points[0]["controller"]:
        raise CemsimError(f"{controller}: the controller cannot be synthesized on the unperturbed model "
                          f"{definition.name!r}: {points[0]['controller']['error']}")
    rows = [{**_differences(n, value, lo, hi, points[1 + 2 * i], points[2 + 2 * i]),
             "unit": definition.parameters[n].unit} for i, (n, value, lo, hi) in enumerate(sides)]
    return SensitivityResult(definition.name, spec.name, float(step), points[0], rows, backend)
