"""H2/LQG V1.1, HAC/LAC 1.1/1.2 and HAC/PAS 1.6.1.2 (report §3.3.4, §3.4.4, §4.6.2).

Pseudo-velocity feedback puts the eq. 3.27/3.51 filters into the design plant; HAC/LAC closes the LVF loop
(Table 3.4) on it before the synthesis (Fig. 3.23); HAC/PAS designs on the passively damped plant. The
algebra is checked against the frequency responses of its parts; the designs against the report's state
counts and requirements. Acceptance points of issue 6 that our reconstruction does not meet are strict
xfails carrying the measured value.
"""

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import assert_at_least_as_good, assert_further_reduction

from cemsim.control import design_h2, h2_cost, load_h2_spec, lqg_synthesis
from cemsim.control.lvf import load_lvf_spec, pseudo_integrator
from cemsim.errors import ModelFileError
from cemsim.plant import plant_from_modes

IN = 0.0254


def _response(A, B, C, D, f_hz):
    s = 2j * np.pi * np.atleast_1d(f_hz)
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(si * np.eye(n) - A, B) + D for si in s])


def _filter(order, break_hz, zeta, f_hz):
    a, b, c = pseudo_integrator(order, break_hz, zeta)
    return _response(a, b, c, np.zeros((1, 1)), f_hz)[:, 0, 0]


# ------------------------------------------------------------------------------------------------------------
# Specification files
# ------------------------------------------------------------------------------------------------------------
def test_shipped_specs_load():
    v11 = load_h2_spec("h2-v1.1")
    assert v11.feedback == "pseudo_velocity" and v11.pseudo_integrator == (1, 0.5, 0.707)  # eq. 3.27, 0.5 Hz
    assert v11.weights["z_xi"][3] == (10.0, ())  # eq. 3.35
    hl = load_h2_spec("haclac-1.2")
    assert hl.inner_loop == "lvf-1.2" and hl.pseudo_integrator[1] == 0.8  # §3.4.4: 0.8 Hz for HAC/LAC 1.2
    pas = load_h2_spec("hacpas-1.6.1.2")
    assert pas.plant == "damped" and pas.layout == "phase2_60" and pas.weights["w_u"] == (1.7, ())  # eq. 4.45
    assert pas.weights["z_los"] == (600.0, ("f_los",))


@pytest.mark.parametrize("edit, key", [
    (lambda t: re.sub(r"\[pseudo_integrator\][^\[]*", "", t), "pseudo_integrator: missing"),
    (lambda t: t.replace('feedback = "pseudo_velocity"', 'feedback = "accel"'), "pseudo_integrator: only with"),
    (lambda t: t.replace('feedback = "pseudo_velocity"', 'feedback = "position"'), "design_model.feedback"),
    (lambda t: t.replace("break_hz = 0.5", "break_hz = -0.5"), "pseudo_integrator.break_hz: must be > 0"),
    (lambda t: t.replace("order = 1", "order = 3"), "pseudo_integrator.order"),
    (lambda t: t.replace('plant = "undamped"', 'plant = "damped"'), "design_model.layout"),
    (lambda t: t.replace('plant = "undamped"', 'plant = "damped"\nlayout = "nope"'), "no damper layout"),
    (lambda t: t + '\n[inner_loop]\nlvf = "lvf-9.9"\n', "no such controller file"),
    (lambda t: t + '\n[inner_loop]\nbogus = 1\n', "inner_loop.bogus: unknown key"),
])
def test_bad_specs_name_the_key(tmp_path, edit, key):
    text = open(load_h2_spec("h2-v1.1").file).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(text))
    with pytest.raises(ModelFileError, match=key.replace("(", r"\(")):
        load_h2_spec(bad)


def test_modal_disturbances_with_acceleration_feedback_are_refused(tmp_path):
    text = open(load_h2_spec("h2-a1.4").file).read().replace("w_xi = 0.0", "w_xi = 1.0")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ModelFileError, match="weights.w_xi: modal disturbances with acceleration feedback"):
        load_h2_spec(bad)


def test_inner_loop_needs_pseudo_velocity(tmp_path):
    text = open(load_h2_spec("h2-a1.4").file).read() + '\n[inner_loop]\nlvf = "lvf-1.1"\n'
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ModelFileError, match="inner_loop: an LVF inner loop needs feedback"):
        load_h2_spec(bad)


# ------------------------------------------------------------------------------------------------------------
# The algebra, against the frequency responses of the parts
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def designs(cem_modes):
    return {name: design_h2(name, cem_modes) for name in ("h2-v1.1", "haclac-1.1", "haclac-1.2", "hacpas-1.6.1.2")}


F_CHECK = np.array([0.05, 0.4, 1.8, 3.0, 7.0])


@pytest.mark.parametrize("name", ["h2-v1.1", "haclac-1.2"])
def test_design_plant_is_filter_times_plant_with_the_lvf_loop_closed(designs, cem_modes, name):
    c = designs[name]
    spec = load_h2_spec(name)
    G = c.synthesis.plant_ss()  # u -> v of the synthesis model
    g = _response(*(np.asarray(x, float) for x in (G.A, G.B, G.C, G.D)), F_CHECK)
    plant = plant_from_modes(cem_modes, identified=True, keep_modes=list(spec.keep_modes), dynamics=False)
    thr = [f"thruster_{i}" for i in range(1, 9)]
    acc = [f"accel_{i}" for i in range(1, 9)]
    ga = np.moveaxis(plant.frequency_response(F_CHECK, inputs=thr, outputs=acc).response, -1, 0) / IN
    gv = _filter(*spec.pseudo_integrator, F_CHECK)[:, None, None] * ga
    if spec.inner_loop:
        kl = np.diag(load_lvf_spec(spec.inner_loop).gains)
        gv = np.linalg.solve(np.eye(8)[None] + gv @ kl[None], gv)  # v = (I + G_v K_lvf)^-1 G_v u_hac
    scale = np.max(np.abs(gv), axis=(1, 2))[:, None, None]
    np.testing.assert_allclose(g / scale, gv / scale, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", ["h2-v1.1", "haclac-1.1"])
def test_implemented_controller_is_lvf_minus_hac_through_the_filters(designs, name):
    c = designs[name]
    spec = load_h2_spec(name)
    K = c.hac
    k = _response(*(np.asarray(x, float) for x in (K.A, K.B, K.C, K.D)), F_CHECK)
    kl = np.zeros((8, 8)) if spec.inner_loop is None else np.diag(load_lvf_spec(spec.inner_loop).gains)
    expected = (kl[None] - k) * _filter(*spec.pseudo_integrator, F_CHECK)[:, None, None]  # u = -C y
    C = c.statespace
    ours = _response(*(np.asarray(x, float) for x in (C.A, C.B, C.C, C.D)), F_CHECK)
    np.testing.assert_allclose(ours, expected, rtol=1e-9, atol=1e-12 * np.max(np.abs(expected)))
    assert list(C.input_labels) == [f"accel_{i}" for i in range(1, 9)]


@pytest.mark.parametrize("name", ["h2-v1.1", "haclac-1.2", "hacpas-1.6.1.2"])
def test_implemented_controller_closes_the_synthesis_loop(designs, name):
    # end to end: the implemented C (u = -C y on the raw accelerations, filters and LVF inside) closed on the
    # accelerometer design plant gives poles that are all poles of the synthesis closed loop (whose extra
    # poles are the weights' and, for pseudo-velocities, the design plant's copy of the filters)
    import control

    c = designs[name]
    plant = c.synthesis.design_plant
    thr = [f"thruster_{i}" for i in range(1, 9)]
    acc = [f"accel_{i}" for i in range(1, 9)]
    A, B, C, D, _ = plant.matrices(thr, acc)
    G = control.ss(A, B, C / IN, D / IN)
    implemented = np.linalg.eigvals(control.feedback(G, c.statespace).A)
    K = c.hac if c.hac is not None else control.ss(c.statespace.A, c.statespace.B, -c.statespace.C,
                                                   -c.statespace.D)
    synthesis = np.linalg.eigvals(control.feedback(c.synthesis.plant_ss(), K, sign=+1).A)
    for p in implemented:
        assert np.min(np.abs(synthesis - p)) <= 1e-6 * max(abs(p), 1.0), p
    assert np.max(implemented.real) < 0


def test_state_counts_as_the_report(designs):
    # HAC/LAC: 49 HAC states (18 modal + 8 filter + 23 weight states of eq. 3.56) + 8 filters = 57 (report 57);
    # HAC/PAS: 53 (report 53). V1.1: 50 + 8 = 58, one fewer than the report's 51 + 8 = 59: eqs. 3.34-3.36 and
    # the 9-mode design model account for 50 synthesis states.
    assert designs["haclac-1.1"].n_states == 57 and designs["haclac-1.2"].n_states == 57
    assert designs["hacpas-1.6.1.2"].n_states == 53
    assert designs["h2-v1.1"].n_states == 58 and designs["h2-v1.1"].hac_states == 50


@pytest.mark.parametrize("name", ["haclac-1.2", "hacpas-1.6.1.2"])
def test_two_routes_to_the_optimum(designs, name):
    c = designs[name]
    assert h2_cost(c.synthesis, lqg_synthesis(c.synthesis)) == pytest.approx(c.h2_cost, rel=1e-6, abs=0)
    assert c.is_stable()
    G = c.synthesis.plant_ss()
    import control

    K = c.hac if c.hac is not None else control.ss(c.statespace.A, c.statespace.B, -c.statespace.C,
                                                   -c.statespace.D)
    cl = control.feedback(G, K, sign=+1)  # u = K y
    assert np.max(cl.poles().real) < 0


def test_damped_design_plant_uses_table_2_3(designs):
    plant = designs["hacpas-1.6.1.2"].synthesis.design_plant
    by_report = {o["report_mode"]: o for o in plant.overrides}
    # Table 2.3 rows 1-3 on the first torsion, pitch and yaw first bending; Table 2.1 on the rigid-body modes
    assert [by_report[m]["table_2_3_mode"] for m in (7, 8, 9)] == [1, 2, 3]
    assert [by_report[m]["freq_hz"] for m in (7, 8, 9)] == [1.74, 2.29, 2.86]
    assert by_report[6]["freq_hz"] == 0.355 and by_report[6]["table_2_3_mode"] is None


# ------------------------------------------------------------------------------------------------------------
# Evaluations on the full plant (undamped; HAC/PAS on the damped plant)
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def evaluations(reproduction):
    """The printed-weight evaluations of the session's reproduction run: its section 7 builds every controller
    from its file and evaluates it with `evaluate_controller` on the same model, as `cemsim design NAME` does
    (read as attributes from results.json)."""
    results = json.loads((reproduction / "results.json").read_text())["controllers"]
    return {name: SimpleNamespace(**results[name])
            for name in ("h2-a1.4", "h2-v1.1", "haclac-1.1", "haclac-1.2", "hacpas-1.6.1.2")}


def test_reproduction_evaluations_are_the_design_evaluations(evaluations, a14_evaluation):
    """The JSON route the tests below read gives what `evaluate_controller` returns (A1.4, evaluated here too)."""
    e = evaluations["h2-a1.4"]
    assert e.rms_arcsec == pytest.approx(a14_evaluation.rms_arcsec, rel=1e-6)
    assert e.requirements == a14_evaluation.requirements
    assert e.cpot_limit == pytest.approx(a14_evaluation.cpot_limit, rel=1e-6)


@pytest.mark.parametrize("name", ["haclac-1.1", "haclac-1.2", "hacpas-1.6.1.2"])
def test_what_holds(evaluations, name):
    e = evaluations[name]
    assert e.closed_loop_stable and e.discrete_closed_loop_stable
    assert e.controller_stable and e.states <= 60
    assert max(e.rms_volts) < 10.0
    assert e.cpot_limit > 1.5


def test_hacpas_pfreq(evaluations):
    assert evaluations["hacpas-1.6.1.2"].pfreq_ok


@pytest.mark.parametrize("name", [pytest.param("haclac-1.1", marks=pytest.mark.xfail(
    strict=True, reason="HAC/LAC 1.1 +-15 % modal frequency stability: unstable when the pitch first bending "
                        "(report mode 8) moves up by 9-15 %")),
                                  "haclac-1.2"])
def test_haclac_pfreq(evaluations, name):
    assert evaluations[name].pfreq_ok


def test_hacpas_is_evaluated_on_the_damped_plant(evaluations):
    e = evaluations["hacpas-1.6.1.2"]
    assert "damped (phase2_60" in e.settings["plant"]
    # reductions are from the undamped open loop (as the report's 71 % / 87 %)
    ref = evaluations["h2-a1.4"].open_loop_arcsec
    assert e.open_loop_arcsec == pytest.approx(ref, rel=1e-5, abs=0)
    assert e.rolloff["required_from_hz"] == 5.5  # the report relaxed the ~5 Hz mode (§4.6.2), from the spec file
    assert load_h2_spec("hacpas-1.6.1.2").rolloff_from_hz == 5.5


@pytest.mark.parametrize("name", ["haclac-1.1", "haclac-1.2"])
def test_haclac_at_least_as_good_as_a14(evaluations, name):
    assert_at_least_as_good(evaluations[name], evaluations["h2-a1.4"])


def test_hacpas_further_reduction_relative_to_a14(evaluations):
    # issue 6: at least a further 20 % (x) and 35 % (y) relative to A1.4 (report: 30 % and 50 %)
    assert_further_reduction(evaluations["hacpas-1.6.1.2"], evaluations["h2-a1.4"])


def test_hacpas_reductions_beside_table_4_18(evaluations):
    # average RMS LOS reductions from the undamped open loop within 10 points of the report's prediction
    # (Table 4.18 predicted closed loop vs Table 3.1 predicted open loop: 74.0 % x, 87.4 % y)
    e = evaluations["hacpas-1.6.1.2"]
    predicted = e.report["reductions"]["predicted"]
    assert e.reduction["average_x"] == pytest.approx(predicted["average_x"], rel=0, abs=0.10)
    assert e.reduction["average_y"] == pytest.approx(predicted["average_y"], rel=0, abs=0.10)


def test_v11_closed_loop_stable(evaluations):
    assert evaluations["h2-v1.1"].closed_loop_stable


@pytest.mark.xfail(strict=True, reason="HAC/LAC 1.1 input/output sigma_min 0.464/0.454 < 0.5 (GM [-3.31, +5.42] "
                                       "dB inputs); report [-3.81, +6.95] dB")
def test_haclac_11_margins(evaluations):
    e = evaluations["haclac-1.1"]
    assert e.requirements["input_margin_sigma_min_ge_0.5"] and e.requirements["output_margin_sigma_min_ge_0.5"]


@pytest.mark.xfail(strict=True, reason="HAC/LAC 1.2 input sigma_min 0.461 < 0.5 (GM [-3.30, +5.38] dB; outputs "
                                       "0.495); report [-4.02, +7.72] dB")
def test_haclac_12_margins(evaluations):
    assert evaluations["haclac-1.2"].requirements["input_margin_sigma_min_ge_0.5"]


@pytest.mark.xfail(strict=True, reason="HAC roll-off with the LVF loop closed: HAC/LAC 1.1 -3.5 dB at 6.12 Hz "
                                       "(report mode 11; -2.7 dB at 5.68 Hz, mode 10 pitch second bending), HAC/LAC "
                                       "1.2 -2.0 dB at 6.12 Hz; report 28 / 31 dB")
@pytest.mark.parametrize("name", ["haclac-1.1", "haclac-1.2"])
def test_haclac_rolloff(evaluations, name):
    assert evaluations[name].requirements["rolloff_ge_10_db"]


@pytest.mark.xfail(strict=True, reason="HAC/PAS 1.6.1.2 on the damped plant: sigma_min 0.338 inputs / 0.378 "
                                       "outputs < 0.5; report [-3.84, +7.04] dB, 32.25 deg")
def test_hacpas_margins(evaluations):
    e = evaluations["hacpas-1.6.1.2"]
    assert e.requirements["input_margin_sigma_min_ge_0.5"] and e.requirements["output_margin_sigma_min_ge_0.5"]


@pytest.mark.xfail(strict=True, reason="HAC/PAS roll-off beyond 5.5 Hz +0.6 dB at 5.97 Hz (outputs; the damped yaw "
                                       "second bending, Table 2.3 row 5: 6.03 Hz, 4.65 %); report: met beyond 5.5 Hz")
def test_hacpas_rolloff_beyond_5_5_hz(evaluations):
    assert evaluations["hacpas-1.6.1.2"].requirements["rolloff_ge_10_db"]
