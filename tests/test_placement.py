"""Damper placement (cemsim.placement): the Ritz reanalysis against the full banded MSE, the greedy step's estimate
against the reanalysis, a placement that meets its requirements by the full and the exact check, layout files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from cemsim.damping.data import DamperLayout, layout_toml, load_bands, load_layout, write_layout
from cemsim.damping.mse import BandProperties
from cemsim.placement import (
    INHERENT_PCT,
    Reanalysis,
    _full_check,
    _positions,
    _report_modes,
    candidate_members,
    optimize_placement,
)


@pytest.fixture(scope="module")
def reanalysis(cem_structure, cem_modes):
    bands = load_bands()
    cands = candidate_members(cem_structure)
    return Reanalysis(cem_structure, cem_modes, bands, BandProperties(bands, "measured"), [k for k, _ in cands]), cands


def test_candidates_are_the_longerons_and_diagonals_of_the_trusses(cem_structure, reanalysis):
    _, cands = reanalysis
    members = cem_structure.definition.members
    assert len(cands) == 616  # 308 longerons, 308 face diagonals of the main truss, laser tower, reflector truss
    for k, types in cands:
        m = members[k]
        assert m.component in ("main_truss", "laser_tower", "reflector_tower")
        assert types == (("phase2_diagonal",) if "diagonal" in m.kind else ("phase1_longeron", "phase2_longeron"))
    # every damper of phase2_60 stands on a candidate strut
    position = {k for k, _ in cands}
    assert all(k in position for k, _ in _positions(cem_structure, load_layout("phase2_60")))


def test_reanalysis_gives_the_banded_mse_of_phase2_60(cem_structure, cem_modes, reanalysis):
    """Modes + static corrections span the damped problem: the Ritz values match the full banded solution (which
    also re-equilibrates the static state, a ~1e-4 effect) to 1e-3 in frequency and 5e-3 in added damping."""
    r, _ = reanalysis
    layout = load_layout("phase2_60")
    chosen = [(r.position[k], t) for k, t in _positions(cem_structure, layout)]
    sol = r.solve(chosen)
    bands = load_bands()
    report = _report_modes(cem_modes)
    full = _full_check(cem_structure, cem_modes, layout, bands, BandProperties(bands, "measured"), report, exact=False)
    for m, u in report.items():
        assert sol["freq_hz"][u] == pytest.approx(full[m]["freq_hz"], rel=1e-3), m
        assert 100 * sol["added"][u] == pytest.approx(full[m]["added_damping_pct"], rel=5e-3, abs=1e-4), m
        assert sol["mac"][u] > 0.9
    # no dampers: the undamped modes
    empty = r.solve([])
    # (the static vectors lower the Lanczos modes by their residual, < 1e-8)
    assert empty["freq_hz"] == pytest.approx(cem_modes.freq_hz, rel=1e-7) and not np.any(empty["added"])


def test_the_greedy_estimate_is_the_reanalysed_gain(cem_modes, reanalysis):
    """Eq. 4.19 in the current mode with the elongation corrected quasi-statically for the damper's own stiffness,
    against the reanalysis of the layout with that one damper, for the best eight options of mode 20."""
    r, cands = reanalysis
    u = _report_modes(cem_modes)[20]
    sol = r.solve([], keep_vectors=True)
    options = [(j, t) for j, (_, ts) in enumerate(cands) for t in ts]
    gain = r.gains(sol, u, options)
    for i in np.argsort(-gain)[:8]:
        assert gain[i] == pytest.approx(r.solve([options[i]])["added"][u], rel=0.05)


def test_placement_meets_its_requirements_with_few_dampers(cem_structure, cem_modes, tmp_path):
    required = {20: 1.25, 10: 1.35}  # two of Table 4.16's requirements (the whole table: `cemsim optimize`)
    result = optimize_placement(cem_structure, modes=cem_modes, required=required, progress=False,
                                type_budget={"phase1_longeron": 0})
    assert result.requirements_met, result.message
    n = len(result.layout.members)
    assert 1 <= n < 20 and "phase1_longeron" not in result.layout.count_by_type()
    for row in result.modes:
        assert row["total_damping_pct"] >= row["required_pct"] and row["exact_total_pct"] >= row["required_pct"]
        assert row["total_damping_pct"] == pytest.approx(INHERENT_PCT + row["added_damping_pct"])
        assert row["reanalysis_total_pct"] == pytest.approx(row["total_damping_pct"], rel=5e-3)
    # phase2_60 beside it, by the same checks (Table 4.13 route)
    ref = {m["report_mode"]: m for m in result.reference["modes"]}
    assert result.reference["dampers"] == 60 and ref[20]["added_damping_pct"] > 6.0
    # the layout file is read back as every command reads it
    path = write_layout(result.layout, tmp_path / "found.toml")
    back = load_layout(path)
    assert back.members == result.layout.members
    back.check_against(cem_structure.definition, load_bands().types)
    data = result.as_dict()
    assert data["dampers"] == n and data["requirements_met"] is True
    assert {m["report_mode"] for m in data["modes"]} == set(required)
    json.dumps(data)


def test_the_los_objective_agrees_with_the_full_route(cem_structure, cem_modes):
    """Two dampers for the least open-loop LOS: the reanalysed LOS of the found layout is the one of the full banded
    MSE plant (cemsim openloop --damped), and it is below the undamped plant's."""
    from cemsim.openloop import KEYS, open_loop_rms

    result = optimize_placement(cem_structure, modes=cem_modes, objective="los", budget=2, progress=False)
    assert len(result.layout.members) == 2 and result.requirements_met is None
    full = open_loop_rms(cem_structure, modes=cem_modes, damped=result.layout)
    ratio = np.mean([full["damped"]["rms_arcsec"][k] / full["rms_arcsec"][k] for k in KEYS])
    assert result.los["optimized"] == pytest.approx(ratio, rel=5e-3)
    assert ratio < 0.97 and result.los["phase2_60"] < ratio  # 60 dampers do more than two


def test_layout_files_round_trip(tmp_path):
    layout = DamperLayout("odd \"name\"", "a\nb", "test", "", ((3, "a"), (4, "a"), (5, "b"), (9, "b"), (10, "b")),
                          (("first", (3, 4, 5)), ("second", (9,))))
    path = write_layout(layout, tmp_path / "odd.toml", header=["made by a test"])
    back = load_layout(path)
    assert back.members == layout.members and back.name == layout.name
    assert layout_toml(layout).count("[[group]]") == 4  # 3-4 a first, 5 b first, 9 b second, 10 b (no group)


def test_optimize_cli_refuses_bad_options_in_one_line(tmp_path, capsys):
    for argv, message in ((["--required", "10=abc"], "--required"), (["--required", "10=1.35,,"], "--required"),
                          (["--type-budget", "phase2_longeron=x"], "--type-budget"),
                          (["--out", str(tmp_path / "x.txt")], ".toml"), (["--budget", "0"], "--budget"),
                          (["--objective", "los", "--required", "10=1"], "--required"),
                          (["--out", str(tmp_path / "nowhere" / "x.toml")], "cannot write")):
        code, _, err = run_cli(["optimize", *argv], capsys)
        assert code == 2 and message in err and "Traceback" not in err, argv
