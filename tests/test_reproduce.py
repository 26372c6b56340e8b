"""The main job end to end: `cemsim reproduce` and `cemsim plot model`."""

import json

import pytest

from cemsim.cli import main
from cemsim.plant import TABLE_2_1_IDENTIFIED
from cemsim.reproduce import CONTROLLERS, TABLE_4_7


def test_reproduce_writes_report_results_and_picture(reproduction):
    report = (reproduction / "report.md").read_text()
    results = json.loads((reproduction / "results.json").read_text())
    assert "Table 2.1" in report and "Table 4.7" in report
    assert (reproduction / "model.png").stat().st_size > 50_000
    # every Table 2.1 row stands beside ours with the ratio
    rows = results["table_2_1"]
    assert [r["report_index"] for r in rows] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 20, 21, 22, 23]
    for r in rows:
        if r["freq_hz"] is not None:
            assert r["report_freq_hz"] == pytest.approx(TABLE_2_1_IDENTIFIED[r["report_index"]][1], abs=5e-4)
            assert f"{r['report_freq_hz']:.3f}" in report
    assert set(results["table_4_7"]) == set(TABLE_4_7)
    # every controller of the report, evaluated, beside its table
    assert set(results["controllers"]) == {name for name, _ in CONTROLLERS}
    for name, table in CONTROLLERS:
        assert results["controllers"][name]["report"]["predicted_closed_loop"]  # the report's values beside ours
        assert f"{name} ({table})" in report
    # the LVF gains designed beside Table 3.4; the tuned weights beside the printed ones; the LAC loops
    gains = [r for r in results["lvf_design"]["lvf-1.1"] if r["unit"] == "V/(in/s)"]
    assert len(gains) == 8 and gains[0]["table_3_4"] == 0.18661
    tuned = results["tuned_weights"]
    for name, _ in CONTROLLERS:
        assert tuned[name]["model"] == "cem_phase2" and tuned[name]["failed"] == []
    assert set(tuned["lvf-1.2 design"]["requirements"]) == {"elastic_modes_stable", "controller_stable",
                                                            "states_le_60"}
    assert "## 9. Weights tuned for this model" in report
    # the time-domain tests: simulated beside the covariance and the report's measured values
    td = results["time_domain"]
    for name in ("h2-a1.4", "haclac-1.2", "hacpas-1.6.1.2"):
        r = td[name]["random"]
        assert set(r["rms_arcsec"]) == set(r["predicted_arcsec"]) and len(r["rms_volts"]) == 8
        assert [m["report_mode"] for m in td[name]["decay"]["modes"]] == [7, 8, 9]
        assert td[name]["cpot"]["unstable_gain"] > 1.0
    assert max(td["fullsim"]["errors"].values()) < 0.5 and (reproduction / "dwell.png").stat().st_size > 10_000
    assert "## 10. Time-domain tests" in report
    groups = results["whatif_groups"]["cases"]
    assert groups[0]["dampers"] == 60 and all(g["dampers"] < 60 for g in groups[1:])
    assert "## 11. Damper what-if" in report
    # the sensitivity to every tuned parameter; its base point is the A1.4 evaluation of section 8
    from cemsim.sensitivity import tuned_parameters
    from cemsim.structure import load_model

    sens = results["parameter_sensitivity"]
    assert [p["name"] for p in sens["parameters"]] == tuned_parameters(load_model(None))
    a14 = results["controllers"]["h2-a1.4"]["reduction"]
    assert sens["base"]["controller"]["reduction_y"] == pytest.approx(a14["average_y"], rel=1e-6)
    assert "## 12. Parameter sensitivity" in report and (reproduction / "sensitivity.png").stat().st_size > 20_000
    assert (reproduction / "modes.html").stat().st_size > 100_000 and "(modes.html)" in report


def test_reproduce_places_dampers_and_runs_the_monte_carlo(reproduction):
    import sqlite3

    import numpy as np

    from cemsim.damping.data import load_layout

    report = (reproduction / "report.md").read_text()
    results = json.loads((reproduction / "results.json").read_text())
    placement = results["damper_placement"]
    assert "## 15. Damper placement" in report and placement["requirements_met"] is True
    assert placement["dampers"] < 60 and f"{placement['dampers']} dampers" in report
    layout = load_layout(reproduction / "optimized_layout.toml")
    assert [list(m) for m in layout.members] == placement["layout"]["members"]
    for m in placement["modes"]:  # Table 4.16's requirement met by the banded MSE and by the exact check
        assert m["total_damping_pct"] >= m["required_pct"] and m["exact_total_pct"] >= m["required_pct"]
    mc = results["monte_carlo"]
    assert "## 16. Monte Carlo of the reconstruction" in report and (reproduction / "monte_carlo.png").exists()
    con = sqlite3.connect(reproduction / "monte_carlo.sqlite")
    try:
        ids = [r[0] for r in con.execute("SELECT case_id FROM cases")]
        y = [r[0] for r in con.execute('SELECT "m_controller_reduction_y" FROM cases WHERE status = \'done\'')]
    finally:
        con.close()
    assert len(ids) == len(set(ids)) == mc["run"]["total"] == mc["summary"]["cases"] >= 40
    assert mc["run"]["backend"].startswith("tcp://127.0.0.1:")  # a local cluster on loopback
    s = mc["summary"]["metrics"]["controller_reduction_y"]
    assert s["quantiles"]["50"] == pytest.approx(float(np.median([v for v in y if v is not None])), rel=1e-12)
    assert f"{100 * s['quantiles']['50']:.1f} %" in report
    # the nominal model's A1.4 (section 7) lies among the perturbed models'
    a14 = results["controllers"]["h2-a1.4"]["reduction"]["average_y"]
    assert s["min"] <= a14 <= s["max"]


def test_plot_model_cli(tmp_path, capsys):
    out = tmp_path / "m.png"
    assert main(["plot", "model", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_model_bad_model_is_exit_2(tmp_path, capsys):
    assert main(["plot", "model", "--model", str(tmp_path / "none.toml"), "--out", str(tmp_path / "x.png")]) == 2
    assert "none.toml" in capsys.readouterr().err


@pytest.mark.parametrize("what", ["frf", "sigma"])
def test_plot_frf_and_sigma_cli(what, tmp_path, capsys):
    out = tmp_path / f"{what}.png"
    argv = ["plot", what, "--damped", "phase2_60", "--fmin", "0.5", "--fmax", "12", "--out", str(out)]
    if what == "frf":
        argv += ["--pairs", "accel_3:thruster_3,oss2_y:thruster_5"]
    assert main(argv) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000


@pytest.mark.parametrize("argv, message", [
    (["plot", "frf", "--pairs", "accel_3:thruster_9"], "unknown input signal 'thruster_9'"),
    (["plot", "frf", "--pairs", "accel_3"], "--pairs takes output:input pairs"),
    (["plot", "sigma", "--pairs", "accel_3:thruster_3"], "--pairs is for 'plot frf'"),
    (["plot", "sigma", "--fmin", "10", "--fmax", "1"], "must be below --fmax"),
    (["plot", "frf", "--damped", "nope"], "no damper layout"),
])
def test_plot_bad_arguments_exit_2(argv, message, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err


def test_plot_bad_image_type_exit_2(tmp_path, capsys):
    assert main(["plot", "sigma", "--out", str(tmp_path / "x.foo")]) == 2
    assert "cannot write an image of type 'foo'" in capsys.readouterr().err


def test_reproduction_station_study_section(reproduction):
    # issue 15: the shipped stations beside the recorded alternatives, each evaluated in the run
    report = (reproduction / "report.md").read_text(encoding="utf-8")
    assert "## 14. Sensor/actuator stations identified from the closed-loop evidence" in report
    rows = json.loads((reproduction / "results.json").read_text(encoding="utf-8"))["station_study"]
    assert [r["name"] for r in rows] == ["shipped", "calibration winner", "forward plate only"]
    for r in rows:
        assert r["held_out"]["all_stable"] and 1.0 <= r["held_out"]["median_ratio_y_los"] < 10.0
    # the winner has the smaller calibration cost, as the search found (models/README.md, 6.321 vs 5.131)
    assert rows[1]["cost"] < rows[0]["cost"]


def _page_against_the_markdown(folder):
    """Issue 21: index.html holds report.md's sections, tables and pictures (inline) and carries the 3D page."""
    import base64
    import gzip
    import html
    import re

    from conftest import PageTables, markdown_table_rows

    report = (folder / "report.md").read_text(encoding="utf-8")
    text = (folder / "index.html").read_text(encoding="utf-8")
    lines = report.split("\n")
    assert "not written" not in report and "not drawn" not in report
    for name in ("report.md", "results.json", "index.html", "model.png", "sigma.png", "dwell.png", "sensitivity.png",
                 "modes.html"):
        assert (folder / name).stat().st_size > 10_000, name
    assert not re.search(r"https?://", text) and not re.search(r"<script[^>]+src=|<link[^>]|url\(", text)
    parsed = PageTables()
    parsed.feed(text)
    assert [len(t) for t in parsed.tables] == markdown_table_rows(lines)
    pictures = re.findall(r"^!\[[^\]]*\]\(([^)]+)\)$", report, re.M)
    assert {"dwell.png", "sensitivity.png", "model.png", "sigma.png", "monte_carlo.png"} <= set(pictures)
    assert len(pictures) == len(set(pictures))
    assert [base64.b64decode(src.split(",", 1)[1]) for src in parsed.images] == [
        (folder / p).read_bytes() for p in pictures]
    headings = [line[3:] for line in lines if line.startswith("## ")]
    toc = re.search(r'<nav class="toc">(.*?)</nav>', text, re.S).group(1)
    assert [html.unescape(t) for t in re.findall(r'<a href="#[^"]+">(.*?)</a>', toc)] == headings + [
        "Mode shapes in 3D"]
    packed = re.search(r'id="viewer-data">([^<]+)</script>', text).group(1)
    assert gzip.decompress(base64.b64decode(packed)) == (folder / "modes.html").read_bytes()
    return lines


def test_reproduce_writes_the_page_of_the_whole_report(reproduction):
    lines = _page_against_the_markdown(reproduction)
    assert sum(1 for line in lines if line.startswith("## ")) >= 13  # sections 1-12 and the pictures


def test_the_page_of_the_whole_report_renders_in_chromium(reproduction, tmp_path):
    from conftest import CHROMIUM, markdown_table_rows, probe_page

    if CHROMIUM is None:
        pytest.skip("no chromium binary (Debian package 'chromium', which .ci/run installs)")
    lines = (reproduction / "report.md").read_text(encoding="utf-8").split("\n")
    probe, console = probe_page(reproduction / "index.html", tmp_path, budget_ms=8000)
    assert probe["errors"] == [] and console == [], (probe["errors"], console)
    assert [t["rows"] for t in probe["tables"]] == markdown_table_rows(lines)
    assert all(t["height"] > 0 and t["width"] > 0 for t in probe["tables"])
    pictures = [line for line in lines if line.startswith("![")]
    assert len(probe["images"]) == len(pictures) >= 5
    assert all(i["natural_width"] > 500 and i["width"] > 300 for i in probe["images"])
    assert probe["toc"] == ["#" + s for s in probe["sections"]]
    assert probe["viewer"]["loaded"] and probe["viewer"]["canvases"] >= 1, probe["viewer"]
