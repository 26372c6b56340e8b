"""Predicted open-loop RMS responses to random thruster disturbances (Tables 3.1 and 4.17).

The disturbance is zero-mean Gaussian, band-limited to 1-10 Hz by an explicit shaping filter
(:func:`cemsim.analysis.band_limited_noise_filter`), of equal intensity on all eight thruster commands
(report §3.1.1). The RMS of the OSS LOS outputs comes from the Lyapunov equation of the plant
(thrusters -> LOS) in series with the filter. The intensity is a setting; by default it is calibrated
once so that the undamped predicted OSS #1 x LOS equals the report's 167.3 arc-sec (Table 3.1). Which of
the other numbers are predictions depends on the model: cem_phase2 fits the five undamped ratios to OSS #1 x
as calibration targets (``[[extras.los_ratio_targets]]``, models/README.md), so its undamped column is a fit
and its damped column (Table 4.17) a prediction; ``fitted_ratios`` in the result lists the fitted outputs.
"""

from __future__ import annotations

import numbers

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["LOS_OUTPUTS", "TABLE_3_1", "TABLE_4_17", "open_loop_rms"]

ARCSEC = np.pi / 180.0 / 3600.0
LOS_OUTPUTS = ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y")
KEYS = ("oss1x", "oss1y", "oss2x", "oss2y", "oss4x", "oss4y")
#: report Table 3.1 (undamped, open loop): measured and predicted RMS (arc-sec)
TABLE_3_1 = {"measured": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
             "predicted": dict(zip(KEYS, (167.3, 69.52, 142.5, 57.14, 220.9, 63.73)))}
#: report Table 4.17 (passively damped, phase2_60, open loop)
TABLE_4_17 = {"measured_undamped": dict(zip(KEYS, (146.1, 75.08, 127.6, 71.31, 202.6, 75.77))),
              "measured_damped": dict(zip(KEYS, (98.55, 20.92, 93.06, 17.25, 119.0, 19.60))),
              "predicted_damped": dict(zip(KEYS, (92.83, 21.28, 88.57, 14.59, 111.3, 16.55)))}
CALIBRATION_TARGET = ("oss1x", 167.3)


def _los_rms(plant, intensity, filter_order):
    from cemsim.analysis import band_limited_noise_filter, covariance_rms

    inputs = [f"thruster_{i}" for i in range(1, 9)]
    sys = plant.to_statespace("s", inputs=inputs, outputs=list(LOS_OUTPUTS), units="si")
    noise = band_limited_noise_filter(1.0, 10.0, order=filter_order)
    result = covariance_rms(sys, intensity, shaping_filter=noise)
    return {k: float(result.rms[i]) / ARCSEC for i, k in enumerate(KEYS)}


def fitted_ratios(structure):
    """Outputs whose undamped RMS ratio to OSS #1 x the structure's model was calibrated to (its
    ``[[extras.los_ratio_targets]]`` with reference ``oss1x``): for those Table 3.1 is a fit, not a prediction."""
    targets = getattr(structure.definition, "extras", {}).get("los_ratio_targets", [])
    return sorted(str(t["output"]) for t in targets if t.get("reference") == CALIBRATION_TARGET[0])


def open_loop_rms(structure, damped=None, intensity=None, filter_order=4, identified=True, modes=None, form="mse",
                  on_step=None):
    """Open-loop RMS LOS (arc-sec) for band-limited random thruster commands.

    Parameters
    ----------
    structure : StructuralModel
    damped : str, optional
        A damper layout: the damped plant is evaluated as well (banded MSE damping, measured properties), on
        the undamped plant's basis: with ``identified``, Table 2.1's identified (inherent) damping plus the MSE
        added damping at the identified-corrected frequencies (:func:`cemsim.plant.inherent_damped_overrides`),
        so that the reduction compares like with like.
    intensity : float, optional
        White-noise intensity W (V^2 s) at the filter input: E[w(t) w(t')] = W delta(t - t'), a two-sided PSD
        of W V^2/Hz (one-sided 2 W), as :func:`cemsim.analysis.covariance_rms`; default: calibrated on the
        undamped OSS #1 x LOS = 167.3 arc-sec.
    identified : bool
        Undamped plant with Table 2.1's identified frequencies and damping (as the report's predictions).
    modes : cemsim.modal.Modes, optional
        The undamped modes of ``structure`` when the caller has them (solved otherwise).
    form : {"mse", "adf"}
        Damped plant form (:func:`cemsim.plant.damped_plant`): MSE modal damping, or the reduced ADF model (the
        struts' measured Prony laws in modal coordinates; with ``identified``, Table 2.1's inherent damping on the
        tracked modes).
    on_step : callable, optional
        Called (no arguments) as each stage ends: the undamped LOS, then with ``damped`` the damped plant and its
        LOS (a progress bar's ``advance``: :class:`cemsim.progress.Steps`).

    Returns
    -------
    dict
        ``{"rms_arcsec": {...}, "disturbance_intensity": W, "calibrated": bool, "damped": {...} or None,
        "report": {...}}``.
    """
    from cemsim.modal import solve_modes
    from cemsim.plant import damped_plant, plant_from_modes

    calibrated = intensity is None
    if not calibrated and not (isinstance(intensity, numbers.Real) and np.isfinite(intensity) and intensity > 0):
        raise CemsimError(f"open_loop_rms: the disturbance intensity must be a finite number > 0 (V^2 s), "
                          f"got {intensity!r}")
    modes = solve_modes(structure) if modes is None else modes
    plant = plant_from_modes(modes, identified=identified)
    unit = _los_rms(plant, 1.0, filter_order)  # the RMS goes as the square root of the intensity
    step = on_step if on_step is not None else (lambda: None)
    step()
    if calibrated:
        key, target = CALIBRATION_TARGET
        intensity = (target / unit[key]) ** 2
    rms = {k: float(v * np.sqrt(intensity)) for k, v in unit.items()}
    out = {"rms_arcsec": rms, "disturbance_intensity": float(intensity), "calibrated": calibrated,
           "calibration": f"{CALIBRATION_TARGET[0]} = {CALIBRATION_TARGET[1]} arc-sec (Table 3.1)" if calibrated
           else None,
           "report": {"table_3_1": TABLE_3_1, "table_4_17": TABLE_4_17},
           "ratio_to_table_3_1": {k: rms[k] / TABLE_3_1["predicted"][k] for k in KEYS}, "damped": None,
           "fitted_ratios": fitted_ratios(structure)}
    if damped:
        dplant = damped_plant(structure, layout=damped, inherent=identified, undamped_modes=modes, form=form)
        step()
        drms = _los_rms(dplant, intensity, filter_order)
        step()
        out["damped"] = {"layout": damped, "form": form, "rms_arcsec": drms,
                         "ratio_to_table_4_17": {k: drms[k] / TABLE_4_17["predicted_damped"][k] for k in KEYS},
                         "reduction": {k: 1.0 - drms[k] / rms[k] for k in KEYS}}
    return out
