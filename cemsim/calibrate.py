"""Model updating: tune a model's declared physical parameters to the report's modal frequencies.

The parameters tuned are the model file's ``[parameters.X]`` entries that declare ``bounds``; the
targets are the file's ``[[extras.reference_modes]]`` (Table 2.1's FEM column for the CEM), any
``[[extras.calibration_targets]]`` (e.g. the first cable-mode family of Table 4.13) and any
``[[extras.energy_targets]]`` (a report mode's percent strain energy in a group, Table 4.7) and any
``[[extras.los_ratio_targets]]`` (the ratio of two open-loop RMS LOS outputs of Table 3.1, which does not
depend on the disturbance intensity; :func:`_los_ratio_residuals`). Each target is
matched to a computed mode by its plain-words name (:func:`cemsim.reference.match_modes`) and the
residual is the log frequency ratio, so that 1 % of error counts the same at 0.13 Hz and at 9.9 Hz.
The part of an error beyond its target's ``tolerance_pct`` counts :data:`TOLERANCE_PENALTY` times more
(an exterior penalty): the tolerances are the acceptance of the calibration, and a plain sum of squares
would let one target sit outside its tolerance while others keep room inside theirs.
:func:`scipy.optimize.least_squares` works in the logarithm of the parameters within their bounds.

With ``write=True`` the tuned values are written back into the model file with provenance
``tuned by cemsim calibrate ...``; nothing else in the file changes.
"""

from __future__ import annotations

import datetime
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.optimize as so

from cemsim.errors import CemsimError, ModelFileError
from cemsim.modal import solve_modes
from cemsim.reference import match_modes
from cemsim.structure import build_structure, load_model

__all__ = ["CalibrationResult", "calibrate", "calibration_targets", "evaluate", "write_parameters"]

#: residual added when a target is matched only by mode number, not by its name
NAME_PENALTY = 0.05
#: residual added when an ``ordered`` target is matched at another mode number than the report's
ORDER_PENALTY = 0.2
#: factor on the part of a log frequency error beyond the target's tolerance (exterior penalty)
TOLERANCE_PENALTY = 10.0


def calibration_targets(definition):
    """Targets of a model: its reference modes plus its extra calibration targets (list of dicts)."""
    targets = list(definition.extras.get("reference_modes", []))
    targets += list(definition.extras.get("calibration_targets", []))
    return targets


def evaluate(definition, targets=None, fmax=30.0):
    """Build and solve a model, and match its modes to the targets.

    Returns
    -------
    (matches, modes) : list of :class:`~cemsim.reference.ModeMatch`, :class:`~cemsim.modal.Modes`
    """
    targets = calibration_targets(definition) if targets is None else targets
    modes = solve_modes(build_structure(definition, cross_check=False), fmax=fmax)
    return match_modes(modes.table(), targets), modes


def _energy_residuals(definition, matches, modes):
    """Residuals of ``[[extras.energy_targets]]``: a report mode's percent strain energy in a group,
    (ours - report) / 100 times the target's weight (a mode that is not matched counts as 0 %)."""
    targets = definition.extras.get("energy_targets", [])
    if not targets:
        return np.zeros(0)
    by_report = {m.index: m.matched_index for m in matches}
    shares = modes.element_energy().shares("group")
    out = []
    for t in targets:
        idx = by_report.get(int(t["mode"]))
        ours = 0.0 if idx is None else float(shares.get(t["group"], np.zeros(len(modes)))[idx - 1])
        out.append(float(t.get("weight", 1.0)) * (ours - float(t["percent"])) / 100.0)
    return np.array(out)


def _los_ratio_residuals(definition, modes):
    """Residuals of ``[[extras.los_ratio_targets]]``: the ratio of two undamped open-loop RMS LOS outputs
    (:func:`cemsim.openloop.open_loop_rms`'s plant, Table 2.1 ID frequencies and damping) against the report's,
    as a log error; the part beyond the target's ``tolerance_factor`` counts :data:`TOLERANCE_PENALTY` times
    more. Each target: ``output``, ``reference`` (the output it is divided by), ``ratio``, ``weight``."""
    targets = definition.extras.get("los_ratio_targets", [])
    if not targets:
        return np.zeros(0)
    rms = los_ratio_values(modes, targets)
    out = []
    for t, ours in zip(targets, rms):
        error = np.log(ours / float(t["ratio"]))
        excess = max(0.0, abs(error) - np.log(float(t.get("tolerance_factor", 1.6))))
        out.append(float(t.get("weight", 1.0)) * (error + np.copysign(TOLERANCE_PENALTY * excess, error)))
    return np.array(out)


def los_ratio_values(modes, targets):
    """The model's values of ``los_ratio_targets`` (output RMS / reference RMS) for solved ``modes``."""
    from cemsim.openloop import KEYS, _los_rms
    from cemsim.plant import plant_from_modes

    rms = _los_rms(plant_from_modes(modes, identified=True), 1.0, 4)
    for t in targets:
        for key in (t["output"], t["reference"]):
            if key not in KEYS:
                raise CemsimError(f"los_ratio_targets: unknown output {key!r} (one of {', '.join(KEYS)})")
    return [rms[t["output"]] / rms[t["reference"]] for t in targets]


def _all_residuals(definition, matches, targets, modes):
    return np.concatenate([_residuals(matches, targets), _energy_residuals(definition, matches, modes),
                           _los_ratio_residuals(definition, modes)])


def _residuals(matches, targets):
    """Weighted log-frequency errors; a target matched only by number adds :data:`NAME_PENALTY`, an
    ``ordered`` target at another mode number than the report's :data:`ORDER_PENALTY`, and the part of the
    error beyond the target's tolerance (``tolerance_pct``, default 10) counts :data:`TOLERANCE_PENALTY`
    times more."""
    out = np.empty(len(matches))
    for k, (m, t) in enumerate(zip(matches, targets)):
        weight = float(t.get("weight", 1.0))
        if m.matched_freq_hz is None:
            out[k] = weight * 1.0
            continue
        penalty = 0.0 if m.by_name else NAME_PENALTY
        if t.get("ordered", False) and m.matched_index != m.index:
            penalty += ORDER_PENALTY
        error = np.log(m.matched_freq_hz / m.freq_hz)
        excess = max(0.0, abs(error) - np.log1p(float(t.get("tolerance_pct", 10.0)) / 100.0))
        out[k] = weight * (error + np.copysign(penalty + TOLERANCE_PENALTY * excess, error))
    return out


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`."""

    model: str
    path: str
    parameters: dict  # name -> {"initial", "tuned", "bounds", "unit" (the model file's), "source"}
    before: list  # ModeMatch
    after: list
    cost_before: float
    cost_after: float
    evaluations: int
    seconds: float
    message: str
    written: bool = False
    history: list = field(default_factory=list)
    ordered: list = field(default_factory=list)  # per target: must it sit at the report's mode number?
    los_ratios: list = field(default_factory=list)  # per los_ratio_target: {"target", "before", "after"}

    def target_met(self, k):
        """Target ``k`` met after calibration: by name, within tolerance and, if ordered, at its mode number."""
        m = self.after[k]
        ordered = self.ordered[k] if k < len(self.ordered) else False
        return m.within_tolerance and (not ordered or m.matched_index == m.index)

    def as_dict(self):
        return {"model": self.model, "path": self.path, "parameters": self.parameters,
                "before": [m.as_dict() for m in self.before], "after": [m.as_dict() for m in self.after],
                "cost_before": self.cost_before, "cost_after": self.cost_after,
                "evaluations": self.evaluations, "seconds": self.seconds, "message": self.message,
                "written": self.written, "los_ratios": self.los_ratios}

    def summary(self):
        lines = [f"Calibration of {self.model} ({self.evaluations} model evaluations, {self.seconds:.0f} s): "
                 f"{self.message}", "", f"{'parameter':<28} {'initial':>12} {'tuned':>12}   {'unit':<8} bounds"]
        for name, p in self.parameters.items():
            lines.append(f"{name:<28} {p['initial']:12.5g} {p['tuned']:12.5g}   {p.get('unit') or '-':<8} "
                         f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]")
        lines += ["", f"{'report mode':<34} {'report Hz':>9} {'before':>9} {'after':>9} {'error':>8}  ok"]
        for k, (b, a) in enumerate(zip(self.before, self.after)):
            before = "-" if b.matched_freq_hz is None else f"{b.matched_freq_hz:9.4f}"
            after = "-" if a.matched_freq_hz is None else f"{a.matched_freq_hz:9.4f}"
            err = "" if a.error_pct is None else f"{a.error_pct:+7.2f}%"
            lines.append(f"{a.index:>3} {a.description:<30} {a.freq_hz:9.3f} {before:>9} {after:>9} {err:>8}  "
                         f"{'yes' if self.target_met(k) else 'NO'}")
        if self.los_ratios:
            lines += ["", f"{'Table 3.1 LOS RMS ratio':<34} {'report':>9} {'before':>9} {'after':>9} {'factor':>8}"]
            for r in self.los_ratios:
                t = r["target"]
                lines.append(f"    {t['output'] + ' / ' + t['reference']:<30} {t['ratio']:9.4f} {r['before']:9.4f} "
                             f"{r['after']:9.4f} {r['after'] / t['ratio']:8.3f}")
        lines.append(f"\ncost (sum of squared log errors): {self.cost_before:.4g} -> {self.cost_after:.4g}"
                     + ("; tuned values written to " + self.path if self.written else ""))
        return "\n".join(lines)


def calibrate(model=None, names=None, write=False, max_evaluations=400, progress=True, fmax=30.0,
              start=None):
    """Tune the bounded parameters of a model file to its reference modes.

    Parameters
    ----------
    model : str or path, optional
        Model file or shipped model name (default model if None).
    names : list of str, optional
        Parameters to tune (default: all that declare ``bounds``).
    write : bool
        Write the tuned values back into the model file.
    max_evaluations : int
        The most models evaluated, the initial model and the optimizer's finite-difference Jacobians included
        (the tuned model reported is the best of them: it is not evaluated again).
    progress : bool
        Show a tqdm progress bar on stderr.
    start : dict, optional
        Starting values (file units) for some of the tuned parameters instead of the file's values.

    Returns
    -------
    CalibrationResult
    """
    definition = load_model(model)
    path = definition.source_path
    params = definition.parameters
    if names is None:
        names = [n for n, p in params.items() if p.bounds is not None]
    for n in names:
        if n not in params:
            raise ModelFileError(path, f"parameters.{n}", "no such parameter to calibrate")
        if params[n].bounds is None:
            raise ModelFileError(path, f"parameters.{n}", "declares no bounds, so it is not tunable")
        lo, hi = params[n].bounds
        if not (lo > 0 and lo <= params[n].value <= hi):
            raise ModelFileError(path, f"parameters.{n}", f"value {params[n].value} outside its bounds "
                                 f"[{lo}, {hi}] (bounds must be positive)")
    if not names:
        raise CemsimError(f"{path}: no parameter declares bounds: nothing to calibrate")
    targets = calibration_targets(definition)
    if not targets:
        raise CemsimError(f"{path}: the model has no reference modes to calibrate against")
    if not isinstance(max_evaluations, int) or max_evaluations < 1:
        raise CemsimError(f"max_evaluations must be a positive integer, not {max_evaluations!r}")

    start = dict(start or {})
    unknown = set(start) - set(names)
    if unknown:
        raise CemsimError(f"start values for parameters that are not tuned: {', '.join(sorted(unknown))}")
    x0 = np.log([float(np.clip(start.get(n, params[n].value), *params[n].bounds)) for n in names])
    lower = np.log([params[n].bounds[0] for n in names])
    upper = np.log([params[n].bounds[1] for n in names])
    low_values = np.array([params[n].bounds[0] for n in names], float)
    high_values = np.array([params[n].bounds[1] for n in names], float)

    def values_of(x):
        # exp(log(bound)) may round just outside the bound, which the model file rejects
        return np.clip(np.exp(x), low_values, high_values)
    t_start = time.perf_counter()
    history = []  # every model evaluated (the budget counts them all): (values, cost)
    best = {}
    bar = None
    if progress:
        from cemsim.progress import progress_bar

        bar = progress_bar(max_evaluations, "calibrating", "model")
    n_extra = len(definition.extras.get("energy_targets", [])) + len(definition.extras.get("los_ratio_targets", []))

    class _BudgetSpent(Exception):
        pass

    def counted(trial, values):
        """One model evaluation within the budget: residuals, matches and modes (None when the model fails)."""
        if len(history) >= max_evaluations:
            raise _BudgetSpent
        try:
            matches, modes = evaluate(trial, targets, fmax)
            r = _all_residuals(trial, matches, targets, modes)
        except CemsimError:
            matches, modes, r = None, None, np.full(len(targets) + n_extra, 1.0)
        cost = float(r @ r)
        history.append((np.asarray(values, float), cost))
        if modes is not None and cost < best.get("cost", np.inf):
            best.update(cost=cost, values=np.asarray(values, float), matches=matches, modes=modes, r=r)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{cost:.3g}")
        return r, matches, modes

    file_values = np.array([params[n].value for n in names], float)
    r0, before, modes0 = counted(definition, file_values)
    if before is None:
        raise CemsimError(f"{path}: the model as written cannot be evaluated")
    first = {"x": x0.copy(), "r": None if start else r0}  # without start values the optimizer starts at the file

    def fun(x):
        if first["r"] is not None and np.array_equal(x, first["x"]):
            return first["r"]
        values = values_of(x)
        return counted(definition.with_parameters(**dict(zip(names, values))), values)[0]

    try:
        solution = so.least_squares(fun, x0, bounds=(lower, upper), x_scale=1.0, diff_step=1e-3,
                                    max_nfev=max_evaluations, method="trf")
        message = solution.message
    except _BudgetSpent:
        message = f"stopped at the budget of {max_evaluations} model evaluations (max_evaluations)"
    if bar is not None:
        bar.close()
    tuned = dict(zip(names, map(float, best["values"])))
    after, modes1, r1 = best["matches"], best["modes"], best["r"]
    result = CalibrationResult(
        model=definition.name, path=path,
        parameters={n: {"initial": params[n].value, "tuned": tuned[n], "bounds": list(params[n].bounds),
                        "unit": params[n].unit, "source": params[n].source} for n in names},
        before=before, after=after, cost_before=float(r0 @ r0), cost_after=float(r1 @ r1),
        evaluations=len(history), seconds=time.perf_counter() - t_start, message=message,
        history=history, ordered=[bool(t.get("ordered", False)) for t in targets])
    los_targets = definition.extras.get("los_ratio_targets", [])
    if los_targets:
        result.los_ratios = [{"target": dict(t), "before": float(b), "after": float(a)} for t, b, a in
                             zip(los_targets, los_ratio_values(modes0, los_targets),
                                 los_ratio_values(modes1, los_targets))]
    if write:
        what = "Table 2.1 FEM modes" + (" and Table 3.1 LOS RMS ratios" if los_targets else "")
        write_parameters(path, tuned, note=f"to report {what}, cost {r1 @ r1:.3g}")
        result.written = True
    return result


def write_parameters(path, values, note=""):
    """Write parameter values back into a model file, marking their provenance as tuned.

    Only the ``value`` and ``source`` lines of each ``[parameters.NAME]`` table change.
    """
    from cemsim.io.atomic import write_text
    from cemsim.io.files import MAX_TOML_BYTES, read_text

    path = Path(path)
    text = read_text(path, MAX_TOML_BYTES, "model file")
    stamp = datetime.date.today().isoformat()
    for name, value in values.items():
        block = re.search(rf"^\[parameters\.{re.escape(name)}\][ \t]*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
        if block is None:
            raise ModelFileError(path, f"parameters.{name}", "table not found for writing")
        body = block.group(1)
        body = re.sub(r"^value[ \t]*=.*$", f"value = {value:.6g}", body, count=1, flags=re.M)
        src = re.search(r'^source[ \t]*=[ \t]*"(.*)"[ \t]*$', body, re.M)
        prior = src.group(1) if src else ""
        prior = re.sub(r"^tuned by cemsim calibrate [^;]*; prior: ", "", prior)
        new_source = f"tuned by cemsim calibrate ({stamp}) {note}; prior: {prior}".replace('"', "'")
        if src:
            body = body[:src.start()] + f'source = "{new_source}"' + body[src.end():]
        text = text[:block.start(1)] + body + text[block.end(1):]
    write_text(path, text)  # a temporary file renamed over the model: an interrupted run leaves it as it was
