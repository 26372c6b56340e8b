"""Checks of a model file's ``[extras]`` tables that later stages read: the report's reference modes
(``reference_modes``, ``calibration_targets``), strain-energy targets (``energy_targets``) and open-loop LOS ratio
targets (``los_ratio_targets``). Other ``[extras]`` keys stay free-form.

Each entry's keys and values are checked like the rest of the file: a bad one is a :class:`ModelFileError`
naming ``extras.<table>[i].<key>``.
"""

from __future__ import annotations

import math

from cemsim.errors import ModelFileError
from cemsim.openloop import KEYS as LOS_KEYS

__all__ = ["check_extras"]

_MODE_KEYS = {"index", "description", "freq_hz", "tolerance_pct", "weight", "ordered", "id_freq_hz", "id_damping_pct",
              "source"}


class _Entry:
    def __init__(self, file, table, i, entry, allowed, required):
        self.file, self.where, self.entry = file, f"extras.{table}[{i}]", entry
        if not isinstance(entry, dict):
            raise ModelFileError(file, self.where, f"must be a table, not {entry!r}")
        for k in entry:
            if k not in allowed:
                raise ModelFileError(file, f"{self.where}.{k}", f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in required:
            if k not in entry:
                raise ModelFileError(file, f"{self.where}.{k}", "missing")

    def fail(self, key, reason):
        raise ModelFileError(self.file, f"{self.where}.{key}", reason)

    def number(self, key, lo=None, hi=None, lo_open=True):
        if key not in self.entry:
            return None
        x = self.entry[key]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            self.fail(key, f"must be a finite number, not {x!r}")
        if lo is not None and (x <= lo if lo_open else x < lo):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, not {x!r}")
        if hi is not None and x > hi:
            self.fail(key, f"must be <= {hi:g}, not {x!r}")
        return float(x)

    def integer(self, key, lo=1):
        x = self.entry.get(key)
        if isinstance(x, bool) or not isinstance(x, int) or x < lo:
            self.fail(key, f"must be an integer >= {lo}, not {x!r}")
        return x

    def string(self, key, choices=None):
        if key not in self.entry:
            return None
        x = self.entry[key]
        if not isinstance(x, str) or not x:
            self.fail(key, f"must be a non-empty string, not {x!r}")
        if choices is not None and x not in choices:
            shown = ", ".join(sorted(choices)[:8]) + (", ..." if len(choices) > 8 else "")
            self.fail(key, f"unknown {key} {x!r} (known: {shown})")
        return x

    def boolean(self, key):
        if key in self.entry and not isinstance(self.entry[key], bool):
            self.fail(key, f"must be true or false, not {self.entry[key]!r}")


def _entries(file, extras, table):
    value = extras.get(table, [])
    if not isinstance(value, list):
        raise ModelFileError(file, f"extras.{table}", "must be a list of tables")
    return value


def check_extras(file, extras, groups):
    """Check the known ``[extras]`` tables of a model file; ``groups``: the model's member group names."""
    for table in ("reference_modes", "calibration_targets"):
        seen = set()
        for i, raw in enumerate(_entries(file, extras, table)):
            e = _Entry(file, table, i, raw, _MODE_KEYS, ("index", "description", "freq_hz"))
            index = e.integer("index")
            if index in seen:
                e.fail("index", f"report mode {index} is listed twice")
            seen.add(index)
            e.string("description")
            e.string("source")
            e.number("freq_hz", 0.0)
            e.number("tolerance_pct", 0.0, 100.0)
            e.number("weight", 0.0, lo_open=False)
            e.number("id_freq_hz", 0.0)
            e.number("id_damping_pct", 0.0, 100.0, lo_open=False)
            e.boolean("ordered")
    for i, raw in enumerate(_entries(file, extras, "energy_targets")):
        e = _Entry(file, "energy_targets", i, raw, {"mode", "group", "percent", "weight", "source"},
                   ("mode", "group", "percent"))
        e.integer("mode")
        e.string("group", set(groups))
        e.number("percent", 0.0, 100.0, lo_open=False)
        e.number("weight", 0.0, lo_open=False)
        e.string("source")
    for i, raw in enumerate(_entries(file, extras, "los_ratio_targets")):
        e = _Entry(file, "los_ratio_targets", i, raw,
                   {"output", "reference", "ratio", "tolerance_factor", "weight", "source"},
                   ("output", "reference", "ratio"))
        if e.string("output", LOS_KEYS) == e.string("reference", LOS_KEYS):
            e.fail("reference", "must differ from the output")
        e.number("ratio", 0.0)
        e.number("tolerance_factor", 1.0)
        e.number("weight", 0.0, lo_open=False)
        e.string("source")
