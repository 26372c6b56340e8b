"""The CEM plant in modal form (report §2.2.2-2.2.6, Appendix A ``cem``/``fem2sys``).

Each kept mode i obeys xi_i'' + 2 zeta_i omega_i xi_i' + omega_i^2 xi_i = sum_j h_ij T_j (eqs. 2.1-2.3,
mass-normalized modes, T in N). Every structural output is a modal sum

    y_p = sum_i [ c_disp[p, i] xi_i + c_vel[p, i] xi_i' + c_acc[p, i] xi_i'' ],

so an accelerometer (eq. 2.5) has ``c_acc = h`` (translation along its axis) and
``c_disp = g cos(alpha) phi`` (gravity term), a velocity output has ``c_vel = h``, a LOS output (eq. 2.7)
has ``c_disp = phi_x`` or ``phi_y`` of its gimbal payload and a modal coordinate ``c_disp = e_k``.

Signals: inputs ``thruster_1..8`` (V); outputs ``accel_1..8`` (m/s^2), ``vel_1..8`` (m/s),
``oss1_x oss1_y oss2_x oss2_y oss4_x oss4_y`` (rad), ``xi_<mode number>``. The thruster dynamics
(eq. 2.8, Table 2.2) act on every input; the anti-aliasing filter (eq. 2.9 corrected, see
:mod:`cemsim.plant.blocks`) and the one-sample Padé delay act on the measured outputs (accelerometers and
velocities: ``cem`` puts the computational delay on the sensor outputs); LOS and modal outputs are
criterion outputs without sensor dynamics.

Two forms of the structural part (``ModalPlant.form``):

* ``"modal"`` (the report's): uncoupled modes, each with its own ``omega`` and ``zeta`` (for the damped
  structure, real modes with MSE modal damping);
* ``"adf"``: the same real-mode coordinates, coupled through viscoelastic struts in modal coordinates
  (:class:`ViscoelasticStruts`, the reduced model of :mod:`cemsim.damping.adf`): a non-proportionally damped
  second-order system plus one first-order internal state per Maxwell arm,

      xi'' + D xi' + K xi + K_xz z = h^T T,    z' = (G_arm xi - z) / tau_arm,

  whose states are ``[xi_1, xi_1', ..., xi_n, xi_n', z_1, ..., z_p]``, so every consumer of the state space
  (H2 synthesis, loop assembly, closed-loop damping by modal states) sees the modal states where it expects them.
  Its ``omega`` and ``zeta`` are those of its poles, each tracked to the mode whose coordinate dominates it
  (the values that frequency grids, mode naming and the dwell tests need); the dynamics are the coupled ones.

The output definitions (``c_disp``, ``c_vel``, ``c_acc`` on the modal coordinates) are the same in both forms.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from cemsim.errors import CemsimError
from cemsim.plant.blocks import (
    SAMPLE_RATE_HZ,
    TransferFunction,
    bessel_filter,
    pade_delay,
    thruster_response,
    w_transform,
    zoh_discretize,
)
from cemsim.units import factor

__all__ = ["SIGNAL_UNITS", "SI_SUFFIX", "ModalPlant", "PlantResponse", "SignalError", "ViscoelasticStruts",
           "report_unit", "report_scale", "signal_unit"]

#: Gimbal payload carrying each OSS of eq. 2.7.
OSS_GIMBALS = (("oss1", "gimbal_1"), ("oss2", "gimbal_2"), ("oss4", "gimbal_3"))


class SignalError(CemsimError, KeyError):
    """A signal name that the plant does not have (the message names it and lists the known ones)."""

    def __str__(self):  # KeyError would quote the whole message
        return str(self.args[0])


def report_unit(name):
    """Report unit of a signal: in/s^2 for accelerations, in/s for velocities, arcsec for LOS, V for inputs."""
    if name.startswith("accel_"):
        return "in/s^2"
    if name.startswith("vel_"):
        return "in/s"
    if name.startswith("oss"):
        return "arcsec"
    if name.startswith("thruster_"):
        return "V"
    return "1"


def report_scale(names):
    """Factors that turn SI values of the named signals into report units (divide-by-SI-factor), array."""
    return np.array([1.0 / factor(report_unit(n)) if report_unit(n) not in ("V", "1") else 1.0 for n in names])


#: Units of the plant's signals by name prefix: (SI unit, report unit). The report units are the controllers'
#: (a :class:`~cemsim.control.Controller` reads ``accel_*`` in in/s^2 and ``vel_*`` in in/s and commands the
#: thrusters in V) and the tables'; :meth:`ModalPlant.to_statespace` exports in them by default.
SIGNAL_UNITS = {"accel_": ("m/s^2", "in/s^2"), "vel_": ("m/s", "in/s"), "oss": ("rad", "arcsec"),
                "thruster_": ("V", "V"), "xi_": ("m*kg^0.5", "m*kg^0.5")}

#: Suffix of the SI-valued signals that :meth:`ModalPlant.to_statespace` names with ``units="si"`` (those whose SI
#: unit differs from the report unit): ``accel_1_si``. A by-name connection of an SI export to a controller
#: (whose inputs are ``accel_1``.. in in/s^2) then finds no matching signal instead of a wrong loop.
SI_SUFFIX = "_si"


def signal_unit(name, units="report"):
    """Unit of a plant signal (``accel_3``, ``oss1_x``, ``thruster_2``, ``xi_7``) in ``units`` ("report" or "si")."""
    if units not in ("report", "si"):
        raise ValueError(f"units must be 'report' or 'si', not {units!r}")
    for prefix, (si, report) in SIGNAL_UNITS.items():
        if name.startswith(prefix):
            return report if units == "report" else si
    raise SignalError(f"signal {name!r} has no unit: not a thruster, accelerometer, velocity, LOS or modal signal")


@dataclass(frozen=True)
class PlantResponse:
    """Frequency response of a plant: ``response[output, input, frequency]`` (complex, SI per volt)."""

    freq_hz: np.ndarray
    response: np.ndarray
    inputs: tuple
    outputs: tuple

    def __getitem__(self, key):
        """``resp["accel_3", "thruster_3"]`` -> complex array over frequency."""
        out, inp = key
        return self.response[_index(self.outputs, [out], "output")[0], _index(self.inputs, [inp], "input")[0]]

    def in_report_units(self):
        """A copy with accelerations in in/s^2, velocities in in/s and LOS in arc-sec (per volt)."""
        return dataclasses.replace(self, response=self.response * report_scale(self.outputs)[:, None, None])

    @property
    def magnitude(self):
        return np.abs(self.response)

    @property
    def phase_deg(self):
        return np.degrees(np.unwrap(np.angle(self.response), axis=-1))


def _index(names, wanted, kind):
    position = {n: k for k, n in enumerate(names)}
    out = []
    for w in wanted:
        if w not in position:
            shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
            raise SignalError(f"unknown {kind} signal {w!r}; the plant's {kind}s are: {shown}")
        out.append(position[w])
    return out


def _readonly(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ViscoelasticStruts:
    """Viscoelastic (Prony/ADF) struts in modal coordinates: the coupled structural part of an ``"adf"`` plant.

    With ``n`` modal coordinates xi (basis real modes, mass-normalized), ``n_d`` struts and ``p`` Maxwell arms::

        K    = diag(basis_omega^2) + G^T diag(k_inf + sum_arms k - basis_stiffness) G     (1/s^2)
        K_xz = -G[arm_strut]^T diag(arm_stiffness)                                         (N/m per unit)
        xi'' + damping xi' + K xi + K_xz z = h^T T
        tau_arm z' + z = G[arm_strut] xi                                                   (m)

    Attributes
    ----------
    basis_omega : ndarray, shape (n,)
        Basis natural frequencies (rad/s): the struts hold ``basis_stiffness`` there.
    damping : ndarray, shape (n, n)
        Inherent (non-strut) damping matrix on the modal velocities (1/s); ``2 zeta_0 basis_omega`` on the diagonal
        for uniform modal damping.
    elongation : ndarray, shape (n_d, n)
        ``G``: strut elongations per unit modal coordinate (m per unit).
    basis_stiffness : ndarray, shape (n_d,)
        Strut stiffness (N/m) contained in the basis' ``basis_omega``, taken out again.
    k_inf : ndarray, shape (n_d,)
        Relaxed stiffness of each strut (N/m).
    arm_strut : ndarray of int, shape (p,)
        Strut of each arm.
    arm_stiffness, arm_tau : ndarray, shape (p,)
        ``k_j`` (N/m) and ``tau_j`` (s) of each arm.
    description : str
    """

    basis_omega: np.ndarray
    damping: np.ndarray
    elongation: np.ndarray
    basis_stiffness: np.ndarray
    k_inf: np.ndarray
    arm_strut: np.ndarray
    arm_stiffness: np.ndarray
    arm_tau: np.ndarray
    description: str = ""

    def __post_init__(self):
        for name in ("basis_omega", "damping", "elongation", "basis_stiffness", "k_inf", "arm_stiffness", "arm_tau"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))
        arm = np.array(self.arm_strut, int)
        arm.setflags(write=False)
        object.__setattr__(self, "arm_strut", arm)
        n, d, p = self.basis_omega.size, self.k_inf.size, arm.size
        if (self.damping.shape != (n, n) or self.elongation.shape != (d, n) or self.basis_stiffness.shape != (d,)
                or self.arm_stiffness.shape != (p,) or self.arm_tau.shape != (p,)
                or (p and (arm.min() < 0 or arm.max() >= d))):
            raise ValueError(f"inconsistent viscoelastic strut data: {n} modes, {d} struts, {p} arms")

    @property
    def n_modes(self):
        return int(self.basis_omega.size)

    @property
    def n_internal(self):
        """Internal (arm) states ``p``."""
        return int(self.arm_tau.size)

    @property
    def instantaneous_stiffness(self):
        """``k_inf + sum_arms k_j`` per strut (N/m)."""
        return self.k_inf + np.bincount(self.arm_strut, self.arm_stiffness, minlength=self.k_inf.size)

    def stiffness(self):
        """``K`` (n, n), 1/s^2 (class docstring)."""
        g = self.elongation
        delta = self.instantaneous_stiffness - self.basis_stiffness
        return np.diag(self.basis_omega ** 2) + g.T @ (delta[:, None] * g)

    def coupling(self):
        """``K_xz`` (n, p), N/m per unit modal coordinate."""
        return -(self.elongation[self.arm_strut] * self.arm_stiffness[:, None]).T

    def strut_complex_stiffness(self, w):
        """``K*_d(omega)`` (n_f, n_d), N/m, of each strut at angular frequencies ``w`` (rad/s)."""
        iwt = 1j * np.asarray(w, float)[:, None] * self.arm_tau[None, :]
        arms = self.arm_stiffness[None, :] * iwt / (1.0 + iwt)
        out = np.tile(self.k_inf.astype(complex), (iwt.shape[0], 1))
        for j, d in enumerate(self.arm_strut):
            out[:, d] += arms[:, j]
        return out

    def dynamic_stiffness(self, w):
        """``Z(omega) = K_static-free(omega) - omega^2 I + i omega damping``, shape (n_f, n, n), 1/s^2.

        Eliminating the arm states exactly: ``diag(basis_omega^2) + G^T diag(K*_d(omega) - basis_stiffness) G``.
        """
        w = np.asarray(w, float).ravel()
        g = self.elongation
        extra = self.strut_complex_stiffness(w) - self.basis_stiffness[None, :]
        Z = (g.T[None, :, :] * extra[:, None, :]) @ g
        i = np.arange(self.n_modes)
        Z[:, i, i] += (self.basis_omega ** 2)[None, :] - (w ** 2)[:, None]
        Z += 1j * w[:, None, None] * self.damping[None, :, :]
        return Z

    def first_order(self):
        """(A, E) of the structure alone: ``x' = A x + E h^T T`` with x = [xi_1, xi_1', ..., z_1..z_p].

        ``E`` (2n + p, n) places the modal forces on the velocity rows.
        """
        n, p = self.n_modes, self.n_internal
        k = np.arange(n)
        A = np.zeros((2 * n + p, 2 * n + p))
        A[2 * k, 2 * k + 1] = 1.0
        A[np.ix_(2 * k + 1, 2 * k)] = -self.stiffness()
        A[np.ix_(2 * k + 1, 2 * k + 1)] = -self.damping
        A[2 * k + 1, 2 * n:] = -self.coupling()
        rate = 1.0 / self.arm_tau
        A[2 * n:, 2 * k] = rate[:, None] * self.elongation[self.arm_strut]
        A[2 * n + np.arange(p), 2 * n + np.arange(p)] = -rate
        E = np.zeros((2 * n + p, n))
        E[2 * k + 1, k] = 1.0
        return A, E

    def poles(self):
        """Pole of each mode (complex, rad/s, upper half plane), array (n,).

        The eigenvalues of :meth:`first_order` in the upper half plane are assigned one-to-one to the modal
        coordinates by the energy of the eigenvector's modal displacement and velocity parts (the displacement
        part scaled by the basis frequency; ``scipy.optimize.linear_sum_assignment``).
        """
        import scipy.optimize as so

        A, _ = self.first_order()
        lam, V = np.linalg.eig(A)
        n = self.n_modes
        osc = np.flatnonzero(lam.imag > 1e-9 * np.maximum(np.abs(lam), 1.0))
        k = np.arange(n)
        energy = (np.abs(V[2 * k][:, osc]) * self.basis_omega[:, None]) ** 2 + np.abs(V[2 * k + 1][:, osc]) ** 2
        energy = energy / energy.sum(axis=0, keepdims=True).clip(1e-300)
        rows, cols = so.linear_sum_assignment(-energy)
        out = np.full(n, np.nan + 0j)
        out[rows] = lam[osc[cols]]
        if np.any(~np.isfinite(out)):  # fewer oscillatory poles than modes: an overdamped coordinate
            missing = np.flatnonzero(~np.isfinite(out))
            out[missing] = -self.basis_omega[missing] + 0j
        return out

    def natural_frequencies_and_damping(self):
        """(omega rad/s, zeta 1) of :meth:`poles`: ``|lambda|`` and ``-Re lambda / |lambda|``."""
        lam = self.poles()
        w = np.abs(lam)
        return w, -lam.real / w

    def with_modes(self, keep):
        """The struts on a subset of the modal coordinates (0-based positions ``keep``)."""
        keep = np.asarray(keep, int)
        return dataclasses.replace(self, basis_omega=self.basis_omega[keep],
                                   damping=self.damping[np.ix_(keep, keep)], elongation=self.elongation[:, keep])

    def scaled(self, ratio):
        """Every stiffness term of modal coordinate k scaled by ``ratio[k]^2`` (``R K R``), the damping by
        ``sqrt(ratio_k ratio_l)``: moves each mode's frequency by about ``ratio[k]`` and keeps its damping ratio."""
        r = np.asarray(ratio, float)
        root = np.sqrt(r)
        return dataclasses.replace(self, basis_omega=self.basis_omega * r, elongation=self.elongation * r[None, :],
                                   damping=self.damping * np.outer(root, root))


@dataclass(frozen=True)
class ModalPlant:
    """The CEM plant in modal form (immutable; SI internally: m, s, rad, N, V).

    Attributes
    ----------
    mode_numbers : ndarray of int
        1-based mode numbers of the kept modes (in the source mode list).
    omega : ndarray
        Natural frequencies (rad/s).
    zeta : ndarray
        Damping ratios (1).
    h : ndarray, shape (n_modes, 8)
        Modal deflection at each thruster along its force direction (eq. 2.2; m per sqrt(kg)).
    c_disp, c_vel, c_acc : ndarray, shape (n_outputs, n_modes)
        Output coefficients on xi, xi' and xi'' (see the module docstring).
    outputs : tuple of str
    output_kinds : tuple of str
        ``"accel"``, ``"vel"``, ``"los"`` or ``"modal"`` per output.
    thruster_gain : ndarray
        K_j of eq. 2.8 (N/V), always applied (as ``cem`` with ``'nodyn'``).
    thruster_break : ndarray
        sigma_j of eq. 2.8 (rad/s).
    dynamics : bool
        Actuator, sensor and delay dynamics included (``cem`` without ``'nodyn'``).
    delay : bool
        One-sample Padé delay on the measured outputs (``cem`` without ``'nodelay'``).
    sensor_filter : TransferFunction
        Anti-aliasing filter on the measured outputs.
    sample_rate_hz : float
    overrides : tuple of dict
        Identified frequency/damping overrides applied (mode, description, from/to values).
    viscoelastic : ViscoelasticStruts, optional
        The coupled structural part of an ``"adf"`` plant (module docstring); None for the modal form. With it,
        ``omega`` and ``zeta`` are its poles' (tracked to the modes), not parameters of the dynamics.
    """

    mode_numbers: np.ndarray
    omega: np.ndarray
    zeta: np.ndarray
    h: np.ndarray
    c_disp: np.ndarray
    c_vel: np.ndarray
    c_acc: np.ndarray
    outputs: tuple
    output_kinds: tuple
    thruster_gain: np.ndarray
    thruster_break: np.ndarray
    dynamics: bool = True
    delay: bool = True
    sensor_filter: TransferFunction = field(default_factory=bessel_filter)
    sample_rate_hz: float = SAMPLE_RATE_HZ
    overrides: tuple = ()
    source: str = ""
    viscoelastic: ViscoelasticStruts | None = None

    # --- description -----------------------------------------------------------------------------
    @property
    def inputs(self):
        return tuple(f"thruster_{j + 1}" for j in range(self.h.shape[1]))

    @property
    def n_modes(self):
        return int(self.omega.size)

    @property
    def form(self):
        """``"modal"`` (uncoupled modes, modal damping) or ``"adf"`` (struts coupling the modes, arm states)."""
        return "modal" if self.viscoelastic is None else "adf"

    @property
    def n_internal(self):
        """Internal (Maxwell arm) states of the structural part: 0 for the modal form."""
        return 0 if self.viscoelastic is None else self.viscoelastic.n_internal

    @property
    def freq_hz(self):
        return self.omega / (2.0 * np.pi)

    @property
    def sample_period(self):
        return 1.0 / self.sample_rate_hz

    @property
    def delay_filter(self):
        return pade_delay(self.sample_period)

    def measured(self):
        """Boolean mask of the outputs that carry sensor dynamics (accelerometers, velocities)."""
        return np.array([k in ("accel", "vel") for k in self.output_kinds])

    def n_states(self):
        """State count of :meth:`to_statespace` (continuous)."""
        n = 2 * self.n_modes + self.n_internal
        if self.dynamics:
            n += self.h.shape[1] + int(self.measured().sum()) * (self.sensor_filter.order + int(self.delay))
        return n

    def summary(self):
        """JSON-ready summary: states, inputs, outputs, modes kept, sample rate, options, overrides."""
        return {"source": self.source, "states": self.n_states(), "inputs": list(self.inputs),
                "outputs": list(self.outputs), "modes_kept": [int(m) for m in self.mode_numbers],
                "freq_hz": [float(f) for f in self.freq_hz], "damping_pct": [float(100 * z) for z in self.zeta],
                "form": self.form, "internal_states": self.n_internal,
                "sample_rate_hz": self.sample_rate_hz, "dynamics": self.dynamics, "delay": self.delay,
                "sensor_filter": {"num": list(self.sensor_filter.num), "den": list(self.sensor_filter.den)},
                "overrides": [dict(o) for o in self.overrides]}

    # --- copies ----------------------------------------------------------------------------------
    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def with_modes(self, mode_numbers):
        """A copy keeping only the given 1-based mode numbers (of :attr:`mode_numbers`)."""
        position = {int(m): k for k, m in enumerate(self.mode_numbers)}
        missing = [m for m in mode_numbers if int(m) not in position]
        if missing:
            raise SignalError(f"modes {missing} are not in the plant (it keeps {list(map(int, self.mode_numbers))})")
        keep = np.array([position[int(m)] for m in mode_numbers], int)
        modal = [k for k, kind in enumerate(self.output_kinds) if kind != "modal"
                 or int(self.outputs[k][3:]) in set(int(m) for m in mode_numbers)]
        if self.viscoelastic is not None:
            struts = self.viscoelastic.with_modes(keep)
            omega, zeta = struts.natural_frequencies_and_damping()
            return dataclasses.replace(
                self, mode_numbers=self.mode_numbers[keep], omega=omega, zeta=zeta, viscoelastic=struts,
                h=self.h[keep], c_disp=self.c_disp[np.ix_(modal, keep)], c_vel=self.c_vel[np.ix_(modal, keep)],
                c_acc=self.c_acc[np.ix_(modal, keep)], outputs=tuple(self.outputs[k] for k in modal),
                output_kinds=tuple(self.output_kinds[k] for k in modal))
        return dataclasses.replace(
            self, mode_numbers=self.mode_numbers[keep], omega=self.omega[keep], zeta=self.zeta[keep],
            h=self.h[keep], c_disp=self.c_disp[np.ix_(modal, keep)], c_vel=self.c_vel[np.ix_(modal, keep)],
            c_acc=self.c_acc[np.ix_(modal, keep)], outputs=tuple(self.outputs[k] for k in modal),
            output_kinds=tuple(self.output_kinds[k] for k in modal))

    def with_frequencies(self, freq_hz=None, zeta=None):
        """A copy with new natural frequencies (Hz) and/or damping ratios for the kept modes.

        ``"adf"`` form: the frequencies move by scaling every stiffness term of each modal coordinate
        (:meth:`ViscoelasticStruts.scaled` with the ratio new / current pole frequency; the poles then lie at the new
        frequencies to first order in the coupling); the damping comes from the struts and cannot be set.
        """
        omega = self.omega if freq_hz is None else 2.0 * np.pi * np.asarray(freq_hz, float)
        z = self.zeta if zeta is None else np.asarray(zeta, float)
        if omega.shape != self.omega.shape or z.shape != self.zeta.shape:
            raise ValueError(f"need {self.n_modes} frequencies and damping ratios")
        if self.viscoelastic is not None:
            if zeta is not None and not np.allclose(z, self.zeta, rtol=1e-12, atol=0.0):
                raise CemsimError("an 'adf' plant's damping comes from its struts: damping ratios cannot be set "
                                  "(use the 'mse' form for modal damping values)")
            struts = self.viscoelastic.scaled(omega / self.omega)
            w, zz = struts.natural_frequencies_and_damping()
            return dataclasses.replace(self, omega=w, zeta=zz, viscoelastic=struts)
        return dataclasses.replace(self, omega=omega.copy(), zeta=z.copy())

    def with_options(self, dynamics=None, delay=None, sample_rate_hz=None, sensor_filter=None):
        """A copy with other ``nodyn``/``nodelay`` options, sample rate or sensor filter."""
        changes = {k: v for k, v in (("dynamics", dynamics), ("delay", delay), ("sample_rate_hz", sample_rate_hz),
                                     ("sensor_filter", sensor_filter)) if v is not None}
        return dataclasses.replace(self, **changes)

    # --- signal selection ------------------------------------------------------------------------
    def input_index(self, names=None):
        return list(range(len(self.inputs))) if names is None else _index(self.inputs, _names(names), "input")

    def output_index(self, names=None):
        return list(range(len(self.outputs))) if names is None else _index(self.outputs, _names(names), "output")

    # --- frequency response ----------------------------------------------------------------------
    def structural_response(self, f_hz, inputs=None, outputs=None):
        """Force (N) -> output response of the structure alone, by the modal sum (outputs, inputs, freqs)."""
        ii = self.input_index(inputs)
        oo = self.output_index(outputs)
        w = 2.0 * np.pi * np.asarray(f_hz, float).ravel()
        if self.viscoelastic is not None:
            return self._coupled_response(w, ii, oo)
        # 1 / (w_k^2 - w^2 + 2 i z_k w_k w), shape (n_f, n_modes)
        q = 1.0 / ((self.omega ** 2)[None, :] - (w ** 2)[:, None]
                   + 2j * (self.zeta * self.omega)[None, :] * w[:, None])
        # residues c_k b_k^T of xi, xi', xi'' (the blocks that are not all zero), stacked (., p m): one real
        # matrix product per real/imaginary part for all frequencies
        b = self.h[:, ii]
        blocks, weights = [], []
        for c, factor_w in ((self.c_disp, None), (self.c_vel, 1j * w), (self.c_acc, -(w ** 2))):
            c = c[oo]
            if not c.any():
                continue
            blocks.append(np.einsum("pk,km->kpm", c, b).reshape(self.n_modes, -1))
            weights.append(q if factor_w is None else factor_w[:, None] * q)
        residues = np.concatenate(blocks)
        weights = np.concatenate(weights, axis=1)
        g = (weights.real @ residues + 1j * (weights.imag @ residues)).reshape(w.size, len(oo), len(ii))
        return np.moveaxis(g, 0, -1)

    def _coupled_response(self, w, ii, oo, chunk=256):
        """``"adf"`` form: xi = Z(omega)^-1 h^T T with the arm states eliminated exactly (dynamic stiffness)."""
        out = np.empty((len(oo), len(ii), w.size), complex)
        b = self.h[:, ii].astype(complex)
        cd, cv, ca = self.c_disp[oo], self.c_vel[oo], self.c_acc[oo]
        for start in range(0, w.size, chunk):
            ws = w[start:start + chunk]
            xi = np.linalg.solve(self.viscoelastic.dynamic_stiffness(ws), np.broadcast_to(b, (ws.size,) + b.shape))
            c = cd[None] + 1j * ws[:, None, None] * cv[None] - (ws ** 2)[:, None, None] * ca[None]
            out[:, :, start:start + chunk] = np.moveaxis(c @ xi, 0, -1)
        return out

    def frequency_response(self, f_hz, inputs=None, outputs=None):
        """Thruster command (V) -> output response in modal form, with the actuator/sensor/delay blocks.

        Parameters
        ----------
        f_hz : array_like
            Frequencies (Hz).
        inputs, outputs : sequence of str, optional
            Signal names (default all); an unknown name raises :class:`SignalError` naming it.

        Returns
        -------
        PlantResponse
            ``response[output, input, frequency]`` in SI per volt (m/s^2/V, m/s/V, rad/V).
        """
        f = np.asarray(f_hz, float).ravel()
        in_names = self.inputs if inputs is None else tuple(_names(inputs))
        out_names = self.outputs if outputs is None else tuple(_names(outputs))
        ii = self.input_index(in_names)
        oo = self.output_index(out_names)
        g = self.structural_response(f, in_names, out_names)
        act = thruster_response(f, self.thruster_gain[ii], self.thruster_break[ii], self.dynamics)
        g = g * act[None, :, :]
        if self.dynamics:
            sensor = self.sensor_filter.response(f)
            if self.delay:
                sensor = sensor * self.delay_filter.response(f)
            measured = self.measured()[oo]
            g[measured] *= sensor[None, None, :]
        return PlantResponse(f, g, in_names, out_names)

    # --- state space -----------------------------------------------------------------------------
    def structural_matrices(self, inputs=None, outputs=None):
        """(A, B, C, D) of the structure alone (force in N), states [xi_1, xi_1', xi_2, xi_2', ...] (eq. 2.3).

        ``"adf"`` form: the coupled system of the module docstring, the arm states ``z_1..z_p`` after the modal ones.
        """
        ii = self.input_index(inputs)
        oo = self.output_index(outputs)
        n = self.n_modes
        if self.viscoelastic is not None:
            A, E = self.viscoelastic.first_order()
            B = E @ self.h[:, ii]
            ca, cv, cd = self.c_acc[oo], self.c_vel[oo], self.c_disp[oo]
            k = np.arange(n)
            C = np.zeros((len(oo), A.shape[0]))
            # y = cd xi + cv xi' + ca xi'', xi'' = the velocity rows of A x + B T
            C[:, 2 * k] = cd
            C[:, 2 * k + 1] = cv
            C += ca @ A[2 * k + 1]
            D = ca @ self.h[:, ii]
            return A, B, C, D
        A = np.zeros((2 * n, 2 * n))
        k = np.arange(n)
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -self.omega ** 2
        A[2 * k + 1, 2 * k + 1] = -2.0 * self.zeta * self.omega
        B = np.zeros((2 * n, len(ii)))
        B[2 * k + 1] = self.h[:, ii]
        ca, cv, cd = self.c_acc[oo], self.c_vel[oo], self.c_disp[oo]
        C = np.zeros((len(oo), 2 * n))
        C[:, 2 * k] = cd - ca * self.omega ** 2
        C[:, 2 * k + 1] = cv - ca * 2.0 * self.zeta * self.omega
        D = ca @ self.h[:, ii]
        return A, B, C, D

    def matrices(self, inputs=None, outputs=None):
        """(A, B, C, D, state names) of the whole continuous plant: thrusters -> structure -> sensors."""
        in_names = self.inputs if inputs is None else tuple(_names(inputs))
        out_names = self.outputs if outputs is None else tuple(_names(outputs))
        ii = self.input_index(in_names)
        oo = self.output_index(out_names)
        As, Bs, Cs, Ds = self.structural_matrices(in_names, out_names)
        states = [f"{p}{int(m)}" for m in self.mode_numbers for p in ("xi_", "xidot_")]
        states += [f"arm_{j + 1}" for j in range(self.n_internal)]
        gain = self.thruster_gain[ii]
        if not self.dynamics:
            return As, Bs * gain[None, :], Cs, Ds * gain[None, :], states
        m = len(ii)
        sigma = self.thruster_break[ii]
        # actuator: x_a' = -sigma x_a + sigma v, force = K x_a (eq. 2.8)
        Aa, Ba, Ca = np.diag(-sigma), np.diag(sigma), np.diag(gain)
        A, B, C, D = _series((Aa, Ba, Ca, np.zeros((m, m))), (As, Bs, Cs, Ds))
        states = [f"thrust_{j}" for j in in_names] + states
        sensor = self.sensor_filter.statespace()
        if self.delay:
            sensor = _series(sensor, self.delay_filter.statespace())
        measured = np.flatnonzero(self.measured()[oo])
        ns = sensor[0].shape[0]
        p = len(oo)
        k = len(measured)
        # output block: diag(sensor) on measured rows, identity on the others
        Ao = np.kron(np.eye(k), sensor[0])
        Bo = np.zeros((ns * k, p))
        Co = np.zeros((p, ns * k))
        Do = np.eye(p)
        for r, row in enumerate(measured):
            Bo[r * ns:(r + 1) * ns, row] = sensor[1][:, 0]
            Co[row, r * ns:(r + 1) * ns] = sensor[2][0]
            Do[row, row] = sensor[3][0, 0]
        A, B, C, D = _series((A, B, C, D), (Ao, Bo, Co, Do))
        states = states + [f"sensor_{out_names[row]}_{s}" for row in measured for s in range(ns)]
        return A, B, C, D, states

    def to_statespace(self, domain="s", inputs=None, outputs=None, reduce=None, units="report"):
        """The whole plant as a python-control ``StateSpace`` with named signals.

        Parameters
        ----------
        domain : {"s", "z", "w"}
            Continuous; discretized by an exact zero-order hold at :attr:`sample_rate_hz`; or that
            discrete model mapped to the w-plane (bilinear, §2.2.6), a continuous-time system in w.
        inputs, outputs : sequence of str, optional
            Signals to keep (default all), by the plant's names (``accel_3``, ``oss1_x``).
        reduce : int, optional
            Balanced truncation to this many states (``cem`` ``'reduce'``; slycot ``balred``, continuous
            domains only).
        units : {"report", "si"}
            ``"report"`` (default): outputs in the units of the report and of cemsim's controllers
            (accelerations in/s^2, velocities in/s, LOS arc-sec; inputs V), under the plant's names, so that
            ``control.interconnect([plant, -controller], ...)`` or ``control.feedback`` by name closes the loop
            the evaluation closes. ``"si"``: outputs in SI (m/s^2, m/s, rad) under names with the suffix
            :data:`SI_SUFFIX` (``accel_3_si``): connecting them by name to a controller fails instead of
            closing a loop 39 times too weak (1 in/s^2 = 0.0254 m/s^2). Units per signal: :meth:`signal_units`.

        Examples
        --------
        >>> import control  # doctest: +SKIP
        >>> loop = control.interconnect([plant.to_statespace(), -controller.statespace],  # doctest: +SKIP
        ...                             inplist=list(plant.inputs), outlist=["oss1_x"])
        """
        import control

        if units not in ("report", "si"):
            raise ValueError(f"units must be 'report' or 'si', not {units!r}")
        in_names = self.inputs if inputs is None else tuple(_names(inputs))
        out_names = self.outputs if outputs is None else tuple(_names(outputs))
        A, B, C, D, states = self.matrices(in_names, out_names)
        if units == "report":
            scale = report_scale(out_names)
            C, D = C * scale[:, None], D * scale[:, None]
            labels = list(out_names)
        else:
            labels = [n + SI_SUFFIX if signal_unit(n, "si") != signal_unit(n, "report") else n for n in out_names]
        dt = 0
        if domain in ("z", "w"):
            A, B, C, D = zoh_discretize(A, B, C, D, self.sample_period)
            dt = self.sample_period
            if domain == "w":
                A, B, C, D = w_transform(A, B, C, D, self.sample_period)
                dt = 0
        elif domain != "s":
            raise ValueError(f"domain must be 's', 'z' or 'w', not {domain!r}")
        sys = control.ss(A, B, C, D, dt, inputs=list(in_names), outputs=labels, states=states,
                         name=f"cem_{domain}")
        if reduce is not None:
            if domain == "z":
                raise ValueError("reduce applies to the continuous ('s' or 'w') plant")
            sys = control.balred(sys, int(reduce))
            sys = control.ss(sys.A, sys.B, sys.C, sys.D, 0, inputs=list(in_names), outputs=labels,
                             name=f"cem_{domain}_reduced")
        return sys

    def signal_units(self, units="report"):
        """Unit of every input and output signal (name -> unit) in ``units`` ("report" or "si")."""
        return {n: signal_unit(n, units) for n in self.inputs + tuple(self.outputs)}


def _names(names):
    return [names] if isinstance(names, str) else list(names)


def _series(first, second):
    """Series connection y = second(first(u)) of two (A, B, C, D) realizations."""
    A1, B1, C1, D1 = (np.atleast_2d(np.asarray(x, float)) for x in first)
    A2, B2, C2, D2 = (np.atleast_2d(np.asarray(x, float)) for x in second)
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1] = A1
    A[n1:, :n1] = B2 @ C1
    A[n1:, n1:] = A2
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1
