"""Automatic weight tuning of an H2/LQG specification (beyond the report, which tuned its weights by hand).

The report chose its weights by hand (§3.3.4: "most of the effort ... was in selecting the roll-off weighting
functions"). :func:`auto_tune` scales the weights of a specification by a few scalar factors, one per weight
group (default ``z_los``, ``z_u`` and ``w_y``; an H2 design is invariant to scaling all criteria or all
disturbances together, so ``w_u`` stays the reference), and minimizes the performance cost

    J_p = sum over the six LOS outputs of their mean-square responses (arc-sec^2)        (eq. 3.2)

to the 1-10 Hz random thruster disturbance on the full evaluation plant, subject to the §3.1.2 requirements
that are cheap to check inside the loop: closed-loop stability, sigma_min(I + L) >= 0.5 at the inputs and the
outputs over 0.01-4 Hz, and the roll-off margin >= 10 dB (at the HAC loop for HAC/LAC; beyond the relaxed
frequency for HAC/PAS). The constraints enter as exact penalties on the log cost, minimized by Nelder-Mead
over the log factors within bounds. The tuned design is then evaluated in full (:func:`evaluate_controller`:
also the +-15 % modal frequency stability, CPOT and closed-loop damping) beside the hand-tuned one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from cemsim.control.evaluate import (
    KEYS,
    _abcd,
    _abscissa,
    _grid,
    _loop_plant,
    _loop_rms,
    _unbounded,
    close_loop_matrices,
    evaluate_controller,
    evaluation_plant,
    loop_responses,
    single_thread_blas,
)
from cemsim.errors import CemsimError
from cemsim.jsonable import jsonable

__all__ = ["TuneResult", "auto_tune", "quick_requirements", "scaled_spec"]

DEFAULT_GROUPS = ("z_los", "z_u", "w_y")
WEIGHT_GROUPS = ("z_los", "w_xi", "w_u", "z_xi", "w_y", "z_u")


class TuneError(CemsimError, ValueError):
    """Ill-posed tuning request (unknown group, bad bounds or budget)."""


def scaled_spec(spec, factors):
    """A copy of an :class:`~cemsim.control.H2Spec` with every channel gain of each weight group multiplied by
    ``factors[group]``."""
    weights = dict(spec.weights)
    for group, k in factors.items():
        if group not in weights:
            raise TuneError(f"unknown weight group {group!r} (groups: {', '.join(WEIGHT_GROUPS)})")
        if not (math.isfinite(k) and k > 0):
            raise TuneError(f"factor of {group} must be a positive number, got {k!r}")
        w = weights[group]
        if isinstance(w, list):
            weights[group] = [(g * k, f) for g, f in w]
        else:
            weights[group] = (w[0] * k, w[1])
    note = ", ".join(f"{g} x{k:.4g}" for g, k in factors.items())
    return dataclasses.replace(spec, weights=weights, source=f"{spec.source}; auto-tuned weights ({note})")


def quick_requirements(controller, plant, intensity, *, bandwidth_hz=4.0, rolloff_band_hz=None,
                       rolloff_from_hz=None, n_freq=300):
    """The requirements checked inside the tuning loop, and J_p.

    Returns
    -------
    dict
        ``stable``, ``abscissa`` (1/s), ``sigma_min_input``, ``sigma_min_output``, ``rolloff_db``, ``jp``
        (arc-sec^2, eq. 3.2), ``rms_arcsec`` (dict), ``max_volts``.
    """
    from cemsim.analysis import plant_margins, rolloff_margins

    K = controller.statespace
    thr, meas = list(K.output_labels), list(K.input_labels)
    P, _ = _loop_plant(plant, meas, thr)
    loop = close_loop_matrices(P, _abcd(K), len(meas))
    abscissa = _abscissa(loop[0], False)
    out = {"stable": bool(abscissa < 0), "abscissa": float(abscissa)}
    f_in = _grid(0.01, bandwidth_hz, n_freq, plant.freq_hz, plant.zeta)
    G, Cf = loop_responses(plant, controller, f_in)
    pm = plant_margins(G, Cf, 2 * np.pi * f_in)
    out["sigma_min_input"], out["sigma_min_output"] = float(pm.inputs.minimum), float(pm.outputs.minimum)
    rolloff_band_hz = (5.0, 0.5 * plant.sample_rate_hz) if rolloff_band_hz is None else rolloff_band_hz
    lo = max(rolloff_band_hz[0], rolloff_from_hz or 0.0)
    f_ro = _grid(lo, rolloff_band_hz[1], 2 * n_freq, plant.freq_hz, plant.zeta)
    G, Cf = loop_responses(plant, controller, f_ro, at_hac=controller.inner_gains is not None)
    ro = rolloff_margins(G, Cf, 2 * np.pi * f_ro)
    out["rolloff_db"] = float(min(ro.inputs.small_gain_margin_db, ro.outputs.small_gain_margin_db))
    rms, volts, _ = _loop_rms(loop, intensity, len(thr)) if out["stable"] else _unbounded(len(thr))
    out["rms_arcsec"] = rms
    out["jp"] = float(sum(v * v for v in rms.values()))
    out["max_volts"] = float(max(volts))
    return out


def _violation(q, rolloff_required_db):
    """Sum of the normalized requirement violations (0 when all hold)."""
    if not q["stable"]:
        return math.inf
    return (max(0.0, 0.5 - q["sigma_min_input"]) / 0.5 + max(0.0, 0.5 - q["sigma_min_output"]) / 0.5
            + max(0.0, rolloff_required_db - q["rolloff_db"]) / 10.0)


@dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`auto_tune`.

    Attributes
    ----------
    spec : H2Spec
        The tuned specification (weights scaled; ``source`` says so).
    factors : dict group -> float
        The scale factors found (1 = hand-tuned).
    hand, tuned : dict
        :func:`quick_requirements` of the hand-tuned and the tuned design.
    hand_evaluation, tuned_evaluation : ControllerEvaluation
        Full requirements reports.
    feasible : bool
        The tuned design meets the loop requirements (stability, margins, roll-off).
    evaluations : int
        Designs synthesized and checked.
    history : list of dict
        Per evaluation: factors, J_p, violation.
    """

    spec: object
    controller: object
    factors: dict
    hand: dict
    tuned: dict
    hand_evaluation: object
    tuned_evaluation: object
    feasible: bool
    evaluations: int
    history: list = field(default_factory=list, repr=False)

    def as_dict(self):
        return {"factors": self.factors, "feasible": self.feasible, "evaluations": self.evaluations,
                "hand": jsonable(self.hand), "tuned": jsonable(self.tuned),
                "objective": "J_p = sum of the six LOS mean squares (arc-sec^2, eq. 3.2)",
                "constraints": "closed-loop stable, sigma_min(I+L) >= 0.5 in/out (0.01-4 Hz), roll-off >= 10 dB"}

    def summary(self):
        h, t = self.hand, self.tuned
        rows = [("J_p (arc-sec^2)", "{:.4g}", "jp"), ("sigma_min inputs", "{:.3f}", "sigma_min_input"),
                ("sigma_min outputs", "{:.3f}", "sigma_min_output"), ("roll-off dB", "{:.2f}", "rolloff_db"),
                ("max RMS thruster V", "{:.3f}", "max_volts")]
        lines = [f"Auto-tuned weights of {self.spec.name}: " + ", ".join(f"{g} x{k:.3g}" for g, k in
                                                                       self.factors.items())
                 + f" ({self.evaluations} designs; {'meets' if self.feasible else 'does NOT meet'} the loop "
                 "requirements)", f"{'':<22} {'hand-tuned':>12} {'auto-tuned':>12}"]
        for label, fmt, key in rows:
            def f(v, fmt=fmt):
                return "inf" if not math.isfinite(v) else fmt.format(v)
            lines.append(f"{label:<22} {f(h[key]):>12} {f(t[key]):>12}")
        for k in KEYS:
            lines.append(f"{'RMS ' + k + ' arc-sec':<22} {h['rms_arcsec'][k]:>12.2f} {t['rms_arcsec'][k]:>12.2f}")
        return "\n".join(lines)


def auto_tune(spec, modes=None, structure=None, *, groups=DEFAULT_GROUPS, bounds=(0.05, 20.0), max_evaluations=60,
              intensity=None, progress=False, n_freq=300):
    """Tune the weight-group factors of an H2 specification (see the module docstring).

    Parameters
    ----------
    spec : H2Spec or str
    modes : cemsim.modal.Modes, optional
        Undamped modes of the CEM (solved when not given).
    structure : StructuralModel, optional
    groups : sequence of str
        Weight groups to scale (of ``z_los, w_xi, w_u, z_xi, w_y, z_u``).
    bounds : (float, float)
        Range of every factor.
    max_evaluations : int
        Budget of syntheses (each one is a design and a quick check, ~1 s).
    intensity : float, optional
        Disturbance intensity (default calibrated as :func:`cemsim.openloop.open_loop_rms`).
    progress : bool
        tqdm bar on stderr.

    Returns
    -------
    TuneResult
    """
    import scipy.optimize as so

    from cemsim.control.h2 import H2Spec, SynthesisError, _design_plant, design_h2, load_h2_spec

    if not isinstance(spec, H2Spec):
        spec = load_h2_spec(spec)
    groups = tuple(groups)
    bad = [g for g in groups if g not in WEIGHT_GROUPS]
    if bad or not groups or len(set(groups)) != len(groups):
        raise TuneError(f"groups must be distinct names of {', '.join(WEIGHT_GROUPS)}; got {list(groups)}")
    lo, hi = (float(b) for b in bounds)
    if not (0 < lo < 1 < hi and math.isfinite(hi)):
        raise TuneError(f"bounds must satisfy 0 < low < 1 < high, got {bounds!r}")
    if not (isinstance(max_evaluations, int) and max_evaluations >= 2 * len(groups) + 2):
        raise TuneError(f"max_evaluations must be an integer >= {2 * len(groups) + 2}, got {max_evaluations!r}")
    with single_thread_blas():
        if modes is None:
            from cemsim.modal import solve_modes
            from cemsim.structure import build_structure

            modes = solve_modes(structure or build_structure())
        structure = modes.structure if structure is None else structure
        if intensity is None:
            from cemsim.openloop import open_loop_rms

            intensity = open_loop_rms(structure, modes=modes)["disturbance_intensity"]
        plant = evaluation_plant(modes, spec.plant, spec.layout, spec.sample_rate_hz)
        design_plant = _design_plant(spec, modes)
        rolloff_from = spec.rolloff_from_hz
        history, cache = [], {}
        bar = None
        if progress:
            from cemsim.progress import progress_bar

            bar = progress_bar(max_evaluations, f"auto-tune {spec.name}", "design")

        def check(x):
            key = tuple(np.round(x, 10))
            if key in cache:
                return cache[key]
            factors = {g: float(math.exp(v)) for g, v in zip(groups, x)}
            try:
                c = design_h2(scaled_spec(spec, factors), design_plant=design_plant)
                q = quick_requirements(c, plant, intensity, rolloff_from_hz=rolloff_from, n_freq=n_freq)
            except SynthesisError as exc:
                c, q = None, {"stable": False, "jp": math.inf, "error": str(exc)}
            v = _violation(q, 10.0)
            cost = (math.log(q["jp"]) + 20.0 * v) if math.isfinite(v) else 1e3 + max(q.get("abscissa", 0.0), 0.0)
            history.append({"factors": factors, "jp": q["jp"], "violation": v, "cost": cost})
            cache[key] = (cost, c, q, factors)
            if bar is not None:
                bar.update(1)
            return cache[key]

        lo_x, hi_x = math.log(lo), math.log(hi)

        def objective(x):
            xc = np.clip(x, lo_x, hi_x)
            return check(xc)[0] + 10.0 * float(np.sum((x - xc) ** 2))  # pushed back inside the bounds

        x0 = np.zeros(len(groups))
        hand_cost, hand_c, hand_q, _ = check(x0)
        simplex = np.vstack([x0] + [x0 + 0.7 * np.eye(len(groups))[k] for k in range(len(groups))])
        so.minimize(objective, x0, method="Nelder-Mead",
                    options={"maxfev": max_evaluations - 1, "initial_simplex": simplex, "xatol": 0.02,
                             "fatol": 1e-3})
        if bar is not None:
            bar.close()
        best = min(cache.values(), key=lambda e: e[0])
        cost, c, q, factors = best
        if c is None or hand_c is None:
            what = "no design" if c is None else "the hand-tuned design"
            raise TuneError(f"{spec.name}: {what} could not be synthesized ({len(history)} tries): "
                            f"{hand_q.get('error', '') if hand_c is None else ''}")
        tuned_spec = scaled_spec(spec, factors)
        # full reports (their own evaluation plant and the undamped open loop as the reductions' reference)
        hand_eval = evaluate_controller(hand_c, structure, modes=modes, plant=plant)
        tuned_eval = evaluate_controller(c, structure, modes=modes, plant=plant)
    return TuneResult(tuned_spec, c, factors, hand_q, q, hand_eval, tuned_eval, _violation(q, 10.0) == 0.0,
                      len(history), history)
