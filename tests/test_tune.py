"""Automatic weight tuning of H2 specifications (cemsim.control.tune) and the design CLI options."""

import json

import numpy as np
import pytest

from cemsim.cli import main
from cemsim.control import design_h2, load_h2_spec
from cemsim.control.lvf import load_lvf_spec
from cemsim.control.tune import TuneError, auto_tune, quick_requirements, scaled_spec
from cemsim.plant import plant_from_modes


def _response(sys, f_hz):
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    return np.array([C @ np.linalg.solve(2j * np.pi * f * np.eye(A.shape[0]) - A, B) + D for f in f_hz])


def test_scaled_spec_scales_every_channel_gain():
    spec = load_h2_spec("h2-a1.4")
    tuned = scaled_spec(spec, {"w_y": 2.0, "z_los": 0.5})
    assert [g for g, _ in tuned.weights["w_y"]] == pytest.approx([2 * g for g, _ in spec.weights["w_y"]])
    assert [f for _, f in tuned.weights["w_y"]] == [f for _, f in spec.weights["w_y"]]  # filters kept
    assert tuned.weights["z_los"] == (175.0, ())
    assert tuned.weights["z_u"] == spec.weights["z_u"]
    assert "auto-tuned weights (w_y x2, z_los x0.5)" in tuned.source


def test_h2_design_is_invariant_to_scaling_all_criteria(cem_modes):
    # J = ||Z T W||^2: scaling every criterion weight by k scales J by k^2 and leaves the optimal controller alone
    spec = load_h2_spec("h2-a1.4")
    k = 3.7
    a = design_h2(spec, cem_modes)
    b = design_h2(scaled_spec(spec, {"z_los": k, "z_xi": k, "z_u": k}), cem_modes)
    f = [0.2, 1.8, 6.0]
    ra, rb = _response(a.statespace, f), _response(b.statespace, f)
    np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-6 * np.max(np.abs(ra)))
    assert b.h2_cost == pytest.approx(k * a.h2_cost, rel=1e-6, abs=0)


@pytest.mark.parametrize("kwargs, match", [
    ({"groups": ("z_bogus",)}, "groups must be distinct names"),
    ({"groups": ("z_u", "z_u")}, "groups must be distinct names"),
    ({"bounds": (2.0, 10.0)}, "bounds must satisfy"),
    ({"max_evaluations": 3}, "max_evaluations must be an integer"),
])
def test_bad_tuning_requests(kwargs, match):
    with pytest.raises(TuneError, match=match):
        auto_tune("h2-a1.4", modes=None, **kwargs)


def test_scaled_spec_rejects_bad_factors():
    spec = load_h2_spec("h2-a1.4")
    with pytest.raises(TuneError, match="factor of z_u must be a positive number"):
        scaled_spec(spec, {"z_u": -1.0})


@pytest.fixture(scope="module")
def tuned_a14(cem_structure, cem_modes):
    return auto_tune("h2-a1.4", cem_modes, cem_structure, max_evaluations=24)


def test_auto_tune_a14(tuned_a14):
    t = tuned_a14
    hand_v = sum(max(0.0, 0.5 - t.hand[k]) for k in ("sigma_min_input", "sigma_min_output"))
    tuned_v = sum(max(0.0, 0.5 - t.tuned[k]) for k in ("sigma_min_input", "sigma_min_output"))
    # the hand-tuned A1.4 misses the input margin (0.430) and the roll-off (1.5 dB) on our plant; within 24
    # syntheses the tuner finds weights that meet both (measured: 0.510 / 0.623, 10.0 dB in 22 evaluations)
    assert hand_v > 0 and t.hand["rolloff_db"] < 10.0
    assert t.feasible and tuned_v == 0.0 and t.tuned["rolloff_db"] >= 10.0
    assert t.evaluations <= 24
    assert t.tuned_evaluation.closed_loop_stable and t.tuned_evaluation.controller_stable


def test_quick_check_agrees_with_the_full_evaluation(tuned_a14, cem_modes):
    # the loop's coarse-grid margins and roll-off vs the full report's refined grids (independent frequency
    # grids; the RMS is the same covariance routine, so it checks only that both see the same loop), with the
    # same disturbance intensity
    e = tuned_a14.tuned_evaluation
    t = quick_requirements(tuned_a14.controller, plant_from_modes(cem_modes, identified=True),
                           e.disturbance_intensity)
    assert t["sigma_min_input"] == pytest.approx(e.margins["input"]["sigma_min"], rel=0.02, abs=0)
    assert t["sigma_min_output"] == pytest.approx(e.margins["output"]["sigma_min"], rel=0.02, abs=0)
    assert t["rolloff_db"] == pytest.approx(e.rolloff_db, rel=0, abs=0.5)
    for k, v in t["rms_arcsec"].items():
        assert v == pytest.approx(e.rms_arcsec[k], rel=1e-8, abs=0)


def test_design_cli_option_errors(capsys, tmp_path):
    assert main(["design", "lvf-1.1", "--auto-tune"]) == 2
    assert "--auto-tune tunes the weights of an H2 specification" in capsys.readouterr().err
    assert main(["design", "h2-a1.4", "--optimize-gains"]) == 2
    assert "design LVF gains" in capsys.readouterr().err
    assert main(["design", "lvf-1.1", "--save-spec", str(tmp_path / "x.toml")]) == 2
    assert "give both" in capsys.readouterr().err
    assert main(["design", "lvf-1.1", "--var-limit", "1"]) == 2  # it was ignored
    assert "--var-limit is the command variance limit of --optimize-gains" in capsys.readouterr().err
    assert main(["design", "h2-a1.4", "--auto-tune", "--max-evaluations", "3"]) == 2
    assert "--max-evaluations must be at least 8" in capsys.readouterr().err
    assert main(["design", "h2-a1.4", "--max-evaluations", "30"]) == 2
    assert "--max-evaluations is the budget of --auto-tune" in capsys.readouterr().err
    assert main(["design", "lvf-1.1", "--optimize-gains", "--save-spec", str(tmp_path / "no" / "x.toml")]) == 2
    assert "no writable folder" in capsys.readouterr().err


def test_design_cli_optimize_lvf_gains(capsys, tmp_path):
    spec_file = tmp_path / "lvf_designed.toml"
    assert main(["design", "lvf-1.1", "--optimize-gains", "--save-spec", str(spec_file), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    designed = load_lvf_spec(spec_file)
    assert list(designed.gains) == pytest.approx(out["lvf_design"]["gains"], rel=1e-9, abs=0)
    assert designed.gains[5] == 0.0  # loop 6 off, as Table 3.4 (the rigid-body modes in the model)
    assert max(out["lvf_design"]["command_variance_v2"]) <= 0.5 * 1.001
    assert out["closed_loop_stable"]
