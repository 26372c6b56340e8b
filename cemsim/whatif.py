"""Damper what-if studies: how the passive treatment's damping and the open-loop LOS change with the damper
properties and the layout (beyond the report, which analysed one layout at a few temperatures, §4.3.5-4.5).

A study is a list of :class:`Case` (a damper layout and a damper property source); :func:`sweep` evaluates each
case by the banded MSE method (:func:`cemsim.damping.mse.banded_mse`, the method of ``cemsim mse``) and the
open-loop covariance analysis (:func:`cemsim.openloop.open_loop_rms`'s route), serially with a progress bar or on
a dask.distributed cluster (``client``). Per case:

- the added damping (%) of the report's dominant modes 7-11 and 20-23, each damped mode tracked to an undamped
  one by MAC and named by its Table 2.1 match;
- the open-loop RMS LOS (arc-sec) of the damped plant for the 1-10 Hz thruster disturbance of the calibrated
  intensity, and its reduction from the undamped plant (Table 2.1 identified values). The damped plant is on the
  same basis: Table 2.1's identified (inherent) damping plus the MSE added damping, at the identified-corrected
  frequencies (:func:`cemsim.plant.inherent_damped_overrides`; 0.1 % + MSE on the modes Table 2.1 does not list).

Built-in studies: :func:`temperature_cases` (design-equation properties from 70 to 79.5 deg F, the range of the
DYAD 606 law), :func:`loss_factor_cases` (the measured loss factors scaled), :func:`group_cases` (each damper
group of a layout left out in turn: what each group buys).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["Case", "ScaledProperties", "WhatIfResult", "group_cases", "loss_factor_cases", "run_case", "sweep",
           "temperature_cases"]

DOMINANT = (7, 8, 9, 10, 11, 20, 21, 22, 23)


#: Largest factor on a loss factor or a stiffness (the measured loss factors are 0.19-0.44: x100 is far beyond any
#: viscoelastic material).
MAX_SCALE = 100.0


class ScaledProperties:
    """A damper property source with the loss factor and the stiffness of another one scaled (what-if).

    Parameters
    ----------
    base : property source
        E.g. :class:`~cemsim.damping.mse.BandProperties` (Table 4.12) or ``DesignProperties``.
    loss, stiffness : float
        Factors on the loss factor eta and the storage stiffness k (1).
    """

    def __init__(self, base, loss=1.0, stiffness=1.0):
        for name, v in (("loss", loss), ("stiffness", stiffness)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= MAX_SCALE):
                raise CemsimError(f"{name} factor must be a positive number at most {MAX_SCALE:g}, got {v!r}")
        self.base, self.loss, self.stiffness = base, float(loss), float(stiffness)
        self.name = f"{base.name}, eta x{self.loss:g}, k x{self.stiffness:g}"

    def at_band(self, damper_type, band):
        k, eta = self.base.at_band(damper_type, band)
        return k * self.stiffness, eta * self.loss

    def at_frequency(self, damper_type, f_hz):
        k, eta = self.base.at_frequency(damper_type, f_hz)
        return k * self.stiffness, eta * self.loss


@dataclass(frozen=True)
class Case:
    """One what-if case: a ``label``, a :class:`~cemsim.damping.data.DamperLayout` and a property source."""

    label: str
    layout: object
    properties: object


def _layout(layout):
    from cemsim.damping.data import DamperLayout, load_layout

    return layout if isinstance(layout, DamperLayout) else load_layout(layout)


def _band_properties(name):
    from cemsim.damping.data import load_bands
    from cemsim.damping.mse import BandProperties

    return BandProperties(load_bands(), name)


def temperature_cases(temperatures_F=(70.0, 72.5, 75.0, 77.5, 79.5), layout="phase2_60"):
    """Design-equation damper properties (eqs. 4.20-4.44, DYAD 606) at each VEM temperature (deg F)."""
    from cemsim.damping.mse import DesignProperties

    lay = _layout(layout)
    return [Case(f"{t:g} F", lay, DesignProperties(float(t))) for t in temperatures_F]


def loss_factor_cases(factors=(0.5, 1.0, 1.5, 2.0), layout="phase2_60", properties="measured"):
    """The band-table loss factors (Table 4.12 ``measured`` or 4.10 ``predicted``) scaled by each factor."""
    lay, base = _layout(layout), _band_properties(properties)
    return [Case(f"eta x{f:g}", lay, ScaledProperties(base, loss=float(f))) for f in factors]


def group_cases(layout="phase2_60", properties="measured"):
    """The whole layout, then the layout without each of its damper groups in turn (file order)."""
    lay, props = _layout(layout), _band_properties(properties)
    cases = [Case(f"all {len(lay.members)} dampers", lay, props)]
    for i, (note, ids) in enumerate(lay.groups):
        cases.append(Case(f"without {note} ({len(ids)})", lay.without_group(i), props))
    return cases


def _named_modes(modes):
    """Undamped 0-based mode index -> Table 2.1 report mode number."""
    from cemsim.plant.build import identified_overrides

    return {int(o["mode"]) - 1: int(o["report_mode"]) for o in identified_overrides(modes)}


def run_case(structure, modes, case, intensity, filter_order=4):
    """Evaluate one case (banded MSE + open-loop covariance); a JSON-ready dict."""
    from cemsim.openloop import _los_rms
    from cemsim.plant.build import DEFAULT_DAMPING, damped_modal_data, damped_plant, track_modes

    freq, zeta, phi = damped_modal_data(structure, case.layout, case.properties)
    tracked, tracking_mac = track_modes(structure, phi, modes, return_mac=True)
    named = _named_modes(modes)
    mse_added = zeta - DEFAULT_DAMPING  # damped_modal_data: zeta = 0.1 % + MSE
    added = {str(named[int(i)]): 100.0 * float(mse_added[j]) for j, i in enumerate(tracked)
             if named.get(int(i)) in DOMINANT}
    # on the undamped reference's basis (Table 2.1 identified, open_loop_rms): inherent + added damping
    plant = damped_plant(structure, case.layout, properties=case.properties, undamped_modes=modes, inherent=True,
                         modal_data=(freq, zeta, phi), tracked=(tracked, tracking_mac), source=f"what-if {case.label}")
    rms = _los_rms(plant, intensity, filter_order)
    return {"label": case.label, "layout": case.layout.name, "dampers": len(case.layout.members),
            "properties": case.properties.name, "added_damping_pct": added, "rms_arcsec": rms}


@dataclass(frozen=True)
class WhatIfResult:
    """A study's results: ``cases`` (list of :func:`run_case` dicts, each with ``reduction`` from the undamped
    plant), ``undamped_rms_arcsec``, ``intensity``, ``backend`` ("serial" or the dask scheduler address)."""

    cases: list
    undamped_rms_arcsec: dict
    intensity: float
    backend: str

    def as_dict(self):
        from cemsim.jsonable import jsonable

        return jsonable(self.__dict__)

    def table(self):
        """A text table: per case the added damping of modes 7-11, 20-23 and the average x / y LOS reduction."""
        w = max([len("case")] + [len(c["label"]) for c in self.cases])  # whole labels: they differ at their ends
        modes = " ".join(f"{m:>5}" for m in DOMINANT)
        head = f"{'case':<{w}} {'dampers':>7} {modes} {'x red.':>7} {'y red.':>7}"
        lines = [head, " " * (w + 9) + "added damping of report mode (%)" + " " * 14 + "open-loop LOS"]
        for c in self.cases:
            z = " ".join(f"{c['added_damping_pct'].get(str(m), float('nan')):5.2f}" for m in DOMINANT)
            lines.append(f"{c['label']:<{w}} {c['dampers']:>7} {z} {100 * c['reduction']['average_x']:6.1f}% "
                         f"{100 * c['reduction']['average_y']:6.1f}%")
        return "\n".join(lines)


def sweep(structure, cases, *, modes=None, intensity=None, client=None, progress=True, baseline=None):
    """Evaluate what-if cases.

    Parameters
    ----------
    structure : StructuralModel
    cases : list of Case
    modes : cemsim.modal.Modes, optional
        Undamped modes of ``structure`` (solved when not given).
    intensity : float, optional
        Disturbance intensity (V^2 s); default calibrated by :func:`cemsim.openloop.open_loop_rms`.
    client : dask.distributed.Client, optional
        Evaluate the cases on this cluster (the structure and modes are scattered once); serial without.
    progress : bool
        A tqdm bar on stderr with the number of cases as total (serial or on the cluster).
    baseline : dict, optional
        :func:`cemsim.openloop.open_loop_rms` of the undamped plant (``modes``, ``intensity``) when the caller has
        it (computed otherwise: the reductions are from it).

    Returns
    -------
    WhatIfResult
    """
    from cemsim.modal import solve_modes
    from cemsim.openloop import KEYS, open_loop_rms
    from cemsim.parallel import evaluate_cases

    if not cases:
        raise CemsimError("a what-if study needs at least one case")
    modes = solve_modes(structure) if modes is None else modes
    ol = open_loop_rms(structure, modes=modes, intensity=intensity) if baseline is None else baseline
    intensity = ol["disturbance_intensity"]
    results, backend = evaluate_cases(run_case, cases, shared=(structure, modes), extra=(intensity,), client=client,
                                      progress=progress, desc="what-if")
    base = ol["rms_arcsec"]
    for r in results:
        red = {k: 1.0 - r["rms_arcsec"][k] / base[k] for k in KEYS}
        red["average_x"] = float(np.mean([red[k] for k in KEYS if k.endswith("x")]))
        red["average_y"] = float(np.mean([red[k] for k in KEYS if k.endswith("y")]))
        r["reduction"] = red
    return WhatIfResult(list(results), base, float(intensity), backend)
