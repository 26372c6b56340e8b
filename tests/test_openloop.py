"""Open-loop RMS LOS against Tables 3.1 and 4.17 (issue 5), and the disturbance calibration."""

import pytest

from cemsim.cli import main
from cemsim.openloop import KEYS, TABLE_3_1, open_loop_rms
from cemsim.structure import build_structure


@pytest.fixture(scope="module")
def result():
    return open_loop_rms(build_structure(), damped="phase2_60")


def test_calibration_and_linearity(result):
    assert result["rms_arcsec"]["oss1x"] == pytest.approx(167.3, rel=1e-9)
    # RMS scales with the square root of the intensity (a linear system): a second, given intensity
    again = open_loop_rms(build_structure(), intensity=4 * result["disturbance_intensity"])
    for k in KEYS:
        # (the Lyapunov solution of the lightly damped plant carries round-off of ~1e-7)
        assert again["rms_arcsec"][k] == pytest.approx(2 * result["rms_arcsec"][k], rel=1e-5)


@pytest.mark.parametrize("key", ["oss1y", "oss2x", "oss2y", "oss4x", "oss4y"])
def test_undamped_predictions_within_a_factor_1_6_of_table_3_1(result, key):
    # The five intensity-free ratios to OSS #1 x are calibration targets of cem_phase2 (weight 0.03, inside a
    # factor 1.5; models/README.md): this checks the calibrated model keeps them. The damped column
    # (Table 4.17, below) is not a target and stays a prediction.
    ratio = result["rms_arcsec"][key] / TABLE_3_1["predicted"][key]
    assert 1 / 1.6 <= ratio <= 1.6


def test_dampers_lower_x_los_and_more_than_halve_y_los(result):
    # Table 4.17 trend: OSS #1 x 167 -> 93, y 70 -> 21
    reduction = result["damped"]["reduction"]
    for k in ("oss1x", "oss2x", "oss4x"):
        assert reduction[k] > 0.2
    for k in ("oss1y", "oss2y", "oss4y"):
        assert reduction[k] > 0.5


def test_openloop_cli_json(capsys):
    assert main(["openloop", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert set(out["rms_arcsec"]) == set(KEYS) and out["disturbance_intensity"] > 0


def test_fitted_ratios_are_declared(result, capsys):
    # cem_phase2 is calibrated to the five Table 3.1 ratios: the result and the text say they are fitted
    assert result["fitted_ratios"] == ["oss1y", "oss2x", "oss2y", "oss4x", "oss4y"]
    assert main(["openloop"]) == 0
    assert "those undamped values are fitted, not predicted" in capsys.readouterr().out


def test_a_model_without_ratio_targets_fits_none():
    import dataclasses

    from cemsim.openloop import fitted_ratios

    structure = build_structure()
    extras = {k: v for k, v in structure.definition.extras.items() if k != "los_ratio_targets"}
    bare = dataclasses.replace(structure, definition=dataclasses.replace(structure.definition, extras=extras))
    assert fitted_ratios(bare) == []
