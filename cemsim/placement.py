"""Damper placement optimization (beyond the report, which chose its 60 struts by hand from strain-energy tables,
§4.3.5, Tables 4.7-4.9).

The dampers replace truss struts of the allowed kinds: a longeron damper (``phase1_longeron``, ``phase2_longeron``)
a 10-in longeron, a diagonal damper (``phase2_diagonal``) a 14.1-in face diagonal, of the main truss, the laser
tower or the reflector truss (the suspension trusses, battens and batten diagonals are not candidates), each type
within a budget (default: the units phase2_60 uses, Table 4.9: 12 Phase 1 longeron dampers, 32 Phase 2 longeron
and 16 diagonal dampers). Objectives:

- ``required-damping``: the fewest dampers that give the named modes (default Table 4.16's modes 10-23) their
  required damping, total = :data:`INHERENT_PCT` inherent (the report's design assumption, §4.2: "assumed to be
  at least 0.1 percent") + the MSE added damping, within the total budget;
- ``los``: for a given count, the least average open-loop RMS LOS (the six OSS outputs, each as a ratio to the
  undamped plant's, Table 2.1 basis as :mod:`cemsim.whatif`), or with a controller the least closed-loop RMS LOS,
  the controller kept or re-synthesized on each damped plant.

Search: greedy by modal strain energy, then a swap refinement. At every greedy step each free candidate is scored
by the added damping it would give by eq. 4.19 in the current modes (its elongation corrected quasi-statically for
its own stiffness: delta / (1 + dk F), F the flexibility between its end nodes); the best-scored few are reanalysed
and the best kept. The swap refinement removes every damper the requirements can spare and trades a damper for a
free candidate where that raises the least margin (or lowers the LOS), until nothing changes.

Cheap reanalysis (:class:`Reanalysis`): every layout is solved in one Ritz basis of the undamped modes (below
30 Hz) and the static correction vectors K^-1 b_c of every candidate strut (b_c: a unit pair of forces along it),
so that a layout's band eigenproblem is a dense problem of (modes + its dampers) unknowns; the basis spans the
local flexibility that a softer damper strut adds, and on phase2_60 it gives the banded MSE frequencies of the
Table 2.1 modes within 7e-4 and their added damping within 3e-3 relative (the rest is mostly the static
re-equilibration that :meth:`~cemsim.structure.model.StructuralModel.with_member_stiffness` adds); the undamped
modes alone (74 below 30 Hz, or 224 below 300 Hz) gave up to 4 % higher frequencies and up to 2.4 times less added
damping. The final layout is checked by the full banded MSE (:func:`cemsim.damping.mse.banded_mse`) and the exact
complex-mode check (:func:`cemsim.damping.complex_modes.exact_damping`); the search repeats with raised targets where
either falls short of a requirement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
import scipy.optimize as so

from cemsim.errors import CemsimError

__all__ = ["INHERENT_PCT", "TABLE_4_16_REQUIRED", "PlacementResult", "Reanalysis", "candidate_members",
           "optimize_placement"]

#: report Table 4.16 (= Table 4.1), required total damping (%) of the modes Table 2.1 names (P2090992 numbering)
TABLE_4_16_REQUIRED = {10: 1.35, 11: 2.1, 20: 1.25, 21: 1.5, 22: 0.5, 23: 2.1}
#: inherent damping (%) the report assumed in deriving the requirements (§4.2)
INHERENT_PCT = 0.1
#: component and member kinds whose struts a damper may replace
CANDIDATE_COMPONENTS = ("main_truss", "laser_tower", "reflector_tower")
LONGERON_KINDS = ("longeron",)
DIAGONAL_KINDS = ("side_diagonal", "updown_diagonal")
#: damper options reanalysed per greedy step (the best-scored by MSE)
TOP = 12
#: searches at most (each after the first with the goals raised where the full banded MSE or the exact check of the
#: found layout fell short of a requirement)
ATTEMPTS = 5
IN = 0.0254


def _phase2_budget():
    from cemsim.damping.data import load_layout

    return load_layout("phase2_60").count_by_type()


def candidate_members(structure, types=None, length_tolerance=0.02):
    """The candidate struts and the damper types each may take: ``[(member position, (type, ...)), ...]``.

    A longeron (or diagonal) of :data:`CANDIDATE_COMPONENTS` takes the longeron (diagonal) damper types whose
    node-to-node length (``dampers/types.toml``) equals its own within ``length_tolerance``.
    """
    from cemsim.damping.design import load_damper_types

    types = load_damper_types() if types is None else types
    lengths = {t: types[t].node_length for t in types.names}  # m
    out = []
    for k, m in enumerate(structure.definition.members):
        if m.component not in CANDIDATE_COMPONENTS or m.kind not in LONGERON_KINDS + DIAGONAL_KINDS:
            continue
        family = "longeron" if m.kind in LONGERON_KINDS else "diagonal"
        length = float(structure.member_length[k])
        fits = tuple(t for t in types.names if family in t and abs(lengths[t] / length - 1.0) <= length_tolerance)
        if fits:
            out.append((k, fits))
    return out


class Reanalysis:
    """Banded MSE of any layout of candidate struts in one Ritz basis (undamped modes + static corrections).

    Parameters
    ----------
    structure : StructuralModel
    modes : cemsim.modal.Modes
        The undamped modes (the basis and the modes tracked; below 30 Hz).
    bands : BandTable
    properties : PropertySource
        Damper stiffness and loss factor per type and band.
    members : sequence of int
        Positions (in ``definition.members``) of the candidate struts.
    """

    def __init__(self, structure, modes, bands, properties, members):
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        self.structure, self.modes, self.bands, self.properties = structure, modes, bands, properties
        self.members = np.asarray(members, int)
        layout = structure.layout
        nodes = layout.member_nodes[self.members]
        d = structure.xyz[nodes[:, 1]] - structure.xyz[nodes[:, 0]]
        unit = d / np.linalg.norm(d, axis=1)[:, None]
        n_c = len(self.members)
        rows = np.concatenate([3 * nodes[:, 1, None] + np.arange(3), 3 * nodes[:, 0, None] + np.arange(3)], axis=1)
        vals = np.concatenate([unit, -unit], axis=1)
        b = sp.csc_matrix((vals.ravel(), (rows.ravel(), np.repeat(np.arange(n_c), 6))), shape=(structure.ndof, n_c))
        K, M = structure.K.tocsc(), structure.M.tocsc()
        R = spla.splu(K).solve(b.toarray())
        #: flexibility between each candidate's end nodes along it, b^T K^-1 b (m/N)
        self.flexibility = np.einsum("ij,ij->j", b.toarray(), R)
        R /= np.sqrt(np.einsum("ij,ij->j", R, M @ R))[None, :]
        phi = modes.phi
        self.n_modes = phi.shape[1]
        T = np.hstack([phi, R])
        self.K_t = T.T @ (K @ T)
        self.M_t = T.T @ (M @ T)
        self.B_t = np.asarray((b.T @ T))  # elongation of each candidate (rows) in each basis vector
        self.P_t = phi.T @ (M @ T)  # projection on the undamped modes (tracking)
        self._T = T
        self.k0 = layout.member_stiffness[self.members]
        self.position = {int(m): j for j, m in enumerate(self.members)}
        self._props = {}

    def band_properties(self, damper_type, band):
        key = (damper_type, band.number)
        if key not in self._props:
            self._props[key] = self.properties.at_band(damper_type, band)
        return self._props[key]

    def solve(self, chosen, bands=None, fmax=30.0, keep_vectors=False):
        """Banded MSE of a layout: ``chosen`` = ((candidate index, damper type), ...).

        Returns
        -------
        dict
            ``freq_hz``, ``added`` (damping ratio, eq. 4.19), ``band`` (band number) and ``mac`` (tracking MAC) per
            undamped mode (nan where no band holds it); ``vectors``: per band number, (basis indices, Ritz vectors
            of every undamped mode, (n_basis_used, n_modes)) when ``keep_vectors``.
        """
        js = np.array([j for j, _ in chosen], int)
        types = [t for _, t in chosen]
        nm = self.n_modes
        S = np.concatenate([np.arange(nm), nm + js])
        Ks, Ms = self.K_t[np.ix_(S, S)], self.M_t[np.ix_(S, S)]
        Bs = self.B_t[js][:, S]
        bands = [b for b in self.bands.bands if b.lo_hz < fmax] if bands is None else bands
        n_keep = min(len(S), nm + 8)
        per_band = []
        for band in bands:
            kd = np.array([self.band_properties(t, band)[0] for t in types])
            eta = np.array([self.band_properties(t, band)[1] for t in types])
            Kb = Ks + (Bs.T * (kd - self.k0[js])) @ Bs if len(js) else Ks
            w2, Q = sl.eigh(Kb, Ms, subset_by_index=[0, n_keep - 1], check_finite=False)
            m = (self.P_t[:, S] @ Q) ** 2
            r, c = so.linear_sum_assignment(-m)
            freq = np.full(nm, np.nan)
            added = np.zeros(nm)
            freq[r] = np.sqrt(np.clip(w2[c], 0.0, None)) / (2.0 * np.pi)
            if len(js):
                delta = Bs @ Q[:, c]
                added[r] = 0.5 * np.sum(eta[:, None] * kd[:, None] * delta ** 2, axis=0) / np.maximum(w2[c], 1e-12)
            mac = np.zeros(nm)
            mac[r] = m[r, c]
            per_band.append((band, freq, added, mac, (S, Q[:, c]) if keep_vectors else None))
        freq, added, number, macs = (np.full(nm, np.nan), np.zeros(nm), np.zeros(nm, int), np.zeros(nm))
        vectors = {}
        for r in range(nm):
            inside = [p for p in per_band if p[0].lo_hz <= p[1][r] < p[0].hi_hz]
            if inside:
                p = max(inside, key=lambda p: min(p[1][r] - p[0].lo_hz, p[0].hi_hz - p[1][r]))
            else:  # at an edge between two bands' solutions: the band whose interval is nearest
                p = min(per_band, key=lambda p: min(abs(p[1][r] - p[0].lo_hz), abs(p[1][r] - p[0].hi_hz)))
            freq[r], added[r], number[r], macs[r] = p[1][r], p[2][r], p[0].number, p[3][r]
        if keep_vectors:
            vectors = {p[0].number: p[4] for p in per_band}
        return {"freq_hz": freq, "added": added, "band": number, "mac": macs, "vectors": vectors}

    def gains(self, solution, mode, options):
        """Estimated added damping (ratio) each option ``(candidate index, type)`` would give undamped mode ``mode``
        (0-based) if added to the layout of ``solution`` (a :meth:`solve` result with ``keep_vectors``): eq. 4.19 with
        the option's elongation in the current mode, corrected quasi-statically for its own stiffness."""
        band_number = int(solution["band"][mode])
        S, Q = solution["vectors"][band_number]
        band = next(b for b in self.bands.bands if b.number == band_number)
        js = np.array([j for j, _ in options], int)
        delta = self.B_t[js][:, S] @ Q[:, mode]
        omega2 = (2.0 * np.pi * solution["freq_hz"][mode]) ** 2
        props = {t: self.band_properties(t, band) for t in {t for _, t in options}}
        k = np.array([props[t][0] for _, t in options])
        eta = np.array([props[t][1] for _, t in options])
        amplification = 1.0 / (1.0 + (k - self.k0[js]) * self.flexibility[js])
        return 0.5 * eta * k * (delta * amplification) ** 2 / omega2

    def modal_data(self, chosen, fmax=30.0):
        """(freq_hz, zeta = 0.1 % + added, phi on every DOF) of a layout, as
        :func:`cemsim.plant.build.damped_modal_data` gives for the full banded MSE, modes below ``fmax``."""
        from cemsim.plant.build import DEFAULT_DAMPING

        sol = self.solve(chosen, fmax=fmax, keep_vectors=True)
        phi = np.empty((self.structure.ndof, self.n_modes))
        for r in range(self.n_modes):
            S, Q = sol["vectors"][int(sol["band"][r])]
            phi[:, r] = self._T[:, S] @ Q[:, r]
        order = np.argsort(sol["freq_hz"])
        keep = order[sol["freq_hz"][order] < fmax]
        return sol["freq_hz"][keep], DEFAULT_DAMPING + sol["added"][keep], phi[:, keep]


def _evaluate_trial(reanalysis, objective, chosen):
    """One layout's objective value (a module-level function, for dask)."""
    from cemsim.control.evaluate import single_thread_blas

    with single_thread_blas():
        return objective(reanalysis, chosen)


class _RequiredDamping:
    """Objective: meet required total damping (%) of some undamped modes."""

    kind = "required-damping"

    def __init__(self, targets, required_pct, reanalysis):
        self.targets = np.asarray(targets, int)  # undamped 0-based mode indices
        self.required = np.asarray(required_pct, float)
        self.goal = self.required.copy()  # raised where the full or exact check falls short
        fmin = np.nanmin(reanalysis.modes.freq_hz[self.targets])
        fmax = np.nanmax(reanalysis.modes.freq_hz[self.targets])
        self.bands = [b for b in reanalysis.bands.bands if b.hi_hz > 0.6 * fmin and b.lo_hz < 1.4 * fmax]

    def __call__(self, reanalysis, chosen):
        sol = reanalysis.solve(chosen, bands=self.bands)
        total = INHERENT_PCT + 100.0 * sol["added"][self.targets]
        short = np.clip(self.goal - total, 0.0, None) / self.goal
        return {"deficit": float(short.sum()), "margin": float(np.min((total - self.goal) / self.goal)),
                "total_pct": total.tolist()}

    @staticmethod
    def better(a, b):
        """True when evaluation ``a`` is better than ``b``."""
        if abs(a["deficit"] - b["deficit"]) > 1e-12:
            return a["deficit"] < b["deficit"]
        return a["margin"] > b["margin"]

    def met(self, e):
        return e["deficit"] <= 0.0

    def scores(self, reanalysis, chosen, options):
        sol = reanalysis.solve(chosen, bands=self.bands, keep_vectors=True)
        total = INHERENT_PCT + 100.0 * sol["added"][self.targets]
        deficit = np.clip(self.goal - total, 0.0, None)
        score = np.zeros(len(options))
        for k, r in enumerate(self.targets):
            gain = 100.0 * reanalysis.gains(sol, r, options)
            weight = 1.0 if deficit[k] > 0 else 0.02  # a little for margin where the requirement is met
            score += weight * np.minimum(gain, deficit[k] if deficit[k] > 0 else gain) / self.goal[k]
        return score


class _Los:
    """Objective: the average ratio of the six RMS LOS outputs to the undamped plant's (open or closed loop)."""

    kind = "los"

    def __init__(self, structure, modes, intensity, base_rms, controller=None, spec=None, resynthesize=False):
        self.structure, self.modes, self.intensity, self.base_rms = structure, modes, intensity, base_rms
        self.controller, self.spec, self.resynthesize = controller, spec, resynthesize
        self.weights = self._mode_weights()

    def _mode_weights(self):
        """Each undamped mode's share of the undamped open-loop LOS variance (summed over the outputs, each output
        normalized), from one-mode plants (the ranking heuristic of the greedy step)."""
        from cemsim.openloop import KEYS, _los_rms
        from cemsim.plant import plant_from_modes

        w = np.zeros(len(self.modes))
        for r in range(6, len(self.modes)):
            rms = _los_rms(plant_from_modes(self.modes, identified=True, keep_modes=[r + 1]), self.intensity, 4)
            w[r] = sum((rms[k] / self.base_rms[k]) ** 2 for k in KEYS) / len(KEYS)
        return w

    def _plants(self, reanalysis, chosen):
        from cemsim.plant import damped_plant

        data = reanalysis.modal_data(chosen)
        common = dict(undamped_modes=self.modes, inherent=True, modal_data=data, source="placement trial")
        plant = damped_plant(self.structure, None, **common)
        design = None
        if self.resynthesize:
            design = damped_plant(self.structure, None, keep_modes=list(self.spec.keep_modes), modal_outputs=True,
                                  dynamics=False, **common)
        return plant, design

    def __call__(self, reanalysis, chosen):
        from cemsim.openloop import KEYS, _los_rms

        plant, design = self._plants(reanalysis, chosen)
        if self.controller is None:
            rms = _los_rms(plant, self.intensity, 4)
            stable = True
        else:
            from cemsim.control import design_h2
            from cemsim.control.evaluate import closed_loop_rms

            ctrl = self.controller
            if self.resynthesize:
                try:
                    ctrl = design_h2(self.spec, design_plant=design)
                except CemsimError:
                    return {"los": math.inf, "stable": False, "rms_arcsec": {}}
            plant = plant.with_options(sample_rate_hz=ctrl.sample_rate_hz)
            cl = closed_loop_rms(ctrl, plant, self.intensity, self.base_rms)
            rms, stable = cl["rms_arcsec"], cl["stable"]
        los = float(np.mean([rms[k] / self.base_rms[k] for k in KEYS])) if stable else math.inf
        return {"los": los, "stable": stable, "rms_arcsec": rms}

    @staticmethod
    def better(a, b):
        return a["los"] < b["los"] - 1e-12

    def met(self, e):
        return False

    def scores(self, reanalysis, chosen, options):
        sol = reanalysis.solve(chosen, keep_vectors=True)
        zeta = 0.003 + sol["added"]  # ~ Table 2.1's identified inherent damping
        score = np.zeros(len(options))
        for r in np.flatnonzero(self.weights > 1e-4 * self.weights.max()):
            if not math.isfinite(sol["freq_hz"][r]):
                continue
            gain = reanalysis.gains(sol, r, options)
            score += self.weights[r] * gain / (zeta[r] + gain)  # variance ~ 1 / zeta
        return score


@dataclass(frozen=True)
class PlacementResult:
    """The found layout and its checks (see :func:`optimize_placement`); ``as_dict()`` is JSON-ready."""

    layout: object  # DamperLayout
    objective: str
    requirements_met: bool | None
    modes: list  # per target mode: report_mode, required_pct, added_damping_pct (full MSE), exact, reanalysis
    reference: dict  # the same for phase2_60
    los: dict | None
    history: list
    budget: dict
    evaluations: int
    backend: str
    message: str

    def as_dict(self):
        from cemsim.jsonable import jsonable

        out = {k: v for k, v in self.__dict__.items() if k != "layout"}
        out["dampers"] = len(self.layout.members)
        out["layout"] = {"name": self.layout.name, "path": self.layout.path or None,
                         "members": [list(m) for m in self.layout.members],
                         "by_type": self.layout.count_by_type()}
        return jsonable(out)

    def table(self):
        """The found layout beside phase2_60, per target mode: required, reanalysis, banded MSE and exact damping."""
        ref = {m["report_mode"]: m for m in self.reference.get("modes", [])}
        n, n_ref = len(self.layout.members), self.reference.get("dampers", 0)
        head_opt, head_ref = f"optimized ({n} dampers)", f"phase2_60 ({n_ref})"
        lines = [f"{'':<12}{'':>9}   {head_opt:^29}   {head_ref:^19}",
                 f"{'report mode':<12}{'req. %':>9}   {'reanal. %':>9} {'MSE %':>9} {'exact %':>9}   "
                 f"{'MSE %':>9} {'exact %':>9}"]
        for m in self.modes:
            r = ref.get(m["report_mode"], {})
            lines.append(f"{m['report_mode']:<12}{_f(m.get('required_pct')):>9}   "
                         f"{_f(m.get('reanalysis_total_pct')):>9} "
                         f"{_f(m.get('total_damping_pct')):>9} {_f(m.get('exact_total_pct')):>9}   "
                         f"{_f(r.get('total_damping_pct')):>9} {_f(r.get('exact_total_pct')):>9}")
        lines.append(f"(total damping = {INHERENT_PCT:g} % inherent + added; the requirements are Table 4.16's, "
                     "P2090992 numbering, matched by Table 2.1's names)")
        if self.los is not None:
            lines.append(f"average RMS LOS / undamped: optimized {self.los['optimized']:.3f}, phase2_60 "
                         f"{self.los['phase2_60']:.3f} ({self.los['what']})")
        by = self.layout.count_by_type()
        lines.append("dampers by type: " + ", ".join(f"{t} {by.get(t, 0)} of {b}" for t, b in self.budget.items()))
        lines.append(self.message)
        return "\n".join(lines)


def _f(x):
    return "-" if x is None or not math.isfinite(x) else f"{x:.2f}"


def _report_modes(modes):
    from cemsim.plant.build import identified_overrides

    return {int(o["report_mode"]): int(o["mode"]) - 1 for o in identified_overrides(modes) if o["matched_by_name"]}


def _full_check(structure, modes, layout, bands, properties, report_modes, exact=True):
    """Banded MSE and the exact check of a layout, per report mode (tracked to the undamped modes by MAC)."""
    from cemsim.damping.complex_modes import exact_damping
    from cemsim.damping.mse import banded_mse
    from cemsim.plant.build import track_modes

    result = banded_mse(structure, layout, bands, properties)
    shapes = np.column_stack([result.mode_shape(r) for r in result.rows])
    tracked, mac_value = track_modes(structure, shapes, modes, return_mac=True)
    row_of = {int(u): j for j, u in enumerate(tracked) if u >= 0}
    want = {rep: row_of.get(u) for rep, u in report_modes.items()}
    rows = sorted({j for j in want.values() if j is not None})
    ex = exact_damping(structure, result, properties, indices=[j + 1 for j in rows]) if exact and rows else None
    exact_of = {j: (float(ex.damping_pct[k]), bool(ex.resolved[k])) for k, j in enumerate(rows)} if ex else {}
    out = {}
    for rep, j in want.items():
        if j is None:
            out[rep] = {}
            continue
        added = float(result.rows[j]["added_damping_pct"])
        e = exact_of.get(j)
        out[rep] = {"freq_hz": float(result.rows[j]["freq_hz"]), "added_damping_pct": added,
                    "total_damping_pct": INHERENT_PCT + added, "tracking_mac": float(mac_value[j]),
                    "exact_damping_pct": None if e is None else e[0],
                    "exact_total_pct": None if e is None else INHERENT_PCT + e[0],
                    "exact_resolved": None if e is None else e[1]}
    return out


def _budget(type_budget, types_available):
    budget = dict(_phase2_budget())
    if type_budget:
        for t, n in type_budget.items():
            if t not in types_available:
                raise CemsimError(f"--type-budget: no damper type {t!r} (types: {', '.join(types_available)})")
            if not (isinstance(n, int) and n >= 0):
                raise CemsimError(f"--type-budget: {t} needs a whole number >= 0, got {n!r}")
            budget[t] = n
    return {t: int(budget.get(t, 0)) for t in types_available}


def optimize_placement(structure=None, *, objective="required-damping", modes=None, required=None, budget=None,
                       type_budget=None, properties="measured", temperature_F=None, controller=None,
                       resynthesize=False, client=None, progress=True, name="optimized", exact=True,
                       max_rounds=6, top=TOP):
    """Choose damper locations (greedy by MSE, then swaps; cheap reanalysis; full and exact checks at the end).

    Parameters
    ----------
    structure : StructuralModel, optional
        Default: cem_phase2.
    objective : {"required-damping", "los"}
    modes : cemsim.modal.Modes, optional
        The undamped modes (solved when not given).
    required : dict, optional
        Report mode (Table 2.1 number) -> required total damping (%); default :data:`TABLE_4_16_REQUIRED`.
    budget : int, optional
        ``required-damping``: the most dampers (default 60, phase2_60's count); ``los``: the count (default 60).
    type_budget : dict, optional
        Damper type -> most units (default: phase2_60's units per type).
    properties : {"measured", "predicted", "design"}
        Damper properties (Tables 4.12, 4.10 or the design equations at ``temperature_F``).
    controller : str, optional
        ``los`` only: an H2 controller (name or path) closed on each damped plant; ``resynthesize`` re-designs it on
        each (its design model from the layout's modes), else it is designed once on its own plant.
    client : dask.distributed.Client, optional
        Reanalyse each step's trial layouts on this cluster.

    Returns
    -------
    PlacementResult
    """
    from cemsim.control.evaluate import single_thread_blas

    with single_thread_blas():  # small dense problems: one BLAS thread
        return _optimize(structure, objective, modes, required, budget, type_budget, properties, temperature_F,
                         controller, resynthesize, client, progress, name, exact, max_rounds, top)


def _optimize(structure, objective, modes, required, budget, type_budget, properties, temperature_F, controller,
              resynthesize, client, progress, name, exact, max_rounds, top):
    from cemsim.damping.data import DamperLayout, load_bands, load_layout
    from cemsim.damping.study import _properties
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    if objective not in ("required-damping", "los"):
        raise CemsimError(f"objective must be 'required-damping' or 'los', not {objective!r}")
    if controller is not None and objective != "los":
        raise CemsimError("--controller sets the closed-loop LOS objective: give it with --objective los")
    if resynthesize and controller is None:
        raise CemsimError("--resynthesize re-designs a controller on each damped plant: give --controller")
    spec = ctrl = None
    if controller is not None:
        from cemsim.control import controller_kind, load_h2_spec

        if controller_kind(controller) != "h2":
            raise CemsimError(f"{controller}: the placement objective closes an H2 controller (an LVF law is not "
                              "designed on the plant)")
        spec = load_h2_spec(controller)
    structure = build_structure(cross_check=False) if structure is None else structure
    modes = solve_modes(structure) if modes is None else modes
    bands = load_bands()
    props = _properties(properties, bands, temperature_F)
    report_modes = _report_modes(modes)
    required = dict(TABLE_4_16_REQUIRED if required is None else required)
    missing = [m for m in required if m not in report_modes]
    if objective == "required-damping" and missing:
        raise CemsimError(f"report mode(s) {', '.join(map(str, missing))} are not matched by name on model "
                          f"{structure.name!r} (Table 2.1 names the modes 1-11 and 20-23)")
    cands = candidate_members(structure)
    types_available = sorted({t for _, ts in cands for t in ts})
    tb = _budget(type_budget, types_available)
    total_budget = 60 if budget is None else int(budget)
    if total_budget < 1:
        raise CemsimError(f"--budget must be at least 1, got {budget}")
    reanalysis = Reanalysis(structure, modes, bands, props, [k for k, _ in cands])
    options_all = [(j, t) for j, (_, ts) in enumerate(cands) for t in ts]
    ids = [structure.definition.members[k].id for k, _ in cands]
    targets = [report_modes[m] for m in required if m in report_modes]

    from cemsim.openloop import open_loop_rms

    ol = open_loop_rms(structure, modes=modes) if objective == "los" else None
    if objective == "required-damping":
        obj = _RequiredDamping(targets, [required[m] for m in required if m in report_modes], reanalysis)
    else:
        if controller is not None:
            from cemsim.control import design_h2
            from cemsim.control.evaluate import closed_loop_rms, evaluation_plant

            ctrl = design_h2(spec, modes)
            base_plant = evaluation_plant(modes, "undamped", None, spec.sample_rate_hz)
            base = closed_loop_rms(ctrl, base_plant, ol["disturbance_intensity"], ol["rms_arcsec"])
            if not base["stable"]:
                raise CemsimError(f"{controller}: the loop is unstable on the undamped plant")
        obj = _Los(structure, modes, ol["disturbance_intensity"], ol["rms_arcsec"], ctrl, spec, resynthesize)
    counter = {"n": 0}
    backend = "serial" if client is None else str(client.scheduler.address)
    shared = client.scatter([reanalysis, obj], broadcast=True) if client is not None else None

    def evaluate(layouts):
        counter["n"] += len(layouts)
        if client is None or len(layouts) < 4:
            return [obj(reanalysis, c) for c in layouts]
        n = len(layouts)
        return client.gather(client.map(_evaluate_trial, [shared[0]] * n, [shared[1]] * n, layouts, pure=False))

    def free_options(chosen):
        used = {j for j, _ in chosen}
        count = {}
        for _, t in chosen:
            count[t] = count.get(t, 0) + 1
        return [o for o in options_all if o[0] not in used and count.get(o[1], 0) < tb[o[1]]]

    def best_options(chosen, k=top):
        opts = free_options(chosen)
        if not opts:
            return []
        s = obj.scores(reanalysis, chosen, opts)
        order = np.argsort(-s)[:k]
        return [opts[i] for i in order if s[i] > 0]

    from cemsim.progress import progress_bar

    bar = progress_bar(None, "placement", "layout", progress)  # a greedy search: no total known in advance
    history = []
    chosen = []
    current = evaluate([chosen])[0]
    count_goal = total_budget
    for _attempt in range(ATTEMPTS):  # the search, then again with raised goals where a full or exact check falls short
        while len(chosen) < count_goal and not obj.met(current):
            opts = best_options(chosen)
            if not opts:
                break
            trials = [chosen + [o] for o in opts]
            results = evaluate(trials)
            bar.update(len(trials))
            i = 0
            for k in range(1, len(results)):
                if obj.better(results[k], results[i]):
                    i = k
            if not obj.better(results[i], current):
                break
            chosen, current = trials[i], results[i]
            history.append({"step": "add", "member": ids[opts[i][0]], "type": opts[i][1], "dampers": len(chosen),
                            **_brief(current)})
        for _round in range(max_rounds if objective == "required-damping" else 1):
            changed = False
            if obj.met(current):  # remove what the requirements can spare
                while len(chosen) > 1:
                    trials = [chosen[:k] + chosen[k + 1:] for k in range(len(chosen))]
                    results = evaluate(trials)
                    bar.update(len(trials))
                    ok = [k for k, r in enumerate(results) if obj.met(r)]
                    if not ok:
                        break
                    k = max(ok, key=lambda k: results[k]["margin"])
                    history.append({"step": "remove", "member": ids[chosen[k][0]], "type": chosen[k][1],
                                    "dampers": len(chosen) - 1, **_brief(results[k])})
                    chosen, current, changed = trials[k], results[k], True
            # swaps: each damper for the best-scored free candidates
            for k in range(len(chosen)):
                if k >= len(chosen):
                    break
                rest = chosen[:k] + chosen[k + 1:]
                opts = [o for o in best_options(rest, top // 2) if o != chosen[k]]
                if not opts:
                    continue
                trials = [rest + [o] for o in opts]
                results = evaluate(trials)
                bar.update(len(trials))
                i = 0
                for q in range(1, len(results)):
                    if obj.better(results[q], results[i]):
                        i = q
                if obj.better(results[i], current) and (objective == "los" or
                                                        results[i]["margin"] > current.get("margin", 0) + 1e-4
                                                        or results[i]["deficit"] < current["deficit"] - 1e-9):
                    history.append({"step": "swap", "member": ids[chosen[k][0]], "for": ids[opts[i][0]],
                                    "type": opts[i][1], "dampers": len(chosen), **_brief(results[i])})
                    chosen, current, changed = trials[i], results[i], True
            if not changed:
                break
        layout = DamperLayout(name, f"{len(chosen)} dampers placed by cemsim optimize ({objective})",
                              f"cemsim optimize: greedy by modal strain energy and swaps on {structure.name}, "
                              f"{props.name} damper properties", "",
                              tuple(sorted((ids[j], t) for j, t in chosen)), ())
        if objective != "required-damping":
            break
        full = _full_check(structure, modes, layout, bands, props,
                           {m: report_modes[m] for m in required if m in report_modes}, exact=exact) if chosen else {}
        short = []
        for k, m in enumerate(m for m in required if m in report_modes):
            f = full.get(m, {})
            checks = [f.get("total_damping_pct")] + ([f.get("exact_total_pct")] if exact else [])
            worst = min((v for v in checks if v is not None), default=0.0)
            if worst < required[m] - 1e-9:
                short.append(m)
                ratio = required[m] / max(worst, 1e-6)
                obj.goal[k] = obj.goal[k] * min(max(1.01 * ratio, 1.02), 1.5)
        if not short or not chosen:
            break
        current = evaluate([chosen])[0]
        count_goal = total_budget
    bar.close()
    reanal = obj(reanalysis, chosen) if objective == "required-damping" else None
    reference_layout = load_layout("phase2_60")
    mode_list = [m for m in required if m in report_modes] or sorted(report_modes)
    ref_check = _full_check(structure, modes, reference_layout, bands, props,
                            {m: report_modes[m] for m in mode_list}, exact=exact)
    opt_check = (full if objective == "required-damping" else
                 _full_check(structure, modes, layout, bands, props, {m: report_modes[m] for m in mode_list},
                             exact=exact)) if chosen else {}
    rows = []
    for k, m in enumerate(mode_list):
        row = {"report_mode": m, "required_pct": required.get(m), **opt_check.get(m, {})}
        if reanal is not None and m in report_modes:
            row["reanalysis_total_pct"] = reanal["total_pct"][k]
        rows.append(row)
    reference = {"layout": "phase2_60", "dampers": len(reference_layout.members),
                 "by_type": reference_layout.count_by_type(),
                 "modes": [{"report_mode": m, "required_pct": required.get(m), **ref_check.get(m, {})}
                           for m in mode_list]}
    met = None
    los = None
    if objective == "required-damping":
        met = bool(chosen) and all((r.get("total_damping_pct") or 0.0) >= r["required_pct"] - 1e-9 for r in rows)
        exact_met = (bool(chosen) and all((r.get("exact_total_pct") or 0.0) >= r["required_pct"] - 1e-9
                                          for r in rows)) if exact else None
        ref_met = all(r.get("total_damping_pct", 0) >= r["required_pct"] for r in reference["modes"])
        reference["requirements_met"] = ref_met
        if met and (exact_met or not exact):
            message = (f"requirements met with {len(chosen)} dampers (phase2_60: {len(reference_layout.members)}), "
                       f"by the banded MSE" + (" and confirmed by the exact complex-mode check" if exact else ""))
        else:
            lacking = [f"mode {r['report_mode']} {_f(r.get('total_damping_pct'))} % (exact "
                       f"{_f(r.get('exact_total_pct'))} %) < {r['required_pct']} %" for r in rows
                       if (r.get("total_damping_pct") or 0) < r["required_pct"] or
                       (exact and (r.get("exact_total_pct") or 0) < r["required_pct"])]
            message = (f"requirements NOT met with {len(chosen)} dampers (budget {total_budget}, per type "
                       + ", ".join(f"{t} {n}" for t, n in tb.items()) + "): " + "; ".join(lacking))
        met = bool(met and (exact_met or not exact))
    else:
        ref_chosen = [(reanalysis.position[k], t) for k, t in _positions(structure, reference_layout)
                      if k in reanalysis.position]
        what = (f"closed loop, {spec.name}" + (" re-synthesized on each damped plant" if resynthesize else "")
                if controller else "open loop")
        los = {"optimized": current["los"], "phase2_60": obj(reanalysis, ref_chosen)["los"], "what": what,
               "rms_arcsec": current["rms_arcsec"], "undamped_rms_arcsec": ol["rms_arcsec"]}
        message = (f"{len(chosen)} dampers: average RMS LOS {los['optimized']:.3f} of the undamped plant's "
                   f"(phase2_60: {los['phase2_60']:.3f}), {what}")
    return PlacementResult(layout, objective, met, rows, reference, los, history, tb, counter["n"], backend, message)


def _positions(structure, layout):
    position = {m.id: k for k, m in enumerate(structure.definition.members)}
    return [(position[i], t) for i, t in layout.members]


def _brief(e):
    return {k: v for k, v in e.items() if k in ("deficit", "margin", "los")}
