"""H2/LQG synthesis (report §3.3): closed forms, two routes, assumption checks, weights, the CEM A1.4 design."""

import control
import numpy as np
import pytest

from cemsim.control import (
    REPORT_FILTERS,
    SynthesisError,
    WeightError,
    check_weight,
    closed_loop,
    design_h2,
    h2_cost,
    h2_synthesis,
    load_h2_spec,
    lqg_synthesis,
    second_order_rolloff,
)
from cemsim.errors import ModelFileError


def generalized(A, B1, B2, C1, C2, D11, D12, D21, D22):
    B = np.hstack([B1, B2])
    C = np.vstack([C1, C2])
    D = np.block([[D11, D12], [D21, D22]])
    return control.ss(A, B, C, D)


def first_order_plant(a=1.0, q=2.0, r=0.5, v=0.3):
    """x' = a x + w1 + u, z = [sqrt(q) x; sqrt(r) u], y = x + sqrt(v) w2 (unstable for a > 0)."""
    A = np.array([[a]])
    B1, B2 = np.array([[1.0, 0.0]]), np.array([[1.0]])
    C1, C2 = np.array([[np.sqrt(q)], [0.0]]), np.array([[1.0]])
    D12, D21 = np.array([[0.0], [np.sqrt(r)]]), np.array([[0.0, np.sqrt(v)]])
    return generalized(A, B1, B2, C1, C2, np.zeros((2, 2)), D12, D21, np.zeros((1, 1)))


def test_first_order_lqg_closed_form():
    a, q, r, v = 1.0, 2.0, 0.5, 0.3
    P = first_order_plant(a, q, r, v)
    # scalar Riccati: X = r (a + sqrt(a^2 + q/r)), Y = v (a + sqrt(a^2 + 1/v)); J = q Y + X^2/r * Y'...
    X = r * (a + np.sqrt(a ** 2 + q / r))
    Y = v * (a + np.sqrt(a ** 2 + 1.0 / v))
    F, L = -X / r, -Y / v
    # J = trace(B1^T X B1) + trace(F^T R F Y) (H2 separation: ||.||^2 = tr(B1'XB1) + tr(R F Y F'))
    J = X * 1.0 + r * F ** 2 * Y
    K = h2_synthesis(P, 1, 1)
    assert h2_cost(P, K, 1, 1) ** 2 == pytest.approx(J, rel=1e-9, abs=0)
    # controller realization: pole a + F + L, gain -L F
    assert K.poles()[0].real == pytest.approx(a + F + L, rel=1e-9, abs=0)
    assert float(K.dcgain()) == pytest.approx(-L * F / (-(a + F + L)), rel=1e-9, abs=0)


def random_plant(seed=3, n=4, nw=3, nz=3, nu=2, ny=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)  # stable
    B1, B2 = rng.standard_normal((n, nw)), rng.standard_normal((n, nu))
    C1, C2 = rng.standard_normal((nz, n)), rng.standard_normal((ny, n))
    D12 = np.vstack([np.zeros((nz - nu, nu)), np.eye(nu)]) + 0.1 * rng.standard_normal((nz, nu))
    D21 = np.hstack([np.zeros((ny, nw - ny)), np.eye(ny)]) + 0.1 * rng.standard_normal((ny, nw))
    D22 = 0.3 * rng.standard_normal((ny, nu))
    return generalized(A, B1, B2, C1, C2, np.zeros((nz, nw)), D12, D21, D22)


def test_h2syn_equals_two_riccati_on_random_plant():
    P = random_plant()
    K1, K2 = h2_synthesis(P, 2, 2), lqg_synthesis(P, 2, 2)
    j1, j2 = h2_cost(P, K1, 2, 2), h2_cost(P, K2, 2, 2)
    assert np.isfinite(j1) and j1 == pytest.approx(j2, rel=1e-6, abs=0)
    assert np.max(closed_loop(P, K1, 2, 2).poles().real) < 0
    # any other stabilizing controller costs more (perturb the optimum)
    K3 = control.ss(K1.A, K1.B, 1.05 * K1.C, K1.D)
    assert h2_cost(P, K3, 2, 2) > j1


def parts(P):
    return [np.array(m, float) for m in (P.A, P.B, P.C, P.D)]


@pytest.mark.parametrize("case, message", [
    ("D12", "D12 (z <- u) has rank 0 < ncon = 1"),
    ("D21", "D21 (y <- w) has rank 0 < nmeas = 1"),
    ("D11", "D11 != 0"),
    ("uncontrollable", "(A, B2) is not stabilizable"),
    ("undetectable", "(C2, A) is not detectable"),
    ("axis", "invariant zero on the imaginary axis"),
    ("discrete", "P is discrete"),
])
def test_violations_raise_synthesis_error(case, message):
    A, B, C, D = parts(first_order_plant())
    if case == "D12":
        D[1, 2] = 0.0
    elif case == "D21":
        D[2, 1] = 0.0
    elif case == "D11":
        D[0, 0] = 1.0
    elif case in ("uncontrollable", "undetectable"):
        # add an unstable mode x2' = x2 (+ w1), not reached by u / not seen by y
        A = np.array([[1.0, 0.0], [0.0, 1.0]])
        B = np.vstack([B, [1.0, 0.0, 0.0 if case == "uncontrollable" else 1.0]])
        C = np.hstack([C, [[1.0], [0.0], [0.0 if case == "undetectable" else 1.0]]])
    elif case == "axis":
        A = np.array([[0.0]])  # marginal mode not penalized in z
        C[0, 0] = 0.0
    P = control.ss(A, B, C, D, 0.01 if case == "discrete" else 0)
    with pytest.raises(SynthesisError) as info:
        h2_synthesis(P, 1, 1)
    assert message in str(info.value)


def test_report_filters_properties():
    for name, f in REPORT_FILTERS.items():
        assert float(f.dcgain()) == pytest.approx(1.0, rel=1e-12, abs=0), name
        assert np.all(f.poles().real < 0), name
        assert len(f.num[0][0]) <= len(f.den[0][0]), name
    # the corrected f2a has its zeros at 3 Hz with zeta 0.5 and poles at 50 Hz with zeta 0.6
    z, p = REPORT_FILTERS["f2a"].zeros(), REPORT_FILTERS["f2a"].poles()
    assert np.abs(z) == pytest.approx([2 * np.pi * 3] * 2, rel=1e-9, abs=0)
    assert -p.real / np.abs(p) == pytest.approx([0.6, 0.6], rel=1e-9, abs=0)
    assert abs(REPORT_FILTERS["f1"](1e7j)) == pytest.approx(50 / 3, rel=1e-4, abs=0)


def test_bad_weights_raise():
    with pytest.raises(WeightError, match="not proper"):
        check_weight(control.tf([1.0, 0.0, 1.0], [1.0, 1.0]), "w")
    with pytest.raises(WeightError, match="not stable"):
        check_weight(control.tf([1.0], [1.0, -1.0]), "w")
    with pytest.raises(WeightError, match="unstable weight"):
        second_order_rolloff(3.0, 0.5, 50.0, 0.0)


def test_spec_file_rejects_unknown_key(tmp_path):
    spec = load_h2_spec("h2-a1.4")
    assert spec.weights["z_xi"][6] == (120.0, ())
    bad = tmp_path / "bad.toml"
    text = open(spec.file).read().replace("[weights]", "[weights]\nz_typo = 1.0")
    bad.write_text(text)
    with pytest.raises(ModelFileError, match="weights.z_typo: unknown key"):
        load_h2_spec(bad)


@pytest.mark.parametrize("old, new, key, words", [
    ("w_u = 1.0 ", "w_u = 0.0 ", "weights.w_u", "every disturbance weight (w_u, w_xi) is zero"),
    ("z_los = 350.0 ", "z_los = 0.0 ", "weights.z_los", "every performance weight (z_los, z_xi) is zero"),  # + z_xi
    ("z_los = 350.0 ", "z_los = -350.0 ", "weights.z_los", "must be >= 0"),
    ('"10.5 f2a"', '"-10.5 f2a"', "weights.w_y[0]", "finite number >= 0"),
    ('"10.5 f2a"', '"nan f2a"', "weights.w_y[0]", "finite number >= 0"),
    ("keep_modes = [1, 2, 3,", "keep_modes = [1, 1, 3,", "design_model.keep_modes", "lists a mode twice"),
])
def test_spec_file_rejects_non_physical_weights(tmp_path, old, new, key, words):
    spec = load_h2_spec("h2-a1.4")
    text = open(spec.file).read()
    assert old in text
    bad = tmp_path / "bad.toml"
    text = text.replace(old, new, 1)
    if "performance weight" in words:
        text = text.replace("z_xi = [60, 60, 60, 0, 0, 0, 120, 0, 120]", "z_xi = 0.0")
    bad.write_text(text)
    with pytest.raises(ModelFileError) as info:
        load_h2_spec(bad)
    assert f"bad.toml: {key}: " in str(info.value) and words in str(info.value)


def test_a_design_model_mode_beyond_the_structure_is_named(tmp_path, cem_modes):
    spec = load_h2_spec("h2-a1.4")
    bad = tmp_path / "bad.toml"
    bad.write_text(open(spec.file).read().replace("keep_modes = [1, 2, 3,", "keep_modes = [400, 2, 3,", 1))
    with pytest.raises(ModelFileError, match=r"bad.toml: design_model.keep_modes: mode 400 is not among"):
        design_h2(bad, cem_modes)


def test_cem_a1_4_design_stabilizes_design_model(a14_controller):
    c = a14_controller
    assert c.n_states <= 60
    G = c.synthesis.plant_ss()
    cl = control.feedback(G, c.statespace)  # u = -C y
    assert np.max(cl.poles().real) < 0
    assert c.is_stable()  # the A1.4 controller comes out open-loop stable
    assert c.discrete.dt == pytest.approx(1 / 350, rel=1e-12, abs=0)
    assert np.max(np.abs(c.discrete.poles())) < 1
    # Two routes to the optimum (slycot sb10hd vs two scipy Riccati equations), each cost by a balanced Lyapunov
    # equation: 4e-9 apart (unbalanced, the Lyapunov solution itself was off by ~1e-6 and BLAS-dependent)
    assert h2_cost(c.synthesis, lqg_synthesis(c.synthesis)) == pytest.approx(c.h2_cost, rel=1e-6, abs=0)
