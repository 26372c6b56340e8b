"""Covariance (Lyapunov) RMS responses to band-limited white noise (the report's ``scovar``, Table 3.1).

The report's disturbances are zero-mean Gaussian random thruster commands in the 1-10 Hz band with equal
intensity on all thrusters. Here the band is an explicit shaping filter, :func:`band_limited_noise_filter`,
a state-space object that time simulations can drive with the same white noise, so that a covariance
prediction and a simulation describe the same random process.

Conventions
-----------
- Discrete time (sampling time dt): the white sequence w[k] has covariance E[w w^T] = W (``noise_intensity``).
- Continuous time: E[w(t) w(tau)^T] = W delta(t - tau), W the (two-sided) spectral intensity.
- A ZOH-sampled piecewise-constant white sequence of covariance W/dt approximates continuous white noise of
  intensity W for dynamics slow against the sampling rate (:func:`discrete_noise_covariance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
import scipy.signal as ss_signal

from cemsim.analysis._common import AnalysisError, UnstableSystemError, spectral_abscissa

__all__ = [
    "CovarianceResult",
    "band_limited_noise_filter",
    "covariance_rms",
    "discrete_noise_covariance",
    "white_noise",
]


def _sections_to_state_space(sections, dt):
    """Series connection of second-order sections (rows b0 b1 b2 a0 a1 a2) as one SISO state-space system."""
    import control

    total = None
    for row in np.atleast_2d(sections):
        b, a = row[:3], row[3:]
        # drop leading zeros of both polynomials consistently (first-order or analog sections)
        while a.size > 1 and a[0] == 0.0 and b[0] == 0.0:
            a, b = a[1:], b[1:]
        b = np.trim_zeros(b, "f") if np.any(b) else np.zeros(1)  # exact leading zeros (analog sections)
        A, B, C, D = ss_signal.tf2ss(b, a)
        section = control.ss(A, B, C, D, dt) if dt is not None else control.ss(A, B, C, D)
        total = section if total is None else control.series(total, section)
    return total


def band_limited_noise_filter(f_lo, f_hi, order=4, fs=None, *, n_channels=1, name="noise_filter"):
    """Butterworth band-pass shaping filter as a state-space system built from second-order sections.

    Parameters
    ----------
    f_lo, f_hi : float
        Band edges (-3 dB), Hz (the report's disturbances: 1 and 10 Hz).
    order : int
        Order of the Butterworth prototype; the band-pass has 2 * order poles.
    fs : float or None
        Sampling rate, Hz, for a discrete filter (sampling time 1/fs, designed by the bilinear transform with
        scipy's pre-warping of the edges); None for a continuous filter (edges in rad/s internally).
    n_channels : int
        Number of independent, identical channels (a block-diagonal MIMO filter), e.g. 8 thrusters.
    name : str
        System name; the signals are named ``white_1..n`` (inputs) and ``shaped_1..n`` (outputs).

    Returns
    -------
    control.StateSpace
        Unit passband gain, n_channels inputs and outputs, 2 * order * n_channels states.

    Examples
    --------
    >>> import numpy as np
    >>> flt = band_limited_noise_filter(1.0, 10.0, order=2, fs=350.0)
    >>> flt.nstates, round(float(abs(flt(np.exp(2j * np.pi * np.sqrt(10.0) / 350.0)))), 6)
    (4, 1.0)
    """
    import control

    if not 0.0 < f_lo < f_hi:
        raise AnalysisError(f"need 0 < f_lo < f_hi, got {f_lo}, {f_hi}")
    if fs is not None and f_hi >= fs / 2.0:
        raise AnalysisError(f"f_hi = {f_hi} Hz must be below the Nyquist frequency {fs / 2.0} Hz")
    if fs is None:
        z, p, k = ss_signal.butter(order, [2 * np.pi * f_lo, 2 * np.pi * f_hi], btype="bandpass", analog=True,
                                   output="zpk")
        sections = ss_signal.zpk2sos(z, p, k, analog=True)
        single = _sections_to_state_space(sections, None)
    else:
        sections = ss_signal.butter(order, [f_lo, f_hi], btype="bandpass", fs=fs, output="sos")
        single = _sections_to_state_space(sections, 1.0 / fs)
    blocks = [single] * n_channels
    flt = control.append(*blocks) if n_channels > 1 else single
    A, B, C, D = flt.A, flt.B, flt.C, flt.D
    kwargs = {"inputs": [f"white_{i + 1}" for i in range(n_channels)],
              "outputs": [f"shaped_{i + 1}" for i in range(n_channels)], "name": name}
    return control.ss(A, B, C, D, 1.0 / fs, **kwargs) if fs is not None else control.ss(A, B, C, D, **kwargs)


def _intensity_matrix(noise_intensity, n_inputs):
    W = np.asarray(noise_intensity, dtype=float)
    if W.ndim == 0:
        W = W * np.eye(n_inputs)
    elif W.ndim == 1:
        W = np.diag(W)
    if W.shape != (n_inputs, n_inputs):
        raise AnalysisError(f"noise intensity must be scalar, length {n_inputs} or {n_inputs} x {n_inputs}")
    if not np.allclose(W, W.T) or np.min(np.linalg.eigvalsh(0.5 * (W + W.T))) < -1e-12 * max(np.abs(W).max(), 1):
        raise AnalysisError("noise intensity must be symmetric positive semidefinite")
    return 0.5 * (W + W.T)


def discrete_noise_covariance(noise_intensity, dt):
    """Covariance W/dt of a sampled white sequence standing in for continuous white noise of intensity W.

    Exact in the limit of dynamics slow against 1/dt (held constant over each sample by a ZOH).
    """
    return np.asarray(noise_intensity, dtype=float) / float(dt)


def white_noise(n_samples, noise_intensity, n_inputs=None, *, rng=None):
    """Zero-mean Gaussian white sequence of covariance W, shape (n_samples, n_inputs).

    Parameters
    ----------
    n_samples : int
    noise_intensity : float, array (n,) or (n, n)
        Covariance W (scalar: equal, independent on all inputs).
    n_inputs : int or None
        Needed with a scalar intensity.
    rng : numpy.random.Generator, int or None
        Generator or seed.
    """
    W = np.asarray(noise_intensity, dtype=float)
    n = n_inputs if n_inputs is not None else (W.shape[0] if W.ndim else 1)
    W = _intensity_matrix(W, n)
    if isinstance(rng, bool) or (isinstance(rng, (int, np.integer)) and rng < 0) or not (
            rng is None or isinstance(rng, (int, np.integer, np.random.Generator))):
        raise AnalysisError(f"white_noise: the seed must be None, an integer >= 0 or a numpy Generator, got {rng!r}")
    rng = np.random.default_rng(rng)
    factor = np.linalg.cholesky(W + 1e-300 * np.eye(n)) if np.any(W) else np.zeros((n, n))
    return rng.standard_normal((int(n_samples), n)) @ factor.T


@dataclass(frozen=True)
class CovarianceResult:
    """Steady-state covariance of a system's outputs under white noise.

    Attributes
    ----------
    rms : ndarray, shape (n_outputs,)
        RMS of each output (output units), sqrt of the diagonal of ``output_covariance``.
    output_covariance : ndarray, shape (n_outputs, n_outputs)
        Y = C X C^T + D W D^T (discrete) or C X C^T (continuous, D = 0).
    state_covariance : ndarray, shape (n_states, n_states)
        X from the Lyapunov equation.
    output_labels : tuple of str
        Output signal names (from the system).
    dt : float or None
        Sampling time, s (None: continuous).
    system : control.StateSpace
        The system actually analysed (plant in series with the shaping filter, if one was given).
    filter_states : int
        Number of shaping-filter states, which come first in ``system`` (0 without a filter).
    """

    rms: np.ndarray
    output_covariance: np.ndarray
    state_covariance: np.ndarray
    output_labels: tuple
    dt: float | None
    system: object
    filter_states: int = 0

    def contributions(self, groups):
        """Share of each output's variance carried by groups of the analysed system's states.

        With y_i = c_i x, var(y_i) = c_i X c_i^T = sum_g c_i[g] X[g, :] c_i^T: the contribution of a group g
        of states is c_i[g] X[g, :] c_i^T / var(y_i). Over a partition of the states the shares sum to one;
        a share can be negative when the group's response is out of phase with the rest (cross terms).
        For a modal plant, group the displacement and velocity states of each mode: the share of a
        well-separated lightly damped mode is close to the variance it gives alone over the total.

        Parameters
        ----------
        groups : dict
            name -> state indices of the system given to :func:`covariance_rms` (before the shaping filter,
            whose states come first in the analysed series system).

        Returns
        -------
        dict
            name -> array (n_outputs,) of variance shares (continuous systems; D = 0).
        """
        if self.dt is not None:
            raise AnalysisError("variance contributions are defined here for continuous systems (no D W D^T term)")
        C = np.asarray(self.system.C, dtype=float)
        X = self.state_covariance
        total = np.einsum("ij,jk,ik->i", C, X, C)
        total = np.where(total > 0, total, 1.0)
        out = {}
        for name, idx in groups.items():
            idx = self.filter_states + np.asarray(idx, dtype=int)
            out[name] = np.einsum("ij,jk,ik->i", C[:, idx], X[idx, :], C) / total
        return out

    def rms_of(self, label):
        """RMS of the output named ``label``."""
        return float(self.rms[self.output_labels.index(label)])


def covariance_rms(sys, noise_intensity, *, shaping_filter=None):
    """RMS responses from the (discrete or continuous) Lyapunov equation, white noise on every input.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Stable LTI system from the disturbance inputs to the outputs of interest (e.g. thrusters -> LOS).
    noise_intensity : float, array (m,) or (m, m)
        W of the white noise (see the module conventions); a scalar means equal, independent intensity on all
        inputs. With a shaping filter, the intensity of the filter's white inputs.
    shaping_filter : control.StateSpace or None
        Filter placed before ``sys`` (e.g. :func:`band_limited_noise_filter`). A single-channel filter is
        applied to every input of ``sys`` independently. It must have the same sampling time as ``sys``.

    Returns
    -------
    CovarianceResult

    Notes
    -----
    Discrete: X = A X A^T + B W B^T; continuous: A X + X A^T + B W B^T = 0, which needs D = 0 (white noise
    through a feedthrough has infinite variance).
    """
    import control

    system = control.ss(sys)
    if shaping_filter is not None:
        flt = control.ss(shaping_filter)
        if flt.noutputs == 1 and system.ninputs > 1:
            flt = control.append(*([flt] * system.ninputs))
        if flt.noutputs != system.ninputs:
            raise AnalysisError(f"shaping filter has {flt.noutputs} outputs, the system {system.ninputs} inputs")
        if bool(flt.isdtime(strict=True)) != bool(system.isdtime(strict=True)) or (
            system.isdtime(strict=True) and not np.isclose(float(flt.dt), float(system.dt))
        ):
            raise AnalysisError(f"shaping filter sampling time {flt.dt} differs from the system's {system.dt}")
        labels = tuple(system.output_labels)
        n_filter = flt.nstates
        system = control.series(flt, system)  # states [filter, system] (python-control's series)
    else:
        labels = tuple(system.output_labels)
        n_filter = 0
    dt = (float(system.dt) if system.dt is not True else 1.0) if system.isdtime(strict=True) else None
    A, B, C, D = (np.asarray(x, dtype=float) for x in (system.A, system.B, system.C, system.D))
    W = _intensity_matrix(noise_intensity, system.ninputs)
    if system.nstates and spectral_abscissa(np.linalg.eigvals(A), dt) >= 0.0:
        raise UnstableSystemError("covariance analysis needs a stable system")
    # diagonal similarity balancing (scipy matrix_balance, no permutation): the Lyapunov solution of a lightly
    # damped structure with 0.1-30 Hz modes and filter states is otherwise accurate to only ~4e-4 and depends
    # on the BLAS thread count; balanced it agrees with an eigenvector route to 1e-10 (tests/test_analysis.py).
    # The output covariance is invariant: A' = S^-1 A S, B' = S^-1 B, C' = C S.
    if system.nstates:
        _, (scale, _) = sl.matrix_balance(A, permute=False, separate=True)
        A = A / scale[:, None] * scale[None, :]
        B = B / scale[:, None]
        C = C * scale[None, :]
    else:
        scale = np.ones(0)
    Q = B @ W @ B.T
    if dt is None:
        if np.any(D @ W @ D.T != 0.0):
            raise AnalysisError("continuous white noise through a feedthrough D has infinite variance")
        X = sl.solve_continuous_lyapunov(A, -Q) if system.nstates else np.zeros((0, 0))
        Y = C @ X @ C.T
    else:
        X = sl.solve_discrete_lyapunov(A, Q) if system.nstates else np.zeros((0, 0))
        Y = C @ X @ C.T + D @ W @ D.T
    X = 0.5 * (X + X.T) * scale[:, None] * scale[None, :]  # back to the original state coordinates
    Y = 0.5 * (Y + Y.T)
    return CovarianceResult(np.sqrt(np.clip(np.diag(Y), 0.0, None)), Y, X, labels, dt, system, n_filter)
