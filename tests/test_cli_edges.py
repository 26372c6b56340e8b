"""Issue 21's rough edges of the command line: whole names, the crosscheck default, help that says which option
applies to which target. The CEM model and its modes come from the session fixtures (the commands' own build is
replaced by them), so these run in well under a second each."""

import re

import pytest
from conftest import run_cli

import cemsim.modal
import cemsim.structure
from cemsim.cli import _build_parser


@pytest.fixture
def cem_commands(monkeypatch, cem_structure, cem_modes):
    """`cemsim modes` / `elements` on the session's CEM model instead of a fresh build."""
    monkeypatch.setattr(cemsim.structure, "build_structure", lambda *a, **k: cem_structure)
    monkeypatch.setattr(cemsim.modal, "solve_modes", lambda *a, **k: cem_modes)


def test_modes_prints_the_report_mode_names_whole(cem_commands, cem_structure, cem_modes, capsys):
    from cemsim.reference import match_modes, reference_modes

    code, out, err = run_cli(["modes"], capsys)
    assert code == 0, err
    matches = match_modes(cem_modes.table(), reference_modes(cem_structure.definition))
    lines = out.splitlines()
    assert any(m.description == "Yaw Second Bending/Torsion" for m in matches)  # the name the issue saw cut
    for m in matches:
        if m.matched_index is None:
            continue
        (row,) = [line for line in lines[2:] if line.split()[0] == str(m.matched_index)]
        ours = cem_modes.table()[m.matched_index - 1]["description"]
        assert re.search(rf"\b{m.index} {re.escape(m.description)} +{m.freq_hz:.3f} +[-+]\d+\.\d %$", row), row
        assert ours in row
    # the columns line up: every report frequency ends at the same column
    ends = {re.search(r"\d+\.\d{3}(?= +[-+]\d+\.\d %$)", line).end() for line in lines[2:] if line.endswith("%")}
    assert len(ends) == 1


def test_elements_prints_the_group_names_whole(cem_commands, cem_structure, capsys):
    code, out, err = run_cli(["elements"], capsys)
    assert code == 0, err
    groups = {r["group"] for r in cem_structure.member_table()}
    # two groups differ only in their last characters (+Y / -Y): cut at 44 they read the same
    assert "Front Suspension Truss Top,Bottom Diagonals -Y" in groups and max(map(len, groups)) > 44
    for g in groups:
        assert f" {g} " in out, g


def test_crosscheck_runs_the_frequency_check_without_the_flag(monkeypatch, cem_structure, capsys):
    import cemsim.crosscheck

    calls = []

    class _Result:
        peaks, max_peak_error_pct, convergence = [], 0.1, []

        def as_dict(self):
            return {}

    def fake(structure, **options):
        calls.append(options)
        return _Result()

    monkeypatch.setattr(cemsim.structure, "build_structure", lambda *a, **k: cem_structure)
    monkeypatch.setattr(cemsim.crosscheck, "frequency_crosscheck", fake)
    for argv in (["crosscheck", "--damped", "none"], ["crosscheck", "--frequency", "--damped", "none"]):
        code, out, err = run_cli(argv, capsys)
        assert code == 0 and "max peak error 0.100 % (acceptance 2 %: ok)" in out, (argv, err)
    assert [set(c) - {"progress"} for c in calls] == [set(), set()]  # the undamped check, once per run


def _help(command):
    parser = _build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return sub.format_help()


def _groups(text):
    """{group title: [option, ...]} of an argparse help text."""
    groups, current = {}, None
    for line in text.splitlines():
        if line and not line.startswith(" ") and line.endswith(":"):
            current = groups.setdefault(line[:-1], [])
        elif current is not None and re.match(r"^  --?\w", line):
            current.append(line.split()[0])
    return groups


def test_view_and_plot_help_say_which_options_apply_to_which_target():
    view = _groups(_help("view"))
    assert view["options of both targets (view modes, view model)"] == ["--model", "--out", "--cables", "--live",
                                                                        "--bind"]
    assert view["options of `view modes` only"] == ["--modes", "--scale", "--frames", "--fmax"]
    plot = _groups(_help("plot"))
    assert plot["options of every target (plot model, plot frf, plot sigma, plot mac)"] == ["--model", "--out"]
    assert plot["options of `plot frf` and `plot sigma` (--damped and --fmax: `plot mac` too)"] == [
        "--damped", "--ids", "--fmin", "--fmax"]
    assert plot["options of `plot frf` only"] == ["--pairs"]
    assert plot["options of `plot mac` only"] == ["--versus", "--dofs"]
    simulate = _help("simulate")
    assert "random, frf, cpot: random generator seed" in " ".join(simulate.split())


@pytest.mark.parametrize("argv, message", [
    (["view", "model", "--scale", "2"], "--scale: for 'view modes', not 'view model'"),
    (["view", "modes", "--out", "m.glb", "--frames", "8"], "--frames: for the animated page"),
    (["plot", "model", "--ids"], "--ids: for 'plot frf' and 'plot sigma', not 'plot model'"),
    (["plot", "sigma", "--pairs", "accel_1:thruster_1"], "--pairs is for 'plot frf'"),
])
def test_an_option_of_another_target_is_refused_before_the_model_is_built(argv, message, monkeypatch, tmp_path,
                                                                           capsys):
    def no_build(*a, **k):
        raise AssertionError("the model was built")

    monkeypatch.setattr(cemsim.structure, "build_structure", no_build)
    monkeypatch.chdir(tmp_path)
    code, _out, err = run_cli(argv, capsys)
    assert code == 2 and message in err and "Traceback" not in err, err
