"""Tests of cemsim.analysis: margins (eq. 3.4, Osborne scaling, roll-off eqs. 3.7/3.25/3.26, loop at a time),
modal frequency stability (pfreq), closed-loop modal damping, H2/Hinf norms and covariance RMS.

Closed-form references first; then properties; then two routes that must agree (covariance vs simulation,
state-space vs frequency-data margins, continuous vs discrete Lyapunov).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

control = pytest.importorskip("control")

from cemsim.analysis import (  # noqa: E402
    AnalysisError,
    UnstableSystemError,
    band_limited_noise_filter,
    closed_loop_modal_damping,
    closed_loop_response,
    covariance_rms,
    discrete_noise_covariance,
    guaranteed_gain_phase_margins,
    h2_norm,
    hinf_norm,
    loop_at_a_time_margins,
    modal_frequency_stability,
    multivariable_margins,
    osborne_scaling,
    plant_margins,
    response_gains,
    rolloff_gain_margin,
    rolloff_margins,
    white_noise,
)

TWO_PI = 2.0 * np.pi


def modal_plant(omega, zeta, B_modal, C_disp=None, C_vel=None, dt=None):
    """Modal state space: states [xi_1, xi_dot_1, xi_2, ...], xi_ddot + 2 zeta w xi_dot + w^2 xi = b^T u."""
    omega, zeta = np.asarray(omega, float), np.asarray(zeta, float)
    n = omega.size
    B_modal = np.atleast_2d(np.asarray(B_modal, float))  # (n_modes, n_u)
    A = np.zeros((2 * n, 2 * n))
    B = np.zeros((2 * n, B_modal.shape[1]))
    rows = []
    for k in range(n):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -omega[k] ** 2
        A[2 * k + 1, 2 * k + 1] = -2.0 * zeta[k] * omega[k]
        B[2 * k + 1] = B_modal[k]
    C = np.zeros((0, 2 * n))
    if C_disp is not None:
        Cd = np.atleast_2d(np.asarray(C_disp, float))  # (n_y, n_modes)
        rows.append(np.kron(Cd, [1.0, 0.0]))
    if C_vel is not None:
        Cv = np.atleast_2d(np.asarray(C_vel, float))
        rows.append(np.kron(Cv, [0.0, 1.0]))
    C = np.vstack(rows)
    sys = control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])))
    return control.c2d(sys, dt, "zoh") if dt is not None else sys


# --------------------------------------------------------------------------------------------------------
# Eq. 3.4
# --------------------------------------------------------------------------------------------------------
def test_eq_3_4_requirement_numbers():
    # the report, after eq. 3.5: sigma_min = 0.5 gives [-3.52, +6.02] dB and +-28.96 deg
    m = guaranteed_gain_phase_margins(0.5)
    assert m.gain_margin_db[0] == pytest.approx(20 * np.log10(2 / 3), rel=1e-12)
    assert m.gain_margin_db[1] == pytest.approx(20 * np.log10(2.0), rel=1e-12)
    assert m.phase_margin_deg == pytest.approx(2 * np.degrees(np.arcsin(0.25)), rel=1e-12)
    assert round(m.gain_margin_db[0], 2) == -3.52
    assert round(m.gain_margin_db[1], 2) == 6.02
    assert round(m.phase_margin_deg, 2) == 28.96


def test_eq_3_4_interval_ends_lie_on_the_bound():
    a = 0.37
    m = guaranteed_gain_phase_margins(a)

    def lhs(k, theta):  # left side of eq. 3.4 for one loop
        return np.sqrt((1 - 1 / k) ** 2 + (2 / k) * (1 - np.cos(theta)))

    for k in m.gain_margin:
        assert lhs(k, 0.0) == pytest.approx(a, rel=1e-12)
    assert lhs(1.0, np.radians(m.phase_margin_deg)) == pytest.approx(a, rel=1e-12)
    big = guaranteed_gain_phase_margins(1.2)
    assert big.gain_margin[1] == np.inf and big.gain_margin_db[1] == np.inf
    assert guaranteed_gain_phase_margins(2.5).phase_margin_deg == pytest.approx(180.0)


def test_eq_3_4_reproduces_the_reports_a1_4_margins():
    # §3.3.4: H2/LQG A1.4 at the control inputs, [-3.83, +7.03] dB and +-32.22 deg: one sigma_min explains all
    a_from_lower = 10 ** (3.83 / 20) - 1
    m = guaranteed_gain_phase_margins(a_from_lower)
    assert m.gain_margin_db[1] == pytest.approx(7.03, abs=0.02)
    assert m.phase_margin_deg == pytest.approx(32.22, abs=0.05)


# --------------------------------------------------------------------------------------------------------
# sigma_min(I + L) and Osborne scaling
# --------------------------------------------------------------------------------------------------------
def test_sigma_min_of_a_known_2x2_loop():
    # L(s) = l(s) [[1, 1], [0, 1]], l = k/(s + 1): I + L = [[x, y], [0, x]], x = 1 + l, y = l
    k = 3.0
    s = control.tf("s")
    l = k / (s + 1)
    L = control.ss(control.tf([[[k], [k]], [[0], [k]]], [[[1, 1], [1, 1]], [[1], [1, 1]]]))
    omega = np.logspace(-2, 2, 50)
    r = multivariable_margins(L, omega)
    x = 1 + np.array([complex(l(1j * w)) for w in omega])
    y = x - 1
    ax, ay = np.abs(x) ** 2, np.abs(y) ** 2
    expected = np.sqrt((2 * ax + ay - np.sqrt(ay**2 + 4 * ax * ay)) / 2)
    np.testing.assert_allclose(r.sigma_min_unscaled, expected, rtol=1e-10)
    # (I + L)^-1 is upper triangular: for diagonal perturbations mu = max |1/x|, so the best bound is |x|
    assert np.all(r.sigma_min_scaled >= r.sigma_min_unscaled)
    np.testing.assert_allclose(r.sigma_min_scaled, np.abs(x), rtol=1e-6)
    assert r.omega_at_minimum == pytest.approx(omega[np.argmin(r.sigma_min_scaled)])


def test_osborne_balances_rows_and_columns():
    rng = np.random.default_rng(1)
    M = (rng.standard_normal((20, 5, 5)) + 1j * rng.standard_normal((20, 5, 5))) * np.logspace(-3, 3, 5)[None, :, None]
    d = osborne_scaling(M)
    S = np.abs(d[..., :, None] * M / d[..., None, :]) ** 2
    idx = np.arange(5)
    S[:, idx, idx] = 0.0
    np.testing.assert_allclose(S.sum(axis=2), S.sum(axis=1), rtol=1e-6)
    # Frobenius norm never increases
    off_diagonal = np.abs(M) ** 2
    off_diagonal[:, idx, idx] = 0.0
    assert np.all(S.sum(axis=(1, 2)) <= off_diagonal.sum(axis=(1, 2)) * (1 + 1e-12))


def test_osborne_scaling_never_lowers_sigma_min_and_respects_the_mu_bound():
    rng = np.random.default_rng(2)
    n_freq, n = 200, 4
    L = rng.standard_normal((n_freq, n, n)) + 1j * rng.standard_normal((n_freq, n, n))
    L *= np.logspace(-2, 2, n)[None, :, None] / np.logspace(-2, 2, n)[None, None, :]  # badly scaled
    r = multivariable_margins(L)
    assert np.all(r.sigma_min_scaled >= r.sigma_min_unscaled)
    assert np.mean(r.sigma_min_scaled > 1.01 * r.sigma_min_unscaled) > 0.5  # it usually helps a lot here
    # no diagonal scaling can beat the spectral radius: sigma_max(D M D^-1) >= rho(M) <= mu(M)
    M = np.linalg.inv(np.eye(n)[None] + L)
    rho = np.max(np.abs(np.linalg.eigvals(M)), axis=1)
    assert np.all(r.sigma_min_scaled <= 1.0 / rho * (1 + 1e-10))


def test_osborne_is_exact_on_a_diagonal_loop():
    # diagonal L: the loops are independent, the structured margin is min_q |1 + l_q| and scaling changes nothing
    omega = np.linspace(0.1, 10, 30)
    l = np.stack([2.0 / (1j * omega + 1), 0.5 / (1j * omega + 0.2) ** 2, -0.3 / (1j * omega + 2)], axis=1)
    L = np.zeros((omega.size, 3, 3), complex)
    L[:, np.arange(3), np.arange(3)] = l
    r = multivariable_margins(L, omega)
    exact = np.min(np.abs(1 + l), axis=1)
    np.testing.assert_allclose(r.sigma_min_unscaled, exact, rtol=1e-12)
    np.testing.assert_allclose(r.sigma_min_scaled, exact, rtol=1e-12)


def test_osborne_is_exact_on_a_diagonally_scaled_normal_loop():
    # I + L = D0 (I + N) D0^-1 with N normal: the scaled bound must recover sigma_min(I + N) = 1/rho((I + L)^-1),
    # which equals the structured value (rho <= mu <= inf_D sigma_max(D M D^-1)).
    rng = np.random.default_rng(3)
    n = 4
    U, _ = np.linalg.qr(rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
    N = U @ np.diag([0.4 + 0.9j, -0.7 + 0.2j, 1.5, -0.2 - 0.6j]) @ U.conj().T
    D0 = np.diag([1.0, 30.0, 0.05, 400.0])
    L = (D0 @ N @ np.linalg.inv(D0))[None]
    r = multivariable_margins(L)
    exact = np.linalg.svd(np.eye(n) + N, compute_uv=False)[-1]
    M = np.linalg.inv(np.eye(n) + L[0])
    assert exact == pytest.approx(1.0 / np.max(np.abs(np.linalg.eigvals(M))), rel=1e-10)
    assert r.sigma_min_unscaled[0] < 0.2 * exact
    assert r.sigma_min_scaled[0] == pytest.approx(exact, rel=1e-8)


def test_osborne_is_exact_on_a_rank_one_matrix():
    # M = u v^H: mu (diagonal complex perturbations) = sum |u_i v_i| = inf_D sigma_max(D M D^-1)
    u = np.array([1.0, -20.0, 0.3j, 2.0])
    v = np.array([0.5, 0.01, 4.0, -1.0j])
    M = np.outer(u, v.conj())
    d = osborne_scaling(M)
    assert np.linalg.norm(d[:, None] * M / d[None, :], 2) == pytest.approx(np.sum(np.abs(u * v)), rel=1e-8)


def test_osborne_handles_reducible_matrices():
    # exactly triangular inverse return differences have no balancing; the regularized iteration still drives
    # the bound to the structured value 1/max|m_ii| (cf. the report's footnote 8, chapter 3)
    rng = np.random.default_rng(5)
    n = 5
    M = np.triu(rng.standard_normal((n, n))) + 3.0 * np.eye(n)
    L = (np.linalg.inv(M) - np.eye(n))[None]
    L[0][np.tril_indices(n, -1)] = 0.0  # exact zeros
    r = multivariable_margins(L)
    exact = 1.0 / np.max(np.abs(np.diag(M)))
    assert r.sigma_min_unscaled[0] < 0.9 * exact
    assert r.sigma_min_scaled[0] == pytest.approx(exact, rel=1e-4)
    assert r.sigma_min_scaled[0] <= exact * (1 + 1e-10)
    stalled = multivariable_margins(L, regularization=0.0)
    assert stalled.sigma_min_scaled[0] < r.sigma_min_scaled[0]


def test_plant_margins_inputs_and_outputs():
    # the input loop is broken at the plant inputs, L_u = C G; the output loop at the sensors, L_y = G C. With a
    # full controller the two differ, and each must be the direct sigma_min(I + L) of its own loop.
    rng = np.random.default_rng(4)
    G = rng.standard_normal((10, 3, 3)) + 1j * rng.standard_normal((10, 3, 3))
    C = 0.3 * (rng.standard_normal((10, 3, 3)) + 1j * rng.standard_normal((10, 3, 3)))
    pm = plant_margins(G, C, np.linspace(1, 10, 10), scaling=False)
    eye = np.eye(3)
    np.testing.assert_allclose(pm.inputs.sigma_min_unscaled,
                               np.linalg.svd(eye + C @ G, compute_uv=False)[:, -1], rtol=1e-12)
    np.testing.assert_allclose(pm.outputs.sigma_min_unscaled,
                               np.linalg.svd(eye + G @ C, compute_uv=False)[:, -1], rtol=1e-12)
    assert np.max(np.abs(pm.inputs.sigma_min_unscaled - pm.outputs.sigma_min_unscaled)) > 1e-3  # they differ
    assert pm.inputs.location == "input" and pm.outputs.location == "output"
    with pytest.raises(AnalysisError):
        plant_margins(G, C[:, :2, :], np.linspace(1, 10, 10))


# --------------------------------------------------------------------------------------------------------
# Roll-off: eqs. 3.7, 3.13, 3.25, 3.26 on a hand-computed case
# --------------------------------------------------------------------------------------------------------
def test_rolloff_hand_computed():
    G0 = 0.1 * np.array([[3.0, 4.0], [0.0, 1.0]])  # rows: sensors y_i, columns: inputs u_j
    C0 = 0.2 * np.eye(2)
    scale = np.array([0.5, 1.0, 0.2])
    omega = np.array([1.0, 10.0, 100.0])
    G = scale[:, None, None] * G0
    C = np.broadcast_to(C0, (3, 2, 2))
    r = rolloff_margins(G, C, omega)
    # sigma_max(C G) = 0.02 sigma_max([[3, 4], [0, 1]]) = 0.02 sqrt(13 + 4 sqrt(10)) at the middle frequency
    peak = 0.02 * np.sqrt(13 + 4 * np.sqrt(10))
    assert r.inputs.peak_gain == pytest.approx(peak, rel=1e-12)
    assert r.inputs.omega_at_peak == 10.0
    assert r.inputs.gain_margin_eq_3_7 == pytest.approx(1 / (1 - peak), rel=1e-12)  # eq. 3.7 as printed
    assert r.inputs.small_gain_margin == pytest.approx(1 / peak, rel=1e-12)  # eq. 3.13
    # eq. 3.25: sum over sensors of ||C[:, i]|| ||G[i, :]|| = 0.2 * 0.5 + 0.2 * 0.1 = 0.12
    assert r.inputs.conservative_peak == pytest.approx(0.12, rel=1e-12)
    assert r.inputs.conservative_margin == pytest.approx(1 / 0.12, rel=1e-12)
    # eq. 3.26: sum over inputs of ||G[:, j]|| ||C[j, :]|| = 0.2 * (0.3 + sqrt(0.17))
    assert r.outputs.conservative_peak == pytest.approx(0.2 * (0.3 + np.sqrt(0.17)), rel=1e-12)
    assert r.outputs.peak_gain == pytest.approx(peak, rel=1e-12)
    # the loop-by-loop forms are conservative
    for side in (r.inputs, r.outputs):
        assert np.all(side.loop_terms.sum(axis=1) >= side.sigma[:, 0] - 1e-15)
    # band selection
    low = rolloff_margins(G, C, omega, band=(50.0, 200.0))
    assert low.inputs.peak_gain == pytest.approx(0.2 * peak, rel=1e-12)
    assert rolloff_gain_margin(0.5) == pytest.approx(2.0)
    assert np.isnan(rolloff_gain_margin(1.5))


# --------------------------------------------------------------------------------------------------------
# Loop-at-a-time margins
# --------------------------------------------------------------------------------------------------------
def test_siso_margins_closed_form_and_two_routes():
    s = control.tf("s")
    # loop 1: 2/(s + 1)^3, phase crossover at sqrt(3) rad/s where |l| = 2/8 -> GM = 4; loop 2: 1.5/(s + 1)^3
    l2 = 1.5 / (s + 1) ** 3
    G = control.ss(control.tf([[[2], [0]], [[0], [1.5]]], [[[1, 3, 3, 1], [1]], [[1], [1, 3, 3, 1]]]))
    C = control.ss([], [], [], np.eye(2))
    exact = loop_at_a_time_margins(G, C, location="input", others="open")
    assert exact.loops[0].gain_margin == pytest.approx(4.0, rel=1e-9)
    assert exact.loops[0].omega_phase_crossover == pytest.approx(np.sqrt(3.0), rel=1e-9)
    assert exact.loops[1].gain_margin == pytest.approx(8.0 / 1.5, rel=1e-9)
    assert control.stability_margins(l2)[1] == pytest.approx(exact.loops[1].phase_margin_deg, rel=1e-9)
    omega = np.logspace(-2, 2, 4000)
    frd = loop_at_a_time_margins(G, C, omega, location="input", others="closed")  # decoupled: same margins
    np.testing.assert_allclose(frd.gain_margin_db, exact.gain_margin_db, rtol=1e-5)


def test_loop_at_a_time_with_coupling_state_space_equals_frequency_data():
    G = control.ss(control.tf([[[2], [0.5]], [[0.3], [1.5]]], [[[1, 3, 3, 1], [1, 2]], [[1, 3], [1, 3, 3, 1]]]))
    C = control.ss([], [], [], np.diag([1.0, 0.8]))
    omega = np.logspace(-2, 2, 6000)
    for location in ("input", "output"):
        a = loop_at_a_time_margins(G, C, location=location, others="closed")
        b = loop_at_a_time_margins(G, C, omega, location=location, others="closed")
        np.testing.assert_allclose(b.gain_margin_db, a.gain_margin_db, rtol=1e-4)
        np.testing.assert_allclose(b.phase_margin_deg, a.phase_margin_deg, rtol=1e-4)


# --------------------------------------------------------------------------------------------------------
# Modal frequency stability margins (pfreq)
# --------------------------------------------------------------------------------------------------------
OMEGA_TWO_MODES = TWO_PI * np.array([1.0, 3.0])
# Non-collocated velocity loop: mode 2's shape has opposite signs at actuator and sensor, and the controller
# C(s) = g wc^2/(s^2 + 2 zc wc s + wc^2) with wc at mode 2 gives it -90 deg there: below wc the phase lag is
# smaller and the feedback removes damping (destabilizes), above it the lag passes -90 deg and adds damping.
CONTROLLER = control.ss(control.tf([1.0 * (TWO_PI * 3.0) ** 2], [1, 2 * 0.3 * TWO_PI * 3.0, (TWO_PI * 3.0) ** 2]))


def two_mode_closed_loop(omega):
    plant = modal_plant(omega, [0.02, 0.02], [[1.0], [1.0]], C_vel=[[1.0, -1.0]])
    return control.feedback(plant, CONTROLLER)


def test_pfreq_one_direction_destabilizes():
    factors = np.round(np.arange(-0.15, 0.1501, 0.01), 10)
    r = modal_frequency_stability(two_mode_closed_loop, OMEGA_TWO_MODES, factors)
    assert r.stable.shape == (2, factors.size)
    assert r.stable[0].all()  # mode 1: stable over +-15 %
    nominal = int(np.argmin(np.abs(factors)))
    assert r.stable[1, nominal]
    assert r.stable[1, factors >= 0].all()  # raising mode 2's frequency is safe
    assert not r.stable[1, factors <= -0.10].any()  # lowering it by 10 % or more destabilizes
    lo, hi = r.stable_interval(1)
    assert -0.10 < lo < 0.0 and hi == pytest.approx(0.15)
    assert not r.meets(0.15) and r.meets(abs(lo) - 1e-9) is True
    # independent check of two grid points
    for p in (-0.12, 0.12):
        w = OMEGA_TWO_MODES.copy()
        w[1] *= 1 + p
        poles = two_mode_closed_loop(w).poles()
        col = int(np.argmin(np.abs(factors - p)))
        assert (np.max(poles.real) < 0) == r.stable[1, col]


def test_pfreq_on_state_matrices_and_bad_modes():
    def build(omega):
        return control.ss(two_mode_closed_loop(omega)).A

    r = modal_frequency_stability(build, OMEGA_TWO_MODES, [-0.12, 0.0, 0.12], modes=[1])
    np.testing.assert_array_equal(r.stable, [[False, True, True]])
    with pytest.raises(AnalysisError):
        modal_frequency_stability(build, OMEGA_TWO_MODES, [0.0], modes=[2])


# --------------------------------------------------------------------------------------------------------
# Closed-loop damping per mode
# --------------------------------------------------------------------------------------------------------
def test_closed_loop_damping_velocity_feedback_closed_form():
    # xi'' + 2 zeta0 w xi' + w^2 xi = h u, y = h xi', u = -g y  ->  zeta = zeta0 + g h^2 / (2 w)
    omega = TWO_PI * np.array([0.8, 2.0, 5.0])
    zeta0 = np.array([0.01, 0.005, 0.02])
    h = np.array([0.7, 1.3, 0.4])
    g = np.array([0.3, 0.5, 2.0])
    plant = modal_plant(omega, zeta0, np.diag(h), C_vel=np.diag(h))
    closed = control.feedback(plant, control.ss([], [], [], np.diag(g)))
    expected = zeta0 + g * h**2 / (2 * omega)
    by_frequency = closed_loop_modal_damping(closed, omega)
    np.testing.assert_allclose(by_frequency.zeta_closed, expected, rtol=1e-10)
    by_vector = closed_loop_modal_damping(closed, omega, modal_states=[[0, 1], [2, 3], [4, 5]])
    np.testing.assert_allclose(by_vector.zeta_closed, expected, rtol=1e-10)
    np.testing.assert_allclose(by_vector.omega_closed, omega, rtol=1e-10)  # |s| = w is unchanged
    # the same poles seen through an exactly sampled closed loop (z = exp(s dt))
    dt = 1 / 350
    Ad = sl.expm(np.asarray(closed.A) * dt)
    sampled = closed_loop_modal_damping(Ad, omega, dt=dt)
    np.testing.assert_allclose(sampled.zeta_closed, expected, rtol=1e-8)


def test_closed_loop_damping_eigenvector_matching_when_frequencies_cross():
    # two modes whose closed-loop frequencies pass each other: only eigenvector matching keeps them apart
    omega = TWO_PI * np.array([1.0, 1.05])
    plant = modal_plant(omega, [0.01, 0.01], np.diag([1.0, 1.0]), C_disp=np.diag([1.0, 1.0]))
    # displacement feedback stiffens mode 1 (u1 = -k xi1) past mode 2, decoupled
    k = (TWO_PI * 1.2) ** 2 - omega[0] ** 2
    closed = control.feedback(plant, control.ss([], [], [], np.diag([k, 0.0])))
    r = closed_loop_modal_damping(closed, omega, modal_states=[[0, 1], [2, 3]])
    np.testing.assert_allclose(r.omega_closed, [TWO_PI * 1.2, omega[1]], rtol=1e-10)


# --------------------------------------------------------------------------------------------------------
# Norms
# --------------------------------------------------------------------------------------------------------
def test_h2_and_hinf_first_order_closed_form():
    a, b, c = 3.0, 2.0, 0.5
    sys = control.ss(-a, b, c, 0.0)
    assert h2_norm(sys) == pytest.approx(np.sqrt(b**2 * c**2 / (2 * a)), rel=1e-12)
    assert hinf_norm(sys) == pytest.approx(abs(c * b / a), rel=1e-9)
    # discrete: x+ = phi x + b w, y = c x  ->  ||G||_2^2 = c^2 b^2 / (1 - phi^2)
    phi = 0.9
    sysd = control.ss(phi, b, c, 0.0, 0.01)
    assert h2_norm(sysd) == pytest.approx(np.sqrt(c**2 * b**2 / (1 - phi**2)), rel=1e-12)
    assert h2_norm(control.ss(-a, b, c, 1.0)) == np.inf


def test_hinf_of_a_lightly_damped_mode():
    w, z = TWO_PI * 2.0, 0.02
    sys = control.ss(control.tf([1.0], [1.0, 2 * z * w, w**2]))
    value, omega_peak = hinf_norm(sys, return_frequency=True)
    assert value == pytest.approx(1 / (2 * z * np.sqrt(1 - z**2) * w**2), rel=1e-7)
    assert omega_peak == pytest.approx(w * np.sqrt(1 - 2 * z**2), rel=1e-6)


def test_norms_refuse_unstable_systems():
    with pytest.raises(UnstableSystemError):
        h2_norm(control.ss(1.0, 1.0, 1.0, 0.0))
    with pytest.raises(UnstableSystemError):
        hinf_norm(control.ss(0.5, 1.0, 1.0, 0.0, 0.1) * control.ss(1.1, 1.0, 1.0, 0.0, 0.1))


# --------------------------------------------------------------------------------------------------------
# Covariance RMS
# --------------------------------------------------------------------------------------------------------
def test_covariance_first_order_closed_form():
    # x' = -a x + w, E[w w] = q delta  ->  var x = q / (2 a)
    a, q = 2.5, 0.7
    r = covariance_rms(control.ss(-a, 1.0, 1.0, 0.0), q)
    assert r.rms[0] ** 2 == pytest.approx(q / (2 * a), rel=1e-12)
    b, c = 1.5, 3.0
    r = covariance_rms(control.ss(-a, b, c, 0.0), q)
    assert r.rms[0] ** 2 == pytest.approx(q * b**2 * c**2 / (2 * a), rel=1e-12)
    # and it is the H2 norm for unit intensity
    assert covariance_rms(control.ss(-a, b, c, 0.0), 1.0).rms[0] == pytest.approx(h2_norm(control.ss(-a, b, c, 0.0)))


def test_covariance_continuous_and_zoh_discrete_agree_for_a_slow_system():
    sys = modal_plant(TWO_PI * np.array([0.5, 1.2]), [0.05, 0.03], [[1.0, 0.4], [-0.6, 1.0]],
                      C_disp=[[1.0, 0.5], [0.2, -1.0]])
    W = 0.8
    dt = 1e-3
    continuous = covariance_rms(sys, W)
    discrete = covariance_rms(control.c2d(sys, dt, "zoh"), discrete_noise_covariance(W, dt))
    np.testing.assert_allclose(discrete.rms, continuous.rms, rtol=2e-3)


def test_band_limited_noise_filter():
    fs = 350.0
    flt = band_limited_noise_filter(1.0, 10.0, order=2, fs=fs, n_channels=3)
    assert (flt.ninputs, flt.noutputs, flt.nstates) == (3, 3, 12)
    assert flt.input_labels[0] == "white_1" and flt.output_labels[2] == "shaped_3"

    def gain(f, sys):
        zs = np.exp(2j * np.pi * f / fs) if sys.isdtime() else 2j * np.pi * f
        return abs(complex(sys(zs)))

    single = band_limited_noise_filter(1.0, 10.0, order=2, fs=fs)
    assert gain(np.sqrt(10.0), single) == pytest.approx(1.0, rel=1e-6)
    for f in (1.0, 10.0):  # -3 dB at the (pre-warped) band edges
        assert gain(f, single) == pytest.approx(np.sqrt(0.5), rel=1e-6)
    assert gain(0.1, single) < 0.02 and gain(60.0, single) < 0.05
    analog = band_limited_noise_filter(1.0, 10.0, order=3)
    assert analog.nstates == 6 and not analog.isdtime()
    assert gain(1.0, analog) == pytest.approx(np.sqrt(0.5), rel=1e-6)
    assert gain(np.sqrt(10.0), analog) == pytest.approx(1.0, rel=1e-6)
    with pytest.raises(AnalysisError):
        band_limited_noise_filter(1.0, 200.0, fs=fs)


def simulate(sys, w):
    """Plain state recursion x[k+1] = A x[k] + B w[k], y = C x + D w, from x[0] = 0."""
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    bw = w @ B.T
    x = np.zeros(A.shape[0])
    X = np.empty((w.shape[0], A.shape[0]))
    for k in range(w.shape[0]):
        X[k] = x
        x = A @ x + bw[k]
    return X @ C.T + w @ D.T


def test_covariance_rms_agrees_with_a_long_simulation():
    fs = 100.0
    plant = modal_plant(TWO_PI * np.array([2.0, 4.5, 7.0]), [0.05, 0.05, 0.05],
                        [[1.0, 0.5], [-0.7, 1.0], [0.4, -0.9]],
                        C_disp=[[1.0, -0.8, 0.5], [0.3, 1.0, 1.0]], dt=1 / fs)
    plant = control.ss(plant.A, plant.B, plant.C, plant.D, plant.dt, outputs=["los_x", "los_y"])
    flt = band_limited_noise_filter(1.0, 10.0, order=2, fs=fs)
    intensity = 2.0  # equal on both inputs
    predicted = covariance_rms(plant, intensity, shaping_filter=flt)
    assert predicted.output_labels == ("los_x", "los_y")
    n, skip = 400_000, 2_000
    w = white_noise(n, intensity, predicted.system.ninputs, rng=20240601)
    y = simulate(predicted.system, w)[skip:]
    measured = np.sqrt(np.mean(y**2, axis=0))
    np.testing.assert_allclose(measured, predicted.rms, rtol=0.03)
    assert predicted.rms_of("los_y") == predicted.rms[1]


def test_variance_contributions_of_separated_modes_closed_form():
    """Two lightly damped, well-separated modes under white noise: var(xi_k) = W b_k^2 / (4 zeta_k w_k^3), the
    cross term is of order zeta, so each mode's share of y = xi_1 + xi_2 is its own variance over the sum. The
    shares partition the output variance, also behind a shaping filter (whose states come first)."""
    omega, zeta, b = TWO_PI * np.array([1.0, 5.0]), np.array([0.01, 0.02]), np.array([1.0, 3.0])
    plant = modal_plant(omega, zeta, b[:, None], C_disp=[[1.0, 1.0]])
    groups = {"1": [0, 1], "2": [2, 3]}
    r = covariance_rms(plant, 2.0)
    own = 2.0 * b**2 / (4 * zeta * omega**3)
    c = r.contributions(groups)
    assert c["1"][0] + c["2"][0] == pytest.approx(1.0, abs=1e-12)
    assert c["1"][0] == pytest.approx(own[0] / own.sum(), abs=2e-4)
    assert c["2"][0] == pytest.approx(own[1] / own.sum(), abs=2e-4)
    # behind a band-pass filter the partition of the plant's states still carries all of the variance
    f = covariance_rms(plant, 2.0, shaping_filter=band_limited_noise_filter(0.5, 10.0, order=2))
    assert f.filter_states == 4
    cf = f.contributions(groups)
    assert cf["1"][0] + cf["2"][0] == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(AnalysisError, match="continuous systems"):
        covariance_rms(control.c2d(plant, 0.01), 1.0).contributions(groups)


def test_covariance_checks():
    with pytest.raises(UnstableSystemError):
        covariance_rms(control.ss(0.1, 1.0, 1.0, 0.0), 1.0)
    with pytest.raises(AnalysisError):
        covariance_rms(control.ss(-1.0, 1.0, 1.0, 1.0), 1.0)  # continuous feedthrough
    with pytest.raises(AnalysisError):
        covariance_rms(control.ss(-1.0, 1.0, 1.0, 0.0), [[1.0, 2.0], [2.0, 1.0]])
    flt = band_limited_noise_filter(1.0, 10.0, order=2, fs=350.0)
    with pytest.raises(AnalysisError):
        covariance_rms(control.ss(-1.0, 1.0, 1.0, 0.0), 1.0, shaping_filter=flt)  # sampling times differ


# --------------------------------------------------------------------------------------------------------
# Closed-loop responses (losperf / lacperf) and plots
# --------------------------------------------------------------------------------------------------------
def test_closed_loop_response_equals_feedback():
    plant = modal_plant(TWO_PI * np.array([1.0, 2.5]), [0.02, 0.02], [[1.0, 0.3], [0.5, -1.0]],
                        C_vel=[[1.0, 0.5], [0.3, -1.0]])
    K = control.ss([], [], [], np.diag([0.4, 0.2]))
    omega = np.linspace(1.0, 30.0, 40)
    H = closed_loop_response(plant, plant, plant, plant, K, omega)
    reference = control.feedback(plant, K)(1j * omega, squeeze=False)
    np.testing.assert_allclose(H, np.moveaxis(reference, -1, 0), rtol=1e-10, atol=1e-14)
    g = response_gains(H, omega)
    np.testing.assert_allclose(g.per_output[:, 0], np.linalg.norm(H[:, 0, :], axis=1))
    assert np.all(g.per_input.max(axis=1) <= g.sigma[:, 0] * (1 + 1e-12))


def test_plots_draw(tmp_path):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    omega = np.logspace(-1, 2, 100)
    G = modal_plant(TWO_PI * np.array([1.0, 3.0]), [0.02, 0.02], [[1.0], [1.0]], C_vel=[[1.0, 1.0]])
    C = control.ss([], [], [], [[0.5]])
    plant_margins(G, C, omega).plot()
    rolloff_margins(G, C, omega).inputs.plot()
    loop_at_a_time_margins(G, C, omega).plot()
    modal_frequency_stability(two_mode_closed_loop, OMEGA_TWO_MODES).plot()
    plt.savefig(tmp_path / "analysis.png")
    plt.close("all")


def test_frequency_response_array_continuous_discrete_and_shapes():
    from cemsim.analysis import frequency_response_array

    sys = control.ss(-2.0, 1.0, 3.0, 0.0)
    omega = np.array([0.5, 5.0])
    H, w = frequency_response_array(sys, omega)
    np.testing.assert_allclose(H[:, 0, 0], 3.0 / (1j * omega + 2.0), rtol=1e-12)
    dt = 0.01
    Hd, _ = frequency_response_array(control.c2d(sys, dt), omega)
    phi = np.exp(-2.0 * dt)
    z = np.exp(1j * omega * dt)
    np.testing.assert_allclose(Hd[:, 0, 0], 3.0 * (1 - phi) / 2.0 / (z - phi), rtol=1e-10)
    H1, _ = frequency_response_array(np.ones(4))
    assert H1.shape == (4, 1, 1)
    with pytest.raises(AnalysisError):
        frequency_response_array(sys)  # no omega
    with pytest.raises(AnalysisError):
        frequency_response_array(np.ones((3, 2, 2)), np.ones(4))


def _eigen_route_rms(A, B, C):
    """Output RMS for unit white noise by the eigenvector route X = V [-(V^-1 B)(V^-1 B)^H / (l_i + conj l_j)] V^H."""
    lam, V = np.linalg.eig(A)
    Bt, Ct = np.linalg.solve(V, B), C @ V
    Xt = -(Bt @ Bt.conj().T) / (lam[:, None] + lam.conj()[None, :])
    return np.sqrt(np.real(np.diag(Ct @ Xt @ Ct.conj().T)))


def test_covariance_of_a_badly_scaled_lightly_damped_structure():
    # 40 modes, 0.1-30 Hz, 0.1-5 % damping, state coordinates scaled over 1e-5 ... 1e5 (as the CEM closed loop's
    # modal, filter and controller states are): the balanced Lyapunov solution equals the eigenvector route
    import control

    rng = np.random.default_rng(7)
    n = 40
    f = np.geomspace(0.1, 30.0, n)
    zeta = rng.uniform(0.001, 0.05, n)
    blocks = [np.array([[0.0, 1.0], [-(2 * np.pi * fi) ** 2, -2 * z * 2 * np.pi * fi]]) for fi, z in zip(f, zeta)]
    A0 = sl.block_diag(*blocks)
    B0 = rng.standard_normal((2 * n, 3))
    C0 = rng.standard_normal((4, 2 * n))
    T = np.diag(10.0 ** rng.uniform(-5, 5, 2 * n)) @ np.linalg.qr(rng.standard_normal((2 * n, 2 * n)))[0]
    A, B, C = T @ A0 @ np.linalg.inv(T), T @ B0, C0 @ np.linalg.inv(T)
    ours = covariance_rms(control.ss(A, B, C, np.zeros((4, 3))), 1.0).rms
    np.testing.assert_allclose(ours, _eigen_route_rms(A0, B0, C0), rtol=1e-8, atol=0)
