"""Modal identification from test data: frequency responses by spectral estimation, the Eigensystem Realization
Algorithm (ERA, Juang & Pappa 1985; report §2.2.7, ref. [10]).

The report identified its closed-loop damping (Table 3.7, §3.3.5) by ERA from closed-loop MIMO frequency response
data. Here: the H1 estimate of the frequency responses from a random test (:func:`h1_frf`, Welch cross spectra of
scipy), its inverse FFT as the pulse response (Markov parameters, :func:`frf_markov`), and ERA on a block Hankel
matrix of those (:func:`era`), whose poles give frequencies and damping ratios (:func:`era_modes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["EraModes", "era", "era_modes", "frf_markov", "h1_frf"]

#: Default Hankel matrix size of :func:`era`, rows and columns, per state of the order (the usual 5-10). Measured:
#: three modes of 0.2-0.35 % damping at 350 Hz from exact Markov parameters, order 6: damping within 6e-8
#: (relative) at 10 times the order, 1.7e-2 at 4 times; 12 blocks (the earlier default) left a frequency 5.9 % off
#: and a damping of the wrong sign. Two modes from the H1 estimate of a random test: 1.8 / 3.1 % at 10 / 20 times,
#: 16 % with the whole record (the later Markov parameters are leakage and noise).
HANKEL_PER_ORDER = 10


def h1_frf(u, y, fs, nperseg):
    """H1 estimate of the frequency responses from inputs ``u`` (n, m) to outputs ``y`` (n, p).

    H1(f) = S_yu(f) S_uu(f)^-1 from Welch-averaged (Hann, 50 % overlap) cross spectra.

    Returns
    -------
    (f, H)
        Frequencies (Hz, 0 ... fs/2) and responses (n_f, p, m).
    """
    import scipy.signal as sg

    u, y = np.atleast_2d(np.asarray(u, float)), np.atleast_2d(np.asarray(y, float))
    if u.shape[0] != y.shape[0]:
        raise CemsimError(f"inputs and outputs must have the same number of samples ({u.shape[0]} != {y.shape[0]})")
    if nperseg > u.shape[0]:
        raise CemsimError(f"nperseg {nperseg} is longer than the record ({u.shape[0]} samples)")
    m, p = u.shape[1], y.shape[1]
    segments = (u.shape[0] - nperseg) // (nperseg // 2) + 1
    if segments < m:
        raise CemsimError(f"an H1 estimate of {m} inputs needs at least {m} Welch segments; {segments} segments of "
                          f"{nperseg} samples fit in the {u.shape[0]}-sample record")
    kw = dict(fs=fs, nperseg=nperseg)
    f = sg.csd(u[:, 0], u[:, 0], **kw)[0]
    # scipy: csd(a, b) = E[conj(A) B]; Guu[i, j] = E[U_i conj(U_j)], Gyu[i, j] = E[Y_i conj(U_j)]; H Guu = Gyu
    Guu = np.empty((f.size, m, m), complex)
    Gyu = np.empty((f.size, p, m), complex)
    for j in range(m):
        for i in range(m):
            Guu[:, i, j] = sg.csd(u[:, j], u[:, i], **kw)[1]
        for i in range(p):
            Gyu[:, i, j] = sg.csd(u[:, j], y[:, i], **kw)[1]
    try:
        H = np.linalg.solve(np.transpose(Guu, (0, 2, 1)), np.transpose(Gyu, (0, 2, 1)))
    except np.linalg.LinAlgError:
        raise CemsimError(f"the inputs' cross-spectral matrix is singular ({segments} Welch segments of {nperseg} "
                          f"samples for {m} inputs): the inputs are not independent, or the record is too "
                          "short") from None
    return f, np.transpose(H, (0, 2, 1))


def frf_markov(H):
    """Markov parameters (pulse response, (n, p, m)) of a discrete system from its responses on the FFT grid
    0 ... fs/2 (as :func:`h1_frf` returns with an even ``nperseg``)."""
    H = np.asarray(H, complex)
    n = 2 * (H.shape[0] - 1)
    return np.fft.irfft(H, n=n, axis=0)


def era(markov, order, rows=None, cols=None):
    """Eigensystem Realization Algorithm: a discrete realization (A, B, C) of ``order`` from Markov parameters.

    Parameters
    ----------
    markov : ndarray (n, p, m)
        Y_0 (feedthrough, unused), Y_1, Y_2, ... of the pulse response.
    order : int
        Model order (states) kept from the Hankel matrix's singular values; at most the matrix's numerical rank
        (noise-free data of fewer states), which ``A.shape[0]`` returns.
    rows, cols : int, optional
        Block rows and columns of the Hankel matrix (default: :data:`HANKEL_PER_ORDER` times ``order`` rows and
        columns, as far as the Markov parameters allow, at least what ``order`` needs).

    Returns
    -------
    (A, B, C, sigma)
        Realization and the Hankel singular values (to judge the order).
    """
    if not (isinstance(order, (int, np.integer)) and order >= 1):
        raise CemsimError(f"ERA order must be a whole number of states >= 1, got {order!r}")
    Y = np.asarray(markov, float)
    if Y.ndim != 3:
        raise CemsimError(f"Markov parameters must have shape (n, p, m), got {Y.shape}")
    n, p, m = Y.shape
    # default: Hankel rows and columns about HANKEL_PER_ORDER times the order, as far as the data holds,
    # at least what the order needs
    rows = rows or max(int(np.ceil(2 * order / p)), min(int(np.ceil(HANKEL_PER_ORDER * order / p)), (n - 2) // 2))
    cols = cols or max(int(np.ceil(2 * order / m)), min(int(np.ceil(HANKEL_PER_ORDER * order / m)), n - 2 - rows))
    if rows + cols + 1 > n:
        raise CemsimError(f"ERA needs {rows + cols + 1} Markov parameters for {rows} x {cols} blocks, got {n}")
    if order > min(rows * p, cols * m):
        raise CemsimError(f"ERA order {order} exceeds the Hankel matrix rank bound {min(rows * p, cols * m)}")
    H0 = np.empty((rows * p, cols * m))
    H1 = np.empty_like(H0)
    for i in range(rows):
        for j in range(cols):
            H0[i * p:(i + 1) * p, j * m:(j + 1) * m] = Y[1 + i + j]
            H1[i * p:(i + 1) * p, j * m:(j + 1) * m] = Y[2 + i + j]
    U, s, Vt = np.linalg.svd(H0, full_matrices=False)
    rank = int(np.sum(s > s[0] * max(H0.shape) * np.finfo(float).eps)) if s[0] > 0 else 0
    if rank == 0:
        raise CemsimError("ERA: the Markov parameters are all zero (rank 0): there is no response to realize")
    order = min(order, rank)  # noise-free data of fewer states: the rest of the singular values are round-off
    U, sk, Vt = U[:, :order], s[:order], Vt[:order]
    r = 1.0 / np.sqrt(sk)
    A = (r[:, None] * (U.T @ H1 @ Vt.T)) * r[None, :]
    B = (np.sqrt(sk)[:, None] * Vt)[:, :m]
    C = (U * np.sqrt(sk)[None, :])[:p]
    return A, B, C, s


@dataclass(frozen=True)
class EraModes:
    """Modes of an identified discrete model, sorted by frequency (Im s > 0).

    Attributes
    ----------
    freq_hz, zeta : ndarray
        Natural frequency (Hz) and damping ratio of each mode (zeta < 0: an unstable identified pole).
    peak : ndarray
        The mode's contribution to the peak of the identified responses, ||C v|| ||w B|| / |1 - |z|| (the units
        of the data).
    order : int
        The order realized (the one asked for, or the data's rank if that is lower).
    residue : ndarray, optional
        ||C v|| ||w B||, the mode's size in the pulse response whatever its damping: small for computational modes
        that fit noise (what :meth:`match` judges significance by; ``peak`` when not given).
    """

    freq_hz: np.ndarray
    zeta: np.ndarray
    peak: np.ndarray
    order: int
    residue: np.ndarray = None

    def match(self, model_modes, window=0.15, significance=0.01):
        """The identified mode for each model mode, one to one: list of (frequency Hz, damping ratio), (nan, nan)
        where none qualifies.

        ``model_modes``: (frequency Hz, damping ratio) pairs, e.g. a model's loop poles. Candidates for a model mode
        are the stable identified modes within ``window`` (relative) of its frequency whose ``residue`` is at least
        ``significance`` times the largest among them (computational modes that fit noise fall out; the residue,
        not the peak, so that a heavily damped mode beside a lightly damped one counts); of those, the
        assignment minimizes the total s-plane distance |s_id - s_model| / |s_model| (scipy's
        ``linear_sum_assignment``), so one identified pole is never reported for two modes and a strong
        neighbour does not win over the pole that sits on the model's.
        """
        from scipy.optimize import linear_sum_assignment

        model = [(float(f), float(z)) for f, z in model_modes]
        if not model or not self.freq_hz.size:
            return [(np.nan, np.nan)] * len(model)

        def s_plane(f, z):
            w = 2 * np.pi * np.asarray(f, float)
            z = np.asarray(z, float)
            return w * (-z + 1j * np.sqrt(np.maximum(1.0 - z * z, 0.0)))

        s_id = s_plane(self.freq_hz, self.zeta)
        size = self.peak if self.residue is None else self.residue
        cost = np.full((len(model), self.freq_hz.size), np.inf)
        for i, (f, z) in enumerate(model):
            # stable: zeta > -1e-9 (an undamped pole of exact data may come out with either sign of round-off)
            near = (np.abs(np.log(self.freq_hz / f)) <= np.log1p(window)) & (self.zeta > -1e-9)
            if near.any():
                near &= size >= significance * size[near].max()
            s_m = s_plane(f, z)
            cost[i, near] = np.abs(s_id[near] - s_m) / abs(s_m)
        big = 1e6  # linear_sum_assignment needs finite costs: an impossible pair costs more than any real one
        r, c = linear_sum_assignment(np.where(np.isfinite(cost), cost, big))
        out = [(np.nan, np.nan)] * len(model)
        for i, k in zip(r, c):
            if np.isfinite(cost[i, k]):
                out[i] = (float(self.freq_hz[k]), float(self.zeta[k]))
        return out


def era_modes(markov, dt, order, rows=None, cols=None):
    """ERA realization (:func:`era`) and its oscillatory modes: s = log(z)/dt, f = |s|/2 pi, zeta = -Re s/|s|."""
    A, B, C, _ = era(markov, order, rows, cols)
    order = A.shape[0]
    z, V = np.linalg.eig(A)
    W = np.linalg.solve(V, B)
    keep = (np.abs(z) > 0) & (z.imag > 1e-9)
    z, residue = z[keep], (np.linalg.norm(C @ V, axis=0) * np.linalg.norm(W, axis=1))[keep]
    peak = residue / np.maximum(np.abs(1.0 - np.abs(z)), 1e-12)  # an unstable pole is not ranked above all others
    s = np.log(z) / dt
    f = np.abs(s) / (2 * np.pi)
    zeta = -s.real / np.abs(s)
    k = np.argsort(f)
    return EraModes(f[k], zeta[k], peak[k], int(order), residue[k])
