"""A minimal TOML writer for tests: a parsed dictionary back to TOML text, nested tables written inline.

Enough for every value ``tomllib`` returns (tables, arrays, strings, integers, floats including inf/nan, booleans;
no dates). Keys and strings are written as TOML basic strings (JSON's escapes are TOML's).
"""

from __future__ import annotations

import json
import math

__all__ = ["dumps"]


def _key(k):
    return json.dumps(str(k), ensure_ascii=False)


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def dumps(table):
    """TOML text of a dictionary (one ``key = value`` line per top-level key)."""
    return "".join(f"{_key(k)} = {_value(v)}\n" for k, v in table.items())
