"""Parameter sensitivity (cemsim.sensitivity): the re-solved frequencies against first-order eigenvalue perturbation
theory, the study's closed-loop RMS against the full controller evaluation, the step at the bounds, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from cemsim.errors import CemsimError
from cemsim.sensitivity import _side_values, parameter_sensitivity, tuned_parameters
from cemsim.structure import build_structure, load_model

PARAMETERS = ["stiffness_factor_strut", "stiffness_factor_diagonal", "gimbal_mass"]
MODES = (7, 8, 9, 10, 11)


@pytest.fixture(scope="module")
def study():
    return parameter_sensitivity(parameters=PARAMETERS, step=0.05, progress=False)


@pytest.fixture(scope="module")
def matched(cem_modes):
    """Report mode -> 0-based index of the matched mode of the session's CEM modes."""
    from cemsim.calibrate import calibration_targets
    from cemsim.reference import match_modes

    refs = {int(t["index"]): t for t in calibration_targets(cem_modes.structure.definition)}
    return {m.index: m.matched_index - 1 for m in match_modes(cem_modes.table(), [refs[k] for k in MODES])}


def _row(study, name):
    return next(p for p in study.parameters if p["name"] == name)


@pytest.mark.parametrize("name", ["stiffness_factor_strut", "stiffness_factor_diagonal"])
def test_stiffness_sensitivity_is_half_the_strain_energy_share(study, cem_modes, matched, name):
    """omega^2 = phi^T K phi for a mass-normalized mode, so a factor p on a set of members gives
    d ln f / d ln p = (strain energy in those members) / (2 x total) to first order (the MSE share)."""
    p = _row(study, name)
    definition = cem_modes.structure.definition
    high = definition.with_parameters(**{name: p["high"]})
    ratio = {m.id: mh.stiffness / m.stiffness for m, mh in zip(definition.members, high.members)}
    energy = cem_modes.element_energy()
    scaled = np.array([math.isclose(ratio.get(int(i), 1.0), p["high"] / p["value"], rel_tol=1e-9) for i in energy.ids])
    assert scaled.sum() > 100  # the factor reaches whole member classes
    share = energy.elastic[scaled].sum(axis=0) / energy.total.sum(axis=0)
    for mode in MODES:
        # report mode 11 (6.1 Hz) lies just below the cable violin modes (6.3-6.7 Hz): the step moves it towards
        # them and the shapes mix, a second-order effect the first-order share leaves out (measured 5e-3)
        tol = 1e-2 if mode == 11 else 1e-3
        assert p["sensitivity"]["d_ln_f"][str(mode)] == pytest.approx(0.5 * share[matched[mode]], abs=tol), mode


def test_mass_sensitivity_is_first_order_perturbation_with_the_gravity_preload(study, cem_structure, cem_modes,
                                                                               matched):
    """d ln omega^2 / d ln p = phi^T (dK - omega^2 dM) phi / omega^2 with dK, dM the matrices' derivatives: a heavier
    gimbal adds mass and, through the static gravity load it hangs on the structure, geometric stiffness."""
    p = _row(study, "gimbal_mass")
    definition = cem_structure.definition
    lo, hi = (build_structure(definition.with_parameters(gimbal_mass=v), cross_check=False)
              for v in (p["low"], p["high"]))
    d = math.log(p["high"] / p["low"])
    dK, dM = (hi.K - lo.K) / d, (hi.M - lo.M) / d
    K, M = cem_structure.K, cem_structure.M
    preload_matters = False
    for mode in MODES:
        v = cem_modes.phi[:, matched[mode]]
        m, w2 = float(v @ (M @ v)), float(v @ (K @ v)) / float(v @ (M @ v))
        first_order = 0.5 * float(v @ (dK @ v) - w2 * (v @ (dM @ v))) / (w2 * m)
        mass_only = -0.5 * float(v @ (dM @ v)) / m
        got = p["sensitivity"]["d_ln_f"][str(mode)]
        assert got == pytest.approx(first_order, abs=1e-3), mode
        preload_matters |= abs(got - mass_only) > 3e-3
    assert preload_matters  # without the geometric-stiffness term the first torsion is off by ~5e-3


def test_base_point_is_the_controller_evaluation(study, a14_evaluation):
    """The study's light closed-loop RMS (re-solved modes, re-synthesized A1.4) against `cemsim design`'s
    full evaluation of the same controller on the same model."""
    base = study.base["controller"]
    assert base["stable"] and base["name"] == "h2-a1.4"
    assert base["reduction_x"] == pytest.approx(a14_evaluation.reduction["average_x"], rel=1e-6)
    assert base["reduction_y"] == pytest.approx(a14_evaluation.reduction["average_y"], rel=1e-6)
    for k, r in base["reduction"].items():
        assert r == pytest.approx(a14_evaluation.reduction["per_output"][k], rel=1e-6), k


def test_a_damped_specification_is_closed_on_its_damped_plant(reproduction):
    """HAC/PAS is designed and evaluated on the passively damped plant (phase2_60): the study's base point against
    the reproduction's full evaluation of it."""
    from cemsim.sensitivity import evaluate_point

    point = evaluate_point(load_model(None), "hacpas-1.6.1.2")["controller"]
    full = json.loads((reproduction / "results.json").read_text())["controllers"]["hacpas-1.6.1.2"]["reduction"]
    assert point["stable"]
    assert point["reduction_y"] == pytest.approx(full["average_y"], rel=1e-6)
    assert point["reduction_x"] == pytest.approx(full["average_x"], rel=1e-6)


def test_a_bad_controller_file_fails_before_any_model(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    from cemsim.control.specfile import controller_path

    spec.write_text(controller_path("h2-a1.4").read_text() + "\n[surprise]\nkey = 1\n")
    code, out, err = run_cli(["sensitivity", "--controller", str(spec), "--parameters", "gimbal_mass"], capsys)
    assert code == 2 and "bad.toml" in err and "surprise" in err and out == ""


def _with_bounds(definition, name, bounds):
    import copy

    from cemsim.structure import model_from_dict

    raw = copy.deepcopy(definition.extras["raw"])
    raw["parameters"][name]["bounds"] = list(bounds)
    return model_from_dict(raw, definition.source_path)


def test_steps_are_clipped_to_the_bounds():
    definition = load_model(None)
    value = float(definition.extras["raw"]["parameters"]["gimbal_mass"]["value"])
    assert _side_values(definition, "gimbal_mass", 0.1) == pytest.approx((value, 0.9 * value, 1.1 * value))
    # a bound inside the step takes its place: a one-sided difference on that side
    tight = _with_bounds(definition, "gimbal_mass", (value, 1.05 * value))
    assert _side_values(tight, "gimbal_mass", 0.1) == pytest.approx((value, value, 1.05 * value))
    at_bound = _with_bounds(definition, "gimbal_mass", (0.5 * value, value))
    assert _side_values(at_bound, "gimbal_mass", 0.1) == pytest.approx((value, 0.9 * value, value))
    assert "k_strut" not in tuned_parameters(definition)  # stated by the report (App. I), not tuned
    assert "gimbal_mass" in tuned_parameters(definition)


@pytest.mark.parametrize("kwargs, message", [
    ({"parameters": ["no_such_parameter"]}, "declares no parameter 'no_such_parameter'"),
    ({"step": 0.0}, "step must be a number between 0 and 1"),
    ({"step": 1.0}, "step must be a number between 0 and 1"),
    ({"step": float("nan")}, "step must be a number between 0 and 1"),
    ({"controller": "lvf-1.1"}, "re-synthesizes an H2 controller"),
])
def test_bad_input_names_the_item(kwargs, message):
    with pytest.raises(CemsimError, match=message):
        parameter_sensitivity(**kwargs, progress=False)


def test_cli_json_and_errors(capsys, tmp_path):
    code, out, _ = run_cli(["sensitivity", "--parameters", "gimbal_mass", "--json"], capsys)
    assert code == 0
    result = json.loads(out)
    assert [p["name"] for p in result["parameters"]] == ["gimbal_mass"]
    row = result["parameters"][0]
    assert row["low"] < row["value"] < row["high"]
    assert set(row["sensitivity"]["d_ln_f"]) == {str(m) for m in MODES}
    assert result["base"]["controller"]["reduction_y"] > 0
    for argv, message in ((["--parameters", "nope"], "declares no parameter 'nope'"),
                          (["--parameters", " , "], "--parameters takes parameter names"),
                          (["--step", "-0.1"], "step must be a number between 0 and 1"),
                          (["--plot", str(tmp_path / "chart.xyz")], "chart.xyz"),
                          (["--workers", "-1"], "--workers must be >= 0")):
        code, _, err = run_cli(["sensitivity", *argv], capsys)
        assert code == 2 and message in err and "Traceback" not in err, argv


def test_dask_cluster_gives_the_serial_results(study):
    import distributed  # a dependency of cemsim (pyproject.toml): missing is a failure, not a skip
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = parameter_sensitivity(parameters=["gimbal_mass"], step=0.05, client=client, progress=False)
    assert remote.backend.startswith("tcp://")
    serial = _row(study, "gimbal_mass")
    for side in ("at_low", "at_high"):
        got, want = remote.parameters[0][side], serial[side]
        assert got["freq_hz"] == pytest.approx(want["freq_hz"], rel=1e-6)
        assert got["controller"]["reduction"] == pytest.approx(want["controller"]["reduction"], rel=1e-6)
