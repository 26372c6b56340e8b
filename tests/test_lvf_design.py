"""SANDY-like LVF gain design (report §3.4.2-3.4.4, eqs. 3.43, 3.49-3.53, Table 3.4).

Closed forms and brute force on one and two collocated modes first, then the CEM designs beside Table 3.4.
"""

import doctest
import math

import numpy as np
import pytest

from cemsim.control import lvf_design
from cemsim.control.evaluate import IN, close_loop_matrices
from cemsim.control.lvf import load_lvf_spec, lvf_controller
from cemsim.control.lvf_design import (
    LvfDesignError,
    design_lvf_gains,
    design_lvf_spec,
    format_lvf_design_table,
    lvf_design_model,
    lvf_design_table,
    lvf_spec_toml,
)
from cemsim.errors import CemsimError
from cemsim.plant import ModalPlant

LIMIT = 0.5  # V^2, §3.4.4


def collocated_plant(freq_hz, zeta, h, dynamics=False, thruster_break=300.0, delay=True):
    """Modes xi_k'' + 2 zeta w xi_k' + w^2 xi_k = sum_j h[k, j] T_j, accel_j = sum_k h[k, j] xi_k'' (1 N/V)."""
    h = np.atleast_2d(np.asarray(h, float))
    n, m = h.shape
    return ModalPlant(mode_numbers=np.arange(1, n + 1), omega=2 * np.pi * np.asarray(freq_hz, float),
                      zeta=np.asarray(zeta, float), h=h, c_disp=np.zeros((m, n)), c_vel=np.zeros((m, n)),
                      c_acc=h.T.copy(), outputs=tuple(f"accel_{j + 1}" for j in range(m)),
                      output_kinds=("accel",) * m, thruster_gain=np.ones(m), thruster_break=np.full(m, thruster_break),
                      dynamics=dynamics, delay=delay)


def weight(s, hz=35.0, zeta=0.5):
    w = 2 * np.pi * hz
    return w * w / (s * s + 2 * zeta * w * s + w * w)  # eq. 3.52


def frequency_domain_point(plant, k, break_hz, n=400_000):
    """J and E[u^2] of one loop by (1/pi) int_0^inf |H(jw)|^2 dw on the modal frequency response (no Lyapunov)."""
    f = np.geomspace(1e-6, 1e4, n)
    s = 2j * np.pi * f
    g = plant.frequency_response(f).response[0, 0] / IN  # in/s^2 per V
    c = k / (s + 2 * np.pi * break_hz)  # eq. 3.51 times the gain
    t = g / (1.0 + c * g)  # w_u -> a
    w = 2 * np.pi * f

    def integral(h2):
        return float(np.trapezoid(h2 * w, np.log(w)) / np.pi)

    return integral(np.abs(weight(s) * t) ** 2), integral(np.abs(c * t) ** 2)


# ------------------------------------------------------------------------------------------------------------
# One collocated mode
# ------------------------------------------------------------------------------------------------------------
OMEGA, ZETA0, H = 2 * np.pi * 1.8, 0.003, 0.5


def test_ideal_velocity_feedback_meets_the_limit_at_the_closed_form_gain():
    # ideal actuator/sensor, v ~ h xi' (washout 1e-4 Hz): xi'' + (2 zeta w + k' h^2) xi' + w^2 xi = h (u + w_u),
    # k' = k / IN (V per m/s). E[u^2] = W k'^2 h^4 / (2 (2 zeta w + k' h^2)); J falls with k at every frequency
    # (|s^2 + c s + w^2| grows with c), so the limit is active: W h^4 k'^2 - 2 L h^2 k' - 4 L zeta w = 0.
    limit = 0.05
    plant = collocated_plant([OMEGA / (2 * np.pi)], [ZETA0], [[H]])
    result = design_lvf_gains(plant, command_var_limit_v2=limit, pseudo_integrator=(1, 1e-4))
    a, b, c = H ** 4, -2 * limit * H ** 2, -4 * limit * ZETA0 * OMEGA
    k_closed = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a) * IN  # V/(in/s)
    print(f"\nclosed form k = {k_closed:.6g}, designed {result.gains[0]:.6g} V/(in/s)")
    assert result.success and result.active.tolist() == [True]
    assert result.command_variance_v2[0] == pytest.approx(limit, rel=1e-6, abs=0)
    assert result.gains[0] == pytest.approx(k_closed, rel=1e-3, abs=0)


def test_cost_and_variance_agree_with_the_frequency_domain_integral():
    # two routes: Schur/trsyl Lyapunov on the balanced synthesis model vs the modal frequency response
    plant = collocated_plant([1.8], [ZETA0], [[H]], dynamics=True, thruster_break=15.0)
    model = lvf_design_model(plant, pseudo_integrator=(1, 0.03))
    for k in (0.0, 0.3, 2.0):
        point = model.evaluate([k])
        cost, variance = frequency_domain_point(plant, k, 0.03)
        assert point.stable
        assert point.cost == pytest.approx(cost, rel=1e-4, abs=0)
        assert point.command_variance_v2[0] == pytest.approx(variance, rel=1e-4, abs=1e-12)


@pytest.fixture(scope="module")
def lagged_plant():
    # a slow thruster (15 rad/s) with the Bessel filter and delay: the cost has an interior minimum in k
    return collocated_plant([1.8], [ZETA0], [[H]], dynamics=True, thruster_break=15.0)


def test_inactive_limit_gives_the_brute_force_minimum(lagged_plant):
    model = lvf_design_model(lagged_plant, pseudo_integrator=(1, 0.03))
    grid = np.linspace(0.0, 10.0, 2001)
    costs = np.array([model.evaluate([k]).cost for k in grid])
    i = int(np.argmin(costs))
    fine = np.linspace(grid[max(i - 1, 0)], grid[i + 1], 401)
    k_best = fine[int(np.argmin([model.evaluate([k]).cost for k in fine]))]
    result = design_lvf_gains(lagged_plant, command_var_limit_v2=1e3, pseudo_integrator=(1, 0.03))
    print(f"\ninterior optimum: grid k = {k_best:.5f}, designed {result.gains[0]:.5f} V/(in/s), "
          f"E[u^2] {result.command_variance_v2[0]:.3f} V^2")
    assert 0.5 < k_best < 9.0  # interior: the limit and the bounds are not what stops the gain
    assert result.success and not result.active[0]
    assert result.gains[0] == pytest.approx(k_best, rel=2e-3, abs=0)
    assert result.cost <= model.evaluate([k_best]).cost * (1 + 1e-9)


def test_active_limit_holds_within_one_percent(lagged_plant):
    result = design_lvf_gains(lagged_plant, command_var_limit_v2=LIMIT, pseudo_integrator=(1, 0.03))
    unconstrained = design_lvf_gains(lagged_plant, command_var_limit_v2=1e3, pseudo_integrator=(1, 0.03))
    assert unconstrained.command_variance_v2[0] > 10 * LIMIT  # so the 0.5 V^2 limit must bind
    assert result.success and result.active.tolist() == [True]
    assert result.command_variance_v2[0] == pytest.approx(LIMIT, rel=0.01, abs=0)
    assert result.command_variance_v2[0] <= LIMIT * (1 + 1e-6)
    assert result.gains[0] < unconstrained.gains[0]


# ------------------------------------------------------------------------------------------------------------
# Two collocated pairs on two modes
# ------------------------------------------------------------------------------------------------------------
H2DOF = [[0.5, 0.2], [0.3, -0.4]]  # modes x thrusters


def test_two_loops_match_a_brute_force_grid():
    plant = collocated_plant([1.8, 4.5], [0.003, 0.003], H2DOF, dynamics=True, thruster_break=15.0)
    limit = [0.4, 1e3]  # loop 1 limited, loop 2 free
    model = lvf_design_model(plant, pseudo_integrator=(1, 0.03))
    result = design_lvf_gains(plant, command_var_limit_v2=limit, pseudo_integrator=(1, 0.03))

    def grid_best(k1, k2):
        best = (math.inf, None)
        for a in k1:
            for b in k2:
                p = model.evaluate([a, b])
                if p.stable and np.all(p.command_variance_v2 <= limit) and p.cost < best[0]:
                    best = (p.cost, (a, b))
        return best

    cost, (a, b) = grid_best(np.linspace(0, 6, 61), np.linspace(0, 6, 61))
    for half in (0.1, 0.01):  # refine around the best grid point (steps 5e-3, then 5e-4)
        around = [np.linspace(max(x - half, 0), x + half, 41) for x in (a, b)]
        cost, (a, b) = grid_best(*around)
    print(f"\n2 loops: grid ({a:.4f}, {b:.4f}) J {cost:.6g}; designed {np.round(result.gains, 4)} J {result.cost:.6g}, "
          f"E[u^2] {np.round(result.command_variance_v2, 4)}")
    assert result.success
    assert result.cost <= cost * (1 + 1e-9)
    assert result.cost == pytest.approx(cost, rel=1e-3, abs=0)
    assert result.gains == pytest.approx([a, b], rel=0, abs=0.02)
    assert result.active.tolist() == [True, False]


def test_gradients_match_central_differences():
    plant = collocated_plant([1.8, 4.5], [0.003, 0.003], H2DOF, dynamics=True, thruster_break=15.0)
    model = lvf_design_model(plant)  # the default eq. 3.53 pseudo-integrator
    k = np.array([0.7, 1.3])
    p = model.evaluate(k, gradient=True)
    eps = 1e-5
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        hi, lo = model.evaluate(k + d), model.evaluate(k - d)
        assert p.cost_gradient[i] == pytest.approx((hi.cost - lo.cost) / (2 * eps), rel=1e-5, abs=0)
        fd = (hi.command_variance_v2 - lo.command_variance_v2) / (2 * eps)
        assert p.variance_jacobian[:, i] == pytest.approx(fd, rel=1e-5, abs=1e-9)


# ------------------------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"command_var_limit_v2": -0.5}, "command_var_limit_v2"),
    ({"command_var_limit_v2": 0.0}, "command_var_limit_v2"),
    ({"command_var_limit_v2": [0.5, 0.5, 0.5]}, "command_var_limit_v2"),
    ({"x0": [0.1, 0.2, 0.3]}, "2 gains needed"),
    ({"x0": [0.1, math.nan]}, "finite"),
    ({"x0": [0.1, -0.2]}, ">= 0"),
    ({"x0": "table"}, "Table 3.4 has 8 gains"),
    ({"x0": "random"}, "x0 must be"),
    ({"disturbance": math.inf}, "disturbance"),
    ({"pseudo_integrator": (3, 0.03)}, "order must be 1"),
    ({"pseudo_integrator": (2, -0.03)}, "break frequency"),
    ({"max_gain": 0.0}, "max_gain"),
])
def test_bad_input_raises_a_cemsim_error(kwargs, match):
    plant = collocated_plant([1.8, 4.5], [0.003, 0.003], H2DOF)
    with pytest.raises(LvfDesignError, match=match) as info:
        design_lvf_gains(plant, **kwargs)
    assert isinstance(info.value, CemsimError) and isinstance(info.value, ValueError)


def test_unstable_start_is_refused_with_its_abscissa(lagged_plant):
    model = lvf_design_model(lagged_plant, pseudo_integrator=(1, 0.03))
    assert not model.evaluate([30.0]).stable
    with pytest.raises(LvfDesignError, match=r"unstable at the start gains.*abscissa \+"):
        design_lvf_gains(lagged_plant, x0=[30.0], pseudo_integrator=(1, 0.03), max_gain=50.0)
    with pytest.raises(LvfDesignError, match="above max_gain"):
        design_lvf_gains(lagged_plant, x0=[30.0], pseudo_integrator=(1, 0.03))


def test_wrong_plant_type():
    with pytest.raises(LvfDesignError, match="Modes or a cemsim.plant.ModalPlant"):
        design_lvf_gains(np.eye(2))


def test_module_doctests():
    failures, tried = doctest.testmod(lvf_design)
    assert tried > 0 and failures == 0


# ------------------------------------------------------------------------------------------------------------
# The CEM: LVF 1.1 (with the rigid-body modes) and LVF 1.2 (without), beside Table 3.4
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def design_11(cem_modes):
    return design_lvf_gains(cem_modes)


@pytest.fixture(scope="module")
def design_12(cem_modes):
    return design_lvf_spec("lvf-1.2", cem_modes)  # the LVF 1.2 design model: without the rigid-body modes


def _ratios(result):
    return "  ".join(f"{i + 1}: {d:.4f}/{t:.4f}" + (f"={d / t:.2f}" if t > 0 else "")
                     for i, (d, t) in enumerate(zip(result.gains, result.reference_gains)))


@pytest.mark.parametrize("which", ["design_11", "design_12"])
def test_cem_design_is_stable_feasible_and_both_starts_agree(which, request):
    result = request.getfixturevalue(which)
    print(f"\n{result.summary()}\ndesigned/Table 3.4 ({result.reference_name}): {_ratios(result)}")
    assert result.success and [s.name for s in result.starts] == ["table", "equal"]
    assert all(s.success for s in result.starts)
    assert result.abscissa < 0
    assert np.all(result.command_variance_v2 <= LIMIT * (1 + 1e-6))
    assert np.all(result.gains >= 0)
    # the active constraints hold at the limit within 1 %, and most loops are limited by them
    active = result.command_variance_v2[result.active]
    assert active == pytest.approx(np.full(active.size, LIMIT), rel=0.01, abs=0)
    assert result.active.sum() >= 6
    # both starts reach the same design (SANDY's problem has one optimum here)
    costs = [s.cost for s in result.starts]
    assert costs[0] == pytest.approx(costs[1], rel=1e-5, abs=0)
    assert result.starts[0].gains == pytest.approx(result.starts[1].gains, rel=0, abs=2e-3)
    assert result.cost < result.open_loop_cost


@pytest.mark.parametrize("which", ["design_11", "design_12"])
def test_cem_design_no_worse_than_table_3_4_under_the_same_limit(which, request):
    # Table 3.4 evaluated on the same design model: its gains exceed 0.5 V^2 on some thrusters here (our model
    # is a reconstruction, and the report's noise model is not stated), so they are compared after the largest
    # uniform scaling that meets the limit; the designed gains must do at least as well.
    result = request.getfixturevalue(which)
    model = result.model
    ref = result.reference
    print(f"\n{which}: Table 3.4 J {ref.cost:.6g}, max E[u^2] {np.max(ref.command_variance_v2):.3f} V^2; "
          f"designed J {result.cost:.6g}")
    if np.all(ref.command_variance_v2 <= LIMIT):
        assert result.cost <= ref.cost * (1 + 1e-6)
        return
    lo, hi = 0.0, 1.0
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        p = model.evaluate(mid * result.reference_gains)
        lo, hi = (mid, hi) if p.stable and np.all(p.command_variance_v2 <= LIMIT) else (lo, mid)
    scaled = model.evaluate(lo * result.reference_gains)
    print(f"Table 3.4 x {lo:.4f}: J {scaled.cost:.6g}")
    assert result.cost <= scaled.cost * (1 + 1e-6)


def test_cem_loop_6_as_in_table_3_4(design_11, design_12):
    # Table 3.4: SANDY set the loop 6 gain to 0 with the rigid-body modes in the design model (LVF 1.1) and to
    # 1.487 without them (LVF 1.2). Accelerometer 6 has the largest gravity term (eq. 2.5) of the eight: with
    # the suspension modes its loop spends its command variance on them, buys little cost, and alone at
    # 1 V/(in/s) destabilizes them.
    assert design_11.gains[5] < 1e-6
    assert design_12.gains[5] > 0.3
    alone = np.zeros(8)
    alone[5] = 1.0
    assert not design_11.model.evaluate(alone).stable
    assert design_12.model.evaluate(alone).stable


def test_cem_design_without_rigid_modes_destabilizes_them(design_12):
    # §3.4.4: LVF 1.2 was designed "disregarding the destabilizing effects on the rigid-body modes" and showed a
    # low-frequency rigid-body instability in the test; on the model with them the designed 1.2 gains diverge too
    print(f"\nLVF 1.2 design with the rigid-body modes: abscissa {design_12.abscissa_with_rigid_modes:.4g} 1/s")
    assert design_12.abscissa < 0 < design_12.abscissa_with_rigid_modes
    assert design_12.reference_name == "lvf-1.2" and not design_12.rigid_modes
    assert design_12.spec.name == "lvf-1.2-designed" and design_12.spec.flown_break_hz == 0.8


def test_cem_cost_and_variances_by_a_second_route(design_11, cem_modes):
    # lvf_controller of the designed spec closed on the plant with close_loop_matrices, the weight appended, and
    # scipy's Lyapunov solver on the unbalanced matrices
    import control
    import scipy.linalg as sla

    from cemsim.plant import plant_from_modes

    K = lvf_controller(design_11.spec).statespace
    plant = plant_from_modes(cem_modes, identified=True)
    accel = list(K.input_labels)
    A, B, C, D, _ = plant.matrices(list(K.output_labels), accel + accel)
    Acl, Bcl, Ccl, Dcl = close_loop_matrices((A, B, C / IN, D / IN), tuple(np.asarray(x) for x in (K.A, K.B, K.C, K.D)),
                                             8)
    loop = control.ss(Acl, Bcl, Ccl, Dcl)
    w = 2 * np.pi * 35.0
    f = control.ss(control.tf([w * w], [1, w, w * w]))
    weights = control.append(*[f] * 8, *[control.ss([], [], [], [[1.0]])] * 8)
    total = control.series(loop, weights)
    assert np.all(total.D == 0)
    P = sla.solve_continuous_lyapunov(total.A, -total.B @ total.B.T)
    cov = np.diag(total.C @ P @ total.C.T)
    assert cov[:8].sum() == pytest.approx(design_11.cost, rel=1e-5, abs=0)
    assert cov[8:] == pytest.approx(design_11.command_variance_v2, rel=1e-5, abs=1e-12)


def test_cem_spec_round_trips_and_says_where_the_gains_come_from(design_11, tmp_path):
    spec = design_11.spec
    assert spec.gains == pytest.approx(tuple(design_11.gains), rel=1e-15, abs=0)
    assert spec.gains_source.startswith("designed by cemsim.control.lvf_design")
    assert (spec.order, spec.break_hz, spec.zeta) == (2, 0.03, 0.707)
    path = tmp_path / "lvf_1_1_designed.toml"
    path.write_text(lvf_spec_toml(spec))
    back = load_lvf_spec(path)
    assert back.gains == spec.gains and back.gains_source == spec.gains_source
    assert (back.order, back.break_hz, back.zeta, back.flown_break_hz) == (2, 0.03, 0.707, 0.6)
    assert back.name == "lvf-1.1-designed"


def test_cem_design_table_rows(design_11):
    rows = lvf_design_table(design_11)
    by_item = {r["item"]: r for r in rows}
    assert len(rows) == 8 + 8 + 4
    assert by_item["gain k1"]["table_3_4"] == 0.18661
    assert by_item["gain k6"]["ratio"] is None  # Table 3.4 LVF 1.1 loop 6 is 0
    assert by_item["cost J"]["designed"] == pytest.approx(design_11.cost, rel=1e-15, abs=0)
    assert by_item["gain k2"]["ratio"] == pytest.approx(design_11.gains[1] / 0.46938, rel=1e-12, abs=0)
    text = format_lvf_design_table(rows)
    assert "Table 3.4" in text and "cost J" in text


def test_cem_result_as_json(design_11):
    import json

    out = json.loads(json.dumps(design_11.as_dict()))
    assert out["gains"] == pytest.approx(design_11.gains.tolist(), rel=1e-15, abs=0)
    assert [s["name"] for s in out["starts"]] == ["table", "equal"]
    assert out["reference"]["name"] == "lvf-1.1" and len(out["table"]) == 20
    assert out["abscissa_with_rigid_modes"] is None
