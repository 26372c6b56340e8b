"""Time integration of the full exudyn model about its static equilibrium, with a sampled-data loop.

This is the exudyn side of :mod:`cemsim.fullsim` (exudyn stays behind :mod:`cemsim.structure`). The model
is the same nonlinear multibody system that :func:`~cemsim.structure.build_structure` solves statically
(node balls, axial spring-dampers with their preload, rigid payloads on penalty springs, suspension
devices), rebuilt and brought to the same static equilibrium under gravity, then integrated by exudyn's
generalized-alpha method in ONE ``SolveDynamic`` call over the whole run. A ``PreStepUserFunction`` runs
at every sample instant t_k = k T: it reads the state, hands it to a Python callback and sets the
thruster loads that the callback returns; they stay constant until the next sample (zero-order hold).

State handed to the callback, in cemsim's DOF numbering (see :mod:`cemsim.structure.assembly`):

* ``x`` (ndof,): node translations from the static position (m); payload centre-of-mass translations (m)
  and payload rotations psi (rad), the rotation vector of R(t) R_0^T (global axes; R_0 the static
  orientation). To first order psi = G(theta_0) (theta - theta_0), cemsim's payload rotation coordinates.
* ``a`` (ndof,): node and payload translational accelerations (m/s^2); the payload rotation entries hold
  G(theta) theta'' (rad/s^2, the angular-velocity-rate part; the term in theta' is left out: nothing
  downstream reads them).

Both are read at the start of the step that begins at t_k, i.e. the converged state at the end of the
previous step: the left limit t_k^-, before the new thruster forces act (the ADC samples, then the DAC
is updated).

Damping (optional): every spring-damper gets the dashpot d = beta k of its own stiffness k (axial for
the struts and cable elements, per axis for the Cartesian springs), which linearizes to the viscous
damping matrix D = beta K_e (the elastic stiffness without the geometric part; checked against exudyn's
own linearization in the tests).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import exudyn as exu
import exudyn.itemInterface as eii
import numpy as np
from exudyn.rigidBodyUtilities import RotationMatrix2RotationVector, RotationVector2G, RotationVector2RotationMatrix

from cemsim.errors import CemsimError
from cemsim.io.signals import watching
from cemsim.structure.exudyn_system import ExudynSystem

__all__ = ["DynamicRun", "FullModel"]
_VERBOSE = False  # exudyn solver output, for debugging


@dataclass(frozen=True)
class DynamicRun:
    """Statistics of one ``SolveDynamic`` run.

    Attributes
    ----------
    simulated_time_s : float
        Simulated time (s).
    wall_time_s : float
        Wall-clock time of ``SolveDynamic`` (s), the callback included.
    callback_time_s : float
        Wall-clock time spent in the sampling callback and in reading the state (s).
    step_size_s : float
        Integrator step (s).
    n_steps : int
        Integration steps.
    """

    simulated_time_s: float
    wall_time_s: float
    callback_time_s: float
    step_size_s: float
    n_steps: int

    @property
    def real_time_factor(self):
        """Simulated time over wall-clock time (1): > 1 is faster than real time."""
        return self.simulated_time_s / self.wall_time_s


class FullModel:
    """The full exudyn model of a :class:`~cemsim.structure.StructuralModel` at its static equilibrium.

    Parameters
    ----------
    structure : StructuralModel
        The model; its definition is rebuilt in exudyn and solved statically again (same equilibrium).
    stiffness_damping : float
        beta (s) of the dashpots d = beta k on every spring element (0: undamped).

    Notes
    -----
    One object can run several simulations: each :meth:`run` starts again from the static state.
    """

    def __init__(self, structure, stiffness_damping=0.0):
        from cemsim.structure.model import build_layout

        if not (np.isfinite(stiffness_damping) and stiffness_damping >= 0):
            raise CemsimError(f"stiffness_damping must be a finite beta >= 0 s, got {stiffness_damping!r}")
        self.structure = structure
        self.stiffness_damping = float(stiffness_damping)
        definition = structure.definition
        layout, reference_length = build_layout(definition)
        self.system = ExudynSystem(layout, definition.node_xyz, reference_length, definition.gravity)
        self.static = self.system.solve_static()
        mbs = self.system.mbs
        # the static state; Assemble() resets the coordinates to the nodes' initial values (the stress-free
        # geometry), so every run sets them back to this state explicitly
        self.q0 = np.array(mbs.systemData.GetODE2Coordinates(), float)
        if self.stiffness_damping > 0:
            beta = self.stiffness_damping
            for m, obj in enumerate(self.system.member_objects):
                mbs.SetObjectParameter(obj, "damping", float(beta * layout.member_stiffness[m]))
            for obj in self.system.spring_objects:
                k = np.asarray(mbs.GetObjectParameter(obj, "stiffness"), float)
                mbs.SetObjectParameter(obj, "damping", list(map(float, beta * k)))
        # thruster loads along fixed global directions (a follower force differs to second order only)
        self.thrusters = sorted(definition.thrusters, key=lambda s: s.index)
        self.loads = []
        self._directions = []
        for t in self.thrusters:
            node = definition.node_index(t.node)
            u = np.asarray(t.direction, float)
            self._directions.append(u / np.linalg.norm(u))
            self.loads.append(mbs.AddLoad(eii.LoadForceVector(markerNumber=self.system.node_markers[node],
                                                              loadVector=[0.0, 0.0, 0.0])))
        self._directions = np.array(self._directions)
        mbs.Assemble()
        self.mapping = self.system.coordinate_map()
        self._payload_rot = [np.asarray(mbs.systemData.GetNodeLTGODE2(nd), int)[3:6]
                             for nd in self.system.payload_nodes]
        self._R0 = [RotationVector2RotationMatrix(self.q0[idx]) for idx in self._payload_rot]
        self._rot_dofs = [layout.payload_dof0[p] + 3 + np.arange(3) for p in range(layout.n_payloads)]

    @property
    def ndof(self):
        return self.structure.ndof

    def linearized_damping(self):
        """exudyn's linearized damping matrix at the static state, in cemsim's DOFs (dense, N s/m).

        From ``ComputeLinearizedSystem``; payload rotations transformed to psi coordinates as
        :meth:`ExudynSystem.stiffness_matrix` does (G^-T D G^-1).
        """
        mbs = self.system.mbs
        mbs.Assemble()
        self._reset()
        _, _, D = mbs.ComputeLinearizedSystem(self._settings(1.0 / 1400.0))
        D = np.asarray(D, float)
        out = np.zeros((self.ndof, self.ndof))
        out[np.ix_(self.mapping, self.mapping)] = D
        T_inv = np.eye(self.ndof)
        for idx, dofs in zip(self._payload_rot, self._rot_dofs):
            T_inv[np.ix_(dofs, dofs)] = np.linalg.inv(RotationVector2G(self.q0[idx]))
        return T_inv.T @ out @ T_inv

    # ------------------------------------------------------------------------------------------------
    def _settings(self, step_size, n_steps=1, spectral_radius=0.9, newton_tolerance=1e-6):
        ss = exu.SimulationSettings()
        ss.solution.file.write = False
        ss.solution.sensors.active = False
        ss.timeIntegration.endTime = n_steps * step_size
        ss.timeIntegration.numberOfSteps = int(n_steps)
        ss.timeIntegration.adaptiveStep = False
        ss.timeIntegration.verboseMode = 2 if _VERBOSE else 0
        ss.timeIntegration.generalizedAlpha.spectralRadius = float(spectral_radius)
        ss.timeIntegration.generalizedAlpha.computeInitialAccelerations = True
        ss.timeIntegration.newton.useModifiedNewton = True
        ss.timeIntegration.newton.relativeTolerance = float(newton_tolerance)
        ss.timeIntegration.newton.absoluteTolerance = 1e-4  # N: above the round-off floor (~5e-6 N) of the residual
        ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        ss.show.computationTime = False
        ss.show.statistics = False
        return ss

    def _reset(self):
        mbs = self.system.mbs
        zero = np.zeros_like(self.q0)
        for config in (exu.ConfigurationType.Initial, exu.ConfigurationType.Current):
            mbs.systemData.SetODE2Coordinates(self.q0, configuration=config)
            mbs.systemData.SetODE2Coordinates_t(zero, configuration=config)
            mbs.systemData.SetODE2Coordinates_tt(zero, configuration=config)
        for load in self.loads:
            mbs.SetLoadParameter(load, "loadVector", [0.0, 0.0, 0.0])

    def read_state(self):
        """(x, a) of the current exudyn state in cemsim's DOFs (see the module docstring; m, rad, m/s^2)."""
        sd = self.system.mbs.systemData
        cur = exu.ConfigurationType.Current
        q = np.asarray(sd.GetODE2Coordinates(configuration=cur))
        q_tt = np.asarray(sd.GetODE2Coordinates_tt(configuration=cur))
        x = np.empty(self.ndof)
        a = np.empty(self.ndof)
        x[self.mapping] = q - self.q0
        a[self.mapping] = q_tt
        for idx, dofs, R0 in zip(self._payload_rot, self._rot_dofs, self._R0):
            theta = q[idx]
            x[dofs] = RotationMatrix2RotationVector(RotationVector2RotationMatrix(theta) @ R0.T)
            a[dofs] = RotationVector2G(theta) @ q_tt[idx]
        return x, a

    def run(self, n_samples, sample_period, steps_per_sample, callback, spectral_radius=0.9,
            newton_tolerance=1e-6):
        """Integrate over ``n_samples`` sample periods with a zero-order-hold sampled loop.

        Parameters
        ----------
        n_samples : int
            Number of samples; the run covers n_samples * sample_period (s).
        sample_period : float
            Sample period T (s).
        steps_per_sample : int
            Integrator steps per sample (step h = T / steps_per_sample).
        callback : callable
            ``callback(k, x, a) -> forces``: at each sample k = 0 .. n_samples - 1 with the state at
            t_k^- (cemsim DOFs, module docstring), returns the thruster forces (N, along each thruster's
            axis, in thruster index order) held over [t_k, t_{k+1}).
        spectral_radius : float
            Generalized-alpha spectral radius at infinite frequency (1).
        newton_tolerance : float
            Relative and absolute tolerance of the (modified) Newton iteration.

        Returns
        -------
        DynamicRun
        """
        mbs = self.system.mbs
        mbs.Assemble()
        self._reset()
        h = sample_period / steps_per_sample
        state = {"next": 0, "callback": 0.0}
        directions = self._directions
        loads = self.loads

        def pre_step(mbs_, t):
            try:
                return _pre_step(mbs_, t)
            except BaseException as exc:  # exudyn swallows the traceback (and a KeyboardInterrupt): keep it
                state["error"] = exc
                return False

        def _pre_step(mbs_, t):
            t_start = t - h  # exudyn passes the time at the END of the step about to be computed
            k = int(round(t_start / sample_period))
            if k != state["next"] or abs(t_start - k * sample_period) > 0.25 * h or k >= n_samples:
                return True
            t0 = time.perf_counter()
            x, a = self.read_state()
            forces = np.asarray(callback(k, x, a), float)
            for load, f, u in zip(loads, forces, directions):
                mbs_.SetLoadParameter(load, "loadVector", list(map(float, f * u)))
            state["next"] = k + 1
            state["callback"] += time.perf_counter() - t0
            return True

        mbs.SetPreStepUserFunction(pre_step)
        settings = self._settings(h, n_samples * steps_per_sample, spectral_radius, newton_tolerance)
        printing = exu.config.printToConsole
        t0 = time.perf_counter()
        with watching() as watch:  # exudyn swallows Ctrl-C: it stops early and returns, or raises its own error
            try:
                exu.config.printToConsole = _VERBOSE
                ok = mbs.SolveDynamic(settings)
            except Exception as exc:  # exudyn raises RuntimeError/ValueError/SystemError from its C++ core
                watch.check()
                if "error" in state:
                    raise state["error"] from exc
                raise CemsimError(f"exudyn's time integration failed: {' '.join(str(exc).split())}") from exc
            finally:
                exu.config.printToConsole = printing
                mbs.SetPreStepUserFunction(0)
            watch.check()
        if isinstance(state.get("error"), KeyboardInterrupt):  # SIGINT/SIGTERM in the callback
            raise state["error"]
        wall = time.perf_counter() - t0
        if not ok:
            raise CemsimError("exudyn's time integration did not converge")
        if state["next"] != n_samples:
            raise CemsimError(f"exudyn's time integration stopped after {state['next']} of {n_samples} samples")
        return DynamicRun(n_samples * sample_period, wall, state["callback"], h, n_samples * steps_per_sample)
