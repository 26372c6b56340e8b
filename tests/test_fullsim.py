"""Full exudyn model vs reduced modal model in the time domain (cemsim.fullsim).

Acceptance (relative RMS error of the difference below 10 Hz, 4 s of band-limited random forcing, 1 N RMS
per thruster, 0-10 Hz): LOS rotations within 2 %, every accelerometer within 15 %. Why these numbers
(measured with examples/fullsim_crosscheck.py --measure and the fullsim.DEFAULT_STEPS_PER_SAMPLE note):
two errors remain in the accelerometers. (1) Modal truncation: they also see the quasi-static part of the
modes above 30 Hz that the reduced model leaves out; against the finest full run (1 s, h = 1/11200 s) the
worst channel goes 12.4 % -> 5.8 % -> 3.4 % with the modes below 30, 60, 120 Hz. (2) The integrator: in
the same 1 s window h = 1/2800 s is within 15.4 % (worst channel, median 4.6 %) of h = 1/11200 s, and
1/5600 s (the default) within 5.6 %. Both are broadband errors of roughly constant size while the resonant
response grows, so their relative value falls with the window length (10 s at the default step: worst
accelerometer 3.4 % open loop, 4.7 % closed loop with LVF 1.1, against 12.4 % in 1 s). In this 4 s window,
closed loop with LVF 1.1, the worst accelerometer is 10.2 % against
the 30 Hz model and 4.8 % against the 120 Hz one (15.1 % and 9.8 % at h = 1/2800 s). The frequency-domain
cross-check (tests/test_crosscheck.py) sees the same truncation as its 3 % residual.
"""

import numpy as np
import pytest

from cemsim import fullsim as fs
from cemsim.control.lvf import load_lvf_spec, lvf_controller
from cemsim.errors import CemsimError

DURATION_S = 4.0
LOS_RTOL = 0.02
ACCEL_RTOL = 0.15


@pytest.fixture(scope="module")
def structure(cem_structure):
    return cem_structure


@pytest.fixture(scope="module")
def forces():
    return fs.band_limited_forces(int(DURATION_S * fs.SAMPLE_RATE_HZ), band_hz=10.0, rms_n=1.0, seed=3)


@pytest.fixture(scope="module")
def full_model(structure):
    return fs.FullModel(structure, fs.DEFAULT_STIFFNESS_DAMPING)


@pytest.fixture(scope="module")
def lvf():
    return fs.si_controller(lvf_controller(load_lvf_spec("lvf-1.1").flown()))


@pytest.fixture(scope="module")
def open_loop(structure, forces, full_model, cem_modes):
    return (fs.simulate_full(structure, forces, full_model=full_model),
            fs.simulate_modal(structure, forces, modes=cem_modes))


@pytest.fixture(scope="module")
def closed_loop(structure, forces, full_model, cem_modes, lvf):
    return (fs.simulate_full(structure, forces, controller=lvf, full_model=full_model),
            fs.simulate_modal(structure, forces, controller=lvf, modes=cem_modes))


def _check(errors):
    los = {k: v for k, v in errors.items() if k.startswith("oss")}
    acc = {k: v for k, v in errors.items() if k.startswith("accel")}
    assert len(los) == 6 and len(acc) == 8
    assert max(los.values()) < LOS_RTOL, los
    assert max(acc.values()) < ACCEL_RTOL, acc


@pytest.mark.parametrize("case", ["open_loop", "closed_loop"])
def test_full_and_modal_models_agree_below_10_hz(case, request):
    full, modal = request.getfixturevalue(case)
    assert full.output_names == fs.DEFAULT_OUTPUTS and full.outputs.shape == modal.outputs.shape
    assert np.all(np.isfinite(full.outputs))
    _check(fs.compare(full, modal, band_hz=10.0))


def test_closed_loop_feedback_is_the_same_in_both_models(closed_loop, open_loop, lvf):
    full, modal = closed_loop
    # the applied forces (commands + delayed LVF feedback) agree: the loop convention is the same
    feedback_full = full.forces - open_loop[0].forces
    feedback_modal = modal.forces - open_loop[1].forces
    assert np.sqrt(np.mean(feedback_modal ** 2)) > 0.02  # N: the feedback is not negligible
    np.testing.assert_allclose(feedback_full, feedback_modal, rtol=0, atol=0.1 * np.abs(feedback_modal).max())
    # one-sample delay: the first sample carries no feedback, the second does
    np.testing.assert_array_equal(feedback_full[0], 0.0)
    assert np.any(feedback_full[1] != 0.0)
    # and the loop is the one of the discrete controller on the full model's own accelerometers
    A, B, C, D, _ = lvf
    x = np.zeros(A.shape[0])
    expected = np.zeros_like(feedback_full)
    y = full.outputs[:, :8]
    for k in range(y.shape[0] - 1):
        expected[k + 1] = -(C @ x + D @ y[k])
        x = A @ x + B @ y[k]
    np.testing.assert_allclose(feedback_full, expected, rtol=1e-10, atol=1e-12)


def test_error_shrinks_with_the_modes_kept(structure, forces, open_loop):
    full, modal30 = open_loop
    modal120 = fs.simulate_modal(structure, forces, fmax_hz=120.0)
    e30, e120 = fs.compare(full, modal30), fs.compare(full, modal120)
    acc = [k for k in e30 if k.startswith("accel")]
    assert modal120.info["n_modes"] > modal30.info["n_modes"]
    assert np.mean([e120[k] for k in acc]) < 0.9 * np.mean([e30[k] for k in acc])


@pytest.fixture(scope="module")
def exudyn_damping(full_model):
    return full_model.linearized_damping()


def test_dashpots_linearize_to_beta_times_the_elastic_stiffness(structure, exudyn_damping):
    # exudyn's own linearized damping matrix against cemsim's D = beta K_e (the modal model's damping)
    expected = fs.DEFAULT_STIFFNESS_DAMPING * structure.K_e.toarray()
    np.testing.assert_allclose(exudyn_damping, expected, rtol=0, atol=1e-6 * np.abs(expected).max())


def test_modal_damping_is_the_projection_of_exudyns_damping(structure, cem_modes, exudyn_damping):
    zeta = fs.modal_damping(structure, cem_modes, fs.DEFAULT_STIFFNESS_DAMPING)
    phi = cem_modes.phi
    projected = np.einsum("ik,ik->k", phi, exudyn_damping @ phi) / (2 * np.sqrt(cem_modes.omega2))
    np.testing.assert_allclose(zeta, projected, rtol=1e-5, atol=1e-9)
    # zeta = (beta omega / 2) x (elastic share of the strain energy): ~1 for the main truss modes 7-10
    # (first torsion .. second bending), ~0 for the pendulum modes whose stiffness is geometric
    share = zeta / (fs.DEFAULT_STIFFNESS_DAMPING * np.sqrt(cem_modes.omega2) / 2)
    np.testing.assert_allclose(share[6:10], 1.0, atol=0.05)
    assert np.all(share[:3] < 0.05)


def test_static_state_stays_at_rest_without_input(structure, full_model, forces):
    quiet = fs.simulate_full(structure, np.zeros((70, 8)), full_model=full_model, steps_per_sample=2)
    driven = fs.simulate_full(structure, forces[:70], full_model=full_model, steps_per_sample=2)
    acc = slice(0, 8)
    assert np.abs(quiet.outputs[:, acc]).max() < 1e-3 * np.abs(driven.outputs[:, acc]).max()


def test_zoh_modal_model_matches_the_continuous_modal_response_at_the_samples(structure, cem_modes):
    # a force step held from t_1 on: the modal simulator's LOS samples against scipy's continuous step response
    import scipy.signal as ss

    from cemsim.plant.build import plant_from_modes

    n = 200
    u = np.zeros((n, 8))
    u[1:, 2] = 1.0
    modal = fs.simulate_modal(structure, u, modes=cem_modes, outputs=["oss1_x", "accel_3"])
    zeta = fs.modal_damping(structure, cem_modes)
    plant = plant_from_modes(cem_modes, zeta=zeta, dynamics=False, delay=False)
    t = np.arange(n - 1) / fs.SAMPLE_RATE_HZ  # sample k >= 1 sees the step that began at t_1 for (k - 1) T
    for name in ("oss1_x", "accel_3"):
        A, B, C, D = plant.structural_matrices(inputs=["thruster_3"], outputs=[name])
        _, y = ss.step((A, B, C, D), T=t)
        got = modal[name][1:]
        # left limit: at t_1^- the step has not acted yet (the accelerometer's jump D is not in that sample)
        assert got[0] == 0.0
        np.testing.assert_allclose(got[1:], y[1:], rtol=0, atol=1e-6 * np.abs(y).max())


@pytest.mark.parametrize("kwargs, word", [
    ({"commands": np.zeros((10, 7))}, "commands"),
    ({"commands": np.zeros(10)}, "commands"),
    ({"commands": np.full((10, 8), np.nan)}, "commands"),
    ({"commands": [["a"] * 8] * 3}, "commands"),
    ({"sample_rate_hz": 0.0}, "sample_rate_hz"),
    ({"sample_rate_hz": float("inf")}, "sample_rate_hz"),
    ({"sample_rate_hz": "fast"}, "sample_rate_hz"),
    ({"steps_per_sample": 0}, "steps_per_sample"),
    ({"steps_per_sample": 2.5}, "steps_per_sample"),
    ({"outputs": ["accel_9"]}, "outputs"),
    ({"controller": (np.zeros((1, 1)), np.zeros((1, 8)), np.zeros((8, 1)), np.zeros((8, 8)), 0.01)}, "dt"),
    ({"controller": (np.zeros((1, 1)), np.zeros((1, 3)), np.zeros((8, 1)), np.zeros((8, 8)), 1 / 350)},
     "controller"),
])
@pytest.mark.parametrize("simulate", [fs.simulate_full, fs.simulate_modal])
def test_bad_input_raises_a_cemsim_error_naming_the_argument(structure, simulate, kwargs, word):
    if simulate is fs.simulate_modal and "steps_per_sample" in kwargs:
        pytest.skip("the modal simulator has no integrator step")
    args = {"commands": np.zeros((10, 8)), **kwargs}
    commands = args.pop("commands")
    with pytest.raises(CemsimError, match=word):
        simulate(structure, commands, **args)
