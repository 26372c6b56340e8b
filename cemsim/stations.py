"""Which way the thruster/accelerometer stations point, and where on their plates they sit, identified from the
report's closed-loop evidence and validated on held-out tables (beyond the report; issue 15).

The report gives no station geometry (Fig. 2.3 is not in our copy): models/README.md "Stations" records what
was assumed. Stations are discrete parameters, and the report holds evidence about them. The model file declares,
per collocated pair, the placements the report's text allows (``[[extras.station_options]]``: the pair's plate,
its axes, its points, each with its provenance); this module

- reads them (:func:`station_options`) and makes a model with any choice (:func:`with_stations`,
  :func:`candidate_modes`: the stations carry no mass of their own, so every candidate shares the structure, its
  modes and Table 2.1; only the plant's input and output rows change);
- computes the evidence, cheapest first, each a plain function of a candidate's modes:
  :func:`lvf_evidence` (Table 3.4: the report's LVF 1.1 / 1.2 gains closed on their SANDY design models,
  command variances against SANDY's 0.5 V^2 and stability), :func:`openloop_evidence` (Table 3.1's
  intensity-free open-loop ratios), :func:`a14_evidence` (H2/LQG A1.4 with the printed weights re-synthesized on
  the candidate: Table 3.2's predicted RMS LOS and thruster commands, its margins and roll-off beside the
  report's), and, held out, :func:`validation_evidence` (V1.1, HAC/LAC 1.1 / 1.2 and HAC/PAS re-synthesized with
  their printed weights: Tables 3.3, 3.5, 3.6, 4.18, their margins and roll-off, Table 3.7's closed-loop damping
  and Table 4.17's damped open loop);
- scores a candidate on the calibration set only (:func:`calibration_cost`) and searches the combinations
  (:func:`search_stations`: block-coordinate descent over the plates, cheap evidence first, an exact bound
  pruning the expensive stage, which runs on :func:`cemsim.parallel.evaluate_cases`, serially or on dask);
- applies the adoption rule written in models/README.md before the search (:func:`adoption`).

Sign. Flipping a collocated pair's axis flips its thruster and its accelerometer together: the plant becomes
S G S with S = diag(+-1), a diagonal LVF law is unchanged, an H2 design with diagonal weights becomes S K S, and
the open-loop disturbance is independent on every thruster. No evidence here sees the sign, so an axis is
one of x, y, z (tests/test_stations.py checks the invariance).

Points. On a rigid plate the motion of a point p along u is u . (t + theta x (p - c)) = u . t + theta . ((p - c)
x u): two points whose difference is parallel to u are the same station for that axis. Of the eight corners of a
plate bay, four differ for each axis; with the centre (the centroid of the plate's attach nodes) five.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from cemsim.errors import CemsimError, ModelFileError

__all__ = ["AXES", "CALIBRATION_GROUPS", "HELD_OUT", "Placement", "StationOptions", "StationStudy",
           "a14_evidence", "adoption", "calibration_cost", "candidate_modes", "current_stations", "evaluate_candidate",
           "heldout_metric", "lvf_evidence", "openloop_evidence", "parse_stations", "search_stations",
           "station_options", "stations_label", "validation_evidence", "with_stations"]

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: SANDY's limit on every LVF thruster command variance (report §3.4.4), V^2.
LVF_LIMIT_V2 = 0.5
#: The Table 3.4 designs and the design model each was made on (§3.4.4: LVF 1.2 without the rigid-body modes).
LVF_DESIGNS = (("lvf-1.1", True), ("lvf-1.2", False))
#: The calibration controller (Table 3.2) and the held-out ones (Tables 3.3, 3.5, 3.6, 4.18), printed weights.
CALIBRATION_CONTROLLER = "h2-a1.4"
HELD_OUT = ("h2-v1.1", "haclac-1.1", "haclac-1.2", "hacpas-1.6.1.2")
#: Table 3.7 closed-loop damping (%) of report modes 7-9 (first torsion, pitch and yaw first bending).
TABLE_3_7 = {"h2-a1.4": (14.8, 5.0, 7.6), "haclac-1.2": (12.3, 5.6, 5.8), "hacpas-1.6.1.2": (17.8, 26.7, 13.7)}
#: The groups of the calibration cost (:func:`calibration_cost`), cheapest first.
CALIBRATION_GROUPS = ("table_3_4_lvf_1_1", "table_3_4_lvf_1_2", "table_3_1_ratios", "table_3_2_los",
                      "table_3_2_commands", "a14_margins_rolloff")
CHEAP_GROUPS = CALIBRATION_GROUPS[:3]
GROUP_LABELS = dict(zip(CALIBRATION_GROUPS, ("T3.4 LVF 1.1", "T3.4 LVF 1.2", "T3.1 ratios", "T3.2 LOS",
                                             "T3.2 commands", "A1.4 margins, roll-off")))
#: Adoption rule (models/README.md): the x LOS median |ln ratio| may grow by at most this much.
X_LOS_ALLOWANCE = math.log(1.05)
_TOL = 1e-6  # m: rigid-plate point equivalence


# --------------------------------------------------------------------------------------------------------------
# Station options as data
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Placement:
    """One placement of collocated pair ``pair``: along ``axis`` at ``point`` (a node name or ``"centre"``, the
    centroid of the plate's attach ``nodes``) of ``plate``."""

    pair: int
    plate: str
    axis: str
    point: str
    nodes: tuple

    @property
    def label(self):
        return f"{self.axis}@{self.point}"

    def as_dict(self):
        return {"pair": self.pair, "plate": self.plate, "axis": self.axis, "point": self.point}


@dataclass(frozen=True)
class StationOptions:
    """The placements the model file allows: ``pairs`` pair -> tuple of distinct :class:`Placement`;
    ``plates`` plate -> its pairs (file order); ``sources`` pair -> provenance; ``distinct_axes``: the two pairs
    of a plate along different axes (with its provenance ``distinct_axes_source``)."""

    pairs: dict
    plates: dict
    sources: dict
    distinct_axes: bool
    distinct_axes_source: str
    equivalent: dict = field(default_factory=dict)  # pair -> {label of a dropped point: label of its twin}

    def plate_choices(self, plate):
        """Every allowed assignment of the plate's pairs: a list of tuples of placements (in ``plates`` order)."""
        pairs = self.plates[plate]
        out = []
        for combo in itertools.product(*(self.pairs[p] for p in pairs)):
            axes = [c.axis for c in combo]
            if self.distinct_axes and len(set(axes)) < len(axes):
                continue
            out.append(combo)
        return out

    def count(self):
        """Number of allowed combinations over all plates."""
        return math.prod(len(self.plate_choices(p)) for p in self.plates)

    def table(self):
        lines = [f"{'pair':>4} {'plate':<16} {'options':>7}  placements (axis@point)   provenance"]
        for plate, pairs in self.plates.items():
            for p in pairs:
                labels = " ".join(c.label for c in self.pairs[p])
                lines.append(f"{p:>4} {plate:<16} {len(self.pairs[p]):>7}  {labels}")
                lines.append(f"{'':>30}{self.sources[p]}")
        lines.append(f"two pairs of a plate along different axes: {self.distinct_axes} ({self.distinct_axes_source})")
        lines.append(f"combinations: {self.count():,} (" + " x ".join(
            f"{plate} {len(self.plate_choices(plate))}" for plate in self.plates) + ")")
        return "\n".join(lines)


def station_options(definition):
    """The station options of a model definition (``[[extras.station_options]]``, models/README.md).

    Raises
    ------
    ModelFileError
        The file declares none, or an entry names an unknown plate, node, axis or point.
    """
    extras = definition.extras
    entries = extras.get("station_options")
    file = definition.source_path
    if not entries:
        raise ModelFileError(file, "extras.station_options", "the model declares no station options (see "
                             "models/README.md, 'Station options')")
    payloads = {p.name: p for p in definition.payloads}
    xyz = {n: definition.node_xyz[i] for i, n in enumerate(definition.node_names)}
    pairs, plates, sources, equivalent = {}, {}, {}, {}
    for i, e in enumerate(entries):
        key = f"extras.station_options[{i}]"
        pair, plate = int(e["pair"]), str(e["plate"])
        if pair in pairs:
            raise ModelFileError(file, f"{key}.pair", f"pair {pair} is listed twice")
        if plate not in payloads:
            raise ModelFileError(file, f"{key}.plate", f"unknown payload {plate!r} (payloads: {', '.join(payloads)})")
        attach = payloads[plate].attach
        centre = np.mean([xyz[n] for n in attach], axis=0)
        placements, twins = [], {}
        for axis in e["axes"]:
            u = np.array(AXES[axis])
            kept = []  # (position, label) of this axis' distinct points
            for point in _points(e["points"], attach, file, key):
                p = centre if point == "centre" else xyz[point]
                label = f"{axis}@{point}"
                twin = next((lab for q, lab in kept if np.linalg.norm(np.cross(p - q, u)) < _TOL), None)
                if twin is not None:  # differs only along the axis: the same station on a rigid plate
                    twins[label] = twin
                    continue
                kept.append((p, label))
                placements.append(Placement(pair, plate, axis, point,
                                            tuple(attach) if point == "centre" else (point,)))
        pairs[pair] = tuple(placements)
        plates.setdefault(plate, []).append(pair)
        sources[pair] = str(e.get("source", ""))
        equivalent[pair] = twins
    rule = extras.get("station_distinct_axes", {"value": False, "source": ""})
    return StationOptions(pairs, {k: tuple(v) for k, v in plates.items()}, sources, bool(rule["value"]),
                          str(rule.get("source", "")), equivalent)


def _points(points, attach, file, key):
    out = []
    for p in points:
        if p == "corners":
            out += list(attach)
        elif p == "centre":
            out.append("centre")
        elif p in attach:
            out.append(p)
        else:
            raise ModelFileError(file, f"{key}.points", f"{p!r} is not 'corners', 'centre' or an attach node of "
                                 "the plate")
    return list(dict.fromkeys(out))


def current_stations(definition, options=None):
    """The model's own stations as placements (pair -> :class:`Placement`) of the pairs ``options`` covers, each
    matched to its allowed option (a sign flip or a rigid-plate twin counts as the same placement)."""
    options = station_options(definition) if options is None else options
    out = {}
    for t in definition.thrusters:
        if t.index not in options.pairs:
            continue
        axis = _axis_of(t.direction)
        point = "centre" if t.nodes else t.node
        label = f"{axis}@{point}"
        label = options.equivalent.get(t.index, {}).get(label, label)
        match = [c for c in options.pairs[t.index] if c.label == label]
        if axis is None or not match:
            raise CemsimError(f"{definition.name}: thruster {t.index} ({t.node}, direction {list(t.direction)}) is "
                              "not among its station options")
        out[t.index] = match[0]
    return out


def _axis_of(direction):
    d = np.abs(np.asarray(direction, float))
    k = int(np.argmax(d))
    return "xyz"[k] if abs(d[k] - 1.0) < 1e-9 else None


def stations_label(stations):
    """A short name: ``1 z@main.0.0, 2 y@main.0.0, ...``."""
    return ", ".join(f"{p} {stations[p].label}" for p in sorted(stations))


def parse_stations(text, options, what="stations"):
    """Placements from a :func:`stations_label` text (``"1 z@main.0.0, 2 y@centre, ..."``); a pair left out keeps
    the model's. Raises CemsimError naming ``what`` on a pair or placement the options do not allow."""
    out = {}
    for item in (t.strip() for t in str(text).split(",") if t.strip()):
        pair, _, label = item.partition(" ")
        if not pair.isdigit() or int(pair) not in options.pairs:
            raise CemsimError(f"{what}: {item!r} names no pair with station options "
                              f"({', '.join(map(str, options.pairs))})")
        pair = int(pair)
        match = [c for c in options.pairs[pair] if c.label == label.strip()]
        if not match:
            raise CemsimError(f"{what}: {label.strip()!r} is not a placement of pair {pair} (one of: "
                              f"{', '.join(c.label for c in options.pairs[pair])})")
        out[pair] = match[0]
    return out


def _key(stations):
    return tuple((p, stations[p].axis, stations[p].point) for p in sorted(stations))


def with_stations(definition, stations):
    """A copy of ``definition`` whose thrusters and accelerometers are the collocated ``stations`` (pair ->
    :class:`Placement`; pairs not given keep theirs). Vertical axes get the mount angle 90 deg (no gravity term),
    horizontal ones 0 (eq. 2.5). The raw file data is updated too, so that a reload (e.g. by the calibration's
    :meth:`~cemsim.structure.ModelDefinition.with_parameters`) keeps the stations."""
    from cemsim.structure.schema import StationDef

    thr = {t.index: t for t in definition.thrusters}
    acc = {a.index: a for a in definition.accelerometers}
    raw = dict(definition.extras.get("raw", {}))
    raw_thr = {int(t["index"]): dict(t) for t in raw.get("thruster", [])}
    raw_acc = {int(a["index"]): dict(a) for a in raw.get("accelerometer", [])}
    for p, c in stations.items():
        u = np.array(AXES[c.axis])
        mount = 90.0 if c.axis == "z" else 0.0
        nodes = c.nodes if c.point == "centre" else ()
        thr[p] = StationDef(p, c.nodes[0], u, 90.0 if c.axis == "z" else 0.0, "", nodes)
        acc[p] = StationDef(p, c.nodes[0], u, mount, "", nodes)
        where = {"nodes": list(c.nodes)} if c.point == "centre" else {"node": c.nodes[0]}
        raw_thr[p] = {"index": p, **where, "direction": list(u)}
        raw_acc[p] = {"index": p, **where, "direction": list(u), "mount_angle_deg": mount}
    raw["thruster"] = [raw_thr[k] for k in sorted(raw_thr)]
    raw["accelerometer"] = [raw_acc[k] for k in sorted(raw_acc)]
    return replace(definition, thrusters=tuple(thr[k] for k in sorted(thr)),
                   accelerometers=tuple(acc[k] for k in sorted(acc)), extras={**definition.extras, "raw": raw})


def candidate_modes(modes, stations):
    """The modes of the model with ``stations``: the same structure (stations carry no mass), mode shapes and
    frequencies, with the candidate's station definition (what the plant builder reads)."""
    from cemsim.modal import Modes

    structure = modes.structure
    out = Modes(structure.replace(definition=with_stations(structure.definition, stations)), modes.omega2,
                modes.phi)
    for cache in ("_names", "_energy"):  # shape-only results (names, strain energies): the same for every candidate
        if cache in modes.__dict__:
            object.__setattr__(out, cache, modes.__dict__[cache])
    return out


# --------------------------------------------------------------------------------------------------------------
# Evidence functions (cheapest first)
# --------------------------------------------------------------------------------------------------------------
def lvf_evidence(modes):
    """Table 3.4: the report's LVF 1.1 and 1.2 gains closed on their SANDY design models of ``modes``.

    LVF 1.1 on the model with the rigid-body modes, LVF 1.2 on the one without (§3.4.4), each with the
    second-order pseudo-integrator the gains were designed with (eq. 3.53) and unit-intensity white noise on every
    thruster command (:mod:`cemsim.control.lvf_design`).

    Returns
    -------
    dict
        Per design ``{"stable", "abscissa" (1/s), "variance_v2" (8, V^2), "gains"}``.
    """
    from cemsim.control.evaluate import single_thread_blas
    from cemsim.control.lvf import load_lvf_spec
    from cemsim.control.lvf_design import lvf_design_model

    out = {}
    with single_thread_blas():
        for name, rigid in LVF_DESIGNS:
            spec = load_lvf_spec(name)
            model = lvf_design_model(modes, pseudo_integrator=(spec.order, spec.break_hz, spec.zeta),
                                     rigid_modes=rigid)
            point = model.evaluate(np.asarray(spec.gains, float))
            out[name] = {"stable": bool(point.stable), "abscissa": float(point.abscissa),
                         "variance_v2": [float(v) for v in point.command_variance_v2],
                         "gains": [float(g) for g in spec.gains]}
    return out


def openloop_evidence(modes):
    """Table 3.1: the undamped open-loop RMS LOS (Table 2.1 identified plant, 1-10 Hz disturbance calibrated to
    OSS #1 x = 167.3 arc-sec) and its five intensity-free ratios to OSS #1 x beside the report's.

    Returns
    -------
    dict
        ``{"rms_arcsec", "intensity" (V^2 s), "ratio": {output: (ours / oss1x) / (report / oss1x)}}``.
    """
    from cemsim.control.evaluate import single_thread_blas
    from cemsim.openloop import KEYS, TABLE_3_1, open_loop_rms

    with single_thread_blas():
        ol = open_loop_rms(modes.structure, modes=modes)
    rms, ref = ol["rms_arcsec"], TABLE_3_1["predicted"]
    ratio = {k: (rms[k] / rms["oss1x"]) / (ref[k] / ref["oss1x"]) for k in KEYS if k != "oss1x"}
    return {"rms_arcsec": rms, "intensity": float(ol["disturbance_intensity"]), "ratio": ratio}


def _margins(controller, plant, n_freq=600):
    """sigma_min (Osborne-scaled) at the inputs and outputs over 0.01-4 Hz and the roll-off margin (dB, the
    smaller of inputs and outputs, at the HAC loop for HAC/LAC) over 5-175 Hz, and beyond ``rolloff_from_hz``
    where the controller relaxes it (HAC/PAS): :func:`cemsim.control.evaluate.evaluate_controller`'s margins."""
    from cemsim.analysis import plant_margins, rolloff_margins
    from cemsim.control.evaluate import _grid, loop_responses

    f_in = _grid(0.01, 4.0, n_freq, plant.freq_hz, plant.zeta)
    G, C = loop_responses(plant, controller, f_in)
    pm = plant_margins(G, C, 2 * np.pi * f_in)
    hac = getattr(controller, "inner_gains", None) is not None
    nyquist = 0.5 * float(getattr(controller, "sample_rate_hz", 350.0))

    def rolloff(lo):
        f = _grid(lo, nyquist, 2 * n_freq, plant.freq_hz, plant.zeta)
        G, C = loop_responses(plant, controller, f, at_hac=hac)
        ro = rolloff_margins(G, C, 2 * np.pi * f)
        return float(min(ro.inputs.small_gain_margin_db, ro.outputs.small_gain_margin_db))

    out = {"sigma_min_input": float(pm.inputs.minimum), "sigma_min_output": float(pm.outputs.minimum),
           "rolloff_db": rolloff(5.0)}
    relaxed = float(getattr(controller, "rolloff_from_hz", None) or 0.0)
    out["rolloff_required_db"] = rolloff(relaxed) if relaxed > 5.0 else out["rolloff_db"]
    out["meets_margins"] = bool(out["sigma_min_input"] >= 0.5 and out["sigma_min_output"] >= 0.5)
    out["meets_rolloff"] = bool(out["rolloff_required_db"] >= 10.0)
    return out


def _report_sigma(name):
    """The report's sigma_min at the inputs and outputs from its phase margins (PM = 2 asin(sigma / 2), eq. 3.4)."""
    from cemsim.control.evaluate import REPORT

    m = REPORT[name]["margins"]
    return {loc: 2.0 * math.sin(math.radians(m[loc]["phase_deg"]) / 2.0) for loc in ("input", "output")}


def _closed_loop(name, modes, intensity, open_loop, damped=None, margins=True, damping=False):
    """A controller of the report (printed weights) re-synthesized on ``modes`` and closed on its evaluation plant:
    RMS LOS and commands beside its table, and (optionally) margins, roll-off and Table 3.7 damping."""
    from cemsim.control import design_h2, load_h2_spec
    from cemsim.control.evaluate import (
        REPORT,
        _abcd,
        _loop_plant,
        close_loop_matrices,
        closed_loop_rms,
        evaluation_plant,
        loop_modal_damping,
    )
    from cemsim.openloop import KEYS
    from cemsim.plant import damped_plant

    spec = load_h2_spec(name)
    if spec.plant == "damped":
        if damped is None:
            raise CemsimError(f"{name}: the damped modal data of layout {spec.layout} are needed")
        structure = modes.structure
        design = damped_plant(structure, spec.layout, identified=spec.identified, undamped_modes=modes,
                              modal_data=damped, keep_modes=list(spec.keep_modes), modal_outputs=True,
                              dynamics=False)
        plant = damped_plant(structure, spec.layout, identified=True, undamped_modes=modes, modal_data=damped)
        controller = design_h2(spec, design_plant=design)
    else:
        controller = design_h2(spec, modes)
        plant = evaluation_plant(modes, spec.plant, spec.layout, spec.sample_rate_hz)
    cl = closed_loop_rms(controller, plant, intensity, open_loop)
    ref = REPORT[name]
    out = {"stable": cl["stable"], "rms_arcsec": cl["rms_arcsec"], "rms_volts": cl["rms_volts"],
           "ratio_los": {k: cl["rms_arcsec"][k] / ref["predicted_closed_loop"][k] for k in KEYS},
           "ratio_volts": [v / r for v, r in zip(cl["rms_volts"], ref["predicted_volts"])],
           "reduction": cl["reduction"]}
    if margins:
        out["margins"] = _margins(controller, plant)
        out["margins"]["report_sigma_min"] = _report_sigma(name)
        out["margins"]["report_rolloff_db"] = float(ref["rolloff_db"])
    if damping and name in TABLE_3_7 and cl["stable"]:
        K = controller.statespace
        Pm, states = _loop_plant(plant, list(K.input_labels), list(K.output_labels))
        A = close_loop_matrices(Pm, _abcd(K), len(K.input_labels))[0]
        clm = loop_modal_damping(A, plant, states)
        index = {int(o["report_mode"]): pos for pos, m in enumerate(plant.mode_numbers) for o in plant.overrides
                 if int(o["mode"]) == int(m) and o.get("report_mode") is not None}
        out["damping_pct"] = {str(m): float(100 * clm.zeta_closed[index[m]]) for m in (7, 8, 9) if m in index}
        out["ratio_damping"] = {k: v / TABLE_3_7[name][int(k) - 7] for k, v in out["damping_pct"].items()}
    return out


def a14_evidence(modes, openloop=None):
    """Table 3.2: H2/LQG A1.4 with the printed weights (eqs. 3.28-3.33) re-synthesized on ``modes`` and closed on
    its evaluation plant: predicted RMS LOS and thruster commands beside the report's, and its margins
    (sigma_min) and roll-off beside the report's (§3.3.4). ``openloop``: :func:`openloop_evidence` of ``modes``
    when known (the disturbance intensity)."""
    from cemsim.control.evaluate import single_thread_blas

    openloop = openloop_evidence(modes) if openloop is None else openloop
    with single_thread_blas():
        return _closed_loop(CALIBRATION_CONTROLLER, modes, openloop["intensity"], openloop["rms_arcsec"])


def validation_evidence(modes, damped, openloop=None):
    """The held-out evidence, never fitted: V1.1, HAC/LAC 1.1, HAC/LAC 1.2 and HAC/PAS 1.6.1.2 (printed weights)
    re-synthesized on ``modes`` (HAC/PAS on the damped plant of ``damped``, the banded MSE modal data of its
    layout, :func:`cemsim.plant.damped_modal_data`): Tables 3.3, 3.5, 3.6 and 4.18, their margins and roll-off;
    Table 3.7's closed-loop damping of modes 7-9 (A1.4, HAC/LAC 1.2, HAC/PAS); Table 4.17's damped open loop."""
    from cemsim.control.evaluate import single_thread_blas
    from cemsim.openloop import KEYS, TABLE_4_17, _los_rms
    from cemsim.plant import damped_plant

    openloop = openloop_evidence(modes) if openloop is None else openloop
    W, ol = openloop["intensity"], openloop["rms_arcsec"]
    out = {}
    with single_thread_blas():
        for name in HELD_OUT:
            out[name] = _closed_loop(name, modes, W, ol, damped=damped, damping=True)
        a14 = _closed_loop(CALIBRATION_CONTROLLER, modes, W, ol, margins=False, damping=True)
        out["table_3_7"] = {n: out[n].get("ratio_damping", {}) for n in ("haclac-1.2", "hacpas-1.6.1.2")}
        out["table_3_7"]["h2-a1.4"] = a14.get("ratio_damping", {})
        out["table_3_7_pct"] = {n: (a14 if n == "h2-a1.4" else out[n]).get("damping_pct", {}) for n in TABLE_3_7}
        dplant = damped_plant(modes.structure, "phase2_60", inherent=True, undamped_modes=modes, modal_data=damped)
        drms = _los_rms(dplant, W, 4)
    out["table_4_17"] = {k: drms[k] / TABLE_4_17["predicted_damped"][k] for k in KEYS}
    out["metric"] = heldout_metric(out)
    return out


# --------------------------------------------------------------------------------------------------------------
# Scores
# --------------------------------------------------------------------------------------------------------------
def _ms(values):
    v = np.asarray(values, float)
    return float(np.mean(v ** 2)) if v.size else 0.0


def calibration_terms(evidence, reference=None):
    """The calibration cost's terms per group (natural logs), from :func:`evaluate_candidate`'s evidence.

    ``reference``: another candidate's evidence taken as "the report" instead of the report's tables (every term
    is ln of ours over the report's, so the difference of two candidates' terms is ln of ours over theirs): a
    test with a known answer.

    - Table 3.4 (per design): ln(E[u_i^2] / 0.5 V^2) on every loop with a positive gain (LVF 1.1's loop 6 has
      gain 0 and no command): SANDY enforced the limit on every loop, and an H2 optimum of collocated rate
      feedback, whose cost falls with each gain, holds it active on every loop it does not leave at zero (the
      reading of "active" written in models/README.md; cemsim's own LVF design on this model holds it on 7-8).
    - Table 3.1: ln of the five intensity-free ratios to OSS #1 x, ours over the report's.
    - Table 3.2 (A1.4): ln(ours / report's predicted) of the six RMS LOS and of the eight thruster commands.
    - A1.4 margins and roll-off: ln(sigma_min / report's) at the inputs and outputs, and the roll-off difference as
      a gain ratio, ln 10 (ours - report's dB) / 20.
    """
    terms = {}
    lvf = evidence.get("lvf")
    if lvf is not None:
        for (name, _), group in zip(LVF_DESIGNS, CALIBRATION_GROUPS[:2]):
            d = lvf[name]
            terms[group] = [math.log(v / LVF_LIMIT_V2) for v, g in zip(d["variance_v2"], d["gains"]) if g > 0
                            and v > 0] if d["stable"] else None
    ol = evidence.get("openloop")
    if ol is not None:
        terms["table_3_1_ratios"] = [math.log(r) for r in ol["ratio"].values()]
    a14 = evidence.get("a14")
    if a14 is not None:
        if a14["stable"]:
            terms["table_3_2_los"] = [math.log(r) for r in a14["ratio_los"].values()]
            terms["table_3_2_commands"] = [math.log(r) for r in a14["ratio_volts"]]
            m = a14["margins"]
            terms["a14_margins_rolloff"] = [math.log(m["sigma_min_input"] / m["report_sigma_min"]["input"]),
                                            math.log(m["sigma_min_output"] / m["report_sigma_min"]["output"]),
                                            math.log(10.0) * (m["rolloff_db"] - m["report_rolloff_db"]) / 20.0]
        else:
            for g in CALIBRATION_GROUPS[3:]:
                terms[g] = None
    if reference is not None:
        ref = calibration_terms(reference)
        for g, t in terms.items():
            if t is not None and g in ref:
                if ref[g] is None or len(ref[g]) != len(t):
                    raise CemsimError(f"the reference evidence has no comparable {g} (unstable or another loop set)")
                terms[g] = [a - b for a, b in zip(t, ref[g])]
    return terms


def calibration_cost(evidence, groups=CALIBRATION_GROUPS, reference=None):
    """J = sum over the calibration groups of the mean squared log ratio (:func:`calibration_terms`); inf when a
    Table 3.4 design or A1.4 is unstable on the candidate (the report flew them). Groups without evidence yet
    count 0, so the cost of the cheap groups alone is a lower bound of the whole. ``reference``: as
    :func:`calibration_terms`."""
    terms = calibration_terms(evidence, reference)
    total = 0.0
    for g in groups:
        if g not in terms:
            continue
        if terms[g] is None:
            return math.inf
        total += _ms(terms[g])
    return total


def heldout_metric(validation):
    """The adoption metric on the held-out controllers (models/README.md): the median |ln ratio| (ours over the
    report's predicted) of the closed-loop RMS y LOS (OSS #1/#2/#4 y, 4 controllers: 12 values), x LOS (12) and
    thruster commands (8 x 4 = 32), and the factors exp(median)."""
    y, x, v = [], [], []
    stable = True
    for name in HELD_OUT:
        d = validation[name]
        stable &= bool(d["stable"])
        for k, r in d["ratio_los"].items():
            (y if k.endswith("y") else x).append(abs(math.log(r)) if math.isfinite(r) else math.inf)
        v += [abs(math.log(r)) if math.isfinite(r) else math.inf for r in d["ratio_volts"]]
    med = {"y_los": float(np.median(y)), "x_los": float(np.median(x)), "commands": float(np.median(v))}
    return {"median_abs_log_ratio": med, "median_ratio_y_los": math.exp(med["y_los"]),
            "median_ratio_x_los": math.exp(med["x_los"]), "median_ratio_commands": math.exp(med["commands"]),
            "all_stable": bool(stable)}


def adoption(today, candidate):
    """The adoption rule written in models/README.md before the search: adopt the calibration winner only if, on
    the held-out controllers, the median |ln ratio| of the y LOS and of the thruster commands both fall, the x
    LOS's grows by at most ln 1.05, and every held-out controller is stable. Returns (adopt, reasons)."""
    a, b = today["median_abs_log_ratio"], candidate["median_abs_log_ratio"]
    checks = {"y_los_improves": b["y_los"] < a["y_los"], "commands_improve": b["commands"] < a["commands"],
              "x_los_no_worse": b["x_los"] <= a["x_los"] + X_LOS_ALLOWANCE,
              "held_out_stable": bool(candidate["all_stable"])}
    return all(checks.values()), checks


# --------------------------------------------------------------------------------------------------------------
# Evaluation of a candidate and the search
# --------------------------------------------------------------------------------------------------------------
def evaluate_candidate(modes, stations, stage="cheap", damped=None, evidence=None, reference=None):
    """The evidence of one candidate (pair -> :class:`Placement`) up to ``stage``: ``"cheap"`` (Tables 3.4 and
    3.1), ``"calibration"`` (+ A1.4, Table 3.2) or ``"validation"`` (+ the held-out set; needs ``damped``).
    ``evidence``: what is known already (not recomputed). A JSON-ready dict with ``cost`` (the calibration cost
    of what is computed) and ``seconds`` (CPU). ``reference``: as :func:`calibration_terms`."""
    t0 = time.process_time()
    ev = dict(evidence or {})
    cm = candidate_modes(modes, stations)
    if "lvf" not in ev:
        ev["lvf"] = lvf_evidence(cm)
    if "openloop" not in ev:
        ev["openloop"] = openloop_evidence(cm)
    stable_lvf = all(ev["lvf"][n]["stable"] for n, _ in LVF_DESIGNS)
    if stage in ("calibration", "validation") and "a14" not in ev and stable_lvf:
        ev["a14"] = a14_evidence(cm, ev["openloop"])
    if stage == "validation" and "validation" not in ev:
        ev["validation"] = validation_evidence(cm, damped, ev["openloop"])
    ev["cost"] = calibration_cost(ev, reference=reference)
    ev["cost_cheap"] = calibration_cost(ev, CHEAP_GROUPS, reference=reference)
    ev["seconds"] = ev.get("seconds", 0.0) + time.process_time() - t0
    ev["stations"] = {str(p): stations[p].as_dict() for p in sorted(stations)}
    ev["name"] = stations_label(stations)
    return ev


def _evaluate_case(case, modes, damped, stage, reference):
    """Module-level (picklable) task of the search: ``case`` = (stations, known evidence)."""
    stations, known = case
    return evaluate_candidate(modes, stations, stage, damped=damped, evidence=known, reference=reference)


@dataclass(frozen=True)
class StationStudy:
    """Result of :func:`search_stations`.

    ``today``: the model's own stations' evidence (calibration and validation); ``best``: the calibration winner's;
    ``candidates``: every candidate that reached the calibration stage, sorted by cost (dicts of
    :func:`evaluate_candidate`, the first few with their validation); ``adopted``: whether the rule adopts the
    winner, ``rule``: its checks; ``steps``: per plate step the options, the cheap and expensive evaluations and the
    pruning; ``counts``, ``timing_s`` (wall and CPU), ``backend``.
    """

    model: str
    today: dict
    best: dict
    candidates: list
    adopted: bool
    rule: dict
    steps: list
    counts: dict
    timing_s: dict
    backend: str
    options: dict

    def as_dict(self):
        from cemsim.jsonable import jsonable

        def entry(c):
            out = {"name": c["name"], "stations": c["stations"],
                   "calibration": {"cost": c["cost"], "cost_cheap": c["cost_cheap"], "terms": calibration_terms(c),
                                   "lvf": c.get("lvf"), "openloop_ratio": c["openloop"]["ratio"],
                                   "a14": c.get("a14")}}
            if "validation" in c:
                out["validation"] = {**c["validation"]["metric"], "evidence": c["validation"]}
            return out

        return jsonable({"model": self.model, "today": entry(self.today), "candidates": [entry(c) for c in
                         self.candidates], "best": self.best["name"], "adopted": self.best["name"] if self.adopted
                         else None, "rule": self.rule, "steps": self.steps, "counts": self.counts,
                         "timing_s": self.timing_s, "backend": self.backend, "options": self.options})

    def table(self, n=8):
        """Text: the held-out metric today and for the winner, and the best candidates by calibration cost."""
        lines = [f"{'rank':>4} {'cost':>8} {'cheap':>7} {'y LOS':>6} {'x LOS':>6} {'cmds':>6}  stations"]
        for i, c in enumerate([self.today] + self.candidates[:n]):
            m = c.get("validation", {}).get("metric")
            fac = (f"{m['median_ratio_y_los']:6.2f} {m['median_ratio_x_los']:6.2f} {m['median_ratio_commands']:6.2f}"
                   if m else f"{'-':>6} {'-':>6} {'-':>6}")
            rank = "now" if i == 0 else str(i)
            lines.append(f"{rank:>4} {c['cost']:8.3f} {c['cost_cheap']:7.3f} {fac}  {c['name']}")
        lines.append("(y LOS, x LOS, cmds: held-out median factor exp(median |ln ours/report|), printed weights; "
                     "cost: calibration cost J, cheap: its Table 3.4 + 3.1 part)")
        verdict = "ADOPT" if self.adopted else "do not adopt"
        lines.append(f"adoption rule on the winner: {verdict} (" + ", ".join(
            f"{k} {'yes' if v else 'no'}" for k, v in self.rule.items()) + ")")
        return "\n".join(lines)


def search_stations(modes=None, *, client=None, progress=True, max_sweeps=3, max_expensive=20, plates=None,
                    validate_top=4, damped=None, options=None, reference=None, validate=True):
    """Search the station combinations of a model's options on the calibration evidence, then apply the
    adoption rule on the held-out evidence.

    Block-coordinate descent over the plates from the model's own stations: for one plate at a time (the others
    held), every allowed assignment of its two pairs gets the cheap evidence (Tables 3.4 and 3.1, ~0.2 s); those
    whose Table 3.4 loops are unstable are dropped; the rest are taken in order of their cheap cost for the
    expensive evidence (A1.4, Table 3.2, ~1.5 s), stopping when the next one's cheap cost (a lower bound of its
    whole cost) is above the best whole cost found (an exact prune) or after ``max_expensive`` (a cap, counted in
    the result). The best assignment is kept; sweeps repeat until one changes nothing (at most ``max_sweeps``).
    The calibration winner and the ``validate_top`` next candidates get the held-out evidence; the rule is
    applied to the winner only.

    Parameters
    ----------
    modes : cemsim.modal.Modes, optional
        Modes of the model (default: cem_phase2's).
    client : dask.distributed.Client, optional
        Run the evaluations on this cluster (:func:`cemsim.parallel.evaluate_cases`); serial without.
    plates : sequence of str, optional
        Search only these plates (default all, in file order).
    damped : (freq, zeta, phi), optional
        The damped modal data of HAC/PAS's layout (computed when not given).
    options : StationOptions, optional
        The placements searched (default: the model file's, :func:`station_options`).
    reference : dict, optional
        Evidence of a candidate taken as "the report" (:func:`calibration_terms`; a test with a known answer).
    validate : bool
        Evaluate the held-out evidence and apply the adoption rule (False: calibration only, ``adopted`` False).
    """
    from cemsim.parallel import evaluate_cases
    from cemsim.plant import damped_modal_data

    t_wall, t_cpu = time.perf_counter(), time.process_time()
    if modes is None:
        from cemsim.modal import solve_modes
        from cemsim.structure import build_structure

        modes = solve_modes(build_structure(cross_check=False))
    definition = modes.structure.definition
    options = station_options(definition) if options is None else options
    plates = list(options.plates) if plates is None else list(plates)
    unknown = [p for p in plates if p not in options.plates]
    if unknown:
        raise CemsimError(f"no station options on plate {unknown[0]!r} (plates: {', '.join(options.plates)})")
    if damped is None and validate:
        damped = damped_modal_data(modes.structure, "phase2_60")
    start = current_stations(definition, options)
    # the modes and damped data go to every worker once, for the whole search: scattering the same objects again
    # in every evaluate_cases call reuses their content-hashed keys while the previous call releases them (dask
    # then cancels tasks for "lost dependencies", seen here)
    shared = (modes, damped) if client is None else tuple(client.scatter([modes, damped], broadcast=True))
    seen = {}
    counts = {"cheap": 0, "expensive": 0, "pruned_unstable": 0, "pruned_by_bound": 0, "cut_by_cap": 0}
    backend = "serial"

    def run(cases, stage, desc):
        nonlocal backend
        todo = [c for c in cases if _key(c) not in seen or not _has(seen[_key(c)], stage)]
        if todo:
            results, backend = evaluate_cases(_evaluate_case, [(c, _known(seen.get(_key(c)))) for c in todo],
                                              extra=(*shared, stage, reference), client=client, progress=progress,
                                              desc=desc, unit="candidate")
            for c, r in zip(todo, results):
                seen[_key(c)] = r
        return [seen[_key(c)] for c in cases]

    final = "validation" if validate else "calibration"
    today = run([start], final, "today's stations")[0]
    current, steps = dict(start), []
    for sweep in range(1, max_sweeps + 1):
        changed = False
        for plate in plates:
            pairs = options.plates[plate]
            cases = [{**current, **dict(zip(pairs, combo))} for combo in options.plate_choices(plate)]
            fresh = sum(_key(c) not in seen for c in cases)
            cheap = run(cases, "cheap", f"sweep {sweep} {plate}: cheap")
            counts["cheap"] += fresh
            order = sorted(range(len(cases)), key=lambda i: cheap[i]["cost_cheap"])
            unstable = sum(1 for i in order if not math.isfinite(cheap[i]["cost_cheap"]))
            counts["pruned_unstable"] += unstable
            order = [i for i in order if math.isfinite(cheap[i]["cost_cheap"])]
            cur = _key(current)
            best = run([current], "calibration", "current")[0]
            n_exp = 0
            batch = max(1, len(client.nthreads())) if client is not None else 1
            k = 0
            while k < len(order):
                if cheap[order[k]]["cost_cheap"] >= best["cost"]:
                    counts["pruned_by_bound"] += len(order) - k
                    break
                if n_exp >= max_expensive:
                    counts["cut_by_cap"] += len(order) - k
                    break
                take = [cases[i] for i in order[k:k + min(batch, max_expensive - n_exp)]]
                fresh = sum(not _has(seen.get(_key(c)), "calibration") for c in take)
                for r in run(take, "calibration", f"sweep {sweep} {plate}: A1.4"):
                    if r["cost"] < best["cost"]:
                        best = r
                counts["expensive"] += fresh
                n_exp += len(take)
                k += len(take)
            new = {int(p): options.pairs[int(p)][[c.label for c in options.pairs[int(p)]].index(
                f"{d['axis']}@{d['point']}")] for p, d in best["stations"].items()}
            steps.append({"sweep": sweep, "plate": plate, "options": len(cases), "unstable": unstable,
                          "expensive": n_exp, "best": best["name"], "cost": best["cost"],
                          "changed": _key(new) != cur})
            if _key(new) != cur:
                current, changed = new, True
        if not changed:
            break
    ranked = sorted([r for r in seen.values() if "a14" in r], key=lambda r: r["cost"])
    winner = current
    top = [winner] + [_stations_of(r, options) for r in ranked if _key(_stations_of(r, options)) != _key(winner)]
    run(top[:1 + validate_top] if validate else top[:1], final, "held-out")
    best = seen[_key(winner)]
    ranked = sorted([r for r in seen.values() if "a14" in r], key=lambda r: r["cost"])
    adopt, rule = (adoption(today["validation"]["metric"], best["validation"]["metric"]) if validate
                   else (False, {}))
    timing = {"wall": time.perf_counter() - t_wall, "cpu_main_process": time.process_time() - t_cpu,
              "cpu_evaluations": float(sum(r.get("seconds", 0.0) for r in seen.values()))}
    return StationStudy(definition.name, today, best, ranked, bool(adopt), rule, steps, counts, timing, backend,
                        {"combinations": options.count(), "plates": plates, "max_sweeps": max_sweeps,
                         "max_expensive": max_expensive})


def _has(record, stage):
    if record is None:
        return False
    if stage == "cheap":
        return True
    if stage == "calibration":
        return "a14" in record or not all(record["lvf"][n]["stable"] for n, _ in LVF_DESIGNS)
    return "validation" in record


def _known(record):
    if record is None:
        return None
    return {k: record[k] for k in ("lvf", "openloop", "a14", "validation", "seconds") if k in record}


def _stations_of(record, options):
    out = {}
    for p, d in record["stations"].items():
        p = int(p)
        out[p] = next(c for c in options.pairs[p] if c.axis == d["axis"] and c.point == d["point"])
    return out
