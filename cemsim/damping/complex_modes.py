"""The exact check of MSE predictions: complex eigenvalues with frequency-dependent damper stiffness.

Beyond the report: for each mode, every damped strut gets its complex stiffness k(f) (1 + i eta(f))
evaluated at the mode's own frequency, the complex eigenproblem

    (K_R + i K_I) phi = lambda M phi,   K_R = K_e + K_g with the dampers at k(f), K_I = sum eta k(f) n n^T

is solved near the mode (shift-invert, a few eigenpairs around MSE's complex eigenvalue; the one whose shape is
the MSE mode's is followed), and the frequency is updated until it is self-consistent. With
lambda = omega^2 (1 + i eta_mode) the equivalent viscous damping ratio is zeta = Im(lambda) / (2 Re(lambda))
and the natural frequency sqrt(Re lambda) / 2 pi. MSE (eq. 4.19) is the first-order perturbation of this
problem about the real modes; the two agree when the damping is light and the modes well separated.

A property source with an analytic law (``analytic = True`` and ``complex_stiffness_at(type, s)``, e.g.
:class:`cemsim.damping.adf.PronyProperties`) is evaluated at the complex pole itself, s = i sqrt(lambda), instead of at
the real frequency: the iteration then converges to the true pole of the causal law (the roots of
s^2 M + K(s) = 0), and the damping and frequency reported are the pole's, zeta = -Re s / |s| and |s| / 2 pi, as the
ADF plant reports them. Band tables have no continuation off the real axis and keep the real-frequency definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from cemsim.modal import mac
from cemsim.structure.assembly import axial_stiffness_matrix

__all__ = ["ExactDamping", "exact_damping"]

_TWO_PI = 2.0 * np.pi
#: eigenpairs found near each mode's eigenvalue at every step of the exact check (the cluster it may sit in)
_NEAR = 6


def _real_shape(vec):
    """The real shape of a complex mode: rotated so that its largest component is real."""
    return np.real(vec * np.exp(-1j * np.angle(vec[np.argmax(abs(vec))])))


@dataclass(frozen=True)
class ExactDamping:
    """Per system mode of an MSE result: the self-consistent complex-mode frequency and damping."""

    freq_hz: np.ndarray
    damping_pct: np.ndarray
    iterations: np.ndarray
    mac: np.ndarray  # MAC of the complex mode (real part) with the MSE mode
    eigenvalues: np.ndarray = None  # complex lambda = omega^2 (1 + i eta)
    vectors: np.ndarray = None  # (ndof, n) complex mode shapes, psi^T M psi = 1 (unconjugated)

    #: below this MAC the iteration has moved to a neighbouring mode of a close pair: not resolved
    RESOLVED_MAC = 0.9

    @property
    def resolved(self):
        """True where the complex mode is the MSE mode (MAC >= RESOLVED_MAC)."""
        return self.mac >= self.RESOLVED_MAC

    def as_rows(self):
        return [{"freq_hz": float(f), "damping_pct": float(z), "iterations": int(i), "mac": float(m),
                 "resolved": bool(m >= self.RESOLVED_MAC)}
                for f, z, i, m in zip(self.freq_hz, self.damping_pct, self.iterations, self.mac)]


def exact_damping(structure, result, properties, indices=None, tolerance=1e-6, max_iterations=12):
    """Exact complex-mode damping of the system modes of an :class:`~cemsim.damping.mse.MseResult`.

    Parameters
    ----------
    structure : StructuralModel
        The undamped structure the MSE result was computed from.
    result : MseResult
    properties : DamperProperties
        Provides ``at_frequency(type, f_hz)``; the complex stiffness is evaluated at each mode's own
        frequency and iterated to self-consistency (relative ``tolerance`` on the frequency).
    indices : sequence of int, optional
        1-based system modes to check (default: all).

    Returns
    -------
    ExactDamping
    """
    from cemsim.damping.mse import unit_factors

    idx = result.damper_index
    types = result.damper_types
    k_unit, eta_unit = unit_factors(properties, len(idx))
    base_k = structure.layout.member_stiffness[idx]
    K0 = (structure.K - axial_stiffness_matrix(structure.layout, structure.xyz, idx, base_k)).tocsc()
    M = structure.M.tocsc()
    rows = result.rows if indices is None else [result.rows[i - 1] for i in indices]
    freq, zeta, its, macs, lams, vecs = [], [], [], [], [], []
    analytic = bool(getattr(properties, "analytic", False))
    for row in rows:
        phi_ref = result.mode_shape(row)
        f = row["freq_hz"]
        if f < 1e-3:
            freq.append(f)
            zeta.append(0.0)
            its.append(0)
            macs.append(1.0)
            lams.append(complex((_TWO_PI * f) ** 2))
            vecs.append(phi_ref.astype(complex))
            continue
        # shift-invert eigenpairs of the complex-symmetric pencil near the current eigenvalue, the dampers'
        # complex stiffness re-evaluated at the current frequency each step; of the NEAR eigenpairs found, the
        # one whose shape is the MSE mode's (largest MAC) is followed, so that in a cluster of close modes each
        # MSE mode keeps its own complex mode (a single inverse iteration could fall onto a neighbour)
        # start at MSE's own complex eigenvalue omega^2 (1 + 2 i zeta): a heavily damped mode lies far off the
        # real axis, where a real shift would find the lightly damped neighbours first
        lam = complex((_TWO_PI * f) ** 2) * (1.0 + 2j * row["added_damping_pct"] / 100.0)
        converged, n_it, vec, best_mac = False, 0, phi_ref.astype(complex), 0.0
        while not converged and n_it < max_iterations:
            n_it += 1
            if analytic:  # the law at the complex pole itself (its units' scatter on the stiffness and the loss)
                s_pole = 1j * np.sqrt(lam)
                k_star = np.array([properties.complex_stiffness_at(t, s_pole) for t in types])
                k_complex = k_unit * (k_star.real + 1j * k_star.imag * eta_unit)
            else:
                props = np.array([properties.at_frequency(t, f) for t in types])
                k_complex = props[:, 0] * k_unit * (1.0 + 1j * props[:, 1] * eta_unit)
            K = (K0 + axial_stiffness_matrix(structure.layout, structure.xyz, idx, k_complex, dtype=complex)).tocsc()
            lu = spla.splu((K - lam * M).tocsc())
            op = spla.LinearOperator(M.shape, matvec=lambda x, lu=lu: lu.solve(M @ x), dtype=complex)
            nu, V = spla.eigs(op, k=min(_NEAR, M.shape[0] - 2), which="LM", v0=vec)
            shapes = [_real_shape(V[:, j]) for j in range(V.shape[1])]
            macs_j = [float(mac(phi_ref, shape, M)[0, 0]) for shape in shapes]
            j = int(np.argmax(macs_j))
            vec, best_mac = V[:, j] / np.sqrt(V[:, j] @ (M @ V[:, j])), macs_j[j]
            lam_new = (vec @ (K @ vec)) / (vec @ (M @ vec))
            f_new = np.sqrt(max(lam_new.real, 0.0)) / _TWO_PI
            converged = abs(f_new - f) <= tolerance * f and abs(lam_new - lam) <= tolerance * abs(lam)
            lam, f = lam_new, f_new
        lams.append(lam)
        vecs.append(vec)
        if analytic:
            s_pole = 1j * np.sqrt(lam)
            freq.append(abs(s_pole) / _TWO_PI)
            zeta.append(-100.0 * s_pole.real / abs(s_pole))
        else:
            freq.append(f)
            zeta.append(100.0 * lam.imag / (2.0 * lam.real))
        its.append(n_it)
        macs.append(best_mac)
    return ExactDamping(np.array(freq), np.array(zeta), np.array(its), np.array(macs), np.array(lams),
                        np.column_stack(vecs) if vecs else np.zeros((M.shape[0], 0), complex))
