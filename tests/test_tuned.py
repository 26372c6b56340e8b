"""The tuned weights shipped in the H2 specifications ([tuned] tables, provenance "tuned").

The report tuned its weights by hand on LaRC's model; on this reconstruction its printed weights miss some
§3.1.2 requirements (strict xfails in tests/test_design.py and tests/test_hac.py, with the values).
``cemsim design NAME --auto-tune`` (cemsim.control.tune) finds weight-group factors that meet them on
cem_phase2; the factors it found are written in each file's [tuned] table and used by ``--tuned``. These tests
check that the shipped factors do meet every requirement on the model they name, and put the issue's expected
comparisons to the tuned set. The full evaluations of the tuned designs (build_controller(..., tuned=True),
evaluate_controller on the full plant) are read from the session's reproduction run (section 9 makes them),
so that they are computed once; the CLI test below designs and evaluates one on its own.
"""

import json
from types import SimpleNamespace

import pytest
from conftest import assert_at_least_as_good, assert_further_reduction

from cemsim.control import load_h2_spec
from cemsim.errors import ModelFileError

H2_SPECS = ("h2-a1.4", "h2-v1.1", "haclac-1.1", "haclac-1.2", "hacpas-1.6.1.2")


@pytest.fixture(scope="module")
def tuned(reproduction):
    results = json.loads((reproduction / "results.json").read_text())
    assert results["model"] == "cem_phase2"
    return {name: SimpleNamespace(**results["tuned_weights"][name]) for name in H2_SPECS}


@pytest.mark.parametrize("name", H2_SPECS)
def test_tuned_factors_are_declared_for_this_model(name):
    spec = load_h2_spec(name)
    assert spec.tuned_model == "cem_phase2" and "auto-tune" in spec.tuned_source
    assert set(spec.tuned_factors) == {"z_los", "z_u", "w_y"}
    t = spec.tuned()
    assert t.tuned_factors is None and "tuned weights for cem_phase2" in t.source
    # every channel gain of a tuned group is the printed one times its factor
    for group, k in spec.tuned_factors.items():
        printed, scaled = spec.weights[group], t.weights[group]
        printed = printed if isinstance(printed, list) else [printed]
        scaled = scaled if isinstance(scaled, list) else [scaled]
        for (g0, f0), (g1, f1) in zip(printed, scaled):
            assert f1 == f0 and g1 == pytest.approx(k * g0, rel=1e-12)


@pytest.mark.parametrize("name", H2_SPECS)
def test_tuned_designs_meet_every_requirement(tuned, name):
    e = tuned[name]
    print(f"\n{name} tuned: sigma_min {e.margins['input']['sigma_min']:.3f} / {e.margins['output']['sigma_min']:.3f}, "
          f"roll-off {e.rolloff_db:.2f} dB, CPOT {e.cpot_limit:.2f}, "
          f"reduction x {100 * e.reduction['average_x']:.1f} % y {100 * e.reduction['average_y']:.1f} %")
    assert e.model == "cem_phase2" and e.factors == load_h2_spec(name).tuned_factors
    assert e.role == "control" and len(e.requirements) == 8
    assert all(e.requirements.values()), {k: v for k, v in e.requirements.items() if not v}


def test_tuned_a14_reduction_x(tuned):
    assert tuned["h2-a1.4"].reduction["average_x"] >= 0.45


@pytest.mark.xfail(strict=True, reason="tuned A1.4 average RMS LOS reduction y = 56.2 % < 60 % (x 61.9 %): J_p "
                                       "(eq. 3.2) is dominated by the x outputs and the A1.4 modal weights leave the "
                                       "pitch bending (report mode 8, 2.8 % closed loop) unweighted")
def test_tuned_a14_reduction_y(tuned):
    assert tuned["h2-a1.4"].reduction["average_y"] >= 0.60


@pytest.mark.parametrize("name", ["haclac-1.1", "haclac-1.2"])
def test_tuned_haclac_at_least_as_good_as_tuned_a14(tuned, name):
    assert_at_least_as_good(tuned[name], tuned["h2-a1.4"])


def test_tuned_hacpas_further_reduction_relative_to_tuned_a14(tuned):
    assert_further_reduction(tuned["hacpas-1.6.1.2"], tuned["h2-a1.4"])


@pytest.mark.parametrize("table, message", [
    ('[tuned]\nfactors = { z_los = -1.0 }\nmodel = "cem_phase2"\n', "tuned.factors.z_los"),
    ('[tuned]\nfactors = { z_bogus = 1.0 }\nmodel = "cem_phase2"\n', "tuned.factors.z_bogus: unknown key"),
    ('[tuned]\nfactors = { z_los = 1.0 }\n', "tuned.model"),
    ('[tuned]\nfactors = 2.0\nmodel = "cem_phase2"\n', "tuned.factors"),
    ('[tuned]\nfactors = { z_los = 1.0 }\nmodel = "cem_phase2"\nwhen = 1\n', "tuned.when: unknown key"),
])
def test_bad_tuned_tables_name_the_key(tmp_path, table, message):
    text = open(load_h2_spec("h2-a1.4").file).read()
    text = text[:text.index("[tuned]")] if "[tuned]" in text else text
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n" + table)
    with pytest.raises(ModelFileError, match=message):
        load_h2_spec(bad)


def test_a_spec_without_tuned_factors_says_how_to_get_them(tmp_path, capsys):
    from conftest import run_cli

    text = open(load_h2_spec("h2-a1.4").file).read()
    bad = tmp_path / "untuned.toml"
    bad.write_text(text[:text.index("[tuned]")])
    with pytest.raises(ModelFileError, match="--auto-tune"):
        load_h2_spec(bad).tuned()
    code, _, err = run_cli(["design", str(bad), "--tuned"], capsys)
    assert code == 2 and "--auto-tune" in err
    code, _, err = run_cli(["design", "lvf-1.1", "--tuned"], capsys)
    assert code == 2 and "H2 specification" in err


def test_design_tuned_cli_reports_the_factors_and_meets_the_requirements(capsys):
    import json

    from conftest import run_cli

    code, out, _ = run_cli(["design", "h2-a1.4", "--tuned", "--json"], capsys)
    assert code == 0
    result = json.loads(out)
    assert result["tuned"]["model"] == "cem_phase2"
    assert result["tuned"]["factors"] == load_h2_spec("h2-a1.4").tuned_factors
    assert result["role"] == "control" and all(result["requirements"].values())
