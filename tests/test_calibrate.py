"""Calibration mechanics on a model with a closed-form answer: a pendulum tuned to a frequency."""

import math

import pytest

from cemsim.calibrate import calibrate, write_parameters
from cemsim.cli import main
from cemsim.errors import CemsimError, ModelFileError
from cemsim.structure import load_model

G = 386.089  # in/s^2
TARGET_HZ = 0.5
REFERENCE_TAIL = 'tolerance_pct = 1.0, source = "closed form"'

PENDULUM = f"""
[model]
name = "pendulum"
units = {{ length = "in", force = "lbf", mass = "lb" }}
gravity = {G}

[parameters.cable_length]
value = 30.0
bounds = [5.0, 200.0]
source = "assumed: first guess"
description = "cable length (in)"

[parameters.bob_mass]
value = 10.0
source = "assumed: the mass does not change a pendulum's frequency"

[[node]]
name = "bob"
xyz = [0.0, 0.0, 0.0]
mass = "$bob_mass"

[[ground_spring]]
id = 100
node = "bob"
stiffness = [0.0, 1.0e6, 1.0e6]

[[cable]]
name = "c"
node = "bob"
length = "$cable_length"
elements = 1
stiffness = 1.0e6
mass = 1.0e-4
group = "Cable"
first_id = 1
device = {{ id = 2, stiffness = 1.0e7, lateral_stiffness = 1.0e9, mass = 1.0e-4 }}

[extras]
reference_modes = [
  {{ index = 1, description = "longitudinal pendulum", freq_hz = {TARGET_HZ}, {REFERENCE_TAIL} }},
]
"""


@pytest.fixture()
def pendulum_file(tmp_path):
    path = tmp_path / "pendulum.toml"
    path.write_text(PENDULUM)
    return path


def test_calibration_finds_the_pendulum_length(pendulum_file):
    # a pendulum swinging along x only (y and z held by a ground spring): f = sqrt(g / L) / 2 pi
    result = calibrate(pendulum_file, max_evaluations=60, progress=False)
    expected = G / (2 * math.pi * TARGET_HZ) ** 2
    assert result.parameters["cable_length"]["tuned"] == pytest.approx(expected, rel=2e-3)
    assert result.after[0].within_tolerance
    assert result.cost_after < result.cost_before


def test_write_back_marks_provenance_and_keeps_the_rest(pendulum_file):
    before = pendulum_file.read_text()
    write_parameters(pendulum_file, {"cable_length": 12.345})
    after = pendulum_file.read_text()
    definition = load_model(pendulum_file)
    p = definition.parameters["cable_length"]
    assert p.value == pytest.approx(12.345)
    assert p.source.startswith("tuned by cemsim calibrate") and "prior: assumed: first guess" in p.source
    assert definition.parameters["bob_mass"].source == "assumed: the mass does not change a pendulum's frequency"
    # only the value and source lines of the tuned table changed
    changed = [a for a, b in zip(before.splitlines(), after.splitlines()) if a != b]
    assert len(changed) == 2 and all(line.startswith(("value", "source")) for line in changed)


def test_calibrate_cli_writes_tuned_values(pendulum_file, capsys):
    assert main(["calibrate", "--model", str(pendulum_file), "--write", "--max-evaluations", "60"]) == 0
    out = capsys.readouterr().out
    assert "cable_length" in out and "written" in out
    tuned = load_model(pendulum_file).parameters["cable_length"].value
    assert tuned == pytest.approx(G / (2 * math.pi * TARGET_HZ) ** 2, rel=2e-3)


def test_calibration_rejects_untunable_parameters(pendulum_file):
    with pytest.raises(ModelFileError, match="bob_mass.*no bounds"):
        calibrate(pendulum_file, names=["bob_mass"], progress=False)
    with pytest.raises(ModelFileError, match="no such parameter"):
        calibrate(pendulum_file, names=["nope"], progress=False)
    with pytest.raises(CemsimError, match="not tuned"):
        calibrate(pendulum_file, start={"bob_mass": 3.0}, progress=False)


@pytest.mark.parametrize("budget", [1, 2, 5])
def test_max_evaluations_is_the_most_models_evaluated(pendulum_file, monkeypatch, budget):
    """``--max-evaluations N`` builds at most N models (before: 5 built 19: least_squares does not count the
    finite-difference Jacobian, and the initial and tuned models came on top)."""
    import cemsim.calibrate as cal

    calls = []
    real = cal.evaluate

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(cal, "evaluate", counting)
    result = calibrate(pendulum_file, max_evaluations=budget, progress=False)
    assert len(calls) == result.evaluations <= budget
    assert result.cost_after <= result.cost_before
    if budget < 3:  # the pendulum has one tuned parameter: a step needs the start and one Jacobian column
        assert "budget" in result.message
