"""Damper what-if studies (cemsim.whatif): closed forms of the MSE method, serial vs dask, bad input.

Each case solves its band eigenproblems anew (ARPACK, random start vector): repeated solves agree to ~1e-8, so
"the same result" is checked at 1e-6 relative.
"""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

from cemsim.cli import main
from cemsim.errors import CemsimError
from cemsim.whatif import Case, ScaledProperties, group_cases, loss_factor_cases, sweep, temperature_cases


@pytest.fixture(scope="module")
def loss_study(cem_structure, cem_modes):
    return sweep(cem_structure, loss_factor_cases((1.0, 2.0)), modes=cem_modes, progress=False)


def test_added_damping_is_linear_in_the_loss_factor(loss_study):
    """MSE (eq. 4.19): zeta_added = sum_i eta_i U_i / (2 U) with the band stiffness unchanged -> exactly linear
    (each case solves its band eigenproblems anew; with the fixed Lanczos start of cemsim.modal they are the same
    solutions, so the linearity holds to round-off)."""
    one, two = loss_study.cases
    assert set(one["added_damping_pct"]) == {"7", "8", "9", "10", "11", "20", "21", "22", "23"}
    for mode, z in one["added_damping_pct"].items():
        assert two["added_damping_pct"][mode] == pytest.approx(2.0 * z, rel=1e-7), mode
    # more damping, less open-loop LOS on every output
    for k, r in one["rms_arcsec"].items():
        assert two["rms_arcsec"][k] < r, k
    assert two["reduction"]["average_y"] > one["reduction"]["average_y"] > 0.5  # Table 4.17: y falls by > half


def test_unit_scaled_properties_are_the_measured_table(cem_structure, cem_modes, loss_study):
    from cemsim.openloop import open_loop_rms

    base = loss_study.cases[0]
    direct = open_loop_rms(cem_structure, modes=cem_modes, damped="phase2_60")["damped"]["rms_arcsec"]
    for k, v in direct.items():  # the same layout, properties and route as `cemsim openloop --damped phase2_60`
        assert base["rms_arcsec"][k] == pytest.approx(v, rel=1e-6), k


def test_design_properties_at_70F_agree_with_the_mse_study(cem_structure, cem_modes):
    from cemsim.damping.study import mse_study

    r = sweep(cem_structure, temperature_cases((70.0,)), modes=cem_modes, progress=False).cases[0]
    study = mse_study(properties="design", temperature_F=70.0, exact=False, structure=cem_structure)
    by_report = {str(m["report"]["index"]): m["added_damping_pct"] for m in study["modes"] if "report" in m}
    for mode, z in r["added_damping_pct"].items():
        if mode in by_report:
            assert z == pytest.approx(by_report[mode], rel=1e-6), mode


def test_dask_cluster_gives_the_serial_results(cem_structure, cem_modes, loss_study):
    import distributed  # a dependency of cemsim (pyproject.toml): missing is a failure, not a skip
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = sweep(cem_structure, loss_factor_cases((1.0, 2.0)), modes=cem_modes, client=client, progress=False)
    assert remote.backend.startswith("tcp://")
    for a, b in zip(remote.cases, loss_study.cases):
        for key in ("added_damping_pct", "rms_arcsec"):
            assert a[key] == pytest.approx(b[key], rel=1e-6), key


def test_group_cases_leave_each_group_out():
    from cemsim.damping.data import load_layout

    layout = load_layout("phase2_60")
    cases = group_cases(layout)
    assert len(cases) == len(layout.groups) + 1 and len(cases[0].layout.members) == 60
    assert sum(len(ids) for _, ids in layout.groups) == 60
    for case, (_, ids) in zip(cases[1:], layout.groups):
        assert len(case.layout.members) == 60 - len(ids)
        assert not set(ids) & set(case.layout.ids)
    with pytest.raises(CemsimError, match="no group"):
        layout.without_group(len(layout.groups))


def test_bad_what_if_input():
    from cemsim.damping.data import load_layout

    with pytest.raises(CemsimError, match="loss factor"):
        ScaledProperties(object(), loss=0.0)
    with pytest.raises(CemsimError, match="at least one case"):
        sweep(None, [])
    with pytest.raises(CemsimError):
        temperature_cases((200.0,))  # outside the DYAD 606 law's range
    assert Case("x", load_layout("phase2_60"), None).label == "x"


@pytest.mark.parametrize("argv, words", [
    (["whatif", "loss", "--values", "abc"], "--values must be comma-separated numbers"),
    (["whatif", "loss", "--values", "nan"], "--values must be finite numbers"),
    (["whatif", "groups", "--values", "1"], "the groups study has none"),
    (["whatif", "loss", "--values", "1,,2"], "with none empty"),
    (["whatif", "temperature", "--values", ""], "with none empty"),
    (["whatif", "loss", "--workers", "-1"], "--workers must be >= 0"),
    (["whatif", "loss", "--workers", "2", "--scheduler", "tcp://x:1"], "not both"),
    (["whatif", "loss", "--layout", "nope"], "no damper layout of that name"),
    (["whatif", "bogus"], "invalid choice"),
])
def test_whatif_cli_bad_input_exits_2(argv, words, capsys):
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and words in err and "Traceback" not in err


def test_whatif_cli_json(capsys):
    assert main(["whatif", "loss", "--values", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == "serial" and len(out["cases"]) == 1 and out["cases"][0]["dampers"] == 60
