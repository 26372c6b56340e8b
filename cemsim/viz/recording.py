"""MCAP recordings of time-domain runs, for replay in Foxglove (or any MCAP reader).

A leaf module: nothing in the pipeline imports it; ``mcap``, ``mcap-protobuf-support`` and
``foxglove-schemas-protobuf`` (dependencies of cemsim) are imported where they are used.

Channels (log time = the recording's wall-clock start + simulation time, ns; every message also carries the
simulation time):

==========================  ==========  =====================================================================
topic                       units       content
==========================  ==========  =====================================================================
``/cem/los``                arc-sec     OSS line of sight ``oss1_x`` ... ``oss4_y`` at every sample (350 Hz)
``/cem/accelerometers``     in/s^2      ``accel_1..8`` (the controller's measurements of the digital loop, or the
                                        outputs of a :class:`cemsim.fullsim.SimulationResult`)
``/cem/measurements``       in/s        other controller measurements (pseudo-velocities), when the loop has them
``/cem/thruster_commands``  V           the controller's commands ``thruster_1..8`` (digital loop)
``/cem/disturbance``        V           the random disturbance commands added at the thrusters (digital loop)
``/cem/thruster_forces``    N           applied thruster forces (:class:`~cemsim.fullsim.SimulationResult`)
``/cem/truss``              m           ``foxglove.SceneUpdate``: the deformed truss as LINE_LIST lines (type 2,
                                        one per component) at ``scene_rate_hz`` (default 30 Hz), displacements
                                        magnified (the factor is in the entity metadata and the file's ``cemsim``
                                        metadata record)
==========================  ==========  =====================================================================

Two encodings (:data:`ENCODINGS`):

- ``"protobuf"`` (default): the truss is Foxglove's official ``foxglove.SceneUpdate`` (the
  ``foxglove-schemas-protobuf`` classes, their FileDescriptorSet as the schema); each numeric channel is a
  protobuf message ``cemsim.LineOfSight``, ``cemsim.Accelerometers`` ... with a ``double`` field ``time_s``
  (simulation time, s) and one ``double`` field per signal, its units in the descriptor's comments
  (``source_code_info``, as ``protoc --include_source_info`` keeps them);
- ``"json"``: the same content as JSON messages with JSON schemas; the truss schema is derived field for field from
  the official protobuf descriptor (Foxglove's JSON mapping: times as ``{sec, nsec}``, enums as integers).

Every channel's metadata carries ``units``; the ``cemsim`` metadata record (written before the messages, so a cut
file keeps it) holds the recording's start (``start_time_ns``, ``start_time_utc``), the encoding, the units and the
run's parameters. Messages are written in log-time order (the channels interleaved sample by sample), as Foxglove's
streaming playback needs. The truss channel needs the modal displacements of the run
(``random_test(..., keep_history=True)`` keeps them) and the mode shapes they belong to.

Sinks: :class:`McapSink` writes a file (zstd chunks), :class:`MemorySink` keeps the messages in lists (tests,
further processing), :class:`NullSink` drops them; :func:`record` writes a run into any of them.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["ENCODINGS", "ChannelSpec", "McapSink", "MemorySink", "NullSink", "RawRecording", "RecordingContents",
           "TOPICS", "check_mcap_path", "numeric_schema", "read_mcap", "read_records", "record", "scene_schema",
           "write_mcap"]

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
SCENE_UNITS = "m"
SCENE_DESCRIPTION = "the deformed CEM truss (magnified), one LINE_LIST line per component"
LINE_LIST = 2  # foxglove.LinePrimitive.Type; Foxglove's default (0) is LINE_STRIP
FRAME_ID = "cem"
#: Message encodings of :class:`McapSink` (the first is the default)
ENCODINGS = ("protobuf", "json")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _mcap():
    try:
        import mcap.writer  # noqa: F401
    except ImportError as exc:
        from cemsim.errors import CemsimError

        raise CemsimError(f"MCAP recordings need mcap, a dependency of cemsim ({exc}): reinstall cemsim with its "
                          "dependencies (python -m pip install .)") from exc
    import mcap

    return mcap


def _foxglove():
    """The official Foxglove protobuf classes used here (``foxglove-schemas-protobuf``)."""
    try:
        from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
        from foxglove_schemas_protobuf.Point3_pb2 import Point3
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    except ImportError as exc:
        from cemsim.errors import CemsimError

        raise CemsimError(f"protobuf recordings need foxglove-schemas-protobuf and mcap-protobuf-support, "
                          f"dependencies of cemsim ({exc}): reinstall cemsim with its dependencies (python -m pip "
                          "install .), or record with --encoding json") from exc
    return SceneUpdate, LinePrimitive, Point3


def check_mcap_path(path):
    """Raise :class:`~cemsim.errors.CemsimError` unless ``path`` ends in .mcap and its folder is writable."""
    from cemsim.errors import CemsimError, check_writable

    p = Path(path)
    if p.suffix.lower() != ".mcap":
        raise CemsimError(f"{path}: a recording must end in .mcap")
    check_writable(p)
    return p


def check_encoding(encoding):
    """Raise :class:`~cemsim.errors.CemsimError` unless ``encoding`` is one of :data:`ENCODINGS`."""
    from cemsim.errors import CemsimError

    if encoding not in ENCODINGS:
        raise CemsimError(f"encoding must be one of {', '.join(ENCODINGS)}, not {encoding!r}")
    return encoding


@dataclass(frozen=True)
class ChannelSpec:
    """One channel of a recording: ``names`` are the signals of a numeric channel (None for the truss scene)."""

    topic: str
    schema_name: str
    units: str
    description: str
    names: tuple | None = None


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


def _json_schema_of(descriptor):
    """JSON schema of a protobuf message type in Foxglove's JSON mapping: times ``{sec, nsec}``, enums as integers,
    bytes as base64 strings; every field required (cemsim writes them all), no others allowed."""
    from google.protobuf.descriptor import FieldDescriptor as F

    if descriptor.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
        stamp = descriptor.full_name.endswith("Timestamp")
        return {"type": "object", "title": "time" if stamp else "duration",
                "properties": {"sec": {"type": "integer", **({"minimum": 0} if stamp else {})},
                               "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
                "required": ["sec", "nsec"], "additionalProperties": False}
    scalar = {F.TYPE_DOUBLE: {"type": "number"}, F.TYPE_FLOAT: {"type": "number"}, F.TYPE_BOOL: {"type": "boolean"},
              F.TYPE_STRING: {"type": "string"}, F.TYPE_BYTES: {"type": "string", "contentEncoding": "base64"}}
    unsigned = (F.TYPE_UINT32, F.TYPE_UINT64, F.TYPE_FIXED32, F.TYPE_FIXED64)
    props = {}
    for f in descriptor.fields:
        if f.type == F.TYPE_MESSAGE:
            item = _json_schema_of(f.message_type)
        elif f.type == F.TYPE_ENUM:
            values = f.enum_type.values
            item = {"type": "integer", "enum": [v.number for v in values],
                    "description": f"{f.enum_type.full_name}: " + ", ".join(f"{v.number} {v.name}" for v in values)}
        elif f.type in scalar:
            item = dict(scalar[f.type])
        else:
            item = {"type": "integer", **({"minimum": 0} if f.type in unsigned else {})}
        props[f.name] = {"type": "array", "items": item} if f.is_repeated else item
    return {"type": "object", "title": descriptor.full_name, "properties": props, "required": list(props),
            "additionalProperties": False}


def scene_schema():
    """JSON schema of the ``foxglove.SceneUpdate`` messages of a JSON recording: derived field for field from
    Foxglove's official protobuf descriptor (``foxglove-schemas-protobuf``), in Foxglove's JSON mapping."""
    SceneUpdate, _, _ = _foxglove()
    schema = _json_schema_of(SceneUpdate.DESCRIPTOR)
    return {"$schema": "http://json-schema.org/draft-07/schema#", **schema,
            "description": f"An update to the entities displayed in a 3D scene: {SCENE_DESCRIPTION}, m; derived "
                           "from Foxglove's protobuf schema foxglove.SceneUpdate"}


def _numeric_file_descriptor(spec):
    """The protobuf file of a numeric channel: ``message <Name> { double time_s = 1; double <signal> = 2; ... }``
    in package ``cemsim``, with the units in its comments (``source_code_info``)."""
    from google.protobuf import descriptor_pb2

    package, _, name = spec.schema_name.rpartition(".")
    fdp = descriptor_pb2.FileDescriptorProto(name=f"{package}/{name}.proto", package=package, syntax="proto3")
    message = fdp.message_type.add(name=name)
    info = fdp.source_code_info
    info.location.add(path=[4, 0], span=[0, 0, 0], leading_comments=f" {spec.description} ({spec.units}); cemsim\n")
    for i, signal in enumerate(("time_s", *spec.names)):
        message.field.add(name=signal, number=i + 1, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                          label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL, json_name=signal)
        units = "s, simulation time" if i == 0 else spec.units
        info.location.add(path=[4, 0, 2, i], span=[i + 1, 0, 0], trailing_comments=f" {units}\n")
    return fdp


# ------------------------------------------------------------------------------------------------------------
# encodings: how a sink turns values into messages and bytes
# ------------------------------------------------------------------------------------------------------------
def _stamp(ns):
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _check_names(spec, protobuf):
    from cemsim.errors import CemsimError

    names = list(spec.names)
    dupes = sorted({n for n in names if names.count(n) > 1} | ({"time_s"} & set(names)))
    if dupes:
        raise CemsimError(f"{spec.topic}: signal names {dupes} repeat (or are the message's time_s)")
    if protobuf:
        bad = [n for n in names if not _IDENTIFIER.match(n)]
        if bad:
            raise CemsimError(f"{spec.topic}: signal names {bad} are not protobuf field names (letters, digits, "
                              "'_', not starting with a digit): record with encoding 'json'")


class _JsonEncoding:
    """JSON messages with JSON schemas."""

    name = "json"
    schema_encoding = "jsonschema"
    message_encoding = "json"

    def check(self, spec):
        if spec.names is not None:
            _check_names(spec, protobuf=False)

    def schema(self, spec):
        if spec.names is None:
            return scene_schema()
        return numeric_schema(spec.schema_name, spec.names, spec.units, spec.description)

    @staticmethod
    def schema_data(schema):
        return json.dumps(schema).encode("utf-8")

    @staticmethod
    def numeric(spec):
        names = spec.names

        def message(time_s, row):
            msg = {"time_s": time_s}
            msg.update(zip(names, row))
            return msg

        return message

    @staticmethod
    def scene(parts, xyz, stamp_ns, magnification):
        return scene_message(parts, xyz, stamp_ns, magnification)

    @staticmethod
    def serialize(message):
        return json.dumps(message, separators=(",", ":")).encode("utf-8")


class _ProtobufEncoding:
    """Protobuf messages: Foxglove's official ``foxglove.SceneUpdate`` and one ``cemsim.*`` type per numeric
    channel, each schema a FileDescriptorSet (what ``mcap-protobuf-support`` writes and reads)."""

    name = "protobuf"
    schema_encoding = "protobuf"
    message_encoding = "protobuf"

    def __init__(self):
        self._classes = {}
        self._templates = {}

    def check(self, spec):
        _foxglove()
        if spec.names is not None:
            _check_names(spec, protobuf=True)
            self._message_class(spec)

    def _message_class(self, spec):
        from google.protobuf import descriptor_pool
        from google.protobuf.message_factory import GetMessageClass

        from cemsim.errors import CemsimError

        if spec.topic not in self._classes:
            fdp = _numeric_file_descriptor(spec)
            pool = descriptor_pool.DescriptorPool()  # one pool per channel: files may reuse a message name
            try:
                pool.Add(fdp)
                cls = GetMessageClass(pool.FindMessageTypeByName(spec.schema_name))
            except Exception as exc:  # e.g. two signal names with the same JSON name (a_1 and a1)
                raise CemsimError(f"{spec.topic}: its signals {list(spec.names)} make no protobuf message "
                                  f"({exc}): record with encoding 'json'") from None
            self._classes[spec.topic] = (cls, fdp)
        return self._classes[spec.topic][0]

    def schema(self, spec):
        from google.protobuf.descriptor_pb2 import FileDescriptorSet

        if spec.names is None:
            from mcap_protobuf.schema import build_file_descriptor_set

            SceneUpdate, _, _ = _foxglove()
            return build_file_descriptor_set(SceneUpdate)
        self._message_class(spec)
        fds = FileDescriptorSet()
        fds.file.append(self._classes[spec.topic][1])
        return fds

    @staticmethod
    def schema_data(schema):
        return schema.SerializeToString()

    def numeric(self, spec):
        cls = self._message_class(spec)
        names = ("time_s", *spec.names)

        def message(time_s, row):
            return cls(**dict(zip(names, (time_s, *row))))

        return message

    def scene(self, parts, xyz, stamp_ns, magnification, thickness=2.0):
        SceneUpdate, LinePrimitive, Point3 = _foxglove()
        msg = SceneUpdate()
        entity = msg.entities.add(frame_id=FRAME_ID, id="truss", frame_locked=False)
        entity.timestamp.FromNanoseconds(int(stamp_ns))
        entity.lifetime.FromNanoseconds(0)  # present and zero: until replaced
        entity.metadata.add(key="magnification", value=f"{magnification:.6g}")
        entity.metadata.add(key="components", value=",".join(c for c, *_ in parts))
        for comp, nodes, local, rgba in parts:
            line = entity.lines.add()
            template = self._templates.get(comp)
            if template is None:  # what every frame shares: type, pose, colour, segments
                template = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=thickness, scale_invariant=True)
                template.pose.position.SetInParent()
                template.pose.orientation.w = 1.0
                template.color.r, template.color.g, template.color.b, template.color.a = map(float, rgba)
                template.indices.extend(int(i) for i in local.ravel())
                self._templates[comp] = template
            line.CopyFrom(template)
            line.points.extend([Point3(x=a, y=b, z=c) for a, b, c in xyz[nodes].tolist()])
        return msg

    @staticmethod
    def serialize(message):
        return message.SerializeToString()


def _encoder(encoding):
    return _ProtobufEncoding() if check_encoding(encoding) == "protobuf" else _JsonEncoding()


# ------------------------------------------------------------------------------------------------------------
# sinks
# ------------------------------------------------------------------------------------------------------------
class NullSink:
    """A sink that drops everything (the interface of :class:`McapSink`)."""

    def __init__(self, encoding="json"):
        self.encoder = _encoder(encoding)

    @property
    def encoding(self):
        return self.encoder.name

    def register(self, spec):
        return spec.topic

    def write(self, topic, log_time_ns, message):
        pass

    def metadata(self, name, data):
        pass

    def close(self):
        pass


class MemorySink(NullSink):
    """Keeps the schemas, the messages and the metadata in memory: ``schemas`` topic -> (schema name, schema:
    a JSON schema dict, or a protobuf ``FileDescriptorSet``), ``messages`` topic -> [(log time ns, message)]
    (dicts for JSON, protobuf objects for protobuf), ``units`` topic -> units, ``meta`` name -> dict."""

    def __init__(self, encoding="json"):
        super().__init__(encoding)
        self.schemas, self.units, self.messages, self.meta = {}, {}, {}, {}
        self.order = []  # (topic, log time ns) in the order written

    def register(self, spec):
        self.schemas[spec.topic] = (spec.schema_name, self.encoder.schema(spec))
        self.units[spec.topic] = spec.units
        self.messages[spec.topic] = []
        return spec.topic

    def write(self, topic, log_time_ns, message):
        self.messages[topic].append((int(log_time_ns), message))
        self.order.append((topic, int(log_time_ns)))

    def metadata(self, name, data):
        self.meta[name] = dict(data)


class McapSink(NullSink):
    """Writes an MCAP file: protobuf (default) or JSON messages, zstd-compressed chunks, with a summary and index.

    The file is written to a temporary file beside ``path`` and renamed onto it by :meth:`close`
    (:mod:`cemsim.io.atomic`); :meth:`abort` removes it: an earlier recording at ``path`` stays intact until the
    new one is complete.

    Parameters
    ----------
    path : str or Path
    chunk_size : int
        Uncompressed chunk size (bytes): a writer killed before :meth:`close` loses the chunk in memory only.
    encoding : {"protobuf", "json"}
        Message encoding (:data:`ENCODINGS`).
    """

    def __init__(self, path, chunk_size=1024 * 1024, encoding="protobuf"):
        super().__init__(encoding)
        _mcap()
        from mcap.writer import CompressionType, Writer

        from cemsim import __version__
        from cemsim.io.atomic import atomic_open

        self.path = Path(path)
        self._output = atomic_open(self.path, "wb")
        self._file = self._output.__enter__()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"cemsim {__version__}")
        self._channels = {}
        self._sequence = {}

    def register(self, spec):
        enc = self.encoder
        schema_id = self._writer.register_schema(name=spec.schema_name, encoding=enc.schema_encoding,
                                                 data=enc.schema_data(enc.schema(spec)))
        self._channels[spec.topic] = self._writer.register_channel(topic=spec.topic,
                                                                   message_encoding=enc.message_encoding,
                                                                   schema_id=schema_id,
                                                                   metadata={"units": spec.units})
        self._sequence[spec.topic] = 0
        return spec.topic

    def write(self, topic, log_time_ns, message):
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(channel_id=self._channels[topic], log_time=int(log_time_ns),
                                 publish_time=int(log_time_ns), sequence=seq, data=self.encoder.serialize(message))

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


def scene_message(parts, xyz, log_time_ns, magnification, thickness=2.0, decimals=6):
    """One ``foxglove.SceneUpdate`` of the truss with node positions ``xyz`` (n_nodes, 3), m, as a JSON dict
    (Foxglove's JSON mapping; positions rounded to ``decimals`` digits of a metre)."""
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
        "timestamp": _stamp(log_time_ns), "frame_id": FRAME_ID, "id": "truss", "lifetime": {"sec": 0, "nsec": 0},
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
           metadata=None, start_time_ns=None):
    """Write a run into a sink (see the module docstring for the channels), in log-time order.

    Parameters
    ----------
    result : RandomResult, dict or SimulationResult
        ``cemsim.timedomain.random_test(..., keep_history=True)`` (or its ``history``), or a
        :class:`cemsim.fullsim.SimulationResult` (no truss scene: it keeps no modal coordinates).
    sink : McapSink, MemorySink or NullSink
        Its encoding (protobuf or JSON) decides the messages.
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
    start_time_ns : int, optional
        Wall-clock time of the recording's start (ns since the Unix epoch): the log time of simulation time 0.
        Default: now (``time.time_ns()``).

    Returns
    -------
    dict
        What was written: topic -> message count, units, signals (the truss: rate and magnification).
    """
    from cemsim.errors import CemsimError
    from cemsim.viz.scene import check_excursion

    run = _as_run(result)
    t = run.time
    if t.ndim != 1 or t.size == 0:
        raise CemsimError("the run has no samples")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0) or t[0] < 0:
        raise CemsimError("the run's times must be finite, >= 0 and never decrease")
    if start_time_ns is None:
        start_time_ns = time.time_ns()
    elif not (isinstance(start_time_ns, (int, np.integer)) and 0 <= start_time_ns < 2**63 - 2**62):
        raise CemsimError(f"start_time_ns must be an integer >= 0 (ns since the Unix epoch), got {start_time_ns!r}")
    start_time_ns = int(start_time_ns)
    ns = start_time_ns + np.round(t * 1e9).astype(np.int64)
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
    specs = [ChannelSpec(topic, *TOPICS[topic], names=tuple(names)) for topic, (names, _) in run.channels.items()]
    if scene is not None:
        specs.append(ChannelSpec(SCENE_TOPIC, SCENE_SCHEMA, SCENE_UNITS, SCENE_DESCRIPTION))
    encoder = sink.encoder
    for spec in specs:  # names that make no message are refused before anything is written
        encoder.check(spec)
    info = {**run.info, **(metadata or {})}
    info["start_time_ns"] = start_time_ns
    info["start_time_utc"] = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(start_time_ns // 1_000_000_000)) + (
        f".{start_time_ns % 1_000_000_000:09d}Z")
    info["encoding"] = encoder.name
    info["log_time"] = "start_time_ns + simulation time (the messages' time_s), ns"
    if scene is not None:
        info["scene_magnification"] = magnification
        info["scene_rate_hz"] = scene_rate_hz
    info["units"] = "; ".join(f"{s.topic}: {s.units}" for s in specs if s.names is not None) + (
        f"; {SCENE_TOPIC}: m (magnified)" if scene is not None else "")
    for spec in specs:
        sink.register(spec)
    sink.metadata("cemsim", info)  # before the messages: a cut file keeps it
    # the messages in log-time order: at each sample every numeric channel, then the truss when it is drawn
    channels = [(spec.topic, encoder.numeric(spec), values.tolist())
                for spec, (_, values) in zip(specs, run.channels.values())]
    times = t.tolist()
    logs = ns.tolist()
    frames = iter(enumerate(scene[0].tolist()) if scene is not None else ())
    frame, pick = next(frames, (None, None))
    for k in range(t.size):
        for topic, message, rows in channels:
            sink.write(topic, logs[k], message(times[k], rows[k]))
        if k == pick:
            _, disp, parts = scene
            sink.write(SCENE_TOPIC, logs[k], encoder.scene(parts, structure.xyz + magnification * disp[frame],
                                                           logs[k], magnification))
            frame, pick = next(frames, (None, None))
    written = {spec.topic: {"messages": int(t.size), "units": spec.units, "signals": list(spec.names)}
               for spec in specs if spec.names is not None}
    if scene is not None:
        written[SCENE_TOPIC] = {"messages": int(scene[0].size), "units": SCENE_UNITS, "rate_hz": float(scene_rate_hz),
                                "magnification": float(magnification)}
    return written


def write_mcap(path, result, structure=None, modes=None, *, encoding="protobuf", chunk_size=1024 * 1024,
               **options):
    """Record a run into an MCAP file (zstd chunks, ``encoding`` protobuf or json); ``options`` as :func:`record`.
    Returns ``path``, ``bytes``, ``topics`` (the :func:`record` summary), ``encoding`` and ``start_time_ns``.

    Examples
    --------
    >>> r = random_test(plant, controller, W, duration_s=10.0, keep_history=True)   # doctest: +SKIP
    >>> write_mcap("run.mcap", r, structure, modes)                                  # doctest: +SKIP
    """
    from cemsim.errors import CemsimError

    path = check_mcap_path(path)
    check_encoding(encoding)
    run_check = _as_run(result)  # bad input fails before the file is opened
    del run_check
    try:
        sink = McapSink(path, chunk_size=chunk_size, encoding=encoding)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    if options.get("start_time_ns") is None:
        options["start_time_ns"] = time.time_ns()
    try:
        written = record(result, sink, structure, modes, **options)
    except BaseException:
        sink.abort()  # no half-written recording is left behind, an earlier one at the path stays
        raise
    sink.close()
    return {"path": str(path), "bytes": path.stat().st_size, "topics": written, "encoding": encoding,
            "start_time_ns": options["start_time_ns"]}


# ------------------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordingContents:
    """What :func:`read_mcap` returns.

    Attributes
    ----------
    channels : dict
        topic -> dict signal name -> ndarray; ``"time_s"`` the simulation times (s), ``"log_time_ns"`` the log times
        (ns since the Unix epoch: ``start_time_ns`` + simulation time).
    units : dict
        topic -> units (channel metadata).
    schemas : dict
        topic -> (schema name, schema): a JSON schema dict (JSON channels) or a protobuf ``FileDescriptorSet``.
    scene : dict
        The truss channel: ``log_time_ns`` (n,), ``points`` component -> (n, k, 3) m, ``indices`` component ->
        (m, 2), ``line_types`` component -> type, ``magnification``; empty without the channel.
    metadata : dict
        name -> dict of the metadata records.
    recovery : dict
        How the file was read (:func:`read_records`): ``complete`` (False for a cut or damaged file), ``bytes``,
        ``bytes_lost`` (after the last complete record), ``messages`` recovered, ``last_log_time_ns``, ``error``.
    encodings : dict
        topic -> message encoding (``"protobuf"`` or ``"json"``).
    start_time_ns : int or None
        The recording's wall-clock start (the ``cemsim`` metadata record), ns since the Unix epoch.
    """

    channels: dict
    units: dict
    schemas: dict
    scene: dict
    metadata: dict
    recovery: dict = field(default_factory=dict)
    encodings: dict = field(default_factory=dict)
    start_time_ns: int | None = None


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
        start = _start_time(meta)
        start = messages[0][2].log_time if start is None and messages else start
        warnings.warn(f"{path}: the recording is incomplete (cut short or damaged: "
                      f"{error or 'no footer'}); recovered {len(messages)} messages from its complete chunks"
                      + (f", up to {(last - start) / 1e9:.3f} s into the recording" if last is not None else "")
                      + f"; {lost} of {size} bytes ({100 * lost / max(size, 1):.1f} %) could not be read", stacklevel=2)
    return RawRecording(messages, meta, recovery)


def _start_time(meta):
    try:
        return int(meta.get("cemsim", {})["start_time_ns"])
    except (KeyError, ValueError, TypeError):
        return None


def _decoder(schema, channel, path):
    """A function bytes -> message for a channel: ``json.loads`` or the protobuf class of its schema
    (``mcap-protobuf-support``'s decoder factory)."""
    from cemsim.errors import CemsimError

    if channel.message_encoding == "json":
        return json.loads
    if channel.message_encoding == "protobuf" and schema is not None:
        from mcap_protobuf.decoder import DecoderFactory

        decode = DecoderFactory().decoder_for("protobuf", schema)
        if decode is not None:
            return decode
    raise CemsimError(f"{path}: {channel.topic}: messages encoded as {channel.message_encoding!r} "
                      f"(schema {schema.encoding if schema else None!r}): cemsim reads protobuf and json")


def _schema_of(schema):
    if schema is None:
        return None, None
    if schema.encoding == "protobuf":
        from google.protobuf.descriptor_pb2 import FileDescriptorSet

        return schema.name, FileDescriptorSet.FromString(schema.data)
    return schema.name, json.loads(schema.data)


def _scene_lines(msg):
    """(metadata dict, [(type, [(x, y, z) ...], indices)]) of a SceneUpdate's first entity, JSON or protobuf."""
    if isinstance(msg, dict):
        entity = msg["entities"][0]
        meta = {kv["key"]: kv["value"] for kv in entity["metadata"]}
        return meta, [(line["type"], [(p["x"], p["y"], p["z"]) for p in line["points"]], line["indices"])
                      for line in entity["lines"]]
    entity = msg.entities[0]
    meta = {kv.key: kv.value for kv in entity.metadata}
    return meta, [(line.type, [(p.x, p.y, p.z) for p in line.points], list(line.indices)) for line in entity.lines]


def read_mcap(path, topics=None):
    """Read an MCAP file written by :func:`write_mcap` (protobuf or JSON) back into arrays (see
    :class:`RecordingContents`).

    A cut recording (a writer killed before it finished) gives what its complete chunks hold, with a warning and
    ``recovery`` saying how much was lost (:func:`read_records`).
    """
    from cemsim.errors import CemsimError

    raw = read_records(path, topics)
    path = Path(path)
    numeric, units, schemas, encodings, decoders, fields = {}, {}, {}, {}, {}, {}
    meta = raw.metadata
    scene = {"log_time_ns": [], "points": {}, "indices": {}, "line_types": {}}
    topic = None
    try:
        for schema, channel, message in raw.messages:
            topic = channel.topic
            decode = decoders.get(channel.id)
            if decode is None:
                decode = decoders[channel.id] = _decoder(schema, channel, path)
                schemas[topic] = _schema_of(schema)
                units[topic] = channel.metadata.get("units")
                encodings[topic] = channel.message_encoding
            msg = decode(message.data)
            if schema is not None and schema.name == SCENE_SCHEMA:
                scene["log_time_ns"].append(message.log_time)
                entity_meta, lines = _scene_lines(msg)
                comps = entity_meta["components"].split(",")
                scene["magnification"] = float(entity_meta["magnification"])
                if len(comps) != len(lines):
                    raise ValueError(f"{len(lines)} lines for the {len(comps)} components {comps}")
                for comp, (line_type, points, indices) in zip(comps, lines):
                    scene["points"].setdefault(comp, []).append(points)
                    scene["indices"][comp] = np.asarray(indices, int).reshape(-1, 2)
                    scene["line_types"][comp] = int(line_type)
                continue
            ch = numeric.setdefault(topic, {"log_time_ns": []})
            ch["log_time_ns"].append(message.log_time)
            if isinstance(msg, dict):
                items = msg.items()
            else:
                names = fields.get(channel.id)
                if names is None:
                    names = fields[channel.id] = [f.name for f in msg.DESCRIPTOR.fields]
                items = ((name, getattr(msg, name)) for name in names)
            for k, v in items:
                ch.setdefault(k, []).append(v)
    except CemsimError:
        raise
    except Exception as exc:  # a message not of cemsim's: KeyError, TypeError, a protobuf DecodeError, McapError...
        raise CemsimError(f"{path}: a message on {topic} is not one cemsim wrote ({type(exc).__name__}: "
                          f"{exc})") from None
    channels = {topic: {k: np.asarray(v) for k, v in ch.items()} for topic, ch in numeric.items()}
    if scene["log_time_ns"]:
        scene["log_time_ns"] = np.asarray(scene["log_time_ns"])
        try:
            scene["points"] = {k: np.asarray(v, float) for k, v in scene["points"].items()}
        except ValueError as exc:  # ragged: a component's node count changed between messages
            raise CemsimError(f"{path}: the truss messages are not one cemsim wrote ({exc})") from None
    else:
        scene = {}
    return RecordingContents(channels, units, schemas, scene, meta, raw.recovery, encodings, _start_time(meta))
