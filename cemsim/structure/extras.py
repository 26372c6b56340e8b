"""Checks of a model file's ``[extras]`` tables that later stages read: the report's reference modes
(``reference_modes``, ``calibration_targets``), strain-energy targets (``energy_targets``) and open-loop LOS ratio
targets (``los_ratio_targets``), the station options of :mod:`cemsim.stations` (``station_options``,
``station_distinct_axes``) and the station study's record (``station_alternatives``). Other ``[extras]`` keys stay
free-form.

The entries are read with the loader's strict table reader (unknown and missing keys), and a bad one is a
:class:`ModelFileError` naming ``extras.<table>[i].<key>``. Their numbers must be plain finite numbers: the later
stages read these tables as they are, without units or ``$parameter`` references.
"""

from __future__ import annotations

import math

from cemsim.openloop import KEYS as LOS_KEYS
from cemsim.structure.schema import _Reader

__all__ = ["check_extras"]


def _number(r, name, lo=None, hi=None, closed=False, required=False):
    """A plain finite number in (lo, hi] ([lo, hi] if ``closed``), or None when absent and not ``required``."""
    x = r.raw(name, ... if required else None)
    if x is None:
        return None
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        r.fail(name, f"must be a finite number, not {x!r}")
    if lo is not None and (x < lo if closed else x <= lo):
        r.fail(name, f"must be {'>=' if closed else '>'} {lo:g}, not {x!r}")
    if hi is not None and x > hi:
        r.fail(name, f"must be <= {hi:g}, not {x!r}")
    return float(x)


def _text(r, name, choices=None, required=False):
    """A non-empty string (one of ``choices`` if given), or None when absent and not ``required``."""
    x = r.str(name, ... if required else None)
    if x is None:
        return None
    if not x:
        r.fail(name, "must be a non-empty string")
    if choices is not None and x not in choices:
        shown = ", ".join(sorted(choices)[:8]) + (", ..." if len(choices) > 8 else "")
        r.fail(name, f"unknown {name} {x!r} (known: {shown})")
    return x


def check_extras(ctx, extras, groups, payloads=None):
    """Check the known ``[extras]`` tables of a model file (``ctx``: the loader's context, for the file name);
    ``groups``: the model's member group names; ``payloads``: its payload names -> attach node names."""
    top = _Reader(ctx, extras, "extras")
    for table in ("reference_modes", "calibration_targets"):
        seen = set()
        for r in top.subs(table):
            index = r.int("index", minimum=1)
            if index in seen:
                r.fail("index", f"report mode {index} is listed twice")
            seen.add(index)
            _text(r, "description", required=True)
            _text(r, "source")
            _number(r, "freq_hz", 0.0, required=True)
            _number(r, "tolerance_pct", 0.0, 100.0)
            _number(r, "weight", 0.0, closed=True)
            _number(r, "id_freq_hz", 0.0)
            _number(r, "id_damping_pct", 0.0, 100.0, closed=True)
            ordered = r.raw("ordered", None)
            if ordered is not None and not isinstance(ordered, bool):
                r.fail("ordered", f"must be true or false, not {ordered!r}")
            r.done()
    for r in top.subs("energy_targets"):
        r.int("mode", minimum=1)
        _text(r, "group", set(groups), required=True)
        _number(r, "percent", 0.0, 100.0, closed=True, required=True)
        _number(r, "weight", 0.0, closed=True)
        _text(r, "source")
        r.done()
    for r in top.subs("los_ratio_targets"):
        if _text(r, "output", LOS_KEYS, required=True) == _text(r, "reference", LOS_KEYS, required=True):
            r.fail("reference", "must differ from the output")
        _number(r, "ratio", 0.0, required=True)
        _number(r, "tolerance_factor", 1.0)
        _number(r, "weight", 0.0, closed=True)
        _text(r, "source")
        r.done()
    seen = set()
    for r in top.subs("station_options"):
        pair = r.int("pair", minimum=1)
        if pair in seen:
            r.fail("pair", f"pair {pair} is listed twice")
        seen.add(pair)
        plate = _text(r, "plate", set(payloads or ()), required=True)
        for key, allowed in (("axes", ("x", "y", "z")), ("points", None)):
            values = r.raw(key)
            if not isinstance(values, list) or not values or not all(isinstance(v, str) for v in values):
                r.fail(key, "must be a non-empty list of strings")
            if len(set(values)) != len(values):
                r.fail(key, "lists a value twice")
            for v in values:
                if allowed is not None and v not in allowed:
                    r.fail(key, f"{v!r} is not one of {', '.join(allowed)} (the sign of an axis is a relabeling)")
                if allowed is None and v not in ("corners", "centre") and v not in (payloads or {}).get(plate, ()):
                    r.fail(key, f"{v!r} is not 'corners', 'centre' or an attach node of payload {plate!r}")
        _text(r, "source", required=True)
        r.done()
    rule = top.sub("station_distinct_axes", None)
    if rule is not None:
        if not isinstance(rule.raw("value"), bool):
            rule.fail("value", "must be true or false")
        _text(rule, "source", required=True)
        rule.done()
    for r in top.subs("station_alternatives"):
        _text(r, "name", required=True)
        _text(r, "stations", required=True)
        _text(r, "source", required=True)
        r.done()

