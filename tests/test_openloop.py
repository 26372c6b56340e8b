"""Open-loop RMS LOS against Tables 3.1 and 4.17 (issue 5), and the disturbance calibration."""

import re

import pytest

from cemsim.cli import main
from cemsim.errors import CemsimError
from cemsim.openloop import KEYS, TABLE_3_1, open_loop_rms
from cemsim.structure import build_structure


@pytest.fixture(scope="module")
def result():
    return open_loop_rms(build_structure(), damped="phase2_60")


def test_calibration_and_linearity(result):
    from cemsim.modal import solve_modes
    from cemsim.openloop import _los_rms
    from cemsim.plant import plant_from_modes

    assert result["rms_arcsec"]["oss1x"] == pytest.approx(167.3, rel=1e-9)
    # RMS goes as the square root of the intensity (a linear system): open_loop_rms scales one unit-intensity
    # solve; a Lyapunov solve at 4 W gives twice the RMS (the damped plant is solved at the given W itself)
    structure = build_structure()
    w4 = 4 * result["disturbance_intensity"]
    direct = _los_rms(plant_from_modes(solve_modes(structure), identified=True), w4, 4)
    again = open_loop_rms(structure, damped="phase2_60", intensity=w4)
    for k in KEYS:
        # (the Lyapunov solution of the lightly damped plant carries round-off of ~1e-7)
        assert direct[k] == pytest.approx(2 * result["rms_arcsec"][k], rel=1e-5)
        assert again["rms_arcsec"][k] == pytest.approx(direct[k], rel=1e-5)
        assert again["damped"]["rms_arcsec"][k] == pytest.approx(2 * result["damped"]["rms_arcsec"][k], rel=1e-5)


@pytest.mark.parametrize("intensity", [-1.0, 0.0, float("nan"), float("inf"), "1"])
def test_bad_intensity_is_named(intensity):
    with pytest.raises(CemsimError, match="disturbance intensity must be a finite number > 0"):
        open_loop_rms(None, intensity=intensity)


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
    out = capsys.readouterr().out
    assert "those undamped values are fitted, not predicted" in out
    assert re.search(r"W = [0-9.]+ V\^2 s \(", out.splitlines()[0])  # the intensity with its unit (issue 21)


def test_a_model_without_ratio_targets_fits_none():
    import dataclasses

    from cemsim.openloop import fitted_ratios

    structure = build_structure()
    extras = {k: v for k, v in structure.definition.extras.items() if k != "los_ratio_targets"}
    bare = dataclasses.replace(structure, definition=dataclasses.replace(structure.definition, extras=extras))
    assert fitted_ratios(bare) == []


def test_damped_prediction_is_on_the_undamped_basis(result):
    # The damped column adds the MSE damping to Table 2.1's identified (inherent) damping at identified-corrected
    # frequencies, the undamped column's basis: a layout without dampers must give the undamped plant back.
    import dataclasses

    from cemsim.damping.data import load_layout
    from cemsim.modal import solve_modes
    from cemsim.openloop import _los_rms
    from cemsim.plant import damped_plant

    structure = build_structure()
    modes = solve_modes(structure)
    none = dataclasses.replace(load_layout("phase2_60"), name="no dampers", members=(), groups=())
    plant = damped_plant(structure, none, inherent=True, undamped_modes=modes)
    rms = _los_rms(plant, result["disturbance_intensity"], 4)
    for k in KEYS:
        assert rms[k] == pytest.approx(result["rms_arcsec"][k], rel=1e-6), k


def test_mse_prediction_agrees_with_the_table_2_3_identified_damped_model(result):
    # Two routes to the damped open loop: the MSE prediction (design-stage: inherent + added damping) and the
    # model with Table 2.3's damping identified on the damped article. They agree within 5 % (measured <= 1.3 %).
    from cemsim.openloop import _los_rms
    from cemsim.plant import damped_plant

    t23 = _los_rms(damped_plant(build_structure(), "phase2_60", identified=True), result["disturbance_intensity"], 4)
    for k in KEYS:
        assert result["damped"]["rms_arcsec"][k] == pytest.approx(t23[k], rel=0.05), k


def test_damped_plant_takes_one_basis():
    with pytest.raises(CemsimError, match="not both"):
        from cemsim.plant import damped_plant

        damped_plant(build_structure(), "phase2_60", identified=True, inherent=True)


def test_phase2_60_damped_modes_take_inherent_plus_added_damping_at_corrected_frequencies():
    # On the real layout: each damped mode tracked to a Table 2.1 mode carries that mode's identified damping
    # plus its own MSE added damping, at its damped FEM frequency times the mode's identified/FEM ratio.
    from cemsim.modal import solve_modes
    from cemsim.plant import DEFAULT_DAMPING, damped_modal_data, damped_plant, identified_overrides
    from cemsim.plant.build import track_modes

    structure = build_structure()
    modes = solve_modes(structure)
    freq, zeta, phi = damped_modal_data(structure, "phase2_60")
    tracked, value = track_modes(structure, phi, modes, return_mac=True)
    undamped = {o["mode"]: o for o in identified_overrides(modes)}
    plant = damped_plant(structure, "phase2_60", inherent=True, undamped_modes=modes)
    got = {o["mode"]: o for o in plant.overrides}
    seen = set()
    for r in range(len(freq)):
        o = undamped.get(int(tracked[r]) + 1)
        if o is None or value[r] < 0.6:
            assert r + 1 not in got
            continue
        seen.add(o["report_mode"])
        k = list(plant.mode_numbers).index(r + 1)
        # (two banded MSE solves: the eigensolver's round-off, ~1e-10)
        assert plant.zeta[k] == pytest.approx(o["zeta"] + zeta[r] - DEFAULT_DAMPING, rel=1e-6), o["report_mode"]
        assert plant.freq_hz[k] == pytest.approx(freq[r] * o["freq_hz"] / o["fem_freq_hz"], rel=1e-6)
    assert seen == set(range(1, 12)) | {20, 21, 22, 23}  # every Table 2.1 mode is tracked (MAC >= 0.6)
    # rigid-body modes keep Table 2.1's 2.4-5.9 % (the dampers add almost nothing to them)
    for r in range(6):
        assert plant.zeta[list(plant.mode_numbers).index(r + 1)] > 0.02
