"""Shared helpers of the analysis package: frequency-response evaluation, stability tests, lazy pyplot."""

from __future__ import annotations

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["AnalysisError", "UnstableSystemError", "frequency_response_array", "poles_of", "spectral_abscissa"]

_TWO_PI = 2.0 * np.pi


class AnalysisError(CemsimError, ValueError):
    """An analysis was asked of data it is not defined for (shapes, missing frequencies, bad options)."""


class UnstableSystemError(AnalysisError):
    """A norm or covariance was asked of an unstable system (it is not defined there)."""


def _is_lti(obj):
    try:
        import control
    except ImportError:  # pragma: no cover - optional dependency
        return False
    return isinstance(obj, control.LTI)


def frequency_response_array(data, omega=None, *, name="response"):
    """Frequency response as a complex array of shape (n_freq, n_outputs, n_inputs).

    Parameters
    ----------
    data : array_like or control.LTI
        Either an array already of shape (n_freq, p, m) (or (n_freq,) for a SISO response), or a
        python-control ``StateSpace``/``TransferFunction``/``FrequencyResponseData``. A continuous system
        is evaluated at s = j*omega, a discrete one (sampling time dt, s) at z = exp(j*omega*dt).
    omega : array_like or None
        Frequencies, rad/s. Needed for LTI systems (an FRD object supplies its own when None).
    name : str
        Used in error messages.

    Returns
    -------
    response : ndarray, complex, shape (n_freq, p, m)
    omega : ndarray or None
        The frequencies (rad/s) the response belongs to (None if an array was passed without them).
    """
    if _is_lti(data):
        import control

        if omega is None:
            if isinstance(data, control.FrequencyResponseData):
                omega = np.asarray(data.omega, dtype=float)
                return np.moveaxis(np.asarray(data.fresp), -1, 0).astype(complex), omega
            raise AnalysisError(f"{name}: a frequency vector omega (rad/s) is needed to evaluate an LTI system")
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if data.isdtime(strict=True):
            dt = float(data.dt) if data.dt is not True else 1.0
            points = np.exp(1j * omega * dt)
        else:
            points = 1j * omega
        values = np.asarray(data(points, squeeze=False))  # (p, m, n_freq)
        return np.moveaxis(values, -1, 0).astype(complex), omega
    array = np.asarray(data, dtype=complex)
    if array.ndim == 1:
        array = array[:, None, None]
    if array.ndim != 3:
        raise AnalysisError(f"{name}: expected an array of shape (n_freq, n_outputs, n_inputs), got {array.shape}")
    if omega is not None:
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        if omega.shape[0] != array.shape[0]:
            raise AnalysisError(f"{name}: {array.shape[0]} responses but {omega.shape[0]} frequencies")
    return array, omega


def poles_of(system, dt=None):
    """Poles of an LTI system or eigenvalues of a square state matrix, and the sampling time (None: continuous)."""
    if _is_lti(system):
        poles = np.asarray(system.poles(), dtype=complex)
        if system.isdtime(strict=True):
            dt = float(system.dt) if system.dt is not True else 1.0
        else:
            dt = None
        return poles, dt
    A = np.asarray(system, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise AnalysisError(f"expected an LTI system or a square state matrix, got shape {A.shape}")
    return np.linalg.eigvals(A).astype(complex), dt


def continuous_equivalent_poles(poles, dt):
    """s-plane poles (1/s) of z-plane poles, s = log(z)/dt; returned unchanged when dt is None."""
    poles = np.asarray(poles, dtype=complex)
    if dt is None:
        return poles
    with np.errstate(divide="ignore", invalid="ignore"):  # z = 0 (pure delays) maps to -inf
        return np.log(poles) / dt


def spectral_abscissa(poles, dt=None):
    """Largest real part of the s-plane poles (discrete poles mapped by s = log(z)/dt), 1/s.

    Negative means asymptotically stable; the same scale serves continuous and discrete systems.
    """
    poles = np.asarray(poles, dtype=complex)
    if poles.size == 0:
        return -np.inf
    if dt is None:
        return float(np.max(poles.real))
    return float(np.log(np.max(np.abs(poles))) / dt)


def pyplot():
    """matplotlib.pyplot, imported on first use."""
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise RuntimeError("plotting needs matplotlib: pip install matplotlib") from exc
    return plt


def to_hz(omega):
    return None if omega is None else np.asarray(omega) / _TWO_PI
