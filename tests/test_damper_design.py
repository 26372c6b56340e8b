"""Damper design equations (report eqs. 4.24-4.44), the DYAD 606 law and its back-fit to Tables 4.10/4.4.

Reference numbers are the report's: Table 4.4 (Phase 1 longeron at 7.8 Hz), Table 4.10 (predicted
properties at 70 deg F, in dampers/bands_phase2.toml) and Table 4.12 (measured at 75 deg F).
"""

import doctest
import json
import re
import shutil
import time

import numpy as np
import pytest
from scipy.integrate import quad

from cemsim.damping import design, vem
from cemsim.damping.data import dampers_dir, load_bands
from cemsim.damping.design import (
    TUNED_SOURCE,
    compare_with_tables,
    damper_properties,
    fit_vem,
    load_damper_types,
    spring_network,
    wrap_shear_stiffness,
)
from cemsim.damping.vem import MaterialLaw, OutOfRangeError, load_vem
from cemsim.errors import CemsimError, ModelFileError

IN = 0.0254  # m
LBF = 4.4482216152605  # N
LB_IN = LBF / IN  # N/m
PSI = LBF / IN**2  # Pa
TYPES = ("phase1_longeron", "phase2_longeron", "phase2_diagonal")
#: issue 4's acceptance, written here so that the code's own tolerance (cemsim.damping.design) cannot loosen it
STIFFNESS_TOLERANCE = 0.10
LOSS_FACTOR_TOLERANCE = 0.15


@pytest.fixture(scope="module")
def law():
    return load_vem()


@pytest.fixture(scope="module")
def types():
    return load_damper_types()


def constant_law(g_storage, eta):
    """A frequency- and temperature-independent material law G* = G'(1 + i eta) (Pa)."""
    return lambda f_hz, temperature_F: np.full(np.broadcast(np.asarray(f_hz), np.asarray(temperature_F)).shape,
                                               g_storage * (1.0 + 1j * eta))


# ----------------------------------------------------------------------------------------------------
# (a) Table 4.4: the Phase 1 longeron at 7.8 Hz, and eq. 4.19
# ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("temperature_F, k_lb_in, eta", [(70.0, 212320.0, 0.224), (79.5, 175250.0, 0.170)])
def test_table_4_4_phase1_longeron_at_7_8_hz(law, types, temperature_F, k_lb_in, eta):
    k, eta_d = damper_properties(types["phase1_longeron"], law, 7.8, temperature_F)
    assert float(k) / LB_IN == pytest.approx(k_lb_in, rel=STIFFNESS_TOLERANCE)
    assert float(eta_d) == pytest.approx(eta, rel=LOSS_FACTOR_TOLERANCE)


# ----------------------------------------------------------------------------------------------------
# (b) Table 4.10 at 70 deg F
# ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", TYPES)
@pytest.mark.parametrize("band", range(6))
def test_table_4_10_reproduced_at_70_F(law, types, name, band):
    b = load_bands().bands[band]
    k_ref, eta_ref = b.properties["predicted"][name]
    k, eta = damper_properties(types[name], law, b.ref_hz, 70.0)
    assert float(k) == pytest.approx(k_ref, rel=STIFFNESS_TOLERANCE)
    assert float(eta) == pytest.approx(eta_ref, rel=LOSS_FACTOR_TOLERANCE)


def test_table_4_10_spot_values_in_lb_in(law, types):
    # independent of the band file: Table 4.10 band 3 (8 Hz), Phase 2 longeron 169.3 kip/in, eta 0.289
    k, eta = damper_properties(types["phase2_longeron"], law, 8.0, 70.0)
    assert float(k) / LB_IN == pytest.approx(169300.0, rel=STIFFNESS_TOLERANCE)
    assert float(eta) == pytest.approx(0.289, rel=LOSS_FACTOR_TOLERANCE)


def test_design_stiffens_with_frequency_and_softens_with_temperature(law, types):
    f = np.array([2.0, 4.5, 8.0, 12.5, 17.5, 25.0])
    for name in TYPES:
        k70, _ = damper_properties(types[name], law, f, 70.0)
        k79, _ = damper_properties(types[name], law, f, 79.5)
        assert np.all(np.diff(k70) > 0)
        assert np.all(k79 < k70)


def test_vectorized_over_frequency_and_temperature(law, types):
    f = np.array([1.0, 3.0, 7.8, 20.0, 45.0])
    props = damper_properties(types["phase2_diagonal"], law, f, 75.0)
    assert props.stiffness.shape == f.shape and props.loss_factor.shape == f.shape
    for i, fi in enumerate(f):
        k, eta = damper_properties(types["phase2_diagonal"], law, fi, 75.0)
        assert float(k) == pytest.approx(props.stiffness[i], rel=1e-13)
        assert float(eta) == pytest.approx(props.loss_factor[i], rel=1e-13)
    grid = damper_properties(types["phase1_longeron"], law, f[:, None], np.array([70.0, 79.5])[None, :])
    assert grid.stiffness.shape == (5, 2)


def test_damper_type_by_name_and_default_law(law, types):
    by_name = damper_properties("phase1_longeron", None, 8.0, 72.0)
    explicit = damper_properties(types["phase1_longeron"], law, 8.0, 72.0)
    assert float(by_name.stiffness) == pytest.approx(float(explicit.stiffness), rel=1e-15)


# ----------------------------------------------------------------------------------------------------
# (c) Closed-form checks of the equations
# ----------------------------------------------------------------------------------------------------
def test_eq_4_29_against_numerical_integration_of_the_shear_strain():
    # eqs. 4.24-4.28: Delta = int gamma dr, gamma = tau / G = F / (2 pi r l G); k_v = F / Delta
    g, length, r_i, r_o, force = 1.2e7, 0.028, 0.00968, 0.01026, 1.0
    delta, _ = quad(lambda r: force / (2.0 * np.pi * r * length * g), r_i, r_o, epsabs=0, epsrel=1e-13)
    assert wrap_shear_stiffness(g, length, r_i, r_o) == pytest.approx(force / delta, rel=1e-11)
    # complex modulus: k_v scales with G*
    assert wrap_shear_stiffness(g * (1 + 0.5j), length, r_i, r_o) == pytest.approx(
        (1 + 0.5j) * force / delta, rel=1e-11)


def test_eq_4_29_thin_wall_limit_is_shear_area_over_thickness_to_second_order():
    # k_v -> G 2 pi r_m l / t for t << r_m (r_m the mean radius); error ~ (t / r_m)^2 / 12
    g, length, r_m = 1.0e7, 0.03, 0.01
    ratios = np.array([0.2, 0.1, 0.05, 0.025])
    errors = [abs(wrap_shear_stiffness(g, length, r_m * (1 - x / 2), r_m * (1 + x / 2))
                  / (g * 2 * np.pi * r_m * length / (x * r_m)) - 1.0) for x in ratios]
    slope = np.polyfit(np.log(ratios), np.log(errors), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.02)
    assert errors[-1] == pytest.approx(ratios[-1] ** 2 / 12.0, rel=0.01)


def test_spring_network_against_a_hand_computation_in_inch_pounds(types):
    # The Phase 1 longeron from its file numbers, in in/lbf/psi, with eqs. 4.29-4.37 written out by hand.
    g_vem = 2000.0  # psi
    t = types["phase1_longeron"]
    e_al, g_al = 10.5e6, 4.0e6  # psi, dampers/types.toml [aluminium]
    l_c, l_v, r_vi, r_vo = 7.0, 1.100, 0.762 / 2, 0.762 / 2 + 0.023
    r_clo, r_ri, a_it = 1.25 / 2, 0.499 / 2, t.inner_tube_area / IN**2
    k_v = 2 * np.pi * g_vem * l_v / np.log(r_vo / r_vi)
    k_clv = 2 * np.pi * g_al * l_v / np.log(r_clo / r_vo)
    k_r = 2 * np.pi * g_al * l_v / np.log(r_vi / r_ri)
    k_cl = np.pi * (r_clo**2 - r_vo**2) * e_al / (l_c - 2 * l_v)
    k_dd = 1 / (2 * (1 / k_clv + 1 / k_v + 1 / k_r) + 1 / k_cl)  # eq. 4.34: series
    k_it = a_it * e_al / (l_c - 2 * l_v)
    k_ddit = k_dd + k_it  # eq. 4.36: parallel
    # eq. 4.23 from the [end_assembly] table: 175000 lb/in strut, 1.000 x 0.902 tube, E = 10.0e6 psi, 7.0 in
    k_c = np.pi / 4 * (1.0**2 - 0.902**2) * 10.0e6 / 7.0
    k_e = 1 / (0.5 * (1 / 175000.0 - 1 / k_c))
    k_eqd = 1 / (2 / k_e + 1 / k_ddit)  # eq. 4.37: series with the two ends
    s = spring_network(t, g_vem * PSI)
    for got, want in ((s.vem, k_v), (s.clamshell_on_vem, k_clv), (s.ring, k_r), (s.clamshell, k_cl),
                      (s.damping_path, k_dd), (s.inner_tube, k_it), (s.section, k_ddit), (s.end, k_e),
                      (s.strut, k_eqd)):
        assert float(got) / LB_IN == pytest.approx(want, rel=1e-9)


def test_series_and_parallel_rules_with_a_complex_vem(types):
    # eqs. 4.34, 4.36, 4.37 hold for complex springs as written: series adds compliances, parallel stiffnesses
    s = spring_network(types["phase2_diagonal"], 1.0e7 * (1 + 0.6j))
    assert complex(s.damping_path) == pytest.approx(
        1.0 / (2.0 * (1 / s.clamshell_on_vem + 1 / complex(s.vem) + 1 / s.ring) + 1 / s.clamshell), rel=1e-14)
    assert complex(s.section) == pytest.approx(complex(s.damping_path) + s.inner_tube, rel=1e-14)
    assert complex(s.strut) == pytest.approx(1.0 / (2.0 / s.end + 1.0 / complex(s.section)), rel=1e-14)


@pytest.mark.parametrize("name", TYPES)
def test_eq_4_44_agrees_with_im_over_re_of_complex_stiffness_to_first_order(types, name):
    # eq. 4.44 (strain energies of the storage network) vs Im k* / Re k* of the complex network: the
    # relative difference is O(eta^2) (slope 2 against eta).
    etas = np.array([0.4, 0.2, 0.1, 0.05, 0.025])
    differences = []
    for eta in etas:
        props = damper_properties(types[name], constant_law(2000.0 * PSI, eta), 10.0, 70.0)
        exact = props.complex_stiffness.imag / props.complex_stiffness.real
        differences.append(abs(float(props.loss_factor) / float(exact) - 1.0))
        if eta <= 0.05:
            assert float(props.loss_factor) == pytest.approx(float(exact), rel=2e-3)
    slope = np.polyfit(np.log(etas), np.log(differences), 1)[0]
    assert slope == pytest.approx(2.0, abs=0.1)


def test_vem_energy_fraction_is_the_stiffness_sensitivity(types):
    # E_sv / E_s1 of eqs. 4.38-4.43 equals (G / k_eqd) d k_eqd / d G (Rayleigh: the share of the energy
    # in a spring is its stiffness times the sensitivity of the whole to it).
    t, g, h = types["phase2_diagonal"], 1500.0 * PSI, 1e-6
    fraction = damper_properties(t, constant_law(g, 0.3), 5.0, 70.0).vem_energy_fraction
    k = [float(spring_network(t, g * (1 + s)).strut) for s in (-h, h)]
    sensitivity = (k[1] - k[0]) / (2 * h) / float(spring_network(t, g).strut)
    assert float(fraction) == pytest.approx(sensitivity, rel=1e-7)


def test_limit_of_a_rigid_vem(types):
    # k_v -> infinity: k_eqd -> (2 / k_e + 1 / (k_it + k_dd(k_v = inf)))^-1 and eta_d -> 0 like 1 / k_v
    t = types["phase2_longeron"]
    s = spring_network(t, 1.0)
    k_dd_rigid = 1.0 / (2.0 * (1 / s.clamshell_on_vem + 1 / s.ring) + 1 / s.clamshell)
    limit = 1.0 / (2.0 / s.end + 1.0 / (s.inner_tube + k_dd_rigid))
    etas = []
    for g in (1e12, 1e14, 1e16):
        k, eta = damper_properties(t, constant_law(g, 0.5), 10.0, 70.0)
        etas.append(float(eta))
    assert float(k) == pytest.approx(limit, rel=1e-8)
    assert etas[-1] < 1e-8
    assert etas[1] / etas[0] == pytest.approx(1e-2, rel=1e-3)


def test_material_law_protocol_and_closed_form_of_the_fractional_model(law):
    assert isinstance(law, MaterialLaw)
    assert isinstance(constant_law(1.0, 0.1), MaterialLaw)
    # alpha = 1, w = 1: G* = (g0 + i g_inf) / (1 + i); shift: a_T = 10^(-C (T - T_ref))
    simple = vem.FractionalDerivativeLaw(1.0e6, 1.0e8, 1.0e-2, 1.0, 70.0, 0.1)
    g = simple(1.0 / (2 * np.pi * 1.0e-2), 70.0)
    assert complex(g) == pytest.approx((1.0e6 + 1j * 1.0e8) / (1 + 1j), rel=1e-14)
    assert float(simple.shift_factor(75.0)) == pytest.approx(10 ** -0.5, rel=1e-14)
    assert complex(simple(10.0, 75.0)) == pytest.approx(complex(simple(10.0 * 10**-0.5, 70.0)), rel=1e-13)
    # limits: rubbery and glassy plateaus
    assert abs(simple.modulus(1e-9, 70.0)) == pytest.approx(1.0e6, rel=1e-6)
    assert abs(simple.modulus(1e9, 70.0)) == pytest.approx(1.0e8, rel=1e-6)


def test_fitted_vem_is_physical_over_its_range(law):
    f = np.geomspace(*law.frequency_range_hz, 40)
    for temperature in (70.0, 75.0, 79.5):
        g = law(f, temperature)
        assert np.all(np.diff(g.real) > 0)  # storage modulus rises with frequency
        assert np.all((g.imag / g.real > 0.2) & (g.imag / g.real < 1.5))
    # §4.4.5: room-temperature VEM loss factors of 0.6-1.0 in 0-30 Hz, 0.7 used for sizing
    eta = law(np.array([2.0, 25.0]), 70.0)
    assert 0.45 < float(eta[1].imag / eta[1].real) < float(eta[0].imag / eta[0].real) < 1.0


def test_doctests_of_the_damping_modules():
    for module in (vem, design):
        failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert tried > 0 and failures == 0, module.__name__


# ----------------------------------------------------------------------------------------------------
# (d) Validity range and bad data files
# ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("f_hz, temperature_F, text", [
    (8.0, 69.9, "temperature 69.9 deg F"), (8.0, 80.0, "temperature 80 deg F"),
    (0.4, 70.0, "frequency 0.4 Hz"), (60.0, 75.0, "frequency 60 Hz"), (8.0, float("nan"), "temperature nan")])
def test_out_of_range_raises_naming_value_and_range(law, types, f_hz, temperature_F, text):
    with pytest.raises(OutOfRangeError, match=re.escape(text)) as info:
        law(f_hz, temperature_F)
    assert "70-79.5 deg F" in str(info.value) or "0.5-50 Hz" in str(info.value)
    assert isinstance(info.value, CemsimError) and isinstance(info.value, ValueError)
    with pytest.raises(OutOfRangeError, match=re.escape(text)):
        damper_properties(types["phase1_longeron"], law, np.array([8.0, f_hz]), temperature_F)


def test_range_edges_are_valid(law):
    assert np.all(np.isfinite(law(np.array([0.5, 50.0]), np.array([70.0, 79.5]))))


def _copy(tmp_path, name, edit):
    text = (dampers_dir() / name).read_text(encoding="utf-8")
    new = edit(text)
    assert new != text
    path = tmp_path / name
    path.write_text(new, encoding="utf-8")
    return path


@pytest.mark.parametrize("name, edit, key", [
    ("types.toml", lambda s: s.replace('[type.phase1_longeron]\n', '[type.phase1_longeron]\nwall = 1.0\n'),
     "type.phase1_longeron.wall"),
    ("types.toml", lambda s: re.sub(r"(\[type\.phase2_longeron\][^\[]*?)^vem_thickness = .*?\n", r"\1", s,
                                    flags=re.M | re.S), "type.phase2_longeron.vem_thickness"),
    ("types.toml", lambda s: s.replace('vem_thickness = { value = 0.023, source = "report App. J: DYAD 606 .023 '
                                       'thick" }', 'vem_thickness = { value = 0.0, source = "report" }', 1),
     "type.phase1_longeron.vem_thickness.value"),
    ("types.toml", lambda s: s.replace('tube_id = { value = 0.902', 'tube_id = { value = -0.902'),
     "end_assembly.tube_id.value"),
    ("types.toml", lambda s: s.replace('hub_od = { value = 0.762, source = "report', 'hub_od = { value = 0.762, '
                                       'source = "guess'), "type.phase1_longeron.hub_od.source"),
    ("types.toml", lambda s: s.replace('[end_assembly]\n', '[end_assembly]\nnote = 1\n'), "end_assembly.note"),
    ("dyad606.toml", lambda s: s.replace('[validity]\n', '[validity]\npressure = 1\n'), "validity.pressure"),
    ("dyad606.toml", lambda s: re.sub(r"^alpha = .*\n", "", s, flags=re.M), "fractional_derivative.alpha"),
    ("dyad606.toml", lambda s: re.sub(r"^G0 = \{ value = [0-9.e+-]+", "G0 = { value = -5.0", s, flags=re.M),
     "fractional_derivative.G0.value"),
    ("dyad606.toml", lambda s: re.sub(r"^tau = \{ value = [0-9.e+-]+", 'tau = { value = "fast"', s, flags=re.M),
     "fractional_derivative.tau.value"),
])
def test_bad_data_files_raise_model_file_error_naming_file_and_key(tmp_path, name, edit, key):
    path = _copy(tmp_path, name, edit)
    loader = load_damper_types if name == "types.toml" else load_vem
    with pytest.raises(ModelFileError) as info:
        loader(path)
    assert info.value.key == key
    assert str(path) in str(info.value) and key in str(info.value)


def test_inconsistent_geometry_is_rejected(types):
    t = types["phase1_longeron"]
    with pytest.raises(ModelFileError, match="vem_length"):
        t.with_geometry(vem_length=t.constant_length / 2)
    with pytest.raises(ModelFileError, match="sleeve_od"):
        t.with_geometry(sleeve_od=t.hub_od)


# ----------------------------------------------------------------------------------------------------
# (e) The back-fit
# ----------------------------------------------------------------------------------------------------
def test_shipped_files_hold_the_fit_and_every_tuned_value_says_so(law, types):
    fit = fit_vem(law, types)
    assert fit.success
    assert fit.max_stiffness_error <= STIFFNESS_TOLERANCE and fit.max_loss_factor_error <= LOSS_FACTOR_TOLERANCE
    for name, value, _ in fit.parameters:
        if name.startswith("type."):
            _, type_name, field = name.split(".")
            start = getattr(types[type_name], field) / (IN**2 if field == "inner_tube_area" else IN)
            source = dict(types[type_name].sources)[f"type.{type_name}.{field}"]
        else:
            table, key = name.split(".")
            start = {"G0": law.g0 / PSI, "Ginf": law.g_inf / PSI, "tau": law.tau, "alpha": law.alpha,
                     "C_per_F": law.shift_slope}[key]
            source = dict(law.sources)[name]
        assert value == pytest.approx(start, rel=2e-4), name
        assert source == TUNED_SOURCE


def test_fit_from_perturbed_parameters_reaches_the_same_quality(law, types):
    reference = fit_vem(law, types)
    start_law = law.with_parameters(g0=law.g0 * 3.0, g_inf=law.g_inf * 0.6, tau=law.tau * 2.5, alpha=0.75,
                                    shift_slope=0.04)
    start_types = types
    for (name, field, _), factor in zip(design.TUNED_GEOMETRY, (1.4, 0.7, 0.8, 1.15)):
        start_types = start_types.with_type(
            start_types[name].with_geometry(**{field: getattr(types[name], field) * factor}))
    started = time.perf_counter()
    fit = fit_vem(start_law, start_types)
    assert time.perf_counter() - started < 20.0
    assert fit.max_stiffness_error <= STIFFNESS_TOLERANCE and fit.max_loss_factor_error <= LOSS_FACTOR_TOLERANCE
    assert fit.cost == pytest.approx(reference.cost, rel=1e-4)
    for (name, value, _), (_, ref, _) in zip(fit.parameters, reference.parameters):
        assert value == pytest.approx(ref, rel=1e-3), name


def test_fit_writes_tuned_values_with_provenance(tmp_path, law, types):
    vem_path = tmp_path / "dyad606.toml"
    types_path = tmp_path / "types.toml"
    shutil.copy(dampers_dir() / "dyad606.toml", vem_path)
    shutil.copy(dampers_dir() / "types.toml", types_path)
    start_law = load_vem(vem_path).with_parameters(alpha=0.7)
    fit = fit_vem(start_law, load_damper_types(types_path), write=True)
    reloaded_law, reloaded = load_vem(vem_path), load_damper_types(types_path)
    assert reloaded_law.alpha == pytest.approx(fit.law.alpha, rel=1e-5)
    assert reloaded_law.g0 == pytest.approx(fit.law.g0, rel=1e-5)
    assert dict(reloaded_law.sources)["fractional_derivative.alpha"] == TUNED_SOURCE
    assert reloaded["phase2_diagonal"].vem_length == pytest.approx(fit.types["phase2_diagonal"].vem_length,
                                                                   rel=1e-5)
    # untuned values keep their provenance
    assert dict(reloaded["phase2_diagonal"].sources)["type.phase2_diagonal.inner_tube_area"].startswith("assumed")


def test_design_follows_predicted_not_measured_diagonal(law, types):
    # Table 4.12's diagonals are stiffer: "the inner tube of the dampers as fabricated was thicker than
    # originally modeled" (§4.3.5). The design model follows Table 4.10.
    rows = compare_with_tables(70.0, law, types)["phase2_diagonal"]
    for r in rows:
        assert r["design"][0] / r["predicted"][0] == pytest.approx(1.0, abs=STIFFNESS_TOLERANCE)
        assert r["design"][0] < r["measured"][0]


# ----------------------------------------------------------------------------------------------------
# The `cemsim dampers` command
# ----------------------------------------------------------------------------------------------------
from test_cli import run  # noqa: E402  (the in-process CLI runner of the CLI tests)


def test_cli_dampers_json(capsys):
    code, out, _ = run(["dampers", "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"temperature_F", "types"} and data["temperature_F"] == 70.0
    assert list(data["types"]) == list(TYPES)
    band = data["types"]["phase2_longeron"]["bands"][0]
    assert set(band) == {"band", "ref_hz", "lo_hz", "hi_hz", "design", "predicted", "measured"}
    assert (band["band"], band["ref_hz"], band["lo_hz"], band["hi_hz"]) == (1, 2.0, 0.0, 3.0)
    assert set(band["design"]) == {"k_lb_in", "eta"}
    assert band["predicted"] == {"k_lb_in": pytest.approx(133400.0, rel=1e-12), "eta": 0.255}  # Table 4.10
    assert band["measured"] == {"k_lb_in": pytest.approx(130900.0, rel=1e-12), "eta": 0.227}  # Table 4.12
    for name in TYPES:
        assert len(data["types"][name]["bands"]) == 6
        for b in data["types"][name]["bands"]:
            assert b["design"]["k_lb_in"] == pytest.approx(b["predicted"]["k_lb_in"], rel=STIFFNESS_TOLERANCE)
            assert b["design"]["eta"] == pytest.approx(b["predicted"]["eta"], rel=LOSS_FACTOR_TOLERANCE)


def test_cli_dampers_table_and_temperature(capsys):
    code, out, _ = run(["dampers", "--temperature", "79.5"], capsys)
    assert code == 0
    assert "79.5 deg F" in out and all(name in out for name in TYPES)
    code, out, _ = run(["dampers", "--temperature", "75", "--json"], capsys)
    assert code == 0 and json.loads(out)["temperature_F"] == 75.0


@pytest.mark.parametrize("argv, text", [(["dampers", "--temperature", "85"], "temperature 85 deg F"),
                                        (["dampers", "--temperature", "60", "--json"], "temperature 60 deg F"),
                                        (["dampers", "--temperature", "warm"], "invalid float value")])
def test_cli_dampers_bad_temperature_exits_2(capsys, argv, text):
    code, out, err = run(argv, capsys)
    assert code == 2 and out == ""
    assert text in err
