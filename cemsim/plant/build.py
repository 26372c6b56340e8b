"""Building the modal plant from modal data: input/output matrices, identified overrides, damped models.

:func:`build_plant` takes plain modal data (frequencies in Hz, damping ratios, mass-normalized mode shapes
on every DOF of a :class:`~cemsim.structure.StructuralModel`), so undamped modes
(:func:`cemsim.modal.solve_modes`) and damped MSE modes (:func:`cemsim.damping.mse.banded_mse`) both work.

Rotations at a station (eq. 2.5's phi_ij). The truss nodes of the node-ball model have translations only.
A station node that is attached to a rigid payload (every CEM thruster/accelerometer node is on one of the
four thruster plates) takes the payload's rotation DOFs (rx, ry, rz: small rotations about the global
axes). Any other node takes the least-squares rigid rotation of the nodes joined to it by a member:
theta minimizing sum_i |(u_i - u_0) - theta x (r_i - r_0)|^2 (:func:`station_rotation` with
``method="nodes"``): a local average over the member neighbours, which equals a plate's rotation only where all
neighbours are on the plate (the tests check both routes agree on an end plate; on the middle plate, whose
node has neighbours in the next bay, the fit differs by up to ~20 % for the first elastic modes).

Gravity term sign (eq. 2.4): the accelerometer reads the specific force along its axis u; a small rotation
theta tilts u by theta x u, adding g theta . (u x z) = g theta . (g_hat x u) with g_hat = -z. So phi_ij is
the rotation about e = g_hat x u / |g_hat x u|, and a positive phi tilts the axis up, i.e. puts a component
of the gravitational acceleration along -u, as the report's convention says; the term is
g cos(alpha_j) phi_ij xi_i (eq. 2.5; |g_hat x u| = cos alpha for the mount angle alpha).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.optimize as so

from cemsim.errors import CemsimError
from cemsim.plant.blocks import SAMPLE_RATE_HZ, bessel_filter, thruster_gains_si
from cemsim.plant.model import OSS_GIMBALS, ModalPlant

__all__ = ["DEFAULT_DAMPING", "PLANT_FORMS", "adf_plant", "TABLE_2_1_IDENTIFIED", "TABLE_2_3_IDENTIFIED", "build_plant",
           "damped_modal_data",
           "TABLE_2_3_TO_2_1", "damped_identified_overrides", "track_modes",
           "damped_plant", "identified_overrides", "identified_damped_overrides", "inherent_damped_overrides",
           "plant_from_modes",
           "station_rotation"]

#: Damping ratio of modes without an identified value. Report §2.2.1: "elastic modes not listed in Table 2.1 were
#: assumed to have 0.1 damping ratio"; read as 0.1 percent (interpretation: Table 2.1 gives damping in percent, its
#: elastic modes have 0.22-0.45 %, and a ratio of 0.1 would be ten times the damped article's).
DEFAULT_DAMPING = 0.001

#: Table 2.1 ID columns: report mode number -> (description, FEM Hz, ID Hz, ID damping %).
TABLE_2_1_IDENTIFIED = {
    1: ("Lateral Pendulum", 0.130, 0.16, 3.5), 2: ("Longitudinal Pendulum", 0.132, 0.16, 3.66),
    3: ("Yaw", 0.136, 0.16, 5.0), 4: ("Reflector-Tower Bounce", 0.180, 0.21, 5.88),
    5: ("Laser-Tower Bounce", 0.181, 0.21, 5.81), 6: ("Roll", 0.303, 0.355, 2.42),
    7: ("First Torsion", 1.712, 1.775, 0.35), 8: ("Pitch First Bending", 2.380, 2.432, 0.22),
    9: ("Yaw First Bending/Torsion", 2.981, 3.042, 0.34), 10: ("Pitch Second Bending", 5.427, 5.675, 0.26),
    11: ("Yaw Second Bending/Torsion", 5.871, 6.112, 0.30), 20: ("Laser Tower/Main Truss", 7.700, 7.776, 0.45),
    21: ("Second Torsion", 8.402, 8.695, 0.31), 22: ("Pitch Third Bending", 8.881, 9.147, 0.23),
    23: ("Laser-Tower/Susp. Truss", 9.892, 10.23, 0.22),
}

#: Table 2.3: identified damped model, elastic mode number -> (Hz, damping %).
TABLE_2_3_IDENTIFIED = {
    1: (1.74, 1.31), 2: (2.29, 2.42), 3: (2.86, 2.53), 4: (5.30, 4.00), 5: (6.03, 4.65), 6: (7.86, 7.89),
    7: (8.65, 4.35), 8: (9.20, 3.20), 9: (10.64, 4.20), 10: (13.16, 3.40), 11: (13.40, 2.31), 12: (13.98, 1.82),
    13: (14.59, 2.81), 14: (15.12, 2.00), 15: (15.86, 1.62), 16: (17.94, 2.06), 17: (18.12, 2.14), 18: (18.58, 9.21),
}

_AXES = np.eye(3)
_DOWN = np.array([0.0, 0.0, -1.0])  # gravity direction (the model's z is up)


def _payload_of(structure, node):
    for payload in structure.definition.payloads:
        if node in payload.attach:
            return payload.name
    return None


def _neighbours(structure, node):
    out = set()
    for m in structure.definition.members:
        if node in m.nodes:
            out.update(n for n in m.nodes if n != node)
    return sorted(out)


def station_rotation(structure, node, phi, method="auto"):
    """Modal rotation vectors (rad per unit modal coordinate, global axes) at a node: array (3, n_modes).

    Parameters
    ----------
    structure : StructuralModel
    node : str
        Node name.
    phi : ndarray, shape (ndof, n_modes)
        Mode shapes on every DOF.
    method : {"auto", "payload", "nodes"}
        ``payload``: the rotation DOFs of the rigid payload the node is attached to; ``nodes``: the
        least-squares rigid rotation of the node and its member neighbours; ``auto``: payload if there is one.
    """
    phi = np.asarray(phi, float).reshape(structure.ndof, -1)
    payload = _payload_of(structure, node)
    if method in ("auto", "payload") and payload is not None:
        return phi[structure.payload_dofs(payload)[3:]]
    if method == "payload":
        raise CemsimError(f"node {node!r} is not attached to a payload")
    names = [node] + _neighbours(structure, node)
    if len(names) < 3:
        raise CemsimError(f"node {node!r} has fewer than two member neighbours: no rotation can be fitted")
    definition = structure.definition
    index = [definition.node_index(n) for n in names]
    r = structure.xyz[index]
    d = r - r.mean(axis=0)
    u = np.stack([phi[structure.node_dofs(i)] for i in index])  # (k, 3, n)
    u = u - u.mean(axis=0)
    # theta x d = -[d]x theta
    G = np.vstack([-np.cross(di, _AXES).T for di in d])  # theta x d_i = -[d_i]x theta = G_i theta
    theta, *_ = np.linalg.lstsq(G, u.reshape(-1, u.shape[-1]), rcond=None)
    return theta


def _station_rows(structure, stations, phi, rotation_method):
    """h (n_modes, n_stations) along each direction and phi about g_hat x u (gravity-term rotation)."""
    h, rot, cos_alpha = [], [], []
    for st in stations:
        u = np.asarray(st.direction, float)
        u = u / np.linalg.norm(u)
        h.append(u @ sum(w * phi[structure.node_dofs(n)] for n, w in st.points))
        axis = np.cross(_DOWN, u)
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            rot.append(np.zeros(phi.shape[1]))
        else:
            rot.append((axis / norm) @ station_rotation(structure, st.node, phi, rotation_method))
        cos_alpha.append(np.cos(np.radians(st.mount_angle_deg)))
    return np.array(h).T, np.array(rot), np.array(cos_alpha)


def build_plant(structure, freq_hz, zeta, phi, *, keep_modes=None, gimbal=True, accelerometers=True, velocity=False,
                modal_outputs=False, dynamics=True, delay=True, sample_rate_hz=SAMPLE_RATE_HZ,
                overrides=None, gravity=None, sensor_filter=None, rotation_method="auto", source=""):
    """The modal plant from plain modal data (report ``cem``/``fem2sys``).

    Parameters
    ----------
    structure : StructuralModel
        Gives the stations, payloads, DOF numbering and gravity (SI).
    freq_hz : array_like
        Natural frequencies (Hz) of the modes in ``phi``.
    zeta : float or array_like
        Damping ratios (1).
    phi : ndarray, shape (ndof, n_modes)
        Mass-normalized mode shapes on every DOF (m per sqrt(kg), rad per sqrt(kg m^2)).
    keep_modes : sequence of int, optional
        1-based mode numbers to keep (``cem``'s ``modes``; default all).
    gimbal : bool
        OSS #1, #2, #4 x/y LOS outputs (``'gmbl'``).
    accelerometers, velocity : bool
        Accelerometer outputs ``accel_j`` (eq. 2.5, m/s^2) and velocity outputs ``vel_j`` (m/s) at the
        accelerometer stations (``'velocity'``: give ``accelerometers=False, velocity=True``).
    modal_outputs : bool
        Modal coordinates ``xi_k`` as outputs (criterion outputs).
    dynamics, delay : bool
        ``False`` as ``cem``'s ``'nodyn'`` / ``'nodelay'`` (thruster gains stay).
    sample_rate_hz : float
        Sample rate (Hz) of the delay (one sample) and of the discretization.
    overrides : dict, optional
        Mode number -> (freq_hz, zeta) replacing the modal values (identified values).
    gravity : float, optional
        g (m/s^2); default the structure's.

    Returns
    -------
    ModalPlant
    """
    freq_hz = np.asarray(freq_hz, float).ravel()
    phi = np.asarray(phi, float).reshape(structure.ndof, -1)
    n_all = freq_hz.size
    if phi.shape[1] != n_all:
        raise ValueError(f"{n_all} frequencies but {phi.shape[1]} mode shapes")
    zeta = np.broadcast_to(np.asarray(zeta, float), (n_all,)).copy()
    freq = freq_hz.copy()
    applied = []
    for mode, (f_new, z_new) in sorted((overrides or {}).items()):
        if not 1 <= mode <= n_all:
            raise CemsimError(f"override for mode {mode}: the modal data has modes 1..{n_all}")
        applied.append({"mode": int(mode), "freq_hz_from": float(freq[mode - 1]), "freq_hz": float(f_new),
                        "damping_pct_from": float(100 * zeta[mode - 1]), "damping_pct": float(100 * z_new)})
        freq[mode - 1], zeta[mode - 1] = f_new, z_new
    keep = np.arange(1, n_all + 1) if keep_modes is None else np.asarray(list(keep_modes), int)
    if keep.size == 0 or keep.min() < 1 or keep.max() > n_all:
        raise CemsimError(f"mode selection {list(keep)} outside the modal data's modes 1..{n_all}")
    phi_k = phi[:, keep - 1]
    g = structure.definition.gravity if gravity is None else float(gravity)
    definition = structure.definition
    numbers = [st.index for st in definition.thrusters]
    gain, sigma = thruster_gains_si()
    if numbers != list(range(1, gain.size + 1)):
        raise CemsimError(f"{definition.source_path}: the plant needs the {gain.size} thrusters of Table 2.2 numbered "
                          f"1-{gain.size} (their gains and break frequencies); the model has thrusters {numbers}")
    h, _, _ = _station_rows(structure, definition.thrusters, phi_k, rotation_method)
    n = keep.size
    outputs, kinds, cd, cv, ca = [], [], [], [], []
    zero = np.zeros(n)
    if accelerometers or velocity:
        h_acc, rot, cos_alpha = _station_rows(structure, definition.accelerometers, phi_k, rotation_method)
        if accelerometers:
            for j, st in enumerate(definition.accelerometers):
                outputs.append(f"accel_{st.index}")
                kinds.append("accel")
                cd.append(g * cos_alpha[j] * rot[j])  # eq. 2.5
                cv.append(zero)
                ca.append(h_acc[:, j])
        if velocity:
            for j, st in enumerate(definition.accelerometers):
                outputs.append(f"vel_{st.index}")
                kinds.append("vel")
                cd.append(zero)
                cv.append(h_acc[:, j])
                ca.append(zero)
    if gimbal:
        for oss, payload in OSS_GIMBALS:
            dofs = structure.payload_dofs(payload)
            for axis, dof in (("x", dofs[3]), ("y", dofs[4])):  # eq. 2.7
                outputs.append(f"{oss}_{axis}")
                kinds.append("los")
                cd.append(phi_k[dof])
                cv.append(zero)
                ca.append(zero)
    if modal_outputs:
        for k, mode in enumerate(keep):
            outputs.append(f"xi_{int(mode)}")
            kinds.append("modal")
            e = np.zeros(n)
            e[k] = 1.0
            cd.append(e)
            cv.append(zero)
            ca.append(zero)
    if not outputs:
        raise CemsimError("the plant has no outputs: keep accelerometers, velocities, gimbal LOS or modal outputs")
    return ModalPlant(
        mode_numbers=keep, omega=2.0 * np.pi * freq[keep - 1], zeta=zeta[keep - 1], h=h,
        c_disp=np.array(cd), c_vel=np.array(cv), c_acc=np.array(ca), outputs=tuple(outputs),
        output_kinds=tuple(kinds), thruster_gain=gain, thruster_break=sigma, dynamics=dynamics, delay=delay,
        sensor_filter=sensor_filter or bessel_filter(), sample_rate_hz=float(sample_rate_hz),
        overrides=tuple(a for a in applied if a["mode"] in set(keep.tolist())), source=source)


def identified_overrides(modes):
    """Table 2.1 ID overrides for undamped modes: list of dicts (mode, report mode, description, Hz, zeta).

    Report modes are paired with computed modes by :func:`cemsim.reference.match_modes` (by name and
    frequency; a report mode with no match by name falls back to the same mode number).
    """
    from cemsim.reference import match_modes, reference_modes

    refs = [r for r in reference_modes(modes.structure.definition) if int(r["index"]) in TABLE_2_1_IDENTIFIED]
    out = []
    for m in match_modes(modes.table(), refs):
        if m.matched_index is None:
            continue
        _, _, f_id, z_id = TABLE_2_1_IDENTIFIED[m.index]
        out.append({"mode": m.matched_index, "report_mode": m.index, "description": m.description,
                    "fem_freq_hz": m.matched_freq_hz, "freq_hz": f_id, "zeta": z_id / 100.0,
                    "matched_by_name": m.by_name})
    return out


def identified_damped_overrides(freq_hz, n_rigid=6, window=0.15, exclude=(), rows=None):
    """Table 2.3 overrides for a damped model: each identified elastic mode (of ``rows``, default all) paired
    one-to-one with the nearest computed elastic mode (modes after the first ``n_rigid``, without the 0-based
    indices in ``exclude``, e.g. the cable violin modes the test could not see) within ``window`` (relative)."""
    freq_hz = np.asarray(freq_hz, float)
    skip = {int(i) for i in exclude}
    elastic = np.array([i for i in range(n_rigid, freq_hz.size) if i not in skip], int)
    rows = sorted(TABLE_2_3_IDENTIFIED) if rows is None else sorted(rows)
    if not rows or not elastic.size:
        return []
    cost = np.abs(np.log(freq_hz[elastic][None, :] / np.array([TABLE_2_3_IDENTIFIED[r][0] for r in rows])[:, None]))
    big = 1e6
    r_idx, c_idx = so.linear_sum_assignment(np.where(cost <= np.log1p(window), cost, big))
    out = []
    for r, c in zip(r_idx, c_idx):
        if cost[r, c] > np.log1p(window):
            continue
        f_id, z_id = TABLE_2_3_IDENTIFIED[rows[r]]
        out.append({"mode": int(elastic[c] + 1), "report_mode": rows[r], "description": f"elastic mode {rows[r]}",
                    "fem_freq_hz": float(freq_hz[elastic[c]]), "freq_hz": f_id, "zeta": z_id / 100.0,
                    "matched_by_name": False})
    return sorted(out, key=lambda o: o["mode"])


def plant_from_modes(modes, identified=False, zeta=DEFAULT_DAMPING, **options):
    """The undamped plant from :class:`cemsim.modal.Modes` (FEM frequencies, ``zeta`` on every mode), with
    Table 2.1's ID frequencies and damping on the listed modes when ``identified``."""
    overrides = identified_overrides(modes) if identified else []
    plant = build_plant(modes.structure, modes.freq_hz, zeta, modes.phi,
                        overrides={o["mode"]: (o["freq_hz"], o["zeta"]) for o in overrides},
                        source=f"{modes.structure.name} undamped" + (" (Table 2.1 ID)" if identified else ""),
                        **options)
    return _annotate(plant, overrides)


def damped_modal_data(structure, layout="phase2_60", properties="measured", base_damping=DEFAULT_DAMPING):
    """(freq_hz, zeta, phi) of the damped structure by banded MSE: zeta = base + added MSE damping.

    ``layout``: a layout name, file or :class:`~cemsim.damping.data.DamperLayout`; ``properties``: "measured",
    "predicted" (band tables) or a property source object (e.g. :class:`~cemsim.damping.mse.DesignProperties`).
    """
    from cemsim.damping.data import DamperLayout, load_bands, load_layout
    from cemsim.damping.mse import BandProperties, banded_mse

    bands = load_bands()
    layout = layout if isinstance(layout, DamperLayout) else load_layout(layout)
    props = BandProperties(bands, properties) if isinstance(properties, str) else properties
    result = banded_mse(structure, layout, bands, props)
    phi = np.column_stack([result.mode_shape(r) for r in result.rows])
    return result.freq_hz, base_damping + result.added_damping_pct / 100.0, phi


def track_modes(structure, phi, reference, return_mac=False):
    """For each column of ``phi`` (modes of a variant of ``structure``) the 0-based index of the reference mode
    (:class:`~cemsim.modal.Modes` of ``structure``) it tracks: a one-to-one MAC assignment (mass-weighted).
    With ``return_mac``, also the MAC of each assigned pair (0 where a column got no reference mode)."""
    from cemsim.modal import mac

    m = mac(phi, reference.phi, structure.M)
    rows, cols = so.linear_sum_assignment(-m)
    out = np.full(phi.shape[1], -1, int)
    out[rows] = cols
    if not return_mac:
        return out
    value = np.zeros(phi.shape[1])
    value[rows] = m[rows, cols]
    return out, value


#: Least MAC with which a damped mode counts as its undamped mode's (and takes its identified values)
MIN_TRACKING_MAC = 0.6


#: Table 2.3 elastic mode -> Table 2.1 mode, inferred from the frequencies (the report pairs them nowhere):
#: 1.74/2.29/2.86/5.30/6.03/7.86/8.65/9.20/10.64 Hz are the damped first torsion ... laser-tower/suspension
#: truss modes, in Table 2.1's order (1.775/2.432/3.042/5.675/6.112/7.776/8.695/9.147/10.23 Hz undamped).
TABLE_2_3_TO_2_1 = {1: 7, 2: 8, 3: 9, 4: 10, 5: 11, 6: 20, 7: 21, 8: 22, 9: 23}


def damped_identified_overrides(structure, freq_hz, phi, undamped_modes=None):
    """Identified values for a damped model.

    Each damped mode is tracked to an undamped mode by MAC. A damped mode that tracks a Table 2.1 mode
    (matched by name) takes the Table 2.3 row of that mode (:data:`TABLE_2_3_TO_2_1`); the remaining rows
    are paired one-to-one by frequency with the remaining elastic modes that are not suspension-cable
    violin modes (which the damped-article FRFs cannot show). The rigid-body modes take Table 2.1's
    identified values (the dampers do not touch the suspension). ``report_mode`` is the Table 2.1 mode
    number (None when the mode has none), ``table_2_3_mode`` the Table 2.3 row.

    The by-name path takes the Table 2.1 match's window (35 %, :func:`cemsim.reference.match_modes`), as the
    undamped plant does: a mode the model places far from the test keeps its shape and takes the measured
    frequency (e.g. the second torsion, 6.44 Hz damped FEM -> 8.65 Hz, like 6.52 -> 8.695 Hz undamped).
    """
    if undamped_modes is None:
        from cemsim.modal import solve_modes

        undamped_modes = solve_modes(structure)
    tracked = track_modes(structure, phi, undamped_modes)
    names = undamped_modes.describe()
    table_2_1 = {o["mode"]: o for o in identified_overrides(undamped_modes) if o["matched_by_name"]}
    report_of = {r: table_2_1.get(int(tracked[r]) + 1, {}).get("report_mode") for r in range(phi.shape[1])}
    row_of_report = {v: k for k, v in TABLE_2_3_TO_2_1.items()}
    out = []

    def entry(r, row, report_mode, description):
        f_id, z_id = TABLE_2_3_IDENTIFIED[row]
        return {"mode": r + 1, "report_mode": report_mode, "table_2_3_mode": row, "description": description,
                "fem_freq_hz": float(freq_hz[r]), "freq_hz": f_id, "zeta": z_id / 100.0, "matched_by_name": False}

    for r in range(phi.shape[1]):
        rep = report_of[r]
        if rep is None:
            continue
        if rep <= 6:
            _, _, f_id, z_id = TABLE_2_1_IDENTIFIED[rep]
            out.append({"mode": r + 1, "report_mode": rep, "table_2_3_mode": None,
                        "description": TABLE_2_1_IDENTIFIED[rep][0] + " (Table 2.1 ID, rigid body)",
                        "fem_freq_hz": float(freq_hz[r]), "freq_hz": f_id, "zeta": z_id / 100.0,
                        "matched_by_name": True})
        elif rep in row_of_report:
            out.append(entry(r, row_of_report[rep], rep, f"{TABLE_2_1_IDENTIFIED[rep][0]} (Table 2.3 row "
                             f"{row_of_report[rep]})"))
    used_modes = {o["mode"] - 1 for o in out}
    used_rows = {o["table_2_3_mode"] for o in out if o["table_2_3_mode"] is not None}
    cable = {r for r in range(phi.shape[1]) if tracked[r] >= 0 and "cable" in names[tracked[r]]}
    rest = [k for k in TABLE_2_3_IDENTIFIED if k not in used_rows]
    for o in identified_damped_overrides(freq_hz, exclude=cable | used_modes, rows=rest):
        r = o["mode"] - 1
        out.append(entry(r, o["report_mode"], report_of[r], f"Table 2.3 row {o['report_mode']} (by frequency)"))
    return sorted(out, key=lambda o: o["mode"])


def inherent_damped_overrides(structure, freq_hz, added, phi, undamped_modes=None, tracked=None):
    """The damped model on the undamped identified plant's basis: the report's "total predicted damping is the
    sum of the structure inherent damping and the added damping from the damping treatment" (§4.3.4).

    Each damped mode is tracked to an undamped mode by MAC (:func:`track_modes`). A damped mode whose undamped
    mode has a Table 2.1 identified value (matched by name) takes zeta = the identified (inherent) damping +
    ``added`` (its MSE added damping, a ratio) and the frequency ``freq_hz`` times the undamped mode's
    identified-to-FEM ratio (the test-to-model correction of :func:`identified_overrides`, assumed to carry over
    to the damped structure as a factor). A mode tracked with a MAC below :data:`MIN_TRACKING_MAC`, and every
    mode Table 2.1 does not list, keeps its MSE values. This is the damped counterpart of
    ``plant_from_modes(modes, identified=True)`` for any layout and damper properties (what-if studies), where
    Table 2.3, identified on the phase2_60 article, does not apply; a layout without dampers gives the undamped
    identified plant. ``tracked``: (indices, MAC) of :func:`track_modes` with ``return_mac``, when known.
    """
    if undamped_modes is None:
        from cemsim.modal import solve_modes

        undamped_modes = solve_modes(structure)
    tracked, mac_value = (track_modes(structure, phi, undamped_modes, return_mac=True) if tracked is None
                          else tracked)
    by_mode = {o["mode"]: o for o in identified_overrides(undamped_modes) if o["matched_by_name"]}
    out = []
    for r, u in enumerate(tracked):
        o = by_mode.get(int(u) + 1)
        if o is None or mac_value[r] < MIN_TRACKING_MAC:
            continue
        out.append({"mode": r + 1, "report_mode": o["report_mode"],
                    "description": f"{o['description']} (Table 2.1 ID inherent + MSE added)",
                    "fem_freq_hz": float(freq_hz[r]), "freq_hz": float(freq_hz[r]) * o["freq_hz"] / o["fem_freq_hz"],
                    "zeta": o["zeta"] + float(added[r]), "matched_by_name": o["matched_by_name"]})
    return out


#: Forms of the damped plant: the report's real modes with MSE modal damping, or the reduced ADF model.
PLANT_FORMS = ("mse", "adf")


def adf_plant(structure, dampers, *, fmax_hz=30.0, basis_hz=None, base_damping=DEFAULT_DAMPING, damping_matrix=None,
              keep_modes=None, source=None, modal_data=None, **options):
    """The reduced ADF plant: the viscoelastic struts of ``dampers`` in modal coordinates (non-proportional damping).

    The modes below ``fmax_hz`` of the structure with its struts at their storage stiffness at ``basis_hz`` are the
    basis; each strut's Prony/ADF element couples them and adds one state per Maxwell arm
    (:func:`cemsim.damping.adf.modal_viscoelastic`, :class:`~cemsim.plant.model.ViscoelasticStruts`). The plant's
    ``omega``/``zeta`` are its poles'.

    Parameters
    ----------
    structure : StructuralModel
        The undamped structure.
    dampers : cemsim.damping.adf.PronyDampers
        The struts (:func:`cemsim.damping.adf.prony_dampers`: layout, property source, temperature).
    fmax_hz : float
        Highest basis mode (Hz).
    basis_hz : float, optional
        Frequency (Hz) of the struts' storage stiffness in the basis (default
        :data:`cemsim.damping.adf.DEFAULT_BASIS_HZ`).
    base_damping : float or array_like
        Inherent modal damping ratio(s) of the basis modes (1), default 0.1 %.
    damping_matrix : ndarray, optional
        A full inherent damping matrix on the modal velocities (1/s), instead of ``base_damping``.
    keep_modes : sequence of int, optional
        1-based basis modes to keep.
    modal_data : cemsim.damping.adf.ModalViscoelastic, optional
        The basis and strut data when the caller has them already (same ``fmax_hz`` and ``basis_hz``).
    **options
        Passed to :func:`build_plant` (outputs, dynamics, delay, sample rate ...).

    Returns
    -------
    ModalPlant
        ``form == "adf"``.
    """
    from cemsim.damping.adf import DEFAULT_BASIS_HZ, modal_viscoelastic
    from cemsim.plant.model import ViscoelasticStruts

    if options.get("overrides"):
        raise CemsimError("adf_plant: the ADF plant takes no frequency/damping overrides")
    options.pop("overrides", None)
    mv = modal_viscoelastic(structure, dampers, fmax_hz=fmax_hz, basis_hz=DEFAULT_BASIS_HZ if basis_hz is None
                            else basis_hz) if modal_data is None else modal_data
    label = source or f"{structure.name} damped {dampers.layout} (ADF: {dampers.source} at {dampers.temperature_F:g} F)"
    plant = build_plant(structure, mv.freq_hz, base_damping, mv.phi, source=label, **options)
    omega_b = 2.0 * np.pi * mv.freq_hz
    if damping_matrix is None:
        zeta_b = np.broadcast_to(np.asarray(base_damping, float), omega_b.shape)
        damping_matrix = np.diag(2.0 * zeta_b * omega_b)
    series = dampers.series_of_member()
    arm_strut = np.concatenate([np.full(s.n_arms, d, int) for d, s in enumerate(series)])
    struts = ViscoelasticStruts(
        basis_omega=omega_b, damping=np.asarray(damping_matrix, float), elongation=mv.elongation,
        basis_stiffness=mv.basis_stiffness, k_inf=np.array([s.k_inf for s in series]), arm_strut=arm_strut,
        arm_stiffness=np.concatenate([s.stiffness for s in series]), arm_tau=np.concatenate([s.tau for s in series]),
        description=dampers.description)
    omega, zeta = struts.natural_frequencies_and_damping()
    plant = plant.replace(omega=omega, zeta=zeta, viscoelastic=struts)
    return plant if keep_modes is None else plant.with_modes(list(keep_modes))


def damped_plant(structure, layout="phase2_60", identified=False, properties="measured", undamped_modes=None,
                 inherent=False, modal_data=None, tracked=None, source=None, form="mse", temperature_F=None,
                 dampers=None, **options):
    """The damped plant (banded MSE modes of ``layout``, zeta = 0.1 % + MSE at the FEM frequencies).

    ``form="adf"`` gives instead the reduced ADF model (:func:`adf_plant`): the struts of ``layout`` as Prony/ADF
    elements of ``properties`` ("measured", "predicted", "design" or a
    :class:`~cemsim.damping.mse.DesignProperties`) at ``temperature_F`` (deg F; the band sources have their own),
    or the given ``dampers`` (:class:`~cemsim.damping.adf.PronyDampers`), in modal coordinates with their arm
    states; the damping then comes from the struts' poles, 0.1 % inherent damping on every mode, or with
    ``inherent`` Table 2.1's identified inherent damping and frequency ratio on the modes that track a Table 2.1
    mode. ``identified`` (Table 2.3's total damping) has no ADF counterpart and is refused with it.

    With ``identified``, Table 2.3 on the elastic modes and Table 2.1 on the rigid-body modes
    (:func:`damped_identified_overrides`: the report's model of the damped phase2_60 article after its test).
    With ``inherent``, Table 2.1's identified damping plus the MSE added damping, at the FEM frequencies
    corrected by Table 2.1's ratios (:func:`inherent_damped_overrides`: the prediction on the undamped
    identified plant's basis). ``undamped_modes`` are the structure's undamped modes, solved when not given.
    ``modal_data`` (freq, zeta, phi of :func:`damped_modal_data`) and ``tracked`` (of :func:`track_modes` with
    ``return_mac``), when the caller has them already; ``source``, the plant's label.
    """
    if form not in PLANT_FORMS:
        raise CemsimError(f"damped_plant: form must be one of {', '.join(PLANT_FORMS)}, not {form!r}")
    if form == "adf":
        return _damped_adf_plant(structure, layout, identified, properties, undamped_modes, inherent, source,
                                 temperature_F, dampers, options)
    if identified and inherent:
        raise CemsimError("damped_plant: choose identified (Table 2.3) or inherent (Table 2.1 + MSE), not both")
    freq, zeta, phi = damped_modal_data(structure, layout, properties) if modal_data is None else modal_data
    if identified:
        overrides, tag = damped_identified_overrides(structure, freq, phi, undamped_modes), " (Table 2.3 ID)"
    elif inherent:
        overrides = inherent_damped_overrides(structure, freq, zeta - DEFAULT_DAMPING, phi, undamped_modes, tracked)
        tag = " (Table 2.1 ID inherent + MSE)"
    else:
        overrides, tag = [], ""
    plant = build_plant(structure, freq, zeta, phi, overrides={o["mode"]: (o["freq_hz"], o["zeta"]) for o in overrides},
                        source=source or f"{structure.name} damped {getattr(layout, 'name', layout)}{tag}", **options)
    return _annotate(plant, overrides)


def _annotate(plant, overrides):
    by_mode = {o["mode"]: o for o in overrides}
    merged = tuple({**a, "report_mode": by_mode[a["mode"]]["report_mode"],
                    "description": by_mode[a["mode"]]["description"],
                    **({"table_2_3_mode": by_mode[a["mode"]]["table_2_3_mode"]}
                       if "table_2_3_mode" in by_mode[a["mode"]] else {})} for a in plant.overrides)
    return plant.replace(overrides=merged)


def _damped_adf_plant(structure, layout, identified, properties, undamped_modes, inherent, source, temperature_F,
                      dampers, options):
    from cemsim.damping.adf import DEFAULT_BASIS_HZ, modal_viscoelastic, prony_dampers

    if identified:
        raise CemsimError("damped_plant: identified=True (Table 2.3's identified total damping) has no ADF form; "
                          "use inherent=True (Table 2.1's inherent damping + the struts) or form='mse'")
    if dampers is None:
        if isinstance(properties, str):
            dampers = prony_dampers(structure, layout, properties, temperature_F)
        else:  # a DesignProperties-like source
            dampers = prony_dampers(structure, layout, "design", temperature_F, design=properties)
    keep = options.pop("keep_modes", None)
    basis = modal_viscoelastic(structure, dampers, fmax_hz=options.pop("fmax_hz", 30.0),
                               basis_hz=options.pop("basis_hz", DEFAULT_BASIS_HZ))
    plant = adf_plant(structure, dampers, source=source, modal_data=basis, **options)
    if inherent:
        if undamped_modes is None:
            from cemsim.modal import solve_modes

            undamped_modes = solve_modes(structure)
        tracked, mac_value = track_modes(structure, basis.phi, undamped_modes, return_mac=True)
        by_mode = {o["mode"]: o for o in identified_overrides(undamped_modes) if o["matched_by_name"]}
        zeta_b = np.full(plant.n_modes, DEFAULT_DAMPING)
        ratio = np.ones(plant.n_modes)
        applied = []
        for r, u in enumerate(tracked):
            o = by_mode.get(int(u) + 1)
            if o is None or mac_value[r] < MIN_TRACKING_MAC:
                continue
            zeta_b[r] = o["zeta"]
            ratio[r] = o["freq_hz"] / o["fem_freq_hz"]
            applied.append((r, o))
        omega_b = plant.viscoelastic.basis_omega
        struts = dataclasses.replace(plant.viscoelastic, damping=np.diag(2.0 * zeta_b * omega_b))
        w0, z0 = struts.natural_frequencies_and_damping()
        struts = struts.scaled(ratio)
        omega, zeta = struts.natural_frequencies_and_damping()
        overrides = tuple({"mode": r + 1, "report_mode": o["report_mode"],
                           "description": f"{o['description']} (Table 2.1 ID inherent + ADF struts)",
                           "freq_hz_from": float(w0[r] / (2 * np.pi)), "freq_hz": float(omega[r] / (2 * np.pi)),
                           "damping_pct_from": float(100 * z0[r]), "damping_pct": float(100 * zeta[r])}
                          for r, o in applied)
        plant = plant.replace(omega=omega, zeta=zeta, viscoelastic=struts, overrides=overrides,
                              source=plant.source + " (Table 2.1 ID inherent)")
    return plant if keep is None else plant.with_modes(list(keep))
