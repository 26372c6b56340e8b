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

Viscoelastic damper struts (optional, ``dampers=``): each damped member becomes its causal Prony/ADF element
(:mod:`cemsim.damping.prony`): a spring k_inf in parallel with Maxwell arms (k_j in series with c_j = k_j tau_j),
one internal coordinate z_j (the dashpot's elongation, m) per arm. In exudyn:

* the member's ``ObjectConnectorSpringDamper`` keeps only its static force: stiffness 0, ``force`` = the static
  tension (N), no dashpot. It still gives the strut's geometric stiffness T (I - n n^T) / L and moves with the
  geometry, so the gravity preload and the static equilibrium are exactly today's;
* the strut's elastic law is one linear ``ObjectGenericODE2`` per strut on the coordinates [u_i (3), u_j (3),
  z (n_arms)] (a ``NodeGenericODE2`` holds the z_j): stiffness ``[[K_inst b b^T, -b k^T], [-k b^T, diag k]]``,
  damping ``diag(c)`` on z, no mass on z (``massMatrix`` 0 there: the arm equations c_j z_j' + k_j z_j =
  k_j b^T u are first order), with b = [-n, n] along the strut at the static state and the constant
  ``forceVector`` = K [u_i0, u_j0, 0] that makes the static state force-free. exudyn's implicit generalized-alpha
  solver integrates these rows as they are (zero mass, positive damping: its Newton matrix stays regular); the
  initial accelerations are not computed (they are zero at the static state at rest, and a zero mass row would
  make that solve singular).

Why this element (measured on one phase2_diagonal strut driven by a harmonic force, h = 1/5600 s, 1-25 Hz, and on
the full phase2_60 model; see ``benchmarks/bench_damped_fullsim.py`` and the tests): the linear ``ObjectGenericODE2``
reproduces the series' complex stiffness to 2-4e-4 (the integrator's error) at about the cost of any small linear
object (C++ residual and constant analytic Jacobian, no Python per step). The candidates it replaced:

* ``NodeGenericODE1`` + ``ObjectGenericODE1``: exudyn's generalized-alpha solver does integrate ODE1 coordinates,
  but an ODE1 object sees only its own coordinates: coupling z to the strut elongation needs a Python
  ``rhsUserFunction`` and the force back on the nodes a Python load user function (the Newton iteration then
  lacks that coupling in its Jacobian and needs full Newton with several iterations per step): 48-54 us per
  step for ONE strut against 3-4 us for the linear ODE2 object, i.e. > 3 ms per step for 60 struts.
* Maxwell arms as spring and dashpot connectors in series through an internal point mass: the internal 3D point
  has no lateral stiffness (the arms carry no static force), so every arm needs lateral supports or constraints
  (algebraic equations, which the notes found to force dense solver paths), 3 coordinates per arm instead of
  one, and a small mass whose stiff mode the integrator must damp; the 1D coordinate connectors
  (``ObjectConnectorCoordinateSpringDamper``) cannot act on the strut elongation n^T (u_j - u_i) directly.
* connector user functions (``springForceUserFunction``) cannot hold internal states without an extra node read
  from Python each call: the ODE1 case's cost again.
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

__all__ = ["DynamicRun", "FullModel", "add_adf_strut", "strut_complex_stiffness"]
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
    cpu_time_s: float = float("nan")

    @property
    def real_time_factor(self):
        """Simulated time over wall-clock time (1): > 1 is faster than real time."""
        return self.simulated_time_s / self.wall_time_s


def add_adf_strut(mbs, nodes, direction, u0, series):
    """Add one Prony/ADF strut element between two ``NodePoint`` nodes of ``mbs`` (module docstring).

    Parameters
    ----------
    mbs : exudyn MainSystem
    nodes : (int, int)
        exudyn node numbers of the strut's end nodes i, j.
    direction : array_like, shape (3,)
        Unit vector from i to j at the state the element linearizes about.
    u0 : array_like, shape (6,)
        The nodes' ODE2 coordinates (m) at that state: the element is force-free there.
    series : PronySeries-like
        ``k_inf``, ``stiffness`` (N/m) and ``damping`` (N s/m) of the arms.

    Returns
    -------
    int
        The ``NodeGenericODE2`` holding the arms' internal coordinates z_j (m).
    """
    n = np.asarray(direction, float)
    k = np.asarray(series.stiffness, float)
    c = np.asarray(series.damping, float)
    arms = k.size
    e = np.concatenate([-n, n])
    K = np.zeros((6 + arms, 6 + arms))
    K[:6, :6] = (series.k_inf + k.sum()) * np.outer(e, e)
    K[:6, 6:] = -np.outer(e, k)
    K[6:, :6] = K[:6, 6:].T
    K[6:, 6:] = np.diag(k)
    D = np.zeros_like(K)
    D[6:, 6:] = np.diag(c)
    zero = [0.0] * arms
    nz = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=zero, initialCoordinates=zero,
                                         initialCoordinates_t=zero, numberOfODE2Coordinates=arms))
    mbs.AddObject(eii.ObjectGenericODE2(
        nodeNumbers=list(nodes) + [nz], massMatrix=np.zeros_like(K), stiffnessMatrix=K, dampingMatrix=D,
        forceVector=list(map(float, K[:, :6] @ np.asarray(u0, float))),
        visualization=eii.VObjectGenericODE2(show=False)))
    return nz


def strut_complex_stiffness(series, f_hz, cycles=8, steps_per_second=5600, mass_kg=5.0, settle_s=1.5):
    """Complex stiffness (N/m) of one ADF strut element simulated by exudyn under a harmonic elongation.

    The element of :func:`add_adf_strut` joins a fixed node (a 1e12 kg point) to a ``mass_kg`` point guided along
    the strut axis (stiff lateral springs); a harmonic force F0 sin(omega t) on the point is integrated by the same
    generalized-alpha settings as :class:`FullModel` (h = 1 / ``steps_per_second``, ``settle_s`` plus ``cycles``
    periods), the steady-state elongation over the last ``cycles`` periods is fitted by least squares
    (x = Im(X exp(i omega t)) + offset) and ``K* = F0 / X + m omega^2``.

    Returns
    -------
    complex
    """
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(eii.ObjectGround())
    fixed = mbs.AddNode(eii.NodePoint(referenceCoordinates=[0.0, 0.0, 0.0]))
    mbs.AddObject(eii.MassPoint(nodeNumber=fixed, mass=1e12))
    free = mbs.AddNode(eii.NodePoint(referenceCoordinates=[1.0, 0.0, 0.0]))
    mbs.AddObject(eii.MassPoint(nodeNumber=free, mass=float(mass_kg)))
    marker = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=free))
    anchor = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=ground, localPosition=[1.0, 0.0, 0.0]))
    mbs.AddObject(eii.ObjectConnectorCartesianSpringDamper(markerNumbers=[anchor, marker], stiffness=[0.0, 1e7, 1e7],
                                                           visualization=eii.VObjectConnectorCartesianSpringDamper(
                                                               show=False)))
    add_adf_strut(mbs, (fixed, free), [1.0, 0.0, 0.0], np.zeros(6), series)
    w = 2.0 * np.pi * float(f_hz)
    force = 100.0
    mbs.AddLoad(eii.LoadForceVector(markerNumber=marker, loadVector=[0.0, 0.0, 0.0],
                                    loadVectorUserFunction=lambda mbs_, t, load: [force * np.sin(w * t), 0.0, 0.0]))
    sensor = mbs.AddSensor(eii.SensorNode(nodeNumber=free, storeInternal=True, writeToFile=False,
                                          outputVariableType=exu.OutputVariableType.Displacement))
    mbs.Assemble()
    h = 1.0 / steps_per_second
    end = settle_s + cycles / float(f_hz)
    steps = int(np.ceil(end / h))
    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = h
    ss.timeIntegration.endTime = steps * h
    ss.timeIntegration.numberOfSteps = steps
    ss.timeIntegration.adaptiveStep = False
    ss.timeIntegration.verboseMode = 0
    ss.timeIntegration.generalizedAlpha.spectralRadius = 0.9
    ss.timeIntegration.generalizedAlpha.computeInitialAccelerations = False
    ss.timeIntegration.newton.useModifiedNewton = True
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    ss.show.computationTime = False
    printing = exu.config.printToConsole
    try:
        exu.config.printToConsole = False
        mbs.SolveDynamic(ss)
    finally:
        exu.config.printToConsole = printing
    data = np.asarray(mbs.GetSensorStoredData(sensor))
    t, x = data[:, 0], data[:, 1]
    sel = t >= steps * h - cycles / float(f_hz)
    A = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(int(sel.sum()))])
    a, b, _ = np.linalg.lstsq(A, x[sel], rcond=None)[0]
    return complex(force / (a + 1j * b) + mass_kg * w * w)


class FullModel:
    """The full exudyn model of a :class:`~cemsim.structure.StructuralModel` at its static equilibrium.

    Parameters
    ----------
    structure : StructuralModel
        The model; its definition is rebuilt in exudyn and solved statically again (same equilibrium).
    stiffness_damping : float
        beta (s) of the dashpots d = beta k on every spring element (0: undamped).

    dampers : cemsim.damping.adf.PronyDampers, optional
        Damper struts as Prony/ADF elements (module docstring): ``members`` (0-based member indices) and
        ``series_of_member()`` (objects with ``k_inf``, ``stiffness``, ``damping`` in N/m and N s/m). Their
        members get no stiffness-proportional dashpot: their own law replaces the elastic stiffness.

    Notes
    -----
    One object can run several simulations: each :meth:`run` starts again from the static state.
    """

    def __init__(self, structure, stiffness_damping=0.0, dampers=None):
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
        self.dampers = dampers
        damped = set() if dampers is None else {int(m) for m in dampers.members}
        if self.stiffness_damping > 0:
            beta = self.stiffness_damping
            for m, obj in enumerate(self.system.member_objects):
                if m not in damped:
                    mbs.SetObjectParameter(obj, "damping", float(beta * layout.member_stiffness[m]))
            for obj in self.system.spring_objects:
                k = np.asarray(mbs.GetObjectParameter(obj, "stiffness"), float)
                mbs.SetObjectParameter(obj, "damping", list(map(float, beta * k)))
        # thruster loads along fixed global directions (a follower force differs to second order only)
        self.thrusters = sorted(definition.thrusters, key=lambda s: s.index)
        self.loads = []
        self._load_share = []  # (thruster position, weight) of each load: a centroid station shares its force
        self._directions = []
        for j, t in enumerate(self.thrusters):
            u = np.asarray(t.direction, float)
            self._directions.append(u / np.linalg.norm(u))
            for name, weight in t.points:
                node = definition.node_index(name)
                self.loads.append(mbs.AddLoad(eii.LoadForceVector(markerNumber=self.system.node_markers[node],
                                                                  loadVector=[0.0, 0.0, 0.0])))
                self._load_share.append((j, weight))
        self._directions = np.array(self._directions)
        self.n_internal = 0
        if dampers is not None:
            self._add_dampers(dampers)
        mbs.Assemble()
        n_ode2 = mbs.systemData.GetODE2Coordinates().size
        # internal coordinates (appended after the physical ones) start relaxed: z = 0 at the static state
        self.q0 = np.concatenate([self.q0, np.zeros(n_ode2 - self.q0.size)])
        self.mapping = self.system.coordinate_map()
        self._physical = self.mapping >= 0
        self._payload_rot = [np.asarray(mbs.systemData.GetNodeLTGODE2(nd), int)[3:6]
                             for nd in self.system.payload_nodes]
        self._R0 = [RotationVector2RotationMatrix(self.q0[idx]) for idx in self._payload_rot]
        self._rot_dofs = [layout.payload_dof0[p] + 3 + np.arange(3) for p in range(layout.n_payloads)]

    def _add_dampers(self, dampers):
        """Swap each damped member's elastic stiffness for its ADF element (module docstring)."""
        mbs = self.system.mbs
        layout = self.system.layout
        members = np.asarray(dampers.members, int)
        if members.size and (members.min() < 0 or members.max() >= layout.n_members):
            raise CemsimError(f"damper member indices must lie in 0..{layout.n_members - 1}")
        xyz = self.static.xyz
        self.internal_nodes = []
        for m, series in zip(members, dampers.series_of_member()):
            obj = self.system.member_objects[m]
            mbs.SetObjectParameter(obj, "stiffness", 0.0)
            mbs.SetObjectParameter(obj, "damping", 0.0)
            mbs.SetObjectParameter(obj, "force", float(self.static.member_forces[m]))
            a, b = layout.member_nodes[m]
            n = xyz[b] - xyz[a]
            n = n / np.linalg.norm(n)
            nodes = [self.system.node_numbers[a], self.system.node_numbers[b]]
            u0 = np.concatenate([self.q0[mbs.systemData.GetNodeLTGODE2(nd)] for nd in nodes])
            nz = add_adf_strut(mbs, nodes, n, u0, series)
            arms = len(series.stiffness)
            self.internal_nodes.append(nz)
            self.n_internal += arms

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
        return self._to_cemsim(np.asarray(D, float))[: self.ndof, : self.ndof]

    def _to_cemsim(self, matrix):
        """An exudyn ODE2 matrix in [cemsim DOFs, internal coordinates] order, payload rotations in psi."""
        n = self.ndof + self.n_internal
        out = np.zeros((n, n))
        index = np.empty(self.mapping.size, int)
        index[self._physical] = self.mapping[self._physical]
        index[~self._physical] = self.ndof + np.arange(self.n_internal)
        out[np.ix_(index, index)] = matrix
        T_inv = np.eye(n)
        for idx, dofs in zip(self._payload_rot, self._rot_dofs):
            T_inv[np.ix_(dofs, dofs)] = np.linalg.inv(RotationVector2G(self.q0[idx]))
        return T_inv.T @ out @ T_inv

    def linearized_system(self):
        """exudyn's linearization (M, K, D) at the static state: dense, in cemsim's DOFs then the internal coordinates.

        Shapes (ndof + n_internal) square; SI (kg, N/m, N s/m; payload rotations in psi as
        :meth:`linearized_damping`). With viscoelastic struts the internal coordinates are their arms' z_j (m), in
        the order of ``dampers.members`` and of each series' arms; their mass rows are zero.
        """
        mbs = self.system.mbs
        mbs.Assemble()
        self._reset()
        M, K, D = mbs.ComputeLinearizedSystem(self._settings(1.0 / 1400.0))
        return tuple(self._to_cemsim(np.asarray(x, float)) for x in (M, K, D))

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
        # zero-mass internal coordinates of the damper struts make the initial-acceleration solve singular; at the
        # static state at rest the accelerations are zero anyway
        ss.timeIntegration.generalizedAlpha.computeInitialAccelerations = self.n_internal == 0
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
        phys = self._physical
        x[self.mapping[phys]] = (q - self.q0)[phys]
        a[self.mapping[phys]] = q_tt[phys]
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
        shares = self._load_share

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
            for load, (j, weight) in zip(loads, shares):
                mbs_.SetLoadParameter(load, "loadVector", list(map(float, weight * forces[j] * directions[j])))
            state["next"] = k + 1
            state["callback"] += time.perf_counter() - t0
            return True

        mbs.SetPreStepUserFunction(pre_step)
        settings = self._settings(h, n_samples * steps_per_sample, spectral_radius, newton_tolerance)
        printing = exu.config.printToConsole
        t0 = time.perf_counter()
        c0 = time.process_time()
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
        cpu = time.process_time() - c0
        if not ok:
            raise CemsimError("exudyn's time integration did not converge")
        if state["next"] != n_samples:
            raise CemsimError(f"exudyn's time integration stopped after {state['next']} of {n_samples} samples")
        return DynamicRun(n_samples * sample_period, wall, state["callback"], h, n_samples * steps_per_sample, cpu)
