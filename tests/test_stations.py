"""The station study (issue 15): station options as data, the evidence functions, the search and the adoption rule.

The known-answer test moves a station on purpose, takes the moved model's evidence as "the report" and checks that
the search finds the moved station again (cost 0) from the shipped one, on a small option set (seconds).
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from cemsim.errors import ModelFileError
from cemsim.modal import Modes
from cemsim.stations import (
    HELD_OUT,
    StationOptions,
    adoption,
    calibration_cost,
    candidate_modes,
    current_stations,
    evaluate_candidate,
    heldout_metric,
    lvf_evidence,
    openloop_evidence,
    search_stations,
    station_options,
    stations_label,
    with_stations,
)
from cemsim.structure import load_model, model_from_dict
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def definition():
    return load_model("cem_phase2")


@pytest.fixture(scope="module")
def options(definition):
    return station_options(definition)


def _placement(options, pair, label):
    return next(c for c in options.pairs[pair] if c.label == label)


# --------------------------------------------------------------------------------------------------------------
# Options as data
# --------------------------------------------------------------------------------------------------------------
def test_cem_options_count_and_the_shipped_stations_are_among_them(definition, options):
    # 3 axes x (4 distinct corners + centre) per pair, #3 lateral only; two pairs of a plate on different axes
    assert {p: len(c) for p, c in options.pairs.items()} == {1: 15, 2: 15, 3: 5, 4: 15, 5: 15, 6: 15, 7: 15, 8: 15}
    assert [len(options.plate_choices(p)) for p in options.plates] == [15 * 15 - 3 * 25, 5 * 15 - 25,
                                                                       15 * 15 - 3 * 25, 15 * 15 - 3 * 25]
    assert options.count() == 150 * 50 * 150 * 150
    assert all(options.sources[p] for p in options.pairs)
    assert options.sources[3].startswith("report §2.2.3") and options.sources[7].startswith("report §4.3.4")
    today = current_stations(definition, options)
    assert stations_label(today).startswith("1 z@main.0.0, 2 y@main.0.0, 3 y@main.33.0, 4 z@main.33.0")
    # with_stations of the shipped stations gives back the same definition's stations
    same = with_stations(definition, today)
    for a, b in zip(same.accelerometers, definition.accelerometers):
        assert a.index == b.index and a.mount_angle_deg == b.mount_angle_deg
        assert np.allclose(a.direction, b.direction)


@pytest.mark.parametrize("change, key", [
    (lambda e: e.update(axes=["x", "w"]), "extras.station_options[0].axes"),
    (lambda e: e.update(plate="no_plate"), "extras.station_options[0].plate"),
    (lambda e: e.update(points=["main.40.0"]), "extras.station_options[0].points"),
    (lambda e: e.pop("source"), "extras.station_options[0].source"),
])
def test_bad_station_options_name_the_key(definition, change, key):
    raw = copy.deepcopy(definition.extras["raw"])
    change(raw["extras"]["station_options"][0])
    with pytest.raises(ModelFileError, match=key.replace("[", r"\[").replace("]", r"\]")):
        model_from_dict(raw, file="<stations>")


def test_centroid_station_key_errors(definition):
    raw = copy.deepcopy(definition.extras["raw"])
    raw["thruster"][0]["nodes"] = ["main.0.0", "main.0.1"]
    with pytest.raises(ModelFileError, match="thruster.0..nodes.*not both"):
        model_from_dict(raw, file="<stations>")
    del raw["thruster"][0]["node"]
    raw["thruster"][0]["nodes"] = ["main.0.0", "nowhere"]
    with pytest.raises(ModelFileError, match="unknown node 'nowhere'"):
        model_from_dict(raw, file="<stations>")


# --------------------------------------------------------------------------------------------------------------
# Rigid-plate geometry and sign invariance
# --------------------------------------------------------------------------------------------------------------
def _rows(modes, stations):
    from cemsim.plant import plant_from_modes

    plant = plant_from_modes(candidate_modes(modes, stations), identified=True)
    return plant.h, plant.c_acc, plant.c_disp


def test_rigid_plate_twins_and_centre(cem_modes, options):
    today = current_stations(cem_modes.structure.definition, options)
    structure = cem_modes.structure
    # z@main.0.3 differs from z@main.0.0 only along z: the same station on the rigid forward plate
    twin = replace(_placement(options, 2, "z@main.0.0"), point="main.0.3", nodes=("main.0.3",))
    h_a, *_ = _rows(cem_modes, {**today, 2: _placement(options, 2, "z@main.0.0")})
    h_b, *_ = _rows(cem_modes, {**today, 2: twin})
    scale = np.max(np.abs(h_a[:, 1]))
    assert np.max(np.abs(h_a[:, 1] - h_b[:, 1])) < 1e-3 * scale  # penalty-spring plate: rigid to ~1e-4
    # the centre: the average of the eight attach nodes = the plate's own translation
    h_c, *_ = _rows(cem_modes, {**today, 2: _placement(options, 2, "y@centre")})
    dofs = structure.payload_dofs("forward_plate")
    plate_y = cem_modes.phi[dofs[1]]
    assert h_c[:, 1] == pytest.approx(plate_y, rel=0, abs=1e-3 * np.max(np.abs(plate_y)))


def test_sign_of_a_pair_is_invisible_to_the_evidence(cem_modes):
    definition = cem_modes.structure.definition
    flip = {2, 7}
    thr = tuple(replace(t, direction=-t.direction) if t.index in flip else t for t in definition.thrusters)
    acc = tuple(replace(a, direction=-a.direction) if a.index in flip else a for a in definition.accelerometers)
    flipped = Modes(cem_modes.structure.replace(definition=replace(definition, thrusters=thr, accelerometers=acc)),
                    cem_modes.omega2, cem_modes.phi)
    a, b = lvf_evidence(cem_modes), lvf_evidence(flipped)
    for name in a:
        assert b[name]["variance_v2"] == pytest.approx(a[name]["variance_v2"], rel=1e-8, abs=1e-12)
    oa, ob = openloop_evidence(cem_modes), openloop_evidence(flipped)
    assert ob["ratio"] == pytest.approx(oa["ratio"], rel=1e-9)
    from cemsim.stations import a14_evidence

    ea, eb = a14_evidence(cem_modes, oa), a14_evidence(flipped, ob)
    assert eb["ratio_los"] == pytest.approx(ea["ratio_los"], rel=1e-6)
    assert eb["ratio_volts"] == pytest.approx(ea["ratio_volts"], rel=1e-6)
    assert eb["margins"]["sigma_min_input"] == pytest.approx(ea["margins"]["sigma_min_input"], rel=1e-6)


# --------------------------------------------------------------------------------------------------------------
# Evidence and the search with a known answer
# --------------------------------------------------------------------------------------------------------------
def test_a_moved_station_is_found_again(cem_modes, options):
    definition = cem_modes.structure.definition
    today = current_stations(definition, options)
    # station 2 moved on purpose (axial, at another corner); the other pairs stay the file's
    truth = {1: today[1], 2: _placement(options, 2, "x@main.0.2")}
    reference = evaluate_candidate(cem_modes, truth, "calibration")
    assert calibration_cost(reference, reference=reference) == pytest.approx(0.0, abs=1e-20)
    small = StationOptions(
        pairs={1: tuple(_placement(options, 1, lab) for lab in ("z@main.0.0", "y@main.0.0")),
               2: tuple(_placement(options, 2, lab) for lab in ("y@main.0.0", "x@main.0.0", "x@main.0.2",
                                                                "z@main.0.1"))},
        plates={"forward_plate": (1, 2)}, sources={1: "test", 2: "test"}, distinct_axes=True,
        distinct_axes_source="test")
    study = search_stations(cem_modes, options=small, reference=reference, validate=False, progress=False)
    assert study.best["stations"]["2"] == truth[2].as_dict() and study.best["stations"]["1"] == today[1].as_dict()
    assert study.best["cost"] == pytest.approx(0.0, abs=1e-20)
    assert study.today["cost"] > 0.1  # the shipped stations are far from the moved one's evidence
    # each of the cheap and the expensive evidence alone tells the moved station from the shipped one
    assert study.today["cost_cheap"] > 0.01 and study.today["cost"] - study.today["cost_cheap"] > 0.01
    # 6 allowed assignments (z/z and y/y are refused): one sweep finds it, the second confirms; the bound prunes
    assert study.steps[0]["options"] == 6 and study.steps[0]["changed"] and not study.steps[-1]["changed"]
    assert study.counts["pruned_by_bound"] > 0


def test_heldout_metric_and_adoption_rule():
    def validation(factor_y, factor_x, factor_v, stable=True):
        out = {}
        for name in HELD_OUT:
            out[name] = {"stable": stable,
                         "ratio_los": {"oss1x": factor_x, "oss1y": factor_y, "oss2x": 1 / factor_x,
                                       "oss2y": 1 / factor_y, "oss4x": factor_x, "oss4y": factor_y},
                         "ratio_volts": [factor_v] * 4 + [1 / factor_v] * 4}
        return heldout_metric(out)

    today = validation(1.9, 1.15, 4.5)
    assert today["median_ratio_y_los"] == pytest.approx(1.9)
    assert today["median_ratio_x_los"] == pytest.approx(1.15)
    assert today["median_ratio_commands"] == pytest.approx(4.5)
    assert adoption(today, validation(1.5, 1.19, 2.0)) == (True, {"y_los_improves": True, "commands_improve": True,
                                                                  "x_los_no_worse": True, "held_out_stable": True})
    assert not adoption(today, validation(1.5, 1.22, 2.0))[0]  # x 1.22 > 1.15 x 1.05
    assert not adoption(today, validation(1.5, 1.1, 4.6))[0]  # commands worse
    assert not adoption(today, validation(1.5, 1.1, 2.0, stable=False))[0]
    assert not adoption(today, validation(1.9, 1.1, 2.0))[0]  # y not better
    assert math.isclose(validation(1.0, 1.0, 1.0)["median_abs_log_ratio"]["y_los"], 0.0)


# --------------------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------------------
def test_cli_lists_the_options(capsys):
    code, out, err = run_cli(["stations"], capsys)
    assert code == 0, err
    assert "combinations: 168,750,000" in out and "report §4.3.4" in out
    code, out, err = run_cli(["stations", "--json"], capsys)
    import json

    data = json.loads(out)
    assert data["combinations"] == 168750000 and data["candidates"]["3"]["placements"][0] == "y@main.32.0"


@pytest.mark.parametrize("argv, message", [
    (["stations", "--plates", "forward_plate"], "belong to --evaluate"),
    (["stations", "--evaluate", "--plates", "nowhere"], "no station options on plate 'nowhere'"),
    (["stations", "--evaluate", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    (["stations", "--evaluate", "--max-sweeps", "0"], "--max-sweeps must be >= 1"),
])
def test_cli_bad_options_exit_2(argv, message, capsys):
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and message in err and "Traceback" not in err


def test_a_centre_station_shares_its_force_in_the_full_model_matrices(cem_modes, options):
    from cemsim.crosscheck import station_matrices

    today = current_stations(cem_modes.structure.definition, options)
    structure = candidate_modes(cem_modes, {**today, 2: _placement(options, 2, "y@centre")}).structure
    B, C, names, inputs, _ = station_matrices(structure)
    j = inputs.index("thruster_2")
    attach = next(p for p in structure.definition.payloads if p.name == "forward_plate").attach
    rows = np.concatenate([structure.node_dofs(n) for n in attach])
    assert np.count_nonzero(B[:, j]) == 8 and B[rows, j].sum() == pytest.approx(1.0, rel=1e-12)
    assert np.allclose(B[rows, j][1::3], 1 / 8) and C[names.index("accel_2")] @ B[:, j] == pytest.approx(1 / 8)
