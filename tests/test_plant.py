"""Tests of cemsim.plant: closed-form references first, then properties and two-route agreement."""

import numpy as np
import pytest
import scipy.linalg as sl

from cemsim.plant import (
    ModalPlant,
    SignalError,
    bessel_filter,
    pade_delay,
    plant_from_modes,
    printed_bessel_filter,
    station_rotation,
    w_transform,
    zoh_discretize,
)

G = 9.80665


@pytest.fixture(scope="module")
def cem():
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    structure = build_structure()
    return structure, solve_modes(structure)


@pytest.fixture(scope="module")
def small_plant(cem):
    return plant_from_modes(cem[1], keep_modes=[1, 7, 8, 10], velocity=True, modal_outputs=True)


def _one_mode_plant(omega, zeta, h, c_disp=0.0, c_vel=0.0, c_acc=0.0, dynamics=False):
    """A one-mode, one-thruster, one-output plant built directly (unit thruster gain)."""
    return ModalPlant(mode_numbers=np.array([1]), omega=np.array([omega]), zeta=np.array([zeta]),
                      h=np.array([[h]]), c_disp=np.array([[c_disp]]), c_vel=np.array([[c_vel]]),
                      c_acc=np.array([[c_acc]]), outputs=("accel_1",), output_kinds=("accel",),
                      thruster_gain=np.array([1.0]), thruster_break=np.array([300.0]), dynamics=dynamics)


# --- modal frequency response -------------------------------------------------------------------------
def test_single_mode_frf_is_the_analytic_resonance():
    omega, zeta, h, c = 2 * np.pi * 1.7, 0.004, 0.3, -1.9
    plant = _one_mode_plant(omega, zeta, h, c_disp=c)
    f = np.linspace(0.01, 10.0, 777)
    w = 2 * np.pi * f
    expected = h * c / (omega ** 2 - w ** 2 + 2j * zeta * omega * w)
    got = plant.frequency_response(f)["accel_1", "thruster_1"]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)
    # an accelerometer (c on xi'') is the same resonance times -w^2, with the thruster lag K s/(s + s)
    plant = _one_mode_plant(omega, zeta, h, c_acc=c, dynamics=True).with_options(delay=False)
    sensor = bessel_filter().response(f)
    got = plant.frequency_response(f)["accel_1", "thruster_1"]
    np.testing.assert_allclose(got, -w ** 2 * expected * 300.0 / (1j * w + 300.0) * sensor, rtol=1e-12, atol=0)


def test_modal_frf_equals_python_control_on_the_statespace(small_plant):
    control = pytest.importorskip("control")
    f = np.logspace(-2, np.log10(170.0), 60)
    for plant in (small_plant, small_plant.with_options(delay=False), small_plant.with_options(dynamics=False)):
        modal = plant.frequency_response(f).response
        ss = control.frequency_response(plant.to_statespace(units="si"), 2 * np.pi * f).frdata
        peak = np.abs(modal).max(axis=2, keepdims=True)
        # relative to each channel's peak (near a channel's zeros the state-space route loses digits).
        # python-control (slycot tb05ad) is the looser route: measured 3e-15 without the sensor/actuator
        # blocks and up to ~1e-8 with them, varying from run to run (3.1e-8 once in a clean CI run), so 1e-7
        # here; the tight second route is the dense solve of the same matrices below, at 1e-12
        np.testing.assert_array_less(np.abs(ss - modal), 1e-7 * (np.abs(modal) + peak))
        A, B, C, D, _ = plant.matrices()
        for k in (0, 25, 40, 59):
            dense = C @ np.linalg.solve(2j * np.pi * f[k] * np.eye(A.shape[0]) - A, B) + D
            np.testing.assert_array_less(np.abs(dense - modal[..., k]), 1e-12 * (np.abs(modal[..., k]) + peak[..., 0]))


def test_frf_is_the_sum_over_modes(small_plant):
    f = np.linspace(0.05, 12.0, 300)
    structural = [k for k, kind in enumerate(small_plant.output_kinds) if kind != "modal"]
    outputs = [small_plant.outputs[k] for k in structural]
    total = small_plant.frequency_response(f, outputs=outputs).response
    parts = sum(small_plant.with_modes([m]).frequency_response(f, outputs=outputs).response
                for m in small_plant.mode_numbers)
    np.testing.assert_allclose(parts, total, rtol=1e-10, atol=1e-12 * np.abs(total).max())


def test_velocity_output_is_the_acceleration_over_iw_without_gravity(cem):
    plant = plant_from_modes(cem[1], keep_modes=[7, 8, 9], velocity=True, dynamics=False)
    f = np.linspace(0.5, 20.0, 50)
    r = plant.frequency_response(f)
    translational = plant.replace(c_disp=np.zeros_like(plant.c_disp)).frequency_response(f)
    for j in range(1, 9):
        np.testing.assert_allclose(2j * np.pi * f * r[f"vel_{j}", "thruster_2"],
                                   translational[f"accel_{j}", "thruster_2"], rtol=1e-10, atol=1e-14)


# --- blocks ------------------------------------------------------------------------------------------
def test_bessel_filter_dc_gain_corner_and_linear_phase():
    filt = bessel_filter(100.0)
    assert filt.order == 3
    assert filt.dc_gain == pytest.approx(1.0, rel=1e-12)
    assert 20 * np.log10(abs(filt.response(100.0))) == pytest.approx(-3.0103, abs=1e-3)
    f = np.linspace(0.1, 100.0, 1000)
    w = 2 * np.pi * f
    group_delay = -np.gradient(np.unwrap(np.angle(filt.response(f))), w)
    # maximally flat group delay: within 7 % of its DC value up to the corner (2.79 ms -> 2.61 ms)
    assert np.all(np.abs(group_delay / group_delay[0] - 1) < 0.07)
    assert group_delay[0] == pytest.approx(2.794e-3, rel=1e-3)


def test_bessel_correction_against_printed_eq_2_9():
    literal = printed_bessel_filter(literal=True)
    constant = printed_bessel_filter()
    # printed numerator: zeros at -+1.609e10 rad/s (one in the RHP), net DC gain +1.00002
    assert np.sort(np.roots(np.asarray(literal.num))) == pytest.approx([-1.60919e10, 1.60919e10], rel=1e-5)
    assert literal.dc_gain == pytest.approx(1.0000192, rel=1e-6)
    f = np.linspace(0.1, 100.0, 500)
    np.testing.assert_allclose(literal.response(f), constant.response(f), rtol=1e-12)
    ratio = bessel_filter().response(f) / constant.response(f)
    assert np.max(np.abs(np.abs(ratio) - 1)) < 0.011
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 1.1


def test_pade_phase_matches_the_delay_at_low_frequency():
    T = 1 / 350
    pade = pade_delay(T)
    f = np.linspace(0.1, 20.0, 200)
    wT = 2 * np.pi * f * T
    h = pade.response(f)
    np.testing.assert_allclose(np.abs(h), 1.0, rtol=1e-12)  # all-pass
    # phase -2 atan(wT/2) = -wT + (wT)^3/12 - (wT)^5/80 + ...
    err = np.angle(h) + wT
    np.testing.assert_allclose(err, wT ** 3 / 12 - wT ** 5 / 80, rtol=1e-3, atol=1e-12)
    assert np.max(np.abs(err[f <= 10.0])) < 5e-4  # rad, below 10 Hz at 350 Hz sampling
    np.testing.assert_allclose(h, np.exp(-1j * wT), atol=5e-3)


def test_zoh_step_response_equals_the_continuous_one_at_the_samples(small_plant):
    plant = small_plant.with_modes([7, 8])
    A, B, C, D, _ = plant.matrices(inputs=["thruster_3"], outputs=["accel_3", "oss1_x"])
    T = plant.sample_period
    Ad, Bd, Cd, Dd = zoh_discretize(A, B, C, D, T)
    n_steps = 400
    x = np.zeros((A.shape[0], 1))
    y_discrete = []
    for _ in range(n_steps):
        y_discrete.append((Cd @ x + Dd)[:, 0])
        x = Ad @ x + Bd
    # continuous unit step by eigendecomposition: x(t) = V (e^{L t} - 1)/L V^-1 B
    lam, V = np.linalg.eig(A)
    z = np.linalg.solve(V, B[:, 0])
    t = T * np.arange(n_steps)
    x_c = (V @ (((np.exp(np.outer(lam, t)) - 1) / lam[:, None]) * z[:, None])).real
    y_cont = (C @ x_c + D @ np.ones((1, n_steps))).T
    np.testing.assert_allclose(np.array(y_discrete), y_cont, rtol=1e-7, atol=1e-9 * np.abs(y_cont).max())


def test_w_transform_maps_the_unit_circle_to_the_w_axis(small_plant):
    plant = small_plant.with_modes([7, 8])
    A, B, C, D, _ = plant.matrices(inputs=["thruster_1", "thruster_4"], outputs=["accel_1", "oss2_y"])
    T = plant.sample_period
    Ad, Bd, Cd, Dd = zoh_discretize(A, B, C, D, T)
    Aw, Bw, Cw, Dw = w_transform(Ad, Bd, Cd, Dd, T)
    n = A.shape[0]
    for f in (0.3, 2.0, 40.0, 150.0):
        wT = 2 * np.pi * f * T
        z = np.exp(1j * wT)
        nu = 2 / T * np.tan(wT / 2)
        g_d = Cd @ np.linalg.solve(z * np.eye(n) - Ad, Bd) + Dd
        g_w = Cw @ np.linalg.solve(1j * nu * np.eye(n) - Aw, Bw) + Dw
        np.testing.assert_allclose(g_w, g_d, rtol=1e-8, atol=1e-10 * np.abs(g_d).max())
    # the w-plane poles are the s-plane poles mapped by (2/T) tanh(s T / 2): close to them at low frequency
    s_poles = np.sort_complex(sl.eigvals(A))
    w_poles = np.sort_complex(sl.eigvals(Aw))
    np.testing.assert_allclose(np.sort_complex(2 / T * np.tanh(s_poles * T / 2)), w_poles, rtol=1e-6)


def test_statespace_domains_and_names(small_plant):
    control = pytest.importorskip("control")
    sys = small_plant.to_statespace()
    assert sys.nstates == small_plant.n_states()
    assert list(sys.input_labels) == [f"thruster_{j}" for j in range(1, 9)]
    assert "oss4_y" in sys.output_labels and "xi_7" in sys.output_labels
    z = small_plant.to_statespace("z")
    assert z.dt == pytest.approx(1 / 350)
    w = small_plant.to_statespace("w", inputs=["thruster_3"], outputs=["accel_3"])
    # at low frequency the w-domain response follows the continuous plant with the half-sample ZOH lag
    f = 0.5
    nu = 2 * 350 * np.tan(np.pi * f / 350)
    g_w = control.evalfr(w, 1j * nu)
    g_s = small_plant.frequency_response([f], ["thruster_3"], ["accel_3"]).in_report_units().response[0, 0, 0]  # in/s^2
    assert abs(g_w / (g_s * np.exp(-1j * np.pi * f / 350)) - 1) < 1e-3
    reduced = small_plant.with_options(dynamics=False).to_statespace(outputs=["accel_3"], reduce=4)
    assert reduced.nstates == 4


# --- gravity term of eq. 2.5 -------------------------------------------------------------------------
def test_point_pendulum_accelerometer_reads_the_applied_force_per_mass():
    # bob of mass m on a string of length L, mode: x = L theta, theta = theta0, mass-normalized m (L theta0)^2 = 1;
    # horizontal force on the bob, horizontal accelerometer on the bob. The specific force along the swing is
    # F/m at every frequency (tension is normal to it): the gravity term cancels the resonance exactly.
    m, L = 3.0, 2.5
    theta0 = 1 / (L * np.sqrt(m))
    h = L * theta0
    plant = _one_mode_plant(np.sqrt(G / L), 0.0, h, c_disp=G * theta0, c_acc=h)
    f = np.linspace(0.01, 5.0, 300)
    np.testing.assert_allclose(plant.frequency_response(f)["accel_1", "thruster_1"], 1 / m, rtol=1e-9)


def test_cem_lateral_pendulum_gravity_term(cem):
    structure, modes = cem
    assert modes.describe()[0] == "lateral pendulum"
    plant = plant_from_modes(modes, keep_modes=[1], dynamics=False)
    accel = structure.definition.accelerometers[1]  # accelerometer 2: lateral (y), horizontal, alpha = 0
    assert accel.mount_angle_deg == 0 and np.allclose(accel.direction, [0, 1, 0])
    row = plant.outputs.index("accel_2")
    phi = modes.phi[:, :1]
    h = phi[structure.node_dofs(accel.node)][1, 0]
    # rotation about g_hat x y = +x, from the node translations only (least squares), vs the plate's DOFs
    rot_nodes = station_rotation(structure, accel.node, phi, method="nodes")[0, 0]
    rot_plate = station_rotation(structure, accel.node, phi, method="payload")[0, 0]
    assert rot_plate == pytest.approx(rot_nodes, rel=1e-4)
    assert plant.c_acc[row, 0] == pytest.approx(h, rel=1e-12)
    assert plant.c_disp[row, 0] == pytest.approx(structure.definition.gravity * rot_nodes, rel=1e-4)
    # (the sign and size of this mode's roll part depend on the suspension model, "very sensitive" (report
    # §2.2.3, Fig. 2.22); the reading's closed form: test_point_pendulum_accelerometer_reads_the_applied_force_per_mass)


# --- names and options -------------------------------------------------------------------------------
def test_unknown_signal_names_raise_a_clear_error(small_plant):
    with pytest.raises(SignalError, match="unknown output signal 'accel_9'"):
        small_plant.frequency_response([1.0], outputs=["accel_9"])
    with pytest.raises(SignalError, match="unknown input signal 'thruster_0'"):
        small_plant.frequency_response([1.0], inputs=["thruster_0"])
    with pytest.raises(SignalError, match="oss3_x"):
        small_plant.to_statespace(outputs=["oss3_x"])
    with pytest.raises(KeyError):  # SignalError is a KeyError too
        small_plant.frequency_response([1.0], outputs=["los_x"])


def test_a_plant_needs_table_2_2s_eight_numbered_thrusters(cem):
    import dataclasses

    from cemsim.errors import CemsimError

    structure, modes = cem
    seven = dataclasses.replace(structure.definition, thrusters=structure.definition.thrusters[:7])
    with pytest.raises(CemsimError, match=r"8 thrusters of Table 2.2 numbered 1-8.*\[1, 2, 3, 4, 5, 6, 7\]"):
        plant_from_modes(dataclasses.replace(modes, structure=dataclasses.replace(structure, definition=seven)))


def test_options_and_identified_overrides(cem):
    _, modes = cem
    plant = plant_from_modes(modes, identified=True)
    assert plant.freq_hz[0] == pytest.approx(0.16) and plant.zeta[0] == pytest.approx(0.035)
    listed = {o["mode"] for o in plant.overrides}
    assert {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11} <= listed
    unlisted = [k for k in range(plant.n_modes) if k + 1 not in listed]
    np.testing.assert_allclose(plant.zeta[unlisted], 0.001)
    np.testing.assert_allclose(plant.freq_hz[unlisted], modes.freq_hz[unlisted], rtol=1e-12)
    nodyn = plant.with_options(dynamics=False)
    assert nodyn.n_states() == 2 * plant.n_modes
    assert plant.with_options(delay=False).n_states() == 2 * plant.n_modes + 8 + 8 * 3
    assert plant.n_states() == 2 * plant.n_modes + 8 + 8 * 4
    # 'nodyn' keeps the thruster gains (lb/V -> N/V): DC force of thruster 1 is 0.412 lbf/V
    assert plant.thruster_gain[0] == pytest.approx(0.412 * 4.4482216152605)
    no_gimbal = plant_from_modes(modes, keep_modes=[1, 2], gimbal=False)
    assert no_gimbal.outputs == tuple(f"accel_{j}" for j in range(1, 9))


def test_report_units(small_plant):
    r = small_plant.frequency_response([2.0], outputs=["accel_1", "oss1_x"]).in_report_units()
    si = small_plant.frequency_response([2.0], outputs=["accel_1", "oss1_x"])
    np.testing.assert_allclose(r.response[0], si.response[0] / 0.0254)
    np.testing.assert_allclose(r.response[1], si.response[1] * 180 / np.pi * 3600)


def test_cli_plant_json(capsys):
    import json

    from cemsim.cli import main

    assert main(["plant", "--ids", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["states"] == 2 * len(out["modes_kept"]) + 8 + 8 * 4
    assert out["inputs"][0] == "thruster_1" and out["outputs"][-1] == "oss4_y"
    assert out["sample_rate_hz"] == 350.0
    assert out["overrides"][0]["report_mode"] == 1 and out["overrides"][0]["freq_hz"] == 0.16
