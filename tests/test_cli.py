"""The ``cemsim`` command line: JSON output in the report's units; bad input -> one line on stderr, exit 2."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import FREE_TRUSS_TOML, run_cli

# A 10-lb mass on a 40-in cable (4 elements) of negligible mass, in inches and pounds.
PENDULUM_TOML = """\
[model]
name = "pendulum_in"
units = { length = "in", force = "lbf", mass = "lb" }
gravity = 386.089

[[node]]
name = "bob"
xyz = [0.0, 0.0, 0.0]
mass = 10.0

[[cable]]
name = "cable"
node = "bob"
length = 40.0
elements = 4
stiffness = 3000.0
mass = 1e-4
group = "Cable"
first_id = 1
device = { id = 10, stiffness = 5.0, lateral_stiffness = 1e6, mass = 1e-3 }
"""


run = run_cli


@pytest.fixture
def free_truss_file(tmp_path):
    path = tmp_path / "free.toml"
    path.write_text(FREE_TRUSS_TOML, encoding="utf-8")
    return path


@pytest.fixture
def pendulum_file(tmp_path):
    path = tmp_path / "pendulum.toml"
    path.write_text(PENDULUM_TOML, encoding="utf-8")
    return path


def test_modes_json(free_truss_file, capsys):
    code, out, err = run(["modes", "--model", str(free_truss_file), "--fmax", "50", "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    assert data["model"] == "free_truss"
    assert data["fmax_hz"] == 50.0
    modes = data["modes"]
    assert [m["index"] for m in modes] == list(range(1, len(modes) + 1))
    for m in modes:
        assert {"index", "freq_hz", "description"} <= set(m)
        assert isinstance(m["description"], str) and m["description"]
    freqs = np.array([m["freq_hz"] for m in modes])
    assert np.all(np.diff(freqs) >= 0) and freqs.max() <= 50.0
    assert np.count_nonzero(freqs < 1e-3) == 6  # a free truss: six rigid-body modes


def test_modes_json_pendulum_frequency(pendulum_file, capsys):
    # sqrt(g / L) / 2 pi with L = 40 in, g = 386.089 in/s^2 (cable mass 1e-5 of the bob's)
    code, out, err = run(["modes", "--model", str(pendulum_file), "--fmax", "2", "--json"], capsys)
    assert code == 0, err
    modes = json.loads(out)["modes"]
    expected = np.sqrt(386.089 / 40.0) / (2 * np.pi)
    np.testing.assert_allclose([modes[0]["freq_hz"], modes[1]["freq_hz"]], expected, rtol=1e-4)


def test_elements_json_units(pendulum_file, capsys):
    code, out, err = run(["elements", "--model", str(pendulum_file), "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    assert data["model"] == "pendulum_in"
    members = data["members"]
    assert [m["id"] for m in members] == [1, 2, 3, 4]
    for m in members:
        assert {"id", "group", "bay", "type", "length_in", "stiffness_lb_in", "static_force_lb"} <= set(m)
        assert m["group"] == "Cable" and m["type"] == "cable" and m["bay"] is None
        # 40 in in 4 elements; each element is 4 x the whole cable's 3000 lb/in
        assert m["length_in"] == pytest.approx(10.0, rel=1e-4)
        assert m["stiffness_lb_in"] == pytest.approx(4 * 3000.0, rel=1e-12)
        # a 10 lb mass under 386.089 in/s^2 weighs 386.089 / 386.0886 lbf/lb = 10.0000 lbf
        assert m["static_force_lb"] == pytest.approx(10.0, rel=1e-5)


def test_elements_json_truss(free_truss_file, capsys):
    code, out, err = run(["elements", "--model", str(free_truss_file), "--json"], capsys)
    assert code == 0, err
    members = {m["id"]: m for m in json.loads(out)["members"]}
    longeron, diagonal = members[1], members[301]
    assert (longeron["group"], longeron["bay"], longeron["type"]) == ("Longerons", 1, "longeron")
    assert longeron["length_in"] == pytest.approx(10.0, rel=1e-12)
    assert diagonal["length_in"] == pytest.approx(10.0 * np.sqrt(2.0), rel=1e-12)
    assert longeron["stiffness_lb_in"] == pytest.approx(264000.0, rel=1e-12)
    assert abs(longeron["static_force_lb"]) < 1e-9  # gravity 0: no preload


def test_modes_table_text(pendulum_file, capsys):
    code, out, err = run(["modes", "--model", str(pendulum_file), "--fmax", "2"], capsys)
    assert code == 0, err
    assert out.startswith("Model pendulum_in:")
    assert "10.0 lb" in out.splitlines()[0]


# ------------------------------------------------------------------------------------------------
# Bad input: exit status 2, one message naming the file / key, no traceback
# ------------------------------------------------------------------------------------------------
def _assert_clean_error(code, err, *words):
    assert code == 2
    assert "Traceback" not in err
    assert err.strip(), "no message on stderr"
    for w in words:
        assert w in err, err


@pytest.mark.parametrize("command", ["modes", "elements"])
def test_unknown_model_name(command, capsys):
    code, out, err = run([command, "--model", "no_such_model_xyz", "--json"], capsys)
    _assert_clean_error(code, err, "no_such_model_xyz")
    assert out == ""
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["modes", "elements"])
def test_malformed_file(command, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(FREE_TRUSS_TOML.replace("bays = 20", "bays = 20\nbay_lenght = 10.0"), encoding="utf-8")
    code, out, err = run([command, "--model", str(path), "--json"], capsys)
    _assert_clean_error(code, err, str(path), "truss[0].bay_lenght")
    assert out == ""


def test_malformed_table_is_a_clean_error(tmp_path, capsys):
    # a top-level key that must be a table given as a number
    path = tmp_path / "bad_parameters.toml"
    path.write_text("parameters = 5\n" + FREE_TRUSS_TOML, encoding="utf-8")
    code, _, err = run(["elements", "--model", str(path)], capsys)
    _assert_clean_error(code, err, str(path), "parameters")


def test_invalid_toml(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text("[model\n", encoding="utf-8")
    code, _, err = run(["modes", "--model", str(path)], capsys)
    _assert_clean_error(code, err, str(path), "invalid TOML")


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "missing.toml"
    code, _, err = run(["elements", "--model", str(path)], capsys)
    _assert_clean_error(code, err, str(path))


def test_structure_error(tmp_path, capsys):
    path = tmp_path / "hanging.toml"
    path.write_text(FREE_TRUSS_TOML.replace("gravity = 0.0", "gravity = 386.089"), encoding="utf-8")
    code, _, err = run(["modes", "--model", str(path)], capsys)
    _assert_clean_error(code, err, "free_truss", "no cables or ground springs")


@pytest.mark.parametrize(
    "value, words",
    [
        ("-1", ["--fmax", "-1"]),
        ("abc", ["--fmax", "abc"]),
        ("0", ["--fmax"]),
        ("nan", ["--fmax"]),
        ("inf", ["--fmax"]),
    ],
)
def test_bad_fmax(value, words, free_truss_file, capsys):
    code, out, err = run(["modes", "--model", str(free_truss_file), "--fmax", value], capsys)
    _assert_clean_error(code, err, *words)
    assert out == ""


def test_unknown_command(capsys):
    code, _, err = run(["frobnicate"], capsys)
    _assert_clean_error(code, err, "frobnicate")


# ------------------------------------------------------------------------------------------------
# The installed console script
# ------------------------------------------------------------------------------------------------
def test_console_script(free_truss_file):
    exe = shutil.which("cemsim")
    assert exe is not None, "the console script 'cemsim' is not on PATH (pip install -e .)"
    result = subprocess.run(
        [exe, "modes", "--model", str(free_truss_file), "--fmax", "50", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["model"] == "free_truss"
    assert len(data["modes"]) >= 7


def test_console_script_error_exit_status(tmp_path):
    exe = shutil.which("cemsim") or pytest.fail("the console script 'cemsim' is not on PATH")
    result = subprocess.run(
        [exe, "modes", "--model", str(tmp_path / "missing.toml")], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "missing.toml" in result.stderr


def test_module_entry_point(free_truss_file):
    result = subprocess.run(
        [sys.executable, "-m", "cemsim.cli", "elements", "--model", str(free_truss_file), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert len(json.loads(result.stdout)["members"]) == 265
