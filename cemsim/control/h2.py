"""Frequency-shaped H2/LQG synthesis (report §3.3, Fig. 3.7, eqs. 3.8-3.36).

Synthesis model of Fig. 3.7 (acceleration feedback), in the report's design-model units (LOS rad, thruster
commands V, accelerations in/s^2, modal states "in" = in sqrt(slinch) for mass-normalized modes):

    plant      xi_i'' + 2 zeta_i omega_i xi_i' + omega_i^2 xi_i = b_i^T (u + W_u w_u) + omega_i^2 (W_xi w_xi)_i
    sensors    y = G_yu (u + W_u w_u) + W_y w_y                (accelerometers, with feedthrough D22)
    criteria   z_LOS = Z_LOS los,  z_xi = Z_xi xi,  z_u = Z_u u

so w = {w_xi (normalized by omega_i^2, footnote 3), w_u, w_y}, z = {z_LOS, z_xi, z_u}; the H2 optimal
controller minimizes J = ||H_zw||_2^2 (eqs. 3.8, 3.20). The synthesis goes through slycot's ``sb10hd``
(python-control ``h2syn``) after explicit checks of its assumptions; :func:`lqg_synthesis` is the independent
two-Riccati route (``control.care``) used as a cross-check.

D22 (accelerometer feedthrough) is removed by a loop shift before sb10hd (synthesize for y0 = y - D22 u, then
close u = K0 (y - D22 u)); the shift is exact because the H2 controller is strictly proper.

Discretization (350 Hz): **Tustin** (bilinear). It maps the stable continuous controller to a stable discrete
one, keeps its order, and only warps the frequency axis (tan(pi f T)/(pi f T) - 1 = 0.17 % at the 4 Hz
control bandwidth) without the extra phase lag of a zero-order-hold equivalent; it is also the inverse of
the w-plane map of :meth:`cemsim.plant.ModalPlant.to_statespace` ("w"), so a controller designed on the
w-plane plant is discretized consistently.

Sign convention: ``h2syn`` returns K with u = K y (lower LFT). :class:`Controller` stores ``statespace`` = -K,
i.e. u = -C y, as :mod:`cemsim.analysis` expects.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cemsim.control.specfile import (
    CONTROLLER_DIR,
    number,
    pseudo_integrator_entry,
    read_controller,
    sample_rate,
    unknown_keys,
)
from cemsim.control.weights import FilterSpec, WeightError, diagonal_weight, weight_channel
from cemsim.errors import CemsimError, ModelFileError, naming
from cemsim.io.checks import boolean, integer, text

__all__ = ["Controller", "H2Spec", "SynthesisError", "SynthesisModel", "check_synthesis_conditions",
           "closed_loop", "design_h2", "h2_synthesis", "load_h2_spec", "lqg_synthesis", "synthesis_model",
           "CONTROLLER_DIR"]

SAMPLE_RATE_HZ = 350.0
IN = 0.0254
SLINCH = 4.4482216152605 / 0.0254


class SynthesisError(CemsimError, ValueError):
    """The generalized plant violates an assumption of the H2 synthesis; ``violations`` lists each one."""

    def __init__(self, violations):
        self.violations = list(violations)
        super().__init__("H2 synthesis not possible: " + "; ".join(self.violations))


# --------------------------------------------------------------------------------------------------------------
# The synthesis model
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SynthesisModel:
    """Generalized plant P of Fig. 3.7 with its signal groups.

    Attributes
    ----------
    P : control.StateSpace
        Inputs ``[w..., u...]``, outputs ``[z..., y...]`` (named), continuous.
    nmeas, ncon : int
        Number of measurements y (last outputs) and controls u (last inputs).
    w_names, z_names, y_names, u_names : tuple of str
    D22 : ndarray
        y <- u feedthrough of P (also inside ``P.D``).
    """

    P: object
    nmeas: int
    ncon: int
    w_names: tuple
    z_names: tuple
    y_names: tuple
    u_names: tuple
    design_plant: object = None

    @property
    def nstates(self):
        return self.P.nstates

    @property
    def D22(self):
        return self.P.D[-self.nmeas:, -self.ncon:]

    def plant_ss(self):
        """The design plant u -> y (report units) from P (states of P, weights uncontrollable from u)."""
        import control

        A, B, C, D = self.P.A, self.P.B[:, -self.ncon:], self.P.C[-self.nmeas:], self.P.D[-self.nmeas:, -self.ncon:]
        return control.ss(A, B, C, D, inputs=list(self.u_names), outputs=list(self.y_names), name="design_plant")


def _as_channels(value, n, what):
    if isinstance(value, (list, np.ndarray)):
        if len(value) != n:
            raise WeightError(f"{what}: {len(value)} channels given, the synthesis model needs {n}")
        return list(value)
    return [value] * n


def _channel_tf(entry, filters, what):
    """A channel weight from a number, a TransferFunction, or (gain, [filter names])."""
    import control

    if isinstance(entry, (int, float)):
        return weight_channel(float(entry), (), filters, what)
    if isinstance(entry, tuple) and len(entry) == 2:
        return weight_channel(entry[0], entry[1], filters, what)
    if isinstance(entry, (control.TransferFunction, control.StateSpace)):
        return entry
    raise WeightError(f"{what}: cannot make a weight of {entry!r}")


def synthesis_model(design_plant, *, z_los, w_xi, w_u, z_xi, w_y, z_u, filters=None,
                    measurements=None, los_outputs=None, precondition=None, inner_gains=None):
    """Build the synthesis model P of Fig. 3.7 from a design plant and the diagonal weights.

    Parameters
    ----------
    design_plant : cemsim.plant.ModalPlant
        The design model (e.g. rigid-body + first three elastic modes) with ``modal_outputs=True``; its
        actuator/sensor dynamics are ignored (the report's design model is the truncated structure).
    z_los, w_xi, w_u, z_xi, w_y, z_u : float, sequence, or per channel ``(gain, [filter names])``
        Diagonal weights (eqs. 3.28-3.30): a scalar is used on every channel. Channel counts: z_los per LOS
        output, w_xi and z_xi per kept mode, w_u and z_u per thruster, w_y per measurement.
    filters : dict name -> control.TransferFunction, optional
        Filters named in the weights (default the report's f1, f2a, f2b, f_los).
    measurements : sequence of str, optional
        Measured outputs (default the accelerometers ``accel_*``).
    los_outputs : sequence of str, optional
        LOS outputs (default all ``oss*`` outputs).
    precondition : (A, B, C) of one channel, optional
        A strictly proper filter applied to every measurement before the controller sees it: the
        pseudo-integrator of eq. 3.27/3.51 (H2/LQG V1.1, HAC/LAC). Its states become part of the design
        plant (Fig. 3.23) and the measurements are renamed ``pvel_i`` (in/s for accelerations in in/s^2).
    inner_gains : sequence of float, optional
        Diagonal inner-loop gains on the (preconditioned) measurements, closed on the design plant before
        the synthesis: plant input = u - diag(inner_gains) y (the LVF LAC loop of HAC/LAC, eq. 3.50;
        V/(in/s)). The synthesized u is then the HAC command; W_u acts at the plant input, Z_u on u.

    Returns
    -------
    SynthesisModel
    """
    import control

    plant = design_plant.with_options(dynamics=False)
    meas = [o for o in plant.outputs if o.startswith("accel_")] if measurements is None else list(measurements)
    los = [o for o, k in zip(plant.outputs, plant.output_kinds) if k == "los"] if los_outputs is None \
        else list(los_outputs)
    modal = [f"xi_{int(m)}" for m in plant.mode_numbers]
    missing = [m for m in modal if m not in plant.outputs]
    if missing:
        raise SynthesisError([f"the design plant has no modal outputs {missing[:3]}...: build it with "
                              "modal_outputs=True (z_xi needs the modal coordinates)"])
    u_names = list(plant.inputs)
    A, Bu, C, D, _ = plant.matrices(u_names, meas + los + modal)
    # report units: accelerations in/s^2, LOS rad, modal coordinates in sqrt(slinch) in (§3.3.4)
    scale_meas = np.array([1.0 / IN if o.startswith("accel_") else (1.0 / IN if o.startswith("vel_") else 1.0)
                           for o in meas])
    modal_unit = IN * math.sqrt(SLINCH)
    scale = np.concatenate([scale_meas, np.ones(len(los)), np.full(len(modal), 1.0 / modal_unit)])
    C, D = C * scale[:, None], D * scale[:, None]
    nm, nl, nx = len(meas), len(los), len(modal)
    Cy, Cl, Cx = C[:nm], C[nm:nm + nl], C[nm + nl:]
    Dy = D[:nm]
    if np.any(D[nm:]):
        raise SynthesisError(["LOS or modal outputs have feedthrough from u: z would not be strictly proper"])
    n_modes = plant.n_modes
    Bxi = np.zeros((A.shape[0], n_modes))
    Bxi[2 * np.arange(n_modes) + 1, np.arange(n_modes)] = plant.omega ** 2 * modal_unit  # footnote 3
    nu = len(u_names)
    if precondition is not None:
        A, Bu, Cy, Dy, Cl, Cx, Bxi = _precondition(A, Bu, Cy, Dy, Cl, Cx, Bxi, precondition)
        meas = [f"pvel_{o.split('_', 1)[1]}" if "_" in o else f"pvel_{o}" for o in meas]
    if inner_gains is not None:
        A, Bu, Cy, Dy = _close_inner_loop(A, Bu, Cy, Dy, inner_gains)

    def diag(value, n, what, ins, outs):
        chans = [_channel_tf(e, filters, f"{what}[{k}]") for k, e in enumerate(_as_channels(value, n, what))]
        return diagonal_weight(chans, ins, outs, what)

    Wxi = diag(w_xi, n_modes, "W_xi", [f"w_xi_{m}" for m in plant.mode_numbers], modal)
    Wu = diag(w_u, nu, "W_u", [f"w_u_{j + 1}" for j in range(nu)], u_names)
    Wy = diag(w_y, nm, "W_y", [f"w_y_{o}" for o in meas], meas)
    Zl = diag(z_los, nl, "Z_LOS", los, [f"z_{o}" for o in los])
    Zx = diag(z_xi, n_modes, "Z_xi", modal, [f"z_{o}" for o in modal])
    Zu = diag(z_u, nu, "Z_u", u_names, [f"z_u_{j + 1}" for j in range(nu)])

    blocks = [A, Wxi.A, Wu.A, Wy.A, Zl.A, Zx.A, Zu.A]
    sizes = [b.shape[0] for b in blocks]
    off = np.concatenate([[0], np.cumsum(sizes)])
    n = int(off[-1])
    sl = [slice(off[k], off[k + 1]) for k in range(len(blocks))]
    iw = [Wxi.ninputs, Wu.ninputs, Wy.ninputs]
    nw = sum(iw)
    wxi_c, wu_c, wy_c = slice(0, iw[0]), slice(iw[0], iw[0] + iw[1]), slice(iw[0] + iw[1], nw)
    nz = nl + nx + nu
    PA, PB = np.zeros((n, n)), np.zeros((n, nw + nu))
    PC, PD = np.zeros((nz + nm, n)), np.zeros((nz + nm, nw + nu))
    x, sxi, su, sy, sl_, sx, szu = sl
    uc = slice(nw, nw + nu)
    # plant states
    PA[x, x] = A
    PA[x, sxi] = Bxi @ Wxi.C
    PA[x, su] = Bu @ Wu.C
    PB[x, wxi_c] = Bxi @ Wxi.D
    PB[x, wu_c] = Bu @ Wu.D
    PB[x, uc] = Bu
    # input-side weight states
    PA[sxi, sxi], PB[sxi, wxi_c] = Wxi.A, Wxi.B
    PA[su, su], PB[su, wu_c] = Wu.A, Wu.B
    PA[sy, sy], PB[sy, wy_c] = Wy.A, Wy.B
    # output-side weight states
    PA[sl_, sl_], PA[sl_, x] = Zl.A, Zl.B @ Cl
    PA[sx, sx], PA[sx, x] = Zx.A, Zx.B @ Cx
    PA[szu, szu], PB[szu, uc] = Zu.A, Zu.B
    # criteria z
    rl, rx, ru, ry = slice(0, nl), slice(nl, nl + nx), slice(nl + nx, nz), slice(nz, nz + nm)
    PC[rl, x], PC[rl, sl_] = Zl.D @ Cl, Zl.C
    PC[rx, x], PC[rx, sx] = Zx.D @ Cx, Zx.C
    PC[ru, szu], PD[ru, uc] = Zu.C, Zu.D
    # measurements y
    PC[ry, x], PC[ry, su], PC[ry, sy] = Cy, Dy @ Wu.C, Wy.C
    PD[ry, wu_c], PD[ry, wy_c], PD[ry, uc] = Dy @ Wu.D, Wy.D, Dy
    w_names = tuple(Wxi.input_labels + Wu.input_labels + Wy.input_labels)
    z_names = tuple(Zl.output_labels + Zx.output_labels + Zu.output_labels)
    P = control.ss(PA, PB, PC, PD, inputs=list(w_names) + u_names, outputs=list(z_names) + meas, name="P")
    return SynthesisModel(P, nm, nu, w_names, z_names, tuple(meas), tuple(u_names), plant)


def _precondition(A, Bu, Cy, Dy, Cl, Cx, Bxi, channel):
    """Append a per-measurement strictly proper filter (a, b, c) to the design plant (states [x, x_f])."""
    import scipy.linalg as sla

    a, b, c = (np.atleast_2d(np.asarray(m, float)) for m in channel)
    nm = Cy.shape[0]
    Af, Bf, Cf = sla.block_diag(*[a] * nm), sla.block_diag(*[b] * nm), sla.block_diag(*[c] * nm)
    n0, nf = A.shape[0], Af.shape[0]
    A2 = np.block([[A, np.zeros((n0, nf))], [Bf @ Cy, Af]])
    Bu2 = np.vstack([Bu, Bf @ Dy])
    Cy2 = np.hstack([np.zeros((nm, n0)), Cf])
    pad = np.zeros((Cl.shape[0], nf)), np.zeros((Cx.shape[0], nf))
    return (A2, Bu2, Cy2, np.zeros_like(Dy), np.hstack([Cl, pad[0]]), np.hstack([Cx, pad[1]]),
            np.vstack([Bxi, np.zeros((nf, Bxi.shape[1]))]))


def _close_inner_loop(A, Bu, Cy, Dy, gains):
    """Close plant input p = u - diag(gains) y, y = Cy x + Dy p, on (A, Bu, Cy, Dy)."""
    gains = np.asarray(gains, float).ravel()
    if gains.size != Cy.shape[0] or not np.all(np.isfinite(gains)):
        raise SynthesisError([f"inner-loop gains: {Cy.shape[0]} finite values needed, got {gains.tolist()}"])
    if Bu.shape[1] != Cy.shape[0]:
        raise SynthesisError([f"inner loop: {Bu.shape[1]} inputs and {Cy.shape[0]} measurements are not "
                              "collocated pairs"])
    Kl = np.diag(gains)
    M = np.linalg.inv(np.eye(Bu.shape[1]) + Kl @ Dy)  # p = M (u - Kl Cy x)
    return A - Bu @ M @ Kl @ Cy, Bu @ M, Cy - Dy @ M @ Kl @ Cy, Dy @ M


# --------------------------------------------------------------------------------------------------------------
# Checks of the sb10hd assumptions
# --------------------------------------------------------------------------------------------------------------
def _partition(P, nmeas, ncon):
    A, B, C, D = (np.asarray(m, float) for m in (P.A, P.B, P.C, P.D))
    nw, nz = B.shape[1] - ncon, C.shape[0] - nmeas
    return A, B[:, :nw], B[:, nw:], C[:nz], C[nz:], D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]


def _names(P, attr, idx):
    labels = list(getattr(P, attr, []) or [])
    return [labels[i] if i < len(labels) else str(i) for i in idx]


def _marginal(eigs, axis_tol):
    return [lam for lam in eigs if lam.real >= -axis_tol * max(1.0, abs(lam))]


def _pbh_deficient(A, M, lam, rank_tol, transpose=False):
    """True if [A - lam I, M] (or its dual [A - lam I; M]) loses rank at lam."""
    n = A.shape[0]
    pencil = np.hstack([A - lam * np.eye(n), M]) if not transpose else np.vstack([A - lam * np.eye(n), M])
    s = np.linalg.svd(pencil, compute_uv=False)
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(M, 2))
    return s[n - 1] <= rank_tol * scale


def _fmt(lam):
    return f"{lam.real:.4g}{lam.imag:+.4g}j rad/s ({abs(lam.imag) / (2 * math.pi):.4g} Hz)"


def _rank(matrix, rank_tol):
    """Numerical rank: singular values above rank_tol * max(1, largest)."""
    sv = np.linalg.svd(matrix, compute_uv=False)
    largest = sv.max(initial=0.0)
    return int(np.sum(sv > rank_tol * max(1.0, largest))) if largest > 0 else 0


def check_synthesis_conditions(P, nmeas, ncon, *, rank_tol=1e-10, axis_tol=1e-9):
    """List the violated assumptions of H2 synthesis (sb10hd) for the generalized plant P (empty if none).

    Checked: continuous time; D11 = 0; D12 full column rank; D21 full row rank; (A, B2) stabilizable;
    (C2, A) detectable; no invariant zeros of (A, B2, C1, D12) and of (A, B1, C2, D21) on the imaginary axis.

    Parameters
    ----------
    P : control.StateSpace
        Inputs [w, u], outputs [z, y].
    nmeas, ncon : int
        Number of measurements (last outputs) and controls (last inputs).
    rank_tol : float
        Relative singular-value threshold for rank decisions (1).
    axis_tol : float
        An eigenvalue with Re >= -axis_tol max(1, |lambda|) counts as on or right of the imaginary axis (1).

    Returns
    -------
    list of str
    """
    out = []
    if getattr(P, "dt", 0) not in (0, None):
        return [f"P is discrete (dt = {P.dt}): sb10hd treats a discrete plant as continuous without warning; "
                "synthesize on a continuous (s or w-plane) model"]
    n_out, n_in = P.D.shape
    if not (0 < nmeas < n_out and 0 < ncon < n_in):
        return [f"nmeas = {nmeas}, ncon = {ncon} do not fit P with {n_out} outputs and {n_in} inputs "
                "(need at least one criterion z and one disturbance w)"]
    A, B1, B2, C1, C2, D11, D12, D21, D22 = _partition(P, nmeas, ncon)
    scale_d = max(1.0, np.abs(P.D).max())
    if np.abs(D11).max() > rank_tol * scale_d:
        i, j = np.unravel_index(np.argmax(np.abs(D11)), D11.shape)
        out.append(f"D11 != 0 (largest |D11| = {abs(D11[i, j]):.3g} from {_names(P, 'input_labels', [j])[0]} to "
                   f"{_names(P, 'output_labels', [i])[0]}): the closed-loop H2 norm would be infinite and sb10hd "
                   "ignores D11 silently; make z strictly proper in w")
    d12_ok = d21_ok = True
    r12 = _rank(D12, rank_tol)
    if r12 < ncon:
        d12_ok = False
        out.append(f"D12 (z <- u) has rank {r12} < ncon = {ncon}: every control input must be penalized directly "
                   "in z (a control weight Z_u with nonzero high-frequency gain)")
    r21 = _rank(D21, rank_tol)
    if r21 < nmeas:
        d21_ok = False
        out.append(f"D21 (y <- w) has rank {r21} < nmeas = {nmeas}: every measurement needs sensor noise in w "
                   "(a noise weight W_y with nonzero high-frequency gain)")
    eigs = np.linalg.eigvals(A) if A.size else np.array([])
    for lam in _marginal(eigs, axis_tol):
        if _pbh_deficient(A, B2, lam, rank_tol):
            out.append(f"(A, B2) is not stabilizable: the mode at {_fmt(lam)} is not in the left half plane and "
                       "cannot be reached from the controls u")
        if _pbh_deficient(A, C2, lam, rank_tol, transpose=True):
            out.append(f"(C2, A) is not detectable: the mode at {_fmt(lam)} is not in the left half plane and is "
                       "not seen by the measurements y")
    if d12_ok and A.size:
        R = D12.T @ D12
        Ar = A - B2 @ np.linalg.solve(R, D12.T @ C1)
        Cr = C1 - D12 @ np.linalg.solve(R, D12.T @ C1)
        for lam in _marginal(np.linalg.eigvals(Ar), axis_tol):
            if _pbh_deficient(Ar, Cr, lam, rank_tol, transpose=True):
                out.append(f"(A, B2, C1, D12) has an invariant zero on the imaginary axis at {_fmt(lam)}: the "
                           "control Riccati equation has no stabilizing solution (penalize that mode in z)")
    if d21_ok and A.size:
        R = D21 @ D21.T
        Af = A - np.linalg.solve(R.T, (B1 @ D21.T).T).T @ C2
        Bf = B1 - (B1 @ D21.T) @ np.linalg.solve(R, D21)
        for lam in _marginal(np.linalg.eigvals(Af), axis_tol):
            if _pbh_deficient(Af, Bf, lam, rank_tol):
                out.append(f"(A, B1, C2, D21) has an invariant zero on the imaginary axis at {_fmt(lam)}: the "
                           "filter Riccati equation has no stabilizing solution (excite that mode from w)")
    return out


# --------------------------------------------------------------------------------------------------------------
# Synthesis
# --------------------------------------------------------------------------------------------------------------
def _unshift(K0, D22):
    """Controller for y from K0 designed for y0 = y - D22 u (u = K y)."""
    import control

    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (K0.A, K0.B, K0.C, K0.D))
    if not np.any(D22):
        return control.ss(Ak, Bk, Ck, Dk)
    M = np.eye(Dk.shape[0]) + Dk @ D22
    Minv = np.linalg.inv(M)
    # u = Minv (Dk y + Ck xk); xk' = Ak xk + Bk (y - D22 u)
    C = Minv @ Ck
    D = Minv @ Dk
    A = Ak - Bk @ D22 @ C
    B = Bk @ (np.eye(D22.shape[0]) - D22 @ D)
    return control.ss(A, B, C, D)


def _shifted(P, nmeas, ncon):
    import control

    D = np.array(P.D, float)
    D22 = D[-nmeas:, -ncon:].copy()
    D[-nmeas:, -ncon:] = 0.0
    return control.ss(P.A, P.B, P.C, D), D22


def h2_synthesis(P, nmeas=None, ncon=None, *, rank_tol=1e-10, axis_tol=1e-9):
    """H2-optimal output-feedback controller K (u = K y) of P via slycot sb10hd (python-control ``h2syn``).

    The assumptions are checked first (:func:`check_synthesis_conditions`); D22 is handled by a loop shift.

    Parameters
    ----------
    P : control.StateSpace or SynthesisModel
        Generalized plant, inputs [w, u], outputs [z, y], continuous.
    nmeas, ncon : int
        Number of measurements and controls (ignored for a SynthesisModel).

    Returns
    -------
    control.StateSpace
        K with u = K y (lower-LFT convention of ``h2syn``), named inputs/outputs when P is named.

    Raises
    ------
    SynthesisError
        With one message per violated assumption, or when slycot fails.
    """
    import control

    if isinstance(P, SynthesisModel):
        P, nmeas, ncon = P.P, P.nmeas, P.ncon
    violations = check_synthesis_conditions(P, nmeas, ncon, rank_tol=rank_tol, axis_tol=axis_tol)
    if violations:
        raise SynthesisError(violations)
    P0, D22 = _shifted(P, nmeas, ncon)
    try:
        K0 = control.h2syn(P0, nmeas, ncon)
    except Exception as exc:  # slycot arithmetic errors: report them without the deep traceback
        raise SynthesisError([f"sb10hd failed: {exc}"]) from None
    K = _unshift(K0, D22)
    return _label(K, P, nmeas, ncon, "K_h2")


def _label(K, P, nmeas, ncon, name):
    import control

    ins = list(P.output_labels[-nmeas:])
    outs = list(P.input_labels[-ncon:])
    return control.ss(K.A, K.B, K.C, K.D, inputs=ins, outputs=outs, name=name)


def lqg_synthesis(P, nmeas=None, ncon=None):
    """H2-optimal controller by two Riccati equations (``control.care`` with cross terms), u = K y.

    Control:  A^T X + X A - (X B2 + C1^T D12) (D12^T D12)^-1 (B2^T X + D12^T C1) + C1^T C1 = 0,
              F = -(D12^T D12)^-1 (B2^T X + D12^T C1);
    filter:   the dual with (A^T, C2^T, B1 B1^T, D21 D21^T, B1 D21^T), L = -(Y C2^T + B1 D21^T)(D21 D21^T)^-1;
    controller  xk' = (A + B2 F + L C2) xk - L y0,  u = F xk  (y0 = y - D22 u).
    """
    import control

    if isinstance(P, SynthesisModel):
        P, nmeas, ncon = P.P, P.nmeas, P.ncon
    violations = check_synthesis_conditions(P, nmeas, ncon)
    if violations:
        raise SynthesisError(violations)
    A, B1, B2, C1, C2, _, D12, D21, D22 = _partition(P, nmeas, ncon)
    import warnings

    with warnings.catch_warnings():  # slycot's accuracy warning; the result is checked by h2_cost in the tests
        warnings.simplefilter("ignore")
        _, _, G = control.care(A, B2, C1.T @ C1, D12.T @ D12, C1.T @ D12, method="scipy")
        _, _, H = control.care(A.T, C2.T, B1 @ B1.T, D21 @ D21.T, B1 @ D21.T, method="scipy")
    F = -G
    L = -H.T
    K0 = control.ss(A + B2 @ F + L @ C2, -L, F, np.zeros((ncon, nmeas)))
    return _label(_unshift(K0, D22), P, nmeas, ncon, "K_lqg")


def closed_loop(P, K, nmeas=None, ncon=None):
    """Closed loop w -> z of P with u = K y (lower LFT), as a StateSpace (A, B, C, D) in P's w/z order."""
    import control

    if isinstance(P, SynthesisModel):
        P, nmeas, ncon = P.P, P.nmeas, P.ncon
    A, B1, B2, C1, C2, D11, D12, D21, D22 = _partition(P, nmeas, ncon)
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (K.A, K.B, K.C, K.D))
    M = np.linalg.inv(np.eye(ncon) - Dk @ D22)  # u = M (Dk (C2 x + D21 w) + Ck xk)
    Acl = np.block([[A + B2 @ M @ Dk @ C2, B2 @ M @ Ck],
                    [Bk @ (C2 + D22 @ M @ Dk @ C2), Ak + Bk @ D22 @ M @ Ck]])
    Bcl = np.vstack([B1 + B2 @ M @ Dk @ D21, Bk @ (D21 + D22 @ M @ Dk @ D21)])
    Ccl = np.hstack([C1 + D12 @ M @ Dk @ C2, D12 @ M @ Ck])
    Dcl = D11 + D12 @ M @ Dk @ D21
    return control.ss(Acl, Bcl, Ccl, Dcl)


def h2_cost(P, K, nmeas=None, ncon=None):
    """sqrt(J) = ||H_zw||_2 of the closed loop (eq. 3.8), by a Lyapunov equation; ``inf`` if unstable/improper."""
    import scipy.linalg as sla

    T = closed_loop(P, K, nmeas, ncon)
    if np.max(np.linalg.eigvals(T.A).real) >= 0 or np.any(np.abs(T.D) > 0):
        return math.inf
    A, B, C = (np.asarray(m, float) for m in (T.A, T.B, T.C))
    _, (s, _) = sla.matrix_balance(A, permute=False, separate=True)  # see cemsim.analysis.covariance_rms
    A, B, C = A / s[:, None] * s[None, :], B / s[:, None], C * s[None, :]
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    return float(math.sqrt(max(np.trace(C @ Wc @ C.T), 0.0)))


# --------------------------------------------------------------------------------------------------------------
# Controller object
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Controller:
    """A synthesized controller (immutable).

    Attributes
    ----------
    name : str
    statespace : control.StateSpace
        Continuous controller C with u = -C y (the convention of :mod:`cemsim.analysis`), inputs the
        measurements (report units: in/s^2), outputs the thruster commands (V).
    discrete : control.StateSpace
        ``statespace`` discretized at ``sample_rate_hz`` by ``method``.
    sample_rate_hz : float
    method : str
        ``"tustin"`` (see the module docstring).
    h2_cost : float
        ||H_zw||_2 of the synthesis closed loop (sqrt of J, eq. 3.8).
    synthesis : SynthesisModel or None
    plant : str
        The plant it was designed for and is evaluated on: ``"undamped"`` or ``"damped"``.
    layout : str or None
        Damper layout of a damped plant.
    hac_states : int or None
        States of the synthesized H2 controller alone (without the pseudo-integrators).
    hac : control.StateSpace or None
        With pseudo-velocity feedback: the synthesized H2 controller alone, u = K v (``h2syn`` sign), inputs
        ``pvel_i`` (in/s); the roll-off of HAC/LAC is taken at its inputs and outputs (report §3.4.4).
    prefilter : (A, B, C) or None
        One channel of the pseudo-integrator on every accelerometer.
    inner_gains : tuple of float or None
        LVF gains (V/(in/s)) of the inner loop of HAC/LAC.
    rolloff_from_hz : float or None
        The specification's relaxed roll-off requirement (:class:`H2Spec`).
    role : str
        ``"control"`` (a controller flown on its own, held to the §3.1.2 requirements) or ``"lac"`` (an LVF
        low-authority inner loop, held to the LAC requirements of §3.4; see :func:`evaluate_controller`).
    """

    name: str
    statespace: object
    discrete: object
    sample_rate_hz: float = SAMPLE_RATE_HZ
    method: str = "tustin"
    h2_cost: float = math.nan
    synthesis: object = field(default=None, repr=False, compare=False)
    plant: str = "undamped"
    layout: str | None = None
    hac_states: int | None = None
    hac: object = field(default=None, repr=False, compare=False)
    prefilter: tuple | None = field(default=None, repr=False, compare=False)
    inner_gains: tuple | None = None
    rolloff_from_hz: float | None = None
    role: str = "control"

    @property
    def n_states(self):
        return self.statespace.nstates

    def is_stable(self):
        """Open-loop stability of the continuous controller (all poles in the open left half plane)."""
        p = self.statespace.poles()
        return bool(p.size == 0 or np.max(p.real) < 0)

    def with_sample_rate(self, sample_rate_hz, method="tustin"):
        import dataclasses

        return dataclasses.replace(self, discrete=discretize(self.statespace, sample_rate_hz, method),
                                   sample_rate_hz=float(sample_rate_hz), method=method)


def discretize(sys, sample_rate_hz=SAMPLE_RATE_HZ, method="tustin"):
    """Discretize a continuous controller at ``sample_rate_hz`` (Hz) by ``"tustin"`` or ``"zoh"``."""
    import control

    if method not in ("tustin", "zoh"):
        raise CemsimError(f"discretization method must be 'tustin' or 'zoh', not {method!r}")
    if not (np.all(np.isfinite(sys.A)) and np.all(np.isfinite(sys.B)) and np.all(np.isfinite(sys.C))
            and np.all(np.isfinite(sys.D))):
        raise CemsimError(f"controller {sys.name}: its state-space matrices hold non-finite values")
    try:
        with np.errstate(all="ignore"):
            d = control.sample_system(sys, 1.0 / float(sample_rate_hz), method=method)
    except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:  # python-control / scipy
        raise CemsimError(f"controller {sys.name}: discretization at {float(sample_rate_hz):g} Hz ({method}) "
                          f"failed: {' '.join(str(exc).split())}") from None
    if not all(np.all(np.isfinite(m)) for m in (d.A, d.B, d.C, d.D)):
        raise CemsimError(f"controller {sys.name}: discretization at {float(sample_rate_hz):g} Hz ({method}) gives "
                          "non-finite matrices")
    return control.ss(d.A, d.B, d.C, d.D, d.dt, inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                      name=f"{sys.name}_d")


# --------------------------------------------------------------------------------------------------------------
# Controller specification files
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class H2Spec:
    """An H2/LQG controller specification (``models/controllers/*.toml``).

    Attributes
    ----------
    name, description, source : str
    keep_modes : tuple of int
        Design-model modes (1-based FEM mode numbers).
    identified : bool
        Table 2.1 identified frequencies/damping on the design model.
    plant : str
        ``"undamped"`` or ``"damped"`` (HAC/PAS: the passively damped plant of ``layout``, banded MSE).
    feedback : str
        ``"accel"`` (A1.4, HAC/PAS) or ``"pseudo_velocity"`` (V1.1, HAC/LAC: the accelerations through
        ``pseudo_integrator``).
    sample_rate_hz : float
    discretization : str
    filters : dict name -> FilterSpec
    weights : dict name -> list of (gain, tuple of filter names) or a scalar
        Keys ``z_los, w_xi, w_u, z_xi, w_y, z_u``.
    max_states : int
    pseudo_integrator : (int, float, float) or None
        (order, break Hz, zeta) of the eq. 3.27/3.51/3.53 filter for ``feedback = "pseudo_velocity"``.
    inner_loop : str or None
        LVF specification closed on the design plant before the synthesis (HAC/LAC, Fig. 3.23); it shares
        the pseudo-integrator above (the flown HAC/LAC arrangement, §3.4.4).
    layout : str or None
        Damper layout of a damped plant (``dampers/layouts/``).
    rolloff_from_hz : float or None
        ``[requirements] rolloff_from_hz``: the roll-off requirement holds beyond this frequency only (HAC/PAS:
        the report relaxed it for the ~5 Hz bending mode, §4.6.2). None: over the whole roll-off band.
    file : str
    tuned_factors : dict or None
        ``[tuned] factors``: weight-group factors found by :func:`cemsim.control.tune.auto_tune` for
        ``tuned_model`` (provenance "tuned"; the report's weights above stay as printed). :meth:`tuned`
        applies them.
    tuned_model, tuned_source : str or None
        The structural model they were tuned on, and how (command, budget, date).
    """

    name: str
    description: str
    source: str
    keep_modes: tuple
    identified: bool
    plant: str
    feedback: str
    sample_rate_hz: float
    discretization: str
    filters: dict
    weights: dict
    max_states: int
    file: str = ""
    pseudo_integrator: tuple | None = None
    inner_loop: str | None = None
    layout: str | None = None
    rolloff_from_hz: float | None = None
    tuned_factors: dict | None = None
    tuned_model: str | None = None
    tuned_source: str | None = None

    def filter_tfs(self):
        return {k: f.transfer_function() for k, f in self.filters.items()}

    def tuned(self):
        """This specification with its ``[tuned]`` weight-group factors applied."""
        if not self.tuned_factors:
            raise ModelFileError(self.file, "tuned", "no tuned weight factors in this file: run "
                                 f"`cemsim design {self.name} --auto-tune` to find them")
        from cemsim.control.tune import scaled_spec

        spec = scaled_spec(self, self.tuned_factors)
        note = ", ".join(f"{g} x{k:.4g}" for g, k in self.tuned_factors.items())
        return dataclasses.replace(spec, source=f"{self.source}; tuned weights for {self.tuned_model} ({note}; "
                                                f"{self.tuned_source})", tuned_factors=None)


_TOP_KEYS = {"controller", "design_model", "filters", "weights", "pseudo_integrator", "inner_loop", "requirements",
             "tuned"}
_TUNED_KEYS = {"factors", "model", "source"}
_REQUIREMENT_KEYS = {"rolloff_from_hz", "source"}
_CONTROLLER_KEYS = {"name", "description", "source", "kind", "max_states"}
_DESIGN_KEYS = {"keep_modes", "identified", "plant", "layout", "feedback", "sample_rate_hz", "discretization"}
_PI_KEYS = {"order", "break_hz", "zeta", "source"}
_INNER_KEYS = {"lvf", "source"}
_FILTER_KEYS = {"zero_hz", "pole_hz", "zero_zeta", "pole_zeta", "dc_gain", "source"}
_WEIGHT_KEYS = ("z_los", "w_xi", "w_u", "z_xi", "w_y", "z_u")


_unknown = unknown_keys
_number = number
#: Largest gain of a weight channel (the report's weights are 0.1-350): beyond it the Riccati equations of the
#: synthesis lose their precision long before they overflow.
MAX_WEIGHT_GAIN = 1e8


def _parse_entry(entry, filters, file, key):
    """A weight channel: a number, or a string "gain filter filter ..." (e.g. "10.5 f2a f1")."""
    if isinstance(entry, (int, float)) and not isinstance(entry, bool):
        gain = _number(entry, file, key, maximum=MAX_WEIGHT_GAIN)
        if gain < 0:
            raise ModelFileError(file, key, f"a weight's gain must be >= 0, got {entry!r}")
        return (gain, ())
    if isinstance(entry, str):
        parts = entry.split()
        if not parts:
            raise ModelFileError(file, key, "empty weight entry")
        try:
            gain = float(parts[0])
        except ValueError:
            raise ModelFileError(file, key, f"a weight entry starts with its gain, got {entry!r}") from None
        if not (math.isfinite(gain) and gain >= 0):
            raise ModelFileError(file, key, f"a weight's gain must be a finite number >= 0, got {parts[0]!r}")
        if gain > MAX_WEIGHT_GAIN:
            raise ModelFileError(file, key, f"a weight's gain must be at most {MAX_WEIGHT_GAIN:g}, got {parts[0]!r}")
        for f in parts[1:]:
            if f not in filters:
                raise ModelFileError(file, key, f"unknown filter {f!r} (defined: {', '.join(sorted(filters))})")
        return (gain, tuple(parts[1:]))
    raise ModelFileError(file, key, f"a weight entry is a number or a string like '10.5 f2a f1', got {entry!r}")


def load_h2_spec(name_or_path):
    """Load and check an H2 controller specification (TOML) by name (``h2_a1_4``, ``h2-a1.4``) or path.

    Raises
    ------
    ModelFileError
        Naming the file and the key: unknown keys, wrong types, unknown filters, bad (non-proper/unstable)
        filter parameters.
    """
    file, raw = read_controller(name_or_path)
    ctl = raw.get("controller", {})
    if isinstance(ctl, dict) and ctl.get("kind", "h2") != "h2":  # (before its keys: an LVF file has others)
        raise ModelFileError(file, "controller.kind", f"only 'h2' is supported here, got {ctl.get('kind')!r}")
    _unknown(raw, _TOP_KEYS, file, "")
    _unknown(ctl, _CONTROLLER_KEYS, file, "controller.")
    dm = raw.get("design_model", {})
    _unknown(dm, _DESIGN_KEYS, file, "design_model.")
    keep = dm.get("keep_modes", list(range(1, 10)))
    if not (isinstance(keep, list) and keep and len(keep) <= 10_000
            and all(isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= 10_000 for k in keep)):
        raise ModelFileError(file, "design_model.keep_modes", f"must be a list of mode numbers >= 1, got {keep!r}")
    if len(set(keep)) != len(keep):
        raise ModelFileError(file, "design_model.keep_modes", f"lists a mode twice: {keep!r}")
    plant = dm.get("plant", "undamped")
    if plant not in ("undamped", "damped"):
        raise ModelFileError(file, "design_model.plant", f"'undamped' or 'damped', got {plant!r}")
    layout = dm.get("layout")
    if plant == "damped":
        if not isinstance(layout, str) or not layout:
            raise ModelFileError(file, "design_model.layout", "a damped design plant needs a damper layout name "
                                 "(e.g. 'phase2_60')")
        from cemsim.damping.data import load_layout

        load_layout(layout)  # an unknown layout fails here, naming its file
    elif layout is not None:
        raise ModelFileError(file, "design_model.layout", "only for plant = 'damped'")
    feedback = dm.get("feedback", "accel")
    if feedback not in ("accel", "pseudo_velocity"):
        raise ModelFileError(file, "design_model.feedback", f"'accel' or 'pseudo_velocity', got {feedback!r}")
    pi = raw.get("pseudo_integrator")
    if feedback == "pseudo_velocity":
        if pi is None:
            raise ModelFileError(file, "pseudo_integrator", "missing (feedback = 'pseudo_velocity' needs it)")
        pi = pseudo_integrator_entry(pi, file, _PI_KEYS)
    elif pi is not None:
        raise ModelFileError(file, "pseudo_integrator", "only with design_model.feedback = 'pseudo_velocity'")
    inner = raw.get("inner_loop")
    if inner is not None:
        _unknown(inner, _INNER_KEYS, file, "inner_loop.")
        if feedback != "pseudo_velocity":
            raise ModelFileError(file, "inner_loop", "an LVF inner loop needs feedback = 'pseudo_velocity'")
        if not isinstance(inner.get("lvf"), str):
            raise ModelFileError(file, "inner_loop.lvf", "missing: the name of an LVF specification (e.g. lvf-1.1)")
        from cemsim.control.lvf import load_lvf_spec

        load_lvf_spec(inner["lvf"])  # fails here, naming the LVF file
        inner = inner["lvf"]
    method = dm.get("discretization", "tustin")
    if method not in ("tustin", "zoh"):
        raise ModelFileError(file, "design_model.discretization", f"'tustin' or 'zoh', got {method!r}")
    filters = {}
    if not isinstance(raw.get("filters", {}), dict):
        raise ModelFileError(file, "filters", "must be a table of filters [filters.NAME]")
    for fname, ftab in raw.get("filters", {}).items():
        if not isinstance(ftab, dict):
            raise ModelFileError(file, f"filters.{fname}", "must be a table")
        _unknown(ftab, _FILTER_KEYS, file, f"filters.{fname}.")
        vals = {}
        for k in ("zero_hz", "pole_hz"):
            if k not in ftab:
                raise ModelFileError(file, f"filters.{fname}.{k}", "missing")
            vals[k] = _number(ftab[k], file, f"filters.{fname}.{k}", positive=True, maximum=1e6)
        for k in ("zero_zeta", "pole_zeta"):
            if k in ftab:
                vals[k] = _number(ftab[k], file, f"filters.{fname}.{k}", maximum=1e3)
        vals["dc_gain"] = _number(ftab.get("dc_gain", 1.0), file, f"filters.{fname}.dc_gain", maximum=MAX_WEIGHT_GAIN)
        spec = FilterSpec(fname, **vals)
        try:
            spec.transfer_function()
        except WeightError as exc:
            raise ModelFileError(file, f"filters.{fname}", str(exc)) from None
        filters[fname] = spec
    wt = raw.get("weights", {})
    _unknown(wt, set(_WEIGHT_KEYS), file, "weights.")
    weights = {}
    for k in _WEIGHT_KEYS:
        if k not in wt:
            raise ModelFileError(file, f"weights.{k}", "missing")
        v = wt[k]
        if isinstance(v, list):
            weights[k] = [_parse_entry(e, filters, file, f"weights.{k}[{i}]") for i, e in enumerate(v)]
        else:
            weights[k] = _parse_entry(v, filters, file, f"weights.{k}")

    def gains(group):
        return [g for g, _ in (weights[group] if isinstance(weights[group], list) else [weights[group]])]

    if not any(g > 0 for group in ("w_u", "w_xi") for g in gains(group)):
        raise ModelFileError(file, "weights.w_u", "every disturbance weight (w_u, w_xi) is zero: the H2 problem has "
                             "nothing to reject and its controller is zero")
    if not any(g > 0 for group in ("z_los", "z_xi") for g in gains(group)):
        raise ModelFileError(file, "weights.z_los", "every performance weight (z_los, z_xi) is zero: the H2 problem "
                             "has no criterion and its controller is zero")
    req = raw.get("requirements", {})
    _unknown(req, _REQUIREMENT_KEYS, file, "requirements.")
    rolloff_from = req.get("rolloff_from_hz")
    if rolloff_from is not None:
        rolloff_from = _number(rolloff_from, file, "requirements.rolloff_from_hz", positive=True, maximum=1e6)
    if feedback == "accel" and any(g != 0.0 for g, _ in (weights["w_xi"] if isinstance(weights["w_xi"], list)
                                                          else [weights["w_xi"]])):
        raise ModelFileError(file, "weights.w_xi", "modal disturbances with acceleration feedback are not supported: "
                             "the modal-force feedthrough into the accelerometers is not modelled (the report uses "
                             "W_xi = 0, footnote 4)")
    tuned = raw.get("tuned")
    tuned_factors = tuned_model = tuned_source = None
    if tuned is not None:
        _unknown(tuned, _TUNED_KEYS, file, "tuned.")
        fac = tuned.get("factors")
        if not isinstance(fac, dict) or not fac:
            raise ModelFileError(file, "tuned.factors", "a table of weight-group factors, e.g. {z_los = 1.2}")
        _unknown(fac, set(_WEIGHT_KEYS), file, "tuned.factors.")
        tuned_factors = {g: _number(v, file, f"tuned.factors.{g}", positive=True, maximum=1e6) for g, v in fac.items()}
        tuned_model, tuned_source = tuned.get("model"), tuned.get("source")
        if not isinstance(tuned_model, str) or not tuned_model:
            raise ModelFileError(file, "tuned.model", "name the structural model the factors were tuned on")
        tuned_source = text(tuned_source or "", file, "tuned.source")
    max_states = integer(ctl.get("max_states", 60), file, "controller.max_states", minimum=1, maximum=10_000)
    return H2Spec(
        name=text(ctl.get("name", Path(file).stem), file, "controller.name", nonempty=True),
        description=text(ctl.get("description", ""), file, "controller.description"),
        source=text(ctl.get("source", ""), file, "controller.source"), keep_modes=tuple(keep),
        identified=boolean(dm.get("identified", True), file, "design_model.identified"),
        plant=plant, feedback=feedback,
        sample_rate_hz=sample_rate(dm.get("sample_rate_hz", SAMPLE_RATE_HZ), file, "design_model.sample_rate_hz"),
        discretization=method, filters=filters, weights=weights, max_states=max_states, file=file,
        pseudo_integrator=pi, inner_loop=inner, layout=layout, rolloff_from_hz=rolloff_from,
        tuned_factors=tuned_factors, tuned_model=tuned_model, tuned_source=tuned_source)


def design_h2(spec, modes=None, design_plant=None):
    """Synthesize the controller of an :class:`H2Spec` on its design model.

    Parameters
    ----------
    spec : H2Spec or str
        Specification or a name/path for :func:`load_h2_spec`.
    modes : cemsim.modal.Modes, optional
        Modes of the (undamped) CEM (computed when neither ``modes`` nor ``design_plant`` is given). A damped
        specification (HAC/PAS) uses their structure for the banded MSE modes of its layout.
    design_plant : cemsim.plant.ModalPlant, optional
        Use this design plant instead of building one from ``modes``.

    Returns
    -------
    Controller
        u = -C y on the accelerometers (in/s^2). With pseudo-velocity feedback the controller contains the
        pseudo-integrators, C(s) = (K_lvf - K_hac(s)) F(s), F the eq. 3.27/3.51 filter, K_lvf the inner LVF
        gains (zero for V1.1) and K_hac the synthesized H2 controller (u = K_hac v).
    """
    if not isinstance(spec, H2Spec):
        spec = load_h2_spec(spec)
    try:
        return _design_h2(spec, modes, design_plant)
    except CemsimError as exc:  # errors after loading name the specification they come from
        raise naming(exc, spec.file) from None
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:  # numpy, scipy, slycot, python-control
        raise naming(SynthesisError([f"{type(exc).__name__}: {' '.join(str(exc).split())}"]), spec.file) from None


def _design_h2(spec, modes, design_plant):
    if design_plant is None:
        design_plant = _design_plant(spec, modes)
    filters = spec.filter_tfs()
    precondition = inner = None
    if spec.feedback == "pseudo_velocity":
        from cemsim.control.lvf import load_lvf_spec, pseudo_integrator

        precondition = pseudo_integrator(*spec.pseudo_integrator)
        if spec.inner_loop is not None:
            inner = np.asarray(load_lvf_spec(spec.inner_loop).gains, float)
    sm = synthesis_model(design_plant, filters=filters, precondition=precondition, inner_gains=inner, **spec.weights)
    K = h2_synthesis(sm)
    if K.nstates > spec.max_states:
        raise SynthesisError([f"the H2 controller has {K.nstates} states, more than max_states = {spec.max_states}"])
    import control

    name = spec.name.replace(".", "_").replace("-", "_")
    if precondition is None:
        C = control.ss(K.A, K.B, -K.C, -K.D, inputs=list(K.input_labels), outputs=list(K.output_labels), name=name)
    else:
        C = _with_pseudo_integrators(K, precondition, inner, name)
    return Controller(spec.name, C, discretize(C, spec.sample_rate_hz, spec.discretization), spec.sample_rate_hz,
                      spec.discretization, h2_cost(sm, K), sm, plant=spec.plant, layout=spec.layout,
                      hac_states=int(K.nstates), hac=None if precondition is None else K, prefilter=precondition,
                      inner_gains=None if inner is None else tuple(float(g) for g in inner),
                      rolloff_from_hz=spec.rolloff_from_hz)


def _design_plant(spec, modes):
    """The design model of a specification: its kept modes, undamped (Table 2.1 ID) or damped (Table 2.3 ID)."""
    from cemsim.plant import damped_plant, plant_from_modes

    if modes is None:
        from cemsim.modal import solve_modes
        from cemsim.structure import build_structure

        modes = solve_modes(build_structure())
    if max(spec.keep_modes) > len(modes.freq_hz):
        raise ModelFileError(spec.file, "design_model.keep_modes", f"mode {max(spec.keep_modes)} is not among the "
                             f"structure's {len(modes.freq_hz)} modes below 30 Hz")
    options = dict(keep_modes=list(spec.keep_modes), modal_outputs=True, dynamics=False)
    if spec.plant == "damped":
        return damped_plant(modes.structure, spec.layout, identified=spec.identified, undamped_modes=modes, **options)
    return plant_from_modes(modes, identified=spec.identified, **options)


def _with_pseudo_integrators(K, channel, inner, name):
    """u = -C y with C = (K_lvf - K) F: the pseudo-integrators F on the accelerometers, then the H2 controller
    K (u = K v) and the inner LVF gains (u = -K_lvf v); states [filters, K]."""
    import control
    import scipy.linalg as sla

    a, b, c = (np.atleast_2d(np.asarray(m, float)) for m in channel)
    nm = K.ninputs
    Af, Bf, Cf = sla.block_diag(*[a] * nm), sla.block_diag(*[b] * nm), sla.block_diag(*[c] * nm)
    Ak, Bk, Ck, Dk = (np.asarray(m, float) for m in (K.A, K.B, K.C, K.D))
    Kl = np.zeros((K.noutputs, nm)) if inner is None else np.diag(inner)
    nf = Af.shape[0]
    A = np.block([[Af, np.zeros((nf, Ak.shape[0]))], [Bk @ Cf, Ak]])
    B = np.vstack([Bf, np.zeros((Ak.shape[0], nm))])
    C = -np.hstack([(Dk - Kl) @ Cf, Ck])
    D = np.zeros((K.noutputs, nm))
    inputs = [f"accel_{lab.split('_', 1)[1]}" for lab in K.input_labels]
    per = a.shape[0]
    states = [f"pi{i + 1}_{j}" for i in range(nm) for j in range(per)] + [f"k{j}" for j in range(Ak.shape[0])]
    return control.ss(A, B, C, D, inputs=inputs, outputs=list(K.output_labels), states=states, name=name)
