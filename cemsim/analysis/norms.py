"""H2 and H-infinity norms of LTI systems (python-control), with the checks python-control leaves out."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl

from cemsim.analysis._common import AnalysisError, UnstableSystemError, spectral_abscissa

__all__ = ["h2_norm", "hinf_norm"]


def _ss(sys):
    import control

    if not isinstance(sys, control.LTI):
        raise AnalysisError(f"expected a python-control system, got {type(sys).__name__}")
    if isinstance(sys, control.FrequencyResponseData):
        raise AnalysisError("norms need a state-space or transfer-function system, not frequency data")
    ss = control.ss(sys)
    dt = (float(ss.dt) if ss.dt is not True else 1.0) if ss.isdtime(strict=True) else None
    return ss, dt


def _require_stable(ss, dt, what):
    if ss.nstates and spectral_abscissa(np.linalg.eigvals(ss.A), dt) >= 0.0:
        raise UnstableSystemError(f"{what} is defined for stable systems only; this one has a pole at or beyond "
                                  "the stability boundary")


def h2_norm(sys, *, rtol=1e-6):
    """H2 norm: sqrt(trace(C P C^T)) (+ trace(D D^T) in discrete time), P the controllability Gramian.

    Computed with python-control's :func:`control.norm` and checked against an independent Lyapunov
    solution (scipy); the two must agree to ``rtol``.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Stable system, continuous or discrete (sampling time dt, s).
    rtol : float
        Agreement required between the two routes.

    Returns
    -------
    float
        ||G||_2 (units of output per unit input per sqrt(Hz-like unit); for a continuous system the square root
        of the summed mean-square responses of all outputs to unit-intensity white noise on every input).
        ``inf`` for a continuous system with D != 0 (not strictly proper).

    Raises
    ------
    UnstableSystemError
        If the system is not asymptotically stable.

    Examples
    --------
    >>> import control
    >>> round(h2_norm(control.ss(-2.0, 1.0, 3.0, 0.0)), 12)  # sqrt(b^2 c^2 / (2 a))
    1.5
    """
    import control

    ss, dt = _ss(sys)
    _require_stable(ss, dt, "the H2 norm")
    A, B, C, D = (np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C, ss.D))
    if dt is None and np.any(D != 0.0):
        return np.inf
    if ss.nstates == 0:
        own = float(np.sqrt(np.sum(D**2))) if dt is not None else 0.0
    elif dt is None:
        P = sl.solve_continuous_lyapunov(A, -B @ B.T)
        own = float(np.sqrt(max(np.trace(C @ P @ C.T), 0.0)))
    else:
        P = sl.solve_discrete_lyapunov(A, B @ B.T)
        own = float(np.sqrt(max(np.trace(C @ P @ C.T + D @ D.T), 0.0)))
    value = float(control.norm(ss, p=2, print_warning=False))
    if not np.isclose(value, own, rtol=rtol, atol=1e-14 * max(own, 1.0)):
        raise AnalysisError(f"H2 norm: python-control gives {value!r}, the Lyapunov route {own!r}")
    return value


def hinf_norm(sys, *, return_frequency=False, n_check=400, rtol=1e-6):
    """H-infinity norm: sup over frequency of sigma_max(G(j omega)) (python-control ``linfnorm``, slycot ab13dd).

    Checked: the system must be stable; sigma_max at the returned peak frequency must equal the norm to
    ``rtol``; and on a logarithmic grid of ``n_check`` frequencies spanning the system's poles no sigma_max
    may exceed it (by more than ``rtol``).

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Stable system, continuous or discrete.
    return_frequency : bool
        Also return the peak frequency, rad/s.
    n_check : int
        Frequencies of the check grid.
    rtol : float
        Relative tolerance of the checks.

    Returns
    -------
    float, or (float, float)
        ||G||_inf (output units per input unit), and the frequency of the peak in rad/s.

    Examples
    --------
    >>> import control
    >>> round(hinf_norm(control.ss(-2.0, 1.0, 3.0, 0.0)), 9)  # |c b / a| at DC
    1.5
    """
    import control

    ss, dt = _ss(sys)
    _require_stable(ss, dt, "the H-infinity norm")
    peak, omega_peak = control.linfnorm(ss)
    peak, omega_peak = float(peak), float(omega_peak)

    def sigma_max(omega):
        points = np.exp(1j * omega * dt) if dt is not None else 1j * omega
        values = np.moveaxis(np.asarray(ss(points, squeeze=False)), -1, 0)
        return np.linalg.norm(values, ord=2, axis=(1, 2))

    if np.isfinite(omega_peak):
        at_peak = float(sigma_max(np.array([omega_peak]))[0])
        if not np.isclose(at_peak, peak, rtol=rtol, atol=1e-300):
            raise AnalysisError(f"H-infinity norm {peak!r} but sigma_max {at_peak!r} at its frequency {omega_peak}")
    if ss.nstates:
        poles = np.linalg.eigvals(ss.A).astype(complex)
        with np.errstate(divide="ignore"):  # a pole at z = 0 has no continuous equivalent
            s = np.abs(np.log(poles)) / dt if dt is not None else np.abs(poles)  # |s| = |ln z| / dt
        s = s[np.isfinite(s) & (s > 0)]
        lo = 0.1 * (s.min() if s.size else 1.0)
        hi = 10.0 * (s.max() if s.size else 1.0)
        if dt is not None:
            hi = min(hi, np.pi / dt)
        grid = np.concatenate(([0.0], np.geomspace(lo, hi, n_check)))
        worst = float(np.max(sigma_max(grid)))
        if worst > peak * (1.0 + rtol) + 1e-300:
            raise AnalysisError(f"H-infinity norm {peak!r} is below sigma_max {worst!r} found on a check grid")
    return (peak, omega_peak) if return_frequency else peak
