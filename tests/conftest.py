"""Shared builders of small models with known closed-form behaviour, and the cached CEM model.

Every builder returns a plain model-file dictionary (the keys of a TOML model file), so that a test can
change one key before it calls :func:`build`. Unless a builder says otherwise the dictionaries are in SI
(the loader's default units: m, N, kg).
"""

from __future__ import annotations

import copy
import html
import re
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from cemsim.modal import solve_modes
from cemsim.structure import build_structure, model_from_dict

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

STANDARD_GRAVITY = 9.80665  # m/s^2
IN = 0.0254  # m
LBF = 4.4482216152605  # N
LB = 0.45359237  # kg


def run_cli(argv, capsys):
    """Run the CLI in-process: (exit status, stdout, stderr); argparse's SystemExit counts as a status."""
    from cemsim.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="session")
def reproduction(tmp_path_factory):
    """The folder of one ``cemsim reproduce --json`` run (about 3.5 min), shared by the session: tests/test_reproduce.py
    checks the report; tests/test_tuned.py, tests/test_hac.py and tests/test_sensitivity.py read evaluations from
    its results.json. CEMSIM_REPRODUCTION=DIR checks the folder of a run made before (e.g. an acceptance run of
    `cemsim reproduce --out DIR`) instead of making a new one."""
    import os

    from cemsim.cli import main

    given = os.environ.get("CEMSIM_REPRODUCTION")
    if given:
        if not (Path(given) / "results.json").is_file():
            pytest.fail(f"CEMSIM_REPRODUCTION={given}: no results.json there (not a `cemsim reproduce` folder)")
        return Path(given)
    out = tmp_path_factory.mktemp("reproduction")
    # the reconstruction Monte Carlo with 40 cases, not the default 200 (~25 s of the suite, not ~2 min)
    assert main(["reproduce", "--out", str(out), "--json", "--monte-carlo", "40"]) == 0
    return out


def assert_at_least_as_good(evaluation, reference):
    """Issue 6: a controller's average RMS LOS reductions (x and y) are at least the reference controller's."""
    for axis in ("average_x", "average_y"):
        assert evaluation.reduction[axis] >= reference.reduction[axis], axis


def assert_further_reduction(evaluation, reference, x=0.20, y=0.35):
    """Issue 6: the RMS LOS of ``evaluation`` is lower than ``reference``'s by at least ``x`` / ``y`` on average
    over the x / y outputs (HAC/PAS against H2 A1.4; report: 30 % and 50 %)."""
    from cemsim.control.evaluate import KEYS

    further = {k: 1 - evaluation.rms_arcsec[k] / reference.rms_arcsec[k] for k in KEYS}
    assert np.mean([further[k] for k in KEYS if k.endswith("x")]) >= x
    assert np.mean([further[k] for k in KEYS if k.endswith("y")]) >= y


def build(raw, name="test"):
    """Load a model dictionary and build its structural model (static equilibrium and matrices)."""
    return build_structure(model_from_dict(copy.deepcopy(raw), file=f"<{name}>"))


# ------------------------------------------------------------------------------------------------
# A free 20-bay square truss in inches (the content of the example model free.toml)
# ------------------------------------------------------------------------------------------------
FREE_TRUSS_TOML = """\
[model]
name = "free_truss"
units = { length = "in", force = "lbf", mass = "lb" }
gravity = 0.0

[member_class.strut]
stiffness = 264000.0
mass = 0.2

[[truss]]
name = "main"
component = "main_truss"
origin = [0, 0, 0]
axis = [1, 0, 0]
up = [0, 0, 1]
bay_length = 10.0
width = 10.0
bays = 20
node_mass = 0.5
[[truss.section]]
longeron = { first_id = 1, class = "strut", group = "Longerons" }
batten = { first_id = 101, class = "strut", group = "Battens" }
batten_diagonal = { first_id = 201, class = "strut", group = "Batten Diagonals" }
updown_diagonal = { first_id = 301, class = "strut", group = "Top,Bottom Diagonals" }
side_diagonal = { first_id = 401, class = "strut", group = "Side Diagonals" }
"""


def free_truss_dict():
    return tomllib.loads(FREE_TRUSS_TOML)


# ------------------------------------------------------------------------------------------------
# Axial spring-mass chain along x
# ------------------------------------------------------------------------------------------------
def axial_chain_dict(n, k, m, end_mass=None, spacing=1.0, lateral_factor=1e3, member_mass=None):
    """``n`` masses along x joined by ``n - 1`` members of stiffness ``k``; mass 1 is held by a ground
    spring of axial stiffness ``k`` (the first spring of the chain), the free end is mass ``n``.

    All masses are ``m`` except the free end (``end_mass``, default ``m``). The members' own mass
    (which the loader lumps half to each end) is subtracted from the node masses, so the lumped masses
    are exactly ``m`` and ``end_mass``. Every node has lateral (y, z) ground springs of
    ``lateral_factor * k``, which put the lateral modes far above the axial ones.
    """
    end_mass = m if end_mass is None else end_mass
    member_mass = 1e-3 * m if member_mass is None else member_mass
    lateral = lateral_factor * k
    nodes = []
    for i in range(1, n + 1):
        target = end_mass if i == n else m
        attached = int(i > 1) + int(i < n)  # members meeting at node i
        nodes.append(
            {"name": f"n{i}", "xyz": [i * spacing, 0.0, 0.0], "mass": target - attached * member_mass / 2}
        )
    members = [
        {"id": i, "group": "Chain", "class": "spring", "nodes": [f"n{i}", f"n{i + 1}"]} for i in range(1, n)
    ]
    springs = [
        {"id": 1000 + i, "node": f"n{i}", "stiffness": [k if i == 1 else 0.0, lateral, lateral]}
        for i in range(1, n + 1)
    ]
    return {
        "model": {"name": "axial_chain", "gravity": 0.0},
        "member_class": {"spring": {"stiffness": k, "mass": member_mass}},
        "node": nodes,
        "member": members,
        "ground_spring": springs,
    }


# ------------------------------------------------------------------------------------------------
# A heavy node hung on a cable
# ------------------------------------------------------------------------------------------------
def hung_mass_dict(
    mass=1.0,
    length=1.0,
    elements=4,
    cable_mass=1e-6,
    cable_stiffness=1e7,
    device_stiffness=1e3,
    device_lateral_stiffness=1e9,
    device_mass=1e-3,
    bob_lateral_stiffness=None,
    gravity=STANDARD_GRAVITY,
):
    """A node "bob" of mass ``mass`` at the origin on a vertical cable of ``length`` (SI).

    The cable generator adds ``elements - 1`` interior nodes and a device node at the top, which is tied
    to the ground by the suspension device (lateral ``device_lateral_stiffness``, vertical
    ``device_stiffness``). With ``bob_lateral_stiffness`` the bob is also held laterally (x, y) by a
    ground spring.
    """
    raw = {
        "model": {"name": "hung_mass", "gravity": gravity},
        "node": [{"name": "bob", "xyz": [0.0, 0.0, 0.0], "mass": mass}],
        "cable": [
            {
                "name": "cable",
                "node": "bob",
                "length": length,
                "elements": elements,
                "stiffness": cable_stiffness,
                "mass": cable_mass,
                "group": "Cable",
                "first_id": 1,
                "device": {
                    "id": 100,
                    "group": "Device",
                    "stiffness": device_stiffness,
                    "lateral_stiffness": device_lateral_stiffness,
                    "mass": device_mass,
                },
            }
        ],
    }
    if bob_lateral_stiffness is not None:
        raw["ground_spring"] = [
            {"id": 200, "node": "bob", "stiffness": [bob_lateral_stiffness, bob_lateral_stiffness, 0.0]}
        ]
    return raw


# ------------------------------------------------------------------------------------------------
# One cubic bay of the truss generator
# ------------------------------------------------------------------------------------------------
BAY_CLASSES = ("longeron", "batten", "batten_diagonal", "updown_diagonal", "side_diagonal")


def single_bay_dict(stiffness, width=1.0, node_mass=1.0, ground_stiffness=None, gravity=0.0):
    """One cubic bay (frames 0 and 1) with every member kind, each kind its own member class.

    ``stiffness`` maps member kind -> node-to-node stiffness (N/m). Frame 0's four nodes are held by
    ground springs (default 1e9 times the largest member stiffness: clamped for all practical purposes).
    Truss axis x, up z, so 'side' is y; frame nodes are named ``bay.<frame>.<corner>``.
    """
    if ground_stiffness is None:
        ground_stiffness = 1e9 * max(stiffness.values())
    section = {
        kind: {"first_id": 10 * (n + 1), "class": kind, "group": kind} for n, kind in enumerate(BAY_CLASSES)
    }
    return {
        "model": {"name": "single_bay", "gravity": gravity},
        "member_class": {kind: {"stiffness": stiffness[kind], "mass": 1e-3} for kind in BAY_CLASSES},
        "truss": [
            {
                "name": "bay",
                "origin": [0.0, 0.0, 0.0],
                "axis": [1.0, 0.0, 0.0],
                "up": [0.0, 0.0, 1.0],
                "bay_length": width,
                "width": width,
                "bays": 1,
                "node_mass": node_mass,
                "section": [section],
            }
        ],
        "ground_spring": [
            {"id": 100 + c, "node": f"bay.0.{c}", "stiffness": [ground_stiffness] * 3} for c in range(4)
        ],
    }


# ------------------------------------------------------------------------------------------------
# Helpers on results
# ------------------------------------------------------------------------------------------------
def kinetic_fraction(structure, phi, dofs):
    """Fraction of each mode's kinetic energy (phi^T M phi) on the given DOFs (lumped node masses)."""
    m = structure.M.diagonal()
    total = np.einsum("i,im->m", m, phi**2)
    return np.einsum("i,im->m", m[dofs], phi[dofs] ** 2) / total


# ------------------------------------------------------------------------------------------------
# The CEM model, built once per test session (the objects are immutable)
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def cem_structure():
    return build_structure()


@pytest.fixture(scope="session")
def cem_modes(cem_structure):
    return solve_modes(cem_structure)


@pytest.fixture(scope="session")
def a14_controller(cem_modes):
    """The H2/LQG A1.4 controller (report §3.3.4, printed weights) synthesized on the CEM (immutable)."""
    from cemsim.control import design_h2

    return design_h2("h2-a1.4", cem_modes)


@pytest.fixture(scope="session")
def a14_evaluation(cem_structure, cem_modes, a14_controller):
    """The H2/LQG A1.4 controller evaluated on the full plant (report §3.3.4), shared by the design tests."""
    from cemsim.control.evaluate import evaluate_controller

    return evaluate_controller(a14_controller, cem_structure, modes=cem_modes)


@pytest.fixture(scope="session")
def free_truss():
    return build(free_truss_dict(), "free_truss")


@pytest.fixture(scope="session")
def free_truss_modes(free_truss):
    return solve_modes(free_truss, fmax=120.0)


# ------------------------------------------------------------------------------------------------
# Headless Chromium (Debian package 'chromium'; .ci/run installs it): pages as a reader's browser shows them
# ------------------------------------------------------------------------------------------------
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian package 'chromium', which "
                                                             ".ci/run installs): the page is not loaded in a browser")

#: Injected first into a copy of a page: records errors (script errors, failed resources, rejected promises,
#: console.error) and, after the load event (and after opening the embedded 3D viewer, if there is one), what
#: rendered, as JSON in <pre id="probe">, which --dump-dom prints.
PROBE_JS = r"""
window.__probe = {errors: []};
window.addEventListener('error', e => window.__probe.errors.push('error: ' +
  (e.message || (e.target && (e.target.src || e.target.href)) || String(e))), true);
window.addEventListener('unhandledrejection', e => window.__probe.errors.push('rejection: ' + e.reason));
(function () {
  const original = console.error.bind(console);
  console.error = (...a) => { window.__probe.errors.push('console.error: ' + a.join(' ')); original(...a); };
})();
window.addEventListener('load', async () => {
  const p = window.__probe;
  const box = r => ({width: r.width, height: r.height});
  p.tables = [...document.querySelectorAll('table')].map(t => ({rows: t.rows.length,
    ...box(t.getBoundingClientRect())}));
  p.images = [...document.images].map(i => ({complete: i.complete, natural_width: i.naturalWidth,
    ...box(i.getBoundingClientRect())}));
  p.sections = [...document.querySelectorAll('h2')].map(h => h.id);
  p.toc = [...document.querySelectorAll('nav.toc a')].map(a => a.getAttribute('href'));
  p.ratio_cells = document.querySelectorAll('.r0, .r1, .r2, .r3, .r4').length;
  const viewer = document.querySelector('.viewer');
  const button = viewer && viewer.querySelector('button');
  if (button) {
    button.click();
    for (let k = 0; k < 400 && viewer.dataset.loaded !== 'yes'; k++) await new Promise(r => setTimeout(r, 25));
    const frame = viewer.querySelector('iframe');
    const doc = frame && frame.contentDocument;
    p.viewer = {loaded: viewer.dataset.loaded === 'yes', status: viewer.querySelector('.status').textContent,
                canvases: doc ? doc.querySelectorAll('canvas').length : 0,
                title: doc ? doc.title : null, ...box(frame ? frame.getBoundingClientRect() : new DOMRect())};
  }
  const pre = document.createElement('pre');
  pre.id = 'probe';
  pre.textContent = JSON.stringify(p);
  document.body.appendChild(pre);
});
"""


def chromium(args, tmp_path, *, window="1280,900", budget_ms=5000, timeout=180):
    """Run headless Chromium (flags of /work/shared/notes/viz-and-logging.md) with a fresh profile; the
    CompletedProcess (text), with console messages of every frame on stderr (--enable-logging)."""
    profile = Path(tempfile.mkdtemp(prefix="chromium-profile-", dir=tmp_path))
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                           "--disable-quic", "--no-first-run", "--disable-background-networking",
                           "--disable-component-update", "--disable-sync", "--disable-extensions",
                           f"--user-data-dir={profile}", f"--window-size={window}",
                           f"--virtual-time-budget={budget_ms}", "--enable-logging=stderr", "--v=0", *args],
                          check=True, capture_output=True, text=True, timeout=timeout)


#: Console lines that are the browser's, not the page's: software WebGL (swiftshader, headless without a GPU) notes
#: its own performance ("GPU stall due to ReadPixels") when three.js reads back a frame.
BROWSER_NOTES = re.compile(r'"\[\.WebGL-[0-9a-fx]+\]GL Driver Message \(OpenGL, Performance,')


def console_messages(stderr):
    """The page console messages Chromium logged (any level: its log does not tell them apart), without
    :data:`BROWSER_NOTES`."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line and not BROWSER_NOTES.search(line)]


def probe_page(page, tmp_path, **options):
    """Load a copy of ``page`` (written in ``tmp_path``) with :data:`PROBE_JS` injected first: (the probe's dict,
    console messages)."""
    import json

    text = Path(page).read_text(encoding="utf-8")
    assert "<head>" in text
    copy = Path(tmp_path) / ("probe-" + Path(page).name)
    copy.write_text(text.replace("<head>", f"<head><script>{PROBE_JS}</script>", 1), encoding="utf-8")
    done = chromium(["--dump-dom", copy.as_uri()], tmp_path, **options)
    found = re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, re.S)
    assert found, f"the probe did not run (no <pre id=probe> in the DOM); stderr: {done.stderr[-2000:]}"
    return json.loads(html.unescape(found.group(1))), console_messages(done.stderr)


class PageTables(HTMLParser):
    """The page's tables as lists of rows of (cell text, classes), and its images' src."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self._cell, self._classes = [], [], None, None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell, self._classes = [], set((attrs.get("class") or "").split())
        elif tag == "span" and self._cell is not None:
            self._classes |= set((attrs.get("class") or "").split())
        elif tag == "img":
            self.images.append(attrs.get("src", ""))

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append(("".join(self._cell).strip(), self._classes))
            self._cell = None


def markdown_table_rows(lines):
    """Row counts of the pipe tables in the block lines (header and body rows, not the |---| row)."""
    counts, run = [], 0
    for line in "\n".join(lines).split("\n") + [""]:
        if line.strip().startswith("|"):
            run += 0 if set(line.strip()) <= set("|-: ") else 1
        elif run:
            counts.append(run)
            run = 0
    return counts
