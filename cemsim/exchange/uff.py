"""Universal File Format (UFF) for test-analysis tools (pyuff): geometry, mode shapes, time histories and FRFs.

Datasets written (read back by ``pyuff.UFF(path).read_sets()``):

* 164 units: SI (m, N, s; temperature K). Every number in the file is SI; each function's axis labels name its
  unit as well (``m/s^2``, ``rad``, ``V``, ``(m/s^2)/V``).
* 2411 nodes: truss nodes numbered 1..n in the model's order, payload centres of mass 10000001.. (the grid numbers
  of ``cemsim export bdf``, so a UFF and a BDF of one model agree node by node); coordinates at the static
  equilibrium (m).
* 82 trace lines: one per component (main truss, towers, suspension trusses, cables), and one per payload from its
  centre of mass to its attachment nodes.
* 55 mode shapes: translations of every node (mass-normalized, m per sqrt(kg); modal mass 1 kg), frequency (Hz) and
  viscous damping ratio.
* 58 function data: time histories (function type 1) and frequency response functions (type 4) at a node and
  direction (an accelerometer's or thruster's station, a gimbal's rotation for a LOS output), with the specific
  data type (12 acceleration, 8 displacement/rotation, 1 general for volts).

:func:`write_test_uff` is the writer for measurement-like records (``cemsim simulate --uff``, and the coming
``cemsim damping-test``): give it :class:`Channel` descriptions of the signals.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["Channel", "PAYLOAD_NODE_BASE", "UFF_SUFFIXES", "check_uff_path", "frf_dataset", "geometry_datasets",
           "mode_shape_datasets", "plant_channel", "time_history_dataset", "write_model_uff", "write_test_uff",
           "write_uff"]

#: Node number of the first payload's centre of mass (as cemsim.structure.nastran's grids).
PAYLOAD_NODE_BASE = 10_000_000
UFF_SUFFIXES = (".uff", ".unv")

#: UFF specific data types (record 8 of dataset 58) by the kind of a signal.
_SPEC_TYPE = {"general": 1, "voltage": 1, "displacement": 8, "rotation": 8, "force": 13, "velocity": 11,
              "acceleration": 12, "time": 17, "frequency": 18}

#: Colours of the trace lines (UFF colour numbers) per component.
_COLOURS = {"main_truss": 8, "laser_tower": 11, "reflector_tower": 13, "suspension_truss": 4, "cable": 2}


@dataclass(frozen=True)
class Channel:
    """One measured or computed signal: name, SI unit, kind and where it is (a node and direction).

    Attributes
    ----------
    name : str
        E.g. ``accel_3``, ``thruster_1``, ``oss1_x``.
    unit : str
        SI unit of the values (``m/s^2``, ``rad``, ``V``, ``N``).
    kind : str
        ``acceleration``, ``velocity``, ``displacement``, ``rotation``, ``force``, ``voltage`` or ``general``.
    node : int
        UFF node number (0: none).
    direction : int
        UFF direction: +-1, 2, 3 (x, y, z translations), +-4, 5, 6 (rotations), 0 (scalar or an oblique axis).
    """

    name: str
    unit: str
    kind: str = "general"
    node: int = 0
    direction: int = 0

    def __post_init__(self):
        if self.kind not in _SPEC_TYPE:
            raise CemsimError(f"channel {self.name}: kind must be one of {', '.join(sorted(_SPEC_TYPE))}, not "
                              f"{self.kind!r}")


def check_uff_path(path):
    """The path's suffix must be .uff or .unv (before a long run); returns it as a Path."""
    from cemsim.errors import check_writable

    path = Path(path)
    if path.suffix.lower() not in UFF_SUFFIXES:
        raise CemsimError(f"{path}: a universal file is written as .uff or .unv, not "
                          f"{path.suffix or 'a path without a suffix'}")
    check_writable(path)
    return path


def _direction(vector):
    """UFF direction code of a unit vector (+-1..3 along an axis), 0 for an oblique one."""
    v = np.asarray(vector, float)
    k = int(np.argmax(np.abs(v)))
    if abs(abs(v[k]) - 1.0) > 1e-9:
        return 0
    return int(np.sign(v[k])) * (k + 1)


def _node_numbers(structure):
    definition = structure.definition
    nodes = {name: i + 1 for i, name in enumerate(definition.node_names)}
    payloads = {p.name: PAYLOAD_NODE_BASE + k + 1 for k, p in enumerate(definition.payloads)}
    return nodes, payloads


def plant_channel(structure, name):
    """The :class:`Channel` of a plant signal of ``structure``: ``accel_j``/``vel_j`` (SI), ``thruster_j`` (V),
    ``ossK_x``/``ossK_y`` (rad, a rotation of the gimbal payload), ``d_j`` (disturbance, V), ``u_thruster_j``
    (the loop's command, V)."""
    from cemsim.plant.model import OSS_GIMBALS

    definition = structure.definition
    nodes, payloads = _node_numbers(structure)

    def station(stations, index):
        for st in stations:
            if st.index == index:
                return nodes[definition.aliases.get(st.node, st.node)], _direction(st.direction)
        raise CemsimError(f"{structure.name}: no station {index} for signal {name!r}")

    prefix, _, number = name.removeprefix("u_").partition("_")  # u_thruster_j: the loop's command j
    if prefix in ("accel", "vel") and number.isdigit():
        node, direction = station(definition.accelerometers, int(number))
        return Channel(name, "m/s^2" if prefix == "accel" else "m/s",
                       "acceleration" if prefix == "accel" else "velocity", node, direction)
    if prefix in ("thruster", "u", "d") and number.isdigit():
        node, direction = station(definition.thrusters, int(number))
        return Channel(name, "V", "voltage", node, direction)
    for oss, gimbal in OSS_GIMBALS:
        if name in (f"{oss}_x", f"{oss}_y") and gimbal in payloads:
            return Channel(name, "rad", "rotation", payloads[gimbal], 4 if name.endswith("x") else 5)
    return Channel(name, "1", "general")


def geometry_datasets(structure):
    """Datasets 164 (SI units), 2411 (nodes, m) and 82 (trace lines) of a structural model."""
    import pyuff

    definition = structure.definition
    nodes, payloads = _node_numbers(structure)
    numbers = list(nodes.values()) + list(payloads.values())
    xyz = np.vstack([structure.xyz, structure.payload_cg.reshape(-1, 3)])
    out = [pyuff.prepare_164(units_code=1, units_description="SI: m, N, s (cemsim)", temp_mode=2, length=1.0,
                             force=1.0, temp=1.0, temp_offset=273.15),
           pyuff.prepare_2411(node_nums=np.array(numbers, int), def_cs=np.zeros(len(numbers), int),
                              disp_cs=np.zeros(len(numbers), int), color=np.ones(len(numbers), int),
                              x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2])]
    by_component = {}
    for m in definition.members:
        a, b = (nodes[definition.aliases.get(n, n)] for n in m.nodes)
        by_component.setdefault(m.component, []).extend([a, b, 0])
    trace = 0
    for component, line in by_component.items():
        trace += 1
        out.append(pyuff.prepare_82(trace_num=trace, n_nodes=len(line), color=_COLOURS.get(component, 7),
                                    id=component[:80], nodes=np.array(line[:-1], int)))
    for p in definition.payloads:
        line = []
        for n in p.attach:
            line += [payloads[p.name], nodes[definition.aliases.get(n, n)], 0]
        trace += 1
        out.append(pyuff.prepare_82(trace_num=trace, n_nodes=len(line) - 1, color=5, id=f"payload {p.name}"[:80],
                                    nodes=np.array(line[:-1], int)))
    return out


def mode_shape_datasets(structure, modes, mode_numbers=None, zeta=None):
    """Datasets 55 of the modes (1-based numbers, default all): translations at every node and payload centre of
    mass (mass-normalized, m per sqrt(kg)), frequency (Hz), viscous damping ratio ``zeta`` (default 0)."""
    import pyuff

    nodes, payloads = _node_numbers(structure)
    numbers = np.array(list(nodes.values()) + list(payloads.values()), int)
    n_nodes = len(nodes)
    dofs = [structure.node_dofs(i) for i in range(n_nodes)]
    dofs += [structure.payload_dofs(p.name)[:3] for p in structure.definition.payloads]
    dofs = np.array(dofs, int)
    mode_numbers = list(range(1, len(modes.freq_hz) + 1)) if mode_numbers is None else list(mode_numbers)
    names = modes.describe() if hasattr(modes, "describe") else [""] * len(modes.freq_hz)
    out = []
    for n in mode_numbers:
        if not 1 <= n <= len(modes.freq_hz):
            raise CemsimError(f"mode {n} does not exist: the modes are 1..{len(modes.freq_hz)}")
        shape = np.asarray(modes.phi[:, n - 1], float)[dofs]
        z = 0.0 if zeta is None else float(np.broadcast_to(zeta, (len(modes.freq_hz),))[n - 1])
        out.append(pyuff.prepare_55(
            id1=f"cemsim {structure.name} mode {n}"[:80], id2=str(names[n - 1])[:80],
            id3="mass-normalized shape, m per sqrt(kg); modal mass 1 kg", id4="NONE", id5="NONE",
            model_type=1, analysis_type=2, data_ch=2, spec_data_type=8, data_type=2, n_data_per_node=3,
            r1=shape[:, 0], r2=shape[:, 1], r3=shape[:, 2], load_case=1, mode_n=int(n),
            freq=float(modes.freq_hz[n - 1]), modal_m=1.0, modal_damp_vis=z, modal_damp_his=0.0,
            node_nums=numbers))
    return out


def time_history_dataset(t, values, channel, description=""):
    """Dataset 58 of a time history (function type 1) sampled evenly at ``t`` (s), values in the channel's unit."""
    import pyuff

    t = np.asarray(t, float)
    values = np.asarray(values, float)
    if t.ndim != 1 or t.size < 2 or values.shape != t.shape:
        raise CemsimError(f"{channel.name}: a time history needs one value per sample time ({values.shape} values, "
                          f"{t.shape} times)")
    dt = float(t[1] - t[0])
    return pyuff.prepare_58(
        id1=f"{channel.name}"[:80], id2=description[:80] or "NONE", id3="cemsim", id4="NONE", id5="NONE",
        func_type=1, ver_num=0, load_case_id=0, rsp_ent_name=channel.name[:10], rsp_node=int(channel.node),
        rsp_dir=int(channel.direction), ref_ent_name="NONE", ref_node=0, ref_dir=0, abscissa_spacing=1,
        abscissa_min=float(t[0]), abscissa_inc=dt, z_axis_value=0.0, abscissa_spec_data_type=17,
        abscissa_len_unit_exp=0, abscissa_force_unit_exp=0, abscissa_temp_unit_exp=0, abscissa_axis_units_lab="s",
        ordinate_spec_data_type=_SPEC_TYPE[channel.kind], ordinate_len_unit_exp=0, ordinate_force_unit_exp=0,
        ordinate_temp_unit_exp=0, ordinate_axis_units_lab=channel.unit[:20], orddenom_spec_data_type=0,
        orddenom_len_unit_exp=0, orddenom_force_unit_exp=0, orddenom_temp_unit_exp=0, orddenom_axis_units_lab="NONE",
        z_axis_spec_data_type=0, z_axis_len_unit_exp=0, z_axis_force_unit_exp=0, z_axis_temp_unit_exp=0,
        z_axis_axis_units_lab="NONE", data=values, x=t)


def frf_dataset(f_hz, values, response, reference, description=""):
    """Dataset 58 of a frequency response function (function type 4): ``values`` complex, in response unit per
    reference unit, at evenly spaced ``f_hz``."""
    import pyuff

    f = np.asarray(f_hz, float)
    values = np.asarray(values, complex)
    if f.ndim != 1 or f.size < 2 or values.shape != f.shape:
        raise CemsimError(f"{response.name}/{reference.name}: an FRF needs one value per frequency")
    return pyuff.prepare_58(
        id1=f"{response.name}/{reference.name}"[:80], id2=description[:80] or "NONE", id3="cemsim", id4="NONE",
        id5="NONE", func_type=4, ver_num=0, load_case_id=0, rsp_ent_name=response.name[:10],
        rsp_node=int(response.node), rsp_dir=int(response.direction), ref_ent_name=reference.name[:10],
        ref_node=int(reference.node), ref_dir=int(reference.direction), abscissa_spacing=1,
        abscissa_min=float(f[0]), abscissa_inc=float(f[1] - f[0]), z_axis_value=0.0, abscissa_spec_data_type=18,
        abscissa_len_unit_exp=0, abscissa_force_unit_exp=0, abscissa_temp_unit_exp=0, abscissa_axis_units_lab="Hz",
        ordinate_spec_data_type=_SPEC_TYPE[response.kind], ordinate_len_unit_exp=0, ordinate_force_unit_exp=0,
        ordinate_temp_unit_exp=0, ordinate_axis_units_lab=f"({response.unit})/{reference.unit}"[:20],
        orddenom_spec_data_type=_SPEC_TYPE[reference.kind], orddenom_len_unit_exp=0, orddenom_force_unit_exp=0,
        orddenom_temp_unit_exp=0, orddenom_axis_units_lab=reference.unit[:20], z_axis_spec_data_type=0,
        z_axis_len_unit_exp=0, z_axis_force_unit_exp=0, z_axis_temp_unit_exp=0, z_axis_axis_units_lab="NONE",
        data=values, x=f)


def write_uff(path, datasets):
    """Write datasets (pyuff dicts) to a universal file; returns the path."""
    import pyuff

    from cemsim.io.atomic import atomic_path

    path = Path(path)
    try:  # a fresh temporary file (pyuff appends to an existing one) renamed over the path when complete
        with atomic_path(path) as tmp:
            pyuff.UFF(str(tmp)).write_sets(list(datasets), mode="overwrite")
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    return path


def write_model_uff(structure, modes, path, mode_numbers=None, zeta=None):
    """Geometry (164, 2411, 82) and mode shapes (55) of a model in one universal file (``cemsim export uff``)."""
    return write_uff(path, geometry_datasets(structure) + mode_shape_datasets(structure, modes, mode_numbers, zeta))


def write_test_uff(path, structure, *, t=None, records=None, channels=(), f_hz=None, frf=None, outputs=(),
                   inputs=(), description="", geometry=True):
    """Test records as a universal file: time histories and FRFs (58), with the geometry (164, 2411, 82).

    The writer for virtual (or real) test data: ``cemsim simulate --uff`` and ``cemsim damping-test``.

    Parameters
    ----------
    path : str or Path
    structure : StructuralModel
        Gives the node numbers and coordinates.
    t : array_like, shape (n,), optional
        Sample times (s, evenly spaced).
    records : array_like, shape (n, len(channels)), optional
        Time histories, column per channel, in each channel's SI unit.
    channels : sequence of Channel
    f_hz : array_like, shape (n_f,), optional
        Frequencies (Hz, evenly spaced) of ``frf``.
    frf : array_like, shape (n_f, len(outputs), len(inputs)), optional
        Frequency response functions (complex, output unit per input unit).
    outputs, inputs : sequence of Channel
    description : str
        Second ID line of every function.
    geometry : bool
        Also write the geometry datasets.
    """
    sets = geometry_datasets(structure) if geometry else []
    if records is not None:
        records = np.asarray(records, float)
        if records.ndim != 2 or records.shape[1] != len(channels):
            raise CemsimError(f"{len(channels)} channels but records of shape {records.shape}")
        sets += [time_history_dataset(t, records[:, k], ch, description) for k, ch in enumerate(channels)]
    if frf is not None:
        frf = np.asarray(frf, complex)
        if frf.shape[1:] != (len(outputs), len(inputs)):
            raise CemsimError(f"FRFs of shape {frf.shape} for {len(outputs)} outputs and {len(inputs)} inputs")
        sets += [frf_dataset(f_hz, frf[:, i, j], out, inp, description)
                 for i, out in enumerate(outputs) for j, inp in enumerate(inputs)]
    return write_uff(path, sets)
