"""Damper data files in ``dampers/``: analysis bands with per-type properties, and damper layouts.

``dampers/bands_phase2.toml`` holds the six analysis bands of the report (§4.3.5) with the damper
properties per band, both *predicted* (Table 4.10) and *measured at 75 °F* (Table 4.12);
``dampers/layouts/*.toml`` name damped members by id range and damper type (Table 4.9). Loaders check
every key and value and raise :class:`~cemsim.errors.ModelFileError` naming the file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cemsim.errors import ModelFileError
from cemsim.structure.schema import _data_dir
from cemsim.tomlio import read_toml

__all__ = ["Band", "BandTable", "DamperLayout", "dampers_dir", "layout_toml", "load_bands", "load_layout",
           "list_layouts", "write_layout", "KIP_PER_IN"]

KIP_PER_IN = 4448.2216152605 / 0.0254  # N/m


def dampers_dir():
    """The folder holding the shipped damper data files."""
    return _data_dir("dampers")


def _read(path):
    return read_toml(path)


def _check_keys(path, key, table, allowed, required=()):
    if not isinstance(table, dict):
        raise ModelFileError(path, key, "must be a table")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ModelFileError(path, f"{key}.{unknown[0]}" if key else unknown[0],
                             f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for r in required:
        if r not in table:
            raise ModelFileError(path, f"{key}.{r}" if key else r, "missing required key")


@dataclass(frozen=True)
class Band:
    """One analysis band: reference frequency, band edges (Hz) and per-type (stiffness N/m, loss factor)."""

    number: int
    ref_hz: float
    lo_hz: float
    hi_hz: float
    properties: dict  # source ("predicted"/"measured") -> type -> (k N/m, eta)

    def contains(self, f_hz):
        return self.lo_hz <= f_hz < self.hi_hz


@dataclass(frozen=True)
class BandTable:
    """The analysis bands, contiguous from 0 to the highest band edge, without overlaps or gaps."""

    bands: tuple
    source: str
    path: str

    @property
    def types(self):
        out = set()
        for b in self.bands:
            for props in b.properties.values():
                out |= set(props)
        return sorted(out)

    def band_of(self, f_hz):
        """The band whose interval holds ``f_hz`` (the last band takes its upper edge too)."""
        for b in self.bands:
            if b.contains(f_hz):
                return b
        if np.isclose(f_hz, self.bands[-1].hi_hz):
            return self.bands[-1]
        raise ValueError(f"{f_hz} Hz lies outside the analysis bands (0-{self.bands[-1].hi_hz} Hz)")

    def properties(self, source, damper_type, band):
        """(stiffness N/m, loss factor) of a damper type in a band, from 'predicted' or 'measured'."""
        try:
            return band.properties[source][damper_type]
        except KeyError:
            raise KeyError(f"no {source} properties of {damper_type!r} in band {band.number}") from None


def load_bands(path=None):
    """Load a band table (default ``dampers/bands_phase2.toml``)."""
    path = Path(path) if path is not None else dampers_dir() / "bands_phase2.toml"
    raw = _read(path)
    _check_keys(path, "", raw, ("bands", "band"), ("bands", "band"))
    head = raw["bands"]
    _check_keys(path, "bands", head, ("source", "units"), ("source",))
    unit = head.get("units", {}).get("stiffness", "kip/in")
    if unit != "kip/in":
        raise ModelFileError(path, "bands.units.stiffness", f"only kip/in is supported, not {unit!r}")
    bands = []
    if not isinstance(raw["band"], list) or not raw["band"]:
        raise ModelFileError(path, "band", "must be a non-empty array of tables [[band]]")
    for i, b in enumerate(raw["band"]):
        key = f"band[{i}]"
        _check_keys(path, key, b, ("number", "ref_hz", "lo_hz", "hi_hz", "predicted", "measured"),
                    ("number", "ref_hz", "lo_hz", "hi_hz"))
        for k in ("ref_hz", "lo_hz", "hi_hz"):
            if isinstance(b[k], bool) or not isinstance(b[k], (int, float)) or b[k] < 0:
                raise ModelFileError(path, f"{key}.{k}", f"must be a non-negative number, not {b[k]!r}")
        if not b["lo_hz"] <= b["ref_hz"] <= b["hi_hz"] or not b["lo_hz"] < b["hi_hz"]:
            raise ModelFileError(path, key, f"needs lo_hz <= ref_hz <= hi_hz and lo_hz < hi_hz, not "
                                            f"{b['lo_hz']}, {b['ref_hz']}, {b['hi_hz']}")
        props = {}
        for source in ("predicted", "measured"):
            if source not in b:
                continue
            table = b[source]
            if not isinstance(table, dict):
                raise ModelFileError(path, f"{key}.{source}", "must be a table of type = [k_kip_in, eta]")
            props[source] = {}
            for t, pair in table.items():
                if (not isinstance(pair, list) or len(pair) != 2
                        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in pair)
                        or not pair[0] > 0 or not 0 <= pair[1] < 2):
                    raise ModelFileError(path, f"{key}.{source}.{t}", f"must be [stiffness > 0 (kip/in), "
                                                                     f"0 <= loss factor < 2], not {pair!r}")
                props[source][t] = (float(pair[0]) * KIP_PER_IN, float(pair[1]))
        bands.append(Band(int(b["number"]), float(b["ref_hz"]), float(b["lo_hz"]), float(b["hi_hz"]), props))
    bands.sort(key=lambda b: b.lo_hz)
    if bands[0].lo_hz != 0.0:
        raise ModelFileError(path, "band", f"the bands must start at 0 Hz, not {bands[0].lo_hz} Hz")
    for a, b in zip(bands[:-1], bands[1:]):
        if b.lo_hz < a.hi_hz:
            raise ModelFileError(path, "band", f"bands {a.number} ({a.lo_hz}-{a.hi_hz} Hz) and {b.number} "
                                               f"({b.lo_hz}-{b.hi_hz} Hz) overlap")
        if b.lo_hz > a.hi_hz:
            raise ModelFileError(path, "band", f"a gap between bands {a.number} (to {a.hi_hz} Hz) and "
                                               f"{b.number} (from {b.lo_hz} Hz)")
    return BandTable(tuple(bands), head["source"], str(path))


@dataclass(frozen=True)
class DamperLayout:
    """Damped members of a structure: member id -> damper type (an immutable mapping)."""

    name: str
    description: str
    source: str
    path: str
    members: tuple  # ((member id, damper type), ...) sorted by id
    groups: tuple = ()  # ((note, (member ids...)), ...) in file order, as the layout file groups them

    @property
    def ids(self):
        return tuple(i for i, _ in self.members)

    def type_of(self, member_id):
        return dict(self.members)[member_id]

    def without_group(self, index):
        """A copy without the dampers of group ``index`` (0-based, file order): a what-if layout."""
        from cemsim.errors import CemsimError

        if not 0 <= index < len(self.groups):
            raise CemsimError(f"layout {self.name!r} has {len(self.groups)} damper groups, no group {index}")
        note, ids = self.groups[index]
        drop = set(ids)
        return DamperLayout(f"{self.name} without group {index + 1}", f"{self.description}; without {note}",
                            self.source, self.path, tuple(m for m in self.members if m[0] not in drop),
                            tuple(g for i, g in enumerate(self.groups) if i != index))

    def count_by_type(self):
        out = {}
        for _, t in self.members:
            out[t] = out.get(t, 0) + 1
        return out

    def check_against(self, definition, types):
        """Check every id names a strut of ``definition`` and every type is one of ``types``."""
        by_id = {m.id: m for m in definition.members}
        for member_id, t in self.members:
            if member_id not in by_id:
                raise ModelFileError(self.path, f"member {member_id}", f"no member with this id in model "
                                                                      f"{definition.name!r}")
            if by_id[member_id].kind == "cable":
                raise ModelFileError(self.path, f"member {member_id}", "is a cable element, not a strut: it "
                                                                      "cannot be replaced by a damped strut")
            if t not in types:
                raise ModelFileError(self.path, f"member {member_id}", f"undefined damper type {t!r} "
                                                                      f"(defined: {', '.join(types)})")
        return self


def list_layouts():
    """Names of the shipped layouts."""
    return sorted(p.stem for p in (dampers_dir() / "layouts").glob("*.toml"))


def load_layout(name_or_path):
    """Load a damper layout by file path or by name (searched in ``dampers/layouts/``)."""
    if not str(name_or_path).strip():
        raise ModelFileError("<layout>", None, f"a damper layout name or file, not {str(name_or_path)!r} (shipped: "
                                               f"{', '.join(list_layouts())})")
    candidate = Path(name_or_path)
    if candidate.suffix != ".toml" and not candidate.exists():
        candidate = dampers_dir() / "layouts" / f"{name_or_path}.toml"
        if not candidate.is_file():
            raise ModelFileError(name_or_path, None, f"no damper layout of that name (shipped: "
                                                     f"{', '.join(list_layouts())})")
    raw = _read(candidate)
    _check_keys(candidate, "", raw, ("layout", "group"), ("layout", "group"))
    head = raw["layout"]
    _check_keys(candidate, "layout", head, ("name", "description", "source"), ("name",))
    members, groups = {}, []
    if not isinstance(raw["group"], list) or not raw["group"]:
        raise ModelFileError(candidate, "group", "must be a non-empty array of tables [[group]]")
    for i, g in enumerate(raw["group"]):
        key = f"group[{i}]"
        _check_keys(candidate, key, g, ("ids", "type", "note"), ("ids", "type"))
        ids = g["ids"]
        if (not isinstance(ids, list) or len(ids) != 2 or not all(isinstance(x, int) and not isinstance(x, bool)
                                                               for x in ids) or not 1 <= ids[0] <= ids[1]):
            raise ModelFileError(candidate, f"{key}.ids", f"must be [first, last] member ids, not {ids!r}")
        if not isinstance(g["type"], str):
            raise ModelFileError(candidate, f"{key}.type", "must be a damper type name")
        for member_id in range(ids[0], ids[1] + 1):
            if member_id in members:
                raise ModelFileError(candidate, f"{key}.ids", f"member {member_id} is listed twice")
            members[member_id] = g["type"]
        groups.append((str(g.get("note", f"group {i + 1}")), tuple(range(ids[0], ids[1] + 1))))
    return DamperLayout(str(head["name"]), str(head.get("description", "")), str(head.get("source", "")),
                        str(candidate), tuple(sorted(members.items())), tuple(groups))


def _toml_string(text):
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


def layout_toml(layout, header=()):
    """The text of a layout file (``dampers/layouts/*.toml`` format, read by :func:`load_layout`) for ``layout``:
    one ``[[group]]`` per run of consecutive member ids of one type and one group of ``layout.groups`` (members
    outside every group form their own runs); ``header``: comment lines put first."""
    members = dict(layout.members)
    note_of = {}
    for note, ids in layout.groups:
        for i in ids:
            if i in members:
                note_of.setdefault(i, note)
    lines = [f"# {h}" for h in header]
    lines += ["[layout]", f"name = {_toml_string(layout.name)}", f"description = {_toml_string(layout.description)}",
              f"source = {_toml_string(layout.source)}"]
    run = []

    def flush():
        if run:
            first, last = run[0], run[-1]
            lines.extend(["", "[[group]]", f"ids = [{first}, {last}]", f"type = {_toml_string(members[first])}"]
                         + ([f"note = {_toml_string(note_of[first])}"] if first in note_of else []))
            run.clear()

    for i in sorted(members):
        if run and not (i == run[-1] + 1 and members[i] == members[run[-1]] and note_of.get(i) == note_of.get(run[-1])):
            flush()
        run.append(i)
    flush()
    return "\n".join(lines) + "\n"


def write_layout(layout, path, header=()):
    """Write ``layout`` as a layout file at ``path`` (atomically: a temporary file in the same folder renamed into
    place), readable by :func:`load_layout` and so by every command's ``--layout`` / ``--damped``."""
    import os
    import tempfile

    from cemsim.errors import CemsimError

    path = Path(path)
    if path.suffix != ".toml":
        raise CemsimError(f"a layout file is TOML: give a .toml path, not {path}")
    if not layout.members:
        raise CemsimError(f"layout {layout.name!r} has no dampers: a layout file needs at least one [[group]]")
    text = layout_toml(layout, header)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    return path
