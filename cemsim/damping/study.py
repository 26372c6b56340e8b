"""The MSE damping study as one call: banded MSE, the exact check and the report's values beside ours.

Used by ``cemsim mse`` and ``cemsim reproduce``. Our damped system modes are tracked to the undamped
model's modes by MAC, and those are paired with the report's by their plain-words names against the
model's reference modes (Table 2.1: modes 1-11 and 20-23); the report's
added damping of a paired mode comes from Table 4.13 (measured damper properties, model P2032993) or
Table 4.11 (predicted properties, model P2090992).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize as so

from cemsim.damping.data import dampers_dir, load_bands, load_layout
from cemsim.damping.mse import BandProperties, DesignProperties, banded_mse
from cemsim.modal import mac, solve_modes
from cemsim.tomlio import read_toml

__all__ = ["DEFAULT_INHERENT_PCT", "mse_study", "report_damping"]

#: inherent damping of modes without an identified value (report §2.2.1: 0.1 percent)
DEFAULT_INHERENT_PCT = 0.1


def report_damping(properties):
    """The report's table of added damping for these properties: (source, freq_hz list, pct list)."""
    raw = read_toml(dampers_dir() / "reference.toml")
    table = raw["table_4_13"] if properties == "measured" else raw["table_4_11"]
    return table["source"], table["freq_hz"], table["added_damping_pct"]


def _properties(name, bands, temperature_F):
    if name == "design":
        return DesignProperties(70.0 if temperature_F is None else temperature_F)
    if temperature_F is not None:
        from cemsim.errors import CemsimError

        table, temp = ("4.10", "70") if name == "predicted" else ("4.12", "75")
        raise CemsimError(f"--temperature applies to the design equations only; the {name} band table is at "
                          f"{temp} deg F (Table {table})")
    return BandProperties(bands, name)


def mse_study(model=None, layout="phase2_60", properties="measured", temperature_F=None, exact=True, groups=(),
              structure=None, progress=False):
    """Run the banded MSE prediction (and the exact check) and return a JSON-ready dict.

    ``progress``: a bar of the steps (model, banded MSE, undamped modes, exact check) on stderr.
    """
    from cemsim.damping.complex_modes import exact_damping
    from cemsim.progress import Steps
    from cemsim.reference import match_modes, reference_modes
    from cemsim.structure import build_structure, load_model

    damper_layout = load_layout(layout)  # a bad layout file fails before the (slow) structure
    bands = load_bands()
    definition = structure.definition if structure is not None else load_model(model)
    props = _properties(properties, bands, temperature_F)
    with Steps("mse", ["structure", "banded MSE", "undamped modes"] + (["exact check"] if exact else []),
               enabled=progress) as steps:
        structure = structure if structure is not None else build_structure(definition)
        steps.advance()
        result = banded_mse(structure, damper_layout, bands, props)
        steps.advance()
        undamped = solve_modes(structure)
        steps.advance()
        ex = exact_damping(structure, result, props) if exact else None
        steps.advance()
    table = result.table()
    named = {m.matched_index: m for m in match_modes(undamped.table(), reference_modes(definition))
             if m.matched_index is not None and m.by_name}
    # track damped system modes to undamped modes: one-to-one by MAC
    shapes = np.column_stack([result.mode_shape(r) for r in result.rows])
    rows_, cols_ = so.linear_sum_assignment(-mac(shapes, undamped.phi, structure.M))
    matches = {int(r) + 1: named[int(c) + 1] for r, c in zip(rows_, cols_) if int(c) + 1 in named}
    source, report_f, report_z = report_damping(properties)
    # inherent damping: Table 2.1's identified damping of the paired modes, 0.1 % for the others (§2.2.1)
    inherent_of = {int(r["index"]): float(r["id_damping_pct"]) for r in reference_modes(definition)
                   if "id_damping_pct" in r}
    modes = []
    for k, (row, named) in enumerate(zip(result.rows, table)):
        entry = {"index": row["index"], "band": row["band"], "number": row["number"], "freq_hz": row["freq_hz"],
                 "added_damping_pct": row["added_damping_pct"], "damper_share_pct": row["damper_share_pct"],
                 "exact_damping_pct": None if ex is None else float(ex.damping_pct[k]),
                 "exact_freq_hz": None if ex is None else float(ex.freq_hz[k]),
                 "exact_resolved": None if ex is None else bool(ex.resolved[k]),
                 "description": named["description"]}
        m = matches.get(row["index"])
        inherent = inherent_of.get(m.index, DEFAULT_INHERENT_PCT) if m is not None else DEFAULT_INHERENT_PCT
        entry["inherent_damping_pct"] = inherent
        entry["total_damping_pct"] = inherent + row["added_damping_pct"]
        if m is not None and m.index <= len(report_f):
            entry["report"] = {"index": m.index, "description": m.description, "freq_hz": report_f[m.index - 1],
                               "added_damping_pct": report_z[m.index - 1]}
        modes.append(entry)
    out = {"model": definition.name, "layout": damper_layout.name, "dampers": len(damper_layout.members),
           "dampers_by_type": damper_layout.count_by_type(), "properties": props.name, "report_source": source,
           "modes": modes}
    if groups:
        out["groups"] = {}
        for mode in groups:
            if mode > len(result.rows):
                from cemsim.errors import CemsimError

                raise CemsimError(f"--groups: there are {len(result.rows)} system modes, no mode {mode}")
            g = result.shares(mode, "group")
            b = result.shares(mode, "bay")
            row = result.rows[mode - 1]
            energy = result.solution_of(row).modes.element_energy()
            j = row["band_mode"]
            total = float(energy.total[:, j].sum())
            out["groups"][str(mode)] = {
                "geometric_pct": 100.0 * float(energy.geometric[:, j].sum()) / total if total else 0.0,
                "groups": dict(sorted(((k, v) for k, v in g.items() if v > 0.005), key=lambda kv: -kv[1])),
                "bays": dict(sorted(((f"{k[0]}, bay {k[1]}", v) for k, v in b.items() if v > 0.005 and k[1] >= 0),
                                    key=lambda kv: -kv[1]))}
    return out
