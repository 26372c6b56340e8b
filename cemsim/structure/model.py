"""The immutable structural model: matrices, DOF labels, equilibrium geometry and element table."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from cemsim.errors import StructureError
from cemsim.structure.assembly import assemble_matrices
from cemsim.structure.schema import ModelDefinition, load_model

__all__ = ["ElementLayout", "SpringElement", "StructuralModel", "build_structure", "build_layout"]

_AXES = ("x", "y", "z")
_ROT = ("rx", "ry", "rz")


@dataclass(frozen=True)
class SpringElement:
    """A Cartesian spring: a payload attachment (node to payload point), a ground spring or a device."""

    id: int
    group: str
    kind: str  # "attachment", "ground" or "device"
    node: int
    payload: int  # -1 for springs to the ground
    stiffness: tuple  # N/m, x y z
    stage1_stiffness: float = 0.0  # devices only: vertical stiffness while finding their load


@dataclass(frozen=True)
class ElementLayout:
    """Index-level description of a model (what both the exudyn system and the own assembly need)."""

    n_nodes: int
    n_payloads: int
    ndof: int
    node_mass: np.ndarray  # kg, lumped masses including half of each member's mass
    member_nodes: np.ndarray  # (m, 2) node indices
    member_stiffness: np.ndarray  # N/m
    springs: tuple
    payload_mass: np.ndarray
    payload_inertia: np.ndarray  # (p, 3, 3)
    payload_cg: np.ndarray  # nominal (p, 3)
    payload_dof0: np.ndarray  # first DOF of each payload

    @property
    def n_members(self):
        return len(self.member_nodes)


def build_layout(definition: ModelDefinition):
    """Index-level layout of a model definition, with the members' stress-free lengths."""
    n = len(definition.node_names)
    index = {name: i for i, name in enumerate(definition.node_names)}
    mass = definition.node_mass.copy()
    nodes = np.array([[index[a], index[b]] for a, b in (m.nodes for m in definition.members)], int
                     ).reshape(-1, 2)
    for m, (a, b) in zip(definition.members, nodes):
        mass[a] += m.mass / 2
        mass[b] += m.mass / 2
    massless = np.flatnonzero(mass <= 0)
    if massless.size:
        raise StructureError(f"model {definition.name!r}: node {definition.node_names[massless[0]]!r} has no "
                             "mass (give the truss a node_mass, the member class a mass, or a lumped_mass); "
                             f"{massless.size} node(s) without mass")
    stiffness = np.array([m.stiffness for m in definition.members], float)
    nominal_length = np.linalg.norm(definition.node_xyz[nodes[:, 1]] - definition.node_xyz[nodes[:, 0]], axis=1)
    total_weight = (mass.sum() + sum(p.mass for p in definition.payloads)) * definition.gravity
    reference_length = nominal_length.copy()
    if definition.cables:
        tension = total_weight / len(definition.cables)  # a first guess; the static solution corrects it
        is_cable = np.array([m.prestress == "cable" for m in definition.members])
        reference_length[is_cable] -= tension / stiffness[is_cable]
        for c in definition.cables:  # stretched by more than its length under its share of the weight: no cable
            if not tension / c.stiffness < c.length:
                raise StructureError(f"{definition.source_path}: cable {c.name!r}: its stiffness "
                                     f"{c.stiffness:.4g} N/m stretches it by {tension / c.stiffness:.4g} m under its "
                                     f"share of the weight ({tension:.4g} N), more than its length {c.length:.4g} m: "
                                     "too soft to carry the load")
    springs = []
    p_index = {p.name: k for k, p in enumerate(definition.payloads)}
    next_id = 1 + max([m.id for m in definition.members] + [s.id for s in definition.ground_springs]
                      + [c.device_id for c in definition.cables] + [0])
    for p in definition.payloads:
        for node in p.attach:
            springs.append(SpringElement(next_id, p.group + " Attachments", "attachment", index[node],
                                         p_index[p.name], (p.attach_stiffness,) * 3))
            next_id += 1
    for s in definition.ground_springs:
        springs.append(SpringElement(s.id, s.group, "ground", index[s.node], -1, tuple(s.stiffness)))
    for c in definition.cables:
        top = index[f"{c.name}.{c.elements}"]
        springs.append(SpringElement(c.device_id, c.device_group, "device", top, -1,
                                     (c.device_lateral_stiffness, c.device_lateral_stiffness,
                                      c.device_stiffness), c.stiffness * 1e3))
    n_pay = len(definition.payloads)
    layout = ElementLayout(
        n_nodes=n, n_payloads=n_pay, ndof=3 * n + 6 * n_pay, node_mass=mass, member_nodes=nodes,
        member_stiffness=stiffness, springs=tuple(springs),
        payload_mass=np.array([p.mass for p in definition.payloads], float),
        payload_inertia=np.array([p.inertia for p in definition.payloads], float).reshape(-1, 3, 3),
        payload_cg=np.array([p.cg for p in definition.payloads], float).reshape(-1, 3),
        payload_dof0=3 * n + 6 * np.arange(n_pay),
    )
    return layout, reference_length


@dataclass(frozen=True)
class StructuralModel:
    """A structural model at static equilibrium under gravity (immutable; SI units).

    Attributes
    ----------
    definition : ModelDefinition
        The loaded model file.
    layout : ElementLayout
        Index-level element table.
    M, K_e, K_g : scipy.sparse.csr_matrix
        Lumped mass, elastic (material) stiffness and geometric stiffness from the static preload, from
        cemsim's own assembly at exudyn's equilibrium. ``K = K_e + K_g``.
    K_exudyn : scipy.sparse.csr_matrix
        exudyn's tangent stiffness at the same state, symmetrized and transformed to cemsim's payload
        rotation coordinates (see :meth:`ExudynSystem.stiffness_matrix`), kept for cross-checks.
    dof_labels : tuple of str
        ``"<node>.x"`` ... and ``"<payload>.rx"`` ...
    xyz : ndarray, shape (n_nodes, 3)
        Node coordinates at equilibrium (m); ``xyz_nominal`` the stress-free geometry of the file.
    member_forces : ndarray
        Static axial force of every member (N, tension positive), from exudyn.
    member_length : ndarray
        Member lengths at equilibrium (m).
    """

    definition: ModelDefinition
    layout: ElementLayout
    M: sp.csr_matrix
    K_e: sp.csr_matrix
    K_g: sp.csr_matrix
    K_exudyn: sp.csr_matrix | None
    dof_labels: tuple
    xyz: np.ndarray
    xyz_nominal: np.ndarray
    payload_cg: np.ndarray
    payload_rotation: np.ndarray
    member_forces: np.ndarray
    member_length: np.ndarray
    spring_forces: np.ndarray
    device_loads: np.ndarray

    @property
    def K(self):
        """Total tangent stiffness K_e + K_g (N/m)."""
        return (self.K_e + self.K_g).tocsr()

    @property
    def ndof(self):
        return self.layout.ndof

    @property
    def name(self):
        return self.definition.name

    def node_dofs(self, node):
        """The three translational DOF indices of a node (by name or index)."""
        i = self.definition.node_index(node) if isinstance(node, str) else int(node)
        return 3 * i + np.arange(3)

    def payload_dofs(self, name):
        """The six DOF indices (x y z rx ry rz) of a payload by name."""
        for p, payload in enumerate(self.definition.payloads):
            if payload.name == name:
                return self.layout.payload_dof0[p] + np.arange(6)
        raise KeyError(f"no payload named {name!r} in model {self.name!r}")

    def total_mass(self):
        """Total mass (kg)."""
        return float(self.layout.node_mass.sum() + self.layout.payload_mass.sum())

    def member_table(self):
        """One dict per member (SI): id, group, bay, type, nodes, length, stiffness, static force."""
        rows = []
        for k, m in enumerate(self.definition.members):
            rows.append({"id": m.id, "group": m.group, "bay": m.bay, "type": m.kind, "class": m.member_class,
                         "nodes": list(m.nodes), "length": float(self.member_length[k]),
                         "stiffness": m.stiffness, "static_force": float(self.member_forces[k])})
        return rows

    def with_member_stiffness(self, members, stiffness, static_update=True):
        """A copy with new axial stiffnesses (N/m) of some members, re-equilibrated to first order.

        The banded MSE analysis of §4.3.5 swaps the damper struts' stiffness band by band; rebuilding and
        re-solving the static equilibrium in exudyn for each band would dominate its cost. Here the static
        state is updated by one Newton step instead: the changed members' static elongation e = N/k now
        carries (k_new - k_old) e more tension, the tangent stiffness K_e + K_g takes up that load
        (K_t du = r), and the geometry and the member forces move by du before K_e and K_g are reassembled
        (M does not change); the payload attachment forces, which carry the unchanged payload weights, are kept.
        Against a full exudyn rebuild, for the 60 phase2_60 struts 30 % softer (tests/test_mse.py), every
        frequency agrees within 8e-5 (the roll pendulum within 1e-5); ``static_update=False`` keeps the old
        static state and geometry and is 3.0e-4 off at the roll pendulum. ``K_exudyn`` is dropped: it no
        longer describes this copy.
        """
        from cemsim.structure.assembly import assemble_matrices, axial_stiffness_matrix

        members = np.asarray(members, int)
        stiffness = np.asarray(stiffness, float)
        if members.shape != stiffness.shape or np.any(~(stiffness > 0)):
            raise StructureError("with_member_stiffness needs one positive stiffness per member index")
        layout0 = self.layout
        k = layout0.member_stiffness.copy()
        delta = stiffness - k[members]
        k[members] = stiffness
        definition = dataclasses.replace(self.definition, members=tuple(
            dataclasses.replace(m, stiffness=float(k[i])) if i in set(members.tolist()) else m
            for i, m in enumerate(self.definition.members)))
        layout = dataclasses.replace(layout0, member_stiffness=k)
        K_e = (self.K_e + axial_stiffness_matrix(layout0, self.xyz, members, delta)).tocsr()
        if not static_update:
            return dataclasses.replace(self, K_e=K_e, K_exudyn=None, definition=definition, layout=layout)

        import scipy.sparse.linalg as spla

        # the out-of-balance load of the changed members: extra tension dN = dk e along each member
        nodes = layout0.member_nodes
        d = self.xyz[nodes[:, 1]] - self.xyz[nodes[:, 0]]
        n = d / np.linalg.norm(d, axis=1)[:, None]
        dN = delta * self.member_forces[members] / layout0.member_stiffness[members]
        r = np.zeros(layout0.ndof)
        i, j = nodes[members, 0], nodes[members, 1]
        np.add.at(r, (3 * i[:, None] + np.arange(3)).ravel(), (dN[:, None] * n[members]).ravel())
        np.add.at(r, (3 * j[:, None] + np.arange(3)).ravel(), (-dN[:, None] * n[members]).ravel())
        du = spla.spsolve((K_e + self.K_g).tocsc(), r)
        nn = layout0.n_nodes
        u_nodes = du[:3 * nn].reshape(nn, 3)
        xyz = self.xyz + u_nodes
        forces = self.member_forces + k * np.einsum("mi,mi->m", n, u_nodes[nodes[:, 1]] - u_nodes[nodes[:, 0]])
        forces[members] += dN
        p0 = layout0.payload_dof0
        payload_cg = self.payload_cg + np.stack([du[q:q + 3] for q in p0]) if len(p0) else self.payload_cg
        _, K_e, K_g = assemble_matrices(layout, xyz, forces, payload_cg, self.spring_forces)
        return dataclasses.replace(self, K_e=K_e, K_g=K_g, K_exudyn=None, definition=definition, layout=layout,
                                   xyz=xyz, payload_cg=payload_cg, member_forces=forces,
                                   member_length=np.linalg.norm(xyz[nodes[:, 1]] - xyz[nodes[:, 0]], axis=1))

    def with_definition(self, definition):
        """A new structural model built from another definition (e.g. with dampers or tuned parameters)."""
        return build_structure(definition)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)


def _labels(definition):
    labels = [f"{n}.{a}" for n in definition.node_names for a in _AXES]
    for p in definition.payloads:
        labels += [f"{p.name}.{a}" for a in _AXES + _ROT]
    return tuple(labels)


def build_structure(model=None, member_stiffness=None, cross_check=True):
    """Build a model in exudyn, solve its static equilibrium under gravity and assemble its matrices.

    Parameters
    ----------
    model : ModelDefinition, str, path or None
        A loaded definition, a model file path or a shipped model's name; None gives the default model.
    member_stiffness : array_like, optional
        Override of the members' axial stiffnesses (N/m), in the order of ``definition.members``
        (used by damper studies: damper struts get their band stiffness).
    cross_check : bool
        Also assemble exudyn's own tangent stiffness (``K_exudyn``) for cross-checks; False leaves it
        None and saves ~20 % of the build time (used by calibration loops).

    Returns
    -------
    StructuralModel

    Raises
    ------
    StructureError
        If the structure is not supported or its static equilibrium is not found.
    """
    from cemsim.structure.exudyn_system import ExudynSystem

    definition = model if isinstance(model, ModelDefinition) else load_model(model)
    if member_stiffness is not None:
        member_stiffness = np.asarray(member_stiffness, float)
        if member_stiffness.shape != (len(definition.members),) or np.any(~(member_stiffness > 0)):
            raise StructureError("member_stiffness must hold one positive stiffness per member")
        definition = dataclasses.replace(definition, members=tuple(
            dataclasses.replace(m, stiffness=float(k)) for m, k in zip(definition.members, member_stiffness)))
    if definition.gravity > 0 and not (definition.cables or definition.ground_springs):
        raise StructureError(f"model {definition.name!r} has gravity but no cables or ground springs: it is "
                             "not supported (set gravity = 0 for a free structure)")
    layout, reference_length = build_layout(definition)
    try:
        system = ExudynSystem(layout, definition.node_xyz, reference_length, definition.gravity)
    except (RuntimeError, ValueError) as exc:  # exudyn's own checks of its items (ExudynValueError ...)
        raise StructureError(f"{definition.source_path}: exudyn refused the model: "
                             f"{' '.join(str(exc).split())}") from None
    try:
        state = system.solve_static()
    except StructureError as exc:
        raise StructureError(f"{definition.source_path}: {exc}") from None
    K_exudyn = None
    if cross_check:
        K_exudyn = system.stiffness_matrix(state.payload_rotation)
        K_exudyn = (0.5 * (K_exudyn + K_exudyn.T)).tocsr()
    M, K_e, K_g = assemble_matrices(layout, state.xyz, state.member_forces, state.payload_cg,
                                    state.spring_forces)
    length = np.linalg.norm(state.xyz[layout.member_nodes[:, 1]] - state.xyz[layout.member_nodes[:, 0]], axis=1)
    return StructuralModel(
        definition=definition, layout=layout, M=M, K_e=K_e, K_g=K_g, K_exudyn=K_exudyn,
        dof_labels=_labels(definition), xyz=state.xyz, xyz_nominal=definition.node_xyz.copy(),
        payload_cg=state.payload_cg, payload_rotation=state.payload_rotation, member_forces=state.member_forces,
        member_length=length,
        spring_forces=state.spring_forces, device_loads=state.device_loads,
    )
