"""index.html: the reproduction report as one self-contained offline page, checked as a browser shows it.

The page is built from a small reproduction (sections 1 and 2 of `cemsim reproduce` on the session's CEM model, the
model picture and a one-mode 3D page), not from a whole run; tests/test_reproduce.py checks the whole run's page.
"""

import base64
import gzip
import html
import math
import re

import numpy as np
import pytest
from conftest import PageTables, chromium, markdown_table_rows, needs_chromium, probe_page

from cemsim.viz.report_page import RATIO_BANDS, ratio_class, report_page_html


@pytest.fixture(scope="module")
def small_report(tmp_path_factory, cem_structure, cem_modes):
    """(folder, block lines, page text): sections 1-2 of the reproduction, the model picture, a 3D page."""
    from cemsim.reference import match_modes, reference_modes
    from cemsim.reproduce import _energy_section, _modes_section
    from cemsim.viz.plots import plot_model
    from cemsim.viz.scene import mode_shape_html

    out = tmp_path_factory.mktemp("page")
    definition = cem_structure.definition
    matches = match_modes(cem_modes.table(), reference_modes(definition))
    lines = ["# cemsim reproduction report", "", "A small reproduction: sections 1 and 2, one picture, one mode.", ""]
    lines += _modes_section(definition, cem_structure, cem_modes, matches)
    lines += _energy_section(cem_modes, matches)[0]
    picture = plot_model(definition, out / "model.png").name
    lines += ["", "## Pictures", "", f"![model]({picture})"]
    mode_shape_html(cem_structure, cem_modes, [7], out / "modes.html", n_frames=4)
    lines += ["", "Mode 7 in 3D: [modes.html](modes.html)."]
    text = report_page_html(lines, out, viewer="modes.html")
    (out / "index.html").write_text(text, encoding="utf-8")
    return out, lines, text


def test_ratio_classes_follow_the_bands_symmetrically_in_log():
    # each band holds r and 1/r; its edges are inclusive
    for k, (factor, css, _) in enumerate(RATIO_BANDS):
        if math.isinf(factor):
            continue
        assert ratio_class(f"{factor}") == css and ratio_class(f"{1 / factor}") == css
        assert ratio_class(f"{factor * 1.001}") == RATIO_BANDS[k + 1][1]
        assert ratio_class(f"{1 / (factor * 1.001)}") == RATIO_BANDS[k + 1][1]
    assert ratio_class("1") == "r0" and ratio_class("1e3") == "r4"
    assert ratio_class("0") == "r4" and ratio_class("-0.5") == "r4"  # no meaningful ratio: the worst colour
    assert ratio_class("-") is None and ratio_class("nan") is None and ratio_class("inf") is None


def test_the_page_holds_every_table_and_picture_of_the_lines_offline(small_report):
    folder, lines, text = small_report
    # no network: no remote URL, no external script, style sheet or font; every picture inline
    assert not re.search(r"https?://", text)
    assert not re.search(r"<script[^>]+src=|<link[^>]|@import|url\(", text)
    parsed = PageTables()
    parsed.feed(text)
    assert [len(t) for t in parsed.tables] == markdown_table_rows(lines)
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", "\n".join(lines))
    assert len(parsed.images) == len(pictures) == 1
    for src, name in zip(parsed.images, pictures):
        mime, data = src.split(",", 1)
        assert mime == "data:image/png;base64" and base64.b64decode(data) == (folder / name).read_bytes()
    # every section in the table of contents, in order, and the 3D page carried inside (gzip + base64), byte-exact
    headings = [line[3:] for line in lines if line.startswith("## ")]
    toc = re.findall(r'<nav class="toc">(.*?)</nav>', text, re.S)[0]
    assert [html.unescape(t) for t in re.findall(r'<a href="#[^"]+">(.*?)</a>', toc)] == headings + [
        "Mode shapes in 3D"]
    packed = re.search(r'<script type="application/octet-stream" id="viewer-data">([^<]+)</script>', text).group(1)
    assert gzip.decompress(base64.b64decode(packed)) == (folder / "modes.html").read_bytes()
    assert 'href="#mode-shapes-in-3d">modes.html</a>' in text  # the link in the text goes to the embedded page
    assert 'href="modes.html"' in text  # and the file beside it is linked too


def test_table_2_1_ratios_are_coloured_and_the_report_columns_shaded(small_report):
    _folder, lines, text = small_report
    parsed = PageTables()
    parsed.feed(text)
    table = parsed.tables[0]  # Table 2.1 beside ours
    header = [cell for cell, _ in table[0]]
    i_ratio, i_report = header.index("ratio"), header.index("report FEM (Hz)")
    i_ours, i_ok = header.index("cemsim (Hz)"), header.index("ok")
    coloured = 0
    for row in table[1:]:
        cell, classes = row[i_ratio]
        if cell == "-":
            assert not classes & {b[1] for b in RATIO_BANDS}
            continue
        report = float(row[i_report][0])
        ratio = float(row[i_ours][0]) / report
        # the cell is ours / the report's: printed to 0.001, ours printed to 0.0001 Hz
        assert float(cell) == pytest.approx(ratio, abs=5e-4 + 5e-5 / report + 1e-9)
        far = max(float(cell), 1 / float(cell))
        band = next(b for b in RATIO_BANDS if far <= b[0] * (1 + 1e-12))
        assert band[1] in classes
        coloured += 1
        assert "ref" in row[i_report][1] and "ref" not in row[i_ours][1]
        assert ("bad" in row[i_ok][1]) == (row[i_ok][0] == "NO")
    assert coloured >= 14  # the 15 report modes, all matched on cem_phase2 (section 1)


@needs_chromium
def test_chromium_renders_every_table_picture_and_the_3d_viewer_without_errors(small_report, tmp_path):
    folder, lines, _text = small_report
    probe, console = probe_page(folder / "index.html", tmp_path)
    assert probe["errors"] == [] and console == [], (probe["errors"], console)
    assert [t["rows"] for t in probe["tables"]] == markdown_table_rows(lines)
    assert all(t["height"] > 20 * t["rows"] * 0.8 and t["width"] > 100 for t in probe["tables"]), probe["tables"]
    assert len(probe["images"]) == 1
    for image in probe["images"]:  # decoded (natural width) and laid out
        assert image["complete"] and image["natural_width"] > 500 and image["width"] > 500, image
    headings = [line[3:] for line in lines if line.startswith("## ")]
    assert len(probe["sections"]) == len(headings) + 1 == len(probe["toc"])
    assert probe["toc"] == ["#" + s for s in probe["sections"]]
    assert probe["ratio_cells"] >= 14
    viewer = probe["viewer"]  # the button unpacks the carried page into the iframe; meshcat draws on a canvas
    assert viewer["loaded"] and viewer["status"] == "" and viewer["canvases"] >= 1, viewer
    assert viewer["title"].startswith("cem_phase2 mode shapes") and viewer["height"] > 500


@needs_chromium
def test_chromium_screenshot_shows_the_legend_and_a_coloured_table(small_report, tmp_path):
    from PIL import Image

    folder, _lines, _text = small_report
    png = tmp_path / "top.png"
    chromium([f"--screenshot={png}", (folder / "index.html").as_uri()], tmp_path, window="1280,1400")
    pixels = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert pixels.shape[:2] == (1400, 1280)
    assert pixels.std() > 20  # not blank
    # every band's colour is on screen: the legend keys at the top, the Table 2.1 ratio cells below them
    for _factor, css, colour in RATIO_BANDS:
        rgb = np.array([int(colour[k:k + 2], 16) for k in (1, 3, 5)])
        hits = np.all(np.abs(pixels - rgb) <= 2, axis=-1)
        assert hits.sum() > 300, css
    green = np.all(np.abs(pixels - np.array([int(RATIO_BANDS[0][2][k:k + 2], 16) for k in (1, 3, 5)])) <= 2, -1)
    rows = np.nonzero(green.any(axis=1))[0]
    assert rows.max() - rows.min() > 300  # green both in the legend and in the table far below it


@needs_chromium
def test_the_probe_sees_script_errors_console_errors_and_broken_pictures(tmp_path):
    # the checks above can fail: a page with each fault is caught by the probe and by Chromium's console log
    page = tmp_path / "faulty.html"
    page.write_text("<!DOCTYPE html><html><head><title>x</title></head><body><img src='missing.png'>"
                    "<script>console.error('first fault'); undefined_name();</script></body></html>",
                    encoding="utf-8")
    probe, console = probe_page(page, tmp_path)
    text = " | ".join(probe["errors"])
    assert "console.error: first fault" in text and "undefined_name" in text and "missing.png" in text
    assert probe["images"][0]["natural_width"] == 0
    assert any("first fault" in line for line in console)
