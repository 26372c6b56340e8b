"""Modes of a structural model: eigen solution, energies by element/group/bay, MAC and plain-words names.

The eigenproblem K phi = omega^2 M phi is solved for all modes up to ``fmax`` (default 30 Hz) with
shift-invert Lanczos (:func:`scipy.sparse.linalg.eigsh`) around a small negative shift, so that the
near-zero suspension modes (and the six rigid-body modes of a free structure) are found as well. Mode
shapes are mass-normalized (phi^T M phi = 1) on every DOF.

Eigen solvers are pluggable: any callable ``solver(K, M, k, sigma) -> (omega2, phi)`` with the
documented type :data:`EigenSolver` can be passed; :func:`eigsh_shift_invert` and :func:`dense_eigh`
are supplied.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cemsim.errors import StructureError
from cemsim.structure.assembly import cross_matrix
from cemsim.structure.model import StructuralModel

__all__ = ["EigenSolver", "ElementEnergy", "Modes", "RESIDUAL_TOLERANCE", "dense_eigh", "eigen_residuals",
           "eigsh_shift_invert", "mac", "solve_modes"]

#: Largest relative residual (:func:`eigen_residuals`) of an eigenpair :func:`solve_modes` returns: it bounds the
#: relative error of omega^2 (that of the frequency is half of it: 5e-5, beyond the 3-4 digits of any table
#: compared). Measured: the CEM's modes below 30 Hz at the default shift 8e-8 at most; conftest's free truss 1.2e-5
#: (frequency error 2e-7); a pendulum on a 1e-6-kg cable 13 decades stiffer (tests/test_closed_form.py) 7e-6,
#: the round-off of K phi against its lightest masses; the free truss 1000 times stiffer 1.4 at the default shift
#: (frequency errors to 3e-2), 9e-9 at a shift of fmax / 8.
RESIDUAL_TOLERANCE = 1e-4

#: ``solver(K, M, k, sigma) -> (omega2, phi)``: the k eigenpairs of K phi = omega2 M phi nearest sigma,
#: ascending, phi M-normalized (columns).
EigenSolver = Callable[[sp.spmatrix, sp.spmatrix, int, float], tuple]

_TWO_PI = 2.0 * np.pi


def eigsh_shift_invert(K, M, k, sigma):
    """Shift-invert Lanczos via :func:`scipy.sparse.linalg.eigsh` (the default :data:`EigenSolver`).

    The Lanczos start vector is fixed (a seeded random vector), so the same matrices give the same modes on every
    run: ARPACK's own random start made results differ by ~1e-8 from run to run.
    """
    v0 = np.random.default_rng(20261213).standard_normal(K.shape[0])
    w2, phi = spla.eigsh(K.tocsc(), k=k, M=M.tocsc(), sigma=sigma, which="LM", mode="normal", v0=v0)
    order = np.argsort(w2)
    return w2[order], phi[:, order]


def dense_eigh(K, M, k, sigma):
    """Dense shift-invert eigen solution (small systems and references), the k modes nearest sigma.

    The problem is solved as the symmetric standard problem C^-1 M C^-T y = mu y with
    C C^T = K - sigma M (Cholesky) and omega^2 = sigma + 1/mu, so that the low modes keep their
    accuracy when the stiffnesses span many decades (a plain dense ``eigh`` of (K, M) loses the low
    eigenvalues to round-off relative to the highest). Falls back to ``eigh(K, M)`` when K - sigma M
    is not positive definite (a structure with negative stiffness).
    """
    Kd, Md = K.toarray(), M.toarray()
    n = Kd.shape[0]
    k = min(k, n)
    try:
        C = sl.cholesky(Kd - sigma * Md, lower=True)
    except sl.LinAlgError:
        return sl.eigh(Kd, Md, subset_by_index=[0, k - 1])
    A = sl.solve_triangular(C, sl.solve_triangular(C, Md, lower=True).T, lower=True)
    mu, Y = sl.eigh(0.5 * (A + A.T), subset_by_index=[n - k, n - 1])
    order = np.argsort(-mu)
    mu, Y = mu[order], Y[:, order]
    phi = sl.solve_triangular(C.T, Y, lower=False)
    return sigma + 1.0 / mu, phi


def mac(phi_a, phi_b, weight=None):
    """Modal assurance criterion matrix between two sets of mode shapes (columns).

    MAC_ij = |phi_a_i^T W phi_b_j|^2 / ((phi_a_i^T W phi_a_i)(phi_b_j^T W phi_b_j)), W = I by default.

    Examples
    --------
    >>> import numpy as np
    >>> float(mac(np.array([[1.0], [0.0]]), np.array([[2.0], [0.0]]))[0, 0])
    1.0
    """
    a = np.asarray(phi_a, float)
    b = np.asarray(phi_b, float)
    a = a[:, None] if a.ndim == 1 else a
    b = b[:, None] if b.ndim == 1 else b
    wb = b if weight is None else weight @ b
    wa = a if weight is None else weight @ a
    cross = a.T @ wb
    return cross ** 2 / np.outer(np.einsum("ij,ij->j", a, wa), np.einsum("ij,ij->j", b, wb))


@dataclass(frozen=True)
class ElementEnergy:
    """Strain energy of every element (rows) in every mode (columns), split into elastic and geometric.

    ``elastic.sum(axis=0) == phi^T K_e phi / 2`` and ``geometric.sum(axis=0) == phi^T K_g phi / 2``
    (for mass-normalized modes the total is omega^2 / 2).
    """

    ids: np.ndarray
    groups: tuple
    bays: np.ndarray  # -1 where an element has no bay
    kinds: tuple
    components: tuple
    elastic: np.ndarray
    geometric: np.ndarray

    @property
    def total(self):
        return self.elastic + self.geometric

    def shares(self, by="group", elastic_only=True):
        """Percent of each mode's total strain energy per group (or ``"component"``, ``"kind"``).

        Returns a dict name -> array over modes. The denominator is the total (elastic + geometric)
        modal strain energy V of eq. 4.19; the numerator the elastic part (or the total).
        """
        labels = {"group": self.groups, "component": self.components, "kind": self.kinds}[by]
        num = self.elastic if elastic_only else self.total
        denom = self.total.sum(axis=0)
        denom = np.where(denom > 0, denom, 1.0)
        out = defaultdict(lambda: 0.0)
        for k, name in enumerate(labels):
            out[name] = out[name] + num[k]
        return {name: 100.0 * v / denom for name, v in out.items()}

    def bay_shares(self, group, elastic_only=True):
        """Percent strain energy per bay of one group: dict bay -> array over modes."""
        num = self.elastic if elastic_only else self.total
        denom = self.total.sum(axis=0)
        denom = np.where(denom > 0, denom, 1.0)
        out = defaultdict(lambda: 0.0)
        for k, g in enumerate(self.groups):
            if g == group:
                out[int(self.bays[k])] = out[int(self.bays[k])] + num[k]
        return {bay: 100.0 * v / denom for bay, v in sorted(out.items())}


@dataclass(frozen=True)
class Modes:
    """Normal modes of a :class:`~cemsim.structure.model.StructuralModel` (immutable).

    Attributes
    ----------
    structure : StructuralModel
    omega2 : ndarray
        Eigenvalues omega^2 (rad^2/s^2), ascending.
    phi : ndarray, shape (ndof, n_modes)
        Mass-normalized mode shapes on every DOF (SI).
    """

    structure: StructuralModel
    omega2: np.ndarray
    phi: np.ndarray

    @property
    def freq_hz(self):
        """Natural frequencies (Hz); near-zero negative round-off is shown as 0."""
        return np.sqrt(np.clip(self.omega2, 0.0, None)) / _TWO_PI

    @property
    def omega(self):
        return np.sqrt(np.clip(self.omega2, 0.0, None))

    def __len__(self):
        return self.phi.shape[1]

    def select(self, indices):
        """A new :class:`Modes` with the given 0-based mode indices."""
        idx = np.asarray(indices, int)
        return Modes(self.structure, self.omega2[idx], self.phi[:, idx])

    # --- energies --------------------------------------------------------------------------------
    def element_energy(self):
        """Per-element elastic and geometric modal strain energies (see :class:`ElementEnergy`)."""
        cached = self.__dict__.get("_energy")
        if cached is None:
            cached = element_energy(self.structure, self.phi)
            object.__setattr__(self, "_energy", cached)
        return cached

    def kinetic_energy_by_component(self):
        """Fraction of each mode's kinetic energy per component (dict name -> array over modes)."""
        s = self.structure
        layout = s.layout
        n = layout.n_nodes
        node_phi = self.phi[: 3 * n].reshape(n, 3, -1)
        node_ke = layout.node_mass[:, None] * np.einsum("ijk,ijk->ik", node_phi, node_phi)
        out = defaultdict(lambda: 0.0)
        for i, comp in enumerate(s.definition.node_component):
            out[comp] = out[comp] + node_ke[i]
        for p, payload in enumerate(s.definition.payloads):
            dof = layout.payload_dof0[p] + np.arange(6)
            block = s.M[dof][:, dof].toarray()
            v = self.phi[dof]
            out["payload:" + payload.name] = out["payload:" + payload.name] + np.einsum("im,ij,jm->m", v, block, v)
        total = sum(out.values())
        total = np.where(total > 0, total, 1.0)
        return {k: v / total for k, v in out.items()}

    def mac(self, other):
        """MAC matrix against another :class:`Modes` of a model with the same DOFs (mass-weighted)."""
        if other.phi.shape[0] != self.phi.shape[0]:
            raise ValueError("MAC needs mode shapes on the same DOFs")
        return mac(self.phi, other.phi, self.structure.M)

    def describe(self):
        """Plain-words description of every mode from its energy and motion pattern (list of str)."""
        from cemsim.modal_names import describe_modes

        cached = self.__dict__.get("_names")
        if cached is None:
            cached = describe_modes(self)
            object.__setattr__(self, "_names", cached)
        return cached

    def table(self):
        """List of dicts ``{"index": 1-based, "freq_hz", "description"}``."""
        names = self.describe()
        return [{"index": k + 1, "freq_hz": float(f), "description": names[k]}
                for k, f in enumerate(self.freq_hz)]


def element_energy(structure, phi):
    """Per-element strain energies (elastic, geometric) of mode shapes ``phi`` (ndof x n)."""
    layout = structure.layout
    definition = structure.definition
    xyz = structure.xyz
    n = layout.n_nodes
    node_phi = phi[: 3 * n].reshape(n, 3, -1)
    i, j = layout.member_nodes[:, 0], layout.member_nodes[:, 1]
    d = xyz[j] - xyz[i]
    length = np.linalg.norm(d, axis=1)
    unit = d / length[:, None]
    dphi = node_phi[j] - node_phi[i]  # (m, 3, modes)
    delta = np.einsum("mi,mik->mk", unit, dphi)
    u_e = 0.5 * layout.member_stiffness[:, None] * delta ** 2
    u_g = 0.5 * (structure.member_forces / length)[:, None] * (np.einsum("mik,mik->mk", dphi, dphi) - delta ** 2)
    ids = [m.id for m in definition.members]
    groups = [m.group for m in definition.members]
    bays = [m.bay if m.bay is not None else -1 for m in definition.members]
    kinds = [m.kind for m in definition.members]
    comps = [m.component for m in definition.members]
    se, sg = [u_e], [u_g]
    for s, spring in enumerate(layout.springs):
        k = np.asarray(spring.stiffness)
        u_node = node_phi[spring.node]
        if spring.payload < 0:
            delta_s = u_node
            geo = np.zeros(phi.shape[1])
        else:
            p0 = layout.payload_dof0[spring.payload]
            f = structure.spring_forces[s]
            a = xyz[spring.node] - f / k - structure.payload_cg[spring.payload]  # as in the assembly
            theta = phi[p0 + 3: p0 + 6]
            delta_s = u_node - phi[p0: p0 + 3] + cross_matrix(a) @ theta
            G = (f @ a) * np.eye(3) - 0.5 * (np.outer(f, a) + np.outer(a, f))
            geo = 0.5 * np.einsum("im,ij,jm->m", theta, G, theta)
        se.append((0.5 * np.einsum("i,im->m", k, delta_s ** 2))[None])
        sg.append(geo[None])
        ids.append(spring.id)
        groups.append(spring.group)
        bays.append(-1)
        kinds.append(spring.kind)
        comps.append("suspension device" if spring.kind == "device" else
                     ("payload" if spring.kind == "attachment" else "ground"))
    return ElementEnergy(np.array(ids), tuple(groups), np.array(bays), tuple(kinds), tuple(comps),
                         np.vstack(se), np.vstack(sg))


def eigen_residuals(K, M, omega2, phi):
    """Relative residuals of eigenpairs of K phi = omega^2 M phi (phi M-normalized, columns).

    rho_i = ||K phi_i - omega2_i M phi_i||_{M^-1} / (|omega2_i| + lambda_0): the M^-1 norm of the residual bounds
    the distance of omega2_i to an exact eigenvalue (for phi_i^T M phi_i = 1), so rho_i bounds its relative error.
    lambda_0 = sqrt(eps) ||K||_1 / ||M||_1 is the level below which an eigenvalue is numerically zero (a free body's
    rigid-body modes, whose residual cannot fall below the round-off of K phi).

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> K, M = sp.diags([2.0, 8.0]), sp.diags([2.0, 2.0])
    >>> bool(eigen_residuals(K, M, np.array([1.0, 4.0]), np.diag([2 ** -0.5, 2 ** -0.5])).max() < 1e-15)
    True
    """
    K, M = sp.csc_matrix(K), sp.csc_matrix(M)
    R = K @ phi - (M @ phi) * omega2
    solve = spla.factorized(M)
    norm = np.sqrt(np.abs(np.einsum("im,im->m", R, np.column_stack([solve(R[:, i]) for i in range(R.shape[1])])
                                    if R.shape[1] else np.zeros_like(R))))
    m_norm = spla.norm(M, 1)
    floor = np.sqrt(np.finfo(float).eps) * spla.norm(K, 1) / m_norm if m_norm > 0 else 0.0
    denominator = np.abs(omega2) + floor
    with np.errstate(divide="ignore", invalid="ignore"):  # K = 0 (no stiffness at all): exact zero pairs are exact
        return np.where(denominator > 0, norm / denominator, np.where(norm > 0, np.inf, 0.0))


def solve_modes(structure: StructuralModel, fmax=30.0, solver: EigenSolver | None = None, shift_hz=0.05,
                max_modes=None, expected_modes=None):
    """All modes of ``structure`` below ``fmax`` (Hz), mass-normalized.

    Parameters
    ----------
    structure : StructuralModel
    fmax : float
        Upper frequency (Hz); every mode below it is returned, in ascending order.
    solver : EigenSolver, optional
        Eigen solver; default :func:`eigsh_shift_invert` (or :func:`dense_eigh` below 60 DOF).
    shift_hz : float
        The shift is sigma = -(2 pi shift_hz)^2 (rad^2/s^2): negative, so K - sigma M is positive definite
        even for a free structure. Every eigenpair's relative residual (:func:`eigen_residuals`) is checked
        against :data:`RESIDUAL_TOLERANCE`; above it the solution is repeated with a shift of fmax / 8 and then
        fmax / 2 (a stiff model loses precision in K - sigma M when |sigma| is tiny against its highest
        eigenvalues), and a StructureError is raised when none meets it.
    max_modes : int, optional
        Safety cap on the number of modes (default: all DOFs).
    expected_modes : int, optional
        How many modes to ask the solver for first (e.g. the count of a similar model); the request
        grows until every mode below ``fmax`` is found.

    Raises
    ------
    StructureError
        For a structure with negative stiffness (unstable static state) or, when it is suspended, with
        zero-frequency mechanisms (not supported), or when no shift gives eigenpairs within
        :data:`RESIDUAL_TOLERANCE`.
    """
    if not fmax > 0:
        raise ValueError(f"fmax must be positive, not {fmax}")
    K = structure.K
    M = structure.M
    if solver is None:
        solver = dense_eigh if K.shape[0] < 60 else eigsh_shift_invert
    tried = []
    for shift in dict.fromkeys((float(shift_hz), fmax / 8.0, fmax / 2.0)):
        w2, phi = _solve(structure, fmax, solver, shift, max_modes, expected_modes)
        kept = w2 <= (_TWO_PI * fmax) ** 2  # the pairs returned
        rho = eigen_residuals(K, M, w2[kept], phi[:, kept])
        worst = int(np.argmax(rho)) if rho.size else 0
        tried.append((shift, float(rho[worst]) if rho.size else 0.0, worst))
        if not rho.size or rho[worst] <= RESIDUAL_TOLERANCE:
            break
    else:
        raise StructureError(f"model {structure.name!r}: inaccurate eigenpairs: relative residual "
                             + "; ".join(f"{r:.2g} (mode {i + 1}) at shift {s:g} Hz" for s, r, i in tried)
                             + f", above {RESIDUAL_TOLERANCE:g}")
    return _checked_modes(structure, fmax, w2, phi)


def _solve(structure, fmax, solver, shift_hz, max_modes, expected_modes):
    """Eigenpairs up to beyond ``fmax`` at the shift of ``shift_hz`` (Hz), M-normalized."""
    K = structure.K
    M = structure.M
    ndof = K.shape[0]
    sigma = -(_TWO_PI * shift_hz) ** 2
    limit = (_TWO_PI * fmax) ** 2
    cap = ndof if max_modes is None else min(max_modes, ndof)
    k = min(cap, int(expected_modes) + 8 if expected_modes else 40)
    while True:
        kk = k if solver is dense_eigh or k < ndof - 1 else ndof - 2
        try:
            w2, phi = solver(K, M, kk, sigma)
        except (spla.ArpackError, np.linalg.LinAlgError, RuntimeError) as exc:  # ARPACK, SuperLU, LAPACK
            raise StructureError(f"model {structure.name!r}: the eigen solution failed at the shift of {shift_hz:g} "
                                 f"Hz: {' '.join(str(exc).split())}") from None
        if w2[-1] > limit or kk >= cap or kk >= ndof - 2:
            break
        k = min(cap, 2 * k)
    # mass-normalize (solvers usually do; enforce it)
    norms = np.sqrt(np.einsum("im,im->m", phi, M @ phi))
    return w2, phi / norms


def _checked_modes(structure, fmax, w2, phi):
    """The :class:`Modes` below ``fmax`` after the checks of :func:`solve_modes` (negative stiffness, mechanisms)."""
    limit = (_TWO_PI * fmax) ** 2
    scale = max(abs(w2).max(), 1.0)
    if np.any(w2 < -1e-6 * scale - 1e-3):
        worst = int(np.argmin(w2))
        dof = structure.dof_labels[np.argmax(abs(phi[:, worst]))]
        raise StructureError(f"model {structure.name!r} has negative stiffness (omega^2 = {w2[worst]:.3g}): its "
                             f"static state is unstable (dominant DOF {dof})")
    supported = bool(structure.definition.cables or structure.definition.ground_springs)
    if supported:
        zero = np.flatnonzero(np.sqrt(np.clip(w2, 0, None)) / _TWO_PI < 1e-3)
        if zero.size:
            worst = zero[0]
            raise StructureError(f"model {structure.name!r} is not supported: {zero.size} mode(s) at zero frequency "
                                 f"(mechanism; dominant DOF {structure.dof_labels[np.argmax(abs(phi[:, worst]))]})")
    keep = w2 <= limit
    modes = Modes(structure, w2[keep], phi[:, keep])
    return modes
