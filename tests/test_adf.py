"""The viscoelastic damper struts as elements of the time-domain models (issue 14, item 1).

Four element checks, each against an independent route:

a. the exudyn ADF strut element's complex stiffness from a simulated harmonic elongation against its Prony series
   (the integrator's error, measured 2-4e-4 at h = 1/5600 s) and against the band data (within the fit's own residual);
b. the damped full exudyn model's FRF peaks against the direct complex-stiffness solves of cemsim.crosscheck (the
   Prony law: the same physics by cemsim's own assembly; the band data: within 2 % where the data exist);
c. the reduced ADF model's poles against the exact complex modes of cemsim.damping.complex_modes evaluated at the pole
   with the same law (within 2 % in damping for the resolved modes; measured < 0.1 %);
d. the damped full model against the reduced ADF model in time, with the metric and tolerances of the undamped
   cross-check (tests/test_fullsim.py: LOS 2 %, accelerometers 15 %).
And the plant: form="mse" is unchanged, form="adf" gives a coupled state space whose frequency response equals the
elimination of its arm states, and runs through the controller analyses.
"""

import numpy as np
import pytest

from cemsim import fullsim as fs
from cemsim.damping.adf import PronyProperties, prony_dampers
from cemsim.damping.prony import PronyError, band_target
from cemsim.errors import CemsimError

REPORT_MODES_IDX = (7, 8, 10, 20, 21, 23)  # 1-based system modes of cem_phase2 that carry report modes 7-23


@pytest.fixture(scope="module")
def structure(cem_structure):
    return cem_structure


@pytest.fixture(scope="module")
def dampers(structure):
    return prony_dampers(structure, "phase2_60", "measured")


@pytest.fixture(scope="module")
def adf(structure, dampers):
    from cemsim.plant.build import damped_plant

    return damped_plant(structure, "phase2_60", form="adf", dampers=dampers)


@pytest.fixture(scope="module")
def full_model(structure, dampers):
    return fs.FullModel(structure, fs.DEFAULT_STIFFNESS_DAMPING, dampers=dampers)


# a. ----------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("f_hz", [2.0, 8.0, 25.0])
def test_strut_element_complex_stiffness_from_a_harmonic_elongation(dampers, f_hz):
    from cemsim.structure.exudyn_dynamics import strut_complex_stiffness

    kind = "phase2_diagonal"
    series = dampers.series[kind]
    fit = dampers.fits[kind]
    k = strut_complex_stiffness(series, f_hz, cycles=6, settle_s=1.0)
    ref = complex(series.complex_stiffness(f_hz))
    # the element is the series, up to the integrator (2-4e-4 measured)
    assert k.real == pytest.approx(ref.real, rel=1e-3)
    assert k.imag / k.real == pytest.approx(ref.imag / ref.real, rel=1.5e-3)
    # and the band data within the fit's own residual (plus the integrator's)
    target = complex(band_target(kind, "measured")(np.array([f_hz]))[0])
    assert abs(k.real / target.real - 1) <= fit.max_storage_error + 1e-3
    eta, eta_t = k.imag / k.real, target.imag / target.real
    assert abs(eta / eta_t - 1) <= fit.max_loss_factor_error + 1.5e-3


# b. ----------------------------------------------------------------------------------------------------------
def test_damped_full_model_frf_peaks_match_the_direct_complex_stiffness_solve(structure, dampers, full_model, adf):
    from cemsim.crosscheck import damped_full_crosscheck

    plant = fs.adf_modal_plant(structure, dampers)
    check = damped_full_crosscheck(structure, dampers, modes=(8, 10, 20, 22), full_model=full_model, plant=plant)
    assert len(check.peaks) == 8
    for p in check.peaks:
        assert p["error_vs_prony_pct"] < 0.01, p   # two assemblies of one model
        assert p["freq_hz"] >= 2.0  # inside the band data (the first reference frequency is 2 Hz)
        assert p["error_vs_bands_pct"] < 2.0, p
        assert abs(p["peak_freq_full_hz"] / p["peak_freq_bands_hz"] - 1) < 0.005, p


# c. ----------------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_adf_reduced_poles_match_the_exact_complex_modes(structure, dampers, adf):
    from cemsim.damping.complex_modes import exact_damping
    from cemsim.damping.data import load_bands, load_layout
    from cemsim.damping.mse import banded_mse

    props = PronyProperties(dampers)
    mse = banded_mse(structure, load_layout("phase2_60"), load_bands(), props)
    exact = exact_damping(structure, mse, props, indices=REPORT_MODES_IDX)
    base = 100 * 0.001  # the plant's 0.1 % inherent damping on every mode, small: the poles' added part is compared
    poles = -adf.zeta * adf.omega + 1j * adf.omega * np.sqrt(1 - adf.zeta ** 2)
    for k, mode in enumerate(REPORT_MODES_IDX):
        assert exact.resolved[k]
        lam = 1j * np.sqrt(exact.eigenvalues[k])
        j = int(np.argmin(np.abs(poles - lam)))
        assert abs(adf.freq_hz[j] / exact.freq_hz[k] - 1) < 0.002, mode
        assert 100 * adf.zeta[j] - base == pytest.approx(exact.damping_pct[k], rel=0.02, abs=0.01), mode


def test_adf_plant_response_is_its_state_space(adf):
    import control

    p = adf.with_options(dynamics=False)
    f = np.array([1.7, 2.2, 5.0, 9.4, 12.4])
    A, B, C, D = p.structural_matrices(inputs=["thruster_1", "thruster_5"], outputs=["accel_3", "oss1_x"])
    sys = control.ss(A, B, C, D)
    g_ss = sys(2j * np.pi * f)
    g = p.structural_response(f, inputs=["thruster_1", "thruster_5"], outputs=["accel_3", "oss1_x"])
    np.testing.assert_allclose(g, g_ss, rtol=1e-7, atol=1e-12 * np.abs(g_ss).max())
    assert p.n_states() == 2 * p.n_modes + p.n_internal and p.form == "adf"


def test_plant_form_is_checked(structure):
    from cemsim.plant.build import damped_plant

    with pytest.raises(CemsimError, match="form"):
        damped_plant(structure, "phase2_60", form="nope")
    with pytest.raises(CemsimError, match="identified"):
        damped_plant(structure, "phase2_60", form="adf", identified=True)


def test_adf_plant_frequency_perturbation_and_mode_selection(adf):
    moved = adf.with_frequencies(freq_hz=adf.freq_hz * 1.1)
    assert np.allclose(moved.freq_hz[6:11] / adf.freq_hz[6:11], 1.1, rtol=5e-3)  # first order: 0.1-0.35 %
    assert np.allclose(moved.zeta[6:11], adf.zeta[6:11], rtol=0.03)
    sub = adf.with_modes([7, 8, 9])
    assert sub.n_modes == 3 and sub.n_internal == adf.n_internal
    with pytest.raises(CemsimError, match="struts"):
        adf.with_frequencies(zeta=adf.zeta * 2)


def test_band_source_refuses_another_temperature_and_design_fits(structure):
    with pytest.raises(PronyError, match="75"):
        prony_dampers(structure, "phase2_60", "measured", temperature_F=70.0)
    design = prony_dampers(structure, "phase1_tower12", "design", temperature_F=72.0)
    assert len(design) == 12 and design.temperature_F == 72.0
    assert all(f.within_tolerance for f in design.fits.values())


# d. ----------------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_damped_full_model_and_adf_reduced_model_agree_in_time(structure, dampers, full_model):
    forces = fs.band_limited_forces(int(2.0 * fs.SAMPLE_RATE_HZ), band_hz=10.0, rms_n=1.0, seed=1)
    full = fs.simulate_full(structure, forces, full_model=full_model, dampers=dampers)
    reduced = fs.simulate_modal(structure, forces, dampers=dampers)
    errors = fs.compare(full, reduced, band_hz=10.0)
    los = [v for k, v in errors.items() if k.startswith("oss")]
    acc = [v for k, v in errors.items() if k.startswith("accel")]
    assert max(los) < 0.02, errors
    assert max(acc) < 0.15, errors
    assert full.info["internal_coordinates"] == dampers.n_internal and reduced.info["form"] == "adf"
