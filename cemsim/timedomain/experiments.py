"""The report's time-domain tests, run on the reduced modal model in a 350 Hz digital loop (:mod:`.loop`).

- :func:`random_test`: Gaussian random thruster commands band-limited to 1-10 Hz, equal on all eight thrusters,
  added to the controller's commands; RMS of the LOS outputs (arc-sec) and of the controller commands (V) over a
  record (the report: 120 s, §3.1.1, Tables 3.1-3.6), beside the covariance of the same discrete system.
- :func:`dwell_test`: sinusoidal thruster inputs at the first three elastic mode frequencies for 7 s with the loop
  open, the loop closed at 10 s (Figs. 2.27, 3.14, 3.30); the LOS histories and their RMS before/after closure.
- :func:`frf_test`: closed-loop random test -> H1 frequency responses (thrusters -> accelerometers) -> ERA
  -> identified closed-loop frequencies and damping of the dominant modes (Table 3.7, §3.3.5), beside the
  closed-loop poles of the model.
- :func:`cpot_test`: the loop gain raised step by step (the CPOT parameter, §3.5) until the random response grows
  without bound; the first unstable gain beside the eigenvalue limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cemsim.errors import CemsimError
from cemsim.timedomain.loop import digital_loop

__all__ = ["CpotResult", "DecayResult", "DwellResult", "FrfResult", "RandomResult", "cpot_test", "decay_test",
           "dwell_test", "frf_test", "random_test"]

ARCSEC = math.pi / 180.0 / 3600.0
#: Highest loop gain multiplier the default CPOT scan (and its eigenvalue limit search) goes to
CPOT_MAX_GAIN = 10.0
LOS = ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y")
KEYS = ("oss1x", "oss1y", "oss2x", "oss2y", "oss4x", "oss4y")


def _one_blas_thread(func):
    """Run ``func`` with one BLAS thread (:func:`cemsim.control.evaluate.single_thread_blas`: the ~250-state loops'
    eigenvalue problems and step recursions are many times faster single-threaded on this class of machine)."""
    import functools

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from cemsim.control.evaluate import single_thread_blas

        with single_thread_blas():
            return func(*args, **kwargs)

    return wrapper


def _positive(name, value):
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value > 0):
        raise CemsimError(f"{name} must be a positive number, got {value!r}")
    return float(value)


#: Longest record of a time-domain test (s): an hour at 350 Hz, 1.26 million samples per signal (the report's
#: longest record is the 600 s FRF test).
MAX_RECORD_S = 3600.0


def _record_length(name, value, minimum_s, why):
    """A record length (s) within [minimum_s, MAX_RECORD_S]; ``why`` says what needs the minimum."""
    value = _positive(name, value)
    if value < minimum_s:
        raise CemsimError(f"{name} = {value:g} s is too short: {why} needs at least {minimum_s:g} s")
    if value > MAX_RECORD_S:
        raise CemsimError(f"{name} = {value:g} s is longer than the {MAX_RECORD_S:g} s a test records "
                          f"({MAX_RECORD_S * 350:.3g} samples per signal at 350 Hz)")
    return value


def _disturbance(n, dt, intensity, band_hz, order, rng, n_inputs=8):
    """Band-limited Gaussian commands (n, 8), V: discrete white noise of covariance W/dt through the discrete
    Butterworth band-pass of :func:`cemsim.analysis.band_limited_noise_filter` (the continuous intensity W)."""
    import control

    from cemsim.analysis import band_limited_noise_filter, white_noise

    flt = band_limited_noise_filter(band_hz[0], band_hz[1], order=order, fs=1.0 / dt, n_channels=n_inputs)
    w = white_noise(n, intensity / dt, n_inputs, rng=rng)
    t = np.arange(n) * dt
    return np.asarray(control.forced_response(flt, T=t, U=w.T).outputs).reshape(n_inputs, -1).T, flt


def _summary(result):
    """JSON-ready dict of a test result's summary fields, in field order: the records (the fields declared with
    ``repr=False``: time histories, FRFs, response names) are left out."""
    import dataclasses

    from cemsim.jsonable import jsonable

    return jsonable({f.name: getattr(result, f.name) for f in dataclasses.fields(result) if f.repr})


@dataclass(frozen=True)
class RandomResult:
    """A random test: RMS over the record (after ``settle_s``) and the covariance of the same discrete loop."""

    controller: str
    duration_s: float
    settle_s: float
    gain: float
    delay: str
    intensity: float
    rms_arcsec: dict
    rms_volts: list
    predicted_arcsec: dict
    predicted_volts: list
    disturbance_rms_volts: float
    seed: int | None
    history: dict = field(default=None, repr=False, compare=False)

    def as_dict(self):
        return _summary(self)


@_one_blas_thread
def random_test(plant, controller, intensity, *, duration_s=120.0, settle_s=20.0, gain=1.0, delay="sample",
                band_hz=(1.0, 10.0), filter_order=4, seed=None, keep_history=False):
    """Random disturbance test (report §3.1.1): RMS LOS and commands from a simulated record.

    Parameters
    ----------
    plant : cemsim.plant.ModalPlant
    controller : cemsim.control.Controller
    intensity : float
        Continuous white-noise intensity W at the band-pass filter input (as
        :func:`cemsim.openloop.open_loop_rms` calibrates it), V^2 s.
    duration_s : float
        Record length used for the RMS (the report: 120 s).
    settle_s : float
        Simulated before the record starts (from rest), discarded.
    gain : float
        Loop gain (CPOT); 0 is the open loop.
    delay : {"sample", "pade"}
    band_hz : (float, float)
        Disturbance band (Hz).
    seed : int, optional
        Random generator seed.
    keep_history : bool
        Keep the time histories (``history``: ``t`` s, ``los`` arc-sec, ``u`` V, ``d`` V; ``meas`` the
        controller's measurements in in/s^2 (accelerometers) or in/s, named by ``meas_names``; ``xi`` the
        plant's mass-normalized modal displacements, m sqrt(kg), of the modes ``mode_numbers``, so that the
        node displacements are ``phi[:, mode_numbers - 1] @ xi`` with the shapes the plant was built from).

    Returns
    -------
    RandomResult
    """
    from cemsim.analysis import covariance_rms

    duration_s = _record_length("duration_s", duration_s, 1.0, "an RMS of the 1-10 Hz random response (a "
                                                        "period of its lowest frequency)")
    intensity = _positive("intensity", intensity)
    if not (math.isfinite(settle_s) and 0 <= settle_s <= MAX_RECORD_S):
        raise CemsimError(f"settle_s must be in [0, {MAX_RECORD_S:g}] s, got {settle_s!r}")
    loop = digital_loop(plant, controller, outputs=LOS, gain=gain, delay=delay)
    if not loop.is_stable():
        raise CemsimError(f"the closed loop of {controller.name} at gain {gain} is unstable: no random test")
    dt = loop.dt
    n_settle, n = int(round(settle_s / dt)), int(round(duration_s / dt))
    d, flt = _disturbance(n_settle + n, dt, intensity, band_hz, filter_order, seed)
    if keep_history:
        Y, _, X = loop.simulate(d, return_states=True)
        X = X[n_settle:]
    else:
        Y, _ = loop.simulate(d)
    Y, d = Y[n_settle:], d[n_settle:]
    los_rows = loop.output_index(LOS)
    u_rows = [i for i, o in enumerate(loop.outputs) if o.startswith("u_")]
    rms = np.sqrt(np.mean(Y**2, axis=0))
    cov = covariance_rms(loop.statespace(), intensity / dt, shaping_filter=flt)
    history = None
    if keep_history:
        meas = list(controller.discrete.input_labels)
        xi_rows = [loop.plant_states.index(f"xi_{int(m)}") for m in plant.mode_numbers]
        history = {"t": np.arange(n) * dt, "los": Y[:, los_rows] / ARCSEC, "u": Y[:, u_rows], "d": d,
                   "los_names": LOS, "u_names": tuple(loop.outputs[r] for r in u_rows),
                   "meas": Y[:, loop.output_index(meas)], "meas_names": tuple(meas),
                   "xi": X[:, xi_rows], "mode_numbers": np.asarray(plant.mode_numbers, int)}
    return RandomResult(
        controller=controller.name, duration_s=duration_s, settle_s=float(settle_s), gain=float(gain), delay=delay,
        intensity=intensity,
        rms_arcsec={k: float(rms[r]) / ARCSEC for k, r in zip(KEYS, los_rows)},
        rms_volts=[float(rms[r]) for r in u_rows],
        predicted_arcsec={k: float(cov.rms[r]) / ARCSEC for k, r in zip(KEYS, los_rows)},
        predicted_volts=[float(cov.rms[r]) for r in u_rows],
        disturbance_rms_volts=float(np.sqrt(np.mean(d**2))), seed=seed, history=history)


@dataclass(frozen=True)
class DwellResult:
    """A dwell test: histories (``t`` s, ``los`` arc-sec (n, 6), ``u`` V (n, 8), ``los_open_loop`` the same run with
    the loop kept open) and RMS per window."""

    controller: str
    frequencies_hz: tuple
    amplitude_volts: float
    t_excite_s: float
    t_close_s: float
    t: np.ndarray = field(repr=False)
    los: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    los_open_loop: np.ndarray = field(repr=False)
    rms_open_arcsec: dict = None
    rms_closed_arcsec: dict = None
    rms_open_loop_arcsec: dict = None

    def as_dict(self):
        return _summary(self)


@_one_blas_thread
def dwell_test(plant, controller, frequencies_hz, *, amplitude_volts=1.0, t_excite_s=7.0, t_close_s=10.0,
               duration_s=20.0, delay="sample", window_s=5.0):
    """Dwell test (report §2.2.7, §3.3.5): sines on all thrusters, loop open, loop closed at ``t_close_s``.

    All eight thrusters get the same sum of sines at ``frequencies_hz`` (amplitude ``amplitude_volts`` each) from 0
    to ``t_excite_s``; the controller is switched on at ``t_close_s`` from rest (its state zero). The same run
    with the loop kept open is the reference.

    Returns
    -------
    DwellResult
        ``rms_open_arcsec``: RMS over ``window_s`` before closure; ``rms_closed_arcsec``: over ``window_s`` after
        closure; ``rms_open_loop_arcsec``: the same after-closure window with the loop left open.
    """
    freqs = tuple(_positive("frequency", f) for f in np.atleast_1d(frequencies_hz))
    amplitude_volts = _positive("amplitude_volts", amplitude_volts)
    duration_s = _record_length("duration_s", duration_s, 0.0, "")
    if not (0 <= t_excite_s <= t_close_s < duration_s):
        raise CemsimError(f"need 0 <= t_excite_s ({t_excite_s}) <= t_close_s ({t_close_s}) < duration_s "
                          f"({duration_s})")
    open_loop = digital_loop(plant, controller, outputs=LOS, gain=0.0, delay=delay)
    closed = digital_loop(plant, controller, outputs=LOS, gain=1.0, delay=delay)
    if not closed.is_stable():
        raise CemsimError(f"the closed loop of {controller.name} is unstable: no dwell test")
    dt = closed.dt
    t = np.arange(int(round(duration_s / dt))) * dt
    s = sum(np.sin(2 * np.pi * f * t) for f in freqs) * amplitude_volts * (t < t_excite_s)
    d = np.repeat(s[:, None], 8, axis=1)
    k = int(round(t_close_s / dt))
    Y1, x = open_loop.simulate(d[:k])
    x = x.copy()
    x[closed.n_plant:closed.n_plant + closed.n_controller] = 0.0  # the controller starts from rest
    x[closed.n_plant + closed.n_controller:] = 0.0  # no command pending
    Y2, _ = closed.simulate(d[k:], x)
    Yref, _ = open_loop.simulate(d)
    Y = np.vstack([Y1, Y2])
    rows = closed.output_index(LOS)
    u_rows = [i for i, o in enumerate(closed.outputs) if o.startswith("u_")]
    Y[:k, u_rows] = 0.0  # no command is applied before closure
    los = Y[:, rows] / ARCSEC
    w = int(round(window_s / dt))

    def rms(a):
        return {key: float(v) for key, v in zip(KEYS, np.sqrt(np.mean(a**2, axis=0)))}

    return DwellResult(controller=controller.name, frequencies_hz=freqs, amplitude_volts=amplitude_volts,
                       t_excite_s=float(t_excite_s), t_close_s=float(t_close_s), t=t, los=los, u=Y[:, u_rows],
                       los_open_loop=Yref[:, rows] / ARCSEC,
                       rms_open_arcsec=rms(los[max(k - w, 0):k]), rms_closed_arcsec=rms(los[k:k + w]),
                       rms_open_loop_arcsec=rms(Yref[k:k + w, rows] / ARCSEC))


@dataclass(frozen=True)
class DecayResult:
    """A free-decay test: ERA-identified modes of the free response beside the model's loop poles."""

    controller: str
    gain: float
    frequencies_hz: tuple
    order: int
    modes: list  # dicts: report_mode, model_hz, model_zeta_pct, era_hz, era_zeta_pct
    t: np.ndarray = field(repr=False)
    response: np.ndarray = field(repr=False)
    outputs: tuple = field(default=(), repr=False)  # names of the response columns

    def as_dict(self):
        return _summary(self)


def _report_mode_positions(plant, report_modes):
    """Table 2.1 mode number -> the plant's mode number, for ``report_modes`` (all must be identified)."""
    pos = {int(o["report_mode"]): int(o["mode"]) for o in plant.overrides if o.get("report_mode") is not None}
    missing = [m for m in report_modes if m not in pos]
    if missing:
        raise CemsimError(f"report modes {missing} are not identified in the plant (Table 2.1 overrides)")
    return pos


def report_mode_frequencies(plant, report_modes=(7, 8, 9)):
    """The plant's (identified) natural frequencies, Hz, of the Table 2.1 modes ``report_modes``: where the dwell
    and decay tests put their sines."""
    pos = _report_mode_positions(plant, report_modes)
    kept = [int(m) for m in plant.mode_numbers]
    return [float(plant.omega[kept.index(pos[rm])]) / (2 * np.pi) for rm in report_modes]


def _model_loop_modes(plant, controller, loop, delay, report_modes):
    """The loop's poles matched to the Table 2.1 modes ``report_modes``: list of (report mode, Hz, zeta)."""
    from cemsim.control.evaluate import loop_modal_damping

    pos = _report_mode_positions(plant, report_modes)
    kept = [int(m) for m in plant.mode_numbers]
    p = plant.with_options(delay=(delay == "pade"))
    states = p.matrices(list(controller.discrete.output_labels), list(controller.discrete.input_labels))[4]
    cl = loop_modal_damping(loop.A, plant, states, dt=loop.dt)
    return [(int(rm), float(cl.omega_closed[kept.index(pos[rm])]) / (2 * np.pi),
             float(cl.zeta_closed[kept.index(pos[rm])])) for rm in report_modes]


def _era_rows(era, model_modes):
    """One dict per (report mode, model Hz, model zeta): the model's loop pole beside the ERA pole for it."""
    rows = []
    identified = era.match([(f, z) for _, f, z in model_modes])
    for (rm, f_model, z_model), (f_era, z_era) in zip(model_modes, identified):
        rows.append({"report_mode": rm, "model_hz": f_model, "model_zeta_pct": 100 * z_model, "era_hz": f_era,
                     "era_zeta_pct": 100 * z_era})
    return rows


@_one_blas_thread
def decay_test(plant, controller, frequencies_hz, report_modes=(7, 8, 9), *, gain=1.0, amplitude_volts=1.0,
               t_excite_s=7.0, duration_s=20.0, order=300, delay="sample", decimate=7):
    """Free-decay test: sines at ``frequencies_hz`` on all thrusters for ``t_excite_s`` with the loop at ``gain``
    (0: open loop), then the free decay of the accelerometers and LOS outputs for ``duration_s``, identified by ERA
    (the free response y[k] = C A^k x0 is a one-input pulse response) and compared with the loop's poles.

    Parameters
    ----------
    order : int
        The most states ERA may keep. The decay is noise-free, so the default asks for more than the response holds
        and ERA keeps the Hankel matrix's numerical rank (185-192 states on the shipped controllers): the exact
        realization. Measured on all five: the first three loop poles within 0.005 points of damping, HAC/PAS's two
        48-50 %-damped poles near 1 Hz included. Below the rank HAC/PAS's mode 8 is missed: -0.05 points at 189
        states, +0.6 at 180, +10 at 150, none at 120.
    decimate : int
        The decay record is decimated by this factor (350 Hz -> 50 Hz) before ERA, by keeping every
        ``decimate``-th sample (the modes identified lie far below the new Nyquist frequency; the record is
        noise-free).

    Returns
    -------
    DecayResult
    """
    from cemsim.timedomain.era import era_modes

    freqs = tuple(_positive("frequency", f) for f in np.atleast_1d(frequencies_hz))
    duration_s, t_excite_s = _record_length("duration_s", duration_s, 0.0, ""), _positive("t_excite_s", t_excite_s)
    if int(decimate) < 1:
        raise CemsimError(f"decimate must be a positive integer, got {decimate!r}")
    meas = list(controller.discrete.input_labels)
    loop = digital_loop(plant, controller, outputs=LOS, gain=gain, delay=delay)
    if not loop.is_stable():
        raise CemsimError(f"the loop of {controller.name} at gain {gain} is unstable: no decay test")
    dt = loop.dt
    n_exc, n = int(round(t_excite_s / dt)), int(round(duration_s / dt))
    t = np.arange(n_exc) * dt
    exc = sum(np.sin(2 * np.pi * f * t) for f in freqs) * amplitude_volts
    _, x = loop.simulate(np.repeat(exc[:, None], 8, axis=1))
    Y, _ = loop.simulate(np.zeros((n, 8)), x)
    rows = loop.output_index(meas + list(LOS))
    y = Y[:, rows]
    y = y / np.maximum(np.sqrt(np.mean(y**2, axis=0)), 1e-300)  # each output to unit RMS (m/s^2 and rad alike)
    step = int(decimate)
    yd = y[::step][:, :, None]
    blocks = max(int(np.ceil(2 * order / yd.shape[1])), 10)
    era = era_modes(np.concatenate([np.zeros_like(yd[:1]), yd]), dt * step, int(order), blocks,
                    min(yd.shape[0] - blocks - 2, 4 * blocks * yd.shape[1]))
    out = _era_rows(era, _model_loop_modes(plant, controller, loop, delay, report_modes))
    return DecayResult(controller=controller.name, gain=float(gain), frequencies_hz=freqs, order=era.order,
                       modes=out, t=np.arange(n) * dt, response=Y[:, rows], outputs=tuple(meas + list(LOS)))


@dataclass(frozen=True)
class FrfResult:
    """Closed-loop FRF + ERA identification: identified vs model closed-loop modes."""

    controller: str
    duration_s: float
    order: int
    modes: list  # dicts: report_mode, model_hz, model_zeta_pct, era_hz, era_zeta_pct
    f_hz: np.ndarray = field(repr=False)
    frf: np.ndarray = field(repr=False)
    nperseg: int = 0  # Welch segment of the H1 estimate (samples)

    def as_dict(self):
        return _summary(self)


#: Welch segments of the H1 estimate per input at least (an 8-input estimate inverts an 8 x 8 cross-spectral matrix
#: averaged over the segments: fewer than 8 leave it singular, a few more keep it well conditioned).
MIN_AVERAGES_PER_INPUT = 2
#: Welch segment lengths :func:`frf_test` chooses from (samples), longest first.
SEGMENT_CHOICES = (16384, 8192, 4096, 2048, 1024)


def welch_averages(n, nperseg):
    """Number of Welch segments of ``nperseg`` samples, 50 % overlap, in ``n`` samples."""
    return 0 if n < nperseg else (n - nperseg) // (nperseg // 2) + 1


@_one_blas_thread
def frf_test(plant, controller, intensity, report_modes=(7, 8, 9), *, duration_s=600.0, nperseg=None,
             order=120, hankel_blocks=40, gain=1.0, delay="sample", band_hz=(0.2, 20.0), era_band_hz=12.5, seed=None):
    """Closed-loop random test -> H1 FRF (thruster disturbances -> accelerometers) -> ERA (report §3.3.5).

    Parameters
    ----------
    report_modes : sequence of int
        Table 2.1 mode numbers whose closed-loop damping is identified.
    duration_s : float
        Record length (s).
    nperseg : int, optional
        Welch segment (samples, even): frequency resolution fs/nperseg. The H1 estimate is biased (leakage) at
        lightly damped loop modes that ring longer than a segment; 16384 samples (47 s at 350 Hz, 24 averages in
        600 s) keeps it small. Default: the longest of :data:`SEGMENT_CHOICES` that gives at least
        :data:`MIN_AVERAGES_PER_INPUT` segments per input (16384 for 600 s, 4096 for 120 s); an H1 estimate of
        m inputs from fewer than m segments has a singular cross-spectral matrix.
    order, hankel_blocks : int
        ERA model order and block rows (= columns) of its Hankel matrix. Defaults measured on H2/LQG A1.4, 600 s,
        seeds 1-4 (model 14.82 / 5.16 / 10.41 %): modes 7 / 8 / 9 identified at 14.87-14.98 / 5.16-5.57 /
        10.21-10.63 %; with 4096-sample segments, order 80 and 30 blocks 14.95-15.84 / 6.46-6.54 / 12.0-13.0 %.
    band_hz : (float, float)
        Disturbance band (broader than the 1-10 Hz performance disturbance, to excite every loop mode).
    era_band_hz : float
        The FRF from 0 to this frequency is identified, as a discrete model sampled at twice it.

    Returns
    -------
    FrfResult
        Per mode: the model's closed-loop pole (matched to the structural mode by eigenvectors) and the ERA pole
        paired with it (:meth:`~cemsim.timedomain.era.EraModes.match`).
    """
    from cemsim.timedomain.era import era_modes, frf_markov, h1_frf

    dt = controller.discrete.dt
    m = controller.discrete.noutputs  # the thruster disturbances are the FRF's inputs
    need = MIN_AVERAGES_PER_INPUT * m
    if nperseg is None:
        shortest = SEGMENT_CHOICES[-1]
        duration_s = _record_length("duration_s", duration_s,
                                    math.ceil((shortest + (need - 1) * shortest // 2) * dt * 10) / 10,
                                    f"an H1 estimate of {m} inputs from {need} Welch segments of {shortest} samples")
        n = int(round(duration_s / dt))
        nperseg = next(s for s in SEGMENT_CHOICES if welch_averages(n, s) >= need)
    if not (isinstance(nperseg, (int, np.integer)) and nperseg >= 16 and nperseg % 2 == 0):
        raise CemsimError(f"nperseg must be an even number of samples >= 16, got {nperseg!r}")
    duration_s = _record_length("duration_s", duration_s,
                                math.ceil((nperseg + (need - 1) * (nperseg // 2)) * dt * 10) / 10,
                                f"an H1 estimate of {m} inputs from {need} {nperseg}-sample "
                                f"({nperseg * dt:.3g}-s) Welch segments")
    meas = list(controller.discrete.input_labels)
    loop = digital_loop(plant, controller, outputs=(), gain=gain, delay=delay)
    if not loop.is_stable():
        raise CemsimError(f"the closed loop of {controller.name} is unstable: no FRF test")
    n = int(round(duration_s / dt))
    d, _ = _disturbance(n, dt, intensity, band_hz, 4, seed)
    Y, _ = loop.simulate(d)
    y = Y[:, loop.output_index(meas)]
    f, H = h1_frf(d, y, 1.0 / dt, nperseg)
    # ERA on the band 0 ... f_max as a discrete model sampled at 2 f_max (the report: 15 or 20 Hz, §2.2.7)
    df = f[1] - f[0]
    k_max = int(round(era_band_hz / df))
    era = era_modes(frf_markov(H[:k_max + 1]), 1.0 / (2 * k_max * df), int(order), int(hankel_blocks),
                    int(hankel_blocks))
    rows = _era_rows(era, _model_loop_modes(plant, controller, loop, delay, report_modes))
    return FrfResult(controller=controller.name, duration_s=duration_s, order=era.order, modes=rows, f_hz=f, frf=H,
                     nperseg=int(nperseg))


@dataclass(frozen=True)
class CpotResult:
    """CPOT scan: growth of the random response per gain; the first gain that diverges; the eigenvalue limit."""

    controller: str
    gains: list
    growth: list  # RMS of the last quarter / RMS of the second quarter of the record
    unstable_gain: float
    eigenvalue_limit: float

    def as_dict(self):
        return _summary(self)


@_one_blas_thread
def cpot_test(plant, controller, intensity, gains=None, *, duration_s=40.0, delay="sample", growth_limit=3.0,
              seed=None):
    """Raise the loop gain (CPOT) step by step with the random disturbance on; the first gain whose response grows
    by more than ``growth_limit`` over the record is the time-domain instability (report §3.5: 1.7-1.9).

    The eigenvalue limit (spectral radius of the same discrete loop reaching 1, by bisection) is returned beside.
    ``gains`` default: 1.0 in steps of 0.1 to the first step at least 0.5 beyond the eigenvalue limit (at least
    3.0, at most :data:`CPOT_MAX_GAIN`; 3.0 when the eigenvalues show no limit up to it). ``unstable_gain`` is inf
    when no scanned gain diverged, ``eigenvalue_limit`` inf when none was found. A loop unstable at gain 1 is
    refused.
    """
    from cemsim.control.evaluate import gain_limit

    # the growth is the last quarter's RMS over the second quarter's: at 20 s a quarter holds almost two periods
    # of the slowest mode a gain destabilizes (the roll mode, 0.355 Hz, of the report's limit cycles, §3.3.4)
    duration_s = _record_length("duration_s", duration_s, 20.0, "a CPOT growth measurement")
    if gains is not None:
        gains = [float(g) for g in gains]
        if not gains or any(not (math.isfinite(g) and g > 0) for g in gains):
            raise CemsimError(f"CPOT gains must be positive numbers, got {gains}")

    def stable(k):
        return digital_loop(plant, controller, outputs=(), gain=k, delay=delay).is_stable()

    limit = gain_limit(stable, k_max=CPOT_MAX_GAIN if gains is None else max(gains) + 1.0, step=0.05, tol=1e-3)
    if limit <= 1.0:  # gain_limit's answer for a loop unstable at gain 1 (it checks that first)
        raise CemsimError(f"the loop of {controller.name} is unstable at its nominal gain 1: no CPOT scan")
    if gains is None:  # 1.0, 1.1, ... to the first step 0.5 or more beyond the eigenvalue limit (a loop just past
        # it grows slowly); to 3.0 when the eigenvalues show no limit up to CPOT_MAX_GAIN
        top = min(CPOT_MAX_GAIN, max(3.0, math.ceil(10 * (limit + 0.5) - 1e-9) / 10)) if math.isfinite(limit) else 3.0
        gains = list(np.round(np.arange(1.0, top + 0.05, 0.1), 6))
    growth, unstable = [], math.inf
    d = None
    for g in gains:
        loop = digital_loop(plant, controller, outputs=LOS, gain=g, delay=delay)
        if d is None:
            d, _ = _disturbance(int(round(duration_s / loop.dt)), loop.dt, intensity, (1.0, 10.0), 4, seed)
        Y, _ = loop.simulate(d)
        q = Y.shape[0] // 4
        r = float(np.sqrt(np.mean(Y[-q:] ** 2)) / max(np.sqrt(np.mean(Y[q:2 * q] ** 2)), 1e-300))
        growth.append(r if math.isfinite(r) else math.inf)
        if growth[-1] > growth_limit:
            unstable = g
            break
    return CpotResult(controller=controller.name, gains=gains[:len(growth)], growth=growth, unstable_gain=unstable,
                      eigenvalue_limit=float(limit))
