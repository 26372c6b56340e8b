"""`cemsim mse` on the CEM model against Table 4.13, and its bad-input handling (issue 4)."""

import json

import pytest

from cemsim.cli import main

# Table 4.13 (P2032993, measured damper properties): added damping of the modes the issue names
TABLE_4_13 = {7: 0.86, 8: 2.09, 9: 1.98, 10: 3.42, 11: 3.79, 20: 6.62, 21: 4.02, 22: 3.11, 23: 3.56}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["mse", "--json"]) == 0
    return json.loads(out.getvalue())


def _paired(study):
    return {m["report"]["index"]: m for m in study["modes"] if "report" in m}


def test_json_shape(study):
    assert study["dampers"] == 60 and study["dampers_by_type"] == {"phase1_longeron": 12, "phase2_longeron": 32,
                                                                   "phase2_diagonal": 16}
    for m in study["modes"]:
        assert {"index", "freq_hz", "band", "added_damping_pct", "exact_damping_pct", "description"} <= set(m)


@pytest.mark.parametrize("report_mode", [7, 8, 9, 10, 11, 20, 21, 22, 23])
def test_added_damping_within_a_factor_1_5_of_table_4_13(study, report_mode):
    m = _paired(study)[report_mode]
    ratio = m["added_damping_pct"] / TABLE_4_13[report_mode]
    assert 1 / 1.5 <= ratio <= 1.5, f"report mode {report_mode}: cemsim {m['added_damping_pct']:.2f} %"


def test_laser_tower_mode_is_the_most_damped_and_suspension_modes_are_not(study):
    paired = _paired(study)
    named = [paired[k]["added_damping_pct"] for k in (7, 8, 9, 10, 11, 22)]
    assert paired[20]["added_damping_pct"] > max(named)
    for k in (1, 2, 3, 4, 5):
        assert paired[k]["added_damping_pct"] < 0.1


@pytest.mark.parametrize("argv, message", [
    (["mse", "--layout", "no_such_layout"], "no_such_layout"),
    (["mse", "--properties", "design", "--temperature", "90"], "90 deg F"),
    (["mse", "--temperature", "72"], "design equations only"),
    (["mse", "--groups", "x1", "--no-exact"], "--groups"),
    (["mse", "--groups", "999", "--no-exact"], "no mode 999"),
])
def test_bad_input_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_groups_shares_of_pitch_second_bending(capsys):
    # elastic shares are of the total (elastic + geometric) strain energy, eq. 4.19: they add up to
    # 100 % less the (small, either-signed) geometric part of a main-truss bending mode
    assert main(["mse", "--no-exact", "--groups", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    groups = out["groups"]["10"]["groups"]
    assert 95.0 < sum(groups.values()) < 105.0
    assert max(groups, key=groups.get) == "Main Truss,42 Bays,Longerons"  # Table 4.7: 62.35 %


def test_design_properties_with_the_exact_check(capsys):
    """The design-equation properties through the exact complex-mode check (it stopped at the first suspension
    mode, 0.13 Hz, below the VEM law's 0.5 Hz; those modes now take the law's lowest-frequency values). The
    pendulum and bounce modes carry next to no added damping; the roll and the first elastic modes stand within a
    factor 1.5 of Table 4.11 (the report's prediction with design properties; measured 0.83-1.21), and the exact
    complex modes within 15 % of MSE (measured <= 12 %)."""
    assert main(["mse", "--properties", "design", "--json"]) == 0
    paired = _paired(json.loads(capsys.readouterr().out))
    for k in (1, 2, 3, 4, 5):
        assert paired[k]["freq_hz"] < 0.5
        assert 0.0 <= paired[k]["exact_damping_pct"] < 0.02 and paired[k]["added_damping_pct"] < 0.02
    for k in (6, 7, 8, 9, 10, 11):
        m = paired[k]
        assert 1 / 1.5 <= m["added_damping_pct"] / m["report"]["added_damping_pct"] <= 1.5, k
        assert m["exact_damping_pct"] == pytest.approx(m["added_damping_pct"], rel=0.15), k
