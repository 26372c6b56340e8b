"""Damper data files in ``dampers/``: analysis bands with per-type properties, and damper layouts.

``dampers/bands_phase2.toml`` holds the six analysis bands of the report (§4.3.5) with the damper
properties per band, both *predicted* (Table 4.10) and *measured at 75 °F* (Table 4.12);
``dampers/layouts/*.toml`` name damped members by id range and damper type (Table 4.9). Loaders check
every key and value and raise :class:`~cemsim.errors.ModelFileError` naming the file and the key.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cemsim.errors import ModelFileError
from cemsim.io.checks import check_keys, integer, number, sane, text
from cemsim.io.files import data_dir, read_toml

__all__ = ["Band", "BandTable", "DamperLayout", "dampers_dir", "layout_toml", "load_bands", "load_layout",
           "list_layouts", "write_layout", "KIP_PER_IN"]

KIP_PER_IN = 4448.2216152605 / 0.0254  # N/m
#: Most members one layout group may name (an id range [first, last]; the CEM has 1473 members).
MAX_LAYOUT_MEMBERS = 100_000
_MAX_HZ = 1e6  # band edges (Hz)


def dampers_dir():
    """The folder holding the shipped damper data files."""
    return data_dir("dampers")


# the old private names, for existing imports: use cemsim.io.read_toml and cemsim.io.check_keys
_read = read_toml
_check_keys = check_keys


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
    raw = read_toml(path)
    check_keys(path, "", raw, ("bands", "band"), ("bands", "band"))
    head = raw["bands"]
    check_keys(path, "bands", head, ("source", "units"), ("source",))
    text(head["source"], path, "bands.source")
    units = head.get("units", {})
    check_keys(path, "bands.units", units, ("stiffness",))
    unit = text(units.get("stiffness", "kip/in"), path, "bands.units.stiffness")
    if unit != "kip/in":
        raise ModelFileError(path, "bands.units.stiffness", f"only kip/in is supported, not {unit!r}")
    bands = []
    if not isinstance(raw["band"], list) or not raw["band"]:
        raise ModelFileError(path, "band", "must be a non-empty array of tables [[band]]")
    types_seen = {}  # source -> (type names, key of the first band that has them)
    numbers = {}
    for i, b in enumerate(raw["band"]):
        key = f"band[{i}]"
        check_keys(path, key, b, ("number", "ref_hz", "lo_hz", "hi_hz", "predicted", "measured"),
                   ("number", "ref_hz", "lo_hz", "hi_hz"))
        number_ = integer(b["number"], path, f"{key}.number", minimum=1, maximum=1000)
        if number_ in numbers:
            raise ModelFileError(path, f"{key}.number", f"band {number_} is also {numbers[number_]}")
        numbers[number_] = key
        hz = {k: number(b[k], path, f"{key}.{k}", nonnegative=True, magnitude=_MAX_HZ, unit="Hz")
              for k in ("ref_hz", "lo_hz", "hi_hz")}
        if not hz["lo_hz"] <= hz["ref_hz"] <= hz["hi_hz"] or not hz["lo_hz"] < hz["hi_hz"]:
            raise ModelFileError(path, key, f"needs lo_hz <= ref_hz <= hi_hz and lo_hz < hi_hz, not "
                                            f"{b['lo_hz']}, {b['ref_hz']}, {b['hi_hz']}")
        props = {}
        for source in ("predicted", "measured"):
            if source not in b:
                continue
            table = b[source]
            if not isinstance(table, dict) or not table:
                raise ModelFileError(path, f"{key}.{source}", "must be a table of type = [k_kip_in, eta]")
            props[source] = {}
            for t, pair in table.items():
                where = f"{key}.{source}.{t}"
                if not isinstance(pair, list) or len(pair) != 2:
                    raise ModelFileError(path, where, f"must be [stiffness > 0 (kip/in), 0 <= loss factor < 2], "
                                                      f"not {pair!r}")
                k = number(pair[0], path, f"{where}[0]", positive=True, magnitude=sane("stiffness") / KIP_PER_IN,
                           unit="kip/in")
                eta = number(pair[1], path, f"{where}[1]", nonnegative=True)
                if not eta < 2:
                    raise ModelFileError(path, f"{where}[1]", f"a loss factor must lie in [0, 2), not {eta:g}")
                props[source][t] = (k * KIP_PER_IN, eta)
            seen = types_seen.setdefault(source, (set(props[source]), key))
            if set(props[source]) != seen[0]:
                missing = sorted(seen[0] ^ set(props[source]))
                raise ModelFileError(path, f"{key}.{source}", f"damper type(s) {', '.join(missing)}: every band "
                                     f"gives the same types (as {seen[1]}.{source} does)")
        bands.append(Band(number_, hz["ref_hz"], hz["lo_hz"], hz["hi_hz"], props))
    sources = {frozenset(b.properties) for b in bands}
    if len(sources) > 1:
        raise ModelFileError(path, "band", "every band gives the same property sets (predicted, measured)")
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
    if candidate.suffix != ".toml" and not os.path.lexists(candidate):
        candidate = dampers_dir() / "layouts" / f"{name_or_path}.toml"
        if not candidate.is_file():
            raise ModelFileError(name_or_path, None, f"no damper layout of that name (shipped: "
                                                     f"{', '.join(list_layouts())})")
    raw = read_toml(candidate, what="damper layout")
    check_keys(candidate, "", raw, ("layout", "group"), ("layout", "group"))
    head = raw["layout"]
    check_keys(candidate, "layout", head, ("name", "description", "source"), ("name",))
    name = text(head["name"], candidate, "layout.name", nonempty=True)
    description = text(head.get("description", ""), candidate, "layout.description")
    source = text(head.get("source", ""), candidate, "layout.source")
    members, groups = {}, []
    if not isinstance(raw["group"], list) or not raw["group"]:
        raise ModelFileError(candidate, "group", "must be a non-empty array of tables [[group]]")
    for i, g in enumerate(raw["group"]):
        key = f"group[{i}]"
        check_keys(candidate, key, g, ("ids", "type", "note"), ("ids", "type"))
        ids = g["ids"]
        if (not isinstance(ids, list) or len(ids) != 2 or not all(isinstance(x, int) and not isinstance(x, bool)
                                                               for x in ids) or not 1 <= ids[0] <= ids[1]):
            raise ModelFileError(candidate, f"{key}.ids", f"must be [first, last] member ids, not {ids!r}")
        if ids[1] - ids[0] >= MAX_LAYOUT_MEMBERS or len(members) + ids[1] - ids[0] >= MAX_LAYOUT_MEMBERS:
            raise ModelFileError(candidate, f"{key}.ids", f"{ids!r} names more than the {MAX_LAYOUT_MEMBERS} members "
                                                          "a layout may damp")
        damper_type = text(g["type"], candidate, f"{key}.type", nonempty=True)
        note = text(g.get("note", f"group {i + 1}"), candidate, f"{key}.note")
        for member_id in range(ids[0], ids[1] + 1):
            if member_id in members:
                raise ModelFileError(candidate, f"{key}.ids", f"member {member_id} is listed twice")
            members[member_id] = damper_type
        groups.append((note, tuple(range(ids[0], ids[1] + 1))))
    return DamperLayout(name, description, source, str(candidate), tuple(sorted(members.items())), tuple(groups))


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
    """Write ``layout`` as a layout file at ``path`` (atomically, :func:`cemsim.io.atomic.write_text`), readable by
    :func:`load_layout` and so by every command's ``--layout`` / ``--damped``."""
    from cemsim.errors import CemsimError
    from cemsim.io.atomic import write_text

    path = Path(path)
    if path.suffix != ".toml":
        raise CemsimError(f"a layout file is TOML: give a .toml path, not {path}")
    if not layout.members:
        raise CemsimError(f"layout {layout.name!r} has no dampers: a layout file needs at least one [[group]]")
    write_text(path, layout_toml(layout, header))
    return path
