"""3D scenes (trimesh GLB, offline meshcat mode-shape page) and MCAP recordings: numbers, not just files.

The small free truss of conftest (20 bays of 10 in, no payloads) carries the geometry checks; the CEM model (session
fixtures) the payload boxes and the recording of a real digital-loop run.
"""

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
import trimesh  # trimesh, meshcat and mcap are dependencies of cemsim: missing is a failure, not a skip
from conftest import FREE_TRUSS_TOML, run_cli

from cemsim.viz import recording, scene

IN = 0.0254
ARCSEC = math.pi / 180.0 / 3600.0


def _counts(structure, n_struts, n_payloads, sections=8):
    tube = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=sections)
    ico = trimesh.creation.icosahedron()
    box = trimesh.creation.box()
    n_nodes = structure.layout.n_nodes
    return (n_struts * len(tube.vertices) + n_nodes * len(ico.vertices) + n_payloads * len(box.vertices),
            n_struts * len(tube.faces) + n_nodes * len(ico.faces) + n_payloads * len(box.faces))


# ------------------------------------------------------------------------------------------------------------
# mesh and GLB
# ------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("up", ["z", "y"])
def test_glb_loads_back_with_the_counts_and_the_model_extent_in_metres(free_truss, tmp_path, up):
    path = scene.export_glb(free_truss, tmp_path / "truss.glb", up=up)
    mesh = trimesh.load(path, force="mesh", process=False)
    n_v, n_f = _counts(free_truss, len(free_truss.definition.members), 0)
    assert mesh.vertices.shape == (n_v, 3)
    assert mesh.faces.shape == (n_f, 3)
    # the free truss: 20 bays of 10 in along x, 10 in square section; tubes and nodes stick out by <= node radius
    xyz = free_truss.xyz
    assert np.allclose(np.ptp(xyz, axis=0) / IN, [200.0, 10.0, 10.0], rtol=0, atol=1e-9)
    radius = scene.truss_mesh(free_truss).metadata["node_radius_m"]
    expected = np.array([xyz.min(axis=0), xyz.max(axis=0)])
    if up == "y":  # glTF axes: (x, z, -y)
        expected = np.array([[expected[0, 0], expected[0, 2], -expected[1, 1]],
                             [expected[1, 0], expected[1, 2], -expected[0, 1]]])
    assert np.all(mesh.bounds[0] <= expected[0] + 1e-6) and np.all(mesh.bounds[0] >= expected[0] - radius - 1e-6)
    assert np.all(mesh.bounds[1] >= expected[1] - 1e-6) and np.all(mesh.bounds[1] <= expected[1] + radius + 1e-6)
    colours = {tuple(c) for c in np.asarray(mesh.visual.vertex_colors)[:, :3]}
    assert scene.COMPONENT_COLOURS["main_truss"] in colours


def test_glb_has_one_node_per_component_and_payload_under_the_model(cem_structure, tmp_path):
    path = scene.export_glb(cem_structure, tmp_path / "cem.glb")
    loaded = trimesh.load(path, process=False)
    definition = cem_structure.definition
    components = {m.component for m in definition.members if m.kind != "cable"}
    payloads = {f"payload_{p.name}" for p in definition.payloads}
    assert set(loaded.geometry) == components | payloads
    for name in components | payloads:
        assert loaded.graph.transforms.parents[name] == "model"
    merged = scene.truss_mesh(cem_structure)
    assert sum(len(g.faces) for g in loaded.geometry.values()) == len(merged.faces)
    assert sum(len(g.vertices) for g in loaded.geometry.values()) == len(merged.vertices)
    # every part is in its component's colour (struts) and joint grey; the plates are dark boxes of 8 vertices
    tower = {tuple(c) for c in np.asarray(loaded.geometry["laser_tower"].visual.vertex_colors)[:, :3]}
    assert scene.COMPONENT_COLOURS["laser_tower"] in tower and scene.COMPONENT_COLOURS["main_truss"] not in tower
    assert len(loaded.geometry["payload_forward_plate"].vertices) == 8


def test_mesh_of_the_cem_has_tubes_nodes_and_payload_boxes(cem_structure):
    mesh = scene.truss_mesh(cem_structure)
    struts = sum(m.kind != "cable" for m in cem_structure.definition.members)
    assert mesh.metadata["struts"] == struts
    assert mesh.metadata["payloads"] == len(cem_structure.definition.payloads) == 7
    n_v, n_f = _counts(cem_structure, struts, 7)
    # the cable nodes are not drawn without cables
    n_cable_nodes = sum(c == "cable" for c in cem_structure.definition.node_component)
    n_v -= n_cable_nodes * 12
    n_f -= n_cable_nodes * 20
    assert mesh.vertices.shape[0] == n_v and mesh.faces.shape[0] == n_f
    assert mesh.is_winding_consistent
    # the gimbals hang 20 in below the main truss (cg at z = -20 in): their boxes reach below it
    body = cem_structure.xyz[np.array(cem_structure.definition.node_component) != "cable"]
    assert mesh.bounds[0, 2] < body[:, 2].min() - 10 * IN
    assert np.allclose(mesh.bounds[1, 0] / IN, 620.0, atol=0.5)  # truss length 620 in


def test_glb_with_modes_holds_one_mesh_per_mode_displaced_by_scale_phi(free_truss, free_truss_modes, tmp_path):
    path = scene.export_glb(free_truss, tmp_path / "modes.glb", up="z", modes=free_truss_modes, mode_numbers=[7],
                            scale=0.5)
    loaded = trimesh.load(path, process=False)
    assert set(loaded.geometry) == {"main_truss", "mode_7"}  # the free truss is one component, no payloads
    phi = free_truss_modes.phi[:3 * free_truss.layout.n_nodes, 6].reshape(-1, 3)
    shift = loaded.geometry["mode_7"].vertices - scene.truss_mesh(free_truss).vertices
    # the node icosahedra follow their node: their vertices move by exactly 0.5 phi of the node
    n_strut_vertices = len(free_truss.definition.members) * len(trimesh.creation.cylinder(1, 1, sections=8).vertices)
    node_shift = shift[n_strut_vertices:].reshape(free_truss.layout.n_nodes, 12, 3)
    assert np.allclose(node_shift, 0.5 * phi[:, None, :], rtol=0, atol=1e-6)


# ------------------------------------------------------------------------------------------------------------
# mode-shape frames and the offline page
# ------------------------------------------------------------------------------------------------------------
def test_mode_frames_equal_xyz_plus_sine_times_scale_phi(free_truss, free_truss_modes):
    n_frames, s = 8, 0.3
    f = scene.mode_shape_frames(free_truss, free_truss_modes, 7, scale=s, n_frames=n_frames)
    ends = f.segments.reshape(-1)
    phi = free_truss_modes.phi[:3 * free_truss.layout.n_nodes, 6].reshape(-1, 3)
    assert f.levels.size == n_frames // 2 + 1
    for k in range(n_frames):
        expected = free_truss.xyz[ends] + math.sin(2 * math.pi * k / n_frames) * s * phi[ends]
        assert np.allclose(f.positions[f.sequence[k]], expected, rtol=0, atol=1e-12)
    assert f.freq_hz == pytest.approx(free_truss_modes.freq_hz[6], rel=1e-12)


def test_default_scale_makes_the_peak_8_percent_of_the_length(free_truss, free_truss_modes):
    f = scene.mode_shape_frames(free_truss, free_truss_modes, 8)
    peak = np.linalg.norm(f.positions[-1] - f.positions[len(f.levels) // 2], axis=1).max()
    assert peak == pytest.approx(0.08 * 200 * IN, rel=1e-9)


def test_html_is_self_contained_and_holds_the_frames_and_the_animation(free_truss, free_truss_modes, tmp_path):
    n_frames, s = 8, 0.3
    path, frames = scene.mode_shape_html(free_truss, free_truss_modes, [7, 8], tmp_path / "modes.html", scale=s,
                                         n_frames=n_frames)
    text = path.read_text(encoding="utf-8")
    assert "https://" not in text
    assert set(re.findall(r"http://[^\s\"'<>)]+", text)) <= {"http://www.w3.org/1999/xhtml"}
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=", text)
    assert "MeshCat.Viewer" in text and "mode 7" in text and "mode 8" in text
    commands = scene.decode_page_commands(text)
    types = [c["type"] for c in commands]
    assert types.count("set_animation") == 1
    assert types.index("set_animation") > max(i for i, t in enumerate(types) if t == "set_object")
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    for f in frames:
        for j in range(len(f.levels)):
            obj = objects[f"/meshcat/cemsim/mode_{f.mode_number}/frame_{j:02d}"]
            assert obj["object"]["type"] == "LineSegments"
            packed = obj["geometries"][0]["data"]["attributes"]["position"]["array"]
            assert np.allclose(packed.reshape(-1, 3), f.positions[j], rtol=0, atol=1e-6)  # float32
    tracks = {a["path"]: a["clip"]["tracks"][0] for a in commands[types.index("set_animation")]["animations"]}
    f = frames[1]
    for j in range(len(f.levels)):
        track = tracks[f"/meshcat/cemsim/mode_8/frame_{j:02d}"]
        assert track["name"] == ".visible" and track["type"] == "boolean"
        shown = [key["time"] for key in track["keys"] if key["value"]]
        assert shown == [k for k in range(n_frames + 1) if f.sequence[k % n_frames] == j]


def test_bad_mode_numbers_and_frame_counts_are_clear_errors(free_truss, free_truss_modes, tmp_path):
    from cemsim.errors import CemsimError

    with pytest.raises(CemsimError, match="does not exist"):
        scene.mode_shape_frames(free_truss, free_truss_modes, len(free_truss_modes) + 1)
    with pytest.raises(CemsimError, match="multiple of 4"):
        scene.mode_shape_frames(free_truss, free_truss_modes, 7, n_frames=6)
    with pytest.raises(CemsimError, match=f"from 4 to {scene.MAX_FRAMES}"):
        scene.mode_shape_frames(free_truss, free_truss_modes, 7, n_frames=1_000_000)
    with pytest.raises(CemsimError, match="more than 10 times the model's size"):  # float32 would overflow
        scene.mode_shape_frames(free_truss, free_truss_modes, 7, scale=1e300)
    with pytest.raises(CemsimError, match=r"\.html"):
        scene.mode_shape_html(free_truss, free_truss_modes, [7], tmp_path / "x.htm")


#: Injected into a copy of a mode page: after the load, the canvas as a PNG, the view direction (model axes) and
#: the panel's bottom, in the page's opening view, then after choosing mode 8 in the picker, then all modes.
_PICKER_PROBE = r"""<script>
window.addEventListener('load', () => setTimeout(() => {
  const T = MeshCat.THREE, out = {};
  function state() {
    viewer.animator.pause();
    const images = [0.25, 0.75].map(phase => {  // a quarter and three quarters of the cycle: + and - the peak
      viewer.animator.seek(phase * viewer.animator.duration);
      return viewer.capture_image();
    });
    const d = new T.Vector3();
    viewer.camera.getWorldDirection(d);
    d.applyQuaternion(viewer.scene.quaternion.clone().invert());  // three.js's y-up world -> the model's z-up
    const panel = document.getElementById('cemsim-panel').getBoundingClientRect();
    return {images: images, shown: document.body.dataset.shown, look: d.toArray(),
            panel_bottom: panel.bottom, width: viewer.renderer.domElement.width};
  }
  function pick(value) {
    const radio = document.querySelector('input[name="cemsim-mode"][value="' + value + '"]');
    radio.checked = true;
    radio.dispatchEvent(new Event('change'));
  }
  out.opening = state();
  pick('mode_8'); out.mode_8 = state();
  pick('all'); out.all = state();
  const pre = document.createElement('pre');
  pre.id = 'picker-probe';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
}, 200));
</script>"""


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium binary (Debian package 'chromium')")
def test_the_page_opens_on_a_three_quarter_view_that_fills_the_window_and_the_picker_works(cem_structure, cem_modes,
                                                                                            tmp_path):
    import base64
    import html as html_module
    import io
    import json

    from conftest import chromium
    from PIL import Image

    path, _ = scene.mode_shape_html(cem_structure, cem_modes, [7, 8, 9], tmp_path / "modes.html", n_frames=8)
    probe = tmp_path / "probe.html"
    probe.write_text(path.read_text(encoding="utf-8").replace("</body>", _PICKER_PROBE + "</body>"), encoding="utf-8")
    done = chromium(["--dump-dom", probe.as_uri()], tmp_path, window="1280,800", budget_ms=4000)
    found = re.search(r'<pre id="picker-probe">(.*?)</pre>', done.stdout, re.S)
    assert found, done.stderr[-2000:]
    states = json.loads(html_module.unescape(found.group(1)))

    def classify(state):  # masks of what both phases of the cycle draw
        masks = [_classify(np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",")[1]))).convert("RGB")),
                           state) for uri in state["images"]]
        return {k: masks[0][k] | masks[1][k] for k in masks[0]}, masks[0]["drawn"].shape

    def _classify(pixels, state):
        r, g, b = (pixels[..., k].astype(int) for k in range(3))
        below = np.zeros(r.shape, bool)
        below[int(state["panel_bottom"] * r.shape[1] / state["width"]) + 2:] = True  # the panel is HTML, not drawn
        # the background is a vertical blue gradient (one colour a row, B 87-115 above R): the drawing is what differs
        # from its row's median; the undeformed truss is grey (R near B), mode 8 red, mode 9 green
        background = np.median(pixels, axis=1, keepdims=True).astype(int)
        drawn = below & (np.abs(pixels.astype(int) - background).max(axis=2) > 30)
        return {"drawn": drawn, "grey": below & (np.abs(r - b) < 40) & (np.abs(g - b) < 40) & (r > 90),
                "red": below & (r > b + 40) & (r > g + 40), "green": below & (g > b + 40) & (g > r + 40)}

    # the opening view: mode 7 alone, seen from the page's 3/4 direction, its drawing filling the window
    opening, (height, width) = classify(states["opening"])
    assert states["opening"]["shown"] == "mode_7"
    look = -scene.view_direction()
    assert np.allclose(states["opening"]["look"], look / np.linalg.norm(look), atol=1e-6)
    assert look[2] < -0.3 and abs(look[0]) > 0.3 and abs(look[1]) > 0.5  # from above, off the truss's axis
    assert opening["grey"].sum() > 5000, "the undeformed truss is not drawn"
    rows, cols = np.nonzero(opening["drawn"])
    free = height - states["opening"]["panel_bottom"]
    span_x, span_y = np.ptp(cols) / width, np.ptp(rows) / free
    assert max(span_x, span_y) > 0.88, (span_x, span_y)  # fitted to 92 % of the free width or height
    assert abs(0.5 * (cols.min() + cols.max()) / width - 0.5) < 0.05  # centred across
    assert abs((0.5 * (rows.min() + rows.max()) - states["opening"]["panel_bottom"]) / free - 0.5) < 0.05  # and down
    assert opening["red"].sum() < 20 and opening["green"].sum() < 20  # modes 8 and 9 hidden
    # the picker: mode 8 alone (red), refitted to the window
    picked, _ = classify(states["mode_8"])
    assert states["mode_8"]["shown"] == "mode_8"
    assert picked["red"].sum() > 2000 and picked["green"].sum() < 20
    rows, cols = np.nonzero(picked["drawn"])
    assert max(np.ptp(cols) / width, np.ptp(rows) / free) > 0.88
    # all modes: mode 8 and mode 9 both drawn, in blocks apart
    every, _ = classify(states["all"])
    assert states["all"]["shown"] == "all"
    assert every["red"].sum() > 500 and every["green"].sum() > 500
    red_rows, red_cols = np.nonzero(every["red"])
    green_rows, green_cols = np.nonzero(every["green"])
    apart = max(abs(red_rows.mean() - green_rows.mean()) / height, abs(red_cols.mean() - green_cols.mean()) / width)
    assert apart > 0.2


def test_the_camera_fit_fills_the_window_and_centres_the_drawing():
    """fit_camera against a pinhole projection of its points: one direction spans the fill share exactly, the other
    is centred; the panel's inset is kept free."""
    rng = np.random.default_rng(4)
    points = rng.normal(size=(300, 3)) * [8.0, 1.0, 2.0] + [3.0, -1.0, 0.5]
    direction = scene.view_direction()
    for aspect, inset in ((16 / 9, 0.0), (16 / 9, 0.2), (0.6, 0.1)):
        target, distance = scene.fit_camera(points, direction, aspect, fill=0.9, inset_top=inset)
        camera = target + distance * direction
        forward = -direction
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        q = points - camera
        tan_v = np.tan(np.radians(scene.CAMERA_FOV_DEG / 2))
        x, y = (q @ right) / (q @ forward) / (tan_v * aspect), (q @ up) / (q @ forward) / tan_v  # NDC
        x_span, y_span = (x.min(), x.max()), (y.min(), y.max())
        y_top = 0.9 - 2 * inset
        on_x = np.isclose(x_span, (-0.9, 0.9), atol=1e-9).all()
        on_y = np.isclose(y_span, (-0.9, y_top), atol=1e-9).all()
        assert on_x or on_y, (x_span, y_span)
        assert x_span[0] >= -0.9 - 1e-9 and x_span[1] <= 0.9 + 1e-9 and y_span[0] >= -0.9 - 1e-9
        assert y_span[1] <= y_top + 1e-9
        if on_x:  # the other direction centred in its free span
            assert np.isclose(sum(y_span), -0.9 + y_top, atol=1e-9)
        else:
            assert np.isclose(sum(x_span), 0.0, atol=1e-9)
        assert np.isclose(np.linalg.norm(camera - target), distance, rtol=1e-12)


# ------------------------------------------------------------------------------------------------------------
# MCAP
# ------------------------------------------------------------------------------------------------------------
def _history(structure, modes, n=120, seed=3):
    rng = np.random.default_rng(seed)
    numbers = np.arange(7, 12)
    return {"t": np.arange(n) / 350.0, "los": rng.normal(size=(n, 6)) * 30, "u": rng.normal(size=(n, 8)) * 0.1,
            "d": rng.normal(size=(n, 8)) * 0.4, "los_names": ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x",
                                                                "oss4_y"),
            "u_names": tuple(f"u_thruster_{j}" for j in range(1, 9)), "meas": rng.normal(size=(n, 8)) * 20,
            "meas_names": tuple(f"accel_{j}" for j in range(1, 9)), "xi": rng.normal(size=(n, 5)) * 1e-4,
            "mode_numbers": numbers}


@pytest.mark.parametrize("encoding", recording.ENCODINGS)
def test_mcap_round_trip_equals_the_written_arrays(cem_structure, cem_modes, tmp_path, encoding):
    import time

    h = _history(cem_structure, cem_modes)
    before = time.time_ns()
    out = recording.write_mcap(tmp_path / "run.mcap", h, cem_structure, cem_modes, scene_rate_hz=50.0,
                               magnification=100.0, encoding=encoding)
    back = recording.read_mcap(out["path"])
    ch = back.channels
    assert set(back.encodings.values()) == {encoding} and out["encoding"] == encoding
    # log times: the recording's wall-clock start (written in its metadata) + simulation time
    start = back.start_time_ns
    assert start == out["start_time_ns"] and before <= start <= time.time_ns()
    assert back.metadata["cemsim"]["start_time_ns"] == str(start)
    assert np.array_equal(ch["/cem/los"]["time_s"], h["t"])
    assert np.array_equal(ch["/cem/los"]["log_time_ns"] - start, np.round(h["t"] * 1e9).astype(np.int64))
    for k, name in enumerate(h["los_names"]):
        assert np.array_equal(ch["/cem/los"][name], h["los"][:, k])
    for j in range(8):
        assert np.array_equal(ch["/cem/thruster_commands"][f"thruster_{j + 1}"], h["u"][:, j])
        assert np.array_equal(ch["/cem/disturbance"][f"thruster_{j + 1}"], h["d"][:, j])
        assert np.array_equal(ch["/cem/accelerometers"][f"accel_{j + 1}"], h["meas"][:, j])
    assert back.units == {"/cem/los": "arc-sec", "/cem/thruster_commands": "V", "/cem/disturbance": "V",
                          "/cem/accelerometers": "in/s^2", "/cem/truss": "m"}
    assert back.metadata["cemsim"]["scene_magnification"] == "100.0"
    # the truss: 50 Hz picks of the 350 Hz record (every 7th sample), node = xyz + 100 * phi @ xi
    sc = back.scene
    picks = np.arange(0, 120, 7)
    assert np.array_equal(sc["log_time_ns"] - start, np.round(h["t"][picks] * 1e9).astype(np.int64))
    assert set(sc["line_types"].values()) == {recording.LINE_LIST}
    phi = cem_modes.phi[:3 * cem_structure.layout.n_nodes, 6:11].reshape(-1, 3, 5)
    atol = 1e-6 if encoding == "json" else 1e-12  # JSON writes positions to 1e-6 m, protobuf as doubles
    for comp, nodes, local, _ in recording._scene_parts(cem_structure):
        expected = cem_structure.xyz[nodes][None] + 100.0 * np.einsum("nam,km->kna", phi[nodes], h["xi"][picks])
        assert np.allclose(sc["points"][comp], expected, rtol=0, atol=atol)
        assert np.array_equal(sc["indices"][comp], local)
    # the members drawn: every non-cable member once
    n_segments = sum(len(ix) for ix in sc["indices"].values())
    assert n_segments == sum(m.kind != "cable" for m in cem_structure.definition.members)


def _file_order(path):
    """(topic, log time) of every message in the order of the file's bytes, and the chunk indexes."""
    from mcap.reader import make_reader
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels, order = {}, []
    with open(path, "rb") as f:
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Message):
                order.append((channels[rec.channel_id], rec.log_time))
        f.seek(0)
        chunks = make_reader(f).get_summary().chunk_indexes
    return order, chunks


@pytest.mark.parametrize("encoding", recording.ENCODINGS)
def test_log_times_never_decrease_across_the_file(cem_structure, cem_modes, tmp_path, encoding):
    h = _history(cem_structure, cem_modes, n=700)
    path = tmp_path / "run.mcap"
    out = recording.write_mcap(path, h, cem_structure, cem_modes, encoding=encoding, chunk_size=64 * 1024,
                               start_time_ns=1_700_000_000_123_456_789)
    order, chunks = _file_order(path)
    times = np.array([t for _, t in order])
    assert len(order) == 4 * 700 + out["topics"]["/cem/truss"]["messages"]
    assert np.all(np.diff(times) >= 0)  # file order is log-time order
    assert times[0] == 1_700_000_000_123_456_789
    # the channels interleave sample by sample: at every log time all four numeric channels, then the truss
    topics = [topic for topic, _ in order]
    assert topics[:5] == ["/cem/los", "/cem/thruster_commands", "/cem/disturbance", "/cem/accelerometers",
                          "/cem/truss"]
    assert topics[5:9] == topics[:4] and topics[9] == "/cem/los"
    # several chunks, in order and not overlapping in time (what a streaming player reads one after another)
    assert len(chunks) > 3
    for a, b in zip(chunks, chunks[1:]):
        assert a.message_end_time <= b.message_start_time and a.chunk_start_offset < b.chunk_start_offset


def test_the_truss_is_foxgloves_official_scene_update(cem_structure, cem_modes, tmp_path):
    """Every /cem/truss message decodes with Foxglove's own protobuf class, uses all of it and nothing else, and has
    what Foxglove's 3D panel needs: LINE_LIST lines set explicitly, the frame id, timestamps = log times."""
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from google.protobuf import unknown_fields
    from mcap.reader import make_reader
    from mcap_protobuf.schema import build_file_descriptor_set

    h = _history(cem_structure, cem_modes, n=350)  # 1 s: 35 truss frames at 35 Hz
    path = tmp_path / "run.mcap"
    recording.write_mcap(path, h, cem_structure, cem_modes, scene_rate_hz=35.0, magnification=50.0)
    official = build_file_descriptor_set(SceneUpdate).SerializeToString()
    parts = recording._scene_parts(cem_structure)
    n_messages = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/cem/truss"]):
            n_messages += 1
            assert (schema.name, schema.encoding, channel.message_encoding) == ("foxglove.SceneUpdate", "protobuf",
                                                                                 "protobuf")
            assert schema.data == official  # the official descriptors, byte for byte
            update = SceneUpdate.FromString(message.data)
            assert len(unknown_fields.UnknownFieldSet(update)) == 0
            assert update.SerializeToString() == message.data  # nothing outside the schema
            assert len(update.deletions) == 0 and len(update.entities) == 1
            entity = update.entities[0]
            assert entity.frame_id == "cem" and entity.id == "truss"
            assert entity.HasField("timestamp") and entity.timestamp.ToNanoseconds() == message.log_time
            assert entity.HasField("lifetime") and entity.lifetime.ToNanoseconds() == 0  # until replaced
            meta = {kv.key: kv.value for kv in entity.metadata}
            assert meta == {"magnification": "50", "components": ",".join(c for c, *_ in parts)}
            assert len(entity.lines) == len(parts)
            for line, (_, nodes, local, rgba) in zip(entity.lines, parts):
                assert line.type == LinePrimitive.LINE_LIST == 2  # not the default LINE_STRIP (0)
                assert line.HasField("pose") and line.pose.orientation.w == 1.0
                assert (line.pose.position.x, line.pose.position.y, line.pose.position.z) == (0.0, 0.0, 0.0)
                assert line.HasField("color") and (line.color.r, line.color.g, line.color.b,
                                                   line.color.a) == pytest.approx(rgba, abs=1e-12)
                assert line.thickness > 0 and line.scale_invariant
                assert len(line.points) == len(nodes) and len(line.colors) == 0
                assert np.array_equal(np.reshape(line.indices, (-1, 2)), local)
                assert max(line.indices) < len(line.points)
    assert n_messages == 35


@pytest.mark.parametrize("encoding", recording.ENCODINGS)
def test_the_plain_mcap_reader_gets_the_values_back(cem_structure, cem_modes, tmp_path, encoding):
    """mcap's own reader with mcap-protobuf-support's decoder (or a three-line JSON decoder) decodes every numeric
    message to the values written, under the signal names, with the units in the schema and the channel."""
    from google.protobuf.descriptor_pb2 import FieldDescriptorProto, FileDescriptorSet
    from mcap.decoder import DecoderFactory as JsonFactory
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    class JsonDecoder(JsonFactory):
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    import json

    h = _history(cem_structure, cem_modes, n=50)
    path = tmp_path / "run.mcap"
    recording.write_mcap(path, h, encoding=encoding)
    got, got_units = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoder()])
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            values = decoded if encoding == "json" else {fd.name: getattr(decoded, fd.name)
                                                         for fd in decoded.DESCRIPTOR.fields}
            got.setdefault(channel.topic, []).append(values)
            units = got_units[channel.topic] = channel.metadata["units"]
            if encoding == "protobuf" and len(got[channel.topic]) == 1:
                (file,) = FileDescriptorSet.FromString(schema.data).file
                (msg,) = file.message_type
                assert f"{file.package}.{msg.name}" == schema.name == recording.TOPICS[channel.topic][0]
                assert all(fd.type == FieldDescriptorProto.TYPE_DOUBLE for fd in msg.field)
                comments = {tuple(loc.path): loc.trailing_comments.strip() for loc in file.source_code_info.location}
                assert [comments[(4, 0, 2, i)] for i in range(len(msg.field))] == (
                    ["s, simulation time"] + [units] * (len(msg.field) - 1))
    expected = {"/cem/los": ("arc-sec", h["los_names"], h["los"]), "/cem/accelerometers": ("in/s^2", h["meas_names"],
                                                                                            h["meas"]),
                "/cem/thruster_commands": ("V", [f"thruster_{j}" for j in range(1, 9)], h["u"]),
                "/cem/disturbance": ("V", [f"thruster_{j}" for j in range(1, 9)], h["d"])}
    assert set(got) == set(expected)
    for topic, (units, names, values) in expected.items():
        rows = got[topic]
        assert got_units[topic] == units
        assert [r["time_s"] for r in rows] == h["t"].tolist()
        for k, name in enumerate(names):
            assert [r[name] for r in rows] == values[:, k].tolist()


def test_names_that_make_no_protobuf_message_are_refused_before_writing(tmp_path):
    from cemsim.errors import CemsimError

    h = {"t": np.arange(5) / 350.0, "los": np.ones((5, 2)), "los_names": ["oss1 x", "oss1_y"], "u": np.ones((5, 1)),
         "d": np.ones((5, 1))}
    path = tmp_path / "run.mcap"
    with pytest.raises(CemsimError, match=r"/cem/los: signal names \['oss1 x'\] are not protobuf field names"):
        recording.write_mcap(path, h)
    assert not path.exists()
    recording.write_mcap(path, h, encoding="json")  # JSON takes any name
    assert recording.read_mcap(path).channels["/cem/los"]["oss1 x"].tolist() == [1.0] * 5
    with pytest.raises(CemsimError, match="encoding must be one of protobuf, json"):
        recording.write_mcap(path, h, encoding="xml")


def test_a_recording_cemsim_did_not_write_is_refused_in_one_line(tmp_path):
    from mcap.writer import Writer

    from cemsim.errors import CemsimError

    path = tmp_path / "ros.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        channel = writer.register_channel("/chatter", "cdr", writer.register_schema("std_msgs/String", "ros2msg",
                                                                                    b"string data"))
        writer.add_message(channel, 1, b"\x00\x01\x00\x00hi", 1)
        los = writer.register_channel("/cem/los", "protobuf", writer.register_schema("cemsim.LineOfSight", "protobuf",
                                                                                     b"not a descriptor set"))
        writer.add_message(los, 2, b"\x08\x01", 2)
        writer.finish()
    with pytest.raises(CemsimError, match=r"ros\.mcap: /chatter: messages encoded as 'cdr' \(schema 'ros2msg'\)"):
        recording.read_mcap(path)
    with pytest.raises(CemsimError, match=r"ros\.mcap: a message on /cem/los is not one cemsim wrote \(DecodeError"):
        recording.read_mcap(path, topics=["/cem/los"])


def test_an_absurd_magnification_is_refused_before_anything_is_written(cem_structure, cem_modes, tmp_path):
    from cemsim.errors import CemsimError

    sink = recording.MemorySink()
    with pytest.raises(CemsimError, match="more than 10 times the model's size"):
        recording.record(_history(cem_structure, cem_modes, n=30), sink, cem_structure, cem_modes,
                         magnification=1e300)
    assert not sink.messages  # nothing half-written
    with pytest.raises(CemsimError, match="above the record's own rate 350 Hz"):  # it was clipped silently
        recording.record(_history(cem_structure, cem_modes, n=30), sink, cem_structure, cem_modes,
                         scene_rate_hz=1e6)
    path = tmp_path / "run.mcap"
    with pytest.raises(CemsimError, match="more than 10 times the model's size"):
        recording.write_mcap(path, _history(cem_structure, cem_modes, n=30), cem_structure, cem_modes,
                             magnification=1e300)
    assert not path.exists()


def test_schemas_validate_the_messages(cem_structure, cem_modes):
    sink = recording.MemorySink()
    recording.record(_history(cem_structure, cem_modes, n=30), sink, cem_structure, cem_modes, scene_rate_hz=35.0)
    assert sink.schemas["/cem/truss"][0] == "foxglove.SceneUpdate"
    try:
        import jsonschema
    except ImportError:  # structural check: every required key of the schema is in every message
        jsonschema = None
    for topic, (_, schema) in sink.schemas.items():
        messages = [m for _, m in sink.messages[topic]]
        assert messages
        if jsonschema is not None:
            jsonschema.Draft7Validator.check_schema(schema)
            validator = jsonschema.Draft7Validator(schema)
            for m in messages:
                validator.validate(m)
        else:
            for m in messages:
                assert set(schema["required"]) <= set(m)
        if topic != "/cem/truss":
            assert schema["properties"]["oss1_x" if topic == "/cem/los" else "time_s"]["description"]
    bad = dict(sink.messages["/cem/los"][0][1], oss1_x="1.0")
    if jsonschema is not None:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, sink.schemas["/cem/los"][1])


def test_fullsim_result_is_recorded_in_report_units(tmp_path):
    from cemsim.errors import CemsimError
    from cemsim.fullsim import DEFAULT_OUTPUTS, SimulationResult

    n = 20
    rng = np.random.default_rng(0)
    outputs = rng.normal(size=(n, len(DEFAULT_OUTPUTS)))
    forces = rng.normal(size=(n, 8))
    result = SimulationResult(np.arange(n) / 350.0, outputs, DEFAULT_OUTPUTS, forces, "modal")
    out = recording.write_mcap(tmp_path / "full.mcap", result)
    back = recording.read_mcap(out["path"]).channels
    assert np.allclose(back["/cem/accelerometers"]["accel_3"], outputs[:, 2] / IN, rtol=1e-15, atol=0)
    assert np.allclose(back["/cem/los"]["oss2_y"], outputs[:, 11] / ARCSEC, rtol=1e-15, atol=0)
    assert np.array_equal(back["/cem/thruster_forces"]["thruster_8"], forces[:, 7])
    with pytest.raises(CemsimError, match="no modal displacements"):
        recording.record(result, recording.NullSink(), structure=object())


def test_random_test_history_records_with_its_modal_displacements(cem_structure, cem_modes):
    """A real 350 Hz loop run: its LOS history is the plant's c_disp @ xi (the modal states kept), and it records."""
    from cemsim.control import build_controller
    from cemsim.control.evaluate import evaluation_plant
    from cemsim.timedomain import random_test

    controller = build_controller("h2-a1.4", cem_modes)
    plant = evaluation_plant(cem_modes, controller.plant, controller.layout)
    r = random_test(plant, controller, 0.18, duration_s=1.0, settle_s=0.5, seed=2, keep_history=True)
    h = r.history
    rows = [plant.outputs.index(name) for name in h["los_names"]]
    assert np.allclose(h["xi"] @ plant.c_disp[rows].T / ARCSEC, h["los"], rtol=0, atol=1e-9 * np.abs(h["los"]).max())
    sink = recording.MemorySink()
    written = recording.record(r, sink, cem_structure, cem_modes)
    assert written["/cem/los"]["messages"] == 350 and written["/cem/truss"]["messages"] == 30
    assert sink.meta["cemsim"]["controller"] == controller.name


# ------------------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------------------
_run = run_cli


@pytest.mark.parametrize("argv, message", [
    (["view", "modes", "--out", "{tmp}/modes.png"], "cannot write a 3D scene of type '.png'"),
    (["view", "model", "--out", "{tmp}/model.html"], "writes a .glb"),
    (["view", "modes", "--modes", "7,x", "--out", "{tmp}/m.html"], "--modes takes mode numbers"),
    (["view", "modes", "--modes", "0", "--out", "{tmp}/m.html"], "--modes takes mode numbers >= 1"),
    (["view", "modes", "--modes", "7,,8", "--out", "{tmp}/m.html"], "with none empty"),
    (["view", "model", "--modes", "999", "--out", "{tmp}/m.glb"], "--modes: for 'view modes', not 'view model'"),
    (["plot", "model", "--damped", "x", "--out", "{tmp}/m.png"], "--damped: for 'plot frf' and 'plot sigma'"),
    (["view", "modes", "--frames", "1000000", "--out", "{tmp}/m.html"], "from 4 to 720"),
    (["view", "modes", "--frames", "6", "--out", "{tmp}/m.html"], "multiple of 4"),
    (["view", "modes", "--out", "{tmp}/missing/m.html"], "no writable folder"),
    (["view", "modes", "--live", "--bind", "0.0.0.0"], "listens on 127.0.0.1 only"),
    (["view", "model", "--live", "--bind", "::"], "listens on 127.0.0.1 only"),
    (["view", "modes", "--bind", "127.0.0.1"], "--bind is the address of the live viewer: give --live"),
    (["view", "modes", "--live", "--out", "{tmp}/m.html"], "give one of them"),
    (["record", "h2-a1.4", "--out", "{tmp}/run.txt"], "must end in .mcap"),
    (["record", "h2-a1.4", "--out", "{tmp}/missing/run.mcap"], "no writable folder"),
    (["plot", "model", "--out", "{tmp}/missing/m.png"], "no writable folder"),  # it created the folder
    (["plot", "sigma", "--out", "{tmp}"], "a directory"),
    (["record", "{tmp}/missing.npz", "--out", "{tmp}/run.mcap"], "no such file"),
    (["record", "no-such-controller", "--out", "{tmp}/run.mcap"], "no such controller file"),
])
def test_cli_bad_input_exits_2_before_building_the_model(argv, message, tmp_path, capsys, monkeypatch):
    import cemsim.structure

    def no_build(*args, **kwargs):
        raise AssertionError("the model was built before the input was checked")

    monkeypatch.setattr(cemsim.structure, "build_structure", no_build)
    code, out, err = _run([a.format(tmp=tmp_path) for a in argv], capsys)
    assert code == 2
    assert message in err and err.startswith("cemsim: error:") and err.count("\n") == 1


def test_cli_argument_errors_exit_2(tmp_path, capsys):
    code, _, err = _run(["record", "h2-a1.4", "--out", str(tmp_path / "r.mcap"), "--duration", "-1"], capsys)
    assert code == 2 and "--duration" in err
    code, _, err = _run(["record", "h2-a1.4"], capsys)
    assert code == 2 and "--out" in err
    code, _, err = _run(["record", "h2-a1.4", "--out", str(tmp_path / "r.mcap"), "--encoding", "xml"], capsys)
    assert code == 2 and "--encoding" in err and "protobuf" in err


def test_cli_view_writes_the_page_and_the_mesh(tmp_path, capsys):
    model = tmp_path / "free.toml"
    model.write_text(FREE_TRUSS_TOML, encoding="utf-8")
    code, out, _ = _run(["view", "modes", "--model", str(model), "--modes", "7,8", "--frames", "8", "--fmax", "120",
                         "--out", str(tmp_path / "m.html")], capsys)
    assert code == 0 and "mode   7" in out
    assert len(scene.decode_page_commands((tmp_path / "m.html").read_text())) > 10
    code, out, _ = _run(["view", "model", "--model", str(model), "--out", str(tmp_path / "m.glb")], capsys)
    assert code == 0
    assert trimesh.load(tmp_path / "m.glb", force="mesh").vertices.shape[0] > 0


def test_record_refuses_a_scene_rate_above_the_loop_rate_before_the_run(a14_controller, tmp_path, capsys,
                                                                         monkeypatch):
    import cemsim.timedomain
    from cemsim.control.saved import save_controller

    def no_run(*args, **kwargs):
        raise AssertionError("the random test ran before the scene rate was checked")

    monkeypatch.setattr(cemsim.timedomain, "random_test", no_run)
    path = tmp_path / "a14.npz"
    save_controller(a14_controller, path)
    code, _, err = _run(["record", str(path), "--out", str(tmp_path / "run.mcap"), "--scene-rate", "1000"], capsys)
    assert code == 2 and "above the loop's 350 Hz" in err and not (tmp_path / "run.mcap").exists()


def test_cli_record_writes_protobuf_by_default(a14_controller, tmp_path, capsys):
    """(--encoding json takes the path of write_mcap(..., encoding="json"), which the tests above read back.)"""
    from cemsim.control.saved import save_controller

    path = tmp_path / "a14.npz"
    save_controller(a14_controller, path)
    out = tmp_path / "run.mcap"
    code, text, err = _run(["record", str(path), "--out", str(out), "--duration", "1", "--scene-rate", "10"], capsys)
    assert code == 0, err
    back = recording.read_mcap(out)
    assert set(back.encodings.values()) == {"protobuf"} and "zstd, protobuf;" in text
    assert back.metadata["cemsim"]["encoding"] == "protobuf"
    los = back.channels["/cem/los"]
    assert len(los["time_s"]) == 350 and re.search(r"/cem/los\s+350 messages\s+arc-sec", text)
    assert np.array_equal(los["log_time_ns"] - back.start_time_ns, np.round(los["time_s"] * 1e9).astype(np.int64))
    assert len(back.scene["log_time_ns"]) == 10


def test_cli_live_view_serves_on_loopback_only_until_ctrl_c(tmp_path):
    """`cemsim view modes --live`: the address printed serves the viewer, every socket the command and its server
    listen on is 127.0.0.1 (psutil), and SIGINT ends it with one line, exit 130, the server gone."""
    import os
    import signal
    import sys
    import time
    import urllib.request
    from pathlib import Path

    import psutil

    model = tmp_path / "free.toml"
    model.write_text(FREE_TRUSS_TOML, encoding="utf-8")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-m", "cemsim.cli", "view", "modes", "--live", "--model", str(model),
                             "--modes", "7,8", "--frames", "8", "--fmax", "120"],
                            env={**os.environ, "PYTHONPATH": str(root), "PYTHONUNBUFFERED": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # the command prints its address once the drawing is sent
        found = re.search(r"at (http://\S+) \(listening on 127\.0\.0\.1 only\); Ctrl-C stops", line)
        assert found, (line, proc.poll())
        url = found.group(1)
        assert url.startswith("http://127.0.0.1:")
        family = [psutil.Process(proc.pid)] + psutil.Process(proc.pid).children(recursive=True)
        sockets = [(p.pid, c.laddr.ip, c.laddr.port) for p in family for c in p.net_connections(kind="inet")
                   if c.status == psutil.CONN_LISTEN]
        assert len(sockets) >= 2  # zmq and the HTTP/websocket page
        assert {ip for _, ip, _ in sockets} == {"127.0.0.1"}, sockets
        assert int(url.split(":")[2].split("/")[0]) in {port for _, _, port in sockets}
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"MeshCat" in page.read()
        servers = [p for p in family if p.pid != proc.pid]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130
        assert err.splitlines() == ["cemsim: view stopped by SIGINT: the live viewer was shut down"], err
        time.sleep(0.2)
        assert not [p for p in servers if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
