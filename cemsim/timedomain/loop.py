"""The digital control loop of the CEM on the reduced modal model, sampled at 350 Hz.

The plant (thrusters -> structure -> accelerometers with their Bessel filters, and the LOS outputs) is discretized by
an exact zero-order hold at the controller's sample period: the real-time computer holds each thruster command
for one sample, so the ZOH model is exact for the digital disturbance and control commands. The controller is the
discrete one of a :class:`~cemsim.control.Controller` (u = -(C x + D y), inputs in/s^2 or in/s, outputs V).

The computational delay (report §2.2.5: one sample) is modelled two ways:

``delay="sample"`` (default)
    exactly: the command computed from the sample y[k] is applied from sample k + 1 on (the plant without its
    Padé filter);
``delay="pade"``
    as the frequency-domain analysis models it: the plant's first-order Padé filter on the measured outputs, the
    command applied in the same sample (for cross-checks against the covariance analysis of the same system).

The loop gain ``gain`` multiplies the controller output (the CPOT parameter of the real-time software, report §3.5).

States of the closed loop: [plant (ZOH), controller, delayed commands (``delay="sample"``)]. Inputs: the
disturbance commands d (V) added to the controller's commands at the thruster inputs. Outputs: the requested
plant outputs (SI: m/s^2, m/s, rad), then the controller commands u (V).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["DigitalLoop", "digital_loop"]

IN = 0.0254  # m per inch: the controllers read accelerations in in/s^2 (velocities in in/s)


@dataclass(frozen=True)
class DigitalLoop:
    """A discrete closed loop (immutable); ``A B C D`` in the state order documented in the module.

    Attributes
    ----------
    A, B, C, D : ndarray
        x[k+1] = A x[k] + B d[k], [z; u][k] = C x[k] + D d[k].
    dt : float
        Sample period, s.
    inputs : tuple of str
        ``thruster_1..8`` (disturbance commands, V).
    outputs : tuple of str
        Plant outputs (SI), then ``u_thruster_1..8`` (controller commands, V).
    n_plant, n_controller, n_delay : int
        State counts of the three blocks.
    gain : float
        Loop gain multiplier (0: open loop, the controller runs but its commands are not applied).
    delay : str
        ``"sample"`` or ``"pade"``.
    controller : str
        Controller name.
    plant_states : tuple of str
        Names of the first ``n_plant`` states (:meth:`cemsim.plant.ModalPlant.matrices`: ``xi_<mode>`` are the
        mass-normalized modal displacements, m sqrt(kg)).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    inputs: tuple
    outputs: tuple
    n_plant: int
    n_controller: int
    n_delay: int
    gain: float
    delay: str
    controller: str
    plant_states: tuple = ()

    @property
    def n_states(self):
        return self.A.shape[0]

    def output_index(self, names):
        """Row indices of output names (a clear error for an unknown one)."""
        try:
            return [self.outputs.index(n) for n in names]
        except ValueError:
            bad = [n for n in names if n not in self.outputs]
            raise CemsimError(f"unknown loop output(s) {bad}; known: {', '.join(self.outputs)}") from None

    def is_stable(self):
        """All closed-loop poles inside the unit circle."""
        return bool(self.n_states == 0 or np.max(np.abs(np.linalg.eigvals(self.A))) < 1.0)

    def statespace(self):
        """The loop as a discrete python-control ``StateSpace`` with named signals."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.dt, inputs=list(self.inputs),
                          outputs=list(self.outputs), name=f"loop_{self.controller}".replace(".", "_"))

    def simulate(self, d, x0=None, return_states=False):
        """Response to the disturbance commands ``d`` (n_samples, 8) in V from the state ``x0`` (default 0).

        Returns
        -------
        (Y, x_end) or (Y, x_end, X)
            Outputs (n_samples, n_outputs) at the samples (the controller's measurements in in/s^2 or in/s, the
            other plant outputs in SI, V for the commands) and the final state; with ``return_states`` also the
            states at the samples (n_samples, n_states).
        """
        import control

        d = np.asarray(d, float)
        if d.ndim != 2 or d.shape[1] != len(self.inputs):
            raise CemsimError(f"disturbance commands must have shape (n_samples, {len(self.inputs)}), got {d.shape}")
        if not np.all(np.isfinite(d)):
            raise CemsimError("disturbance commands hold non-finite values")
        x0 = np.zeros(self.n_states) if x0 is None else np.asarray(x0, float)
        if d.shape[0] == 0:
            empty = np.zeros((0, len(self.outputs))), x0
            return (*empty, np.zeros((0, self.n_states))) if return_states else empty
        t = np.arange(d.shape[0]) * self.dt
        res = control.forced_response(self.statespace(), T=t, U=d.T, X0=x0, return_x=True)
        x = np.asarray(res.states).reshape(self.n_states, -1)
        x_end = self.A @ x[:, -1] + self.B @ d[-1]
        Y = np.asarray(res.outputs).reshape(len(self.outputs), -1).T
        return (Y, x_end, x.T) if return_states else (Y, x_end)


def _discrete_plant(plant, controller, delay, outputs):
    from cemsim.plant.blocks import zoh_discretize

    dt = float(controller.discrete.dt)
    if not (dt > 0):
        raise CemsimError(f"controller {controller.name}: the time-domain loop needs its discrete form (dt > 0)")
    if delay not in ("sample", "pade"):
        raise CemsimError(f"delay must be 'sample' or 'pade', not {delay!r}")
    p = plant.with_options(delay=(delay == "pade"), sample_rate_hz=1.0 / dt)
    meas = list(controller.discrete.input_labels)
    thr = list(controller.discrete.output_labels)
    unknown = [s for s in meas if s not in p.outputs] + [s for s in thr if s not in p.inputs]
    if unknown:
        raise CemsimError(f"controller {controller.name}: signals {unknown} are not plant signals")
    outs = meas + [o for o in outputs if o not in meas]
    A, B, C, D, states = p.matrices(thr, outs)
    scale = np.ones(len(outs))
    scale[:len(meas)] = 1.0 / IN  # the controller reads in/s^2 (in/s)
    return zoh_discretize(A, B, C * scale[:, None], D * scale[:, None], dt), meas, thr, outs, dt, tuple(states)


def digital_loop(plant, controller, *, outputs=("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y"),
                 gain=1.0, delay="sample"):
    """Build the 350 Hz closed loop of ``plant`` and ``controller`` (see the module docstring).

    Parameters
    ----------
    plant : cemsim.plant.ModalPlant
        The evaluation plant (e.g. :func:`cemsim.control.evaluate.evaluation_plant`).
    controller : cemsim.control.Controller
        Designed or loaded (:func:`cemsim.control.saved.load_controller`); its discrete form is run.
    outputs : sequence of str
        Plant outputs to record besides the controller's measurements (which come first, in SI units).
    gain : float
        Loop gain multiplier (CPOT); 0 gives the open loop.
    delay : {"sample", "pade"}

    Returns
    -------
    DigitalLoop
    """
    if not (np.isfinite(gain) and gain >= 0):
        raise CemsimError(f"loop gain must be a finite number >= 0, got {gain!r}")
    (Ap, Bp, Cp, Dp), meas, thr, outs, dt, states = _discrete_plant(plant, controller, delay, outputs)
    Kd = controller.discrete
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(x, float)) for x in (Kd.A, Kd.B, Kd.C, Kd.D))
    nk = Kd.nstates
    if nk == 0:
        Ak, Bk, Ck = np.zeros((0, 0)), np.zeros((0, len(meas))), np.zeros((len(thr), 0))
    nm, m, n = len(meas), len(thr), Ap.shape[0]
    Cy, Dy, Cz, Dz = Cp[:nm], Dp[:nm], Cp, Dp
    labels = tuple(outs) + tuple(f"u_{t}" for t in thr)
    if delay == "pade":
        from cemsim.control.evaluate import close_loop_matrices

        # outputs of close_loop_matrices: [z (rows after the measurements), u]; record the measurements too
        A, B, C, D = close_loop_matrices((Ap, Bp, np.vstack([Cy, Cz]), np.vstack([Dy, Dz])), (Ak, Bk, Ck, Dk), nm,
                                         gain)
        # close_loop_matrices returns u = -gain C y (the applied command); report the controller's command u
        if gain > 0:
            C[-m:] /= gain
            D[-m:] /= gain
        else:
            # open loop: the controller still runs on y; its command is -(Ck xk + Dk y)
            xk = np.zeros((m, n + nk))
            xk[:, n:] = -Ck
            xk[:, :n] = -Dk @ Cy
            C[-m:], D[-m:] = xk, -Dk @ Dy
        return DigitalLoop(A, B, C, D, dt, tuple(thr), labels, n, nk, 0, float(gain), delay, controller.name, states)
    # exact one-sample delay: v[k] = d[k] + gain * ud[k], ud[k+1] = u[k] = -(Ck xk[k] + Dk y[k])
    g = float(gain)
    A = np.zeros((n + nk + m, n + nk + m))
    B = np.zeros((n + nk + m, m))
    sp, sk, sd = slice(0, n), slice(n, n + nk), slice(n + nk, n + nk + m)
    A[sp, sp], A[sp, sd], B[sp] = Ap, g * Bp, Bp
    # y[k] = Cy xp + Dy (d + g ud)
    A[sk, sp], A[sk, sk], A[sk, sd], B[sk] = Bk @ Cy, Ak, g * Bk @ Dy, Bk @ Dy
    A[sd, sp], A[sd, sk], A[sd, sd], B[sd] = -Dk @ Cy, -Ck, -g * Dk @ Dy, -Dk @ Dy
    C = np.zeros((len(labels), n + nk + m))
    D = np.zeros((len(labels), m))
    C[:len(outs), sp], C[:len(outs), sd], D[:len(outs)] = Cz, g * Dz, Dz
    C[len(outs):] = A[sd]
    D[len(outs):] = B[sd]
    return DigitalLoop(A, B, C, D, dt, tuple(thr), labels, n, nk, m, g, delay, controller.name, states)
