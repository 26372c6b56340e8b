"""Time-domain simulation of the full exudyn model and of the reduced modal model, and their cross-check.

Both simulators run the same sampled-data experiment at the real-time computer's rate (350 Hz):

* **Inputs** ``commands``: thruster FORCES (N) along each thruster's axis, array (n_samples, 8), held
  constant over each sample period [t_k, t_{k+1}) (zero-order hold). Forces rather than volts: the
  Table 2.2 gains (N/V) are a plain scale that :func:`volts_to_newtons` applies; the thruster, sensor and
  delay dynamics of the modal plant (eqs. 2.8, 2.9) are left out in both models.
* **Outputs**, sampled at t_k^- (the left limit: the ADC reads the sensors before the DAC writes the new
  command): ``accel_1..8`` in m/s^2, the specific force along each accelerometer axis of eq. 2.5,
  h xi'' + g cos(alpha) phi xi, i.e. the acceleration along the axis plus the gravity component from the
  rotation of the station (the rotation of the thruster plate the station sits on); and
  ``oss1_x oss1_y oss2_x oss2_y oss4_x oss4_y`` in rad, the rotation of the gimbal payloads about global
  x / y (eq. 2.7). Both models build these from the same output rows
  (:func:`cemsim.plant.build.build_plant`).
* **Controller** (optional): a discrete state space (A, B, C, D, dt) with dt = 1/sample rate, reading the
  eight accelerometers (m/s^2) and giving thruster forces (N) by u = -(C x + D y); x_{k+1} = A x_k + B y_k.
  The real-time computer's one-sample computational delay: the force computed from y_k is applied over
  [t_{k+1}, t_{k+2}), added to the commands. :func:`si_controller` turns a cemsim
  :class:`~cemsim.control.Controller` (in/s^2 -> V) into this convention.
* **Damping**, the same in both models: every spring element of the exudyn model carries a dashpot
  d = beta k of its own stiffness, which linearizes to D = beta K_e (elastic stiffness, the geometric part
  left out); the modal model takes the projection zeta_k = beta phi_k^T K_e phi_k / (2 omega_k) of that
  matrix on each mode (its off-diagonal terms are left out, as any modal-damping model does).

:func:`simulate_full` integrates the nonlinear exudyn model about its static equilibrium under gravity
(generalized-alpha, one ``SolveDynamic`` over the run, :mod:`cemsim.structure.exudyn_dynamics`);
:func:`simulate_modal` runs the reduced modal model (modes below 30 Hz), discretized exactly for the
zero-order hold and simulated with python-control; :func:`compare` gives the relative RMS error of their
difference per output, after a zero-phase low-pass at the comparison band.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from cemsim.errors import CemsimError
from cemsim.plant.blocks import SAMPLE_RATE_HZ, thruster_gains_si, zoh_discretize
from cemsim.plant.model import report_scale
from cemsim.structure.exudyn_dynamics import FullModel

__all__ = ["DEFAULT_STIFFNESS_DAMPING", "DEFAULT_STEPS_PER_SAMPLE", "FullModel", "SimulationError", "SimulationResult",
           "adf_modal_plant", "band_limited_forces", "damped_full_model",
           "compare", "modal_damping", "si_controller", "simulate_full", "simulate_modal",
           "volts_to_newtons"]

#: beta (s) of the stiffness-proportional dashpots: zeta = beta omega / 2 for a purely elastic mode, i.e.
#: 0.1 % at 1.6 Hz, 0.6 % at 10 Hz, 1.9 % at 30 Hz; the local strut modes far above 30 Hz are overdamped.
DEFAULT_STIFFNESS_DAMPING = 2e-4

#: Integrator steps per 1/350 s sample (h = 1/5600 s). Measured (``examples/fullsim_crosscheck.py
#: --measure`` on cem_phase2 as shipped, 1 s band-limited random run, relative RMS below 10 Hz against
#: h = 1/11200 s): worst accelerometer 19.0 / 25.8 / 24.1 / 15.4 / 5.6 % at h = 1/350 / 700 / 1400 / 2800 /
#: 5600 s (medians 9.6 / 7.1 / 6.3 / 4.6 / 0.80 %), LOS 3.1 / 1.4 / 0.6 / 0.3 / 0.1 %. Against the reduced model with
#: the modes below 120 Hz (4 s, LVF 1.1 closed loop, gimbal-mass recalibrated model), the worst
#: accelerometer goes 9.8 / 4.8 / 1.9 % at h = 1/2800 / 5600 / 11200 s: the integrator, not the modal
#: truncation, dominated at 1/2800 s (15.1 % against the 30 Hz model, 10.2 % at 1/5600 s). 1/5600 s is the
#: compromise with the cost: real-time factor 0.11-0.14 (4 s simulated in 29-35 s wall on the shared
#: 2-core machine).
DEFAULT_STEPS_PER_SAMPLE = 16

N_THRUSTERS = 8
ACCELEROMETERS = tuple(f"accel_{i}" for i in range(1, 9))
LOS_OUTPUTS = ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y")
DEFAULT_OUTPUTS = ACCELEROMETERS + LOS_OUTPUTS


class SimulationError(CemsimError, ValueError):
    """Bad input to a time simulation: the message names the argument and what is wrong with it."""


@dataclass(frozen=True)
class SimulationResult:
    """Sampled histories of one simulation (SI).

    Attributes
    ----------
    time : ndarray, shape (n_samples,)
        Sample instants t_k = k / sample rate (s).
    outputs : ndarray, shape (n_samples, n_outputs)
        Output samples at t_k^- (m/s^2 for ``accel_*``, rad for ``oss*``).
    output_names : tuple of str
    forces : ndarray, shape (n_samples, 8)
        Thruster forces applied over [t_k, t_{k+1}) (N): commands plus feedback.
    model : str
        ``"full"`` or ``"modal"``.
    info : dict
        Run details: step size (s), steps per sample, real-time factor, modes kept, damping ...
    """

    time: np.ndarray
    outputs: np.ndarray
    output_names: tuple
    forces: np.ndarray
    model: str
    info: dict = field(default_factory=dict)

    def __getitem__(self, name):
        """The history of one output by name (SI)."""
        try:
            return self.outputs[:, self.output_names.index(name)]
        except ValueError:
            raise SimulationError(f"no output {name!r}; the outputs are {', '.join(self.output_names)}") from None

    def in_report_units(self):
        """A copy with accelerations in in/s^2 and LOS in arc-sec (forces stay in N)."""
        return dataclasses.replace(self, outputs=self.outputs * report_scale(self.output_names)[None, :])


# ------------------------------------------------------------------------------------------------------------
# input checks
# ------------------------------------------------------------------------------------------------------------
def _check_rate(sample_rate_hz):
    try:
        rate = float(sample_rate_hz)
    except (TypeError, ValueError):
        raise SimulationError(f"sample_rate_hz must be a number of Hz, got {sample_rate_hz!r}") from None
    if not (np.isfinite(rate) and rate > 0):
        raise SimulationError(f"sample_rate_hz must be finite and > 0 Hz, got {sample_rate_hz!r}")
    return rate


def _check_commands(commands):
    try:
        u = np.array(commands, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError("commands must be a numeric array (n_samples, 8) of thruster forces in N") from None
    if u.ndim != 2 or u.shape[1] != N_THRUSTERS or u.shape[0] < 2:
        raise SimulationError(f"commands must have shape (n_samples >= 2, {N_THRUSTERS}) (thruster forces in N), "
                              f"got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        bad = np.argwhere(~np.isfinite(u))[0]
        raise SimulationError(f"commands must be finite: commands[{bad[0]}, {bad[1]}] = {u[tuple(bad)]}")
    return u


def _check_outputs(outputs):
    names = DEFAULT_OUTPUTS if outputs is None else tuple([outputs] if isinstance(outputs, str) else outputs)
    unknown = [n for n in names if n not in DEFAULT_OUTPUTS]
    if unknown or not names:
        raise SimulationError(f"outputs: unknown {unknown or 'empty selection'}; choose from "
                              f"{', '.join(DEFAULT_OUTPUTS)}")
    return names


def _check_controller(controller, sample_rate_hz):
    """(A, B, C, D) of a discrete controller (accelerometers in m/s^2 -> forces in N) or None."""
    if controller is None:
        return None
    if hasattr(controller, "A") and hasattr(controller, "dt"):  # python-control StateSpace
        A, B, C, D, dt = controller.A, controller.B, controller.C, controller.D, controller.dt
    else:
        try:
            A, B, C, D, dt = controller
        except (TypeError, ValueError):
            raise SimulationError("controller must be (A, B, C, D, dt) or a discrete python-control StateSpace"
                                  ) from None
    try:
        A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
        dt = float(dt)
    except (TypeError, ValueError):
        raise SimulationError("controller matrices and dt must be numeric") from None
    n = A.shape[0] if A.size else 0
    if A.size == 0:
        A, B, C = np.zeros((0, 0)), np.zeros((0, N_THRUSTERS)), np.zeros((N_THRUSTERS, 0))
    if A.shape != (n, n) or B.shape != (n, N_THRUSTERS) or C.shape != (N_THRUSTERS, n) \
            or D.shape != (N_THRUSTERS, N_THRUSTERS):
        raise SimulationError(f"controller must map the 8 accelerometers to the 8 thrusters: got A {A.shape}, "
                              f"B {B.shape}, C {C.shape}, D {D.shape}")
    if not all(np.all(np.isfinite(m)) for m in (A, B, C, D)):
        raise SimulationError("controller matrices must be finite")
    if not abs(dt * sample_rate_hz - 1.0) < 1e-9:
        raise SimulationError(f"controller dt = {dt!r} s does not match the sample period 1/{sample_rate_hz:g} s")
    return A, B, C, D


# ------------------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------------------
def volts_to_newtons(volts):
    """Thruster commands in V -> forces in N by the Table 2.2 gains (no thruster dynamics), array (n, 8)."""
    gain, _ = thruster_gains_si()
    return np.asarray(volts, float) * gain[None, :]


def si_controller(controller):
    """A cemsim :class:`~cemsim.control.Controller` (accelerations in in/s^2 -> commands in V, u = -C y) as
    the discrete (A, B, C, D, dt) of this module: accelerometers in m/s^2 -> thruster forces in N.

    The Table 2.2 gains (N/V) scale the outputs, 1/0.0254 the inputs (m/s^2 -> in/s^2).
    """
    from cemsim.units import factor

    d = controller.discrete
    gain, _ = thruster_gains_si()
    to_report = 1.0 / factor("in/s^2")
    return (np.asarray(d.A, float), np.asarray(d.B, float) * to_report, gain[:, None] * np.asarray(d.C, float),
            gain[:, None] * np.asarray(d.D, float) * to_report, float(d.dt))


def band_limited_forces(n_samples, sample_rate_hz=SAMPLE_RATE_HZ, band_hz=10.0, rms_n=1.0, seed=0):
    """Independent band-limited random thruster forces (N), array (n_samples, 8).

    White Gaussian noise through a 4th-order Butterworth low-pass at ``band_hz`` (Hz), scaled to ``rms_n``
    (N RMS) per thruster.
    """
    import scipy.signal as ss

    rng = np.random.default_rng(seed)
    sos = ss.butter(4, band_hz, fs=sample_rate_hz, output="sos")
    u = ss.sosfilt(sos, rng.standard_normal((int(n_samples), N_THRUSTERS)), axis=0)
    return u * (rms_n / np.sqrt(np.mean(u ** 2, axis=0)))[None, :]


def output_rows(structure, outputs=DEFAULT_OUTPUTS):
    """Output rows on the structural DOFs: (c_disp, c_acc), each (n_outputs, ndof), and the thruster matrix
    (ndof, 8), built by :func:`~cemsim.plant.build.build_plant` with the identity as "modes", so that the
    full model's outputs are exactly the modal plant's definitions (eqs. 2.5, 2.7) applied to the DOFs."""
    from cemsim.plant.build import build_plant

    ndof = structure.ndof
    plant = build_plant(structure, np.ones(ndof), 0.0, np.eye(ndof), dynamics=False, delay=False)
    rows = [plant.outputs.index(n) for n in outputs]
    return plant.c_disp[rows], plant.c_acc[rows], plant.h


def modal_damping(structure, modes, stiffness_damping=DEFAULT_STIFFNESS_DAMPING):
    """zeta_k = beta phi_k^T K_e phi_k / (2 omega_k) (1): the modal projection of D = beta K_e."""
    phi = modes.phi
    energy = np.einsum("ik,ik->k", phi, structure.K_e @ phi)
    return stiffness_damping * energy / (2.0 * np.sqrt(modes.omega2))


class _Loop:
    """The sampled control loop shared by both simulators (commands + delayed feedback)."""

    def __init__(self, commands, controller):
        self.commands = commands
        self.controller = controller
        self.x = np.zeros(controller[0].shape[0]) if controller is not None else None
        self.v = np.zeros(N_THRUSTERS)  # feedback force applied over the current sample (N)
        self.forces = np.zeros_like(commands)

    def step(self, k, y_accel):
        """Forces (N) over [t_k, t_{k+1}) given the accelerometers at t_k^- (m/s^2)."""
        u = self.commands[k] + self.v
        self.forces[k] = u
        if self.controller is not None:
            A, B, C, D = self.controller
            self.v = -(C @ self.x + D @ y_accel)  # applied one sample later (computational delay)
            self.x = A @ self.x + B @ y_accel
        return u


# ------------------------------------------------------------------------------------------------------------
# the two simulators
# ------------------------------------------------------------------------------------------------------------
def simulate_full(structure, commands, *, sample_rate_hz=SAMPLE_RATE_HZ, steps_per_sample=DEFAULT_STEPS_PER_SAMPLE,
                  controller=None, outputs=None, stiffness_damping=DEFAULT_STIFFNESS_DAMPING, spectral_radius=0.9,
                  full_model=None, dampers=None):
    """Simulate the FULL exudyn model under sampled thruster forces, optionally in closed loop.

    Parameters
    ----------
    structure : StructuralModel
        The model (:func:`cemsim.structure.build_structure`); exudyn rebuilds it at its static equilibrium.
    commands : array_like, shape (n_samples, 8)
        Thruster forces (N) along each thruster axis, held over each sample period (module docstring).
    sample_rate_hz : float
        Control sample rate (Hz).
    steps_per_sample : int
        Generalized-alpha steps per sample period (step h = 1 / (sample_rate_hz * steps_per_sample) s).
    controller : tuple or control.StateSpace, optional
        Discrete (A, B, C, D, dt): accelerometers (m/s^2) -> forces (N), u = -(C x + D y), one-sample delay.
    outputs : sequence of str, optional
        Output names (default the 8 accelerometers and the 6 LOS rotations).
    stiffness_damping : float
        beta (s) of the dashpots d = beta k on every spring element.
    spectral_radius : float
        Generalized-alpha spectral radius at infinite frequency (1).
    full_model : cemsim.structure.exudyn_dynamics.FullModel, optional
        A prebuilt full model (same structure, ``stiffness_damping`` and ``dampers``) to reuse.
    dampers : cemsim.damping.adf.PronyDampers, optional
        Viscoelastic damper struts as Prony/ADF elements of the exudyn model (:func:`cemsim.damping.adf.prony_dampers`:
        layout, property source, temperature); their members get no stiffness-proportional dashpot.

    Returns
    -------
    SimulationResult
        ``info`` holds ``step_size_s``, ``real_time_factor`` (simulated over wall-clock time), ``wall_time_s``.

    Raises
    ------
    SimulationError
        For bad commands, sample rate, step count, outputs or controller (the message names the argument).
    """

    rate = _check_rate(sample_rate_hz)
    u = _check_commands(commands)
    names = _check_outputs(outputs)
    ctrl = _check_controller(controller, rate)
    if isinstance(steps_per_sample, bool) or not isinstance(steps_per_sample, (int, np.integer)) \
            or steps_per_sample < 1:
        raise SimulationError(f"steps_per_sample must be an integer >= 1, got {steps_per_sample!r}")
    if full_model is None:
        full_model = FullModel(structure, stiffness_damping, dampers=dampers)
    elif full_model.stiffness_damping != float(stiffness_damping):
        raise SimulationError(f"full_model has stiffness_damping {full_model.stiffness_damping} s, "
                              f"not {stiffness_damping} s")
    elif dampers is not None and full_model.dampers is not dampers:
        raise SimulationError("full_model was built with other dampers than the dampers argument")
    c_disp, c_acc, _ = output_rows(structure, ACCELEROMETERS + tuple(n for n in names if n not in ACCELEROMETERS))
    all_names = ACCELEROMETERS + tuple(n for n in names if n not in ACCELEROMETERS)
    loop = _Loop(u, ctrl)
    samples = np.zeros((u.shape[0], len(all_names)))

    def callback(k, x, a):
        y = c_disp @ x + c_acc @ a
        samples[k] = y
        return loop.step(k, y[:N_THRUSTERS])

    run = full_model.run(u.shape[0], 1.0 / rate, int(steps_per_sample), callback, spectral_radius=spectral_radius)
    pick = [all_names.index(n) for n in names]
    info = {"step_size_s": run.step_size_s, "steps_per_sample": int(steps_per_sample),
            "real_time_factor": run.real_time_factor, "wall_time_s": run.wall_time_s,
            "callback_time_s": run.callback_time_s, "stiffness_damping_s": float(stiffness_damping),
            "spectral_radius": float(spectral_radius), "closed_loop": ctrl is not None,
            "cpu_time_s": run.cpu_time_s, "cpu_per_step_s": run.cpu_time_s / max(run.n_steps, 1),
            "dampers": None if full_model.dampers is None else full_model.dampers.description,
            "internal_coordinates": int(full_model.n_internal)}
    return SimulationResult(np.arange(u.shape[0]) / rate, samples[:, pick], names, loop.forces, "full", info)


def damped_full_model(structure, layout="phase2_60", source="measured", temperature_F=None,
                      stiffness_damping=DEFAULT_STIFFNESS_DAMPING):
    """The full exudyn model with the struts of ``layout`` as Prony/ADF elements, ready for :func:`simulate_full`.

    Parameters
    ----------
    structure : StructuralModel
    layout : str, path or DamperLayout
    source : {"measured", "predicted", "design"}
        Damper property source (:func:`cemsim.damping.adf.prony_dampers`).
    temperature_F : float, optional
        deg F (the design equations; the band sources have their own temperature).
    stiffness_damping : float
        beta (s) of the dashpots on every other spring element.

    Returns
    -------
    FullModel
        ``.dampers`` holds the :class:`~cemsim.damping.adf.PronyDampers`.
    """
    from cemsim.damping.adf import prony_dampers

    return FullModel(structure, stiffness_damping, dampers=prony_dampers(structure, layout, source, temperature_F))


def adf_modal_plant(structure, dampers, *, stiffness_damping=DEFAULT_STIFFNESS_DAMPING, sample_rate_hz=SAMPLE_RATE_HZ,
                    fmax_hz=30.0):
    """The reduced ADF plant with the full model's damping: the projection of D = beta K_e (the damper struts' elastic
    stiffness left out, as :class:`FullModel` leaves their dashpots out) as a full modal damping matrix, forces in N,
    no thruster/sensor/delay dynamics."""
    from cemsim.damping.adf import modal_viscoelastic
    from cemsim.plant.build import adf_plant
    from cemsim.structure.assembly import axial_stiffness_matrix

    mv = modal_viscoelastic(structure, dampers, fmax_hz=fmax_hz)
    idx = np.asarray(dampers.members, int)
    K_e = structure.K_e - axial_stiffness_matrix(structure.layout, structure.xyz, idx,
                                                 structure.layout.member_stiffness[idx])
    damping = stiffness_damping * (mv.phi.T @ (K_e @ mv.phi))
    return adf_plant(structure, dampers, damping_matrix=0.5 * (damping + damping.T), modal_data=mv, dynamics=False,
                     delay=False, sample_rate_hz=sample_rate_hz)


def simulate_modal(structure, commands, *, sample_rate_hz=SAMPLE_RATE_HZ, controller=None, outputs=None,
                   stiffness_damping=DEFAULT_STIFFNESS_DAMPING, modes=None, fmax_hz=30.0, dampers=None):
    """The same experiment as :func:`simulate_full` on the reduced modal model.

    With ``dampers`` (:class:`~cemsim.damping.adf.PronyDampers`) the reduced model is the ADF plant of
    :func:`adf_modal_plant` (modes below ``fmax_hz``, the struts' residual vectors, one state per Maxwell arm), the
    counterpart of :func:`simulate_full` with the same ``dampers``.

    The modal plant (:func:`cemsim.plant.build.plant_from_modes`, modes below ``fmax_hz``, damping
    :func:`modal_damping`, no thruster/sensor/delay dynamics, forces in N) is discretized exactly for the
    zero-order hold; its outputs are taken at t_k^- (y_k = C x_k + D u_{k-1}); the loop with the controller
    and its one-sample delay is assembled with ``control.interconnect`` and run by
    ``control.forced_response``.

    Parameters
    ----------
    structure : StructuralModel
    commands, sample_rate_hz, controller, outputs, stiffness_damping
        As :func:`simulate_full` (N, Hz, discrete controller in SI, names, s).
    modes : Modes, optional
        Modes to keep (default :func:`cemsim.modal.solve_modes` below ``fmax_hz``).
    fmax_hz : float
        Highest mode kept (Hz) when ``modes`` is not given.

    Returns
    -------
    SimulationResult
    """
    import control

    from cemsim.modal import solve_modes
    from cemsim.plant.build import plant_from_modes

    rate = _check_rate(sample_rate_hz)
    u = _check_commands(commands)
    names = _check_outputs(outputs)
    ctrl = _check_controller(controller, rate)
    if dampers is not None:
        plant = adf_modal_plant(structure, dampers, stiffness_damping=stiffness_damping, sample_rate_hz=rate,
                                fmax_hz=fmax_hz)
        zeta = plant.zeta
    else:
        if modes is None:
            modes = solve_modes(structure, fmax=fmax_hz)
        zeta = modal_damping(structure, modes, stiffness_damping)
        plant = plant_from_modes(modes, zeta=zeta, dynamics=False, delay=False, sample_rate_hz=rate)
    all_names = ACCELEROMETERS + tuple(n for n in names if n not in ACCELEROMETERS)
    inputs = plant.inputs
    A, B, C, D = plant.structural_matrices(outputs=all_names)
    dt = 1.0 / rate
    Ad, Bd, _, _ = zoh_discretize(A, B, C, D, dt)
    n, m = Ad.shape[0], Bd.shape[1]
    # left-limit sampling: the state carries the previous sample's force for the feedthrough D u_{k-1}
    A_aug = np.block([[Ad, np.zeros((n, m))], [np.zeros((m, n)), np.zeros((m, m))]])
    B_aug = np.vstack([Bd, np.eye(m)])
    C_aug = np.hstack([C, D])
    force = [f"f[{i}]" for i in range(m)]
    sys_plant = control.ss(A_aug, B_aug, C_aug, np.zeros((len(all_names), m)), dt, inputs=force,
                           outputs=list(all_names), name="modal_plant")
    if ctrl is None:
        closed = sys_plant
    else:
        Ac, Bc, Cc, Dc = ctrl
        w = [f"w[{i}]" for i in range(m)]
        v = [f"v[{i}]" for i in range(m)]
        feedback = control.ss(Ac, Bc, -Cc, -Dc, dt, inputs=list(ACCELEROMETERS), outputs=w, name="controller")
        delay = control.ss(np.zeros((m, m)), np.eye(m), np.eye(m), np.zeros((m, m)), dt, inputs=w, outputs=v,
                           name="delay")
        junction = control.summing_junction(inputs=["r", "v"], output="f", dimension=m, name="sum", dt=dt)
        closed = control.interconnect([sys_plant, feedback, delay, junction], inplist=[f"r[{i}]" for i in range(m)],
                                      outlist=list(all_names) + force, dt=dt)
    t = np.arange(u.shape[0]) * dt
    response = control.forced_response(closed, T=t, U=u.T)
    y = np.atleast_2d(response.outputs).T
    forces = y[:, len(all_names):] if ctrl is not None else u.copy()
    pick = [all_names.index(name) for name in names]
    info = {"n_modes": int(plant.n_modes), "max_mode_hz": float(plant.freq_hz.max()),
            "zeta": zeta, "stiffness_damping_s": float(stiffness_damping), "closed_loop": ctrl is not None,
            "inputs": inputs, "form": plant.form, "internal_states": plant.n_internal}
    return SimulationResult(t, y[:, pick], names, forces, "modal", info)


# ------------------------------------------------------------------------------------------------------------
# comparison
# ------------------------------------------------------------------------------------------------------------
def compare(reference, other, band_hz=10.0, order=4):
    """Relative RMS error of ``other`` against ``reference`` per output, below ``band_hz``.

    Both histories go through the same zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``,
    ``order``, -3 dB at ``band_hz`` Hz); the error is rms(y_other - y_ref) / rms(y_ref) (1).

    Returns
    -------
    dict
        output name -> relative RMS error (1).
    """
    import scipy.signal as ss

    if reference.output_names != other.output_names or reference.outputs.shape != other.outputs.shape:
        raise SimulationError("compare needs two results with the same outputs and samples")
    rate = 1.0 / (reference.time[1] - reference.time[0])
    sos = ss.butter(order, band_hz, fs=rate, output="sos")
    a = ss.sosfiltfilt(sos, reference.outputs, axis=0)
    b = ss.sosfiltfilt(sos, other.outputs, axis=0)
    err = np.sqrt(np.mean((b - a) ** 2, axis=0)) / np.sqrt(np.mean(a ** 2, axis=0))
    return dict(zip(reference.output_names, map(float, err)))
