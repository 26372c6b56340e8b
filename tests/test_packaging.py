"""The package as a user gets it: a wheel built from this tree and installed in a clean virtual environment.

Issue 21: the six packages cemsim is built on (and, issue 18, Foxglove's schema packages for the recordings) are
core dependencies (``pip install .`` then ``cemsim reproduce`` writes everything), and the data folders
``models/`` and ``dampers/`` ship inside the wheel. The wheel is built without network (``--no-build-isolation``:
hatchling comes with the test extra) and installed with ``--no-deps`` into a venv that sees no other site-packages,
so what is checked is the wheel's own metadata and files.
"""

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ("numpy", "scipy", "exudyn", "trimesh", "meshcat", "mcap",
        # Foxglove's official schemas for the MCAP recordings (issue 18)
        "foxglove-schemas-protobuf", "mcap-protobuf-support", "protobuf")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the wheel's path, the installed distribution's requirements and files), from a clean venv."""
    pytest.importorskip("hatchling", reason="building the wheel offline needs hatchling (the test extra)")
    tmp = tmp_path_factory.mktemp("packaging")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
                    "--wheel-dir", str(tmp / "dist"), str(ROOT)], check=True, capture_output=True, timeout=300)
    (wheel,) = (tmp / "dist").glob("cemsim-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / ("Scripts/python.exe" if sys.platform == "win32" else "bin/python")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
                    "--quiet", str(wheel)], check=True, capture_output=True, timeout=300)
    probe = ("import importlib.metadata as m, json, sys; d = m.distribution('cemsim'); "
             "print(json.dumps({'requires': d.requires, 'files': [str(f) for f in d.files], 'prefix': sys.prefix}))")
    out = subprocess.run([str(python), "-I", "-c", probe], check=True, capture_output=True, text=True, timeout=60)
    return wheel, json.loads(out.stdout)


def test_the_installed_distribution_depends_on_the_core_packages(installed):
    from packaging.requirements import Requirement

    _wheel, info = installed
    assert Path(info["prefix"]).name == "venv"  # the clean venv answered, not this interpreter
    core = {}
    for text in info["requires"]:
        req = Requirement(text)
        # unconditional: no extra and no environment marker (an extra's requirement carries `extra == ...`)
        if req.marker is None:
            core[req.name.lower()] = req
    missing = [name for name in CORE if name not in core]
    assert not missing, f"not core dependencies of the wheel: {missing} (requires: {info['requires']})"
    assert "distributed" in core["dask"].extras  # the what-if and sensitivity studies' --workers
    for name in CORE:
        assert core[name].specifier, f"{name} has no lower bound"


def test_the_extras_hold_test_and_development_tools_only(installed):
    from packaging.requirements import Requirement

    _wheel, info = installed
    by_extra = {}
    for text in info["requires"]:
        req = Requirement(text)
        if req.marker is not None and "extra" in str(req.marker):
            extra = str(req.marker).split("==")[-1].strip().strip("\"'")
            by_extra.setdefault(extra, set()).add(req.name.lower())
    assert set(by_extra) == {"test", "dev"}, by_extra
    assert not (set().union(*by_extra.values()) & set(CORE))


def test_the_data_folders_are_in_the_wheel_and_installed(installed):
    wheel, info = installed
    shipped = [p.relative_to(ROOT).as_posix() for folder in ("models", "dampers") for p in (ROOT / folder).rglob("*")
               if p.is_file() and "__pycache__" not in p.parts]
    assert "models/cem_phase2.toml" in shipped and "dampers/layouts/phase2_60.toml" in shipped
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    missing = [f for f in shipped if f"cemsim/_data/{f}" not in names]
    assert not missing, f"not in {wheel.name}: {missing}"
    installed_files = set(info["files"])
    assert {f"cemsim/_data/{f}" for f in shipped} <= installed_files
    assert "cemsim/reproduce.py" in installed_files and "cemsim/viz/report_page.py" in installed_files
