"""Spec-file sweeps and Monte Carlo studies (cemsim.sweep): the schema, the draws, the case ids, the damper property
model, the SQLite store (a sweep killed by SIGTERM and restarted holds every case once), serial vs a dask cluster on
loopback, the summary and the plot."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from cemsim.errors import ModelFileError
from cemsim.sweep import (
    CaseProperties,
    Distribution,
    generate_cases,
    load_sweep_spec,
    run_sweep,
    summarize,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "sweeps"

#: a tiny, cheap sweep: eight models (node mass and gimbal mass varied), modes and the open-loop LOS (~0.4 s a case)
TINY = """\
[sweep]
name = "tiny"
cases = 8
seed = 5

[compute]
modes = true
openloop = true

[parameters.node_mass]
distribution = "lognormal"
sigma = 0.1

[parameters.gimbal_mass]
distribution = "uniform"
low = 90.0
high = 105.0
"""


def _write(tmp_path, text, name="spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def cluster():
    """A real dask.distributed LocalCluster on loopback, the dashboard off (its HTTP routes stay on 127.0.0.1)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cl:
        assert cl.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cl


# ---------------------------------------------------------------------------------------------------------------
# schema
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("edit, key", [
    (("[sweep]", "[sweep]\nnmae = 1"), "sweep.nmae"),
    (("[compute]", "[compute]\nfrequency = true"), "compute.frequency"),
    (("[compute]", "[extra]\na = 1\n[compute]"), "extra"),
    (("[parameters.node_mass]", "[parameters.node_masss]"), "parameters.node_masss"),
    (("sigma = 0.1", "sigma = 0.1\nstd = 0.1"), "parameters.node_mass.std"),
    (("low = 90.0", "low = 9.0"), "parameters.gimbal_mass.low"),  # below the declared bounds [10, 200]
    (('distribution = "uniform"', 'distribution = "triangular"'), "parameters.gimbal_mass.distribution"),
    (("cases = 8", "cases = 0"), "sweep.cases"),
    (("openloop = true", "openloop = true\nexact = true"), "compute.exact"),
    (("openloop = true", 'openloop = true\ncontroller = "lvf-1.1"'), "compute.controller"),
    (("seed = 5", 'seed = 5\nmodel = "no_such_model"'), "sweep.model"),
])
def test_a_bad_spec_names_its_file_and_key(tmp_path, edit, key):
    path = _write(tmp_path, TINY.replace(*edit))
    with pytest.raises(ModelFileError) as exc:
        load_sweep_spec(path)
    assert exc.value.key == key and str(path) in str(exc.value)


def test_damper_quantities_are_checked(tmp_path):
    damped = TINY.replace("openloop = true", "openloop = true\nmse = true") + (
        '\n[dampers]\ntemperature_F = { distribution = "uniform", low = 65.0, high = 75.0 }\n')
    with pytest.raises(ModelFileError) as exc:
        load_sweep_spec(_write(tmp_path, damped))
    assert exc.value.key == "dampers.temperature_F.low" and "65" in str(exc.value)  # the law's range is 70-79.5 F
    no_mse = TINY + "\n[dampers]\nunit_loss_sigma = 0.1\n"
    with pytest.raises(ModelFileError) as exc:
        load_sweep_spec(_write(tmp_path, no_mse))
    assert exc.value.key == "dampers"


def test_cli_refuses_a_bad_spec_in_one_line(tmp_path, capsys):
    path = _write(tmp_path, TINY.replace("[compute]", "[compute]\nfrequency = true"))
    code, out, err = run_cli(["sweep", str(path), "--out", str(tmp_path / "r.sqlite")], capsys)
    assert code == 2 and "compute.frequency" in err and str(path) in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r.sqlite").exists()
    code, _, err = run_cli(["sweep", str(path), "--out", str(tmp_path / "r.csv")], capsys)
    assert code == 2 and "--out" in err


def test_shipped_specs_load_and_the_smoke_sweep_is_small():
    smoke = load_sweep_spec(EXAMPLES / "smoke.toml")
    assert len(generate_cases(smoke)) <= 20 and smoke.compute["mse"] and smoke.unit_loss_sigma > 0
    mc = load_sweep_spec(EXAMPLES / "reconstruction_mc.toml")
    assert mc.cases >= 200 and mc.compute["controller"] == "h2-a1.4" and mc.compute["modes"]
    # every tuned parameter of the model (declared with bounds) is varied
    from cemsim.sensitivity import tuned_parameters
    from cemsim.structure import load_model

    assert set(tuned_parameters(load_model())) <= set(mc.parameters)


# ---------------------------------------------------------------------------------------------------------------
# draws and case ids
# ---------------------------------------------------------------------------------------------------------------
def test_truncated_distributions_have_their_quantiles():
    from scipy import stats

    u = np.linspace(0.005, 0.995, 199)
    d = Distribution("lognormal", 2.0, 0.3, support=(1.0, 3.0))
    x = np.array([d.sample(p) for p in u])
    assert x.min() >= 1.0 and x.max() <= 3.0 and np.all(np.diff(x) > 0)
    # truncated: the quantile u of the sample is the quantile of ln x ~ N(ln 2, 0.3) inside [ln 1, ln 3]
    lo, hi = stats.norm.cdf(np.log([1.0, 3.0]), np.log(2.0), 0.3)
    assert stats.norm.cdf(np.log(x), np.log(2.0), 0.3) == pytest.approx(lo + u * (hi - lo), abs=1e-12)
    free = Distribution("lognormal", 2.0, 0.3)
    assert free.sample(0.5) == pytest.approx(2.0, rel=1e-12)  # the median
    assert Distribution("normal", 1.0, 0.5, support=(-math.inf, math.inf)).sample(stats.norm.cdf(1.0)) == \
        pytest.approx(1.5, rel=1e-12)
    assert Distribution("loguniform", 1.0, 100.0).sample(0.5) == pytest.approx(10.0, rel=1e-12)


def test_case_ids_follow_the_parameters(tmp_path):
    spec = load_sweep_spec(_write(tmp_path, TINY))
    cases = generate_cases(spec)
    assert len({c.case_id for c in cases}) == 8
    bounds = (10.0, 200.0)
    for c in cases:
        assert 90.0 <= c.values["gimbal_mass"] <= 105.0 and bounds[0] <= c.values["gimbal_mass"] <= bounds[1]
        assert 0.05 <= c.values["node_mass"] <= 12.0
    # more cases keep the first ones (each case draws from its own generator)
    more = generate_cases(load_sweep_spec(_write(tmp_path, TINY.replace("cases = 8", "cases = 14"), "more.toml")))
    assert [c.case_id for c in more[:8]] == [c.case_id for c in cases]
    # another seed, other draws and other ids
    other = generate_cases(load_sweep_spec(_write(tmp_path, TINY.replace("seed = 5", "seed = 6"), "other.toml")))
    assert not {c.case_id for c in other} & {c.case_id for c in cases}
    # a repeated grid value is one case
    grid = TINY.replace("cases = 8\n", "").replace('distribution = "lognormal"\nsigma = 0.1',
                                                    'distribution = "grid"\nvalues = [0.1, 0.2, 0.1]')
    grid = grid.replace('distribution = "uniform"\nlow = 90.0\nhigh = 105.0', 'distribution = "grid"\nvalues = [95.0]')
    g = generate_cases(load_sweep_spec(_write(tmp_path, grid, "grid.toml")))
    assert [c.values["node_mass"] for c in g] == [0.1, 0.2]


# ---------------------------------------------------------------------------------------------------------------
# damper properties of a case
# ---------------------------------------------------------------------------------------------------------------
def test_case_properties_at_the_table_temperature_are_the_table():
    from cemsim.damping.data import load_bands
    from cemsim.damping.mse import BandProperties, DesignProperties
    from cemsim.damping.vem import load_vem
    from cemsim.sweep import _ScaledLaw

    bands = load_bands()
    table = BandProperties(bands, "measured")
    same = CaseProperties(bands, "measured")  # 75 deg F (Table 4.12), batch 1
    warm = CaseProperties(bands, "measured", temperature_F=79.5)
    soft = CaseProperties(bands, "measured", temperature_F=79.5, vem_batch=0.8)
    d75, d795 = DesignProperties(75.0), DesignProperties(79.5)
    d795_soft = DesignProperties(79.5, law=_ScaledLaw(load_vem(), 0.8))
    for t in bands.types:
        for band in bands.bands:
            assert same.at_band(t, band) == pytest.approx(table.at_band(t, band), rel=1e-12)
            (k0, e0), (ka, ea) = table.at_band(t, band), d75.at_band(t, band)
            (kb, eb), (kc, ec) = d795.at_band(t, band), d795_soft.at_band(t, band)
            assert warm.at_band(t, band) == pytest.approx((k0 * kb / ka, e0 * eb / ea), rel=1e-12)
            assert soft.at_band(t, band) == pytest.approx((k0 * kc / ka, e0 * ec / ea), rel=1e-12)
            # the VEM softens when warm and in a softer batch: the damper's stiffness falls
            assert soft.at_band(t, band)[0] < warm.at_band(t, band)[0] < k0


def test_unit_factors_enter_banded_mse_as_a_second_route(cem_structure):
    """Equal per-unit factors on every damper are the what-if scaling of the whole table (cemsim.whatif)."""
    from cemsim.damping.data import load_bands, load_layout
    from cemsim.damping.mse import BandProperties, banded_mse
    from cemsim.whatif import ScaledProperties

    bands, layout = load_bands(), load_layout("phase2_60")
    n = len(layout.members)
    units = CaseProperties(bands, "measured", unit_stiffness=[1.2] * n, unit_loss=[0.7] * n)
    scaled = ScaledProperties(BandProperties(bands, "measured"), loss=0.7, stiffness=1.2)
    a, b = banded_mse(cem_structure, layout, bands, units), banded_mse(cem_structure, layout, bands, scaled)
    assert a.freq_hz == pytest.approx(b.freq_hz, rel=1e-9)
    assert a.added_damping_pct == pytest.approx(b.added_damping_pct, rel=1e-7, abs=1e-9)


# ---------------------------------------------------------------------------------------------------------------
# the store: kill, restart, serial vs cluster
# ---------------------------------------------------------------------------------------------------------------
def _rows(db):
    con = sqlite3.connect(db)
    try:
        return {r[0]: r[1:] for r in con.execute("SELECT case_id, status, results, finished_at FROM cases")}
    finally:
        con.close()


def test_a_sweep_killed_part_way_and_restarted_holds_every_case_once(tmp_path, cluster, capsys):
    spec_path = _write(tmp_path, TINY)
    db = tmp_path / "tiny.sqlite"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    argv = ["sweep", str(spec_path), "--out", str(db), "--scheduler", cluster.scheduler_address]
    proc = subprocess.Popen([sys.executable, "-m", "cemsim.cli", *argv], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    held = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if db.exists():
            try:
                held = len(_rows(db))
            except sqlite3.OperationalError:  # the table is being created
                held = 0
            if held >= 2:
                break
        time.sleep(0.02)
    assert proc.poll() is None, f"the sweep ended before it was killed: {proc.communicate()}"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "stopped by SIGTERM" in err and "Traceback" not in err
    before = _rows(db)
    assert 2 <= len(before) < 8
    code, out, err = run_cli([*argv, "--json"], capsys)
    assert code == 0, err
    run = json.loads(out)["run"]
    assert run["skipped"] == len(before) and run["run"] == 8 - len(before) and run["failed"] == 0
    after = _rows(db)
    con = sqlite3.connect(db)
    try:
        ids = [r[0] for r in con.execute("SELECT case_id FROM cases")]
        indices = sorted(r[0] for r in con.execute("SELECT case_index FROM cases"))
    finally:
        con.close()
    assert len(ids) == len(set(ids)) == 8 and indices == list(range(8))
    assert {k: after[k] for k in before} == before  # the finished cases were not run again
    assert set(after) == {c.case_id for c in generate_cases(load_sweep_spec(spec_path))}
    # the same results serially (a database of its own; its first four cases)
    serial = tmp_path / "serial.sqlite"
    run_sweep(spec_path, serial, progress=False, limit=4)
    got, want = _rows(db), _rows(serial)
    assert len(want) == 4 and set(want) <= set(got)
    for cid, (status, results, _) in want.items():
        a, b = json.loads(results), json.loads(got[cid][1])
        assert status == got[cid][0] == "done" and set(a) == set(b)
        for k, v in a.items():
            assert (v is None and b[k] is None) or b[k] == pytest.approx(v, rel=1e-9), k
    # summary: the quantiles of the stored values and where the report's value falls
    s = summarize(db)
    f7 = [json.loads(r[1])["f_7"] for r in after.values()]
    m = s["metrics"]["f_7"]
    assert m["n"] == 8 and m["quantiles"]["50"] == pytest.approx(float(np.median(f7)), rel=1e-12)
    assert m["report"] == 1.712 and m["report_percentile"] == pytest.approx(100 * np.mean(np.array(f7) <= 1.712))
    assert s["metrics"]["los_oss1y"]["report"] == 69.52  # Table 3.1 predicted


def test_a_damped_sweep_gives_the_serial_results_on_the_cluster(tmp_path, cluster):
    """The smoke sweep's damper path (temperature, VEM batch, unit scatter, banded MSE, damped LOS), two cases."""
    distributed = pytest.importorskip("distributed")
    spec = load_sweep_spec(EXAMPLES / "smoke.toml")
    with distributed.Client(cluster) as client:
        remote = run_sweep(spec, tmp_path / "remote.sqlite", client=client, progress=False, limit=2)
    assert remote.backend == cluster.scheduler_address and remote.run == 2
    run_sweep(spec, tmp_path / "serial.sqlite", progress=False, limit=2)
    got, want = _rows(tmp_path / "remote.sqlite"), _rows(tmp_path / "serial.sqlite")
    assert set(got) == set(want) and len(got) == 2
    for cid, (_, results, _) in want.items():
        a, b = json.loads(results), json.loads(got[cid][1])
        assert all(math.isfinite(a[f"added_{m}"]) for m in (7, 10, 20)) and a["damped_reduction_y"] > 0.3
        for k, v in a.items():
            assert (v is None and b[k] is None) or b[k] == pytest.approx(v, rel=1e-9), k


def test_a_finished_sweep_summarizes_and_plots_without_running(tmp_path, capsys):
    spec_path = _write(tmp_path, TINY.replace("cases = 8", "cases = 3"))
    db = tmp_path / "three.sqlite"
    run_sweep(spec_path, db, progress=False)
    png = tmp_path / "h.png"
    code, out, err = run_cli(["sweep", str(spec_path), "--out", str(db), "--summary", "--plot", str(png)], capsys)
    assert code == 0, err
    assert "3 already in" in out and "0 run" in out and "serial" in out  # nothing to run: no cluster started
    assert "f_7" in out and "1.712" in out and png.stat().st_size > 20_000
    # another spec on the same database is refused
    other = _write(tmp_path, TINY.replace("[parameters.gimbal_mass]", "[parameters.cable_mass]").replace(
        "low = 90.0\nhigh = 105.0", "low = 1.0\nhigh = 2.0"), "other.toml")
    code, _, err = run_cli(["sweep", str(other), "--out", str(db)], capsys)
    assert code == 2 and "another --out" in err
