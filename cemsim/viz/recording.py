"""MCAP recordings of time-domain runs, for replay in Foxglove (or any MCAP reader).

A leaf module: nothing in the pipeline imports it; ``mcap`` (a dependency of cemsim) is imported where it is used.

Channels (JSON messages, jsonschema schemas; log time = simulation time from 0, ns):

======================  ==========  =========================================================================
topic                   units       content
======================  ==========  =========================================================================
``/cem/los``            arc-sec     OSS line of sight ``oss1_x`` ... ``oss4_y`` at every sample (350 Hz)
``/cem/accelerometers`` in/s^2      ``accel_1..8`` (the controller's measurements of the digital loop, or the
                                    outputs of a :class:`cemsim.fullsim.SimulationResult`)
``/cem/measurements``   in/s        other controller measurements (pseudo-velocities), when the loop has them
``/cem/thruster_commands`` V        the controller's commands ``thruster_1..8`` (digital loop)
``/cem/disturbance``    V           the random disturbance commands added at the thrusters (digital loop)
``/cem/thruster_forces`` N          applied thruster forces (:class:`~cemsim.fullsim.SimulationResult`)
``/cem/truss``          m           ``foxglove.SceneUpdate``: the deformed truss as LINE_LIST lines (type 2) at
                                    ``scene_rate_hz`` (default 30 Hz), displacements magnified (the factor
                                    is in the entity metadata and the file's ``cemsim`` metadata record)
======================  ==========  =========================================================================

Every numeric channel's message is ``{"time_s": t, name: value, ...}``; its schema lists the names with their
units, and the channel metadata carries ``units``. The truss channel needs the modal displacements of the run
(``random_test(..., keep_history=True)`` keeps them) and the mode shapes they belong to.

Sinks: :class:`McapSink` writes a file (zstd chunks), :class:`MemorySink` keeps the messages in lists (tests,
further processing), :class:`NullSink` drops them; :func:`record` writes a run into any of them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["McapSink", "MemorySink", "NullSink", "RawRecording", "RecordingContents", "TOPICS", "check_mcap_path",
           "read_mcap", "read_records",
           "record", "scene_schema", "write_mcap"]

IN = 0.0254
ARCSEC = math.pi / 180.0 / 3600.0

#: topic -> (schema name, units, description)
TOPICS = {
    "/cem/los": ("cemsim.LineOfSight", "arc-sec", "OSS line-of-sight error"),
    "/cem/accelerometers": ("cemsim.Accelerometers", "in/s^2", "accelerometer outputs along their axes"),
    "/cem/measurements": ("cemsim.Measurements", "in/s", "controller measurements (pseudo-velocities)"),
    "/cem/thruster_commands": ("cemsim.ThrusterCommands", "V", "controller commands to the thrusters"),
    "/cem/disturbance": ("cemsim.Disturbance", "V", "random disturbance commands added at the thrusters"),
    "/cem/thruster_forces": ("cemsim.ThrusterForces", "N", "applied thruster forces along their axes"),
}
SCENE_TOPIC = "/cem/truss"
SCENE_SCHEMA = "foxglove.SceneUpdate"
LINE_LIST = 2  # foxglove.LineType; Foxglove's default (0) is LINE_STRIP


def _mcap():
    try:
        import mcap.writer  # noqa: F401
    except ImportError as exc:
        from cemsim.errors import CemsimError

        raise CemsimError(f"MCAP recordings need mcap, a dependency of cemsim ({exc}): reinstall cemsim with its "
                          "dependencies (python -m pip install .)") from exc
    import mcap

    return mcap


def check_mcap_path(path):
    """Raise :class:`~cemsim.errors.CemsimError` unless ``path`` ends in .mcap and its folder is writable."""
    from cemsim.errors import CemsimError, check_writable

    p = Path(path)
    if p.suffix.lower() != ".mcap":
        raise CemsimError(f"{path}: a recording must end in .mcap")
    check_writable(p)
    return p


# ------------------------------------------------------------------------------------------------------------
# schemas
# ------------------------------------------------------------------------------------------------------------
def numeric_schema(title, names, units, description):
    """JSON schema of a numeric channel's message ``{"time_s": t, name: value ...}``."""
    props = {"time_s": {"type": "number", "description": "simulation time, s"}}
    for n in names:
        props[n] = {"type": "number", "description": f"{n}, {units}"}
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": title,
            "description": f"{description} ({units}); cemsim", "type": "object", "properties": props,
            "required": ["time_s", *names], "additionalProperties": False}


def _vector3():
    return {"type": "object", "properties": {a: {"type": "number"} for a in "xyz"}, "required": list("xyz")}


def _time(title):
    return {"type": "object", "title": title, "properties": {"sec": {"type": "integer", "minimum": 0},
                                                             "nsec": {"type": "integer", "minimum": 0,
                                                                      "maximum": 999_999_999}},
            "required": ["sec", "nsec"]}


def scene_schema():
    """JSON schema of the ``foxglove.SceneUpdate`` messages written here: the fields of Foxglove's published
    schema that cemsim fills (entities with line primitives), written out for cemsim; Foxglove recognizes the
    message by the schema name."""
    colour = {"type": "object", "properties": {c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"},
              "required": list("rgba")}
    pose = {"type": "object", "properties": {
        "position": _vector3(),
        "orientation": {"type": "object", "properties": {a: {"type": "number"} for a in "xyzw"},
                        "required": list("xyzw")}}, "required": ["position", "orientation"]}
    line = {"type": "object", "title": "foxglove.LinePrimitive", "properties": {
        "type": {"enum": [0, 1, 2], "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": pose, "thickness": {"type": "number", "minimum": 0},
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": _vector3(), "description": "m"},
        "color": colour, "colors": {"type": "array", "items": colour},
        "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}},
        "required": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"]}
    entity = {"type": "object", "title": "foxglove.SceneEntity", "properties": {
        "timestamp": _time("time"), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": _time("duration"), "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object", "properties": {"key": {"type": "string"},
                                                                              "value": {"type": "string"}},
                                                 "required": ["key", "value"]}},
        "lines": {"type": "array", "items": line}},
        "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "lines"]}
    for empty in ("arrows", "cubes", "spheres", "cylinders", "triangles", "texts", "models"):
        entity["properties"][empty] = {"type": "array"}
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": SCENE_SCHEMA,
            "description": "An update to the entities displayed in a 3D scene (the deformed CEM truss, m)",
            "type": "object", "properties": {"deletions": {"type": "array"},
                                             "entities": {"type": "array", "items": entity}},
            "required": ["deletions", "entities"]}


# ------------------------------------------------------------------------------------------------------------
# sinks
# ------------------------------------------------------------------------------------------------------------
class NullSink:
    """A sink that drops everything (the interface of :class:`McapSink`)."""

    def register(self, topic, schema_name, schema, units):
        return topic

    def write(self, topic, log_time_ns, message):
        pass

    def metadata(self, name, data):
        pass

    def close(self):
        pass


class MemorySink(NullSink):
    """Keeps the schemas, the messages (dicts) and the metadata in memory."""

    def __init__(self):
        self.schemas, self.units, self.messages, self.meta = {}, {}, {}, {}

    def register(self, topic, schema_name, schema, units):
        self.schemas[topic] = (schema_name, schema)
        self.units[topic] = units
        self.messages[topic] = []
        return topic

    def write(self, topic, log_time_ns, message):
        self.messages[topic].append((int(log_time_ns), message))

    def metadata(self, name, data):
        self.meta[name] = dict(data)


class McapSink(NullSink):
    """Writes an MCAP file: JSON messages, jsonschema schemas, zstd-compressed chunks, with a summary and index.

    The file is written to a temporary file beside ``path`` and renamed onto it by :meth:`close`
    (:mod:`cemsim.io.atomic`); :meth:`abort` removes it: an earlier recording at ``path`` stays intact until the
    new one is complete.

    Parameters
    ----------
    path : str or Path
    chunk_size : int
        Uncompressed chunk size (bytes): a writer killed before :meth:`close` loses the chunk in memory only.
    """

    def __init__(self, path, chunk_size=1024 * 1024):
        mcap = _mcap()
        from mcap.writer import CompressionType, Writer

        from cemsim.io.atomic import atomic_open

        del mcap
        self.path = Path(path)
        self._output = atomic_open(self.path, "wb")
        self._file = self._output.__enter__()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="cemsim")
        self._channels = {}
        self._sequence = {}

    def register(self, topic, schema_name, schema, units):
        schema_id = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                                 data=json.dumps(schema).encode("utf-8"))
        self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                              schema_id=schema_id, metadata={"units": units})
        self._sequence[topic] = 0
        return topic

    def write(self, topic, log_time_ns, message):
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(channel_id=self._channels[topic], log_time=int(log_time_ns),
                                 publish_time=int(log_time_ns), sequence=seq,
                                 data=json.dumps(message, separators=(",", ":")).encode("utf-8"))

    def metadata(self, name, data):
        self._writer.add_metadata(name=name, data={str(k): str(v) for k, v in data.items()})

    def close(self):
        """Finish the file (summary, index, footer) and rename it onto ``path``."""
        if self._file is not None:
            self._file = None
            try:
                self._writer.finish()
            except BaseException as exc:
                self._output.__exit__(type(exc), exc, exc.__traceback__)
                raise
            self._output.__exit__(None, None, None)

    def abort(self):
        """Drop the file being written (an earlier file at ``path`` stays as it was)."""
        if self._file is not None:
            self._file = None
            exc = RuntimeError("recording aborted")
            self._output.__exit__(RuntimeError, exc, None)


# ------------------------------------------------------------------------------------------------------------
# what a run gives
# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Run:
    time: np.ndarray  # s
    channels: dict  # topic -> (names, values (n, k)) in the topic's units
    xi: np.ndarray | None = None  # (n, n_modes) modal displacements, m sqrt(kg)
    mode_numbers: np.ndarray | None = None
    info: dict = field(default_factory=dict)


def _from_history(h, info):
    from cemsim.errors import CemsimError

    missing = [k for k in ("t", "los", "u", "d") if k not in h]
    if missing:
        raise CemsimError(f"the history lacks {missing}: run random_test(..., keep_history=True)")
    t = np.asarray(h["t"], float)
    channels = {"/cem/los": (list(h.get("los_names", ())), np.asarray(h["los"], float))}
    n_u = np.shape(h["u"])[1]
    u_names = [n.removeprefix("u_") for n in h.get("u_names", [f"thruster_{j + 1}" for j in range(n_u)])]
    channels["/cem/thruster_commands"] = (u_names, np.asarray(h["u"], float))
    channels["/cem/disturbance"] = ([f"thruster_{j + 1}" for j in range(np.shape(h["d"])[1])],
                                    np.asarray(h["d"], float))
    if "meas" in h:
        names = list(h["meas_names"])
        meas = np.asarray(h["meas"], float)
        acc = [i for i, n in enumerate(names) if n.startswith("accel_")]
        other = [i for i, n in enumerate(names) if not n.startswith("accel_")]
        if acc:
            channels["/cem/accelerometers"] = ([names[i] for i in acc], meas[:, acc])
        if other:
            channels["/cem/measurements"] = ([names[i] for i in other], meas[:, other])
    xi = np.asarray(h["xi"], float) if "xi" in h else None
    numbers = np.asarray(h["mode_numbers"], int) if "mode_numbers" in h else None
    return _Run(t, channels, xi, numbers, info)


def _as_run(result):
    """The supported run types: a :class:`cemsim.timedomain.RandomResult` with its history, its ``history`` dict,
    or a :class:`cemsim.fullsim.SimulationResult`."""
    from cemsim.errors import CemsimError

    if hasattr(result, "output_names") and hasattr(result, "outputs") and hasattr(result, "time"):
        names = list(result.output_names)
        values = np.asarray(result.outputs, float)
        channels = {}
        acc = [i for i, n in enumerate(names) if n.startswith("accel_")]
        los = [i for i, n in enumerate(names) if n.startswith("oss")]
        if los:
            channels["/cem/los"] = ([names[i] for i in los], values[:, los] / ARCSEC)
        if acc:
            channels["/cem/accelerometers"] = ([names[i] for i in acc], values[:, acc] / IN)
        forces = getattr(result, "forces", None)
        if forces is not None and np.size(forces):
            forces = np.asarray(forces, float)
            channels["/cem/thruster_forces"] = ([f"thruster_{j + 1}" for j in range(forces.shape[1])], forces)
        return _Run(np.asarray(result.time, float), channels, info={"source": f"fullsim ({result.model} model)"})
    if isinstance(result, dict):
        return _from_history(result, {"source": "timedomain history"})
    history = getattr(result, "history", None)
    if isinstance(history, dict):
        info = {"source": "cemsim.timedomain.random_test"}
        for key in ("controller", "duration_s", "settle_s", "gain", "delay", "intensity", "seed"):
            if hasattr(result, key):
                info[key] = getattr(result, key)
        return _from_history(history, info)
    if hasattr(result, "history"):
        raise CemsimError("the random test kept no history: run random_test(..., keep_history=True)")
    raise CemsimError(f"cannot record a {type(result).__name__}: give a RandomResult with its history, a history "
                      "dict or a cemsim.fullsim.SimulationResult")


# ------------------------------------------------------------------------------------------------------------
# the scene
# ------------------------------------------------------------------------------------------------------------
def _scene_parts(structure, cables=False):
    """Per component: (name, node indices (k,), local segment indices (m, 2), RGBA)."""
    from cemsim.viz.scene import COMPONENT_COLOURS

    kinds = [m.kind for m in structure.definition.members]
    parts = []
    components = sorted({m.component for m, k in zip(structure.definition.members, kinds) if cables or k != "cable"})
    for comp in components:
        sel = [i for i, m in enumerate(structure.definition.members) if m.component == comp
               and (cables or m.kind != "cable")]
        seg = structure.layout.member_nodes[sel]
        nodes, local = np.unique(seg.ravel(), return_inverse=True)
        rgb = np.array(COMPONENT_COLOURS.get(comp, (150, 150, 150))) / 255.0
        parts.append((comp, nodes, local.reshape(-1, 2), (*rgb, 1.0)))
    return parts


def _stamp(ns):
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def scene_message(parts, xyz, log_time_ns, magnification, thickness=2.0, decimals=6):
    """One ``foxglove.SceneUpdate`` of the truss with node positions ``xyz`` (n_nodes, 3), m."""
    lines = []
    for _, nodes, local, rgba in parts:
        p = np.round(xyz[nodes], decimals)
        lines.append({"type": LINE_LIST, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                                  "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                      "thickness": thickness, "scale_invariant": True,
                      "points": [{"x": float(a), "y": float(b), "z": float(c)} for a, b, c in p],
                      "color": dict(zip("rgba", map(float, rgba))), "colors": [],
                      "indices": [int(i) for i in local.ravel()]})
    return {"deletions": [], "entities": [{
        "timestamp": _stamp(log_time_ns), "frame_id": "cem", "id": "truss", "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "magnification", "value": f"{magnification:.6g}"},
                     {"key": "components", "value": ",".join(c for c, *_ in parts)}],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": lines, "triangles": [], "texts": [],
        "models": []}]}


def _node_shapes(structure, modes, mode_numbers, mode_shapes):
    from cemsim.errors import CemsimError

    if mode_shapes is None:
        if modes is None:
            raise CemsimError("the truss scene needs the mode shapes of the run: give modes (or mode_shapes)")
        if np.any(mode_numbers < 1) or np.any(mode_numbers > len(modes)):
            raise CemsimError(f"the run's mode numbers exceed the {len(modes)} modes given")
        mode_shapes = np.asarray(modes.phi)[:, mode_numbers - 1]
    mode_shapes = np.asarray(mode_shapes, float)
    if mode_shapes.shape != (structure.ndof, len(mode_numbers)):
        raise CemsimError(f"mode_shapes must have shape ({structure.ndof}, {len(mode_numbers)}), got "
                          f"{mode_shapes.shape}")
    n = structure.layout.n_nodes
    return mode_shapes[:3 * n].reshape(n, 3, -1)


def record(result, sink, structure=None, modes=None, *, mode_shapes=None, scene_rate_hz=30.0, magnification=None,
           metadata=None):
    """Write a run into a sink (see the module docstring for the channels).

    Parameters
    ----------
    result : RandomResult, dict or SimulationResult
        ``cemsim.timedomain.random_test(..., keep_history=True)`` (or its ``history``), or a
        :class:`cemsim.fullsim.SimulationResult` (no truss scene: it keeps no modal coordinates).
    sink : McapSink, MemorySink or NullSink
    structure : StructuralModel, optional
        With the modal displacements of the run, draws the truss channel.
    modes : cemsim.modal.Modes, optional
        The modes the run's plant was built from (undamped plant: ``phi[:, mode_numbers - 1]``).
    mode_shapes : ndarray (ndof, n_modes), optional
        The shapes of the run's modal coordinates when they are not columns of ``modes`` (a damped plant:
        :func:`cemsim.plant.build.damped_modal_data`).
    scene_rate_hz : float
        Rate of the truss channel (the nearest samples of the 350 Hz record); 0 leaves it out.
    magnification : float, optional
        Factor on the displacements drawn; default: the largest node displacement of the record is 5 % of the
        model's extent.
    metadata : dict, optional
        Extra key/values of the ``cemsim`` metadata record.

    Returns
    -------
    dict
        What was written: topics with message counts, magnification.
    """
    from cemsim.errors import CemsimError
    from cemsim.viz.scene import check_excursion

    run = _as_run(result)
    t = run.time
    if t.ndim != 1 or t.size == 0:
        raise CemsimError("the run has no samples")
    ns = np.round(t * 1e9).astype(np.int64)
    for topic, (names, values) in run.channels.items():
        if values.shape != (t.size, len(names)):
            raise CemsimError(f"{topic}: {values.shape} values for {t.size} samples of {len(names)} signals")
    if not (np.isfinite(scene_rate_hz) and scene_rate_hz >= 0):
        raise CemsimError(f"scene_rate_hz must be a finite number >= 0, got {scene_rate_hz!r}")
    scene = None
    if structure is not None and scene_rate_hz > 0:  # checked and prepared before anything is written
        if run.xi is None:
            raise CemsimError("this run has no modal displacements: the truss scene needs random_test(..., "
                              "keep_history=True) (a fullsim result has none)")
        shapes = _node_shapes(structure, modes, run.mode_numbers, mode_shapes)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0 / scene_rate_hz
        if scene_rate_hz > 1.0 / dt * (1 + 1e-9):
            raise CemsimError(f"scene_rate_hz {scene_rate_hz:g} is above the record's own rate {1.0 / dt:g} Hz: the "
                              "truss can be drawn at most once per sample")
        picks = np.unique(np.round(np.arange(0.0, t[-1] - t[0] + 0.5 * dt, 1.0 / scene_rate_hz) / dt).astype(int))
        picks = picks[picks < t.size]
        disp = np.einsum("nam,km->kna", shapes, run.xi[picks])  # (frames, nodes, 3), m
        parts = _scene_parts(structure)
        drawn = np.unique(np.concatenate([p[1] for p in parts]))
        peak = float(np.linalg.norm(disp[:, drawn], axis=2).max())
        extent = float(np.ptp(structure.xyz[drawn], axis=0).max())
        if magnification is None:
            magnification = 0.05 * extent / peak if peak > 0 else 1.0
        elif not (np.isfinite(magnification) and magnification > 0):
            raise CemsimError(f"magnification must be a positive number, got {magnification!r}")
        else:
            check_excursion("magnification", magnification, magnification * peak, extent)
        scene = picks, disp, parts
    written = {}
    for topic, (names, values) in run.channels.items():
        schema_name, units, description = TOPICS[topic]
        sink.register(topic, schema_name, numeric_schema(schema_name, names, units, description), units)
        rows = values.tolist()
        times = t.tolist()
        for k in range(t.size):
            msg = {"time_s": times[k]}
            msg.update(zip(names, rows[k]))
            sink.write(topic, ns[k], msg)
        written[topic] = {"messages": int(t.size), "units": units, "signals": list(names)}
    info = {**run.info, **(metadata or {})}
    if scene is not None:
        picks, disp, parts = scene
        sink.register(SCENE_TOPIC, SCENE_SCHEMA, scene_schema(), "m")
        for k, i in enumerate(picks):
            sink.write(SCENE_TOPIC, ns[i], scene_message(parts, structure.xyz + magnification * disp[k], ns[i],
                                                         magnification))
        written[SCENE_TOPIC] = {"messages": int(picks.size), "units": "m", "rate_hz": float(scene_rate_hz),
                                "magnification": float(magnification)}
        info["scene_magnification"] = magnification
        info["scene_rate_hz"] = scene_rate_hz
    info["units"] = "; ".join(f"{k}: {TOPICS[k][1]}" for k in run.channels) + (
        f"; {SCENE_TOPIC}: m (magnified)" if SCENE_TOPIC in written else "")
    sink.metadata("cemsim", info)
    return written


def write_mcap(path, result, structure=None, modes=None, **options):
    """Record a run into an MCAP file (zstd chunks); ``options`` as :func:`record`. Returns the :func:`record`
    summary with ``path`` and ``bytes``.

    Examples
    --------
    >>> r = random_test(plant, controller, W, duration_s=10.0, keep_history=True)   # doctest: +SKIP
    >>> write_mcap("run.mcap", r, structure, modes)                                  # doctest: +SKIP
    """
    from cemsim.errors import CemsimError

    path = check_mcap_path(path)
    run_check = _as_run(result)  # bad input fails before the file is opened
    del run_check
    try:
        sink = McapSink(path)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    try:
        written = record(result, sink, structure, modes, **options)
    except BaseException:
        sink.abort()  # no half-written recording is left behind, an earlier one at the path stays
        raise
    sink.close()
    return {"path": str(path), "bytes": path.stat().st_size, "topics": written}


# ------------------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordingContents:
    """What :func:`read_mcap` returns.

    Attributes
    ----------
    channels : dict
        topic -> dict signal name -> ndarray; ``"time_s"`` the message times (s), ``"log_time_ns"`` the log times.
    units : dict
        topic -> units (channel metadata).
    schemas : dict
        topic -> (schema name, schema dict).
    scene : dict
        The truss channel: ``log_time_ns`` (n,), ``points`` component -> (n, k, 3) m, ``indices`` component ->
        (m, 2), ``line_types`` component -> type, ``magnification``; empty without the channel.
    metadata : dict
        name -> dict of the metadata records.
    recovery : dict
        How the file was read (:func:`read_records`): ``complete`` (False for a cut or damaged file), ``bytes``,
        ``bytes_lost`` (after the last complete record), ``messages`` recovered, ``last_log_time_ns``, ``error``.
    """

    channels: dict
    units: dict
    schemas: dict
    scene: dict
    metadata: dict
    recovery: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RawRecording:
    """The records of an MCAP file, undecoded (:func:`read_records`): ``messages`` is a list of
    ``(schema, channel, message)`` of the ``mcap`` package in log-time order; ``metadata`` name -> dict."""

    messages: list
    metadata: dict
    recovery: dict


def read_records(path, topics=None):
    """The messages and metadata of an MCAP file, recovering what a cut or damaged file holds.

    The file is read front to back (``mcap``'s stream reader, chunk CRCs checked): a file whose writer was killed
    before it finished (no summary, no footer, a last chunk cut short) gives every message of its complete chunks.
    What could not be read is counted in ``recovery`` and announced by a warning. Independent of the message
    encoding: decoding is the caller's.

    Raises
    ------
    cemsim.errors.CemsimError
        When the file cannot be read at all (missing, not a regular file, not an MCAP file).
    """
    import warnings

    from cemsim.errors import CemsimError, ModelFileError
    from cemsim.io.files import check_regular

    _mcap()
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    try:
        size = check_regular(path, what="recording").st_size
    except ModelFileError as exc:
        raise CemsimError(str(exc)) from None
    wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
    schemas, channels, messages, meta = {}, {}, [], {}
    good_end, complete, error = 0, False, None
    try:
        with open(path, "rb") as f:
            reader = StreamReader(f, validate_crcs=True, record_size_limit=max(size, 1))
            stream = reader._stream  # its byte count marks the end of the last complete record
            try:
                for rec in reader.records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        channel = channels.get(rec.channel_id)
                        if channel is None:
                            raise ValueError(f"message on channel {rec.channel_id}, which has no channel record")
                        if wanted is None or channel.topic in wanted:
                            messages.append((schemas.get(channel.schema_id), channel, rec))
                    elif isinstance(rec, Metadata):
                        meta[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Footer):
                        complete = True
                    good_end = stream.count
            except Exception as exc:  # a cut or damaged file: EndOfFile, struct.error, a bad CRC, zstd errors ...
                if not good_end:
                    raise CemsimError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
                kind = "struct.error" if type(exc).__name__ == "error" else type(exc).__name__
                error = f"{kind}: {' '.join(str(exc).split())}" if str(exc) else kind
    except OSError as exc:
        raise CemsimError(f"cannot read {path}: {exc.strerror or exc}") from None
    messages.sort(key=lambda m: m[2].log_time)  # stable: the file order within one log time
    lost = 0 if complete else max(size - good_end, 0)
    recovery = {"complete": complete, "bytes": size, "bytes_lost": lost, "messages": len(messages),
                "last_log_time_ns": messages[-1][2].log_time if messages else None, "error": error}
    if not complete:
        last = recovery["last_log_time_ns"]
        warnings.warn(f"{path}: the recording is incomplete (cut short or damaged: "
                      f"{error or 'no footer'}); recovered {len(messages)} messages from its complete chunks"
                      + (f", up to log time {last / 1e9:.3f} s" if last is not None else "")
                      + f"; {lost} of {size} bytes ({100 * lost / max(size, 1):.1f} %) could not be read", stacklevel=2)
    return RawRecording(messages, meta, recovery)


def read_mcap(path, topics=None):
    """Read an MCAP file written by :func:`write_mcap` back into arrays (see :class:`RecordingContents`).

    A cut recording (a writer killed before it finished) gives what its complete chunks hold, with a warning and
    ``recovery`` saying how much was lost (:func:`read_records`).
    """
    from cemsim.errors import CemsimError

    raw = read_records(path, topics)
    path = Path(path)
    numeric, units, schemas = {}, {}, {}
    meta = raw.metadata
    scene = {"log_time_ns": [], "points": {}, "indices": {}, "line_types": {}}
    try:
        for schema, channel, message in raw.messages:
            topic = channel.topic
            if topic not in schemas:
                schemas[topic] = (schema.name, json.loads(schema.data)) if schema else (None, None)
                units[topic] = channel.metadata.get("units")
            msg = json.loads(message.data)
            if schema is not None and schema.name == SCENE_SCHEMA:
                scene["log_time_ns"].append(message.log_time)
                entity = msg["entities"][0]
                comps = next(kv["value"] for kv in entity["metadata"] if kv["key"] == "components").split(",")
                scene["magnification"] = float(next(kv["value"] for kv in entity["metadata"]
                                                    if kv["key"] == "magnification"))
                for comp, line in zip(comps, entity["lines"]):
                    scene["points"].setdefault(comp, []).append([[p["x"], p["y"], p["z"]]
                                                                 for p in line["points"]])
                    scene["indices"][comp] = np.asarray(line["indices"], int).reshape(-1, 2)
                    scene["line_types"][comp] = line["type"]
                continue
            ch = numeric.setdefault(topic, {"log_time_ns": []})
            ch["log_time_ns"].append(message.log_time)
            for k, v in msg.items():
                ch.setdefault(k, []).append(v)
    except (ValueError, KeyError, TypeError, StopIteration, AttributeError) as exc:  # a message not of cemsim's
        raise CemsimError(f"{path}: a message on {topic} is not one cemsim wrote ({type(exc).__name__}: "
                          f"{exc})") from None
    channels = {topic: {k: np.asarray(v) for k, v in ch.items()} for topic, ch in numeric.items()}
    if scene["log_time_ns"]:
        scene["log_time_ns"] = np.asarray(scene["log_time_ns"])
        scene["points"] = {k: np.asarray(v, float) for k, v in scene["points"].items()}
    else:
        scene = {}
    return RecordingContents(channels, units, schemas, scene, meta, raw.recovery)
