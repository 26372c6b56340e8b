"""3D pictures of a structural model: a trimesh mesh (GLB) and animated mode shapes in an offline meshcat page.

A leaf module: nothing in the pipeline imports it. trimesh and meshcat (dependencies of cemsim) are imported where
they are used, so the rest of cemsim never loads them.

- :func:`truss_mesh` / :func:`export_glb`: one merged triangle mesh of the model (struts as tubes from one
  template cylinder placed by numpy, nodes as small icosahedra, plates and gimbals as boxes), coloured by
  component or group. GLB is glTF: metres, +y up (the model's z axis becomes glTF's y; ``up="z"`` keeps it).
- :func:`mode_shape_frames` / :func:`mode_shape_html`: a self-contained HTML page (meshcat's bundled three.js
  viewer, no network) that animates mode shapes as a flip-book: every distinct frame of
  ``xyz + sin(2 pi k / n_frames) * scale * phi`` is ONE ``LineSegments`` object and a visibility track shows one
  frame at a time. The page replays the drawing commands in call order, so that the animation is loaded after
  the objects it targets (meshcat 0.3.2's ``static_html`` emits them in the wrong order; see
  ``/work/shared/notes/viz-and-logging.md``). It opens on a 3/4 view of the first mode fitted to the window
  (:func:`fit_camera`; its script refits for the window it is shown in) and has a mode picker (one mode or all).
- :func:`live_view`: the same drawing in a live ``meshcat.Visualizer`` served on 127.0.0.1 only
  (:mod:`cemsim.viz.meshcat_server`), its camera fitted for a 4:3 window.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["COMPONENT_COLOURS", "ModeShapeFrames", "best_columns", "block_offsets", "check_scene_path", "export_glb",
           "fit_camera", "live_view", "mode_shape_frames", "mode_shape_html", "truss_mesh", "view_direction"]

IN = 0.0254  # m

#: RGB (0-255) of the model's components (``MemberDef.component``) in the mesh; other components get a grey.
COMPONENT_COLOURS = {
    "main_truss": (70, 110, 190),
    "suspension_truss": (120, 160, 90),
    "laser_tower": (220, 140, 40),
    "reflector_tower": (180, 70, 160),
    "cable": (110, 110, 110),
}
_NODE_COLOUR = (200, 200, 200)
_PAYLOAD_COLOUR = (40, 40, 40)
_OTHER_COLOUR = (150, 150, 150)
# a 20-colour qualitative palette (the order of matplotlib's tab20) for colour_by="group"
_PALETTE = ((31, 119, 180), (174, 199, 232), (255, 127, 14), (255, 187, 120), (44, 160, 44), (152, 223, 138),
            (214, 39, 40), (255, 152, 150), (148, 103, 189), (197, 176, 213), (140, 86, 75), (196, 156, 148),
            (227, 119, 194), (247, 182, 210), (127, 127, 127), (199, 199, 199), (188, 189, 34), (219, 219, 141),
            (23, 190, 207), (158, 218, 229))
# the mode colours of the HTML page
_MODE_COLOURS = (0x1f77b4, 0xd62728, 0x2ca02c, 0xff7f0e, 0x9467bd, 0x8c564b, 0xe377c2, 0x17becf)

SCENE_SUFFIXES = (".html", ".glb")
#: Most frames per cycle of a mode-shape animation (each frame stores every drawn node)
MAX_FRAMES = 720
#: Largest drawn excursion of a node, in multiples of the drawn model's largest extent (beyond it a mode-shape
#: scale or a recording's magnification is refused: the picture says nothing and float32 overflows)
MAX_EXCURSION = 10.0


def check_excursion(option, value, excursion, size):
    """Refuse a drawing ``option`` (``scale``, ``magnification``) whose ``value`` moves a node ``excursion`` m,
    more than :data:`MAX_EXCURSION` times the drawn model's ``size`` (m); also an overflow to inf or NaN."""
    from cemsim.errors import CemsimError

    if not excursion <= MAX_EXCURSION * size:
        raise CemsimError(f"{option} {value:g} moves the truss {excursion:.3g} m, more than {MAX_EXCURSION:g} times "
                          f"the model's size ({size:.3g} m): choose a smaller {option} (or none: automatic)")


def _trimesh():
    try:
        import trimesh
    except ImportError as exc:
        from cemsim.errors import CemsimError

        raise CemsimError(f"3D meshes need trimesh, a dependency of cemsim ({exc}): reinstall cemsim with its "
                          "dependencies (python -m pip install .)") from exc
    return trimesh


def _meshcat():
    try:
        import meshcat.animation
        import meshcat.geometry
        import meshcat.path
        import umsgpack
    except ImportError as exc:
        from cemsim.errors import CemsimError

        raise CemsimError(f"mode-shape pages need meshcat, a dependency of cemsim ({exc}): reinstall cemsim with "
                          "its dependencies (python -m pip install .)") from exc
    return meshcat, umsgpack


def check_scene_path(out):
    """Raise :class:`~cemsim.errors.CemsimError` unless ``out`` ends in .html or .glb and its folder is writable.

    Returns the suffix (``".html"`` or ``".glb"``).
    """
    from cemsim.errors import CemsimError, check_writable

    p = Path(out)
    suffix = p.suffix.lower()
    if suffix not in SCENE_SUFFIXES:
        raise CemsimError(f"{out}: cannot write a 3D scene of type {suffix or '(none)'!r}; use .html (animated mode "
                          "shapes, offline meshcat page) or .glb (glTF mesh)")
    check_writable(p)
    return suffix


# ------------------------------------------------------------------------------------------------------------
# geometry helpers
# ------------------------------------------------------------------------------------------------------------
def _drawn_members(structure, cables):
    """Indices of the members drawn (cables only with ``cables``) and their (a, b) node indices."""
    kinds = np.array([m.kind for m in structure.definition.members])
    keep = np.flatnonzero(np.ones(kinds.size, bool) if cables else kinds != "cable")
    return keep, structure.layout.member_nodes[keep]


def _drawn_nodes(structure, segments):
    return np.unique(segments.ravel())


def _node_displacement(structure, displacement):
    """(n_nodes, 3) node translations (m) from a full DOF vector (ndof,) or None."""
    n = structure.layout.n_nodes
    if displacement is None:
        return np.zeros((n, 3))
    displacement = np.asarray(displacement, float).reshape(-1)
    if displacement.size != structure.ndof:
        raise ValueError(f"displacement must have one value per DOF ({structure.ndof}), got {displacement.size}")
    return displacement[:3 * n].reshape(n, 3)


def _frames_basis(direction):
    """Unit vectors e1, e2 with (e1, e2, d) a right-handed orthonormal basis, for each row of ``direction``."""
    helper = np.where(np.abs(direction[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(direction, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(direction, e1)
    return e1, e2


def _payload_boxes(structure, xyz, payload_size_min):
    """(centre (p, 3), extents (p, 3)) of the plates/gimbals: the spread of their attachment nodes, at least
    ``payload_size_min`` (m) along each axis (the report gives no payload dimensions: a drawing convention)."""
    index = {name: i for i, name in enumerate(structure.definition.node_names)}
    centres, extents = [], []
    for p, payload in enumerate(structure.definition.payloads):
        attach = xyz[[index[structure.definition.aliases.get(a, a)] for a in payload.attach]]
        centres.append(structure.payload_cg[p])
        extents.append(np.maximum(np.ptp(attach, axis=0), payload_size_min))
    return np.reshape(centres, (-1, 3)), np.reshape(extents, (-1, 3))


def truss_mesh(structure, *, strut_radius=None, node_radius=None, sections=8, cables=False, colour_by="component",
               displacement=None, payload_size_min=None):
    """One merged triangle mesh of a model: struts as tubes, nodes as icosahedra, plates and gimbals as boxes.

    The struts are one template cylinder (``trimesh.creation.cylinder``) rotated, stretched and moved to every
    member by numpy (no Python loop over members); the mesh is built with ``process=False`` so that its vertex
    and face counts are exactly ``n_struts * template + n_nodes * 12 + n_payloads * 8`` (20 faces per node, 12
    per box).

    Parameters
    ----------
    structure : cemsim.structure.StructuralModel
        The model at equilibrium (node coordinates ``structure.xyz``, m).
    strut_radius : float, optional
        Tube radius (m); default 2 % of the median member length (0.2 in for the CEM's 10 in bays).
    node_radius : float, optional
        Node icosahedron radius (m); default twice the strut radius.
    sections : int
        Facets around each tube.
    cables : bool
        Also draw the suspension cables (long: they reach the ceiling devices).
    colour_by : {"component", "group"}
        Vertex colours by member component (:data:`COMPONENT_COLOURS`) or by member group (20-colour palette).
    displacement : array_like, shape (ndof,), optional
        Node/payload translations (m) added to the equilibrium geometry (payload rotations are not drawn).
    payload_size_min : float, optional
        Smallest box edge of a plate or gimbal (m); default 2 in or four strut radii, whichever is larger.

    Returns
    -------
    trimesh.Trimesh
        Vertices in m (model axes, z up); ``metadata`` holds the counts of struts, nodes and payloads.

    Examples
    --------
    >>> from cemsim.structure import build_structure   # doctest: +SKIP
    >>> mesh = truss_mesh(build_structure())           # doctest: +SKIP
    >>> mesh.bounds / 0.0254                           # doctest: +SKIP
    """
    trimesh = _trimesh()
    if colour_by not in ("component", "group"):
        raise ValueError(f"colour_by must be 'component' or 'group', not {colour_by!r}")
    if int(sections) < 3:
        raise ValueError(f"sections must be at least 3, got {sections!r}")
    xyz = structure.xyz + _node_displacement(structure, displacement)
    keep, segments = _drawn_members(structure, cables)
    members = [structure.definition.members[k] for k in keep]
    a, b = xyz[segments[:, 0]], xyz[segments[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    if strut_radius is None:
        strut_radius = 0.02 * float(np.median(length)) if length.size else 0.005
    node_radius = 2.0 * strut_radius if node_radius is None else float(node_radius)
    payload_size_min = max(4.0 * strut_radius, 2.0 * IN) if payload_size_min is None else float(payload_size_min)

    parts_v, parts_f, parts_c = [], [], []
    offset = 0

    def add(vertices, faces, colours):
        """Append a block: vertices (..., 3), faces (..., 3) local to the block, colours one RGB per vertex."""
        nonlocal offset
        vertices = vertices.reshape(-1, 3)
        parts_v.append(vertices)
        parts_f.append(faces.reshape(-1, 3) + offset)
        parts_c.append(np.asarray(colours, np.uint8).reshape(len(vertices), 3))
        offset += len(vertices)

    # struts: template cylinder of radius 1 and height 1 along z, centred at the origin
    if len(members):
        tube = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=int(sections))
        tv, tf = np.asarray(tube.vertices), np.asarray(tube.faces)
        d = (b - a) / length[:, None]
        e1, e2 = _frames_basis(d)
        mid = 0.5 * (a + b)
        V = (mid[:, None, :] + strut_radius * tv[None, :, 0, None] * e1[:, None, :]
             + strut_radius * tv[None, :, 1, None] * e2[:, None, :] + (length[:, None] * tv[None, :, 2])[..., None]
             * d[:, None, :])
        F = tf[None] + (np.arange(len(members)) * len(tv))[:, None, None]  # block-local; add() shifts the block
        if colour_by == "component":
            per_member = np.array([COMPONENT_COLOURS.get(m.component, _OTHER_COLOUR) for m in members], np.uint8)
        else:
            groups = sorted({m.group for m in members})
            code = {g: _PALETTE[k % len(_PALETTE)] for k, g in enumerate(groups)}
            per_member = np.array([code[m.group] for m in members], np.uint8)
        add(V, F, np.repeat(per_member, len(tv), axis=0))
    # nodes
    nodes = _drawn_nodes(structure, segments)
    if nodes.size:
        ico = trimesh.creation.icosahedron()
        iv, jf = np.asarray(ico.vertices), np.asarray(ico.faces)
        V = xyz[nodes][:, None, :] + node_radius * iv[None]
        F = jf[None] + (np.arange(nodes.size) * len(iv))[:, None, None]
        add(V, F, np.tile(_NODE_COLOUR, (nodes.size * len(iv), 1)))
    # plates and gimbals
    centres, extents = _payload_boxes(structure, xyz, payload_size_min)
    n_pay = len(centres)
    if n_pay:
        if displacement is not None:
            disp = np.asarray(displacement, float).reshape(-1)
            centres = centres + np.array([disp[structure.payload_dofs(p.name)[:3]]
                                          for p in structure.definition.payloads])
        box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
        bv, bf = np.asarray(box.vertices), np.asarray(box.faces)
        V = centres[:, None, :] + extents[:, None, :] * bv[None]
        F = bf[None] + (np.arange(n_pay) * len(bv))[:, None, None]
        add(V, F, np.tile(_PAYLOAD_COLOUR, (n_pay * len(bv), 1)))
    vertices = np.concatenate(parts_v) if parts_v else np.zeros((0, 3))
    faces = np.concatenate(parts_f) if parts_f else np.zeros((0, 3), int)
    colours = np.concatenate(parts_c) if parts_c else np.zeros((0, 3), np.uint8)
    rgba = np.column_stack([colours, np.full(len(colours), 255, np.uint8)])
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=rgba, process=False)
    mesh.metadata.update({"model": structure.name, "units": "m", "struts": len(members), "nodes": int(nodes.size),
                          "payloads": n_pay, "strut_radius_m": float(strut_radius),
                          "node_radius_m": float(node_radius)})
    return mesh


def export_glb(structure, path, *, up="y", modes=None, mode_numbers=(), scale=None, **mesh_options):
    """Write the model's mesh (:func:`truss_mesh`) to a binary glTF file; with modes, also each mode at its peak.

    Parameters
    ----------
    structure : StructuralModel
    path : str or Path
        Output file (``.glb``).
    up : {"y", "z"}
        ``"y"`` (default) follows glTF's convention (+y up, metres): the model's (x, y, z) is written as
        (x, z, -y); ``"z"`` writes the model's axes unchanged.
    modes : cemsim.modal.Modes, optional
        With ``mode_numbers``: the file also holds one mesh ``mode_<n>`` per mode, displaced by ``scale * phi``
        (default scale as :func:`mode_shape_frames`).

    The model is a node ``model`` with one child node (and mesh) per component: ``main_truss``,
    ``laser_tower``, ``reflector_tower``, ``suspension_truss`` (``cable`` with ``cables``), each with its joints,
    and ``payload_<name>`` per plate or gimbal, so a viewer can hide, select or recolour each.
    mode_numbers : sequence of int
        1-based mode indices.
    **mesh_options
        Passed to :func:`truss_mesh` (``strut_radius``, ``cables``, ``colour_by`` ...).

    Returns
    -------
    pathlib.Path
    """
    from cemsim.errors import CemsimError

    trimesh = _trimesh()
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', not {up!r}")
    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise CemsimError(f"{path}: a glTF binary file must end in .glb")
    model_mesh = truss_mesh(structure, **mesh_options)
    meshes = _component_parts(structure, model_mesh, mesh_options)
    if modes is not None:
        radius = model_mesh.metadata["strut_radius_m"]
        for n in mode_numbers:
            f = mode_shape_frames(structure, modes, int(n), scale=scale, n_frames=4,
                                  cables=mesh_options.get("cables", False))
            phi = np.asarray(modes.phi[:, int(n) - 1], float)
            meshes[f"mode_{int(n)}"] = truss_mesh(structure, displacement=f.scale * phi,
                                                  **{"strut_radius": radius, **mesh_options})
    for mesh in meshes.values():
        if up == "y":
            v = mesh.vertices
            mesh.vertices = np.column_stack([v[:, 0], v[:, 2], -v[:, 1]])  # a proper rotation: windings stay
    scene = trimesh.Scene()
    scene.graph.update(frame_to="model", frame_from=scene.graph.base_frame)  # the model: a parent node
    for name, mesh in meshes.items():
        parent = "model" if not name.startswith("mode_") else scene.graph.base_frame
        scene.add_geometry(mesh, geom_name=name, node_name=name, parent_node_name=parent)
    data = scene.export(file_type="glb")
    from cemsim.io.atomic import write_bytes

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    write_bytes(path, data)  # atomic: an earlier file at the path survives a failed write
    return path


def _component_parts(structure, mesh, mesh_options):
    """The merged mesh of :func:`truss_mesh` split into one mesh per component (its struts and joints: main_truss,
    laser_tower, ..., cable) and one per payload (``payload_<name>``), in the order of the merged mesh's blocks."""
    trimesh = _trimesh()
    keep, segments = _drawn_members(structure, mesh_options.get("cables", False))
    members = [structure.definition.members[k] for k in keep]
    n_tube = len(trimesh.creation.cylinder(radius=1.0, height=1.0, sections=int(mesh_options.get("sections", 8))
                                           ).faces)
    nodes = _drawn_nodes(structure, segments)
    node_part = {}
    for m, (a, b) in zip(members, segments):  # a joint belongs to the first component drawn through it
        node_part.setdefault(int(a), m.component)
        node_part.setdefault(int(b), m.component)
    labels = [m.component for m in members for _ in range(n_tube)]
    labels += [node_part[int(n)] for n in nodes for _ in range(20)]
    labels += [f"payload_{p.name}" for p in structure.definition.payloads for _ in range(12)]
    labels = np.array(labels)
    if labels.size != len(mesh.faces):  # the block layout of truss_mesh changed: keep the merged mesh
        return {"model": mesh}
    colours = np.asarray(mesh.visual.vertex_colors)
    parts = {}
    for name in dict.fromkeys(labels):
        faces = np.asarray(mesh.faces)[labels == name]
        used, inverse = np.unique(faces.ravel(), return_inverse=True)
        part = trimesh.Trimesh(vertices=np.asarray(mesh.vertices)[used], faces=inverse.reshape(-1, 3),
                               vertex_colors=colours[used], process=False)
        part.metadata.update({"model": structure.name, "units": "m", "component": name})
        parts[name] = part
    return parts


# ------------------------------------------------------------------------------------------------------------
# mode shapes
# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModeShapeFrames:
    """The flip-book of one mode: ``positions[j] = xyz[segments] + levels[j] * scale * phi[segments]``.

    Attributes
    ----------
    mode_number : int
        1-based index into :class:`cemsim.modal.Modes` (as ``cemsim modes`` lists them).
    freq_hz : float
    description : str
    scale : float
        Factor on the mass-normalized shape (m sqrt(kg)): node displacement (m) = scale * phi.
    segments : ndarray, shape (n_members, 2)
        Node indices of the drawn members.
    levels : ndarray, shape (n_levels,)
        The distinct values sin(2 pi k / n_frames) of the cycle, ascending.
    sequence : ndarray, shape (n_frames,)
        Level index shown in frame k (k = 0 .. n_frames - 1).
    positions : ndarray, shape (n_levels, 2 * n_members, 3)
        Segment end points (m) of each level, in the order of ``segments`` (a, b, a, b ...).
    """

    mode_number: int
    freq_hz: float
    description: str
    scale: float
    segments: np.ndarray
    levels: np.ndarray
    sequence: np.ndarray
    positions: np.ndarray


def _mode_shape(structure, modes, mode_number):
    from cemsim.errors import CemsimError

    if not (isinstance(mode_number, (int, np.integer)) and 1 <= mode_number <= len(modes)):
        raise CemsimError(f"mode {mode_number!r} does not exist: the modes are 1..{len(modes)}")
    phi = np.asarray(modes.phi[:, int(mode_number) - 1], float)
    if phi.size != structure.ndof:
        raise CemsimError(f"the modes have {phi.size} DOFs but the structure {structure.ndof}")
    return phi[:3 * structure.layout.n_nodes].reshape(-1, 3)


def auto_scale(structure, phi_nodes, nodes, fraction=0.08):
    """Scale (m sqrt(kg)) that makes the largest node translation ``fraction`` of the model's largest extent."""
    extent = float(np.ptp(structure.xyz[nodes], axis=0).max())
    peak = float(np.linalg.norm(phi_nodes[nodes], axis=1).max())
    return fraction * extent / peak if peak > 0 else 1.0


def mode_shape_frames(structure, modes, mode_number, *, scale=None, n_frames=24, cables=False):
    """The flip-book frames of one mode shape (see :class:`ModeShapeFrames`).

    Parameters
    ----------
    structure : StructuralModel
    modes : cemsim.modal.Modes
        Modes of ``structure`` (mass-normalized ``phi``, 1/sqrt(kg)).
    mode_number : int
        1-based mode index.
    scale : float, optional
        Factor on phi (m sqrt(kg)); default: the largest node translation is 8 % of the model's extent.
    n_frames : int
        Frames per cycle, a multiple of 4 (so that the cycle passes through 0 and +-1).
    cables : bool
        Also draw the cables.
    """
    from cemsim.errors import CemsimError

    if not (isinstance(n_frames, (int, np.integer)) and 4 <= n_frames <= MAX_FRAMES and n_frames % 4 == 0):
        raise CemsimError(f"n_frames must be a multiple of 4 from 4 to {MAX_FRAMES}, got {n_frames!r}")
    phi_nodes = _mode_shape(structure, modes, mode_number)
    _, segments = _drawn_members(structure, cables)
    nodes = _drawn_nodes(structure, segments)
    if scale is None:
        scale = auto_scale(structure, phi_nodes, nodes)
    elif not (np.isfinite(scale) and scale != 0):
        raise CemsimError(f"scale must be a finite non-zero number, got {scale!r}")
    else:
        check_excursion("scale", scale, abs(scale) * float(np.linalg.norm(phi_nodes[nodes], axis=1).max()),
                        float(np.ptp(structure.xyz[nodes], axis=0).max()))
    quarter = n_frames // 4
    m = np.arange(-quarter, quarter + 1)
    levels = np.sin(0.5 * np.pi * m / quarter)
    k = np.arange(n_frames)
    # sin(2 pi k / n) = sin(pi/2 * m / q) for the triangle wave m(k) = q - |((k + q) mod n) - 2q| in -q .. q
    tri = quarter - np.abs(((k + quarter) % n_frames) - 2 * quarter)
    sequence = tri + quarter
    ends = segments.reshape(-1)
    positions = structure.xyz[ends][None] + (levels * scale)[:, None, None] * phi_nodes[ends][None]
    row = modes.table()[int(mode_number) - 1]
    return ModeShapeFrames(int(mode_number), float(row["freq_hz"]), str(row["description"]), float(scale),
                           segments, levels, sequence, positions)


class _CommandRecorder:
    """Collects meshcat drawing commands as msgpack bytes in call order (the page replays them in that order)."""

    def __init__(self):
        self.meshcat, self.umsgpack = _meshcat()
        self.commands = []

    def pack(self, command):
        return self.umsgpack.packb(_plain(command.lower()))

    def send(self, command):
        self.commands.append(self.pack(command))

    def path(self, *parts):
        """A path under /meshcat (the scene's own objects)."""
        return self.meshcat.path.Path(("meshcat",) + tuple(parts))

    def viewer_path(self, *parts):
        """A path of the viewer's own objects (/Grid, /Axes, /Cameras ...)."""
        return self.meshcat.path.Path(tuple(parts))


def _plain(value):
    """Python scalars for msgpack (umsgpack rejects numpy scalars other than float64)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _translation(vec):
    T = np.eye(4)
    T[:3, 3] = vec
    return T


#: The page's and the live view's camera: azimuth (deg, from -y towards -x: in front of the truss, off its -x end)
#: and elevation (deg) of the direction from the model to the camera (a 3/4 view)
VIEW_AZIMUTH_DEG = 35.0
VIEW_ELEVATION_DEG = 25.0
#: Vertical field of view of the camera (deg; meshcat's default 75 deg distorts a long truss seen from near by)
CAMERA_FOV_DEG = 30.0
#: Share of the window the drawing may fill (each side keeps half the rest)
FILL = 0.92


def view_direction(azimuth_deg=VIEW_AZIMUTH_DEG, elevation_deg=VIEW_ELEVATION_DEG):
    """Unit vector from the model to the camera (model axes, z up) of a view from ``azimuth_deg`` (from -y
    towards -x) and ``elevation_deg`` above the horizon."""
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.array([-np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])


def fit_camera(points, direction, aspect, fov_deg=CAMERA_FOV_DEG, fill=FILL, inset_top=0.0):
    """Target and distance of a perspective camera looking along ``-direction`` (z up) that shows ``points``
    (k, 3) as large as they fit: their projection spans ``fill`` of the window's width or of its height
    (aspect = width / height) and is centred in the other, with the top ``inset_top`` share of the height left
    free (the page's panel). The page's JavaScript does the same for the window it is shown in.

    In the camera's axes (right, up, -direction) a point at (X, Y, Z) is drawn inside the window when ``X - a``
    lies within +-``tan(fov_h / 2) fill (e - Z)`` (likewise Y), with (a, b, e) the camera position's coordinates:
    bounds linear in (a, b, e), so the nearest camera is closed-form (the centring is a bisection).
    """
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    right = np.cross(-u, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -u)
    tan_v = np.tan(np.radians(fov_deg) / 2)
    points = np.asarray(points, float).reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    X, Y, Z = points @ right, points @ up, points @ u

    def axis(C, low, high):  # window span [low, high] as tangents: nearest e, and the centring coordinate at e
        upper, lower = np.max(C + high * Z), np.min(C + low * Z)

        def centre(e):  # the feasible a span [upper - high e, lower - low e]: bisect for a centred projection
            a, b = upper - high * e, lower - low * e
            for _ in range(60):
                m = 0.5 * (a + b)
                t = (C - m) / (e - Z)
                a, b = (m, b) if t.max() + t.min() > low + high else (a, m)
            return 0.5 * (a + b)

        return (upper - lower) / (high - low), centre

    e_x, a_of = axis(X, -fill * tan_v * aspect, fill * tan_v * aspect)
    e_y, b_of = axis(Y, -fill * tan_v, (fill - 2.0 * inset_top) * tan_v)
    e = max(e_x, e_y)
    camera = a_of(e) * right + b_of(e) * up + e * u
    distance = float(e - 0.5 * (lo + hi) @ u)  # the orbit centre at the depth of the box's centre
    return camera - distance * u, distance


def _hull_points(points):
    """The vertices of the convex hull of ``points`` (k, 3): what a camera fit needs of a drawing (all of it, when
    it is flat)."""
    from scipy.spatial import ConvexHull, QhullError

    points = np.unique(np.asarray(points, float), axis=0)
    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):  # flat or degenerate: every point
        return points


#: meshcat's camera object
CAMERA_PATH = ("Cameras", "default", "rotated", "<object>")


def _camera_properties(distance, direction):
    """(key, value) of meshcat's camera looking at the origin from ``distance`` along ``direction``. The camera is a
    child of /Cameras/default/rotated (turned +90 deg about x: three.js's y-up is the scene's z-up), so a position
    (x, y, z) of the scene is (x, z, -y) there."""
    position = distance * np.asarray(direction, float)
    return [("fov", float(CAMERA_FOV_DEG)), ("near", float(distance / 1000)), ("far", float(distance * 20)),
            ("position", [float(position[0]), float(position[2]), float(-position[1])])]


def block_offsets(n_blocks, columns, cell, direction):
    """Offsets (n, 3) of ``n_blocks`` mode blocks in a grid of ``columns`` (filled left to right, top down) of cells
    ``cell = (width, height)`` (m), centred on the origin: rows along the view's horizontal right (all blocks at
    the same depth, so drawn at the same size), columns along z. The page's script lays out its "all modes" view
    the same way."""
    rows = -(-n_blocks // columns)
    right = _view_right(direction)
    return np.array([(i % columns - 0.5 * (columns - 1)) * cell[0] * right
                     + [0.0, 0.0, (0.5 * (rows - 1) - i // columns) * cell[1]] for i in range(n_blocks)])


def _view_right(direction):
    right = np.cross(-np.asarray(direction, float), [0.0, 0.0, 1.0])
    return right / np.linalg.norm(right)


def best_columns(points, cell, direction, aspect, **fit):
    """The number of columns of the grid that draws every block (``points``: one (k, 3) array each, in its block's
    axes) largest in a window of ``aspect``: the grid whose fitted camera (:func:`fit_camera`) is nearest."""
    best = None
    for columns in range(1, len(points) + 1):
        offsets = block_offsets(len(points), columns, cell, direction)
        _, distance = fit_camera(np.concatenate([p + o for p, o in zip(points, offsets)]), direction, aspect, **fit)
        if best is None or distance < best[1] * (1 - 1e-9):
            best = columns, distance
    return best[0]


def _scene_commands(structure, modes, mode_numbers, *, scale, n_frames, fps, cables, aspect=16 / 9):
    """The drawing commands of the mode-shape page and the live view, the frames drawn, and the view the page's
    script needs (the view direction, each block's hull points in its own axes, the grid cell, the scene's origin).

    The commands draw every mode, in the grid of :func:`best_columns` for ``aspect``, under a camera that fits them
    all (:func:`fit_camera`): the live view shows that; the page's script then opens on one mode.
    """
    from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform

    rec = _CommandRecorder()
    g, anim_mod = rec.meshcat.geometry, rec.meshcat.animation
    frames = [mode_shape_frames(structure, modes, n, scale=scale, n_frames=n_frames, cables=cables)
              for n in mode_numbers]
    _, segments = _drawn_members(structure, cables)
    nodes = _drawn_nodes(structure, segments)
    body = structure.xyz[nodes]
    centre = 0.5 * (body.min(axis=0) + body.max(axis=0))
    extent = np.ptp(body, axis=0)
    amplitude = max((np.abs(f.positions - f.positions[len(f.levels) // 2][None]).max() for f in frames), default=0.0)
    ends = segments.reshape(-1)
    hulls = [_hull_points(np.concatenate([f.positions.reshape(-1, 3), structure.xyz[ends]]) - centre)
             for f in frames]
    direction = view_direction()
    across = np.concatenate(hulls) @ _view_right(direction)  # the drawings' width across the view
    cell = (1.1 * float(np.ptp(across)), 1.25 * (extent[2] + 2.0 * amplitude) + 0.05 * extent.max())
    columns = best_columns(hulls, cell, direction, aspect)
    offsets = block_offsets(len(frames), columns, cell, direction)
    target, distance = fit_camera(np.concatenate([h + o for h, o in zip(hulls, offsets)]), direction, aspect)
    # meshcat 0.3.2 cannot move its orbit centre (the origin) from Python: the scene moves instead, so that the
    # view is centred on the origin (the page's script moves the orbit centre for its other views)
    origin = -centre - target
    rec.send(SetProperty("visible", False, rec.viewer_path("Grid")))
    rec.send(SetProperty("visible", False, rec.viewer_path("Axes")))
    rec.send(SetTransform(_translation(origin), rec.path("cemsim")))
    reference = g.LineBasicMaterial(color=0xbbbbbb, transparent=True, opacity=0.6)
    animation = anim_mod.Animation(default_framerate=fps)
    for i, f in enumerate(frames):
        block = f"mode_{f.mode_number}"
        rec.send(SetTransform(_translation(offsets[i]), rec.path("cemsim", block)))
        rest = structure.xyz[ends].T.astype(np.float32)
        rec.send(SetObject(g.LineSegments(g.PointsGeometry(rest), reference), path=rec.path("cemsim", block, "rest")))
        material = g.LineBasicMaterial(color=_MODE_COLOURS[i % len(_MODE_COLOURS)])
        for j in range(len(f.levels)):
            rec.send(SetObject(g.LineSegments(g.PointsGeometry(f.positions[j].T.astype(np.float32)), material),
                               path=rec.path("cemsim", block, f"frame_{j:02d}")))
        for j in range(len(f.levels)):
            clip = anim_mod.AnimationFrameVisualizer(animation, rec.path("cemsim", block, f"frame_{j:02d}"), 0)
            for k in range(n_frames + 1):
                clip.current_frame = k
                clip.set_property("visible", "boolean", bool(f.sequence[k % n_frames] == j))
    for key, value in _camera_properties(distance, direction):
        rec.send(SetProperty(key, value, rec.viewer_path(*CAMERA_PATH)))
    rec.send(SetAnimation(animation, play=True, repetitions=1_000_000))
    view = {"direction": direction.tolist(), "fov_deg": CAMERA_FOV_DEG, "fill": FILL, "cell": [float(c) for c in cell],
            "origin": (origin + centre).tolist(),  # meshcat's frame = the blocks' axes + origin + block offset
            "blocks": [{"name": f"mode_{f.mode_number}", "mode": f.mode_number,
                        "points": np.round(h, 4).ravel().tolist()} for f, h in zip(frames, hulls)]}
    return rec.commands, frames, view


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; overflow: hidden; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#cemsim-panel {{ position: absolute; top: 8px; left: 8px; font: 13px sans-serif; background: rgba(255,255,255,0.85);
  padding: 6px 10px; border-radius: 4px; max-width: 60vw; }}
#cemsim-panel label {{ display: block; cursor: pointer; }}
#cemsim-panel .swatch {{ display: inline-block; width: 10px; height: 10px; margin: 0 4px 0 2px; }}
#cemsim-panel .hint {{ color: #555; font-size: 12px; margin-top: 3px; }}
#cemsim-panel button {{ font: inherit; font-size: 12px; margin-top: 3px; cursor: pointer; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="cemsim-panel">{panel}</div>
<script>{viewer_js}</script>
<script type="application/json" id="cemsim-commands">{commands}</script>
<script type="application/json" id="cemsim-view">{view}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var cemsimCommands = JSON.parse(document.getElementById("cemsim-commands").textContent);
for (var i = 0; i < cemsimCommands.length; i++) {{
  var text = atob(cemsimCommands[i]);
  var bytes = new Uint8Array(text.length);
  for (var j = 0; j < text.length; j++) {{ bytes[j] = text.charCodeAt(j); }}
  viewer.handle_command_bytearray(bytes);  // in call order: objects first, then the animation
}}
var cemsimView = JSON.parse(document.getElementById("cemsim-view").textContent);
cemsimView.shown = cemsimView.blocks[0].name;

// the camera that shows the chosen blocks filling the window (as fit_camera in cemsim/viz/scene.py)
function cemsimFit() {{
  return cemsimFitPoints(cemsimPoints(cemsimView.shown), true);
}}

// the hull points of the shown blocks in meshcat's frame, at their blocks' offsets
function cemsimPoints(shown) {{
  var T = MeshCat.THREE, corners = [];
  cemsimView.blocks.forEach((b, i) => {{
    if (shown !== "all" && b.name !== shown) {{ return; }}
    var shift = new T.Vector3().fromArray(cemsimView.origin).add(new T.Vector3().fromArray(cemsimView.offsets[i]));
    for (var k = 0; k < b.points.length; k += 3) {{ corners.push(new T.Vector3().fromArray(b.points, k).add(shift)); }}
  }});
  return corners;
}}

// the grid of the "all modes" view with the largest drawing (as best_columns in cemsim/viz/scene.py)
function cemsimOffsets(columns) {{  // rows along the view's horizontal right, columns along z
  var n = cemsimView.blocks.length, rows = Math.ceil(n / columns), c = cemsimView.cell, d = cemsimView.direction;
  var norm = Math.hypot(d[0], d[1]), right = [-d[1] / norm, d[0] / norm];  // (-d) x z
  return cemsimView.blocks.map((b, i) => {{
    var across = (i % columns - 0.5 * (columns - 1)) * c[0];
    return [across * right[0], across * right[1], (0.5 * (rows - 1) - Math.floor(i / columns)) * c[1]];
  }});
}}
function cemsimLayout() {{
  var best = null;
  for (var columns = 1; columns <= cemsimView.blocks.length; columns++) {{
    cemsimView.offsets = cemsimOffsets(columns);
    var distance = cemsimFitPoints(cemsimPoints("all"), false);
    if (best === null || distance < best[1] * (1 - 1e-9)) {{ best = [columns, distance]; }}
  }}
  cemsimView.offsets = cemsimOffsets(best[0]);
  cemsimView.columns = best[0];
  cemsimView.blocks.forEach((b, i) => viewer.scene_tree.find(["meshcat", "cemsim", b.name]).object.position
    .fromArray(cemsimView.offsets[i]));
}}

// place the camera for the points (or, with apply false, only say how far it would be)
function cemsimFitPoints(corners, apply) {{
  var T = MeshCat.THREE, cam = viewer.camera, pane = document.getElementById("meshcat-pane");
  var lo = [0, 1, 2].map(k => Math.min(...corners.map(c => c.getComponent(k))));
  var hi = [0, 1, 2].map(k => Math.max(...corners.map(c => c.getComponent(k))));
  // all in meshcat's frame (z up; the three.js scene is turned -90 deg about x), as cemsimView's corners are
  var root = viewer.scene;
  root.updateMatrixWorld(true);  // before the first render the world matrices are not set yet
  var u = new T.Vector3().fromArray(cemsimView.direction).normalize();
  var right = new T.Vector3().crossVectors(u.clone().negate(), new T.Vector3(0, 0, 1)).normalize();
  var up = new T.Vector3().crossVectors(right, u.clone().negate());
  var aspect = pane.offsetWidth / window.innerHeight;
  var tanV = Math.tan(cemsimView.fov_deg * Math.PI / 360), tanH = tanV * aspect, fill = cemsimView.fill;
  var panel = document.getElementById("cemsim-panel");
  var inset = Math.min(0.4, (panel.offsetTop + panel.offsetHeight) / window.innerHeight);
  var X = corners.map(c => c.dot(right)), Y = corners.map(c => c.dot(up)), Z = corners.map(c => c.dot(u));
  function axis(C, low, high) {{  // window span [low, high] as tangents: nearest e, and the centring coordinate
    var upper = Math.max(...C.map((c, i) => c + high * Z[i])), lower = Math.min(...C.map((c, i) => c + low * Z[i]));
    function centre(e) {{  // bisect the feasible span [upper - high e, lower - low e] for a centred projection
      var a = upper - high * e, b = lower - low * e;
      for (var k = 0; k < 60; k++) {{
        var m = 0.5 * (a + b), t = C.map((c, i) => (c - m) / (e - Z[i]));
        if (Math.max(...t) + Math.min(...t) > low + high) {{ a = m; }} else {{ b = m; }}
      }}
      return 0.5 * (a + b);
    }}
    return [(upper - lower) / (high - low), centre];
  }}
  var ax = axis(X, -fill * tanH, fill * tanH), ay = axis(Y, -fill * tanV, (fill - 2 * inset) * tanV);
  var e = Math.max(ax[0], ay[0]);
  var centre = new T.Vector3((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
  var distance = e - centre.dot(u);
  if (!apply) {{ return distance; }}
  var camera = right.clone().multiplyScalar(ax[1](e)).addScaledVector(up, ay[1](e)).addScaledVector(u, e);
  var target = camera.clone().addScaledVector(u, -distance);
  // the camera's parent (/Cameras/default/rotated) has no transform in three.js's world (its +90 deg about x undoes
  // the scene's -90 deg), and OrbitControls takes its target in world coordinates
  cam.position.copy(root.localToWorld(camera.clone()));
  viewer.controls.target.copy(root.localToWorld(target.clone()));
  cam.fov = cemsimView.fov_deg;
  cam.near = distance / 1000;
  cam.far = distance * 20;
  cam.aspect = aspect;
  cam.updateProjectionMatrix();
  viewer.controls.update();
  viewer.set_dirty();
  return distance;
}}

function cemsimShow(name) {{
  if (name !== "all" && !cemsimView.blocks.some(b => b.name === name)) {{ name = cemsimView.blocks[0].name; }}
  cemsimView.shown = name;
  cemsimLayout();
  cemsimView.blocks.forEach(b => viewer.set_property(["meshcat", "cemsim", b.name], "visible",
                                                     name === "all" || b.name === name));
  var radio = document.querySelector('input[name="cemsim-mode"][value="' + name + '"]');
  if (radio) {{ radio.checked = true; }}
  document.body.dataset.shown = name;
  cemsimFit();
}}

document.querySelectorAll('input[name="cemsim-mode"]').forEach(r => r.addEventListener("change", () => {{
  cemsimShow(r.value);
  if (location.protocol !== "about:") {{ history.replaceState(null, "", "#" + (r.value === "all" ? "all" :
                                                                             "mode=" + r.value.slice(5))); }}
}}));
document.getElementById("cemsim-play").addEventListener("click", e => {{
  if (viewer.animator.playing) {{ viewer.animator.pause(); e.target.textContent = "play"; }}
  else {{ viewer.animator.play(); e.target.textContent = "pause"; }}
}});
function cemsimFromHash() {{  // #all, #mode=8: the view to open on (default: the first mode)
  var h = location.hash.slice(1);
  cemsimShow(h === "all" ? "all" : h.startsWith("mode=") ? "mode_" + h.slice(5) : cemsimView.blocks[0].name);
}}
window.addEventListener("resize", () => {{ cemsimLayout(); cemsimFit(); }});
window.addEventListener("hashchange", cemsimFromHash);
requestAnimationFrame(cemsimFromHash);  // after the viewer has sized its pane
cemsimFromHash();
</script>
</body>
</html>
"""


def _viewer_js():
    import meshcat

    js = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return js.read_text(encoding="utf-8")


def mode_shape_html(structure, modes, mode_numbers, path, *, scale=None, n_frames=24, fps=24, cables=False):
    """Write a self-contained HTML page (no network: meshcat's bundled viewer inlined) animating mode shapes.

    Each mode is drawn in its own block in its own colour over the undeformed truss (grey): a flip-book of
    ``n_frames`` frames per cycle (one ``LineSegments`` object per distinct frame, shown by a visibility track), all
    modes with the same period ``n_frames / fps`` s. The page opens on a 3/4 view of the first mode that fills the
    window (:func:`fit_camera`, refitted when the window is resized); the panel's mode picker shows one mode or all
    of them (a column of blocks, a grid beyond three), and the address ``page.html#mode=8`` or ``page.html#all``
    opens on that view. Drag to rotate, scroll to zoom, right-drag to pan; meshcat's own controls (top right) keep
    the animation's speed and scrubber.

    Parameters
    ----------
    structure : StructuralModel
    modes : cemsim.modal.Modes
    mode_numbers : sequence of int
        1-based mode indices (``cemsim modes`` lists them).
    path : str or Path
        Output ``.html`` file.
    scale : float, optional
        Factor on the mass-normalized shapes (m sqrt(kg)); default per mode: the largest node translation is 8 %
        of the model's largest extent.
    n_frames : int
        Frames per cycle (a multiple of 4).
    fps : float
        Frames per second of the animation.
    cables : bool
        Also draw the suspension cables.

    Returns
    -------
    (pathlib.Path, list of ModeShapeFrames)
    """
    from cemsim.errors import CemsimError

    path = Path(path)
    if path.suffix.lower() != ".html":
        raise CemsimError(f"{path}: a mode-shape page must end in .html")
    mode_numbers = [int(n) for n in mode_numbers]
    if not mode_numbers:
        raise CemsimError("no modes to draw")
    if len(set(mode_numbers)) != len(mode_numbers):
        raise CemsimError(f"modes {mode_numbers}: each mode once")
    if not (np.isfinite(fps) and fps > 0):
        raise CemsimError(f"fps must be a positive number, got {fps!r}")
    commands, frames, view = _scene_commands(structure, modes, mode_numbers, scale=scale, n_frames=n_frames, fps=fps,
                                             cables=cables)
    choices = [
        f'<label><input type="radio" name="cemsim-mode" value="mode_{f.mode_number}"{" checked" if i == 0 else ""}>'
        f'<span class="swatch" style="background:#{_MODE_COLOURS[i % len(_MODE_COLOURS)]:06x}"></span>'
        f"mode {f.mode_number}: {f.freq_hz:.3f} Hz, {html.escape(f.description)} (peak "
        f"{np.abs(f.scale) * _peak(f):.3g} m drawn)</label>"
        for i, f in enumerate(frames)]
    if len(frames) > 1:
        choices.append('<label><input type="radio" name="cemsim-mode" value="all">all modes (in the order '
                       "listed: left to right, top down)</label>")
    panel = (f"<b>{html.escape(structure.name)}</b>: mode shapes (magnified; undeformed in grey)"
             + "".join(choices)
             + '<div class="hint"><button id="cemsim-play" type="button">pause</button> drag: rotate, scroll: '
               "zoom, right-drag: pan; speed and scrubber: meshcat's controls (top right)</div>")
    page = _PAGE.format(title=html.escape(f"{structure.name} mode shapes {', '.join(map(str, mode_numbers))}"),
                        panel=panel, viewer_js=_viewer_js(),
                        commands=json.dumps([base64.b64encode(c).decode("ascii") for c in commands]),
                        view=json.dumps(view).replace("</", "<\\/"))
    from cemsim.io.atomic import write_text

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    write_text(path, page)  # atomic: an earlier page at the path survives a failed write
    return path, frames


def _peak(frames):
    """Largest node translation of a mode per unit scale: max |phi| over the drawn nodes (1/sqrt(kg))."""
    rest = frames.positions[len(frames.levels) // 2]
    top = frames.positions[-1]
    return float(np.linalg.norm(top - rest, axis=1).max() / abs(frames.scale)) if frames.scale else 0.0


def decode_page_commands(text):
    """The drawing commands embedded in a page written by :func:`mode_shape_html`, as decoded dicts
    (numpy arrays for the packed typed arrays). For tests and inspection."""
    _, umsgpack = _meshcat()
    start = text.index('<script type="application/json" id="cemsim-commands">')
    start = text.index(">", start) + 1
    end = text.index("</script>", start)
    dtypes = {0x12: np.uint8, 0x15: np.int32, 0x16: np.uint32, 0x17: np.float32}  # meshcat.geometry.threejs_type

    def ext(obj):
        if isinstance(obj, umsgpack.Ext):
            return np.frombuffer(obj.data, dtype=dtypes.get(obj.type, np.uint8))
        if isinstance(obj, dict):
            return {k: ext(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [ext(v) for v in obj]
        return obj

    return [ext(umsgpack.unpackb(base64.b64decode(c))) for c in json.loads(text[start:end])]


def live_view(structure, modes=None, mode_numbers=(), *, scale=None, n_frames=24, fps=24, cables=False, open=True):
    """Draw the model (and animate mode shapes) in a live meshcat viewer; returns the ``meshcat.Visualizer``.

    Starts a meshcat server that listens on 127.0.0.1 only (:mod:`cemsim.viz.meshcat_server`: zmq on
    tcp://127.0.0.1:6000, the page on http://127.0.0.1:7000/static/, the next free ports if busy; meshcat's own
    server would serve the page on every interface). ``vis.window.server_proc`` is the server process (terminated
    at exit). With modes, the drawing is the one of :func:`mode_shape_html` (every mode shown, in the grid of
    :func:`best_columns`); without, the mesh of :func:`truss_mesh`; both under the 3/4 camera of
    :func:`fit_camera`, for a 4:3 window (the live page cannot refit itself). ``open`` opens a browser on it.
    """
    import atexit
    import contextlib
    import io

    import meshcat
    from meshcat.visualizer import ViewerWindow

    from cemsim.viz.meshcat_server import start_server

    proc, zmq_url, _ = start_server()
    atexit.register(lambda: (proc.poll() is None and proc.terminate(), proc.wait()))
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the address itself: the caller says it
        window = ViewerWindow(zmq_url=zmq_url, start_server=False, server_args=[])
    window.server_proc = proc
    vis = meshcat.Visualizer(window=window)
    if open:
        vis.open()
    if modes is not None and len(mode_numbers):
        # fitted for a 4:3 window: the live page cannot refit to its window as the offline page does, and a
        # narrower assumption keeps the drawing inside the usual wider ones
        commands, _, _ = _scene_commands(structure, modes, list(mode_numbers), scale=scale, n_frames=n_frames,
                                         fps=fps, cables=cables, aspect=4 / 3)
        for data in commands:
            import umsgpack

            cmd = umsgpack.unpackb(data)
            vis.window.zmq_socket.send_multipart([cmd["type"].encode(), cmd.get("path", "").encode(), data])
            vis.window.zmq_socket.recv()
        return vis
    from meshcat.commands import SetProperty
    from meshcat.path import Path as ScenePath

    g = meshcat.geometry
    mesh = truss_mesh(structure, cables=cables)
    colour = np.asarray(mesh.visual.vertex_colors[:, :3], np.float32) / 255.0
    direction = view_direction()
    target, distance = fit_camera(_hull_points(np.asarray(mesh.vertices)), direction, 4 / 3)
    vis["cemsim"].set_transform(_translation(-target))  # the orbit centre (the origin) on the model
    vis["cemsim"].set_object(g.TriangularMeshGeometry(mesh.vertices, mesh.faces, color=colour),
                             g.MeshLambertMaterial(vertexColors=True))
    for key, value in _camera_properties(distance, direction):
        vis.window.send(SetProperty(key, value, ScenePath(CAMERA_PATH)))
    return vis
