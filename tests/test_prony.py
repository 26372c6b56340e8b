"""Prony (generalized Maxwell) damper model: closed forms, two routes that agree, and the band-data fits."""

import dataclasses
import doctest

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from cemsim.damping import prony
from cemsim.damping.data import load_bands
from cemsim.damping.prony import (
    BandTarget,
    PronyError,
    PronyFitError,
    PronySeries,
    band_target,
    damper_prony_fits,
    damper_prony_models,
    fit_prony,
    fit_prony_to,
)
from cemsim.errors import CemsimError

TWO_PI = 2.0 * np.pi
TYPES = ("phase1_longeron", "phase2_longeron", "phase2_diagonal")
SOURCES = ("predicted", "measured")
# The acceptance: 5 % on storage stiffness, 10 % on loss factor (both relative), over 1-30 Hz.
RTOL_STORAGE = 0.05
RTOL_LOSS_FACTOR = 0.10


def three_arm_series():
    """An arbitrary series with arms spread over three decades (assumed values, N/m and s)."""
    return PronySeries(k_inf=2.0e7, stiffness=(1.5e7, 8.0e6, 3.0e6), tau=(1.0e-3, 1.0e-2, 1.0e-1))


# ------------------------------------------------------------------------------------------------
# (a) one Maxwell arm (standard linear solid): closed forms
# ------------------------------------------------------------------------------------------------
K_INF, K_1, TAU_1 = 3.0e7, 5.0e7, 2.0e-2


def test_single_arm_storage_limits_are_relaxed_and_unrelaxed_stiffness():
    s = PronySeries(K_INF, (K_1,), (TAU_1,))
    np.testing.assert_allclose(s.storage(1e-9), K_INF, rtol=1e-12, atol=0)
    np.testing.assert_allclose(s.storage(1e12), K_INF + K_1, rtol=1e-12, atol=0)
    assert s.instantaneous_stiffness == K_INF + K_1


def test_single_arm_loss_stiffness_peaks_at_omega_tau_one_with_half_the_arm():
    # K'' = k1 x / (1 + x^2), x = omega tau: maximum k1 / 2 at x = 1.
    s = PronySeries(K_INF, (K_1,), (TAU_1,))
    res = minimize_scalar(lambda lf: -s.loss(np.exp(lf)), bounds=(np.log(0.1), np.log(100.0)), method="bounded",
                          options={"xatol": 1e-10})
    np.testing.assert_allclose(TWO_PI * np.exp(res.x) * TAU_1, 1.0, rtol=1e-6, atol=0)
    np.testing.assert_allclose(-res.fun, K_1 / 2, rtol=1e-12, atol=0)


def test_single_arm_loss_factor_peak_closed_form():
    # eta = k1 x / (k_inf + (k_inf + k1) x^2): maximum k1 / (2 sqrt(k_inf (k_inf + k1))) at
    # x = sqrt(k_inf / (k_inf + k1)), i.e. omega = 1 / sqrt(tau_strain tau_stress), not at x = 1 (that is
    # the peak of the loss stiffness K'').
    s = PronySeries(K_INF, (K_1,), (TAU_1,))
    res = minimize_scalar(lambda lf: -s.loss_factor(np.exp(lf)), bounds=(np.log(0.1), np.log(100.0)),
                          method="bounded", options={"xatol": 1e-10})
    x_peak = np.sqrt(K_INF / (K_INF + K_1))
    eta_max = K_1 / (2.0 * np.sqrt(K_INF * (K_INF + K_1)))
    np.testing.assert_allclose(TWO_PI * np.exp(res.x) * TAU_1, x_peak, rtol=1e-6, atol=0)
    np.testing.assert_allclose(-res.fun, eta_max, rtol=1e-12, atol=0)
    np.testing.assert_allclose(s.loss_factor(x_peak / (TWO_PI * TAU_1)), eta_max, rtol=1e-14, atol=0)


def test_complex_stiffness_is_the_sum_of_the_arms():
    s = three_arm_series()
    f = np.geomspace(0.01, 1e4, 50)
    w = TWO_PI * f
    expected = s.k_inf + sum(k * 1j * w * t / (1 + 1j * w * t) for k, t in zip(s.stiffness, s.tau))
    np.testing.assert_allclose(s.complex_stiffness(f), expected, rtol=1e-14, atol=0)
    np.testing.assert_allclose(s.storage(f) + 1j * s.loss(f), expected, rtol=1e-14, atol=0)
    np.testing.assert_allclose(s.loss_factor(f), expected.imag / expected.real, rtol=1e-14, atol=0)
    assert np.ndim(s.complex_stiffness(1.0)) == 0
    assert s.damping == tuple(k * t for k, t in zip(s.stiffness, s.tau))


# ------------------------------------------------------------------------------------------------
# (b) state space: its frequency response is the complex stiffness
# ------------------------------------------------------------------------------------------------
def test_state_space_frequency_response_equals_complex_stiffness():
    s = three_arm_series()
    A, B, C, D = s.state_space()
    assert A.shape == (3, 3) and B.shape == (3, 1) and C.shape == (1, 3) and D.shape == (1, 1)
    f = np.geomspace(1e-3, 1e5, 80)
    h = np.array([(D + C @ np.linalg.solve(1j * TWO_PI * fk * np.eye(3) - A, B))[0, 0] for fk in f])
    np.testing.assert_allclose(h, s.complex_stiffness(f), rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvals(A).real < 0)  # stable


def test_state_space_step_response_is_the_relaxation_function():
    # x(t) = (I - exp(A t)) A^-1 (-B) for a unit step; A is diagonal, so this is closed form.
    s = three_arm_series()
    A, B, C, D = s.state_space()
    t = np.linspace(0.0, 0.5, 101)
    z = 1.0 - np.exp(np.outer(t, np.diag(A)))  # z_j = 1 - exp(-t / tau_j)
    force = (z @ C.T)[:, 0] + D[0, 0]
    np.testing.assert_allclose(force, s.relaxation(t), rtol=1e-12, atol=0)
    assert s.relaxation(-1.0) == 0.0


# ------------------------------------------------------------------------------------------------
# (c) internal-variable matrices: harmonic and step responses
# ------------------------------------------------------------------------------------------------
DIRECTION = np.array([1.0, 2.0, -2.0]) / 3.0  # unit vector


def test_internal_matrices_have_the_documented_blocks():
    s = three_arm_series()
    iv = s.internal_matrices(3.0 * DIRECTION)  # normalized inside
    nn = np.outer(DIRECTION, DIRECTION)
    k_total = s.k_inf + sum(s.stiffness)
    np.testing.assert_allclose(iv.stiffness, k_total * np.block([[nn, -nn], [-nn, nn]]), rtol=1e-14, atol=1e-6)
    b = np.concatenate([-DIRECTION, DIRECTION])
    np.testing.assert_allclose(iv.coupling, -np.outer(b, s.stiffness), rtol=1e-14, atol=0)
    np.testing.assert_allclose(iv.internal_stiffness, np.diag(s.stiffness), rtol=0, atol=0)
    np.testing.assert_allclose(iv.internal_damping, np.diag(s.damping), rtol=0, atol=0)
    assert iv.n_internal == 3


def test_augmented_matrices_are_symmetric_and_positive_semidefinite():
    s = three_arm_series()
    stiffness, damping = s.internal_matrices(DIRECTION).augmented()
    assert stiffness.shape == damping.shape == (9, 9)
    np.testing.assert_array_equal(stiffness, stiffness.T)
    lam = np.linalg.eigvalsh(stiffness)
    # Energy k_inf delta^2 / 2 + sum k_j (delta - z_j)^2 / 2: rank 1 + 3 (delta and the three z_j).
    assert np.all(lam > -1e-9 * lam.max())
    assert np.sum(lam > 1e-9 * lam.max()) == 4
    np.testing.assert_array_equal(damping[:6], 0.0)
    assert np.all(np.diag(damping)[6:] > 0)


def test_internal_variables_reproduce_the_harmonic_force():
    # Phasors: (i omega C_zz + K_zz) z = -K_uz^T u, F = b^T (K_uu u + K_uz z) / b^T b = K*(omega) delta.
    s = three_arm_series()
    iv = s.internal_matrices(DIRECTION)
    rng = np.random.default_rng(1)
    u = rng.normal(size=6) * 1e-4 + 1j * rng.normal(size=6) * 1e-4
    delta = DIRECTION @ (u[3:] - u[:3])
    for f in np.geomspace(0.1, 1e3, 25):
        z = np.linalg.solve(1j * TWO_PI * f * iv.internal_damping + iv.internal_stiffness, -iv.coupling.T @ u)
        force = iv.axial_force(u, z)
        np.testing.assert_allclose(force, s.complex_stiffness(f) * delta, rtol=1e-12, atol=0)
        # The node forces are those of an axial force F: -F n on node i, +F n on node j.
        nodal = iv.stiffness @ u + iv.coupling @ z
        np.testing.assert_allclose(nodal, force * np.concatenate([-DIRECTION, DIRECTION]), rtol=1e-12,
                                   atol=1e-12 * abs(force))


def test_internal_variables_reproduce_the_step_relaxation_in_time():
    # Unit step elongation at t = 0 (node j moved by n, node i fixed), z(0) = 0; integrate
    # C_zz z' = -K_zz z - K_uz^T u and compare F(t) with k_inf + sum_j k_j exp(-t / tau_j).
    s = three_arm_series()
    iv = s.internal_matrices(DIRECTION)
    u = np.concatenate([np.zeros(3), DIRECTION])
    c = np.diag(iv.internal_damping)
    rhs_u = -iv.coupling.T @ u
    jac = -iv.internal_stiffness / c[:, None]

    def rate(_t, z):
        return (rhs_u - iv.internal_stiffness @ z) / c

    t = np.linspace(0.0, 0.6, 241)
    sol = solve_ivp(rate, (0.0, t[-1]), np.zeros(3), method="Radau", t_eval=t, jac=jac, rtol=1e-11, atol=1e-14)
    assert sol.success
    force = np.array([iv.axial_force(u, z) for z in sol.y.T])
    np.testing.assert_allclose(force, s.relaxation(t), rtol=1e-6, atol=0)


def test_modal_equivalent_is_the_projection_and_gives_the_same_response():
    # A 2-node strut in 3-D with node i clamped: project on an orthonormal basis of node j's DOFs.
    s = three_arm_series()
    iv = s.internal_matrices(DIRECTION)
    q_basis = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    transform = np.vstack([np.zeros((3, 3)), q_basis])  # u = transform q
    projected = iv.project(transform)
    direct = s.modal_equivalent(transform.T @ iv.elongation)
    for name in ("elongation", "stiffness", "coupling", "internal_stiffness", "internal_damping"):
        np.testing.assert_allclose(getattr(projected, name), getattr(direct, name), rtol=1e-12, atol=1e-6)
    q = np.array([1e-4, -2e-4, 3e-4])
    f = 7.0
    z = np.linalg.solve(1j * TWO_PI * f * direct.internal_damping + direct.internal_stiffness,
                        -direct.coupling.T @ q)
    np.testing.assert_allclose(direct.axial_force(q, z), s.complex_stiffness(f) * (direct.elongation @ q),
                               rtol=1e-12, atol=0)
    with pytest.raises(PronyError):
        iv.project(np.eye(5))


# ------------------------------------------------------------------------------------------------
# Immutability and input errors
# ------------------------------------------------------------------------------------------------
def test_series_is_frozen_and_its_arrays_read_only():
    s = three_arm_series()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.k_inf = 0.0
    iv = s.internal_matrices(DIRECTION)
    with pytest.raises(ValueError):
        iv.stiffness[0, 0] = 1.0


@pytest.mark.parametrize("kwargs", [
    {"k_inf": -1.0, "stiffness": (1.0,), "tau": (1.0,)},
    {"k_inf": 1.0, "stiffness": (-1.0,), "tau": (1.0,)},
    {"k_inf": 1.0, "stiffness": (1.0,), "tau": (0.0,)},
    {"k_inf": 1.0, "stiffness": (1.0, 2.0), "tau": (1.0,)},
    {"k_inf": np.nan, "stiffness": (1.0,), "tau": (1.0,)},
])
def test_non_passive_or_malformed_series_are_rejected(kwargs):
    with pytest.raises(PronyError) as err:
        PronySeries(**kwargs)
    assert isinstance(err.value, CemsimError) and isinstance(err.value, ValueError)


def test_bad_fit_input_is_rejected():
    f = np.geomspace(1, 30, 10)
    good = 1e7 * (1 + 0.2j) * np.ones(10)
    with pytest.raises(PronyError, match="> 0"):
        fit_prony(f, 1e7 * np.ones(10))  # no loss: the relative loss-factor error is undefined
    with pytest.raises(PronyError, match="0 < low < high"):
        fit_prony(f, good, f_range=(30.0, 1.0))
    with pytest.raises(PronyError, match="n_arms"):
        fit_prony(f, good, n_arms=0)
    with pytest.raises(PronyError, match="callable"):
        fit_prony_to(good)
    with pytest.raises(PronyError, match="unknown damper type"):
        band_target("phase3_batten")
    with pytest.raises(PronyError, match="source"):
        band_target("phase1_longeron", "guessed")
    with pytest.raises(PronyError):
        internal = three_arm_series()
        internal.internal_matrices([0.0, 0.0, 0.0])


# ------------------------------------------------------------------------------------------------
# The target curve through the band points
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("damper_type", TYPES)
def test_band_target_passes_through_the_table_and_extrapolates_as_a_power_law(source, damper_type):
    table = load_bands()
    target = band_target(damper_type, source, table)
    for band in table.bands:
        k, eta = band.properties[source][damper_type]
        np.testing.assert_allclose(target(band.ref_hz), k * (1 + 1j * eta), rtol=1e-12, atol=0)
    # Linear in log-log beyond the end points (2 Hz and 25 Hz): equal slopes on both sides of a midpoint.
    for f0, f1, f2 in ((1.0, 1.3, 1.69), (26.0, 28.0, 28.0 ** 2 / 26.0)):
        for curve in (target.storage, target.loss_factor_at):
            s1 = np.log(curve(f1) / curve(f0)) / np.log(f1 / f0)
            s2 = np.log(curve(f2) / curve(f1)) / np.log(f2 / f1)
            np.testing.assert_allclose(s1, s2, rtol=1e-9, atol=1e-12)


def test_band_target_is_monotone_between_points_where_the_data_are():
    # Storage stiffness rises from band to band for every type and source, so PCHIP never overshoots.
    f = np.geomspace(1.0, 30.0, 3000)
    for source in SOURCES:
        for damper_type in TYPES:
            assert np.all(np.diff(band_target(damper_type, source).storage(f)) > 0)


def test_band_target_checks_its_points():
    with pytest.raises(PronyError):
        BandTarget((2.0, 1.0), (1.0, 1.0), (0.1, 0.1))
    with pytest.raises(PronyError):
        BandTarget((1.0, 2.0), (1.0, 1.0), (0.1, 0.0))


# ------------------------------------------------------------------------------------------------
# (d) the fits to the band data of all three damper types
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fits():
    return {source: damper_prony_fits(source) for source in SOURCES}


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("damper_type", TYPES)
def test_fit_meets_the_tolerance_over_1_to_30_hz(fits, source, damper_type):
    fit = fits[source][damper_type]
    assert fit.max_storage_error <= RTOL_STORAGE and fit.max_loss_factor_error <= RTOL_LOSS_FACTOR
    # Own check on an independent dense grid against the target curve.
    target = band_target(damper_type, source)
    f = np.geomspace(1.0, 30.0, 4001)
    series = fit.series
    storage_error = np.abs(series.storage(f) / target.storage(f) - 1)
    loss_factor_error = np.abs(series.loss_factor(f) / target.loss_factor_at(f) - 1)
    assert storage_error.max() <= RTOL_STORAGE
    assert loss_factor_error.max() <= RTOL_LOSS_FACTOR


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("damper_type", TYPES)
def test_fit_meets_the_tolerance_at_the_six_band_reference_points(fits, source, damper_type):
    series = fits[source][damper_type].series
    bands = load_bands().bands
    assert len(bands) == 6
    for band in bands:
        k, eta = band.properties[source][damper_type]  # Table 4.10 / 4.12 (N/m, -)
        np.testing.assert_allclose(series.storage(band.ref_hz), k, rtol=RTOL_STORAGE, atol=0)
        np.testing.assert_allclose(series.loss_factor(band.ref_hz), eta, rtol=RTOL_LOSS_FACTOR, atol=0)


@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("damper_type", TYPES)
def test_fitted_series_is_passive_and_causal(fits, source, damper_type):
    series = fits[source][damper_type].series
    assert series.k_inf >= 0
    assert all(k > 0 for k in series.stiffness) and all(t > 0 for t in series.tau)
    f = np.geomspace(1e-5, 1e7, 2000)
    assert np.all(series.loss_factor(f) >= 0)
    assert np.all(np.diff(series.storage(f)) >= 0)  # non-negative arms: storage never falls
    assert np.all(np.diff(series.relaxation(np.linspace(0, 5, 500))) <= 0)
    assert 1 <= series.n_arms <= prony.DEFAULT_N_ARMS
    assert damper_type in series.description and source in series.description


def test_damper_prony_models_returns_the_series_of_every_type(fits):
    models = damper_prony_models("measured")
    assert set(models) == set(TYPES)
    for damper_type, series in models.items():
        assert series == fits["measured"][damper_type].series


def test_fit_recovers_a_series_it_can_represent():
    # Time constants on the candidate grid of n_arms = 8 over 0.3-100 Hz: the residual can be zero.
    tau = 1.0 / (TWO_PI * np.geomspace(0.3, 100.0, 8))
    law = PronySeries(1.0e7, (2.0e7, 5.0e6, 1.0e7), (tau[1], tau[3], tau[6]))
    fit = fit_prony_to(law.complex_stiffness, n_arms=8, rtol_storage=1e-6, rtol_loss_factor=1e-6)
    assert fit.max_storage_error < 1e-8 and fit.max_loss_factor_error < 1e-8


def test_fit_of_a_causal_fractional_law():
    # K* = k0 (1 + (i omega tau)^alpha) obeys Kramers-Kronig; a Prony series approximates it closely.
    def law(f):
        return 1.0e7 * (1.0 + (1j * TWO_PI * np.asarray(f) * 0.01) ** 0.4)

    fit = fit_prony_to(law, n_arms=12)
    assert fit.max_storage_error < 0.01 and fit.max_loss_factor_error < 0.02


# ------------------------------------------------------------------------------------------------
# (e) a target no Prony series can meet is an error, not a bad model
# ------------------------------------------------------------------------------------------------
def non_causal_target(f_hz):
    """Storage falling as f^-0.3 while the loss factor rises as f: violates Kramers-Kronig."""
    f = np.asarray(f_hz, dtype=float)
    return 1.0e7 * f ** -0.3 * (1.0 + 0.05j * f)


def test_non_causal_target_raises():
    with pytest.raises(PronyFitError, match="Kramers-Kronig") as err:
        fit_prony_to(non_causal_target, n_arms=20)
    assert isinstance(err.value, CemsimError)
    assert not err.value.fit.within_tolerance
    rejected = fit_prony_to(non_causal_target, n_arms=20, check=False)
    assert rejected.max_storage_error > RTOL_STORAGE or rejected.max_loss_factor_error > RTOL_LOSS_FACTOR


def test_a_tolerance_too_tight_for_the_data_raises():
    with pytest.raises(PronyFitError, match="phase2_diagonal"):
        prony.fit_damper_type("phase2_diagonal", "predicted", rtol_storage=0.005, rtol_loss_factor=0.01)


def test_fit_samples_outside_the_band_are_ignored():
    law = three_arm_series()
    f = np.geomspace(0.1, 300.0, 400)
    fit = fit_prony(f, law.complex_stiffness(f), n_arms=12)
    assert fit.f_check_hz.min() >= 1.0 and fit.f_check_hz.max() <= 30.0


def test_module_doctests():
    result = doctest.testmod(prony)
    assert result.attempted >= 5 and result.failed == 0
