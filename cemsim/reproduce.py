"""``cemsim reproduce``: run the study and write the reproduction report beside the report's values.

Each capability of cemsim adds its tables here. The report is written as Markdown (``report.md``) with
the raw numbers in ``results.json`` and pictures next to them; every table shows the report's value,
ours and their ratio. ``index.html`` is the same report as one self-contained offline page, rendered from the
same block lines (:mod:`cemsim.viz.report_page`): ratios coloured, pictures and the 3D mode page inside.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from cemsim import __version__
from cemsim.errors import CemsimError

__all__ = ["reproduce", "TABLE_4_7"]

IN = 0.0254
LB = 0.45359237

#: Table 4.7 of the report (model P2090992): percent elastic strain energy of the groups with high
#: strain energy in modes 10, 11 and 20.
TABLE_4_7 = {
    "Main Truss,20 Bays,Longerons": (20.56, 13.57, 22.15),
    "Main Truss,42 Bays,Longerons": (62.35, 37.12, 3.08),
    "Main Truss,42 Bays,Top,Bottom Diagonals": (0.09, 20.35, 0.21),
    "Main Truss,20 Bays,Side Diagonals": (1.66, 0.11, 26.09),
    "Main Truss,42 Bays,Side Diagonals": (6.51, 18.23, 1.17),
    "Laser Tower Truss Longerons": (1.22, 0.04, 33.87),
    "Reflector Truss Longerons": (3.99, 2.65, 0.78),
}


def _fmt(x, spec=".4g"):
    return "-" if x is None or x != x else format(x, spec)


class _Steps:
    """Progress on stderr, a bar of the steps (drawn as :func:`cemsim.progress.progress_enabled` says)."""

    def __init__(self, total, enabled):
        self.bar = None
        self._running = False
        if enabled:
            from cemsim.progress import progress_bar

            self.bar = progress_bar(total, "reproduce", "step")

    def step(self, text):
        """Start the step ``text`` (the previous one is done)."""
        if self.bar is not None:
            if self._running:
                self.bar.update(1)
            self._running = True
            self.bar.set_postfix_str(text)

    def close(self):
        if self.bar is not None:
            if self._running:
                self.bar.update(1)
            self.bar.close()


def _modes_section(definition, structure, modes, matches):
    lines = ["## 1. Structural model and modes (Table 2.1)", ""]
    params = definition.parameters.values()
    counts = {k: sum(1 for p in params if p.source.startswith(k)) for k in ("report", "assumed", "tuned",
                                                                             "derived")}
    lines += [
        f"Model `{definition.name}`: {len(definition.node_names)} nodes, {len(definition.members)} members, "
        f"{len(definition.payloads)} rigid payloads, {len(definition.cables)} cables; {structure.ndof} DOF; "
        f"total mass {structure.total_mass() / LB:.1f} lb; {len(modes)} modes below 30 Hz "
        "(the report's model: 65).",
        f"Declared parameters: {counts['report']} from the report, {counts['assumed']} assumed, "
        f"{counts['tuned']} tuned by calibration, {counts['derived']} derived (provenance in the model file).",
        "",
        "| report mode | description | report FEM (Hz) | cemsim mode | cemsim (Hz) | ratio | tolerance | ok |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in matches:
        ok = "yes" if m.within_tolerance and (m.index > 11 or m.matched_index == m.index) else "NO"
        lines.append(f"| {m.index} | {m.description} | {m.freq_hz:.3f} | {_fmt(m.matched_index, 'd')} "
                     f"{'' if m.by_name else '(by number)'} | {_fmt(m.matched_freq_hz, '.4f')} | "
                     f"{_fmt(m.ratio, '.3f')} | ±{m.tolerance_pct:g} % | {ok} |")
    lines += ["", "All modes below 30 Hz:", "", "| mode | Hz | description |", "|---|---|---|"]
    for row in modes.table():
        lines.append(f"| {row['index']} | {row['freq_hz']:.4f} | {row['description']} |")
    return lines


def _energy_section(modes, matches):
    lines = ["", "## 2. Modal strain energy of modes 10, 11 and 20 by group (Table 4.7)", ""]
    energy = modes.element_energy()
    shares = energy.shares("group")
    by_report = {m.index: m.matched_index for m in matches}
    picked = [by_report.get(k) for k in (10, 11, 20)]
    lines.append("Percent elastic strain energy; report = Table 4.7 (model P2090992), cemsim = the modes "
                 f"matched to report modes 10, 11, 20 (cemsim modes {', '.join(_fmt(p, 'd') for p in picked)}).")
    lines += ["", "| group | report 10 (%) | cemsim (%) | report 11 (%) | cemsim (%) | report 20 (%) | cemsim (%) |",
              "|---|---|---|---|---|---|---|"]
    out = {}
    for group, ref in TABLE_4_7.items():
        ours = [None if p is None else float(shares.get(group, np.zeros(len(modes)))[p - 1]) for p in picked]
        out[group] = {"report": ref, "cemsim": ours}
        cells = " | ".join(f"{r:.2f} | {_fmt(o, '.2f')}" for r, o in zip(ref, ours))
        lines.append(f"| {group} | {cells} |")
    lines.append("")
    for label, p in zip((10, 11, 20), picked):
        if p is None:
            continue
        col = {g: float(v[p - 1]) for g, v in shares.items()}
        top = sorted(col, key=col.get, reverse=True)[:3]
        lines.append(f"- report mode {label} (cemsim {p}): largest groups " +
                     ", ".join(f"{g} {col[g]:.1f} %" for g in top))
    # the largest disagreements, said plainly (the report's model is P2090992, the Table 2.1 FEM P2032993)
    gaps = sorted(((abs(o - r), g, m, r, o) for g, v in out.items()
                   for m, r, o in zip((10, 11, 20), v["report"], v["cemsim"]) if o is not None), reverse=True)[:3]
    if gaps:
        lines.append("- largest differences from Table 4.7: " + "; ".join(
            f"mode {m} {g} {o:.2f} % against {r:.2f} %" for _, g, m, r, o in gaps)
            + " (this reconstruction distributes the torsion and the aft-end bending differently; section 4 shows "
              "what that does to the added damping)")
    return lines, out


def _damping_section(structure):
    from cemsim.damping.design import compare_with_tables
    from cemsim.damping.study import mse_study

    kip = 4448.2216152605 / 0.0254
    lines = ["", "## 3. Damper properties: design equations vs Table 4.10 (70 °F)", "",
             "Design = eqs. 4.20-4.44 with the DYAD 606 law back-fitted to Tables 4.10 and 4.4 (`dampers/`), so "
             "the ratios are the fit's residuals, not an independent check (Phase 1 band 3 is the Table 4.4 fit "
             "point: 1.000). "
             "k in kip/in.", "",
             "| type | band | ref Hz | design k (kip/in) | Table 4.10 k (kip/in) | ratio | design eta | "
             "Table 4.10 eta | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    design = compare_with_tables(70.0)
    for t, rows in design.items():
        for r in rows:
            (kd, ed), (kp, ep) = r["design"], r["predicted"]
            lines.append(f"| {t} | {r['band']} | {r['ref_hz']:g} | {kd / kip:.1f} | {kp / kip:.1f} | {kd / kp:.3f} | "
                         f"{ed:.3f} | {ep:.3f} | {ed / ep:.3f} |")
    study = mse_study(structure=structure)
    lines += ["", "## 4. Added damping by banded MSE, layout phase2_60, measured properties (Table 4.13)", "",
              "Eq. 4.19 on the elastic strain energy of the 60 dampers of Table 4.9, six bands (Table 4.12 "
              "properties at 75 °F); exact = self-consistent complex modes (beyond the report). Report modes "
              "are paired by name (Table 2.1).", "",
              "| report mode | report Hz | report added % | cemsim mode | cemsim Hz | cemsim added % | ratio | "
              "exact % |", "|---|---|---|---|---|---|---|---|"]
    paired = {m["report"]["index"]: m for m in study["modes"] if "report" in m}
    from cemsim.damping.study import report_damping

    _, rf, rz = report_damping("measured")
    rows = []
    for index in (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 20, 21, 22, 23):
        m = paired.get(index)
        if m is None:
            lines.append(f"| {index} | {rf[index - 1]:.3f} | {rz[index - 1]:.2f} | - | - | - | - | - |")
            rows.append({"report_index": index, "report_added_pct": rz[index - 1], "index": None})
            continue
        ratio = m["added_damping_pct"] / rz[index - 1] if rz[index - 1] else None
        lines.append(f"| {index} | {rf[index - 1]:.3f} | {rz[index - 1]:.2f} | {m['index']} | {m['freq_hz']:.3f} | "
                     f"{m['added_damping_pct']:.2f} | {_fmt(ratio, '.2f')} | {_fmt(m['exact_damping_pct'], '.2f')} |")
        rows.append({"report_index": index, "report_added_pct": rz[index - 1], "index": m["index"],
                     "freq_hz": m["freq_hz"], "added_pct": m["added_damping_pct"],
                     "exact_pct": m["exact_damping_pct"], "ratio": ratio})
    return lines, {"table_4_10": {t: [{"band": r["band"], "design": r["design"], "predicted": r["predicted"]}
                                      for r in rs] for t, rs in design.items()},
                   "table_4_13": rows, "mse_modes": study["modes"]}


def _crosscheck_section(structure):
    from cemsim.crosscheck import frequency_crosscheck
    from cemsim.damping.data import load_bands, load_layout
    from cemsim.damping.mse import BandProperties, banded_mse

    bands = load_bands()
    layout = load_layout("phase2_60")
    mse = banded_mse(structure, layout, bands, BandProperties(bands, "measured"))
    lines = ["", "## 5. Reduced modal model vs full structural model (frequency domain)", "",
             "Peaks of sigma_max (thrusters -> accelerometers, thrusters -> LOS) near each mode below 10 Hz: the "
             "modal sum over the modes below 30 Hz against direct sparse solves of the full model "
             "(acceptance: within 2 %, for the undamped and the complex-mode damped plant; the real modes with MSE "
             "damping are the report's approximation of the damped structure, and their error is the "
             "approximation's, not held to it).", "",
             "The residual is ||modal - direct|| / ||direct|| over 0.05-10 Hz (dimensionless).", "",
             "| case | peaks compared | max peak error | residual, all modes < 30 Hz |", "|---|---|---|---|"]
    out = {}
    for key, kwargs, label in (("undamped", {}, "undamped"),
                               ("damped", {"layout": layout, "mse": mse}, "phase2_60, complex modes"),
                               ("damped_real", {"layout": layout, "mse": mse, "complex_modes": False},
                                "phase2_60, real modes + MSE damping (report's plant form)")):
        r = frequency_crosscheck(structure, **kwargs)
        out[key] = r.as_dict()
        lines.append(f"| {label} | {len(r.peaks)} | {r.max_peak_error_pct:.2f} % | "
                     f"{r.convergence[-1]['relative_residual']:.2e} |")
    return lines, out


def _openloop_section(structure, modes, damped_identified):
    """Section 6; ``damped_identified``: the phase2_60 plant with Table 2.3's identified values."""
    from cemsim.openloop import KEYS, TABLE_3_1, TABLE_4_17, _los_rms, open_loop_rms

    r = open_loop_rms(structure, damped="phase2_60", modes=modes)
    # second route: the damped model with Table 2.3's identified values (the report's model after the test)
    t23 = _los_rms(damped_identified, r["disturbance_intensity"], 4)
    r["damped"]["with_table_2_3_id_rms_arcsec"] = t23
    lines = ["", "## 6. Open-loop RMS LOS, 1-10 Hz random thruster disturbances (Tables 3.1 and 4.17)", "",
             f"Lyapunov RMS of the plant (Table 2.1 identified frequencies and damping) with a 4th-order 1-10 Hz "
             f"band-pass on equal-intensity thruster commands; the intensity is calibrated once on "
             f"{r['calibration']}. "
             + (f"The undamped {', '.join(r['fitted_ratios'])} are fitted: the model is calibrated to their Table 3.1 "
                "ratios to oss1x (weight 0.03 inside a factor 1.5; models/README.md), loosely: the fit leaves oss1y "
                f"and oss4y {r['ratio_to_table_3_1']['oss1y']:.2f} and {r['ratio_to_table_3_1']['oss4y']:.2f} times "
                "Table 3.1 (a tighter fit moves Table 2.1 modes out of tolerance), so every y reduction that follows "
                "starts from a y open loop above the report's. The damped column is a "
                "prediction. " if r["fitted_ratios"] else "Every other number is a prediction. ")
             + "Damped: the banded MSE damping of phase2_60 (measured properties) added to Table 2.1's identified "
               "inherent damping, at the identified-corrected frequencies (the undamped column's basis, so the "
               "reduction compares like with like). Beside it, as a second route, the damped model with Table 2.3's "
               "identified frequencies and damping (the report's model of the damped article after its test).", "",
             "| output (arc-sec) | cemsim | Table 3.1 predicted | ratio | Table 3.1 measured | cemsim damped | "
             "with Table 2.3 ID | Table 4.17 predicted | ratio | Table 4.17 measured |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    d = r["damped"]
    for k in KEYS:
        lines.append(f"| {k} | {r['rms_arcsec'][k]:.1f} | {TABLE_3_1['predicted'][k]:.1f} | "
                     f"{r['ratio_to_table_3_1'][k]:.2f} | {TABLE_3_1['measured'][k]:.1f} | {d['rms_arcsec'][k]:.1f} | "
                     f"{t23[k]:.1f} | {TABLE_4_17['predicted_damped'][k]:.1f} | {d['ratio_to_table_4_17'][k]:.2f} | "
                     f"{TABLE_4_17['measured_damped'][k]:.1f} |")
    return lines, r


#: Controllers of the report, in its order, with the table that holds their RMS values.
CONTROLLERS = (("h2-a1.4", "Table 3.2"), ("h2-v1.1", "Table 3.3"), ("haclac-1.1", "Table 3.5"),
               ("haclac-1.2", "Table 3.6"), ("hacpas-1.6.1.2", "Table 4.18"))


def _design_section(structure, modes, progress=None):
    from cemsim.control import build_controller
    from cemsim.control.evaluate import KEYS, evaluate_controller

    results, controllers = {}, {}
    for name, _table in CONTROLLERS:
        if progress is not None:
            progress(name)
        controllers[name] = build_controller(name, modes)
        results[name] = evaluate_controller(controllers[name], structure, modes=modes)
    # control effort against the report's predicted RMS commands
    effort = [(name, j, v / ref_v) for name, r in results.items()
              for j, (v, ref_v) in enumerate(zip(r.rms_volts, (r.report or {}).get("predicted_volts") or []))
              if ref_v > 0]
    top_v = max(max(r.rms_volts) for r in results.values())
    if effort:
        worst = max(effort, key=lambda e: e[2])
        effort_text = (f"The thruster commands are {min(e[2] for e in effort):.1f}-{worst[2]:.0f} times the report's "
                       f"predicted RMS (largest: {worst[0]} thruster {worst[1] + 1}, "
                       f"{results[worst[0]].rms_volts[worst[1]]:.3f} V against "
                       f"{results[worst[0]].report['predicted_volts'][worst[1]]:.3f} V; for A1.4 90-99 % of each "
                       "command's variance lies at 1-3.5 Hz, on modes 7-9): a sign "
                       "that this reconstruction's assumed thruster stations (corner nodes; Fig. 2.3 is not available) "
                       "give the controllers less authority than LaRC's model. ")
    else:
        effort_text = ""
    lines = ["", "## 7. Controllers on the full evaluation plant (§3.3.4, §3.4.4, §4.6.2; Tables 3.2-3.7, 4.18)", "",
             "Each controller is synthesized from its specification file (models/controllers/) by frequency-shaped "
             "H2 (slycot sb10hd, cross-checked against two Riccati equations) on the 9-mode design model "
             "(HAC/LAC: with the LVF loop closed on it; HAC/PAS: the passively damped phase2_60 model), and "
             "evaluated on all modes below 30 Hz with actuator/sensor dynamics and delay (HAC/PAS on the damped "
             "plant). Requirements of §3.1.2: sigma_min(I + L) >= 0.5 at inputs and outputs (0-4 Hz), roll-off "
             ">= 10 dB (HAC/LAC at the HAC loop; HAC/PAS beyond 5.5 Hz as the report relaxed it), +-15 % modal "
             "frequency stability, controller stable, <= 60 states. Roll-off is -20 log10 of the peak sigma_max(L) "
             "from 5 Hz to the Nyquist frequency (the small-gain form of eq. 3.13; negative where the loop gain "
             "exceeds 1 there). Reductions are from the undamped open loop. The weights are the report's as printed; "
             "section 9 has them tuned for this model, and the LVF loops. GM: at the plant inputs. " + effort_text
             + "The requirement checked is the issue's RMS below 10 V; the report's limit is on the absolute command "
             f"(10 V), which a Gaussian command of the largest RMS here ({top_v:.2f} V) reaches at "
             f"{10.0 / top_v:.1f} sigma (the peak of a 120-s record at 350 Hz is about 4.2 sigma).",
             "", "| controller | states (report) | sigma_min in / out | GM in dB (report) | roll-off dB (report) | "
             "CPOT (report) | closed loop | LOS red. x / y % (report pred.) | max RMS V (report pred.) | "
             "requirements failed |", "|---|---|---|---|---|---|---|---|---|---|"]

    def num(v, fmt="{:.2f}"):
        return "-" if v is None else fmt.format(v)

    for name, _table in CONTROLLERS:
        r = results[name]
        ref = r.report or {}
        red = (ref.get("reductions") or {}).get("predicted") or {}
        gm = r.margins["input"]["gain_db"]
        rgm = ((ref.get("margins") or {}).get("input") or {}).get("gain_db")
        failed = [k for k, ok in r.requirements.items() if not ok]
        rolloff = r.rolloff.get("beyond_required_from_db", r.rolloff_db)
        lines.append(
            f"| {name} | {r.states} ({num(ref.get('states'), '{}')}) | {r.margins['input']['sigma_min']:.3f} / "
            f"{r.margins['output']['sigma_min']:.3f} | [{gm[0]:+.2f}, {gm[1]:+.2f}] "
            f"({'-' if not rgm else f'[{rgm[0]:+.2f}, {rgm[1]:+.2f}]'}) | {rolloff:.1f} ({num(ref.get('rolloff_db'))})"
            f" | {r.cpot_limit:.2f} ({num(ref.get('cpot_limit'))}) | {'stable' if r.closed_loop_stable else 'UNSTABLE'}"
            f" | {100 * r.reduction['average_x']:.1f} / {100 * r.reduction['average_y']:.1f} "
            f"({num(100 * red['average_x'] if red else None, '{:.1f}')} / "
            f"{num(100 * red['average_y'] if red else None, '{:.1f}')}) | {max(r.rms_volts):.3f} "
            f"({num(max(ref['predicted_volts']) if ref.get('predicted_volts') else None, '{:.3f}')}) | "
            f"{', '.join(failed) or 'none'} |")
    lines += ["", "Closed-loop RMS LOS (arc-sec) beside the report's predicted and measured values, and the ratio "
              "cemsim / report predicted:", "",
              "| output (arc-sec) | open loop | " + " | ".join(f"{n} ({t}): cemsim, pred., ratio, meas."
                                                           for n, t in CONTROLLERS)
              + " |", "|---|---|" + "---|" * len(CONTROLLERS)]
    for k in KEYS:
        cells = []
        for name, _table in CONTROLLERS:
            r = results[name]
            ref = r.report or {}
            pred = (ref.get("predicted_closed_loop") or {}).get(k)
            meas = (ref.get("measured_closed_loop") or {}).get(k)
            ours = r.rms_arcsec[k]
            ratio = ours / pred if pred and np.isfinite(ours) else None
            cells.append(f"{ours:.1f}, {num(pred, '{:.1f}')}, {num(ratio)}, {num(meas, '{:.1f}')}")
        lines.append(f"| {k} | {results['h2-a1.4'].open_loop_arcsec[k]:.1f} | " + " | ".join(cells) + " |")
    lines += ["", "Closed-loop damping (%) of the dominant modes beside Table 3.7 (A1.4, HAC/LAC 1.2) and §4.6.2 "
              "(HAC/PAS, first three modes): the continuous loop with the Padé delay (section 10's ERA values are "
              "of the 350 Hz digital loop, so they differ slightly). Each loop pole is matched to a structural mode "
              "by its eigenvector; a pole that shares its mode with others is marked with its share (below 0.8) "
              "and is a looser comparison (e.g. HAC/PAS's poles of modes 7 and 8 sit at "
              + " and ".join(f"{results['hacpas-1.6.1.2'].closed_loop_frequency_hz.get(m, math.nan):.2f}"
                             for m in ("7", "8")) + " Hz).", "",
              "| report mode | " + " | ".join(f"{n} (%)" for n, _ in CONTROLLERS) + " |",
              "|---|" + "---|" * len(CONTROLLERS)]
    modes_listed = sorted({int(m) for r in results.values() for m in r.closed_loop_damping_pct}, key=int)
    for m in modes_listed:
        cells = []
        for name, _table in CONTROLLERS:
            r = results[name]
            ours = r.closed_loop_damping_pct.get(str(m))
            ref = ((r.report or {}).get("closed_loop_damping_pct") or {}).get(str(m))
            share = r.closed_loop_match_share.get(str(m), 1.0)
            cells.append(f"{num(ours)}" + (f" ({ref})" if ref is not None else "")
                         + (f" [share {share:.2f}]" if share < 0.8 else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    a14 = results["h2-a1.4"]
    cl = a14.los_mode_shares.get("closed_loop") or {}
    if cl:
        lines += ["", "What A1.4 leaves at the y LOS: the closed-loop variance by report mode (share x mean square; "
                  "`cemsim design` prints the shares of every controller). A1.4 damps modes 7-9 and leaves 10 and 20 "
                  "at their open-loop damping (Table 3.7), so what those two carry at a gimbal stays:", "",
                  "| output (arc-sec) | open loop | closed loop (report pred.) | from mode 8 | from modes 10 + 20 | "
                  "other |",
                  "|---|---|---|---|---|---|"]
        pred = (a14.report or {}).get("predicted_closed_loop") or {}
        for k in [k for k in KEYS if k.endswith("y")]:
            ms = a14.rms_arcsec[k] ** 2

            def part(modes_, k=k, ms=ms):
                return math.sqrt(max(0.0, sum(cl[k].get(m, 0.0) for m in modes_) * ms))

            rest = [m for m in cl[k] if m not in ("8", "10", "20")]
            lines.append(f"| {k} | {a14.open_loop_arcsec[k]:.1f} | {a14.rms_arcsec[k]:.1f} "
                         f"({num(pred.get(k), '{:.2f}')}) | {part(['8']):.1f} | {part(['10', '20']):.1f} | "
                         f"{part(rest):.1f} |")
        lines += ["", "(arc-sec; the parts are square roots of variance shares, so they add in quadrature.)"]
    lines += ["", "Each controller's full requirements report (`cemsim design NAME`):", ""]
    for name, _table in CONTROLLERS:
        lines += ["```", results[name].summary(), "```", ""]
    return lines, {name: r.as_dict() for name, r in results.items()}, controllers, results


def _lvf_design_section(modes):
    from cemsim.control.lvf_design import design_lvf_spec, lvf_design_table

    lines = ["", "## 8. LVF gains designed by the SANDY-like optimizer beside Table 3.4 (§3.4.3-3.4.4)", "",
             "Minimum H2 norm of the f(s)-weighted accelerations (eq. 3.52) for unit-intensity white thruster "
             "disturbances, thruster command variances <= 0.5 V^2, closed-loop stable, on the 30 Hz plant with "
             "actuator/sensor dynamics and delay (LVF 1.1 with, LVF 1.2 without the rigid-body modes), second-order "
             "0.03 Hz pseudo-integrator (eq. 3.53). The Table 3.4 column is the report's gains evaluated on our "
             "model.", ""]
    out = {}
    for name in ("lvf-1.1", "lvf-1.2"):
        rows = lvf_design_table(design_lvf_spec(name, modes))
        out[name] = rows
        lines += [f"**{name}**", "", "| item | unit | designed | Table 3.4 | ratio |", "|---|---|---|---|---|"]
        for r in rows:
            def f(v):
                return "-" if v is None else (f"{v:.4g}" if np.isfinite(v) else "inf")
            lines.append(f"| {r['item']} | {r['unit']} | {f(r['designed'])} | {f(r['table_3_4'])} | {f(r['ratio'])} |")
        lines.append("")
    return lines, out


def _tuned_section(structure, modes, printed):
    """Section 9: the shipped tuned weights of every H2 specification beside the report's printed weights, and
    the LVF loops against the LAC requirements of §3.4. ``printed``: section 7's evaluations."""
    from cemsim.control import design_h2, load_h2_spec
    from cemsim.control.evaluate import evaluate_controller
    from cemsim.control.lvf import load_lvf_spec, lvf_controller

    lines = ["", "## 9. Weights tuned for this model (beyond the report, which tuned by hand), and the LAC loops", "",
             "The report tuned its weights by hand on LaRC's model. On this reconstruction the printed weights miss "
             "some §3.1.2 requirements (section 7). `cemsim design NAME --auto-tune` scales the weight groups "
             "z_los, z_u and w_y to minimize J_p (the sum of the LOS mean squares, eq. 3.2) subject to stability, "
             "sigma_min(I + L) >= 0.5 and roll-off >= 10 dB (Nelder-Mead, 60 syntheses); the factors it found on "
             "cem_phase2 are shipped in each file's `[tuned]` table (provenance: tuned) and used by "
             "`cemsim design NAME --tuned`. Full evaluation of both:", "",
             "| controller | weights | factors z_los / z_u / w_y | sigma_min in / out | roll-off dB | CPOT | "
             "LOS red. x / y % | max RMS V | damping 7 / 8 / 9 % | requirements failed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    out = {}

    def row(name, label, factors, r):
        d = r.closed_loop_damping_pct
        failed = [k for k, ok in r.requirements.items() if not ok]
        rolloff = r.rolloff.get("beyond_required_from_db", r.rolloff_db)
        lines.append(f"| {name} | {label} | {factors} | {r.margins['input']['sigma_min']:.3f} / "
                     f"{r.margins['output']['sigma_min']:.3f} | {rolloff:.1f} | {r.cpot_limit:.2f} | "
                     f"{100 * r.reduction['average_x']:.1f} / {100 * r.reduction['average_y']:.1f} | "
                     f"{max(r.rms_volts):.3f} | {d.get('7', math.nan):.1f} / {d.get('8', math.nan):.1f} / "
                     f"{d.get('9', math.nan):.1f} | {', '.join(failed) or 'none'} |")
        return failed

    for name, _table in CONTROLLERS:
        spec = load_h2_spec(name)
        r = evaluate_controller(design_h2(spec.tuned(), modes), structure, modes=modes)
        f = spec.tuned_factors
        row(name, "report (printed)", "1 / 1 / 1", printed[name])
        failed = row(name, "tuned", f"{f['z_los']:.3g} / {f['z_u']:.3g} / {f['w_y']:.3g}", r)
        out[name] = {"factors": f, "model": spec.tuned_model, "source": spec.tuned_source, "role": r.role,
                     "requirements": r.requirements, "failed": failed, "reduction": r.reduction,
                     "rms_arcsec": r.rms_arcsec, "rms_volts": r.rms_volts, "margins": r.margins,
                     "rolloff_db": r.rolloff.get("beyond_required_from_db", r.rolloff_db), "cpot_limit": r.cpot_limit,
                     "closed_loop_damping_pct": r.closed_loop_damping_pct,
                     "printed_failed": [k for k, ok in printed[name].requirements.items() if not ok]}
    lines += ["", "The LVF loops are low-authority inner loops (§3.4). The report holds them to less than §3.1.2: "
              "their elastic modes stable (an LVF may \"slightly destabilize\" the rigid-body modes, "
              "which the HAC restabilizes, §3.4.2), and they are \"not required to gain stabilize the elastic modes "
              "just outside the bandwidth of the HAC\" (§3.4.4). Margins and roll-off are reported, not required:", "",
              "| LVF (Table 3.4 gains) | filter | closed loop | elastic-mode abscissa 1/s | sigma_min in | "
              "roll-off dB | damping 7 / 8 / 9 / 20 % | LAC requirements failed |", "|---|---|---|---|---|---|---|---|"]
    for name in ("lvf-1.1", "lvf-1.2"):
        designed = load_lvf_spec(name)
        for label, spec in (("design (eq. 3.53)", designed), ("flown (eq. 3.51)", designed.flown())):
            # the table shows no modal-frequency or CPOT scan (not LAC requirements): one mode, no gain scan
            r = evaluate_controller(lvf_controller(spec), structure, modes=modes, pfreq_modes=(7,), cpot_max=1.0)
            d = r.closed_loop_damping_pct
            failed = [k for k, ok in r.requirements.items() if not ok]
            stable = "stable" if r.closed_loop_stable else f"unstable (abscissa {r.spectral_abscissa:+.3f} 1/s)"
            lines.append(f"| {name} | {label} | {stable} | {r.elastic_abscissa:+.4f} | "
                         f"{r.margins['input']['sigma_min']:.3f} | {r.rolloff_db:.1f} | "
                         + (" / ".join(f"{d[k]:.1f}" if k in d else "-" for k in ("7", "8", "9", "20")))
                         + f" | {', '.join(failed) or 'none'} |")
            out[f"{name} {label.split()[0]}"] = {"requirements": r.requirements, "closed_loop_stable":
                                                 r.closed_loop_stable, "elastic_abscissa": r.elastic_abscissa}
    return lines, out


#: Controllers run through the time-domain tests of section 10.
TIME_DOMAIN_CONTROLLERS = ("h2-a1.4", "haclac-1.2", "hacpas-1.6.1.2")


def _time_domain_section(structure, modes, controllers, out, intensity):
    from cemsim import fullsim
    from cemsim.control.evaluate import KEYS, REPORT, evaluation_plant
    from cemsim.timedomain import cpot_test, decay_test, dwell_test, random_test
    from cemsim.timedomain.experiments import report_mode_frequencies

    lines = ["", "## 10. Time-domain tests (report §3.3.5, §3.4.4, §4.6.2)", "",
             "Each controller's discrete form (Tustin, 350 Hz) runs in a digital loop with the exact zero-order-hold "
             "model of its evaluation plant and an exact one-sample computational delay (`cemsim simulate`). Random "
             "test: 1-10 Hz Gaussian thruster commands of the calibrated intensity, 120 s record after 20 s of "
             "settling, as the report's measurements; beside it the covariance of the same discrete loop and the "
             "report's measured value.", ""]
    results = {}
    plants = {}
    for name in TIME_DOMAIN_CONTROLLERS:
        k = controllers[name]
        plants[name] = evaluation_plant(modes, k.plant, k.layout, k.sample_rate_hz)
        results[name] = {"random": random_test(plants[name], k, intensity, duration_s=120.0, seed=1)}
    lines += ["| output | " + " | ".join(f"{n}: simulated, covariance, report meas." for n in TIME_DOMAIN_CONTROLLERS)
              + " |", "|---|" + "---|" * len(TIME_DOMAIN_CONTROLLERS)]
    for i, key in enumerate(KEYS + tuple(f"u{j}" for j in range(1, 9))):
        cells = []
        for name in TIME_DOMAIN_CONTROLLERS:
            r = results[name]["random"]
            ref = REPORT.get(name, {})
            if key in KEYS:
                sim, cov, meas = r.rms_arcsec[key], r.predicted_arcsec[key], ref["measured_closed_loop"][key]
                cells.append(f"{sim:.1f}, {cov:.1f}, {meas:.1f}")
            else:
                j = i - len(KEYS)
                cells.append(f"{r.rms_volts[j]:.3f}, {r.predicted_volts[j]:.3f}, {ref['measured_volts'][j]:.3f}")
        unit = "arc-sec" if key in KEYS else "V"
        lines.append(f"| {key} ({unit}) | " + " | ".join(cells) + " |")
    lines += ["", "Closed-loop damping identified by ERA from the free decay after sines at the first three elastic "
              "modes (the decay is noise-free: ERA keeps every state the record holds, 185-192), beside the loop's "
              "eigenvalues and the report's ERA identification (Table 3.7, §4.6.2); the identified poles are paired "
              "one to one with the loop's (least total s-plane distance, among the significant stable ones within "
              "15 % in frequency). CPOT: the loop gain raised by 0.1 with "
              "the random disturbance on until the response diverges, beside the eigenvalue limit of the same loop "
              "and the report's observed limit.", "",
              "| controller | mode 7: ERA, model, report % | mode 8: ERA, model, report % | mode 9: ERA, model, "
              "report % | CPOT gain: time domain, eigenvalues, report |", "|---|---|---|---|---|"]
    for name in TIME_DOMAIN_CONTROLLERS:
        k, plant = controllers[name], plants[name]
        # the sines sit at the plant's own first three elastic modes (Table 2.3's for the damped plant)
        dec = decay_test(plant, k, report_mode_frequencies(plant), gain=1.0)
        cp = cpot_test(plant, k, intensity, duration_s=40.0, seed=2)
        results[name].update(decay=dec, cpot=cp)
        ref = REPORT.get(name, {})
        table = ref.get("closed_loop_damping_pct") or {}
        cells = [f"{row['era_zeta_pct']:.2f}, {row['model_zeta_pct']:.2f}, {table.get(str(row['report_mode']), '-')}"
                 for row in dec.modes]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {cp.unstable_gain:g}, {cp.eigenvalue_limit:.2f}, "
                     f"{ref.get('cpot_limit') or '-'} |")
    dwell = dwell_test(plants["h2-a1.4"], controllers["h2-a1.4"], report_mode_frequencies(plants["h2-a1.4"]))
    results["dwell_h2-a1.4"] = dwell
    try:
        from cemsim.viz.plots import plot_dwell

        picture = plot_dwell(dwell, out / "dwell.png").name
        lines += ["", "Dwell test of H2/LQG A1.4 (Fig. 3.14): sines at the first three elastic modes on all thrusters "
                  "for 7 s, loop closed at 10 s:", "", f"![dwell]({picture})"]
    except Exception as exc:  # a picture must not stop the report
        lines += ["", f"(dwell picture not drawn: {exc})"]
    # the full exudyn model against the reduced modal model, open loop
    n = int(round(2.0 * fullsim.SAMPLE_RATE_HZ))
    forces = fullsim.band_limited_forces(n, band_hz=10.0, rms_n=1.0, seed=1)
    full = fullsim.simulate_full(structure, forces)
    modal = fullsim.simulate_modal(structure, forces, modes=modes)
    err = fullsim.compare(full, modal)
    acc = [v for key, v in err.items() if key.startswith("accel")]
    los = [v for key, v in err.items() if key.startswith("oss")]
    results["fullsim"] = {"duration_s": 2.0, "errors": err, "real_time_factor": full.info["real_time_factor"]}
    lines += ["", f"Full exudyn model (nonlinear, generalized-alpha at h = 1/{1 / full.info['step_size_s']:.0f} s) "
              "against the reduced modal model (modes below 30 Hz), open loop, 2 s of 0-10 Hz random thruster "
              "forces (1 N = 0.225 lbf RMS each), relative RMS error of "
              f"the difference below 10 Hz: accelerometers max {100 * max(acc):.2f} % (median "
              f"{100 * float(np.median(acc)):.2f} %), LOS max {100 * max(los):.2f} %; full-model real-time factor "
              f"{full.info['real_time_factor']:.2f}. 10 s runs, closed loop and the convergence with the step and "
              "the modes kept: `python examples/fullsim_crosscheck.py --measure` (the gap falls as both the step and "
              "the modal truncation are refined; tests/test_fullsim.py).", ""]
    data = {}
    for name in TIME_DOMAIN_CONTROLLERS:
        data[name] = {key: v.as_dict() for key, v in results[name].items()}
    data["dwell_h2-a1.4"] = dwell.as_dict()
    data["fullsim"] = results["fullsim"]
    return lines, data


def _whatif_section(structure, modes, intensity):
    from cemsim.whatif import DOMINANT, group_cases, sweep

    result = sweep(structure, group_cases("phase2_60"), modes=modes, intensity=intensity, progress=False)
    lines = ["", "## 11. Damper what-if: what each damper group of phase2_60 buys (beyond the report)", "",
             "Banded MSE with the measured properties (Table 4.12) for the whole layout and for the layout without "
             "each of its groups (Table 4.9) in turn; open-loop RMS LOS reduction from the undamped plant for the "
             "1-10 Hz thruster disturbance, both on Table 2.1's identified values (the damped modes take the "
             "identified inherent damping plus their MSE added damping; `cemsim whatif groups`; `--workers N` runs "
             "it on a dask cluster).", "",
             "| case | dampers | " + " | ".join(f"mode {m} added %" for m in DOMINANT) + " | LOS red. x / y % |",
             "|---|---|" + "---|" * len(DOMINANT) + "---|"]
    for c in result.cases:
        z = " | ".join(f"{c['added_damping_pct'].get(str(m), float('nan')):.2f}" for m in DOMINANT)
        lines.append(f"| {c['label']} | {c['dampers']} | {z} | {100 * c['reduction']['average_x']:.1f} / "
                     f"{100 * c['reduction']['average_y']:.1f} |")
    return lines, result.as_dict()


def _times100(x):
    return None if x is None else 100 * x


def _sensitivity_section(definition, out):
    from cemsim.sensitivity import FREQ_MODES, parameter_sensitivity

    result = parameter_sensitivity(definition, progress=False)
    lo, hi = result.reduction_range("y")
    b = result.base["controller"]
    lines = ["", "## 12. Parameter sensitivity (beyond the report)", "",
             f"Each of the {len(result.parameters)} tuned parameters of the model moved alone to "
             f"{1 - result.step:g} and {1 + result.step:g} times its value (clipped to its bounds), the model rebuilt, "
             "its Table 2.1 modes matched, the disturbance recalibrated (OSS #1 x = 167.3 arc-sec) and H2/LQG A1.4 "
             "(printed weights) re-synthesized on it and closed on its evaluation plant, as the report designed on its "
             "own model (`cemsim sensitivity`). d ln f / d ln p is the difference over the two sides (one-sided where "
             "a bound clips a side); for a stiffness factor it is half the mode's strain-energy share in the members "
             "it scales.", "",
             "| parameter | value | unit | low .. high | A1.4 x red. % low / high | A1.4 y red. % low / high | "
             + " | ".join(f"d ln f{m} / d ln p" for m in FREQ_MODES) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(FREQ_MODES),
             f"| (base) | | | | {_fmt(_times100(b.get('reduction_x')), '.1f')} | "
             f"{_fmt(_times100(b.get('reduction_y')), '.1f')} |" + " |" * len(FREQ_MODES)]
    for p in result.parameters:
        c_lo, c_hi = p["at_low"]["controller"], p["at_high"]["controller"]
        red = [f"{_fmt(_times100(c_lo.get(k)), '.1f')} / {_fmt(_times100(c_hi.get(k)), '.1f')}"
               for k in ("reduction_x", "reduction_y")]
        d = p["sensitivity"]["d_ln_f"]
        lines.append(f"| {p['name']} | {p['value']:.4g} | {p.get('unit') or '-'} | {p['low']:.4g} .. {p['high']:.4g} | "
                     f"{red[0]} | {red[1]} | "
                     + " | ".join(f"{d[str(m)]:+.3f}" if str(m) in d else "-" for m in FREQ_MODES) + " |")
    if "reduction_y" in b and math.isfinite(lo):
        lines += ["", f"Over all {2 * len(result.parameters) + 1} models the A1.4 average y reduction lies in "
                  f"{100 * lo:.1f} .. {100 * hi:.1f} % (the report's 75 % expectation is accepted from 60 %; the "
                  f"base model's {100 * b['reduction_y']:.1f} % {'meets' if b['reduction_y'] >= 0.6 else 'misses'} "
                  "it): no single tuned parameter, "
                  f"within {100 * result.step:g} %, moves it by more than "
                  f"{100 * max(hi - b['reduction_y'], b['reduction_y'] - lo):.2f} points. Section 7 shows what holds "
                  "it: at OSS #1 y, the output furthest behind, the y LOS that report modes 10 and 20, undamped by "
                  "A1.4, carry at gimbal 1."]
    else:
        lines += ["", f"A1.4 could not be evaluated on the base model: {b.get('error', 'unstable loop')}."]
    try:
        picture = result.plot(out / "sensitivity.png", requirement=0.6).name
        lines += ["", f"![sensitivity]({picture})"]
    except Exception as exc:  # a picture must not stop the report
        lines += ["", f"(sensitivity chart not drawn: {exc})"]
    return lines, result.as_dict()



def _damped_models_section(structure, damping):
    """Section 13 (issue 14): the damped article's models side by side for report modes 7-11 and 20-23."""
    from cemsim.damping.study import report_damping
    from cemsim.plant.build import damped_plant

    adf = damped_plant(structure, "phase2_60", form="adf", base_damping=0.0)
    poles = -adf.zeta * adf.omega + 1j * adf.omega * np.sqrt(1 - adf.zeta ** 2)
    _, rf, rz = report_damping("measured")
    lines = ["", "## 13. The damped article's models: MSE, exact complex modes, reduced ADF model (beyond the report)",
             "", "Added damping (%) of phase2_60 with the measured properties (Table 4.12, 75 °F): banded MSE (eq. "
             "4.19, the report's form), the exact complex modes (band data at the real frequency), and the pole of "
             "the reduced ADF model (modes < 30 Hz + the struts' residual vectors + one state per Maxwell arm; the "
             "struts' Prony laws; the pole nearest the exact complex mode). Table 4.13 beside. The full damped exudyn "
             "model's poles equal the ADF model's to < 0.1 % (tests/test_adf.py) and are not repeated here.", "",
             "| report mode | Table 4.13 % | cemsim mode | Hz | MSE % | exact % | ADF pole Hz | ADF pole % | "
             "ADF / MSE |", "|---|---|---|---|---|---|---|---|---|"]
    rows = []
    for r in damping["table_4_13"]:
        index = r["report_index"]
        if index < 7 or r.get("index") is None:
            continue
        k = r["index"] - 1
        mse_row = damping["mse_modes"][k]
        exact = r.get("exact_pct")
        f_exact = mse_row.get("exact_freq_hz") or r["freq_hz"]
        target = 2 * np.pi * f_exact * (1j - (exact or r["added_pct"]) / 100.0)
        j = int(np.argmin(np.abs(poles - target)))
        z_adf = 100 * float(adf.zeta[j])
        rows.append({"report_index": index, "table_4_13_pct": rz[index - 1], "index": r["index"],
                     "freq_hz": r["freq_hz"], "mse_pct": r["added_pct"], "exact_pct": exact,
                     "adf_freq_hz": float(adf.freq_hz[j]), "adf_pct": z_adf})
        lines.append(f"| {index} | {rz[index - 1]:.2f} | {r['index']} | {r['freq_hz']:.3f} | {r['added_pct']:.2f} | "
                     f"{_fmt(exact, '.2f')} | {adf.freq_hz[j]:.3f} | {z_adf:.2f} | {z_adf / r['added_pct']:.2f} |")
    cluster = [k for k in range(adf.n_modes) if 12.2 < adf.freq_hz[k] < 12.5 and adf.zeta[k] > 0.002]
    lines += ["", "The 12.3 Hz cable cluster: ADF poles with more than 0.2 % damping at "
              + ", ".join(f"{adf.freq_hz[k]:.3f} Hz ({100 * adf.zeta[k]:.2f} %)" for k in cluster)
              + "; the MSE modes there are listed in section 4's machinery (`cemsim mse`)."]
    return lines, {"modes": rows, "adf_cluster_12_3_hz": [{"freq_hz": float(adf.freq_hz[k]),
                                                             "damping_pct": float(100 * adf.zeta[k])}
                                                            for k in cluster]}
def _stations_section(modes):
    """The station study (issue 15): the calibration and validation sets, and the shipped stations beside the
    alternatives the study recorded (``[[extras.station_alternatives]]``), each evaluated here."""
    from cemsim.plant import damped_modal_data
    from cemsim.stations import (
        CALIBRATION_GROUPS,
        GROUP_LABELS,
        HELD_OUT,
        adoption,
        calibration_terms,
        current_stations,
        evaluate_candidate,
        parse_stations,
        station_options,
        stations_label,
    )

    definition = modes.structure.definition
    lines = ["", "## 14. Sensor/actuator stations identified from the closed-loop evidence (beyond the report)", ""]
    try:
        options = station_options(definition)
    except CemsimError as exc:
        return lines + [f"(no station study: {exc})"], None
    shipped = current_stations(definition, options)
    rows = [("shipped", shipped, "the model file's stations")]
    for alt in definition.extras.get("station_alternatives", []):
        rows.append((alt["name"], {**shipped, **parse_stations(alt["stations"], options, alt["name"])}, alt["source"]))
    damped = damped_modal_data(modes.structure, "phase2_60")
    evs = [evaluate_candidate(modes, st, "validation", damped=damped) for _, st, _ in rows]
    lines += [f"Each collocated pair's placement among what the report's text allows (`[[extras.station_options]]`, "
              f"{options.count():,} combinations; models/README.md 'Station options'), identified by `cemsim stations "
              "--evaluate` on a calibration set decided before the search and judged on a held-out set never fitted. "
              "Every row below is evaluated here: the stations changed on the shipped model's modes (stations carry "
              "no mass, so Table 2.1 is section 1's for every row), each controller with its printed weights "
              "re-synthesized on them.", "",
              "Calibration set (fitted): Table 3.4 (LVF 1.1 and 1.2 gains on their SANDY design models: ln of each "
              "command variance over 0.5 V^2, every loop with a positive gain read as active; stable), Table 3.1 "
              "(five open-loop ratios to OSS #1 x), Table 3.2 (A1.4: six RMS LOS, eight commands) and A1.4's "
              "sigma_min and roll-off beside the report's. J = sum over the six groups of the mean squared ln "
              "ratio.", "",
              "Validation set (held out): Tables 3.3 (V1.1), 3.5 (HAC/LAC 1.1), 3.6 (HAC/LAC 1.2) and 4.18 "
              "(HAC/PAS), these controllers' margins and roll-off, Table 3.7 (closed-loop damping of modes 7-9) and "
              "Table 4.17 (damped open loop). Held-out metric: the median |ln(ours / report's predicted)| over the "
              "four controllers of the y LOS (12 values), x LOS (12) and thruster commands (32), as factors.", "",
              "| stations | J | " + " | ".join(GROUP_LABELS[g] for g in CALIBRATION_GROUPS)
              + " | A1.4 largest command / report's | A1.4 y red. % | held-out y LOS | x LOS | commands | stable | "
              "sigma_min >= 0.5 | roll-off >= 10 dB |",
              "|---|---|" + "---|" * len(CALIBRATION_GROUPS) + "---|---|---|---|---|---|---|---|"]
    for (name, _st, _src), ev in zip(rows, evs):
        terms = calibration_terms(ev)
        groups = " | ".join("unstable" if terms.get(g) is None else f"{np.mean(np.square(terms[g])):.3f}"
                            for g in CALIBRATION_GROUPS)
        m, v = ev["validation"]["metric"], ev["validation"]
        margins = sum(v[c]["margins"]["meets_margins"] for c in HELD_OUT)
        rolloff = sum(v[c]["margins"]["meets_rolloff"] for c in HELD_OUT)
        a14 = ev["a14"]
        lines.append(f"| {name} | {ev['cost']:.3f} | {groups} | {max(a14['ratio_volts']):.1f} | "
                     f"{100 * a14['reduction']['average_y']:.1f} | {m['median_ratio_y_los']:.3f} | "
                     f"{m['median_ratio_x_los']:.3f} | {m['median_ratio_commands']:.3f} | "
                     f"{'all' if m['all_stable'] else 'not all'} | {margins} of 4 | {rolloff} of 4 |")
    lines += ["", "| stations | placements (pair axis@point) | Table 3.7 modes 7 / 8 / 9, % (A1.4; HAC/LAC 1.2; "
              "HAC/PAS) | Table 4.17 ours / report's | source |", "|---|---|---|---|---|"]
    report_37 = "report 14.8 / 5.0 / 7.6; 12.3 / 5.6 / 5.8; 17.8 / 26.7 / 13.7"
    for (name, st, src), ev in zip(rows, evs):
        d = ev["validation"]["table_3_7_pct"]
        damp = "; ".join(" / ".join(f"{d[c].get(k, math.nan):.1f}" for k in ("7", "8", "9"))
                         for c in ("h2-a1.4", "haclac-1.2", "hacpas-1.6.1.2"))
        t417 = ", ".join(f"{r:.2f}" for r in ev["validation"]["table_4_17"].values())
        lines.append(f"| {name} | {stations_label(st)} | {damp} | {t417} | {src} |")
    lines += ["", f"Table 3.7 {report_37}. Table 4.17 in the order oss1x, oss1y, oss2x, oss2y, oss4x, oss4y. The "
              "groups of J are the mean squared ln ratios (their sum is J); A1.4 y red.: its average y RMS LOS "
              "reduction from the open loop (issue 6 accepts 60 % for the report's 72-75 %)."]
    base = evs[0]["validation"]["metric"]
    for (name, _st, _src), ev in zip(rows[1:], evs[1:]):
        adopt, checks = adoption(base, ev["validation"]["metric"])
        lines.append(f"Adoption rule (models/README.md) for '{name}' in place of the shipped stations: "
                     + ", ".join(f"{k.replace('_', ' ')} {'yes' if c else 'no'}" for k, c in checks.items())
                     + f": {'adopt' if adopt else 'do not adopt'}.")
    med = base["median_ratio_y_los"], base["median_ratio_commands"], base["median_ratio_x_los"]
    lines.append(f"The issue's targets (medians, held out): y LOS within a factor 1.5 (shipped {med[0]:.2f}: "
                 f"{'met' if med[0] <= 1.5 else 'not met'}), commands within 2 ({med[1]:.2f}: "
                 f"{'met' if med[1] <= 2.0 else 'not met'}), x LOS no worse than before ({med[2]:.2f}).")
    results = [{"name": name, "stations": stations_label(st), "source": src, "cost": ev["cost"],
                "calibration_terms": calibration_terms(ev), "held_out": ev["validation"]["metric"],
                "table_3_7_pct": ev["validation"]["table_3_7_pct"], "table_4_17": ev["validation"]["table_4_17"]}
               for (name, st, src), ev in zip(rows, evs)]
    return lines, results



#: report Table 4.16, ERA damping (%) of the passively damped article (phase2_60), beside the requirements
TABLE_4_16_ERA = {10: 4.00, 11: 4.65, 20: 7.89, 21: 4.35, 22: 3.20, 23: 3.44}


def _placement_section(structure, modes, out):
    from cemsim.damping.data import write_layout
    from cemsim.placement import INHERENT_PCT, optimize_placement

    result = optimize_placement(structure, modes=modes, progress=False, name="optimized_layout")
    path = write_layout(result.layout, out / "optimized_layout.toml",
                        header=[f"Written by cemsim reproduce (cemsim optimize): {result.message}"])
    ref = {m["report_mode"]: m for m in result.reference["modes"]}
    by = result.layout.count_by_type()
    lines = ["", "## 15. Damper placement optimized for Table 4.16's requirements (beyond the report)", "",
             "The report chose its 60 damped struts by hand from strain-energy tables (§4.3.5). `cemsim optimize` "
             "places dampers on the longerons and face diagonals of the main truss, laser tower and reflector truss "
             "(a longeron damper on a 10-in longeron, the diagonal damper on a 14.1-in diagonal; at most "
             + ", ".join(f"{n} {t}" for t, n in result.budget.items()) + " units, phase2_60's), measured damper "
             "properties (Table 4.12): greedy by modal strain energy, then swaps, on a Ritz reanalysis (the undamped "
             "modes and the static correction vector of every candidate strut), and checks the found layout by the "
             "full banded MSE and the exact complex-mode check. Total damping = "
             f"{INHERENT_PCT:g} % inherent (the report's design assumption, §4.2) + added; the required values are "
             "Table 4.16's (P2090992 numbering; modes matched by Table 2.1's names). "
             f"{result.evaluations} layouts were reanalysed.", "",
             "| report mode | required % (Table 4.16) | optimized: MSE % | optimized: exact % | phase2_60: MSE % | "
             "phase2_60: exact % | report ERA % (phase2_60 article) |", "|---|---|---|---|---|---|---|"]
    for m in result.modes:
        r = ref.get(m["report_mode"], {})
        lines.append(f"| {m['report_mode']} | {_fmt(m['required_pct'])} | {_fmt(m.get('total_damping_pct'), '.2f')} | "
                     f"{_fmt(m.get('exact_total_pct'), '.2f')} | {_fmt(r.get('total_damping_pct'), '.2f')} | "
                     f"{_fmt(r.get('exact_total_pct'), '.2f')} | {_fmt(TABLE_4_16_ERA.get(m['report_mode']), '.2f')} |")
    lines += ["", f"{len(result.layout.members)} dampers (" + ", ".join(f"{n} {t}" for t, n in sorted(by.items()))
              + f") against phase2_60's {result.reference['dampers']}: {result.message}. The layout is written to "
              f"[{path.name}]({path.name}) (`cemsim mse --layout {path.name}`). Table 4.16 lists ten more modes "
              "(28-50) of the P2090992 model that Table 2.1 does not name; they are not matched here."]
    return lines, result.as_dict()


def _monte_carlo_section(out, cases, progress=None):
    """The reconstruction Monte Carlo (examples/sweeps/reconstruction_mc.toml, ``cases`` cases) on a local dask
    cluster of one worker per core, its SQLite database in ``out``."""
    import argparse
    import dataclasses

    from cemsim.cli import _dask_client
    from cemsim.openloop import KEYS
    from cemsim.structure.schema import _data_dir
    from cemsim.sweep import load_sweep_spec, plot_summary, run_sweep, summarize

    spec_path = _data_dir("examples") / "sweeps" / "reconstruction_mc.toml"  # the wheel ships it beside the models
    spec = dataclasses.replace(load_sweep_spec(spec_path), cases=int(cases))
    db = out / "monte_carlo.sqlite"
    for f in (db, out / "monte_carlo.sqlite-journal"):
        if f.exists():
            f.unlink()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = min(cores, int(cases))
    try:
        with _dask_client(argparse.Namespace(workers=workers if workers > 1 else 0, scheduler=None)) as client:
            run = run_sweep(spec, db, client=client, progress=False)
    except CemsimError as exc:  # no dask.distributed: the same cases in this process
        if "dask" not in str(exc):
            raise
        workers = 1
        run = run_sweep(spec, db, progress=False)
    summary = summarize(db)
    metrics = summary["metrics"]
    n_params = len(spec.parameters)
    lines = ["", "## 16. Monte Carlo of the reconstruction (beyond the report)", "",
             f"{summary['done']} models ({summary['failed']} failed) with the {n_params} tuned and assumed parameters "
             "of the model file drawn lognormal about their values within their bounds (`examples/sweeps/"
             "reconstruction_mc.toml` says which and why; the values the report states are held), each rebuilt, its "
             "modes matched to Table 2.1 by name, and H2/LQG A1.4 (printed weights) re-synthesized on it and closed "
             f"on its evaluation plant: `cemsim sweep` ({'a local dask cluster, ' if run.backend != 'serial' else ''}"
             f"{run.backend}, {workers} worker{'s' if workers > 1 else ''}, "
             f"{run.cases_per_s:.2f} models/s, {run.wall_s:.0f} s; the cases in [{db.name}]({db.name})). "
             "'at' is the share of the models at or below the report's value: near 0 or 100 % the report's value "
             "lies outside what this reconstruction allows.", "",
             "| quantity | unit | 5 % | 25 % | median | 75 % | 95 % | report | report at |",
             "|---|---|---|---|---|---|---|---|---|"]

    def row(name, label, unit, scale=1.0):
        s = metrics.get(name, {})
        if not s.get("n"):
            return f"| {label} | {unit} | - | - | - | - | - | - | - |"
        q = " | ".join(_fmt(scale * s["quantiles"][k]) for k in ("5", "25", "50", "75", "95"))
        rep = s.get("report")
        at = "-" if rep is None else f"{s['report_percentile']:.0f} %"
        return f"| {label} | {unit} | {q} | {_fmt(None if rep is None else scale * rep)} | {at} |"

    lines.append(row("controller_reduction_x", "A1.4 average x RMS LOS reduction (§3.3.4 predicted)", "%", 100.0))
    lines.append(row("controller_reduction_y", "A1.4 average y RMS LOS reduction (§3.3.4 predicted)", "%", 100.0))
    stable = metrics.get("controller_stable", {})
    for name in metrics:
        if name.startswith("f_"):
            lines.append(row(name, f"Table 2.1 mode {name[2:]} (FEM)", "Hz"))
    for k in KEYS:
        lines.append(row(f"los_{k}", f"open-loop RMS LOS {k} (Table 3.1 predicted)", "arc-sec"))
    from cemsim.control.evaluate import report_reductions

    measured = report_reductions("h2-a1.4")["measured"]
    text = []
    for axis in ("x", "y"):
        s = metrics.get(f"controller_reduction_{axis}", {})
        if s.get("n"):
            values = 100 * np.array([s["quantiles"][k] for k in ("5", "95")])
            m_at = _share_below(db, f"controller_reduction_{axis}", measured[f"average_{axis}"])
            text.append(f"A1.4's average {axis} reduction lies in {values[0]:.1f} .. {values[1]:.1f} % for 90 % of the "
                        f"models (median {100 * s['quantiles']['50']:.1f} %); the report's predicted "
                        f"{100 * s['report']:.1f} % lies at {s['report_percentile']:.0f} % of them and its measured "
                        f"{100 * measured[f'average_{axis}']:.1f} % at {m_at:.0f} %.")
    outside = [name[2:] for name, s in metrics.items() if name.startswith("f_") and s.get("report_percentile")
               is not None and not 5.0 <= s["report_percentile"] <= 95.0]
    n_f = sum(1 for n in metrics if n.startswith("f_"))
    text.append(f"The report's frequency lies outside the models' 5-95 % range for {len(outside)} of the {n_f} "
                "Table 2.1 modes" + (f" (mode{'s' if len(outside) > 1 else ''} {', '.join(outside)})" if outside
                                     else "") + "; "
                f"A1.4 was stable on {int(round(stable.get('mean', 0) * stable.get('n', 0)))} of {stable.get('n', 0)} "
                f"models. Per model {summary['wall_s_per_case']:.2f} s (wall, on a worker).")
    lines += [""] + [" ".join(text)]
    try:
        picture = plot_summary(db, out / "monte_carlo.png",
                               metrics=["controller_reduction_x", "controller_reduction_y"]
                               + [n for n in metrics if n.startswith("f_") and int(n[2:]) >= 7]).name
        lines += ["", f"![monte carlo]({picture})"]
    except Exception as exc:  # a picture must not stop the report
        lines += ["", f"(Monte Carlo histograms not drawn: {exc})"]
    return lines, {"run": run.as_dict(), "summary": summary}


def _share_below(db, metric, value):
    import sqlite3

    con = sqlite3.connect(str(db))
    try:
        v = np.array([r[0] for r in con.execute(f'SELECT "m_{metric}" FROM cases WHERE status = \'done\'')
                      if r[0] is not None], float)
    finally:
        con.close()
    return float(100.0 * np.mean(v <= value)) if v.size else float("nan")



#: The files a reproduction writes into its folder (besides any a section adds): those an earlier run left and this
#: one did not write (a picture that failed) are removed when the new set is moved in.
REPRODUCTION_FILES = ("report.md", "results.json", "index.html", "model.png", "sigma.png", "dwell.png",
                      "sensitivity.png", "modes.html", "optimized_layout.toml", "monte_carlo.sqlite", "monte_carlo.png")


def reproduce(out="reproduction", progress=True, model=None, monte_carlo=200):
    """Run the reproduction and write ``report.md``, ``results.json``, ``index.html`` and pictures into ``out``.

    Everything is written into a temporary folder inside ``out`` and moved into place together at the end, the
    report last (:func:`cemsim.io.atomic.staged_folder`): a run that fails or is interrupted leaves the folder as
    the previous run left it, never an old report beside new pictures.

    Returns
    -------
    dict
        The results written to ``results.json``.
    """
    from cemsim.io.atomic import staged_folder

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CemsimError(f"reproduce: the output folder {out} is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CemsimError(f"reproduce: cannot make the output folder {out} ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK):
        raise CemsimError(f"reproduce: the output folder {out} is not writable")
    with staged_folder(out, last=("results.json", "index.html", "report.md"), replaces=REPRODUCTION_FILES) as stage:
        results, summary = _reproduce(stage, progress, model, out, monte_carlo)
    if summary:
        print(summary)
    return results


def _reproduce(out, progress, model, final, monte_carlo):
    """The study of :func:`reproduce`, written into ``out`` (its staging folder; ``final`` is where the files go).
    Returns the results and the closing progress line (or None)."""
    from cemsim.modal import solve_modes
    from cemsim.reference import match_modes, reference_modes
    from cemsim.structure import build_structure, load_model

    start = time.perf_counter()
    steps = _Steps(16, progress)
    definition = load_model(model)
    steps.step("structure")
    structure = build_structure(definition)
    steps.step("modes")
    modes = solve_modes(structure)
    matches = match_modes(modes.table(), reference_modes(definition))
    steps.step("strain energy")
    lines = ["# cemsim reproduction report", "",
             f"cemsim {__version__}, Python {platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M')}. "
             "Every reconstructed or tuned number of the model says so in the model file "
             f"(`{Path(definition.source_path).name}`); see models/README.md.", ""]
    lines += _modes_section(definition, structure, modes, matches)
    energy_lines, energy = _energy_section(modes, matches)
    lines += energy_lines
    steps.step("damping")
    damping_lines, damping = _damping_section(structure)
    lines += damping_lines
    steps.step("cross-check")
    check_lines, check = _crosscheck_section(structure)
    lines += check_lines
    steps.step("open loop")
    from cemsim.plant import damped_plant, plant_from_modes

    damped_identified = damped_plant(structure, "phase2_60", identified=True, undamped_modes=modes)
    openloop_lines, openloop = _openloop_section(structure, modes, damped_identified)
    lines += openloop_lines
    steps.step("controllers")
    design_lines, design, controllers, design_results = _design_section(structure, modes)
    lines += design_lines
    steps.step("LVF gain design")
    lvf_lines, lvf_design = _lvf_design_section(modes)
    lines += lvf_lines
    steps.step("tuned weights, LAC loops")
    tune_lines, tuned = _tuned_section(structure, modes, design_results)
    lines += tune_lines
    steps.step("time-domain tests")
    time_lines, time_domain = _time_domain_section(structure, modes, controllers, out,
                                                   openloop["disturbance_intensity"])
    lines += time_lines
    steps.step("what-if")
    whatif_lines, whatif = _whatif_section(structure, modes, openloop["disturbance_intensity"])
    lines += whatif_lines
    steps.step("parameter sensitivity")
    sensitivity_lines, sensitivity = _sensitivity_section(definition, out)
    lines += sensitivity_lines
    damped_models_lines, damped_models = _damped_models_section(structure, damping)
    lines += damped_models_lines
    steps.step("station study")
    stations_lines, stations = _stations_section(modes)
    lines += stations_lines
    steps.step("damper placement")
    placement_lines, placement = _placement_section(structure, modes, out)
    lines += placement_lines
    steps.step("Monte Carlo")
    monte_carlo_data = None
    if monte_carlo:
        mc_lines, monte_carlo_data = _monte_carlo_section(out, monte_carlo)
        lines += mc_lines
    else:
        lines += ["", "## 16. Monte Carlo of the reconstruction (beyond the report)", "",
                  "Not run (`cemsim reproduce --monte-carlo 0`)."]
    steps.step("pictures")
    picture = None
    try:
        from cemsim.viz.plots import plot_model

        picture = plot_model(definition, out / "model.png").name
        lines += ["", "## Pictures", "", f"![model]({picture})"]
        from cemsim.viz.plots import plot_sigma

        plants = {"undamped (Table 2.1 ID)": plant_from_modes(modes, identified=True),
                  "damped phase2_60 (Table 2.3 ID)": damped_identified}
        sigma = plot_sigma(plants, out / "sigma.png").name
        lines += ["", "Singular values of the thrusters -> LOS and thrusters -> accelerometers responses, undamped "
                  "and damped (report Figs. 2.24-2.27, 4.21-4.25 style):", "", f"![sigma]({sigma})"]
    except Exception as exc:  # a picture must not stop the report
        lines += ["", f"(model picture not drawn: {exc})"]
    viewer_page = None  # the 3D page index.html carries (issue 21)
    try:
        from cemsim.viz.scene import mode_shape_html

        page, _frames = mode_shape_html(structure, modes, [7, 8, 9, 10, 11, 20], out / "modes.html")
        name = viewer_page = Path(page).name
        lines += ["", f"The first six elastic modes animated in 3D (offline page, meshcat's viewer): [{name}]({name}) "
                  "(`cemsim view modes`); a recording of a random test for Foxglove: "
                  "`cemsim record h2-a1.4 --out a14.mcap`."]
    except ImportError as exc:
        lines += ["", f"(3D mode page not written: {exc}; trimesh and meshcat are dependencies of cemsim: reinstall "
                  "it with them, `python -m pip install .`)"]
    except Exception as exc:  # a picture must not stop the report
        lines += ["", f"(3D mode page not written: {exc})"]
    elapsed = time.perf_counter() - start
    lines += ["", f"Run time {elapsed:.1f} s."]
    steps.close()
    results = {
        "cemsim_version": __version__, "model": definition.name, "dof": structure.ndof,
        "total_mass_lb": structure.total_mass() / LB, "modes": modes.table(),
        "table_2_1": [m.as_dict() for m in matches], "table_4_7": energy, "damping": damping, "crosscheck": check,
        "openloop": openloop, "controllers": design, "lvf_design": lvf_design, "tuned_weights": tuned,
        "time_domain": time_domain, "whatif_groups": whatif, "parameter_sensitivity": sensitivity,
        "damped_models": damped_models, "station_study": stations, "damper_placement": placement,
        "monte_carlo": monte_carlo_data, "seconds": elapsed,
    }
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out / "results.json").write_text(json.dumps(results, indent=2), encoding="utf-8")
    # the same block lines as one self-contained offline page: tables, pictures inline, the 3D page carried inside
    from cemsim.viz.report_page import report_page_html

    (out / "index.html").write_text(report_page_html(lines, out, viewer=viewer_page), encoding="utf-8")
    summary = None
    if progress:
        passed = sum(1 for m in matches if m.within_tolerance)
        summary = (f"cemsim reproduce: {len(modes)} modes below 30 Hz; {passed}/{len(matches)} Table 2.1 modes "
                   f"within tolerance; report written to {final / 'report.md'} and {final / 'index.html'} "
                   f"({elapsed:.1f} s)")
    return results, summary
