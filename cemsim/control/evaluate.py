"""Requirements report of a controller on the full evaluation plant (report §3.1.2, §3.3.4, Tables 3.2, 3.3, 3.7).

The evaluation plant is the undamped CEM with every mode below 30 Hz, Table 2.1's identified frequencies and
damping, the thruster dynamics (eq. 2.8), the Bessel anti-aliasing filter and the one-sample Padé delay
(§2.2.6), all **continuous (s-domain)**. The loop is closed with the continuous controller
(``Controller.statespace``, u = -C y); every number below comes from that loop. As a cross-check the
sampled loop at the controller's rate (350 Hz for the report's; ZOH plant, Tustin controller
``Controller.discrete``) is closed too, and its stability and gain limit are reported beside
(``discrete_closed_loop_stable``, ``cpot_limit_discrete``). The one-sample delay is a sample at that rate, so a
controller at another rate is evaluated with its own delay in the continuous loop too.

What is computed:

* multivariable margins (eq. 3.4, Osborne-scaled sigma_min(I + L)) at the control inputs (L = C G) and the
  sensor outputs (L = G C) over 0.01-4 Hz (the control bandwidth, Fig. 3.10);
* the small-gain roll-off margin -20 log10 sup sigma_max(L) (eqs. 3.13, 3.21/3.22) over 5-175 Hz (above the
  control bandwidth to the Nyquist frequency of the controller's rate), the smaller of inputs and outputs;
* modal frequency stability (``pfreq``): each of report modes 1-11 moved alone by -15 ... +15 % in 1 % steps;
* RMS LOS (arc-sec) and RMS controller commands (V) for the 1-10 Hz random thruster disturbance added to the
  thruster commands (§3.1.1), by the continuous Lyapunov equation, with the intensity calibrated by
  :func:`cemsim.openloop.open_loop_rms` (OSS #1 x open loop = 167.3 arc-sec, Table 3.1);
* the CPOT gain multiplier: the controller output is scaled by k (all loops at once, as the CPOT parameter of
  the real-time software did) and k is raised from 1 until the closed loop loses stability (a 0.02 scan
  refined by bisection); the report observed limit cycles at 1.7 (A1.4) and 1.9 (V1.1);
* closed-loop damping of the dominant elastic modes (report modes 7-11 and 20-23, Table 3.7), each closed-loop
  pole matched to a structural mode by its eigenvector's modal-coordinate energy.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np

from cemsim.errors import CemsimError
from cemsim.jsonable import jsonable
from cemsim.plant.blocks import SAMPLE_RATE_HZ

__all__ = ["ControllerEvaluation", "REPORT", "close_loop_matrices", "closed_loop_rms", "evaluate_controller",
           "evaluation_plant", "gain_limit", "loop_responses"]

IN = 0.0254
ARCSEC = math.pi / 180.0 / 3600.0
KEYS = ("oss1x", "oss1y", "oss2x", "oss2y", "oss4x", "oss4y")
LOS_OUTPUTS = ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y")
DOMINANT_MODES = (7, 8, 9, 10, 11, 20, 21, 22, 23)

#: The report's numbers per controller: Tables 3.2/3.3 (measured and predicted closed-loop RMS), §3.3.4
#: (margins, roll-off, CPOT, states) and Table 3.7 (identified closed-loop damping, %).
REPORT = {
    "h2-a1.4": {
        "source": "report §3.3.4, Table 3.2, Table 3.7",
        "states": 60,
        "margins": {"input": {"gain_db": [-3.83, 7.03], "phase_deg": 32.22},
                    "output": {"gain_db": [-3.90, 7.25], "phase_deg": 32.88}},
        "rolloff_db": 20.0,
        "cpot_limit": 1.7,
        "measured_open_loop": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
        "measured_closed_loop": dict(zip(KEYS, (60.01, 19.16, 56.68, 16.49, 78.25, 20.68))),
        "predicted_closed_loop": dict(zip(KEYS, (80.76, 19.01, 68.54, 13.86, 82.01, 20.04))),
        "measured_volts": [0.0843, 0.0507, 0.4371, 0.1472, 0.0673, 0.3068, 0.1559, 0.3638],
        "predicted_volts": [0.0759, 0.0483, 0.3991, 0.1402, 0.0640, 0.2734, 0.1502, 0.3295],
        "closed_loop_damping_pct": dict(zip(map(str, DOMINANT_MODES), (14.8, 5.0, 7.6, 0.2, 0.3, 0.4, 0.3, 0.2,
                                                                       0.2))),
    },
    "h2-v1.1": {
        "source": "report §3.3.4, Table 3.3",
        "states": 59,
        "margins": {"input": {"gain_db": [-4.10, 8.04], "phase_deg": 35.14},
                    "output": {"gain_db": [-4.09, 8.00], "phase_deg": 35.02}},
        "rolloff_db": 25.0,
        "cpot_limit": 1.9,
        "measured_open_loop": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
        "measured_closed_loop": dict(zip(KEYS, (57.71, 20.43, 53.17, 17.72, 76.93, 22.27))),
        "predicted_closed_loop": dict(zip(KEYS, (67.74, 19.40, 48.77, 14.25, 79.06, 19.56))),
        "measured_volts": [0.1474, 0.0975, 0.1529, 0.0795, 0.0371, 0.1326, 0.1529, 0.1964],
        "predicted_volts": [0.1329, 0.0900, 0.1388, 0.0751, 0.0327, 0.1193, 0.1432, 0.1770],
        "closed_loop_damping_pct": None,
    },
    "haclac-1.1": {
        "source": "report §3.4.4, Table 3.5",
        "states": 57,
        "margins": {"input": {"gain_db": [-3.81, 6.95], "phase_deg": 31.96},
                    "output": {"gain_db": [-3.72, 6.64], "phase_deg": 31.01}},
        "rolloff_db": 28.0,
        "rolloff_at": "HAC inputs/outputs with the LVF loop closed",
        "cpot_limit": None,
        "measured_open_loop": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
        "measured_closed_loop": dict(zip(KEYS, (57.31, 14.96, 54.71, 14.29, 75.87, 16.16))),
        "predicted_closed_loop": dict(zip(KEYS, (60.11, 14.50, 44.86, 11.58, 72.95, 14.27))),
        "measured_volts": [0.1165, 0.1240, 0.2512, 0.1701, 0.0985, 0.1886, 0.1275, 0.2960],
        "predicted_volts": [0.1044, 0.1256, 0.2246, 0.1586, 0.0976, 0.1660, 0.1190, 0.2648],
        "closed_loop_damping_pct": None,
    },
    "haclac-1.2": {
        "source": "report §3.4.4, Table 3.6, Table 3.7",
        "states": 57,
        "margins": {"input": {"gain_db": [-4.02, 7.72], "phase_deg": 34.24},
                    "output": {"gain_db": [-3.76, 6.77], "phase_deg": 31.42}},
        "rolloff_db": 31.0,
        "rolloff_at": "HAC inputs/outputs with the LVF loop closed",
        "cpot_limit": 1.9,
        "measured_open_loop": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
        "measured_closed_loop": dict(zip(KEYS, (48.48, 14.60, 47.37, 14.08, 66.85, 15.74))),
        "predicted_closed_loop": dict(zip(KEYS, (52.55, 14.09, 41.26, 11.35, 66.05, 13.83))),
        "measured_volts": [0.1409, 0.1313, 0.2334, 0.1673, 0.1234, 0.2052, 0.1321, 0.2785],
        "predicted_volts": [0.1384, 0.1329, 0.2157, 0.1552, 0.1234, 0.1906, 0.1225, 0.2581],
        "closed_loop_damping_pct": dict(zip(map(str, DOMINANT_MODES), (12.3, 5.6, 5.8, 0.8, 0.8, 1.3, 0.7, 0.5,
                                                                       0.4))),
    },
    "hacpas-1.6.1.2": {
        "source": "report §4.6.2, Table 4.18",
        "states": 53,
        "margins": {"input": {"gain_db": [-3.84, 7.04], "phase_deg": 32.25},
                    "output": {"gain_db": [-4.05, 7.83], "phase_deg": 34.54}},
        "rolloff_db": 4.87,
        "rolloff_at": "4.87 dB at about 5 Hz (the 5.11 Hz bending mode); met beyond 5.5 Hz, relaxed (§4.6.2)",
        "cpot_limit": 1.9,
        "measured_open_loop": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
        "measured_closed_loop": dict(zip(KEYS, (43.23, 10.02, 41.57, 8.523, 53.59, 10.49))),
        "predicted_closed_loop": dict(zip(KEYS, (41.75, 9.391, 42.56, 6.431, 51.52, 8.309))),
        "measured_volts": [0.1724, 0.1171, 0.3191, 0.2366, 0.2629, 0.4882, 0.1999, 0.2594],
        "predicted_volts": [0.1578, 0.1106, 0.2932, 0.2230, 0.2475, 0.4345, 0.1894, 0.2227],
        "closed_loop_damping_pct": {"7": 17.8, "8": 26.7, "9": 13.7},
    },
}
#: Table 3.1 predicted open loop (arc-sec), for the report's predicted reductions.
TABLE_3_1_PREDICTED = dict(zip(KEYS, (167.3, 69.52, 142.5, 57.14, 220.9, 63.73)))


def _reductions(closed, open_):
    per = {k: 1.0 - closed[k] / open_[k] for k in KEYS}
    return {"per_output": per, "average_x": float(np.mean([per[k] for k in KEYS if k.endswith("x")])),
            "average_y": float(np.mean([per[k] for k in KEYS if k.endswith("y")]))}


def report_reductions(name):
    """The report's RMS LOS reductions: measured CL vs measured OL, and predicted CL vs Table 3.1 predicted OL."""
    ref = REPORT.get(name)
    if ref is None:
        return None
    return {"measured": _reductions(ref["measured_closed_loop"], ref["measured_open_loop"]),
            "predicted": _reductions(ref["predicted_closed_loop"], TABLE_3_1_PREDICTED)}


# --------------------------------------------------------------------------------------------------------------
# Loop algebra
# --------------------------------------------------------------------------------------------------------------
def close_loop_matrices(plant, controller, n_meas, gain=1.0):
    """Closed loop of a plant and a controller u = -gain C y, the disturbance d added to the plant inputs.

    Parameters
    ----------
    plant : (A, B, C, D)
        Plant from the inputs v = u + d to the outputs [y (first ``n_meas`` rows), z (the rest)].
    controller : (Ak, Bk, Ck, Dk)
        Controller from y to u (negative feedback, u = -gain (Ck xk + Dk y)).
    n_meas : int
        Number of measurements y.
    gain : float
        Multiplier on the controller output (the CPOT gain), 1.

    Returns
    -------
    (A, B, C, D)
        States [plant, controller], input d, outputs [z, u].
    """
    A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in plant)
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(x, float)) for x in controller)
    Cy, Dy, Cz, Dz = C[:n_meas], D[:n_meas], C[n_meas:], D[n_meas:]
    m = B.shape[1]
    Ck, Dk = gain * Ck, gain * Dk
    M = np.linalg.inv(np.eye(m) + Dk @ Dy)
    Ux, Uk, Ud = -M @ Dk @ Cy, -M @ Ck, -M @ Dk @ Dy
    Iv = Ud + np.eye(m)  # v = u + d = Ux x + Uk xk + Iv d
    Acl = np.block([[A + B @ Ux, B @ Uk], [Bk @ (Cy + Dy @ Ux), Ak + Bk @ Dy @ Uk]])
    Bcl = np.vstack([B @ Iv, Bk @ Dy @ Iv])
    Ccl = np.vstack([np.hstack([Cz + Dz @ Ux, Dz @ Uk]), np.hstack([Ux, Uk])])
    Dcl = np.vstack([Dz @ Iv, Ud])
    return Acl, Bcl, Ccl, Dcl


def _abscissa(A, discrete):
    eig = np.linalg.eigvals(A)
    return float(np.max(np.abs(eig)) - 1.0) if discrete else float(np.max(eig.real))


def gain_limit(is_stable, k_max=10.0, step=0.02, tol=1e-4):
    """Smallest gain k > 1 at which ``is_stable(k)`` turns False (scan by ``step``, then bisection); inf if none.

    Parameters
    ----------
    is_stable : callable float -> bool
        Closed-loop stability at gain multiplier k (must be True at k = 1).
    k_max : float
        Largest multiplier tried (1).
    step, tol : float
        Scan step and bisection tolerance on k (1).

    Returns
    -------
    float

    Examples
    --------
    >>> round(gain_limit(lambda k: k < 1.7345), 3)
    1.734
    """
    if not is_stable(1.0):
        return 1.0
    lo = 1.0
    for k in np.arange(1.0 + step, k_max + 0.5 * step, step):
        if not is_stable(float(k)):
            hi = float(k)
            break
        lo = float(k)
    else:
        return math.inf
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if is_stable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


@contextlib.contextmanager
def single_thread_blas():
    """Run the block with one BLAS thread (threadpoolctl).

    The evaluation does hundreds of dense eigenvalue problems of ~230 states; measured here (2 cores) multi-threaded
    OpenBLAS made each 10-100 times slower (0.2-1 s against 0.015 s), so the loops run single-threaded.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _frequency_response(A, B, C, D, f_hz, chunk=256):
    """C (sI - A)^-1 B + D at s = j 2 pi f, shape (n_f, p, m), by batched solves."""
    s = 2j * np.pi * np.asarray(f_hz, float)
    n = A.shape[0]
    out = np.empty((s.size, C.shape[0], B.shape[1]), complex)
    eye = np.eye(n)
    for i in range(0, s.size, chunk):
        sc = s[i:i + chunk]
        X = np.linalg.solve(sc[:, None, None] * eye[None] - A[None], np.broadcast_to(B, (sc.size,) + B.shape))
        out[i:i + chunk] = C[None] @ X + D[None]
    return out


def _grid(lo, hi, n, freq_hz, zeta):
    """Log grid from lo to hi Hz, refined around each lightly damped mode inside it."""
    f = [np.geomspace(lo, hi, n)]
    for fk, zk in zip(freq_hz, zeta):
        if lo <= fk <= hi:
            f.append(fk * (1.0 + max(zk, 1e-4) * np.linspace(-6.0, 6.0, 49)))
    f = np.unique(np.concatenate(f))
    return f[(f >= lo) & (f <= hi)]


# --------------------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerEvaluation:
    """Requirements report of one controller on the evaluation plant (see the module docstring).

    Attributes
    ----------
    name : str
    states : int
        Controller order.
    controller_stable : bool
        Controller open-loop stable.
    closed_loop_stable, discrete_closed_loop_stable : bool
        Continuous loop (the evaluation) and the loop sampled at the controller's rate (cross-check).
    spectral_abscissa : float
        Largest real part of the continuous closed-loop poles, 1/s.
    margins : dict
        ``{"input": {"sigma_min", "gain_db": [lo, hi], "phase_deg", "freq_hz"}, "output": {...}}`` (eq. 3.4).
    rolloff_db : float
        min over inputs/outputs of -20 log10 sup sigma_max(L) over ``rolloff_band_hz``, dB.
    rolloff : dict
        Per location: margin (dB) and the frequency of the peak (Hz).
    pfreq_ok : bool
        Stable for every +-15 % one-at-a-time change of the modes in ``pfreq_modes``.
    pfreq_unstable : list of [report mode, percent]
    cpot_limit, cpot_limit_discrete : float
        Gain multiplier at instability.
    rms_arcsec, open_loop_arcsec : dict
        Closed- and open-loop RMS LOS, arc-sec.
    rms_volts : list of 8 float
        RMS controller thruster commands, V.
    reduction : dict
        1 - closed/open per output and averaged over x and y (fractions).
    closed_loop_damping_pct : dict report mode (str) -> percent
    closed_loop_frequency_hz : dict report mode (str) -> Hz
    closed_loop_match_share : dict report mode (str) -> share of the matched pole's modal energy in that mode
        (below 0.5 the match is doubtful: heavily damped, dense closed-loop spectra mix the modes)
    requirements : dict name -> bool
        The requirement set of the controller's role (see :func:`evaluate_controller`).
    report : dict or None
        The report's numbers (:data:`REPORT`) and its reductions.
    timing_s : dict
    role : str
        ``"control"`` (§3.1.2 requirements) or ``"lac"`` (LVF inner loop, §3.4 LAC requirements).
    elastic_abscissa : float
        Largest real part (1/s) of the closed-loop poles above the suspension ("rigid-body") modes: those
        with |s| above the geometric mean of report modes 6 and 7.
    los_mode_shares : dict
        ``{"open_loop": ..., "closed_loop": ...}`` (the evaluation plant's open loop and the closed loop): per
        LOS output the share of its variance per structural mode (:func:`los_mode_shares`): which modes make
        up the RMS LOS, and which ones the controller leaves.
    """

    name: str
    states: int
    controller_stable: bool
    closed_loop_stable: bool
    discrete_closed_loop_stable: bool
    spectral_abscissa: float
    margins: dict
    rolloff_db: float
    rolloff: dict
    pfreq_ok: bool
    pfreq_unstable: list
    cpot_limit: float
    cpot_limit_discrete: float
    rms_arcsec: dict
    open_loop_arcsec: dict
    rms_volts: list
    reduction: dict
    closed_loop_damping_pct: dict
    closed_loop_frequency_hz: dict
    closed_loop_match_share: dict
    requirements: dict
    disturbance_intensity: float
    settings: dict
    report: dict | None = None
    timing_s: dict = field(default_factory=dict)
    role: str = "control"
    elastic_abscissa: float = math.nan
    los_mode_shares: dict = field(default_factory=dict)

    def as_dict(self):
        """JSON-ready dictionary (inf written as null)."""
        return jsonable({k: getattr(self, k) for k in self.__dataclass_fields__})

    def summary(self):
        """Text table: ours beside the report's."""
        ref = self.report or {}
        lines = [f"Controller {self.name}: requirements on the evaluation plant ({self.settings['plant']}; "
                 f"{self.settings['loop']})"]

        def rv(path, fmt="{}"):
            v = ref
            for p in path:
                if not isinstance(v, dict) or p not in v or v[p] is None:
                    return "-"
                v = v[p]
            return fmt.format(v) if not isinstance(v, list) else "[" + ", ".join(f"{x:+.2f}" for x in v) + "]"

        lines.append(f"{'item':<36} {'cemsim':>22} {'report':>22}")
        lines.append(f"{'states':<36} {self.states:>22d} {rv(['states']):>22}")
        lines.append(f"{'controller open-loop stable':<36} {str(self.controller_stable):>22} {'True':>22}")
        hz = f"{self.settings.get('sample_rate_hz', 350.0):g} Hz"
        lines.append(f"{'closed loop stable (s / ' + hz + ')':<36} "
                     f"{f'{self.closed_loop_stable} / {self.discrete_closed_loop_stable}':>22} {'True':>22}")
        for loc in ("input", "output"):
            m = self.margins[loc]
            ours = f"{m['sigma_min']:.3f} [{m['gain_db'][0]:+.2f}, {m['gain_db'][1]:+.2f}]"
            lines.append(f"{'sigma_min, GM dB (' + loc + 's)':<36} {ours:>22} {rv(['margins', loc, 'gain_db']):>22}")
            lines.append(f"{'  PM deg (' + loc + 's)':<36} {m['phase_deg']:>22.2f} "
                         f"{rv(['margins', loc, 'phase_deg'], '{:.2f}'):>22}")
        at = self.rolloff.get("at", "plant inputs/outputs")
        peak = min(self.rolloff["input"]["peak_hz"], self.rolloff["output"]["peak_hz"]) \
            if self.rolloff["input"]["margin_db"] == self.rolloff["output"]["margin_db"] else \
            min(("input", "output"), key=lambda loc: self.rolloff[loc]["margin_db"])
        peak_hz = self.rolloff[peak]["peak_hz"] if isinstance(peak, str) else peak
        lines.append(f"{'roll-off margin dB (' + at + ')':<36} {f'{self.rolloff_db:.2f} at {peak_hz:.2f} Hz':>22} "
                     f"{rv(['rolloff_db'], '{:.2f}'):>22}")
        if "required_from_hz" in self.rolloff:
            lines.append(f"{'  beyond ' + format(self.rolloff['required_from_hz'], 'g') + ' Hz (relaxed, report)':<36} "
                         f"{self.rolloff['beyond_required_from_db']:>22.2f} {'>= 10':>22}")
        lines.append(f"{'pfreq +-15 % (report modes 1-11)':<36} {str(self.pfreq_ok):>22} {'True':>22}")
        lines.append(f"{'CPOT gain limit (s / ' + hz + ')':<36} "
                     f"{f'{self.cpot_limit:.3f} / {self.cpot_limit_discrete:.3f}':>22} {rv(['cpot_limit']):>22}")
        lines.append("")
        lines.append(f"RMS LOS (arc-sec), disturbance intensity {self.disturbance_intensity:.4g} V^2 s "
                     "(calibrated, Table 3.1)")
        lines.append(f"{'output':<8} {'OL':>8} {'CL':>8} {'red.':>6}   {'rep meas OL':>12} {'meas CL':>8} "
                     f"{'pred CL':>8}")
        def bounded(value, fmt, width):  # an unstable loop's RMS is unbounded (inf): say so, not "inf"
            return format(value, fmt) if math.isfinite(value) else format("unbounded", f">{width}")

        def red_pct(value):
            return f"{100 * value:5.1f}%" if math.isfinite(value) else f"{'-':>6}"

        for k in KEYS:
            lines.append(f"{k:<8} {self.open_loop_arcsec[k]:8.2f} {bounded(self.rms_arcsec[k], '8.2f', 8)} "
                         f"{red_pct(self.reduction['per_output'][k])}   "
                         f"{rv(['measured_open_loop', k]):>12} "
                         f"{rv(['measured_closed_loop', k]):>8} {rv(['predicted_closed_loop', k]):>8}")
        rr = ref.get("reductions") if ref else None
        red = (f"average reduction: x {100 * self.reduction['average_x']:.1f} %, "
               f"y {100 * self.reduction['average_y']:.1f} %" if math.isfinite(self.reduction["average_x"])
               else "average reduction: none, the closed loop is unstable (unbounded RMS)")
        if rr:
            red += (f"   (report measured {100 * rr['measured']['average_x']:.1f} / "
                    f"{100 * rr['measured']['average_y']:.1f} %, predicted vs Table 3.1 "
                    f"{100 * rr['predicted']['average_x']:.1f} / {100 * rr['predicted']['average_y']:.1f} %)")
        lines.append(red)
        cl = self.los_mode_shares.get("closed_loop") or {}
        if cl:
            lines.append("closed-loop LOS variance by report mode (largest three; in brackets the share in the "
                         "evaluation plant's open loop):")
            ol = self.los_mode_shares.get("open_loop", {})
            for k in KEYS:
                top = sorted(cl[k].items(), key=lambda kv: -kv[1])[:3]
                lines.append(f"  {k:<6} " + ", ".join(
                    f"{'mode ' + g if g != 'other' else 'other modes'} {100 * v:4.1f} % "
                    f"({100 * ol.get(k, {}).get(g, math.nan):.1f} %)" for g, v in top))
        lines.append("")
        lines.append(f"{'thruster':<8} {'RMS V':>8} {'meas':>8} {'pred':>8}")
        for j, v in enumerate(self.rms_volts):
            meas = ref.get("measured_volts") if ref else None
            pred = ref.get("predicted_volts") if ref else None
            lines.append(f"{j + 1:<8} {bounded(v, '8.4f', 8)} {meas[j] if meas else '-':>8} "
                         f"{pred[j] if pred else '-':>8}")
        lines.append("")
        lines.append(f"{'mode':<6} {'CL Hz':>7} {'CL zeta %':>9} {'T3.7 %':>7} {'share':>6}")
        for k, z in self.closed_loop_damping_pct.items():
            sh = self.closed_loop_match_share.get(k, 1.0)
            lines.append(f"{k:<6} {self.closed_loop_frequency_hz[k]:7.3f} {z:9.2f} "
                         f"{rv(['closed_loop_damping_pct', k]):>7} {sh:6.2f}{'  (doubtful match)' if sh < 0.5 else ''}")
        lines.append("")
        if self.role == "lac":
            lines.append(f"LAC requirements (report §3.4: an LVF inner loop; elastic-mode abscissa "
                         f"{self.elastic_abscissa:+.4g} 1/s; margins, roll-off, pfreq and RMS above are reported, not "
                         "required of it, §3.4.2, §3.4.4):")
        else:
            lines.append("requirements (report §3.1.2):")
        lines.append("  " + ", ".join(f"{k} {'ok' if v else 'FAIL'}" for k, v in self.requirements.items()))
        lines.append("timing (s): " + ", ".join(f"{k} {v:.2f}" for k, v in self.timing_s.items()))
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------------------------
def loop_responses(plant, controller, f_hz, at_hac=False):
    """Frequency responses (G, C) of the loop, each (n_f, ., .): G the plant from the thrusters (V) to the
    controller's measurements (in/s^2), C the controller (u = -C y).

    With ``at_hac`` (HAC/LAC, report §3.4.4) the loop is the HAC's: G is the plant with the LVF loop closed,
    from the HAC command to the pseudo-velocities, G_lac = (I + G_v K_lvf)^-1 G_v with G_v = F G (F the
    pseudo-integrator), and C = -K_hac.
    """
    K = controller.statespace
    thr, meas = list(K.output_labels), list(K.input_labels)
    f_hz = np.asarray(f_hz, float)
    g = np.moveaxis(plant.frequency_response(f_hz, inputs=thr, outputs=meas).response / IN, -1, 0)
    if not at_hac:
        return g, _frequency_response(*_abcd(K), f_hz)
    a, b, c = (np.atleast_2d(x) for x in controller.prefilter)
    s_ = 2j * np.pi * f_hz
    F = np.array([(c @ np.linalg.solve(si * np.eye(a.shape[0]) - a, b)).item() for si in s_])
    gv = F[:, None, None] * g
    kl = np.diag(controller.inner_gains)
    glac = np.linalg.solve(np.eye(gv.shape[1])[None] + gv @ kl[None], gv)
    Kh = controller.hac
    return glac, -_frequency_response(*_abcd(Kh), f_hz)


def _abcd(sys):
    """(A, B, C, D) of a state-space system as float arrays."""
    return tuple(np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))


def _loop_plant(plant, meas, thr):
    """``plant``'s matrices from the thrusters ``thr`` to [``meas`` (report units: in/s^2, in/s), the six LOS (rad)]
    and its state names: the plant of :func:`close_loop_matrices`."""
    scale = np.array([1.0 / IN] * len(meas) + [1.0] * len(LOS_OUTPUTS))
    A, B, C, D, states = plant.matrices(thr, list(meas) + list(LOS_OUTPUTS))
    return (A, B, C * scale[:, None], D * scale[:, None]), states


def _loop_rms(system, intensity, n_volts):
    """RMS LOS (arc-sec, the first six outputs of ``system`` = (A, B, C, D)) and RMS commands (V, the next
    ``n_volts``) for the 1-10 Hz disturbance of intensity ``intensity`` on every input (Lyapunov equation)."""
    import control

    from cemsim.analysis import band_limited_noise_filter, covariance_rms

    cov = covariance_rms(control.ss(*system), intensity, shaping_filter=band_limited_noise_filter(1.0, 10.0, order=4))
    rms = {k: float(cov.rms[i]) / ARCSEC for i, k in enumerate(KEYS)}
    return rms, [float(v) for v in cov.rms[len(KEYS):len(KEYS) + n_volts]], cov


def _unbounded(n_volts):
    return {k: math.inf for k in KEYS}, [math.inf] * n_volts, None


def los_mode_shares(cov, plant, states, index=None):
    """Share of each LOS output's variance per structural mode, from a covariance analysis whose system's first
    states are ``plant``'s (named ``states``; the open or the closed loop): report mode number (str) -> share
    for the modes Table 2.1 names, ``"other"`` for the sum of the rest (:meth:`CovarianceResult.contributions`).
    """
    index = _report_mode_index(plant) if index is None else index
    report_of = {k: str(m) for m, k in index.items()}
    pos = {s: i for i, s in enumerate(states)}
    groups, other = {}, []
    for k, m in enumerate(plant.mode_numbers):
        idx = [pos[f"xi_{int(m)}"], pos[f"xidot_{int(m)}"]]
        if k in report_of:
            groups[report_of[k]] = idx
        else:
            other += idx
    groups["other"] = other
    shares = cov.contributions(groups)
    return {key: {g: float(v[i]) for g, v in shares.items()} for i, key in enumerate(KEYS)}


def closed_loop_rms(controller, plant, intensity, open_loop):
    """RMS LOS and thruster commands of ``controller`` closed on ``plant`` for the 1-10 Hz thruster disturbance:
    the RMS part of :func:`evaluate_controller` alone (no margins, roll-off, pfreq or CPOT).

    Parameters
    ----------
    controller : cemsim.control.Controller
    plant : cemsim.plant.ModalPlant
        E.g. :func:`evaluation_plant`.
    intensity : float
        Disturbance intensity W at the 1-10 Hz filter input (V^2 s).
    open_loop : dict
        Open-loop RMS LOS (arc-sec) per output key, the reductions' reference.

    Returns
    -------
    dict
        ``{"stable", "rms_arcsec", "rms_volts", "reduction"}``; an unstable loop has infinite RMS values.
    """
    K = controller.statespace
    meas, thr = list(K.input_labels), list(K.output_labels)
    Pm, _ = _loop_plant(plant, meas, thr)
    loop = close_loop_matrices(Pm, _abcd(K), len(meas))
    stable = bool(_abscissa(loop[0], False) < 0)
    rms, volts, _ = _loop_rms(loop, intensity, len(thr)) if stable else _unbounded(len(thr))
    return {"stable": stable, "rms_arcsec": rms, "rms_volts": volts, "reduction": _reductions(rms, open_loop)}


def evaluation_plant(modes, kind="undamped", layout=None, sample_rate_hz=SAMPLE_RATE_HZ):
    """The full evaluation plant of a controller: every mode of ``modes`` (the undamped CEM), Table 2.1's
    identified values, actuator/sensor dynamics and delay; ``kind="damped"``: the banded MSE modes of
    ``layout`` with Table 2.3/2.1's identified values (HAC/PAS). ``sample_rate_hz``: the controller's rate (Hz),
    which sets the one-sample delay and the sampled loop (the report's 350 Hz by default)."""
    from cemsim.plant import damped_plant, plant_from_modes

    if kind == "damped":
        plant = damped_plant(modes.structure, layout, identified=True, undamped_modes=modes)
    else:
        plant = plant_from_modes(modes, identified=True)
    return plant if sample_rate_hz == plant.sample_rate_hz else plant.with_options(sample_rate_hz=sample_rate_hz)


def loop_modal_damping(A, plant, states, dt=None):
    """Closed-loop poles of a loop whose first states are ``plant``'s (named ``states``), matched one-to-one to the
    plant's structural modes by eigenvector energy (:func:`cemsim.analysis.closed_loop_modal_damping`).

    The modal displacement states are scaled by their mode's omega first, so that both coordinates of a mode weigh
    alike in the eigenvector energy. ``dt``: sample period of a discrete loop (None: continuous).
    """
    from cemsim.analysis import closed_loop_modal_damping

    pos = {s: i for i, s in enumerate(states)}
    all_modal = [[pos[f"xi_{int(m)}"], pos[f"xidot_{int(m)}"]] for m in plant.mode_numbers]
    T = np.ones(A.shape[0])
    for k, (i, _) in enumerate(all_modal):
        T[i] = plant.omega[k]
    return closed_loop_modal_damping((T[:, None] * A) / T[None, :], plant.omega, modal_states=all_modal, dt=dt)


def _elastic_abscissa(poles, plant, index=None):
    """Largest real part (1/s) of the closed-loop ``poles`` with |s| above the suspension modes: the geometric mean
    of report modes 6 and 7 (the plant's 6th and 7th kept modes when they are not identified)."""
    index = _report_mode_index(plant) if index is None else index
    w = np.sort(plant.omega)
    w6 = plant.omega[index[6]] if 6 in index else w[min(5, w.size - 1)]
    w7 = plant.omega[index[7]] if 7 in index else w[min(6, w.size - 1)]
    elastic = poles[np.abs(poles) > math.sqrt(w6 * w7)]
    return float(np.max(elastic.real)) if elastic.size else -math.inf


def _report_mode_index(plant):
    """Report (Table 2.1) mode number -> position in the plant's kept modes."""
    pos = {int(m): k for k, m in enumerate(plant.mode_numbers)}
    return {int(o["report_mode"]): pos[int(o["mode"])] for o in plant.overrides
            if o.get("report_mode") is not None and int(o["mode"]) in pos}


def evaluate_controller(controller, structure=None, *, modes=None, plant=None, intensity=None,
                        bandwidth_hz=4.0, rolloff_band_hz=None, pfreq_modes=tuple(range(1, 12)),
                        pfreq_factors=None, damping_modes=DOMINANT_MODES, n_freq=1500, cpot_max=10.0, cpot_step=0.05):
    """Evaluate a controller against the §3.1.2 requirements on the full evaluation plant.

    Parameters
    ----------
    controller : cemsim.control.Controller
        ``statespace`` continuous, u = -C y, inputs the accelerometers (in/s^2), outputs the thrusters (V).
    structure : StructuralModel, optional
        Default :func:`cemsim.structure.build_structure` (the CEM).
    modes : cemsim.modal.Modes, optional
        Modes of ``structure`` (solved below 30 Hz when not given).
    plant : cemsim.plant.ModalPlant, optional
        The evaluation plant (default: all modes of ``modes``, Table 2.1 identified, dynamics and delay).
    intensity : float, optional
        Disturbance intensity W at the 1-10 Hz filter input; default calibrated by
        :func:`cemsim.openloop.open_loop_rms` (needs ``structure``).
    bandwidth_hz : float
        Upper end of the margin band (Hz); the lower end is 0.01 Hz.
    rolloff_band_hz : (float, float), optional
        Band of the roll-off margin (Hz); default 5 Hz to the controller's Nyquist frequency (175 Hz at 350 Hz).
    pfreq_modes : sequence of int
        Report (Table 2.1) mode numbers perturbed one at a time.
    pfreq_factors : array_like, optional
        Perturbation factors (default -0.15 ... 0.15 by 0.01).
    damping_modes : sequence of int
        Report mode numbers whose closed-loop damping is reported.
    n_freq : int
        Log-grid points per band (refined around the modes).
    cpot_max, cpot_step : float
        Largest gain multiplier tried and the scan step before the bisection (1).

    Returns
    -------
    ControllerEvaluation

    Notes
    -----
    The requirement set follows the controller's ``role``. A controller flown on its own (``"control"``: the
    H2/LQG designs, HAC/LAC, HAC/PAS) is held to §3.1.2: closed-loop stability, sigma_min(I + L) >= 0.5 at the
    inputs and outputs, roll-off >= 10 dB (at the HAC loop for HAC/LAC, §3.4.4; beyond the relaxed frequency
    for HAC/PAS, §4.6.2), stability for +-15 % modal frequency changes, a stable controller of <= 60 states and
    RMS thruster commands under 10 V. An LVF low-authority loop (``"lac"``) is held to what §3.4 asks of it:
    its elastic modes stable (the LVF may "slightly destabilize" the rigid-body modes, which "the
    HAC controller can then be designed to restabilize", §3.4.2), a stable controller of <= 60 states; it is
    "not required to gain stabilize the elastic modes just outside the bandwidth of the HAC" (§3.4.4), so its
    margins, roll-off, modal frequency stability and RMS are reported, not required. Its thruster-command
    variance limit (0.5 V^2) is a constraint of the gain design (:mod:`cemsim.control.lvf_design`).
    """
    with single_thread_blas():
        return _evaluate(controller, structure, modes, plant, intensity, bandwidth_hz, rolloff_band_hz, pfreq_modes,
                         pfreq_factors, damping_modes, n_freq, cpot_max, cpot_step)


def _evaluate(controller, structure, modes, plant, intensity, bandwidth_hz, rolloff_band_hz, pfreq_modes,
              pfreq_factors, damping_modes, n_freq, cpot_max, cpot_step):
    import time

    from cemsim.analysis import modal_frequency_stability, plant_margins, rolloff_margins
    from cemsim.plant.blocks import zoh_discretize

    timing = {}
    t0 = time.perf_counter()
    given_intensity = intensity
    rate = float(getattr(controller, "sample_rate_hz", SAMPLE_RATE_HZ))
    if plant is None:
        from cemsim.modal import solve_modes

        if modes is None:
            if structure is None:
                from cemsim.structure import build_structure

                structure = build_structure()
            modes = solve_modes(structure)
        structure = modes.structure if structure is None else structure
        plant = evaluation_plant(modes, getattr(controller, "plant", "undamped"), getattr(controller, "layout", None),
                                 rate)
    if abs(rate - plant.sample_rate_hz) > 1e-9 * rate:
        raise CemsimError(f"controller {controller.name} runs at {rate:g} Hz but the evaluation plant is sampled at "
                          f"{plant.sample_rate_hz:g} Hz")
    rolloff_band_hz = (5.0, 0.5 * rate) if rolloff_band_hz is None else tuple(rolloff_band_hz)
    if intensity is None:
        from cemsim.openloop import open_loop_rms

        if structure is None:
            raise CemsimError("evaluate_controller: give a structure or an intensity for the disturbance")
        ol = open_loop_rms(structure, modes=modes)
        intensity, open_loop = ol["disturbance_intensity"], ol["rms_arcsec"]
    else:
        open_loop = None
    timing["plant"] = time.perf_counter() - t0

    K = controller.statespace
    meas = list(K.input_labels)
    thr = list(K.output_labels)
    if not all(m.startswith(("accel_", "vel_")) for m in meas):
        raise CemsimError(f"controller {controller.name}: inputs must be accel_* or vel_* signals, got {meas}")
    Kmat = _abcd(K)
    Kd = controller.discrete
    Kdmat = _abcd(Kd)
    nm = len(meas)

    def plant_mats(p):
        return _loop_plant(p, meas, thr)

    Pm, states = plant_mats(plant)
    n_plant = Pm[0].shape[0]

    def cl_A(k=1.0, P=Pm):
        return close_loop_matrices(P, Kmat, nm, k)[0]

    Acl, Bcl, Ccl, Dcl = close_loop_matrices(Pm, Kmat, nm)
    poles = np.linalg.eigvals(Acl)
    abscissa = float(np.max(poles.real))
    stable = abscissa < 0
    Pz = zoh_discretize(*Pm, plant.sample_period)
    disc_stable = _abscissa(close_loop_matrices(Pz, Kdmat, nm)[0], True) < 0
    timing["closed_loop"] = time.perf_counter() - t0 - sum(timing.values())

    # margins and roll-off (frequency by frequency, plant in modal form)
    t = time.perf_counter()

    def responses(f):
        return loop_responses(plant, controller, f)

    f_in = _grid(0.01, bandwidth_hz, n_freq, plant.freq_hz, plant.zeta)
    G, C = responses(f_in)
    pm = plant_margins(G, C, 2 * np.pi * f_in)
    margins = {}
    for loc, mm in (("input", pm.inputs), ("output", pm.outputs)):
        lo, hi = mm.gain_margin_db
        margins[loc] = {"sigma_min": mm.minimum, "gain_db": [float(lo), float(hi)],
                        "phase_deg": float(mm.phase_margin_deg), "freq_hz": float(f_in[mm.index_of_minimum]),
                        "sigma_min_unscaled": float(np.min(mm.sigma_min_unscaled))}
    ref = REPORT.get(controller.name) or {}
    hac_loop = getattr(controller, "inner_gains", None) is not None
    rolloff_from = max(rolloff_band_hz[0], float(getattr(controller, "rolloff_from_hz", None) or 0.0))

    def rolloff_at(lo_hz):
        f_ro = _grid(lo_hz, rolloff_band_hz[1], 2 * n_freq, plant.freq_hz, plant.zeta)
        G, C = loop_responses(plant, controller, f_ro, at_hac=hac_loop)
        ro = rolloff_margins(G, C, 2 * np.pi * f_ro)
        return {loc: {"margin_db": r.small_gain_margin_db, "peak_hz": r.omega_at_peak / (2 * np.pi),
                      "conservative_db": r.conservative_margin_db}
                for loc, r in (("input", ro.inputs), ("output", ro.outputs))}

    rolloff = rolloff_at(rolloff_band_hz[0])
    rolloff_db = min(rolloff["input"]["margin_db"], rolloff["output"]["margin_db"])
    if rolloff_from > rolloff_band_hz[0]:
        relaxed = rolloff_at(rolloff_from)
        rolloff["required_from_hz"] = rolloff_from
        rolloff["beyond_required_from_db"] = min(relaxed["input"]["margin_db"], relaxed["output"]["margin_db"])
    rolloff["at"] = "HAC inputs/outputs, LVF loop closed" if hac_loop else "plant inputs/outputs"
    rolloff_required = rolloff.get("beyond_required_from_db", rolloff_db)
    timing["margins"] = time.perf_counter() - t

    # modal frequency stability
    t = time.perf_counter()
    index = _report_mode_index(plant)
    missing = [m for m in pfreq_modes if m not in index]
    if missing:
        raise CemsimError(f"report modes {missing} are not identified in the evaluation plant")
    perturbed = [index[m] for m in pfreq_modes]

    def build(omega):
        return cl_A(1.0, plant_mats(plant.with_frequencies(freq_hz=omega / (2 * np.pi)))[0])

    mfs = modal_frequency_stability(build, plant.omega, pfreq_factors, perturbed)
    pfreq_ok = mfs.meets(0.15)
    unstable = [[int(pfreq_modes[r]), round(100 * float(mfs.factors[c]), 2)]
                for r, c in zip(*np.nonzero(~mfs.stable))]
    timing["pfreq"] = time.perf_counter() - t

    # CPOT gain multiplier
    t = time.perf_counter()
    cpot = gain_limit(lambda k: _abscissa(cl_A(k), False) < 0, cpot_max, cpot_step) if stable else 1.0
    cpot_d = (gain_limit(lambda k: _abscissa(close_loop_matrices(Pz, Kdmat, nm, k)[0], True) < 0,
                            cpot_max, cpot_step)
              if disc_stable else 1.0)
    timing["cpot"] = time.perf_counter() - t

    # RMS by the Lyapunov equation
    t = time.perf_counter()
    rms, volts, cov = _loop_rms((Acl, Bcl, Ccl, Dcl), intensity, len(thr)) if stable else _unbounded(len(thr))
    Aol, Bol, Col, Dol = Pm
    plant_ol, _, cov_ol = _loop_rms((Aol, Bol, Col[nm:], Dol[nm:]), intensity, 0)
    open_loop = plant_ol if open_loop is None else open_loop
    reduction = _reductions(rms, open_loop)
    shares = {"open_loop": los_mode_shares(cov_ol, plant, states, index),
              "closed_loop": los_mode_shares(cov, plant, states, index) if stable else {}}
    timing["rms"] = time.perf_counter() - t

    # closed-loop damping of the dominant modes (eigenvector matching on the modal coordinates)
    t = time.perf_counter()
    damping, freq_cl, share = {}, {}, {}
    role = getattr(controller, "role", "control")
    if stable or role == "lac":  # a LAC's elastic-mode damping counts even when a rigid-body pole diverges
        clm = loop_modal_damping(Acl, plant, states)
        for m in damping_modes:
            if m not in index:  # not identified in this plant (report mode 23 has no match in cem_phase2)
                continue
            k = index[m]
            damping[str(m)] = float(100 * clm.zeta_closed[k])
            freq_cl[str(m)] = float(clm.omega_closed[k] / (2 * np.pi))
            share[str(m)] = float(1.0 - clm.match_cost[k])
    timing["damping"] = time.perf_counter() - t

    states_limit = 60
    elastic_abscissa = _elastic_abscissa(poles, plant, index)
    if role == "lac":
        requirements = {
            "elastic_modes_stable": bool(elastic_abscissa < 0),
            "controller_stable": bool(controller.is_stable()),
            "states_le_60": controller.n_states <= states_limit,
        }
    else:
        requirements = {
            "closed_loop_stable": bool(stable),
            "input_margin_sigma_min_ge_0.5": margins["input"]["sigma_min"] >= 0.5,
            "output_margin_sigma_min_ge_0.5": margins["output"]["sigma_min"] >= 0.5,
            "rolloff_ge_10_db": bool(rolloff_required >= 10.0),
            "pfreq_15pct": bool(pfreq_ok),
            "controller_stable": bool(controller.is_stable()),
            "states_le_60": controller.n_states <= states_limit,
            "rms_thruster_lt_10_v": bool(max(volts) < 10.0),
        }
    ref = REPORT.get(controller.name)
    if ref is not None:
        ref = {**ref, "reductions": report_reductions(controller.name)}
    damped = getattr(controller, "plant", "undamped") == "damped"
    timing["total"] = time.perf_counter() - t0
    ids = (f"damped ({controller.layout}, banded MSE), Table 2.3/2.1 ID" if damped else "Table 2.1 ID")
    settings = {"plant": f"{plant.n_modes} modes to {plant.freq_hz.max():.1f} Hz, {n_plant} states, {ids}, "
                         "actuator/sensor dynamics, 1-sample Pade delay",
                "open_loop": ("undamped open loop (the reductions' reference, as the report's)" if given_intensity
                              is None else "open loop of the evaluation plant (intensity given)"),
                "loop": f"continuous s-domain loop with the continuous controller; {rate:g} Hz ZOH/"
                        f"{str(getattr(controller, 'method', 'tustin')).capitalize()} loop as check",
                "sample_rate_hz": rate,
                "margin_band_hz": [0.01, bandwidth_hz], "rolloff_band_hz": list(rolloff_band_hz),
                "pfreq_modes": list(pfreq_modes), "pfreq_factors": [float(x) for x in mfs.factors],
                "disturbance": "1-10 Hz Butterworth order 4 on each thruster"}
    return ControllerEvaluation(
        name=controller.name, states=int(controller.n_states), controller_stable=bool(controller.is_stable()),
        closed_loop_stable=bool(stable), discrete_closed_loop_stable=bool(disc_stable), spectral_abscissa=abscissa,
        margins=margins, rolloff_db=float(rolloff_db), rolloff=rolloff, pfreq_ok=bool(pfreq_ok),
        pfreq_unstable=unstable, cpot_limit=float(cpot), cpot_limit_discrete=float(cpot_d), rms_arcsec=rms,
        open_loop_arcsec=open_loop, rms_volts=volts, reduction=reduction, los_mode_shares=shares,
        closed_loop_damping_pct=damping,
        closed_loop_frequency_hz=freq_cl, closed_loop_match_share=share, requirements=requirements,
        disturbance_intensity=float(intensity),
        settings=settings, report=ref, timing_s=timing, role=role, elastic_abscissa=float(elastic_abscissa))
