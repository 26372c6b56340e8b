"""Modal strain energy damping (eq. 4.19), banded analysis (§4.3.5) and the exact complex-mode check."""

import numpy as np
import pytest

from cemsim.damping.complex_modes import exact_damping
from cemsim.damping.data import Band, BandTable, load_bands, load_layout
from cemsim.damping.mse import BandProperties, ConstantProperties, added_damping, banded_mse
from cemsim.errors import ModelFileError
from cemsim.structure import build_structure, model_from_dict

M1, M2, K1, K2 = 2.0, 1.0, 3.0e4, 1.0e4  # kg, N/m


def two_dof(tmp_layout):
    """Ground node G (held by very stiff ground springs), A on k1 from G, B on k2 from A, along x."""
    stiff = 1.0e14
    raw = {
        "model": {"name": "two_dof", "units": {"length": "m", "force": "N", "mass": "kg"}, "gravity": 0.0},
        "member_class": {"k1": {"stiffness": K1, "mass": 1e-12}, "k2": {"stiffness": K2, "mass": 1e-12}},
        "node": [{"name": "G", "xyz": [0, 0, 0], "mass": 1.0}, {"name": "A", "xyz": [1, 0, 0], "mass": M1},
                 {"name": "B", "xyz": [2, 0, 0], "mass": M2}],
        "member": [{"id": 1, "group": "k1", "class": "k1", "nodes": ["G", "A"]},
                   {"id": 2, "group": "k2", "class": "k2", "nodes": ["A", "B"]}],
        "ground_spring": [{"id": 10, "node": "G", "stiffness": [stiff, stiff, stiff]},
                          {"id": 11, "node": "A", "stiffness": [0.0, stiff, stiff]},
                          {"id": 12, "node": "B", "stiffness": [0.0, stiff, stiff]}],
    }
    return build_structure(model_from_dict(raw, "<two_dof>"))


def one_band(hi=1e4):
    return BandTable((Band(1, 1.0, 0.0, hi, {}),), "test", "<test>")


def layout_file(tmp_path, groups):
    text = '[layout]\nname = "t"\n' + "".join(f'[[group]]\nids = [{a}, {b}]\ntype = "{t}"\n' for a, b, t in groups)
    path = tmp_path / "layout.toml"
    path.write_text(text)
    return load_layout(path)


def analytic(k1, k2):
    """Complex eigenvalues of [[k1 + k2, -k2], [-k2, k2]] phi = lambda diag(m1, m2) phi."""
    a, b, c = M1 * M2, -(M1 * k2 + M2 * (k1 + k2)), k1 * k2
    disc = np.sqrt(b * b - 4 * a * c + 0j)
    return np.sort_complex(np.array([(-b - disc) / (2 * a), (-b + disc) / (2 * a)]))


def elastic_modes(s):
    return [r for r in s.rows if r["freq_hz"] < 1000.0]


def test_table_4_4_arithmetic():
    assert 100 * added_damping(0.224, 0.238) == pytest.approx(2.7, abs=0.05)  # 70 deg F
    assert 100 * added_damping(0.170, 0.271) == pytest.approx(2.3, abs=0.05)  # 79.5 deg F


def test_two_dof_exact_solver_matches_closed_form(tmp_path):
    eta = 0.3
    structure = two_dof(None)
    layout = layout_file(tmp_path, [(2, 2, "d")])
    props = ConstantProperties({"d": (K2, eta)})
    result = banded_mse(structure, layout, one_band(), props, fmax=1000.0)
    rows = elastic_modes(result)
    assert len(rows) == 2
    exact = exact_damping(structure, result, props, indices=[r["index"] for r in rows], tolerance=1e-12)
    lam = analytic(K1, K2 * (1 + 1j * eta))
    np.testing.assert_allclose(exact.freq_hz, np.sqrt(lam.real) / (2 * np.pi), rtol=1e-9)
    np.testing.assert_allclose(exact.damping_pct, 100 * lam.imag / (2 * lam.real), rtol=1e-9)


def test_two_dof_mse_is_exact_for_proportional_damping(tmp_path):
    # every spring with the same loss factor: K* = K (1 + i eta), lambda = omega^2 (1 + i eta), zeta = eta / 2
    eta = 0.2
    structure = two_dof(None)
    layout = layout_file(tmp_path, [(1, 1, "a"), (2, 2, "b")])
    props = ConstantProperties({"a": (K1, eta), "b": (K2, eta)})
    result = banded_mse(structure, layout, one_band(), props, fmax=1000.0)
    rows = elastic_modes(result)
    mse = np.array([r["added_damping_pct"] for r in rows])
    exact = exact_damping(structure, result, props, indices=[r["index"] for r in rows]).damping_pct
    np.testing.assert_allclose(mse, 100 * eta / 2, rtol=1e-6)
    np.testing.assert_allclose(exact, 100 * eta / 2, rtol=1e-6)


def test_two_dof_mse_first_order_accurate_for_light_nonproportional_damping(tmp_path):
    structure = two_dof(None)
    layout = layout_file(tmp_path, [(2, 2, "d")])
    errors = []
    for eta in (0.02, 0.04, 0.08):
        props = ConstantProperties({"d": (K2, eta)})
        result = banded_mse(structure, layout, one_band(), props, fmax=1000.0)
        rows = elastic_modes(result)
        mse = np.array([r["added_damping_pct"] for r in rows])
        lam = analytic(K1, K2 * (1 + 1j * eta))
        exact = 100 * lam.imag / (2 * lam.real)
        errors.append(np.max(np.abs(mse / exact - 1)))
    # MSE is the first-order perturbation of Im(lambda), which has no eta^2 term: its relative error goes as
    # eta^2 (measured slope 2.00; a first-order error in the formula would give 1)
    slope = np.polyfit(np.log([0.02, 0.04, 0.08]), np.log(errors), 1)[0]
    assert errors[0] < 1e-3 and slope > 1.8


@pytest.fixture(scope="module")
def cem_mse():
    structure = build_structure()
    bands = load_bands()
    props = BandProperties(bands, "measured")
    result = banded_mse(structure, load_layout("phase2_60"), bands, props)
    return structure, result, props


def test_banded_analysis_keeps_every_mode_once(cem_mse):
    structure, result, _ = cem_mse
    from cemsim.modal import solve_modes

    undamped = solve_modes(structure)
    # one system mode per physical mode: as many as the undamped model has (dampers shift little)
    assert abs(len(result.rows) - len(undamped)) <= 2
    freqs = result.freq_hz
    assert np.all(np.diff(freqs) >= 0)
    for row in result.rows:
        band = next(b for b in load_bands().bands if b.number == row["band"])
        assert band.lo_hz - 0.05 * band.hi_hz <= row["freq_hz"] < band.hi_hz * 1.05
    # band-internal numbering restarts at 1 in each band, as Table 4.13
    for number in {r["band"] for r in result.rows}:
        nums = [r["number"] for r in result.rows if r["band"] == number]
        assert nums == list(range(1, len(nums) + 1))


def test_suspension_modes_take_almost_no_damping(cem_mse):
    _, result, _ = cem_mse
    assert np.all(result.added_damping_pct[:5] < 0.1)  # Table 4.13: 0.00 % for modes 1-5


def test_exact_check_within_ten_percent_below_five_percent(cem_mse):
    structure, result, props = cem_mse
    exact = exact_damping(structure, result, props)
    mse = result.added_damping_pct
    # MSE is the first-order perturbation: valid where the dampers couple a mode weakly to the others, i.e.
    # |phi_i^T K_I phi_j| / |omega_i^2 - omega_j^2| small. Two pairs are strongly coupled (measured 0.55: the
    # 12.31 / 12.44 Hz truss modes among the cable modes, exact 0.09 / 1.26 % against MSE 0.30 / 1.06 %, as a
    # dense complex eigensolve gives too; 0.40: the 25.4-25.5 Hz pair); the others are below 0.13 and held to 10 %.
    from cemsim.structure.assembly import axial_stiffness_matrix

    f = result.freq_hz
    phi = np.column_stack([result.mode_shape(r) for r in result.rows])
    lam = (2 * np.pi * f) ** 2
    coupling = np.zeros(f.size)
    for i in range(f.size):
        k_eta = np.array([np.prod(props.at_frequency(t, f[i])) for t in result.damper_types])
        c = phi.T @ (axial_stiffness_matrix(structure.layout, structure.xyz, result.damper_index, k_eta) @ phi[:, i])
        apart = np.abs(lam - lam[i])
        apart[i] = np.inf
        coupling[i] = np.max(np.abs(c) / apart)
    light = (mse > 0.3) & (mse < 5.0) & exact.resolved & (coupling < 0.3)
    assert light.sum() >= 10
    np.testing.assert_array_less(np.abs(exact.damping_pct[light] / mse[light] - 1.0), 0.10)
    np.testing.assert_allclose(exact.freq_hz[light], result.freq_hz[light], rtol=0.03)
    # one complex mode per MSE mode, also in the 12.3-12.4 Hz cluster of cable modes beside two damped truss
    # modes, where an inverse iteration from a real shift gave the 0.09 % mode for both; each resolved mode has its
    # own eigenvalue, and at most one mode (a mixture) stays unresolved
    lam = exact.eigenvalues[exact.resolved]
    gaps = np.abs(lam[:, None] - lam[None, :]) / np.abs(lam)[:, None] + np.eye(lam.size)
    assert gaps.min() > 1e-7
    assert (~exact.resolved).sum() <= 1


def test_fast_band_stiffness_swap_matches_a_full_rebuild():
    structure = build_structure()
    layout = load_layout("phase2_60")
    from cemsim.damping.mse import damper_members

    idx, _ = damper_members(structure, layout)
    k = structure.layout.member_stiffness.copy()
    k[idx] *= 0.7
    # a rebuild finds the (slightly sagged) static state of the softer dampers in exudyn; the fast path moves
    # the nominal static state there by one Newton step (StructuralModel.with_member_stiffness)
    from cemsim.modal import solve_modes

    fast = solve_modes(structure.with_member_stiffness(idx, k[idx]))
    full = solve_modes(build_structure(structure.definition, member_stiffness=k))
    n = min(len(fast), len(full))
    np.testing.assert_allclose(fast.freq_hz[:n], full.freq_hz[:n], rtol=3e-4)
    # the one-step static update is what brings it there: without it the swap keeps the nominal static state
    frozen = solve_modes(structure.with_member_stiffness(idx, k[idx], static_update=False))
    m = min(n, len(frozen))
    error_updated = np.max(np.abs(fast.freq_hz[:m] / full.freq_hz[:m] - 1))
    error_frozen = np.max(np.abs(frozen.freq_hz[:m] / full.freq_hz[:m] - 1))
    assert error_updated < 0.5 * error_frozen, (error_updated, error_frozen)


@pytest.mark.parametrize("groups, message", [
    ([(1, 2, "phase2_longeron"), (99999, 99999, "phase2_longeron")], "member 99999"),
    ([(1551, 1551, "phase2_longeron")], "cable"),
    ([(45, 48, "no_such_type")], "undefined damper type"),
])
def test_bad_layout_is_rejected_naming_the_item(tmp_path, groups, message):
    structure = build_structure()
    bands = load_bands()
    with pytest.raises(ModelFileError, match=message):
        banded_mse(structure, layout_file(tmp_path, groups), bands, BandProperties(bands, "measured"))


@pytest.mark.parametrize("change, message", [
    ("lo_hz = 3.0\nhi_hz = 6.0", "overlap"),
    ("lo_hz = 3.5\nhi_hz = 6.0", "gap"),
])
def test_bands_that_overlap_or_leave_gaps_are_rejected(tmp_path, change, message):
    from cemsim.damping.data import dampers_dir

    text = (dampers_dir() / "bands_phase2.toml").read_text()
    band3 = "lo_hz = 6.0\nhi_hz = 10.0"
    assert band3 in text
    text = text.replace("lo_hz = 3.0\nhi_hz = 6.0", "lo_hz = 3.0\nhi_hz = 6.5" if message == "overlap" else
                        "lo_hz = 3.0\nhi_hz = 5.5")
    path = tmp_path / "bands.toml"
    path.write_text(text)
    with pytest.raises(ModelFileError, match=message):
        load_bands(path)
