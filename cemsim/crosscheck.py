"""Cross-check of the reduced modal model against the full structural model, in the frequency domain.

The full model's response to harmonic thruster forces is the direct solution of

    (K (1 + i eta0) + i K_I - omega^2 M) x = B f

with a sparse LU factorization at each frequency; the dampers have their stiffness k_d(f) in K and
their loss stiffness sum_d eta_d(f) k_d(f) n n^T in K_I, interpolated between the band reference
frequencies of the measured band table (Table 4.12). The
reduced model is the modal sum over the modes below 30 Hz,

    x = sum_k phi_k phi_k^T B f / (omega_k^2 (1 + i eta_k) - omega^2),

with eta_k = eta0 + 2 zeta_k (undamped: eta_k = eta0). For the damped structure the modes are its
complex modes psi_k (psi^T M psi = 1) with lambda_k = omega_k^2 (1 + i eta_k), the self-consistent
solutions of :mod:`cemsim.damping.complex_modes`; ``complex_modes=False`` gives the report's form
instead, real modes with the MSE damping of eq. 4.19. Damping is represented consistently in both
models: the same uniform structural loss factor eta0 on K, and the dampers' complex stiffness
interpolated in frequency.

The peaks are compared as peaks: the peak of the largest singular value of each group of outputs
(accelerometers, LOS) over a fine grid around each mode's frequency, in both models, where that mode
makes the peak. Outputs are the accelerations at the eight accelerometers along their axes (without the
gravity term of eq. 2.5, a plant-level output term) and the OSS LOS rotations of the three gimbal
payloads; inputs the eight thruster forces along their axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

__all__ = ["CrosscheckResult", "DampedFullCheck", "damped_full_crosscheck", "frequency_crosscheck", "station_matrices"]

_TWO_PI = 2.0 * np.pi
LOS_PAYLOADS = (("oss1", "gimbal_1"), ("oss2", "gimbal_2"), ("oss4", "gimbal_3"))


def station_matrices(structure):
    """Input matrix B (ndof x thrusters, unit forces) and output matrix C (outputs x ndof) with names.

    Outputs: ``accel_j`` (displacement along the accelerometer axis; multiply by -omega^2 for the
    acceleration) and ``ossN_x``, ``ossN_y`` (payload rotations about x and y, rad).
    """
    d = structure.definition
    ndof = structure.ndof
    B = np.zeros((ndof, len(d.thrusters)))
    for j, t in enumerate(sorted(d.thrusters, key=lambda s: s.index)):
        for n, w in t.points:  # a centroid station shares its force equally
            B[structure.node_dofs(n), j] += w * t.direction
    rows, names, is_accel = [], [], []
    for a in sorted(d.accelerometers, key=lambda s: s.index):
        c = np.zeros(ndof)
        for n, w in a.points:  # a centroid station senses the average motion
            c[structure.node_dofs(n)] += w * a.direction
        rows.append(c)
        names.append(f"accel_{a.index}")
        is_accel.append(True)
    payloads = {p.name for p in d.payloads}
    for label, payload in LOS_PAYLOADS:
        if payload not in payloads:
            continue
        dofs = structure.payload_dofs(payload)
        for axis, k in (("x", 3), ("y", 4)):
            c = np.zeros(ndof)
            c[dofs[k]] = 1.0
            rows.append(c)
            names.append(f"{label}_{axis}")
            is_accel.append(False)
    inputs = [f"thruster_{t.index}" for t in sorted(d.thrusters, key=lambda s: s.index)]
    return B, np.array(rows), tuple(names), tuple(inputs), np.array(is_accel)


@dataclass(frozen=True)
class CrosscheckResult:
    """Direct and modal frequency responses and their comparison."""

    f_hz: np.ndarray
    direct: np.ndarray  # (n_f, n_out, n_in), SI: m/s^2 per N and rad per N
    modal: np.ndarray
    outputs: tuple
    inputs: tuple
    peaks: tuple  # dicts: mode, freq_hz, outputs, peak_direct, peak_modal, error_pct (sigma_max peaks)
    convergence: tuple  # dicts: n_modes, relative residual over f <= fmax_check
    damped: str | None

    @property
    def max_peak_error_pct(self):
        return max((p["error_pct"] for p in self.peaks), default=0.0)

    def as_dict(self):
        return {"damped": self.damped, "outputs": list(self.outputs), "inputs": list(self.inputs),
                "peaks": list(self.peaks), "convergence": list(self.convergence),
                "max_peak_error_pct": self.max_peak_error_pct}


def _modal_response(phi_b, phi_c, omega2, eta, w, accel):
    # (n_f, n_modes) denominators, then the small (n_out x n_in) sums
    den = omega2[None, :] * (1.0 + 1j * eta[None, :]) - w[:, None] ** 2
    H = np.einsum("ok,fk,ki->foi", phi_c, 1.0 / den, phi_b)
    H[:, accel, :] *= -(w ** 2)[:, None, None]
    return H


def frequency_crosscheck(structure, f_hz=None, layout=None, eta0=0.002, fmax_modes=30.0, fmax_check=10.0,
                         mse=None, modes=None, complex_modes=True, progress=False):
    """Compare the modal-sum responses (modes below ``fmax_modes``) with the direct sparse solution.

    Parameters
    ----------
    structure : StructuralModel
    f_hz : array_like, optional
        Frequencies (Hz) for the residual; default a grid 0.05-``fmax_check`` Hz. The peaks are checked
        at every mode's own natural frequency below ``fmax_check``.
    layout : str or DamperLayout, optional
        Damper layout for the damped comparison (measured band properties, Table 4.12).
    eta0 : float
        Uniform structural loss factor on K in both models (0.002 = 0.1 % damping).
    mse : MseResult, optional
        A precomputed banded MSE result (``layout`` must then be given too).
    complex_modes : bool
        Damped model: the reduced model uses the complex modes of the damped structure (default);
        False uses the report's form, real modes with the MSE modal damping of eq. 4.19.
    progress : bool
        A bar of the direct sparse solves (their number as total) on stderr.
    """
    from cemsim.modal import solve_modes
    from cemsim.structure.assembly import axial_stiffness_matrix

    B, C, outputs, inputs, accel = station_matrices(structure)
    K, M = structure.K.tocsc(), structure.M.tocsc()
    label = None
    if layout is not None:
        from cemsim.damping.data import load_bands, load_layout
        from cemsim.damping.mse import BandProperties, banded_mse

        bands = load_bands()
        lay = load_layout(layout) if isinstance(layout, str) else layout
        props = BandProperties(bands, "measured")
        from cemsim.progress import Steps

        prepare = Steps(f"crosscheck {lay.name} modes", ["banded MSE", "complex modes"], progress)
        if mse is None:
            mse = banded_mse(structure, lay, bands, props, fmax=fmax_modes)
        prepare.advance()
        label = lay.name
        idx = mse.damper_index
        base = structure.layout.member_stiffness[idx]
        K_nominal_dampers = axial_stiffness_matrix(structure.layout, structure.xyz, idx, base)

        def system(f):
            kd, eta = np.array([props.at_frequency(t, f) for t in mse.damper_types]).T
            K_band = K - K_nominal_dampers + axial_stiffness_matrix(structure.layout, structure.xyz, idx, kd)
            K_imag = axial_stiffness_matrix(structure.layout, structure.xyz, idx, eta * kd)
            return K_band * (1 + 1j * eta0) + 1j * K_imag

        from cemsim.damping.complex_modes import exact_damping

        # the modal model's damping and frequencies: the dampers' complex stiffness at each mode's own
        # frequency (the exact check), so that both models represent the dampers the same way; the MSE
        # values (eq. 4.19) are the first-order approximation of these
        exact = exact_damping(structure, mse, props)
        prepare.advance()
        prepare.close()
        real_phi = np.column_stack([mse.mode_shape(r) for r in mse.rows])
        if complex_modes:
            # complex modes psi (psi^T M psi = 1) and lambda: sum psi psi^T / (lambda (1 + i eta0) - w^2) is the
            # exact response of the damped structure where its complex stiffness is frequency independent
            use = exact.resolved
            phi = np.where(use[None, :], exact.vectors, real_phi)
            mse_lam = (_TWO_PI * mse.freq_hz) ** 2 * (1 + 2j * mse.added_damping_pct / 100)
            lam = np.where(use, exact.eigenvalues, mse_lam)
            omega2 = lam.real
            eta_modes = eta0 + lam.imag / lam.real
        else:  # the report's plant: real modes with MSE modal damping (eq. 4.19)
            phi = real_phi
            omega2 = (_TWO_PI * mse.freq_hz) ** 2
            eta_modes = eta0 + 2.0 * mse.added_damping_pct / 100.0
    else:
        def system(f):
            return K * (1 + 1j * eta0)

        modes = modes if modes is not None else solve_modes(structure, fmax=fmax_modes)
        phi, omega2 = modes.phi, modes.omega2
        eta_modes = np.full(len(omega2), eta0)
    keep = omega2 > (_TWO_PI * 1e-3) ** 2
    phi, omega2, eta_modes = phi[:, keep], omega2[keep], eta_modes[keep]
    phi_b = phi.T @ B  # unconjugated: psi^T B also for complex modes
    phi_c = C @ phi

    f_hz = np.geomspace(0.05, fmax_check, 120) if f_hz is None else np.asarray(f_hz, float)
    f_modes = np.sqrt(omega2) / _TWO_PI
    checked = np.flatnonzero((f_modes > 0.5) & (f_modes <= fmax_check))
    from cemsim.progress import progress_bar

    bar = progress_bar(len(f_hz) + 41 * len(checked), f"crosscheck {label or 'undamped'}", "solve", progress)

    def direct(freqs):
        out = np.empty((len(freqs), C.shape[0], B.shape[1]), complex)
        for n, f in enumerate(freqs):
            w = _TWO_PI * f
            X = spla.splu((system(f) - w * w * M).tocsc()).solve(B.astype(complex))
            Y = C @ X
            Y[accel] *= -w * w
            out[n] = Y
            bar.update(1)
        return out

    w = _TWO_PI * f_hz
    H_direct = direct(f_hz)
    H_modal = _modal_response(phi_b, phi_c, omega2, eta_modes, w, accel)
    # peaks: around each elastic mode's frequency below fmax_check, the peak of the largest singular value
    # of the thruster -> accelerometer and of the thruster -> LOS response (the report's sigma plots),
    # where this mode makes that peak (its own term is at least half of the peak)
    peaks = []
    groups = (("accelerometers", accel), ("LOS", ~accel))
    for k in checked:
        half = max(eta_modes[k], 0.002)
        grid = f_modes[k] * np.linspace(1 - 2 * half, 1 + 2 * half, 41)
        Hd = direct(grid)
        Hm = _modal_response(phi_b, phi_c, omega2, eta_modes, _TWO_PI * grid, accel)
        for name, rows in groups:
            if not rows.any():
                continue
            own = np.linalg.norm(np.outer(phi_c[rows, k], phi_b[k, :]), 2) / (omega2[k] * eta_modes[k])
            own *= omega2[k] if name == "accelerometers" else 1.0
            sd = np.linalg.norm(Hd[:, rows, :], ord=2, axis=(1, 2)).max()
            sm = np.linalg.norm(Hm[:, rows, :], ord=2, axis=(1, 2)).max()
            if own < 0.5 * sd:
                continue
            peaks.append({"mode": int(np.flatnonzero(keep)[k] + 1), "freq_hz": float(f_modes[k]), "outputs": name,
                          "peak_direct": float(sd), "peak_modal": float(sm),
                          "error_pct": float(100 * abs(sm / sd - 1.0))})
    bar.close()
    # convergence of the residual with the number of modes kept
    convergence = []
    norm = np.linalg.norm(H_direct)
    n_total = phi.shape[1]
    for n_keep in sorted({n for n in (6, 10, 15, 20, 30, 40, 50, n_total) if n <= n_total}):
        Hn = _modal_response(phi_b[:n_keep], phi_c[:, :n_keep], omega2[:n_keep], eta_modes[:n_keep], w, accel)
        convergence.append({"n_modes": int(n_keep), "max_freq_hz": float(np.sqrt(omega2[n_keep - 1]) / _TWO_PI),
                            "relative_residual": float(np.linalg.norm(Hn - H_direct) / norm)})
    return CrosscheckResult(f_hz, H_direct, H_modal, outputs, inputs, tuple(peaks), tuple(convergence), label)



@dataclass(frozen=True)
class DampedFullCheck:
    """Peaks of the damped full exudyn model's FRF against the direct complex-stiffness solves.

    ``peaks`` holds one dict per (mode, output group): ``mode`` (1-based ADF plant mode), ``freq_hz`` (its pole),
    ``outputs`` ("accelerometers" or "LOS"), ``peak_full`` (exudyn's linearized damped model with the ADF struts),
    ``peak_prony`` (direct solve with the struts' Prony law), ``peak_bands`` (direct solve with the band data, the
    properties of :func:`frequency_crosscheck`), ``peak_freq_hz`` of each, and the errors (%) of the full model's
    peak against each direct solve. SI: m/s^2 per N (accelerometers), rad per N (LOS).
    """

    peaks: tuple
    dampers: str

    @property
    def max_error_vs_bands_pct(self):
        return max((p["error_vs_bands_pct"] for p in self.peaks), default=0.0)

    @property
    def max_error_vs_prony_pct(self):
        return max((p["error_vs_prony_pct"] for p in self.peaks), default=0.0)

    def as_dict(self):
        return {"dampers": self.dampers, "peaks": list(self.peaks),
                "max_error_vs_bands_pct": self.max_error_vs_bands_pct,
                "max_error_vs_prony_pct": self.max_error_vs_prony_pct}


def _peak(f_grid, sigma):
    """Peak value and frequency of a sampled curve, by a parabola through the largest sample and its neighbours."""
    i = int(np.argmax(sigma))
    if 0 < i < sigma.size - 1:
        y0, y1, y2 = np.log(sigma[i - 1:i + 2])
        den = y0 - 2 * y1 + y2
        if den < 0:
            x = 0.5 * (y0 - y2) / den
            step = f_grid[i + 1] - f_grid[i]
            return float(np.exp(y1 - 0.25 * (y0 - y2) * x)), float(f_grid[i] + x * step)
    return float(sigma[i]), float(f_grid[i])


def damped_full_crosscheck(structure, dampers, modes=None, full_model=None, stiffness_damping=2e-4, plant=None,
                           n_grid=17, properties="measured"):
    """The damped full model's FRF peaks against :func:`frequency_crosscheck`'s direct complex-stiffness solve.

    Three responses of thruster forces (N) to the accelerometers (accelerations along their axes, m/s^2) and the
    OSS LOS rotations (rad), the same physics in each:

    * the full exudyn model with the struts as Prony/ADF elements
      (:class:`~cemsim.structure.exudyn_dynamics.FullModel` with ``dampers``), by exudyn's own linearization
      ``(K + i omega D - omega^2 M) [u, z] = [B f, 0]`` (internal arm coordinates included);
    * the direct sparse solve ``(K_0 + sum_d K*_d(omega) b_d b_d^T + i omega D_0 - omega^2 M) u = B f`` with the
      struts' Prony law (cemsim's own assembly: a second route to the same model);
    * the same solve with the band-data properties (``properties``, PCHIP between the reference frequencies:
      the direct solve of :func:`frequency_crosscheck`); its difference is the Prony fit's residual.

    ``K_0`` and ``D_0 = beta K_e`` leave the struts' nominal elastic stiffness out, as the full model does.

    Parameters
    ----------
    structure : StructuralModel
    dampers : cemsim.damping.adf.PronyDampers
    modes : sequence of int, optional
        1-based modes of the ADF plant to check (default those from 1 to 10 Hz damped above 0.3 %).
    full_model : FullModel, optional
        Prebuilt with the same ``dampers`` and ``stiffness_damping``.
    stiffness_damping : float
        beta (s) of the other members' dashpots.
    plant : ModalPlant, optional
        The ADF plant whose poles seed the peak search (default :func:`cemsim.fullsim.adf_modal_plant`).
    n_grid : int
        Frequencies per peak (over +-zeta around the pole), refined by a parabola in log magnitude; ``interior``
        says whether the peak lies inside that window (else it is the window's edge, a neighbour's flank).

    Returns
    -------
    DampedFullCheck
    """
    import scipy.sparse as sp

    from cemsim.damping.data import load_bands
    from cemsim.damping.mse import BandProperties
    from cemsim.structure.assembly import axial_stiffness_matrix
    from cemsim.structure.exudyn_dynamics import FullModel

    if full_model is None:
        full_model = FullModel(structure, stiffness_damping, dampers=dampers)
    if plant is None:
        from cemsim.fullsim import adf_modal_plant

        plant = adf_modal_plant(structure, dampers, stiffness_damping=stiffness_damping)
    B, C, outputs, _, accel = station_matrices(structure)
    ndof = structure.ndof
    M_x, K_x, D_x = (sp.csc_matrix(np.where(np.abs(a) > 0, a, 0.0)) for a in full_model.linearized_system())
    n_all = M_x.shape[0]
    B_x = np.zeros((n_all, B.shape[1]))
    B_x[:ndof] = B
    idx = np.asarray(dampers.members, int)
    layout = structure.layout
    nominal = axial_stiffness_matrix(layout, structure.xyz, idx, layout.member_stiffness[idx])
    K0 = (structure.K - nominal).tocsc()
    D0 = (stiffness_damping * (structure.K_e - nominal)).tocsc()
    M = structure.M.tocsc()
    series = dampers.series_of_member()
    bands = BandProperties(load_bands(), properties)

    def solve(Z, rhs, w):
        X = spla.splu(Z.tocsc()).solve(rhs.astype(complex))[:ndof]
        Y = C @ X
        Y[accel] *= -w * w
        return Y

    def full(f):
        w = _TWO_PI * f
        return solve(K_x + 1j * w * D_x - w * w * M_x, B_x, w)

    def direct(f, law):
        w = _TWO_PI * f
        if law == "prony":
            k = np.array([complex(s.complex_stiffness(f)) for s in series])
        else:
            k = np.array([(lambda kk, e: kk * (1 + 1j * e))(*bands.at_frequency(t, f)) for t in dampers.types])
        Kd = axial_stiffness_matrix(layout, structure.xyz, idx, k, dtype=complex)
        return solve(K0 + Kd + 1j * w * D0 - w * w * M, B, w)

    if modes is None:
        modes = [k + 1 for k in range(plant.n_modes) if 1.0 <= plant.freq_hz[k] <= 10.0 and plant.zeta[k] > 0.003]
    groups = (("accelerometers", accel), ("LOS", ~accel))
    peaks = []
    for mode in modes:
        f0, z0 = float(plant.freq_hz[mode - 1]), float(plant.zeta[mode - 1])
        grid = f0 * np.linspace(1 - z0, 1 + z0, int(n_grid))
        responses = {"full": [full(f) for f in grid], "prony": [direct(f, "prony") for f in grid],
                     "bands": [direct(f, "bands") for f in grid]}
        for name, rows in groups:
            values = {}
            for route, H in responses.items():
                sigma = np.array([np.linalg.norm(h[rows], 2) for h in H])
                values[route] = _peak(grid, sigma)
            peaks.append({"mode": int(mode), "freq_hz": f0, "damping_pct": 100 * z0, "outputs": name,
                          **{f"peak_{r}": v[0] for r, v in values.items()},
                          **{f"peak_freq_{r}_hz": v[1] for r, v in values.items()},
                          "interior": bool(grid[0] < values["full"][1] < grid[-1]),
                          "error_vs_prony_pct": 100 * abs(values["full"][0] / values["prony"][0] - 1),
                          "error_vs_bands_pct": 100 * abs(values["full"][0] / values["bands"][0] - 1)})
    del outputs
    return DampedFullCheck(tuple(peaks), dampers.description)
