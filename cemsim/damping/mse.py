"""Modal strain energy (MSE) damping predictions, banded as in §4.3.5 of the report.

The frequency range is divided into bands; in each band every damped strut gets its real stiffness at
the band's reference frequency and the band's eigenproblem is solved. Each physical mode is tracked
across the bands by the modal assurance criterion (a one-to-one assignment), and it is kept from the
band that holds its frequency, so that no mode is lost or counted twice at a band edge. The added
damping follows eq. 4.19, applying the loss factors to the *elastic* strain energy of the dampers only:

    zeta_r = 1/2 * sum_k eta_k V_ek / V,   V = elastic + geometric strain energy of mode r

(the geometric strain energy of the cable preload takes no damping). Total damping = inherent + added.

Damper properties come from a :data:`PropertySource` provider: band tables (Table 4.10 predicted,
Table 4.12 measured), the design equations, or constants for what-if studies.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.optimize as so

from cemsim.damping.data import BandTable, DamperLayout
from cemsim.errors import CemsimError
from cemsim.modal import Modes, mac, solve_modes

__all__ = ["BandProperties", "ConstantProperties", "DesignProperties", "PropertySource", "MseResult", "added_damping",
           "banded_mse", "damper_members", "unit_factors"]


def added_damping(eta, elastic_share):
    """Eq. 4.19 for one group of dampers: zeta = eta * (V_e / V) / 2.

    Examples
    --------
    Table 4.4 (Phase 1, 70 °F): eta 0.224 and 23.8 % of the strain energy give 2.7 % added damping.

    >>> round(100 * added_damping(0.224, 0.238), 2)
    2.67
    """
    return 0.5 * np.asarray(eta) * np.asarray(elastic_share)


class PropertySource(Protocol):
    """Where damper stiffness (N/m) and loss factor come from."""

    name: str

    def at_band(self, damper_type: str, band) -> tuple:
        """(k, eta) of a type in an analysis band."""

    def at_frequency(self, damper_type: str, f_hz: float) -> tuple:
        """(k, eta) of a type at a frequency (Hz)."""


class BandProperties:
    """Band-table properties ('predicted' Table 4.10 or 'measured' Table 4.12).

    Between the band reference frequencies (for the exact check at a mode's own frequency), log k and
    eta are interpolated monotonically (PCHIP) in log f, and held constant beyond the first and last
    reference frequency.
    """

    def __init__(self, bands: BandTable, source="measured"):
        if source not in ("predicted", "measured"):
            raise CemsimError(f"damper properties must be 'predicted', 'measured' or 'design', not {source!r}")
        self.bands, self.source, self.name = bands, source, source
        from scipy.interpolate import PchipInterpolator

        self._curves = {}
        log_f = np.log([b.ref_hz for b in bands.bands])
        for t in bands.types:
            k = np.array([bands.properties(source, t, b)[0] for b in bands.bands])
            eta = np.array([bands.properties(source, t, b)[1] for b in bands.bands])
            self._curves[t] = (PchipInterpolator(log_f, np.log(k)), PchipInterpolator(log_f, eta), log_f)

    def at_band(self, damper_type, band):
        return self.bands.properties(self.source, damper_type, band)

    def at_frequency(self, damper_type, f_hz):
        log_k, eta, log_f = self._curves[damper_type]
        x = np.clip(np.log(np.maximum(f_hz, 1e-9)), log_f[0], log_f[-1])
        return float(np.exp(log_k(x))), float(eta(x))


class ConstantProperties:
    """Frequency-independent properties {type: (k N/m, eta)} (what-if studies, closed-form tests)."""

    def __init__(self, values, name="constant"):
        self.values, self.name = dict(values), name

    def at_band(self, damper_type, band):
        return self.values[damper_type]

    def at_frequency(self, damper_type, f_hz):
        return self.values[damper_type]


class DesignProperties:
    """Properties from the damper design equations (eqs. 4.20-4.44) and the VEM law at a temperature:
    at a band, the value at its reference frequency; at any frequency, the value there, within the law's frequency
    range (outside it, at its nearer end: the suspension modes at 0.13-0.3 Hz, whose dampers take little strain
    energy (the roll mode, 0.2 % added damping, the most), take the 0.5-Hz values, as :class:`BandProperties`
    holds its lowest band's)."""

    def __init__(self, temperature_F=70.0, law=None, types=None):
        from cemsim.damping.design import load_damper_types
        from cemsim.damping.vem import load_vem

        self.law = law if law is not None else load_vem()
        self.types = types if types is not None else load_damper_types()
        self.temperature_F = float(temperature_F)
        self.name = f"design at {self.temperature_F:g} F"
        # fail early (and clearly) on a temperature outside the law's range
        self.at_frequency(self.types.names[0], 10.0)

    def at_band(self, damper_type, band):
        return self.at_frequency(damper_type, band.ref_hz)

    def at_frequency(self, damper_type, f_hz):
        from cemsim.damping.design import damper_properties

        lo, hi = self.law.frequency_range_hz
        f_hz = min(max(float(f_hz), lo), hi)
        k, eta = damper_properties(self.types[damper_type], self.law, f_hz, self.temperature_F)
        return float(k), float(eta)


def unit_factors(properties, n_dampers):
    """The per-unit (stiffness, loss factor) factors of a property source, one per damper in the layout's member
    order: its optional attribute ``unit_factors`` (unit-to-unit scatter of a Monte Carlo, :mod:`cemsim.sweep`),
    ones without it."""
    factors = getattr(properties, "unit_factors", None)
    if factors is None:
        return np.ones(n_dampers), np.ones(n_dampers)
    k, eta = (np.asarray(f, float) for f in factors)
    if k.shape != (n_dampers,) or eta.shape != (n_dampers,) or not (np.all(k > 0) and np.all(eta > 0)):
        raise CemsimError(f"{properties.name}: unit_factors must be two arrays of {n_dampers} positive factors "
                          f"(one per damper of the layout), got shapes {k.shape} and {eta.shape}")
    return k, eta


def damper_members(structure, layout: DamperLayout, types=None):
    """Indices (positions in ``definition.members``) and types of the damped members of a layout."""
    layout.check_against(structure.definition, types if types is not None else sorted(set(
        t for _, t in layout.members)))
    position = {m.id: k for k, m in enumerate(structure.definition.members)}
    idx = np.array([position[i] for i, _ in layout.members], int)
    return idx, [t for _, t in layout.members]


@dataclass(frozen=True)
class BandSolution:
    """Modes of one band's eigenproblem (dampers at the band's reference stiffness)."""

    band: object
    modes: Modes
    members: np.ndarray  # member indices of the dampers
    stiffness: np.ndarray  # damper stiffness (N/m), per damper
    eta: np.ndarray  # damper loss factors, per damper


@dataclass(frozen=True)
class MseResult:
    """Banded MSE damping prediction (the analogue of Tables 4.11 and 4.13).

    ``rows`` holds one dict per system mode: ``index`` (1-based), ``band``, ``number`` (within the band),
    ``freq_hz``, ``added_damping_pct``, ``damper_share_pct`` (elastic strain energy in the dampers, % of
    the total), ``band_mode`` (0-based index in the band's solution).
    """

    rows: tuple
    solutions: tuple  # BandSolution per band
    damper_index: np.ndarray
    damper_types: tuple
    properties: str

    @property
    def freq_hz(self):
        return np.array([r["freq_hz"] for r in self.rows])

    @property
    def added_damping_pct(self):
        return np.array([r["added_damping_pct"] for r in self.rows])

    def descriptions(self):
        """Plain-words name of every system mode (from its band's model)."""
        return [self.solution_of(r).modes.describe()[r["band_mode"]] for r in self.rows]

    def table(self):
        """Rows as ``{"index", "freq_hz", "description"}`` (for :func:`cemsim.reference.match_modes`)."""
        return [{"index": r["index"], "freq_hz": r["freq_hz"], "description": d}
                for r, d in zip(self.rows, self.descriptions())]

    def solution_of(self, row):
        return next(s for s in self.solutions if s.band.number == row["band"])

    def mode_shape(self, row):
        """Mode shape (all DOFs) of a system mode, from its band's solution."""
        return self.solution_of(row).modes.phi[:, row["band_mode"]]

    def shares(self, index, by="group"):
        """Percent elastic strain energy of system mode ``index`` (1-based) by group (or "bay" as
        (group, bay) keys), in its band's model."""
        row = self.rows[index - 1]
        sol = self.solution_of(row)
        energy = sol.modes.element_energy()
        if by == "group":
            return {g: float(v[row["band_mode"]]) for g, v in energy.shares("group").items()}
        out = {}
        for g in sorted(set(energy.groups)):
            for bay, v in energy.bay_shares(g).items():
                out[(g, bay)] = float(v[row["band_mode"]])
        return out


def banded_mse(structure, layout: DamperLayout, bands: BandTable, properties: PropertySource, fmax=30.0,
               solver=None):
    """Banded MSE prediction of the added damping of every mode below ``fmax`` (Hz).

    Parameters
    ----------
    structure : StructuralModel
        The undamped structure at static equilibrium.
    layout : DamperLayout
        The damped members and their types.
    bands : BandTable
        Analysis bands (contiguous, no overlaps or gaps: checked when loaded).
    properties : PropertySource
        Damper stiffness and loss factor per type and band.

    Returns
    -------
    MseResult
    """
    idx, types = damper_members(structure, layout, bands.types or None)
    k_unit, eta_unit = unit_factors(properties, len(idx))
    solutions = []
    expected = None
    for band in bands.bands:
        if band.lo_hz >= fmax:
            continue
        k = np.empty(len(idx))
        eta = np.empty(len(idx))
        for d, t in enumerate(types):
            k[d], eta[d] = properties.at_band(t, band)
        k, eta = k * k_unit, eta * eta_unit
        damped = structure.with_member_stiffness(idx, k)
        modes = solve_modes(damped, fmax=fmax * 1.15, solver=solver, expected_modes=expected)
        expected = len(modes)
        solutions.append(BandSolution(band, modes, idx, k, eta))
    if not solutions:
        raise CemsimError(f"no analysis band lies below fmax = {fmax} Hz")
    rows = _assign_modes(solutions, fmax)
    return MseResult(tuple(rows), tuple(solutions), idx, tuple(types), properties.name)


def _damper_energy(solution, idx, columns):
    """Elastic strain energy of each damper (rows) in the given modes (columns) of a band solution."""
    structure = solution.modes.structure
    layout = structure.layout
    n = layout.n_nodes
    phi = solution.modes.phi[:, columns]
    node_phi = phi[: 3 * n].reshape(n, 3, -1)
    i, j = layout.member_nodes[idx, 0], layout.member_nodes[idx, 1]
    d = structure.xyz[j] - structure.xyz[i]
    unit = d / np.linalg.norm(d, axis=1)[:, None]
    delta = np.einsum("mi,mik->mk", unit, node_phi[j] - node_phi[i])
    return 0.5 * layout.member_stiffness[idx, None] * delta ** 2


def _assign_modes(solutions, fmax):
    """Track modes across bands by MAC and keep each from the band that holds its frequency."""
    reference = solutions[0].modes
    keep = reference.freq_hz < fmax * 1.15
    ref_phi = reference.phi[:, keep]
    weight = reference.structure.M
    n_ref = ref_phi.shape[1]
    freqs = np.full((len(solutions), n_ref), np.inf)
    links = np.full((len(solutions), n_ref), -1, int)
    for b, sol in enumerate(solutions):
        m = mac(ref_phi, sol.modes.phi, weight)
        rows, cols = so.linear_sum_assignment(-m)
        links[b, rows] = cols
        freqs[b, rows] = sol.modes.freq_hz[cols]
    chosen = []
    for r in range(n_ref):
        inside = [b for b, sol in enumerate(solutions) if links[b, r] >= 0 and sol.band.lo_hz <= freqs[b, r]
                  < sol.band.hi_hz]
        if inside:
            b = inside[0] if len(inside) == 1 else max(inside, key=lambda b: min(
                freqs[b, r] - solutions[b].band.lo_hz, solutions[b].band.hi_hz - freqs[b, r]))
        else:  # between two bands' frequencies at an edge: the band whose interval is nearest
            b = min(range(len(solutions)), key=lambda b: min(abs(freqs[b, r] - solutions[b].band.lo_hz),
                                                             abs(freqs[b, r] - solutions[b].band.hi_hz)))
        chosen.append((freqs[b, r], b, links[b, r]))
    chosen.sort()
    rows, count = [], {}
    for f, b, j in chosen:
        if f >= fmax:
            continue
        sol = solutions[b]
        energy = _damper_energy(sol, sol.members, [j])[:, 0]
        total = 0.5 * sol.modes.omega2[j]  # phi^T K phi / 2 of a mass-normalized mode: elastic + geometric
        share = energy / total if total > 0 else np.zeros_like(energy)
        zeta = float(np.sum(added_damping(sol.eta, share)))
        count[sol.band.number] = count.get(sol.band.number, 0) + 1
        rows.append({"index": len(rows) + 1, "band": sol.band.number, "number": count[sol.band.number],
                     "freq_hz": float(f), "added_damping_pct": 100.0 * zeta,
                     "damper_share_pct": 100.0 * float(share.sum()), "band_mode": int(j)})
    return rows

