"""Requirements report of a controller (report §3.1.2, §3.3.4): closed forms of the loop machinery, then the
CEM H2/LQG A1.4 design evaluated on the full plant beside the report (Tables 3.2, 3.7; CPOT 1.7).

Acceptance points of issue 6 that the A1.4 evaluation does not meet are strict xfails whose reason carries
the measured value (measured with this repository's model; the numbers are in the evaluation's output).
"""

import json

import control
import numpy as np
import pytest

from cemsim.analysis import closed_loop_modal_damping
from cemsim.cli import main
from cemsim.control.evaluate import DOMINANT_MODES, KEYS, close_loop_matrices, gain_limit


# ------------------------------------------------------------------------------------------------------------
# Closed forms: one mode with velocity feedback
# ------------------------------------------------------------------------------------------------------------
def velocity_plant(omega, zeta, b, delay_s=None):
    """x'' + 2 zeta omega x' + omega^2 x = b u, y = x' (optionally through the Pade (1 - s tau)/(1 + s tau))."""
    G = control.ss([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]], [[0.0], [b]], [[0.0, 1.0]], [[0.0]])
    if delay_s is not None:
        tau = delay_s / 2
        G = control.series(G, control.ss(control.tf([-tau, 1.0], [tau, 1.0])))
    return tuple(np.asarray(x, float) for x in (G.A, G.B, G.C, G.D))


def static_gain(g):
    """u = -g y as a controller with one decoupled, stable dummy state."""
    return np.array([[-1e3]]), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[g]])


def test_velocity_feedback_damping_closed_form():
    # s^2 + (2 zeta omega + g b) s + omega^2: zeta_cl = zeta + g b / (2 omega)
    omega, zeta, b, g = 2 * np.pi * 1.8, 0.003, 0.7, 2.0
    A = close_loop_matrices(velocity_plant(omega, zeta, b), static_gain(g), 1)[0]
    modes = closed_loop_modal_damping(A, [omega], modal_states=[[0, 1]])
    assert modes.zeta_closed[0] == pytest.approx(zeta + g * b / (2 * omega), rel=1e-10, abs=0)
    assert modes.omega_closed[0] == pytest.approx(omega, rel=1e-10, abs=0)


def test_gain_multiplier_with_pade_delay_closed_form():
    # undamped mode, velocity feedback K = k g b through (1 - s tau)/(1 + s tau):
    # tau s^3 + (1 - K tau) s^2 + (omega^2 tau + K) s + omega^2; Routh: K < (1 - tau^2 omega^2) / tau
    omega, b, g, T = 2 * np.pi * 3.0, 0.5, 300.0, 1 / 350
    tau = T / 2
    plant = velocity_plant(omega, 0.0, b, T)
    expected = (1 - tau ** 2 * omega ** 2) / tau / (g * b)

    def stable(k):
        return np.max(np.linalg.eigvals(close_loop_matrices(plant, static_gain(g), 1, k)[0]).real) < 0

    assert 1 < expected < 10
    assert gain_limit(stable, k_max=10.0, step=0.05, tol=1e-6) == pytest.approx(expected, rel=1e-5, abs=0)


def test_close_loop_matrices_is_the_feedback_formula():
    # the d -> z and d -> u blocks agree with python-control's feedback on a random 2x2 plant
    rng = np.random.default_rng(3)
    G = control.rss(6, 3, 2, strictly_proper=True)  # outputs [y1, y2, z]
    K = control.rss(4, 2, 2)
    K = control.ss(K.A - 5 * np.eye(4), K.B, K.C, 0.3 * rng.standard_normal((2, 2)))
    A, B, C, D = close_loop_matrices((G.A, G.B, G.C, G.D), (K.A, K.B, K.C, K.D), 2, 1.3)
    # v = u + d, u = -1.3 K y  ->  d -> v is (I + 1.3 K G_y)^-1, z = G_z v, u = v - d
    for f in (0.3, 2.0, 7.0):
        s = 2j * np.pi * f
        g, k = G(s), K(s)
        v = np.linalg.inv(np.eye(2) + 1.3 * k @ g[:2])
        ours = control.ss(A, B, C, D)(s)
        np.testing.assert_allclose(ours[:1], g[2:] @ v, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(ours[1:], v - np.eye(2), rtol=1e-8, atol=1e-10)


# ------------------------------------------------------------------------------------------------------------
# The CEM H2/LQG A1.4 design on the full evaluation plant
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def a14(a14_evaluation):
    return a14_evaluation


def test_a14_result_has_the_issue_fields(a14):
    d = json.loads(json.dumps(a14.as_dict()))
    for key in ("states", "margins", "rolloff_db", "pfreq_ok", "cpot_limit", "rms_arcsec", "rms_volts",
                "closed_loop_damping_pct", "requirements"):
        assert key in d
    for loc in ("input", "output"):
        assert set(d["margins"][loc]) >= {"sigma_min", "gain_db", "phase_deg"}
        assert len(d["margins"][loc]["gain_db"]) == 2
    assert set(d["rms_arcsec"]) == set(KEYS)
    assert len(d["rms_volts"]) == 8
    assert set(d["closed_loop_damping_pct"]) >= {"7", "8", "9", "10", "11", "20", "21", "22"}
    assert d["report"]["predicted_closed_loop"]["oss1x"] == 80.76  # Table 3.2, beside ours


def test_a14_what_holds(a14):
    assert a14.closed_loop_stable and a14.discrete_closed_loop_stable
    assert a14.states <= 60
    assert a14.controller_stable
    assert a14.pfreq_ok  # report modes 1-11, +-15 % one at a time
    assert max(a14.rms_volts) < 10.0
    assert a14.cpot_limit > 1.5  # the report's limit cycle: 1.7
    assert a14.cpot_limit_discrete == pytest.approx(a14.cpot_limit, rel=0.05, abs=0)
    assert a14.reduction["average_x"] >= 0.45  # issue 6: accept >= 45 % (x)


def test_a14_first_three_elastic_modes_above_5_percent(a14):
    assert all(a14.closed_loop_damping_pct[m] > 5.0 for m in ("7", "8", "9"))


def test_a14_keeps_the_variance_of_the_modes_it_leaves_undamped(a14):
    """Table 3.7: A1.4 damps report modes 7-9 to 5-15 % and leaves 10 and 20 at their open-loop 0.2-0.5 %. The
    LOS variance each mode carries (its share of the variance times the mean square) says the same: 7-9 lose more
    than 90 % of theirs, 10 and 20 keep theirs; the shares partition each output's variance."""
    ol, cl = a14.los_mode_shares["open_loop"], a14.los_mode_shares["closed_loop"]

    def variance(shares, rms, k, mode):
        return shares[k][mode] * rms[k] ** 2

    for k in cl:
        assert sum(cl[k].values()) == pytest.approx(1.0, abs=1e-9) and sum(ol[k].values()) == pytest.approx(1.0)
    for k, mode in (("oss1x", "7"), ("oss4x", "7"), ("oss4x", "9"), ("oss1y", "8"), ("oss4y", "8")):
        assert variance(cl, a14.rms_arcsec, k, mode) < 0.1 * variance(ol, a14.open_loop_arcsec, k, mode), (k, mode)
    for k, mode in (("oss1y", "10"), ("oss1y", "20"), ("oss4y", "10")):
        assert variance(cl, a14.rms_arcsec, k, mode) == pytest.approx(variance(ol, a14.open_loop_arcsec, k, mode),
                                                                      rel=0.15), (k, mode)


@pytest.mark.parametrize("mode", [
    pytest.param(str(m), marks=pytest.mark.xfail(
        strict=True, reason="yaw first bending/torsion (report mode 9) closed-loop damping 10.8 % vs Table 3.7's "
                            "7.6 %")) if m == 9 else str(m) for m in DOMINANT_MODES])
def test_a14_closed_loop_damping_within_2_points_of_table_3_7(a14, mode):
    ref = a14.report["closed_loop_damping_pct"][mode]
    assert a14.closed_loop_damping_pct[mode] == pytest.approx(ref, rel=0, abs=2.0), mode


def test_a14_output_margin_requirement(a14):
    assert a14.requirements["output_margin_sigma_min_ge_0.5"]


@pytest.mark.xfail(strict=True, reason="input margin sigma_min(I + CG) = 0.430 (GM [-3.11, +4.89] dB, PM 24.9 deg) "
                                       "< 0.5 at 1.71 Hz; report [-3.83, +7.03] dB, 32.22 deg")
def test_a14_input_margin_requirement(a14):
    assert a14.requirements["input_margin_sigma_min_ge_0.5"]


@pytest.mark.xfail(strict=True, reason="roll-off margin +1.5 dB (outputs, at 5.67 Hz: report mode 10 pitch second "
                                       "bending, Table 2.1 ID 0.26 %; inputs +3.6 dB at 6.11 Hz); report 20 dB")
def test_a14_rolloff_requirement(a14):
    assert a14.requirements["rolloff_ge_10_db"]


@pytest.mark.xfail(strict=True, reason="average RMS LOS reduction y = 59.5 % < 60 % (x 62.3 %); report 75 % / 60 %. "
                                       "OSS #1 y falls by only 52 %: report modes 10 and 20, undamped by A1.4 "
                                       "(Table 3.7), leave ~40 arc-sec there against the report's 19 closed loop; "
                                       "58.4-59.8 % with any tuned parameter moved by 10 % (cemsim sensitivity)")
def test_a14_los_reduction_y(a14):
    assert a14.reduction["average_y"] >= 0.60


@pytest.mark.xfail(strict=True, reason="CPOT gain limit 2.33 (continuous loop) is above the "
                                       "report's observed 1.7-1.9")
def test_a14_cpot_in_report_range(a14):
    assert 1.6 <= a14.cpot_limit <= 2.0


# ------------------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------------------
def test_design_cli_bad_input(tmp_path, capsys):
    assert main(["design", "h2-nope"]) == 2
    assert "no such controller file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nbogus = 1\n")
    assert main(["design", str(bad)]) == 2
    assert "controller.bogus: unknown key" in capsys.readouterr().err
    assert main(["design", "h2-a1.4", "--save", str(tmp_path / "a14.txt")]) == 2  # simulate reads .npz only
    assert "give a .npz path" in capsys.readouterr().err


def test_design_cli_json_and_save(tmp_path, capsys):
    path = tmp_path / "a14.npz"
    assert main(["design", "h2_a1_4", "--json", "--save", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["states"] == 60 and len(out["rms_volts"]) == 8
    saved = np.load(path)
    assert saved["A"].shape == (60, 60) and float(saved["dt"]) == pytest.approx(1 / 350, rel=1e-12, abs=0)
    assert list(saved["inputs"]) == [f"accel_{i}" for i in range(1, 9)]
    assert list(saved["outputs"]) == [f"thruster_{i}" for i in range(1, 9)]


def test_a_plant_sampled_at_another_rate_than_the_controller_is_refused(a14_controller, cem_modes):
    from cemsim.control.evaluate import evaluate_controller, evaluation_plant
    from cemsim.errors import CemsimError

    plant = evaluation_plant(cem_modes).with_options(sample_rate_hz=200.0)
    with pytest.raises(CemsimError, match="runs at 350 Hz but the evaluation plant is sampled at 200 Hz"):
        evaluate_controller(a14_controller, plant=plant, intensity=0.2)
