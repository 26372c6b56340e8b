"""The damper struts of a layout as causal Prony/ADF elements, for the time-domain models.

Each damped member of a :class:`~cemsim.damping.data.DamperLayout` gets the Prony series of its damper type
(:mod:`cemsim.damping.prony`: a spring ``k_inf`` in parallel with Maxwell arms, one internal coordinate per
arm) fitted to a property source at a temperature:

* ``"measured"``: the band data of Table 4.12 (75 deg F), through :class:`~cemsim.damping.prony.BandTarget`;
* ``"predicted"``: Table 4.10 (70 deg F, DYAD 606 data), likewise;
* ``"design"``: the damper design equations (eqs. 4.20-4.44) with the DYAD 606 law at ``temperature_F``
  (:class:`~cemsim.damping.mse.DesignProperties`), fitted over 1-30 Hz by :func:`~cemsim.damping.prony.fit_prony_to`.

The band sources are tables at one temperature each: asking them for another raises :class:`PronyError`
(use ``"design"`` for temperature studies).

:func:`prony_dampers` returns a :class:`PronyDampers`, the one object the two damped time-domain models take:

* the full exudyn model (:class:`cemsim.structure.exudyn_dynamics.FullModel` with ``dampers=``,
  :func:`cemsim.fullsim.simulate_full`), where each strut's elastic stiffness is replaced by its ADF element;
* the reduced ADF model (:func:`modal_viscoelastic` and :func:`cemsim.plant.build.damped_plant` with
  ``form="adf"``), the same struts in modal coordinates (:meth:`PronySeries.modal_equivalent`).

:class:`PronyProperties` is the same series as a :data:`~cemsim.damping.mse.PropertySource` (storage stiffness and
loss factor of the series at any frequency), so that banded MSE, the exact complex modes and the direct
complex-stiffness solve of :mod:`cemsim.crosscheck` can run on exactly the law the time-domain models simulate.

The reduced ADF model
---------------------
Basis: the real modes ``Phi`` below ``fmax_hz`` of the structure whose damper struts have the series' storage
stiffness ``k_b = K'(f_basis)`` at ``basis_hz`` (the static state, its geometric stiffness included, is the
undamped model's, as in the full model and in :mod:`cemsim.damping.complex_modes`). With the strut elongations per
unit modal coordinate ``g_d = b_d^T Phi`` (m per unit), the modal equations are ::

    xi'' + D xi' + (Omega_b^2 - sum_d k_b,d g_d g_d^T + sum_d (k_inf,d + sum_j k_j,d) g_d g_d^T) xi
         - sum_d sum_j k_j,d g_d z_dj = Phi^T B f
    c_j,d z_dj' + k_j,d z_dj - k_j,d g_d^T xi = 0

i.e. the basis' damper stiffness is taken out and each strut's ADF blocks put in, so that the dynamic stiffness of
the modal model at any frequency is ``Omega_b^2 + sum_d (K*_d(omega) - k_b,d) g_d g_d^T - omega^2 + i omega D``:
the full model's, Galerkin-projected on the basis. ``D`` is the inherent damping (default ``2 zeta_0 Omega_b``,
zeta_0 = 0.1 %, the plant's :data:`~cemsim.plant.build.DEFAULT_DAMPING`). The damping is not proportional: the
modes couple through the struts, and each mode's damping is that of its pole, not a modal value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cemsim.damping.prony import (
    BAND_DATA_TEMPERATURE_F,
    PronyError,
    band_target,
    fit_prony_to,
)

__all__ = ["DEFAULT_BASIS_HZ", "PRONY_SOURCES", "ModalViscoelastic", "PronyDampers", "PronyProperties",
           "modal_viscoelastic", "prony_dampers"]

#: Property sources of :func:`prony_dampers`.
PRONY_SOURCES = ("measured", "predicted", "design")

#: Frequency (Hz) at which the damper struts take their storage stiffness in the reduced model's real-mode basis:
#: the middle (geometric mean) of the 1-30 Hz band where the report's modes of interest lie.
DEFAULT_BASIS_HZ = 5.0


@dataclass(frozen=True)
class PronyDampers:
    """The damped members of a layout with the Prony series of their type.

    Attributes
    ----------
    layout : str
        Layout name.
    members : ndarray of int
        Damped members (0-based positions in ``definition.members``), one per damper.
    types : tuple of str
        Damper type of each damped member.
    series : dict
        Damper type -> :class:`~cemsim.damping.prony.PronySeries` (node-to-node, N/m, s).
    fits : dict
        Damper type -> :class:`~cemsim.damping.prony.PronyFit` (the fit's residual against its target).
    source : str
        ``"measured"``, ``"predicted"`` or ``"design"``.
    temperature_F : float
        Temperature (deg F) of the properties.
    """

    layout: str
    members: np.ndarray
    types: tuple
    series: dict
    fits: dict = field(default_factory=dict)
    source: str = "measured"
    temperature_F: float = 75.0

    def __post_init__(self):
        members = np.asarray(self.members, int).ravel()
        members.setflags(write=False)
        object.__setattr__(self, "members", members)
        object.__setattr__(self, "types", tuple(self.types))
        if len(self.types) != members.size:
            raise PronyError(f"{members.size} damped members but {len(self.types)} damper types")
        missing = sorted(set(self.types) - set(self.series))
        if missing:
            raise PronyError(f"no Prony series for damper type(s) {', '.join(missing)}")

    def __len__(self):
        return int(self.members.size)

    @property
    def description(self):
        """One line: layout, count, source and temperature."""
        return (f"{self.layout}: {len(self)} Prony/ADF struts, {self.source} properties at "
                f"{self.temperature_F:g} deg F")

    @property
    def n_internal(self):
        """Internal coordinates (Maxwell arms) over all struts."""
        return int(sum(self.series[t].n_arms for t in self.types))

    def series_of_member(self):
        """The :class:`PronySeries` of each damped member, in :attr:`members` order (tuple)."""
        return tuple(self.series[t] for t in self.types)

    def summary(self):
        """JSON-ready: layout, source, temperature, and per type the arms, k_inf (N/m) and fit errors (%)."""
        types = {}
        for t, s in sorted(self.series.items()):
            fit = self.fits.get(t)
            types[t] = {"count": int(sum(1 for x in self.types if x == t)), "arms": s.n_arms, "k_inf_n_per_m": s.k_inf,
                        "arm_stiffness_n_per_m": list(s.stiffness), "tau_s": list(s.tau),
                        "max_storage_error_pct": None if fit is None else 100 * fit.max_storage_error,
                        "max_loss_factor_error_pct": None if fit is None else 100 * fit.max_loss_factor_error}
        return {"layout": self.layout, "source": self.source, "temperature_F": self.temperature_F,
                "dampers": len(self), "internal_coordinates": self.n_internal, "types": types}


def _design_target(properties, damper_type):
    def target(f_hz):
        f = np.atleast_1d(np.asarray(f_hz, float))
        out = np.empty(f.shape, complex)
        for i, x in enumerate(f.ravel()):
            k, eta = properties.at_frequency(damper_type, float(x))
            out.flat[i] = k * (1.0 + 1j * eta)
        return out

    target.description = f"{damper_type}, design equations with the VEM law at {properties.temperature_F:g} deg F"
    return target


def prony_dampers(structure, layout="phase2_60", source="measured", temperature_F=None, *, table=None,
                  design=None, **fit_options):
    """The damper struts of ``layout`` as Prony/ADF elements of a property source at a temperature.

    Parameters
    ----------
    structure : StructuralModel
        The undamped structure (names the members).
    layout : str, path or DamperLayout
        Damper layout (default ``"phase2_60"``, Table 4.9).
    source : {"measured", "predicted", "design"}
        Property source (module docstring).
    temperature_F : float, optional
        Temperature (deg F). The band sources are at their own (75 / 70 deg F; another value raises); the design
        equations default to 75 deg F.
    table : BandTable, optional
        Band table (default :func:`cemsim.damping.data.load_bands`).
    design : DesignProperties, optional
        A prebuilt design property source (``source="design"``; its temperature is used).
    **fit_options
        Passed to :func:`~cemsim.damping.prony.fit_prony_to` (``n_arms``, ``f_range``, tolerances).

    Returns
    -------
    PronyDampers

    Raises
    ------
    PronyError
        For an unknown source, a temperature the band source does not have, or a type that cannot be fitted.
    """
    from cemsim.damping.data import DamperLayout, load_bands, load_layout
    from cemsim.damping.mse import DesignProperties, damper_members

    if source not in PRONY_SOURCES:
        raise PronyError(f"property source must be one of {', '.join(PRONY_SOURCES)}, not {source!r}")
    lay = layout if isinstance(layout, DamperLayout) else load_layout(layout)
    table = load_bands() if table is None else table
    if source == "design":
        if design is None:
            design = DesignProperties(75.0 if temperature_F is None else float(temperature_F))
        elif temperature_F is not None and float(temperature_F) != design.temperature_F:
            raise PronyError(f"design properties at {design.temperature_F:g} deg F, not {temperature_F:g} deg F")
        temperature = design.temperature_F
        types_known = design.types.names
    else:
        temperature = BAND_DATA_TEMPERATURE_F[source]
        if temperature_F is not None and not np.isclose(float(temperature_F), temperature):
            raise PronyError(f"the {source} band data are at {temperature:g} deg F, not {float(temperature_F):g} "
                             f"deg F; use source='design' for another temperature")
        types_known = table.types
    idx, types = damper_members(structure, lay, list(types_known))
    fits = {}
    for t in sorted(set(types)):
        if source == "design":
            fits[t] = fit_prony_to(_design_target(design, t), **fit_options)
        else:
            target = band_target(t, source, table)
            fits[t] = fit_prony_to(target, f_extra_hz=target.f_hz, **fit_options)
    return PronyDampers(lay.name, idx, tuple(types), {t: f.series for t, f in fits.items()}, fits, source,
                        float(temperature))


class PronyProperties:
    """A :class:`PronyDampers`' series as a property source: (storage stiffness N/m, loss factor) at any frequency.

    ``at_band`` takes the band's reference frequency. Lets banded MSE,
    :func:`~cemsim.damping.complex_modes.exact_damping` and :func:`cemsim.crosscheck.frequency_crosscheck` run on the
    law the time-domain models simulate.
    """

    #: the law continues off the real axis: :func:`~cemsim.damping.complex_modes.exact_damping` evaluates it at the pole
    analytic = True

    def __init__(self, dampers):
        self.dampers = dampers
        self.name = f"Prony ({dampers.source}, {dampers.temperature_F:g} F)"

    def complex_stiffness_at(self, damper_type, s):
        """``K*(s) = k_inf + sum_j k_j s tau_j / (1 + s tau_j)`` (N/m) at a complex frequency ``s`` (rad/s)."""
        series = self.dampers.series[damper_type]
        st = complex(s) * np.asarray(series.tau)
        return complex(series.k_inf + np.sum(np.asarray(series.stiffness) * st / (1.0 + st)))

    def at_frequency(self, damper_type, f_hz):
        k = complex(self.dampers.series[damper_type].complex_stiffness(max(float(f_hz), 1e-9)))
        return k.real, k.imag / k.real

    def at_band(self, damper_type, band):
        return self.at_frequency(damper_type, band.ref_hz)


# ----------------------------------------------------------------------------------------------------
# The reduced model in modal coordinates
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModalViscoelastic:
    """The reduced ADF model's data: real-mode basis and the struts in its coordinates.

    Attributes
    ----------
    freq_hz : ndarray
        Basis natural frequencies (Hz), dampers at their storage stiffness at ``basis_hz``.
    phi : ndarray, shape (ndof, n)
        Mass-normalized basis shapes.
    elongation : ndarray, shape (n_dampers, n)
        ``g_d = b_d^T Phi``: each strut's elongation per unit modal coordinate (m per unit).
    basis_stiffness : ndarray, shape (n_dampers,)
        ``k_b,d`` (N/m), the strut stiffness held in the basis' ``Omega_b^2``.
    dampers : PronyDampers
    basis_hz : float
    n_modes : int
        The first ``n_modes`` columns are real modes (below ``fmax_hz``); the rest are the struts' residual vectors.
    """

    freq_hz: np.ndarray
    phi: np.ndarray
    elongation: np.ndarray
    basis_stiffness: np.ndarray
    dampers: PronyDampers
    basis_hz: float
    n_modes: int = 0


def strut_directions(structure, members):
    """Unit vectors (n, 3) from node i to node j of ``members`` at the static state, and the node pairs (n, 2)."""
    nodes = structure.layout.member_nodes[np.asarray(members, int)]
    d = structure.xyz[nodes[:, 1]] - structure.xyz[nodes[:, 0]]
    return d / np.linalg.norm(d, axis=1)[:, None], nodes


def _strut_load_matrix(structure, members):
    """Unit axial force pairs of ``members`` on the DOFs: sparse (ndof, n), column d = b_d (1/m per N... N per N)."""
    import scipy.sparse as sp

    unit, nodes = strut_directions(structure, members)
    rows, cols, vals = [], [], []
    for d, ((a, b), n) in enumerate(zip(nodes, unit)):
        rows += [3 * a, 3 * a + 1, 3 * a + 2, 3 * b, 3 * b + 1, 3 * b + 2]
        cols += [d] * 6
        vals += list(-n) + list(n)
    return sp.csc_matrix((vals, (rows, cols)), shape=(structure.ndof, len(nodes)))


def _augmented_basis(basis, modes, loads, tolerance=1e-8):
    """Real modes plus the static residual vectors of the strut loads (modal truncation augmentation).

    The static responses ``K_b^-1 b_d`` of the basis structure to each strut's unit force pair, with their
    components along the kept modes removed, are M-orthonormalized (an SVD drops dependent ones, relative
    ``tolerance``) and the basis' eigenproblem is solved on the span of modes and vectors: the kept modes come back
    unchanged and the vectors become M- and K-orthogonal Ritz vectors above ``fmax``. They carry the struts' local
    deformation, which the modes below 30 Hz alone do not: without them the damping of the heavily damped modes
    of phase2_60 is 8-18 % off the full model's poles.
    """
    import scipy.linalg as sl
    import scipy.sparse.linalg as spla

    K = basis.K.tocsc()
    M = basis.M.tocsc()
    phi = modes.phi
    R = spla.splu(K).solve(loads.toarray())
    R -= phi @ (phi.T @ (M @ R))
    # M-orthonormal basis of the residual vectors' span
    G = R.T @ (M @ R)
    G = 0.5 * (G + G.T)
    w, V = np.linalg.eigh(G)
    keep = w > tolerance * w.max()
    R = R @ (V[:, keep] / np.sqrt(w[keep]))
    R -= phi @ (phi.T @ (M @ R))
    Kr = R.T @ (K @ R)
    Mr = R.T @ (M @ R)
    lam, Y = sl.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T))
    ritz = R @ Y
    freq = np.sqrt(np.maximum(lam, 0.0)) / (2.0 * np.pi)
    return np.concatenate([modes.freq_hz, freq]), np.hstack([phi, ritz])


def modal_viscoelastic(structure, dampers, fmax_hz=30.0, basis_hz=DEFAULT_BASIS_HZ, solver=None,
                       residual_vectors=True):
    """The basis and modal strut data of the reduced ADF model (module docstring).

    Parameters
    ----------
    structure : StructuralModel
        The undamped structure.
    dampers : PronyDampers
    fmax_hz : float
        Highest basis mode kept (Hz).
    basis_hz : float
        Frequency (Hz) of the storage stiffness the struts have in the basis.
    residual_vectors : bool
        Augment the modes with the struts' static residual vectors (Ritz vectors above ``fmax_hz``, one per strut
        at most; default): the struts' local deformation, without which the reduced model's pole damping depends on
        ``basis_hz`` and is 8-18 % off the full model's for the heavily damped modes.

    Returns
    -------
    ModalViscoelastic
    """
    from cemsim.modal import solve_modes

    if not (np.isfinite(basis_hz) and basis_hz > 0):
        raise PronyError(f"basis_hz must be a frequency > 0 Hz, not {basis_hz!r}")
    k_b = np.array([float(s.storage(basis_hz)) for s in dampers.series_of_member()])
    basis = structure.with_member_stiffness(dampers.members, k_b, static_update=False)
    modes = solve_modes(basis, fmax=fmax_hz, solver=solver)
    if residual_vectors and len(dampers):
        freq, phi = _augmented_basis(basis, modes, _strut_load_matrix(structure, dampers.members))
    else:
        freq, phi = np.asarray(modes.freq_hz, float), modes.phi
    g = np.asarray((_strut_load_matrix(structure, dampers.members).T @ phi))
    return ModalViscoelastic(freq, phi, g, k_b, dampers, float(basis_hz), int(modes.freq_hz.size))
