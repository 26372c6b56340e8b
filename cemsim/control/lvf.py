"""Local velocity feedback (LVF) low-authority control (report §3.4.2, §3.4.4, eqs. 3.50-3.53, Table 3.4).

Each of the eight thruster/accelerometer pairs is closed by its own loop (eq. 3.50)

    u_i = -k_i v_i                                              k_i in V/(in/s), Table 3.4

on the pseudo-velocity v_i (in/s) of accelerometer i (a_i in in/s^2), one of

    first order  (eq. 3.51 = eq. 3.27):   v_i(s) = a_i(s) / (s + omega_I)
    second order (eq. 3.53):              v_i(s) = s a_i(s) / (s^2 + 2 zeta_I omega_I s + omega_I^2)

The report prints the eq. 3.53 denominator as ``s^2 + 2 zeta_I omega_I + omega_I^2``, without the ``s`` of the
middle term (as eqs. 3.32/3.33/4.48). Read literally that is ``s^2 + c`` with a constant c: an undamped
oscillator at sqrt(c) rad/s (0.55 rad/s for 0.03 Hz), which neither integrates nor washes out, and would
not be a "pseudo-integrator with a low-frequency washout" (§3.4.2). The evident second-order washout
integrator ``s^2 + 2 zeta_I omega_I s + omega_I^2`` is implemented. omega_I is given in Hz (as every
frequency of the report, cf. eq. 3.52 "with frequencies in Hertz") and converted to rad/s.

Which pseudo-integrator goes with which gains (§3.4.4): the Table 3.4 gains were designed by SANDY with the
second-order filter, zeta_I = 0.707, omega_I = 0.03 Hz; the flown HAC/LAC controllers later used the first-order
filter with omega_I = 0.6 Hz (HAC/LAC 1.1) and 0.8 Hz (HAC/LAC 1.2) without redesigning the gains (footnote 7).
The shipped specs ``lvf_1_1`` / ``lvf_1_2`` hold the design configuration (second order, 0.03 Hz) and the flown
first-order washout as ``flown_break_hz``; :meth:`LvfSpec.flown` returns the flown variant.

Units and sign follow :class:`cemsim.control.Controller` and :func:`cemsim.control.evaluate.evaluate_controller`:
controller inputs ``accel_1..8`` in in/s^2, outputs ``thruster_1..8`` in V, ``statespace`` is C with u = -C y,
so C(s) = diag(k_i F(s)) with F the pseudo-integrator. The controller is discretized by Tustin at 350 Hz.

Examples
--------
>>> spec = load_lvf_spec("lvf-1.1")
>>> spec.order, spec.break_hz, spec.gains[0]
(2, 0.03, 0.18661)
>>> lvf_controller(spec).n_states
16
>>> lvf_controller(spec.flown()).n_states
8
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cemsim.control.h2 import SAMPLE_RATE_HZ, Controller, discretize
from cemsim.control.specfile import (
    controller_path,
    number,
    pseudo_integrator_entry,
    read_controller,
    sample_rate,
    unknown_keys,
)
from cemsim.errors import CemsimError, ModelFileError, naming
from cemsim.io.checks import text

__all__ = ["LvfSpec", "REPORT_LVF", "load_lvf_spec", "lvf_controller", "pseudo_integrator"]

N_LOOPS = 8

#: The report's statements about the LVF controllers alone (§3.4.4 "Multivariable Gain and Phase Margins").
#: The minimum margins were found at the rigid-body roll mode; the analysis predicted both loops stable, the
#: test showed a low-frequency rigid-body instability with LVF 1.2. Table 3.7 (HAC/LAC 1.2) is the only
#: closed-loop damping table with an LVF inner loop; above the 4 Hz HAC bandwidth the LVF gives "a factor of
#: 2 to 3" over the open-loop damping (§3.4.4, measured with HAC/LAC).
REPORT_LVF = {
    "lvf-1.1": {"source": "report §3.4.4, Fig. 3.24", "margins_gain_db": [-4.52, 9.96], "margins_phase_deg": 39.88,
                "margin_freq_hz": 0.34, "predicted_stable": True, "measured_stable": True},
    "lvf-1.2": {"source": "report §3.4.4, Fig. 3.25", "margins_gain_db": [-2.87, 4.31], "margins_phase_deg": 22.56,
                "margin_freq_hz": 0.29, "predicted_stable": True, "measured_stable": False},
}
#: Table 3.7: report mode -> (open-loop damping %, HAC/LAC 1.2 closed-loop damping %).
TABLE_3_7_HACLAC_1_2 = {"7": (0.3, 12.3), "8": (0.2, 5.6), "9": (0.3, 5.8), "10": (0.3, 0.8), "11": (0.3, 0.8),
                        "20": (0.4, 1.3), "21": (0.3, 0.7), "22": (0.2, 0.5), "23": (0.2, 0.4)}


@dataclass(frozen=True)
class LvfSpec:
    """An LVF LAC specification (``models/controllers/lvf_*.toml``).

    Attributes
    ----------
    name, description, source : str
    gains : tuple of float
        k_i of eq. 3.50 per thruster/accelerometer pair 1..8 (V/(in/s)).
    gains_source : str
        Provenance of the gains ("report Table 3.4").
    order : int
        Pseudo-integrator order: 1 (eq. 3.51) or 2 (eq. 3.53).
    break_hz : float
        Washout (break) frequency omega_I (Hz).
    zeta : float
        zeta_I of eq. 3.53 (1; unused for order 1).
    flown_break_hz : float or None
        First-order washout of the flown HAC/LAC controller (Hz), or None.
    sample_rate_hz : float
    discretization : str
    file : str
    """

    name: str
    description: str
    source: str
    gains: tuple
    gains_source: str
    order: int
    break_hz: float
    zeta: float = 0.707
    flown_break_hz: float | None = None
    sample_rate_hz: float = SAMPLE_RATE_HZ
    discretization: str = "tustin"
    file: str = ""

    def with_pseudo_integrator(self, order, break_hz, zeta=None):
        """A copy with another pseudo-integrator (order 1 or 2, break frequency in Hz)."""
        if order not in (1, 2):
            raise ValueError(f"pseudo-integrator order must be 1 or 2, got {order!r}")
        if not break_hz > 0:
            raise ValueError(f"break frequency must be > 0 Hz, got {break_hz!r}")
        return dataclasses.replace(self, order=int(order), break_hz=float(break_hz),
                                   zeta=self.zeta if zeta is None else float(zeta))

    def flown(self):
        """The flown variant: first-order pseudo-integrator (eq. 3.51) at ``flown_break_hz``, same gains."""
        if self.flown_break_hz is None:
            raise ValueError(f"{self.name}: no flown_break_hz in the specification")
        return self.with_pseudo_integrator(1, self.flown_break_hz)

    def with_gains(self, gains, source="user"):
        """A copy with other gains k_i (V/(in/s))."""
        gains = tuple(float(g) for g in gains)
        if len(gains) != N_LOOPS:
            raise ValueError(f"{N_LOOPS} gains needed, got {len(gains)}")
        return dataclasses.replace(self, gains=gains, gains_source=source)


_TOP_KEYS = {"controller", "gains", "pseudo_integrator", "implementation"}
_CONTROLLER_KEYS = {"name", "description", "source", "kind"}
_GAIN_KEYS = {"values", "units", "source"}
_PI_KEYS = {"order", "break_hz", "zeta", "flown_break_hz", "source"}
_IMPL_KEYS = {"sample_rate_hz", "discretization"}
GAIN_UNITS = "V/(in/s)"


_unknown = unknown_keys
_number = number
_resolve = controller_path
#: Largest LVF gain (V/(in/s)); Table 3.4's are 0-0.82.
MAX_GAIN = 1e6


def load_lvf_spec(name_or_path):
    """Load and check an LVF specification (TOML) by name (``lvf_1_1``, ``lvf-1.1``) or path.

    Parameters
    ----------
    name_or_path : str or Path
        A name in ``models/controllers/`` or a ``.toml`` file.

    Returns
    -------
    LvfSpec

    Raises
    ------
    ModelFileError
        Naming the file and the key: unknown keys, wrong types or units, not eight gains, negative gains,
        pseudo-integrator order other than 1 or 2, non-positive break frequency.
    """
    file, raw = read_controller(name_or_path)
    ctl = raw.get("controller", {})
    if isinstance(ctl, dict) and ctl.get("kind", "lvf") != "lvf":  # (before its keys: an H2 file has others)
        raise ModelFileError(file, "controller.kind", f"must be 'lvf' for an LVF spec, got {ctl.get('kind')!r}")
    _unknown(raw, _TOP_KEYS, file, "")
    _unknown(ctl, _CONTROLLER_KEYS, file, "controller.")
    gt = raw.get("gains")
    if gt is None:
        raise ModelFileError(file, "gains", "missing")
    _unknown(gt, _GAIN_KEYS, file, "gains.")
    units = gt.get("units", GAIN_UNITS)
    if units != GAIN_UNITS:
        raise ModelFileError(file, "gains.units", f"must be {GAIN_UNITS!r} (report Table 3.4), got {units!r}")
    values = gt.get("values")
    if not isinstance(values, list) or len(values) != N_LOOPS:
        raise ModelFileError(file, "gains.values", f"must be a list of {N_LOOPS} gains, got {values!r}")
    gains = tuple(_number(v, file, f"gains.values[{i}]", nonnegative=True, maximum=MAX_GAIN)
                  for i, v in enumerate(values))
    pt = raw.get("pseudo_integrator")
    order, break_hz, zeta = pseudo_integrator_entry(pt, file, _PI_KEYS)
    flown = pt.get("flown_break_hz")
    if flown is not None:
        flown = _number(flown, file, "pseudo_integrator.flown_break_hz", positive=True, maximum=1e3)
    impl = raw.get("implementation", {})
    _unknown(impl, _IMPL_KEYS, file, "implementation.")
    method = impl.get("discretization", "tustin")
    if method not in ("tustin", "zoh"):
        raise ModelFileError(file, "implementation.discretization", f"'tustin' or 'zoh', got {method!r}")
    rate = sample_rate(impl.get("sample_rate_hz", SAMPLE_RATE_HZ), file, "implementation.sample_rate_hz")
    return LvfSpec(name=text(ctl.get("name", Path(file).stem), file, "controller.name", nonempty=True),
                   description=text(ctl.get("description", ""), file, "controller.description"),
                   source=text(ctl.get("source", ""), file, "controller.source"), gains=gains,
                   gains_source=text(gt.get("source", ""), file, "gains.source"),
                   order=int(order), break_hz=break_hz, zeta=zeta, flown_break_hz=flown, sample_rate_hz=rate,
                   discretization=method, file=file)


def pseudo_integrator(order, break_hz, zeta=0.707):
    """State-space (A, B, C) of one pseudo-integrator a -> v (a in in/s^2, v in in/s).

    Parameters
    ----------
    order : int
        1: v = a / (s + omega_I) (eq. 3.51); 2: v = s a / (s^2 + 2 zeta_I omega_I s + omega_I^2) (eq. 3.53 with
        the ``s`` of the middle term restored, see the module docstring).
    break_hz : float
        omega_I / (2 pi) (Hz).
    zeta : float
        zeta_I (1), order 2 only.

    Returns
    -------
    (A, B, C) : ndarray
        No feedthrough (both filters are strictly proper).
    """
    w = 2 * math.pi * float(break_hz)
    if order == 1:
        return np.array([[-w]]), np.array([[1.0]]), np.array([[1.0]])
    if order == 2:  # x1' = x2, x2' = -w^2 x1 - 2 zeta w x2 + a, v = x2 = s X1
        return (np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]]), np.array([[0.0], [1.0]]),
                np.array([[0.0, 1.0]]))
    raise ValueError(f"pseudo-integrator order must be 1 or 2, got {order!r}")


def lvf_controller(spec, *, min_gain=0.0):
    """The LVF LAC controller of a specification (eqs. 3.50-3.53) as a :class:`~cemsim.control.Controller`.

    Parameters
    ----------
    spec : LvfSpec or str
        Specification, or a name/path for :func:`load_lvf_spec`.
    min_gain : float
        Gains below this (V/(in/s)) are raised to it; the report perturbed the zero gain of LVF 1.1 loop 6 to
        1e-5 for the Osborne scaling of its margins (§3.4.4 footnote 8). Default 0 (gains as given).

    Returns
    -------
    Controller
        ``statespace``: inputs ``accel_1..8`` (in/s^2), outputs ``thruster_1..8`` (V), u = -C y with
        C = diag(k_i F(s)); ``order * 8`` states; discretized at ``spec.sample_rate_hz``.
    """
    import control
    import scipy.linalg as sla

    if not isinstance(spec, LvfSpec):
        spec = load_lvf_spec(spec)
    a, b, c = pseudo_integrator(spec.order, spec.break_hz, spec.zeta)
    gains = np.maximum(np.asarray(spec.gains, float), float(min_gain))
    A = sla.block_diag(*[a] * N_LOOPS)
    B = sla.block_diag(*[b] * N_LOOPS)
    C = sla.block_diag(*[k * c for k in gains])  # u_i = -k_i v_i (eq. 3.50)
    D = np.zeros((N_LOOPS, N_LOOPS))
    inputs = [f"accel_{i + 1}" for i in range(N_LOOPS)]
    outputs = [f"thruster_{i + 1}" for i in range(N_LOOPS)]
    per_loop = ("v",) if spec.order == 1 else ("p", "v")  # p: integral of v (order 2)
    states = [f"{s}{i + 1}" for i in range(N_LOOPS) for s in per_loop]
    sys = control.ss(A, B, C, D, inputs=inputs, outputs=outputs, states=states,
                     name=spec.name.replace(".", "_").replace("-", "_"))
    try:
        discrete = discretize(sys, spec.sample_rate_hz, spec.discretization)
    except CemsimError as exc:
        raise naming(exc, spec.file) from None
    return Controller(spec.name, sys, discrete, spec.sample_rate_hz, spec.discretization, role="lac")
