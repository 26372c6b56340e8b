"""Local velocity feedback LAC (report §3.4.2/§3.4.4, eqs. 3.50-3.53, Table 3.4): closed forms on one collocated
mode, the spec loader, and LVF 1.1 / 1.2 evaluated on the full CEM plant beside the report.

Report statements that do not hold with this repository's model are strict xfails carrying the measured value.
"""

import math

import numpy as np
import pytest

from cemsim.control.evaluate import IN, close_loop_matrices, evaluate_controller
from cemsim.control.lvf import (
    REPORT_LVF,
    TABLE_3_7_HACLAC_1_2,
    load_lvf_spec,
    lvf_controller,
    pseudo_integrator,
)
from cemsim.errors import ModelFileError

# ------------------------------------------------------------------------------------------------------------
# Closed forms: one mode, collocated thruster/accelerometer (a = h xi'', force h u)
# ------------------------------------------------------------------------------------------------------------
OMEGA, ZETA0, H, GAIN = 2 * np.pi * 1.8, 0.003, 0.5, 0.4


def accel_plant(omega=OMEGA, zeta=ZETA0, h=H):
    """xi'' + 2 zeta omega xi' + omega^2 xi = h u,  a = h xi'' (with the feedthrough h^2 u)."""
    A = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    B = np.array([[0.0], [h]])
    C = h * A[1:2]
    D = np.array([[h * h]])
    return A, B, C, D


def single_loop(order, break_hz, g=GAIN, zeta_i=0.707):
    a, b, c = pseudo_integrator(order, break_hz, zeta_i)
    return a, b, g * c, np.zeros((1, 1))


def mode_root(eigs, omega=OMEGA):
    """The closed-loop root nearest the structural mode (upper half plane)."""
    eigs = np.asarray(eigs)
    upper = eigs[eigs.imag > 0]
    return upper[np.argmin(np.abs(np.abs(upper) - omega))]


def zeta_of(root):
    return -root.real / abs(root)


def test_ideal_integrator_damping_closed_form():
    # v = integral of a = h xi': s^2 + (2 zeta omega + g h^2) s + omega^2 (and a pole at 0)
    ideal = (np.zeros((1, 1)), np.ones((1, 1)), np.array([[GAIN]]), np.zeros((1, 1)))
    eigs = np.linalg.eigvals(close_loop_matrices(accel_plant(), ideal, 1)[0])
    assert zeta_of(mode_root(eigs)) == pytest.approx(ZETA0 + GAIN * H ** 2 / (2 * OMEGA), rel=1e-10, abs=0)
    assert np.min(np.abs(eigs)) == pytest.approx(0.0, rel=0, abs=1e-9)


@pytest.mark.parametrize("break_hz", [0.03, 0.6, 0.8])
def test_first_order_pseudo_integrator_cubic(break_hz):
    # eq. 3.51: (s + w_I)(s^2 + 2 zeta omega s + omega^2) + g h^2 s^2 = 0
    w = 2 * np.pi * break_hz
    cubic = [1.0, w + 2 * ZETA0 * OMEGA + GAIN * H ** 2, OMEGA ** 2 + 2 * ZETA0 * OMEGA * w, w * OMEGA ** 2]
    expected = mode_root(np.roots(cubic))
    eigs = np.linalg.eigvals(close_loop_matrices(accel_plant(), single_loop(1, break_hz), 1)[0])
    assert np.sort_complex(eigs) == pytest.approx(np.sort_complex(np.roots(cubic)), rel=1e-9, abs=1e-12)
    assert mode_root(eigs) == pytest.approx(expected, rel=1e-10, abs=0)
    ideal = ZETA0 + GAIN * H ** 2 / (2 * OMEGA)
    assert ZETA0 < zeta_of(expected) < ideal  # the washout costs damping, never all of it


def test_second_order_pseudo_integrator_quartic():
    # eq. 3.53 (s of the middle term restored): (s^2 + 2 zI w s + w^2)(s^2 + 2 zeta omega s + omega^2) + g h^2 s^3
    w, zi = 2 * np.pi * 0.6, 0.707
    quartic = np.polyadd(np.polymul([1.0, 2 * zi * w, w * w], [1.0, 2 * ZETA0 * OMEGA, OMEGA ** 2]),
                         [GAIN * H ** 2, 0.0, 0.0, 0.0])
    eigs = np.linalg.eigvals(close_loop_matrices(accel_plant(), single_loop(2, 0.6, zeta_i=zi), 1)[0])
    assert np.sort_complex(eigs) == pytest.approx(np.sort_complex(np.roots(quartic)), rel=1e-9, abs=1e-12)
    assert ZETA0 < zeta_of(mode_root(eigs)) < ZETA0 + GAIN * H ** 2 / (2 * OMEGA)


@pytest.mark.parametrize("order", [1, 2])
def test_washout_to_zero_recovers_ideal_velocity_feedback(order):
    eigs = np.linalg.eigvals(close_loop_matrices(accel_plant(), single_loop(order, 1e-7), 1)[0])
    assert zeta_of(mode_root(eigs)) == pytest.approx(ZETA0 + GAIN * H ** 2 / (2 * OMEGA), rel=1e-6, abs=0)


@pytest.mark.parametrize("order", [1, 2])
def test_controller_is_diagonal_gain_times_pseudo_integrator(order):
    spec = load_lvf_spec("lvf-1.2").with_pseudo_integrator(order, 0.8)
    K = lvf_controller(spec)
    assert K.n_states == 8 * order and K.is_stable()
    assert list(K.statespace.input_labels) == [f"accel_{i}" for i in range(1, 9)]
    assert list(K.statespace.output_labels) == [f"thruster_{i}" for i in range(1, 9)]
    f = np.array([0.05, 0.8, 3.0, 20.0])
    s = 2j * np.pi * f
    w = 2 * np.pi * 0.8
    F = 1 / (s + w) if order == 1 else s / (s ** 2 + 2 * 0.707 * w * s + w ** 2)
    resp = np.stack([K.statespace(x) for x in s], axis=-1)  # (out, in, freq)
    expected = np.einsum("i,ij,f->ijf", np.asarray(spec.gains), np.eye(8), F)
    assert resp == pytest.approx(expected, rel=1e-10, abs=1e-14)
    assert K.discrete.dt == pytest.approx(1 / 350, rel=1e-12, abs=0)


# ------------------------------------------------------------------------------------------------------------
# Loader
# ------------------------------------------------------------------------------------------------------------
def test_shipped_specs_carry_table_3_4():
    s11, s12 = load_lvf_spec("lvf_1_1"), load_lvf_spec("lvf-1.2")
    assert s11.gains == (0.18661, 0.46938, 0.20798, 0.67587, 0.81016, 0.0, 0.34957, 0.14429)
    assert s12.gains == (0.66041, 0.53823, 0.85381, 0.73593, 1.13340, 1.48720, 0.38864, 0.71314)
    assert s11.gains_source == s12.gains_source == "report Table 3.4"
    assert (s11.order, s11.break_hz, s11.zeta) == (2, 0.03, 0.707)
    assert (s11.flown().order, s11.flown().break_hz, s12.flown().break_hz) == (1, 0.6, 0.8)


@pytest.mark.parametrize("old, new, key", [
    ("[implementation]", "[implementation]\nrate = 1", "implementation.rate"),
    ("[controller]", "colour = 1\n[controller]", "colour"),
    ("[gains]", "[gains]\ncolour = 1", "gains.colour"),
    ("order = 2 ", "order = 3 ", "pseudo_integrator.order"),
    ("break_hz = 0.03 ", "break_hz = -0.03 ", "pseudo_integrator.break_hz"),
    ('units = "V/(in/s)"', 'units = "V/(m/s)"', "gains.units"),
    ("0.14429]", "]", "gains.values"),
    ("0.34957", "-0.3", "gains.values[6]"),
    ('kind = "lvf"', 'kind = "h2"', "controller.kind"),
])
def test_loader_rejects_bad_input_naming_the_key(tmp_path, old, new, key):
    text = load_lvf_spec("lvf-1.1").file
    with open(text) as fh:
        src = fh.read()
    assert old in src
    bad = tmp_path / "bad_lvf.toml"
    bad.write_text(src.replace(old, new, 1))
    with pytest.raises(ModelFileError) as info:
        load_lvf_spec(bad)
    assert info.value.key == key and str(bad) in str(info.value)


def test_loader_unknown_name():
    with pytest.raises(ModelFileError, match="no such controller file"):
        load_lvf_spec("lvf-9.9")


# ------------------------------------------------------------------------------------------------------------
# The CEM: LVF 1.1 (design filter, as the brief calls it) and the flown first-order variants
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cem(cem_structure, cem_modes):
    return cem_structure, cem_modes


@pytest.fixture(scope="module")
def lvf11(cem):
    structure, modes = cem
    return evaluate_controller(lvf_controller(load_lvf_spec("lvf_1_1")), structure, modes=modes)


@pytest.fixture(scope="module")
def flown(cem):
    structure, modes = cem
    return {name: evaluate_controller(lvf_controller(load_lvf_spec(name).flown()), structure, modes=modes)
            for name in ("lvf-1.1", "lvf-1.2")}


def _damping_table(ev, plant_zeta):
    lines = [f"{'mode':<5} {'OL %':>5} {'CL Hz':>6} {'CL %':>6} {'T3.7 HAC/LAC1.2 %':>18}"]
    for k, z in ev.closed_loop_damping_pct.items():
        lines.append(f"{k:<5} {plant_zeta[k]:5.2f} {ev.closed_loop_frequency_hz[k]:6.2f} {z:6.2f} "
                     f"{TABLE_3_7_HACLAC_1_2[k][1]:18.1f}")
    return "\n".join(lines)


@pytest.fixture(scope="module")
def open_loop_zeta_pct(cem):
    from cemsim.plant import plant_from_modes

    plant = plant_from_modes(cem[1], identified=True)
    pos = {int(m): k for k, m in enumerate(plant.mode_numbers)}
    return {str(int(o["report_mode"])): 100 * float(plant.zeta[pos[int(o["mode"])]])
            for o in plant.overrides if int(o["mode"]) in pos}


def test_lvf_1_1_closed_loop_stable(lvf11, open_loop_zeta_pct):
    print(f"\nLVF 1.1 (eq. 3.53, 0.03 Hz): abscissa {lvf11.spectral_abscissa:.4g} 1/s\n"
          + _damping_table(lvf11, open_loop_zeta_pct))
    assert lvf11.states == 16 and lvf11.controller_stable
    assert lvf11.closed_loop_stable and lvf11.spectral_abscissa < 0
    assert lvf11.discrete_closed_loop_stable
    assert max(lvf11.rms_volts) < 10.0
    # velocity feedback adds damping to every dominant elastic mode (mode 23 has no match in this plant)
    for k, z in lvf11.closed_loop_damping_pct.items():
        assert z >= open_loop_zeta_pct[k] - 0.01, k


@pytest.mark.parametrize("name", ["lvf-1.1", "lvf-1.2"])
def test_flown_lvf_margins_match_report(flown, name):
    # §3.4.4: minimum margins at the rigid-body roll mode; reproduced with the flown first-order washout
    ev, ref = flown[name], REPORT_LVF[name]
    m = ev.margins["input"]
    print(f"\n{name} flown: gain {m['gain_db']} dB, phase {m['phase_deg']:.2f} deg at {m['freq_hz']:.3f} Hz; "
          f"report {ref['margins_gain_db']} dB, {ref['margins_phase_deg']} deg at {ref['margin_freq_hz']} Hz")
    assert ev.closed_loop_stable
    assert m["gain_db"] == pytest.approx(ref["margins_gain_db"], rel=0, abs=1.5)
    assert m["phase_deg"] == pytest.approx(ref["margins_phase_deg"], rel=0, abs=3.5)
    # the requirement [-3.52, +6.02] dB / 28.96 deg: LVF 1.1 meets it, LVF 1.2 (as in the report) does not
    report_meets = ref["margins_phase_deg"] >= 28.96
    assert (m["sigma_min"] >= 0.5) == report_meets


@pytest.mark.parametrize("name", ["lvf-1.1", "lvf-1.2"])
def test_flown_lvf_margin_frequency_matches_report(flown, name):
    assert flown[name].margins["input"]["freq_hz"] == pytest.approx(REPORT_LVF[name]["margin_freq_hz"], rel=0.05,
                                                                    abs=0)


def test_flown_lvf_1_2_damps_modes_above_hac_bandwidth(flown, open_loop_zeta_pct):
    # §3.4.4: above 4 Hz the LAC raises the damping "by a factor of 2 to 3"
    ev = flown["lvf-1.2"]
    print("\nLVF 1.2 flown (eq. 3.51, 0.8 Hz)\n" + _damping_table(ev, open_loop_zeta_pct))
    for k in ("10", "11", "20", "22"):
        assert ev.closed_loop_damping_pct[k] >= 2 * open_loop_zeta_pct[k], k


@pytest.mark.parametrize("k", ["10", "11", pytest.param("20", marks=pytest.mark.xfail(
    strict=True, reason="LVF 1.2 flown damps the laser tower/main truss mode (report mode 20) to 1.88 %, more than "
                        "Table 3.7's HAC/LAC 1.2 1.3 % (+-0.5)")), "22"])
def test_flown_lvf_1_2_damping_beside_table_3_7(flown, k):
    # (measured: modes 10, 11, 22 at 1.01 / 0.71 / 0.60 % against 0.8 / 0.8 / 0.5 %)
    ev = flown["lvf-1.2"]
    assert ev.closed_loop_damping_pct[k] == pytest.approx(TABLE_3_7_HACLAC_1_2[k][1], rel=0, abs=0.5), k


def test_flown_lvf_1_2_damps_second_torsion(flown, open_loop_zeta_pct):
    assert flown["lvf-1.2"].closed_loop_damping_pct["21"] >= 2 * open_loop_zeta_pct["21"]


@pytest.mark.xfail(strict=True, reason="report §3.4.4: the analysis predicted LVF 1.2 stable; with the design "
                   "filter (eq. 3.53, 0.03 Hz) measured abscissa +0.443 1/s (real poles 0.443 and 0.057 rad/s: a "
                   "low-frequency divergence, like the rigid-body instability the test showed)")
def test_lvf_1_2_design_filter_stable(cem):
    from cemsim.plant import plant_from_modes

    K = lvf_controller(load_lvf_spec("lvf-1.2")).statespace
    plant = plant_from_modes(cem[1], identified=True)
    A, B, C, D, _ = plant.matrices(list(K.output_labels), list(K.input_labels))
    Kmat = tuple(np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    Acl = close_loop_matrices((A, B, C / IN, D / IN), Kmat, 8)[0]
    abscissa = float(np.max(np.linalg.eigvals(Acl).real))
    print(f"\nLVF 1.2 design filter: abscissa {abscissa:.4g} 1/s")
    assert math.isfinite(abscissa) and abscissa < 0


# ------------------------------------------------------------------------------------------------------------
# The LAC requirement set (report §3.4.2, §3.4.4): what an LVF inner loop is held to
# ------------------------------------------------------------------------------------------------------------
def test_lvf_is_held_to_the_lac_requirements(lvf11, flown):
    for ev in (lvf11, *flown.values()):
        assert ev.role == "lac"
        assert set(ev.requirements) == {"elastic_modes_stable", "controller_stable", "states_le_60"}
        assert all(ev.requirements.values()), (ev.name, ev.requirements)
    # margins and roll-off are still computed and reported: LVF 1.1's roll-off is negative (direct gain
    # feedback; the HAC carries the roll-off, §3.4.4)
    assert math.isfinite(lvf11.rolloff_db) and lvf11.rolloff_db < 10.0
    assert "LAC requirements" in lvf11.summary()


def test_lac_elastic_stability_tells_a_rigid_body_divergence_from_an_elastic_one(cem, open_loop_zeta_pct):
    # the LVF 1.2 design filter (eq. 3.53, 0.03 Hz) diverges at 0.44 rad/s (rigid-body/suspension: allowed of
    # a LAC, §3.4.2); a gain of the wrong sign destabilizes the elastic modes, which the LAC set must catch
    structure, modes = cem
    spec = load_lvf_spec("lvf-1.2")
    ev = evaluate_controller(lvf_controller(spec), structure, modes=modes, pfreq_modes=(7,), cpot_max=1.0)
    assert not ev.closed_loop_stable and ev.requirements["elastic_modes_stable"]
    assert ev.spectral_abscissa > 0 > ev.elastic_abscissa
    # and its elastic modes are damped, which is what a LAC is for (the matching works on the unstable loop too)
    for k in ("7", "8", "9", "20"):
        assert ev.closed_loop_damping_pct[k] >= 2 * open_loop_zeta_pct[k], k
    import dataclasses

    import control

    def positive_feedback(sys):
        return control.ss(sys.A, sys.B, -sys.C, -sys.D, sys.dt, inputs=list(sys.input_labels),
                          outputs=list(sys.output_labels))

    lac = lvf_controller(spec)
    flipped = dataclasses.replace(lac, statespace=positive_feedback(lac.statespace),
                                  discrete=positive_feedback(lac.discrete))
    bad = evaluate_controller(flipped, structure, modes=modes, pfreq_modes=(7,), cpot_max=1.0)
    assert bad.elastic_abscissa > 0 and not bad.requirements["elastic_modes_stable"]


def test_an_h2_specification_given_as_an_lvf_one_is_named_by_its_kind():
    from cemsim.control.h2 import load_h2_spec
    from cemsim.control.lvf import load_lvf_spec
    from cemsim.errors import ModelFileError

    with pytest.raises(ModelFileError, match=r"haclac_1_2.toml: controller.kind: must be 'lvf' .* got 'h2'"):
        load_lvf_spec("haclac-1.2")
    with pytest.raises(ModelFileError, match=r"lvf_1_1.toml: controller.kind: only 'h2' .* got 'lvf'"):
        load_h2_spec("lvf-1.1")
