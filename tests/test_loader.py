"""The model-file loader: every kind of bad input is a ModelFileError naming the file and the key;
ill-posed structures are StructureErrors; the CEM model's element numbering (Tables 4.6 / F.1).
"""

import numpy as np
import pytest
from conftest import BAY_CLASSES, STANDARD_GRAVITY, build, single_bay_dict

from cemsim.errors import ModelFileError, StructureError
from cemsim.modal import solve_modes
from cemsim.structure import load_model, model_from_dict

FILE = "loader_test.toml"


def valid_model():
    """A small model that uses every table of the schema (in inches, pounds)."""
    section = {
        "longeron": {"first_id": 1, "last_id": 8, "class": "strut", "group": "Longerons"},
        "batten": {"first_id": 11, "last_id": 22, "class": "strut", "group": "Battens"},
        "batten_diagonal": {"first_id": 31, "last_id": 33, "class": "diagonal", "group": "Batten Diagonals"},
        "updown_diagonal": {
            "first_id": 41,
            "last_id": 44,
            "class": "diagonal",
            "group": "Top,Bottom Diagonals",
        },
        "side_diagonal": {"first_id": 51, "last_id": 54, "class": "diagonal", "group": "Side Diagonals"},
    }
    return {
        "model": {
            "name": "loader_base",
            "description": "every table once",
            "units": {"length": "in", "force": "lbf", "mass": "lb"},
            "gravity": {"value": 386.089, "source": "report: standard gravity"},
        },
        "parameters": {
            "k_strut": {"value": 264000.0, "source": "report App. I", "bounds": [1e5, 5e5]},
            "m_strut": {"value": 0.3, "source": "assumed: aluminium strut"},
        },
        "member_class": {
            "strut": {"stiffness": "$k_strut", "mass": "$m_strut"},
            "diagonal": {"stiffness": "$k_strut", "stiffness_factor": 0.7071, "linear_density": 0.03},
        },
        "node": [{"name": "hook", "xyz": [10.0, 0.0, 40.0], "mass": 1.0}],
        "truss": [
            {
                "name": "t",
                "origin": [0.0, 0.0, 0.0],
                "axis": [1.0, 0.0, 0.0],
                "up": [0.0, 0.0, 1.0],
                "bay_length": 10.0,
                "width": 10.0,
                "bays": 2,
                "node_mass": 0.5,
                "section": [section],
            }
        ],
        "member": [{"id": 100, "group": "Extra", "class": "strut", "nodes": ["t.0.0", "t.2.2"]}],
        "lumped_mass": [{"node": "t.1.0", "mass": 2.0, "name": "box"}],
        "payload": [
            {
                "name": "plate",
                "mass": 10.0,
                "inertia": [100.0, 100.0, 100.0],
                "attach": ["t.0.0", "t.0.1", "t.0.2", "t.0.3"],
                "attach_stiffness": 1e6,
            }
        ],
        "cable": [
            {
                "name": "c",
                "node": "t.2.3",
                "length": 100.0,
                "elements": 3,
                "stiffness": 3000.0,
                "mass": 1.0,
                "group": "Cables",
                "first_id": 200,
                "device": {"id": 210, "stiffness": 2.0, "lateral_stiffness": 1e6, "mass": 2.0},
            }
        ],
        "ground_spring": [{"id": 300, "node": "t.0.0", "stiffness": [1e3, 1e3, 1e3]}],
        "thruster": [{"index": 1, "node": "t.2.0", "direction": [0.0, 0.0, 1.0]}],
        "accelerometer": [
            {"index": 1, "node": "t.2.0", "direction": [0.0, 0.0, 1.0], "mount_angle_deg": 90.0}
        ],
        "extras": {"note": "free-form"},
    }


def test_valid_model_loads():
    d = model_from_dict(valid_model(), file=FILE)
    assert len(d.members) == 8 + 12 + 3 + 4 + 4 + 1 + 3
    assert len(d.node_names) == 1 + 12 + 3
    assert d.parameters["k_strut"].bounds == (1e5, 5e5)
    # each parameter knows what the model uses it as, and its unit in the file's system
    assert (d.parameters["k_strut"].dimension, d.parameters["k_strut"].unit) == ("stiffness", "lbf/in")
    assert (d.parameters["m_strut"].dimension, d.parameters["m_strut"].unit) == ("mass", "lb")
    # inch/pound file converted to SI: 264 kip/in node to node
    strut = next(m for m in d.members if m.id == 1)
    assert strut.stiffness == pytest.approx(264000.0 * 4.4482216152605 / 0.0254, rel=1e-12)
    assert d.gravity == pytest.approx(386.089 * 0.0254, rel=1e-12)
    assert d.provenance["model.gravity"] == "report: standard gravity"


def test_a_parameter_with_provenance_is_checked_and_a_direction_does_not_fix_its_dimension():
    raw = valid_model()
    raw["member_class"]["strut"]["mass"] = {"value": "$k_strut", "source": "assumed: a mistake"}
    with pytest.raises(ModelFileError, match="used with dimension 'mass' here and 'stiffness'"):
        model_from_dict(raw, file=FILE)
    raw = valid_model()
    raw["parameters"]["L"] = {"value": 10.0, "source": "assumed: bay length"}
    raw["truss"][0]["bay_length"] = "$L"
    raw["truss"][0]["axis"] = ["$L", 0.0, 0.0]  # a direction: a ratio of lengths, any scale
    assert model_from_dict(raw, file=FILE).parameters["L"].unit == "in"


# ------------------------------------------------------------------------------------------------
# Each kind of bad input -> ModelFileError naming the key
# ------------------------------------------------------------------------------------------------
def _set(path, value):
    def change(d):
        *head, last = path
        target = d
        for p in head:
            target = target[p]
        target[last] = value

    return change


def _delete(path):
    def change(d):
        *head, last = path
        target = d
        for p in head:
            target = target[p]
        del target[last]

    return change


def _both(*changes):
    def change(d):
        for c in changes:
            c(d)

    return change


def _append(path, item):
    def change(d):
        target = d
        for p in path:
            target = target[p]
        target.append(item)

    return change


SEC = ("truss", 0, "section", 0)

BAD_INPUTS = {
    # unknown keys
    "unknown top-level key": (_set(("bogus",), 1), "bogus"),
    "unknown key in model": (_set(("model", "nmae"), "x"), "model.nmae"),
    "unknown key in units": (_set(("model", "units", "time"), "s"), "model.units.time"),
    "unknown key in parameter": (_set(("parameters", "k_strut", "unit"), "lb/in"), "parameters.k_strut.unit"),
    "unknown key in member class": (
        _set(("member_class", "strut", "stifness"), 1.0),
        "member_class.strut.stifness",
    ),
    "unknown key in truss": (_set(("truss", 0, "bay_lenght"), 10.0), "truss[0].bay_lenght"),
    "unknown key in section": (_set(SEC + ("longeronn",), {}), "truss[0].section[0].longeronn"),
    "unknown key in section member": (
        _set(SEC + ("longeron", "klass"), "strut"),
        "truss[0].section[0].longeron.klass",
    ),
    "unknown key in node": (_set(("node", 0, "weight"), 1.0), "node[0].weight"),
    "unknown key in member": (_set(("member", 0, "bays"), 1), "member[0].bays"),
    "unknown key in cable": (_set(("cable", 0, "tension"), 1.0), "cable[0].tension"),
    "unknown key in device": (_set(("cable", 0, "device", "lateral"), 1.0), "cable[0].device.lateral"),
    "unknown key in payload": (_set(("payload", 0, "cog"), [0, 0, 0]), "payload[0].cog"),
    "unknown key in ground spring": (_set(("ground_spring", 0, "k"), 1.0), "ground_spring[0].k"),
    "unknown key in thruster": (_set(("thruster", 0, "gain"), 1.0), "thruster[0].gain"),
    "unknown key in provenance number": (
        _set(("truss", 0, "width"), {"value": 10.0, "source": "x", "unit": "in"}),
        "truss[0].width",
    ),
    # missing keys
    "missing model table": (_delete(("model",)), "model"),
    "missing model name": (_delete(("model", "name")), "model.name"),
    "missing bay_length": (_delete(("truss", 0, "bay_length")), "truss[0].bay_length"),
    "missing section": (_delete(("truss", 0, "section")), "truss[0].section"),
    "missing member class": (_delete(("member", 0, "class")), "member[0].class"),
    "missing member nodes": (_delete(("member", 0, "nodes")), "member[0].nodes"),
    "missing cable device": (_delete(("cable", 0, "device")), "cable[0].device"),
    "missing payload mass": (_delete(("payload", 0, "mass")), "payload[0].mass"),
    "missing parameter value": (_delete(("parameters", "m_strut", "value")), "parameters.m_strut.value"),
    "missing provenance source": (_set(("truss", 0, "width"), {"value": 10.0}), "truss[0].width"),
    "member class without stiffness": (_delete(("member_class", "strut", "stiffness")), "member_class.strut"),
    "member class without mass": (_delete(("member_class", "strut", "mass")), "member_class.strut"),
    # non-physical values
    "zero member stiffness": (
        _set(("member_class", "strut", "stiffness"), 0.0),
        "member_class.strut.stiffness",
    ),
    "negative member mass": (_set(("member_class", "strut", "mass"), -0.1), "member_class.strut.mass"),
    "negative parameter used as stiffness": (
        _both(_delete(("parameters", "k_strut", "bounds")), _set(("parameters", "k_strut", "value"), -1.0)),
        "member_class.strut.stiffness",
    ),
    "parameter value outside its bounds": (
        _set(("parameters", "k_strut", "value"), 6e5),
        "parameters.k_strut.value",
    ),
    "negative stiffness factor": (
        _set(("member_class", "diagonal", "stiffness_factor"), -0.5),
        "member_class.diagonal.stiffness_factor",
    ),
    "zero linear density": (
        _set(("member_class", "diagonal", "linear_density"), 0.0),
        "member_class.diagonal.linear_density",
    ),
    "negative node mass": (_set(("node", 0, "mass"), -1.0), "node[0].mass"),
    "negative truss node mass": (_set(("truss", 0, "node_mass"), -0.5), "truss[0].node_mass"),
    "zero bay length": (_set(("truss", 0, "bay_length"), 0.0), "truss[0].bay_length"),
    "zero bays": (_set(("truss", 0, "bays"), 0), "truss[0].bays"),
    "zero lumped mass": (_set(("lumped_mass", 0, "mass"), 0.0), "lumped_mass[0].mass"),
    "zero payload mass": (_set(("payload", 0, "mass"), 0.0), "payload[0].mass"),
    "indefinite payload inertia": (
        _set(("payload", 0, "inertia"), [100.0, -1.0, 100.0]),
        "payload[0].inertia",
    ),
    "zero attach stiffness": (_set(("payload", 0, "attach_stiffness"), 0.0), "payload[0].attach_stiffness"),
    "zero cable mass": (_set(("cable", 0, "mass"), 0.0), "cable[0].mass"),
    "negative cable stiffness": (_set(("cable", 0, "stiffness"), -3000.0), "cable[0].stiffness"),
    "negative cable length": (_set(("cable", 0, "length"), -100.0), "cable[0].length"),
    "zero device stiffness": (_set(("cable", 0, "device", "stiffness"), 0.0), "cable[0].device.stiffness"),
    "zero device mass": (_set(("cable", 0, "device", "mass"), 0.0), "cable[0].device.mass"),
    "zero ground spring": (
        _set(("ground_spring", 0, "stiffness"), [0.0, 0.0, 0.0]),
        "ground_spring[0].stiffness",
    ),
    "negative ground spring": (
        _set(("ground_spring", 0, "stiffness"), [-1.0, 1.0, 1.0]),
        "ground_spring[0].stiffness",
    ),
    "negative gravity": (_set(("model", "gravity"), -386.0), "model.gravity"),
    "infinite number": (_set(("truss", 0, "width"), float("inf")), "truss[0].width"),
    "number as text": (_set(("truss", 0, "width"), "ten"), "truss[0].width"),
    "boolean as number": (_set(("truss", 0, "width"), True), "truss[0].width"),
    "vector of two": (_set(("truss", 0, "origin"), [0.0, 0.0]), "truss[0].origin"),
    "zero direction": (_set(("thruster", 0, "direction"), [0.0, 0.0, 0.0]), "thruster[0].direction"),
    "mount angle disagrees with the direction": (
        _set(("accelerometer", 0, "mount_angle_deg"), 0.0),  # a vertical axis is at 90 deg
        "accelerometer[0].mount_angle_deg",
    ),
    "up not perpendicular to axis": (_set(("truss", 0, "up"), [1.0, 0.0, 1.0]), "truss[0].up"),
    "tube id >= od": (
        _set(
            ("member_class", "tube"),
            {"section": {"tube_od": 1.0, "tube_id": 1.0, "modulus": 1e7, "end_stiffness": 1e6}, "mass": 0.3},
        ),
        "member_class.tube.section.tube_id",
    ),
    # unknown nodes
    "member to unknown node": (_set(("member", 0, "nodes"), ["t.0.0", "nowhere"]), "member[0].nodes"),
    "cable from unknown node": (_set(("cable", 0, "node"), "nowhere"), "cable[0].node"),
    "payload on unknown node": (_set(("payload", 0, "attach"), ["t.0.0", "nowhere"]), "payload[0].attach"),
    "lumped mass on unknown node": (_set(("lumped_mass", 0, "node"), "nowhere"), "lumped_mass[0].node"),
    "ground spring on unknown node": (_set(("ground_spring", 0, "node"), "nowhere"), "ground_spring[0].node"),
    "thruster on unknown node": (_set(("thruster", 0, "node"), "nowhere"), "thruster[0].node"),
    "accelerometer on unknown node": (_set(("accelerometer", 0, "node"), "nowhere"), "accelerometer[0].node"),
    "unknown member class": (_set(("member", 0, "class"), "beam"), "member[0].class"),
    "unknown member class in a generator": (
        _set(SEC + ("longeron", "class"), "beam"),
        "truss[0].section[0].longeron.class",
    ),
    # duplicates
    "member id used by a longeron": (_set(("member", 0, "id"), 1), "member[0].id"),
    "ground spring id used by a member": (_set(("ground_spring", 0, "id"), 100), "ground_spring[0].id"),
    "device id used by a batten": (_set(("cable", 0, "device", "id"), 11), "cable[0].device.id"),
    "cable id used by a member": (
        _set(("cable", 0, "first_id"), 99),
        "cable[0].first_id",
    ),  # 99..101 hits 100
    "overlapping generator ids": (
        _set(SEC + ("batten", "first_id"), 5),
        "truss[0].section[0].batten.first_id",
    ),
    "member duplicating a longeron": (_set(("member", 0, "nodes"), ["t.0.0", "t.1.0"]), "member[0]."),
    "member from a node to itself": (_set(("member", 0, "nodes"), ["t.0.0", "t.0.0"]), "member[0]."),
    "duplicate thruster index": (
        _append(("thruster",), {"index": 1, "node": "t.2.1", "direction": [0, 1, 0]}),
        "thruster[1].index",
    ),
    "duplicate node name": (
        _append(("node",), {"name": "hook", "xyz": [0.0, 0.0, 80.0], "mass": 1.0}),
        "node[1].name",
    ),
    "node name taken by the truss": (
        _append(("node",), {"name": "t.0.0", "xyz": [0.0, 0.0, 80.0], "mass": 1.0}),
        "truss[0].name",
    ),
    "node name taken by the cable": (
        _append(("node",), {"name": "c.1", "xyz": [0.0, 0.0, 80.0], "mass": 1.0}),
        "cable[0].name",
    ),
    # parameters
    "undeclared parameter": (_set(("member_class", "strut", "mass"), "$m_nope"), "member_class.strut.mass"),
    "one parameter used as a stiffness and as a mass": (
        _set(("member_class", "strut", "mass"), "$k_strut"), "member_class.strut.mass"),
    "parameter reference without $": (
        _set(("member_class", "strut", "mass"), "m_strut"),
        "member_class.strut.mass",
    ),
    "parameter without source": (_delete(("parameters", "m_strut", "source")), "parameters.m_strut.source"),
    "parameter with invented source": (
        _set(("parameters", "m_strut", "source"), "my guess"),
        "parameters.m_strut.source",
    ),
    "parameter value not a number": (
        _set(("parameters", "m_strut", "value"), "0.3"),
        "parameters.m_strut.value",
    ),
    "reversed bounds": (_set(("parameters", "k_strut", "bounds"), [5e5, 1e5]), "parameters.k_strut.bounds"),
    "equal bounds": (_set(("parameters", "k_strut", "bounds"), [1e5, 1e5]), "parameters.k_strut.bounds"),
    "one bound": (_set(("parameters", "k_strut", "bounds"), [1e5]), "parameters.k_strut.bounds"),
    "bounds not numbers": (
        _set(("parameters", "k_strut", "bounds"), ["low", "high"]),
        "parameters.k_strut.bounds",
    ),
    "parameters not a table": (_set(("parameters",), 5), "parameters"),
    "member_class not a table": (_set(("member_class",), ["strut"]), "member_class"),
    "parameter not a table": (_set(("parameters", "m_strut"), 0.3), "parameters.m_strut"),
    # units
    "unknown length unit": (_set(("model", "units", "length"), "furlong"), "model.units"),
    "unknown force unit": (_set(("model", "units", "force"), "pound"), "model.units"),
    "unknown mass unit": (_set(("model", "units", "mass"), "stone"), "model.units"),
    # generator numbering and ranges
    "last_id mismatch": (_set(SEC + ("longeron", "last_id"), 9), "truss[0].section[0].longeron.last_id"),
    "section bays outside truss": (_set(SEC + ("bays",), [1, 3]), "truss[0].section[0].bays"),
    "batten frames outside truss": (
        _set(SEC + ("batten", "frames"), [0, 3]),
        "truss[0].section[0].batten.frames",
    ),
    "bad cells": (_set(("truss", 0, "cells"), [0, 1]), "truss[0].cells"),
    "payload inertia no rigid body has": (_set(("payload", 0, "inertia"), [1.0, 1.0, 1e6]), "payload[0].inertia"),
    "units length not a string": (_set(("model", "units", "length"), 3), "model.units.length"),
    # [extras] tables the later stages read
    "reference mode at 0 Hz": (
        _set(("extras", "reference_modes"), [{"index": 7, "description": "First Torsion", "freq_hz": 0.0}]),
        "extras.reference_modes[0].freq_hz",
    ),
    "reference mode frequency a string": (
        _set(("extras", "reference_modes"), [{"index": 7, "description": "First Torsion", "freq_hz": "x"}]),
        "extras.reference_modes[0].freq_hz",
    ),
    "reference mode listed twice": (
        _set(("extras", "reference_modes"), [{"index": 7, "description": "a", "freq_hz": 1.7},
                                             {"index": 7, "description": "b", "freq_hz": 2.4}]),
        "extras.reference_modes[1].index",
    ),
    "unknown key in a reference mode": (
        _set(("extras", "reference_modes"), [{"index": 7, "description": "a", "freq_hz": 1.7, "bogus": 1}]),
        "extras.reference_modes[0].bogus",
    ),
    "identified damping above 100 %": (
        _set(("extras", "reference_modes"), [{"index": 7, "description": "a", "freq_hz": 1.7, "id_damping_pct": 500}]),
        "extras.reference_modes[0].id_damping_pct",
    ),
    "energy target in an unknown group": (
        _set(("extras", "energy_targets"), [{"mode": 10, "group": "Nope", "percent": 62.0}]),
        "extras.energy_targets[0].group",
    ),
    "negative energy share": (
        _set(("extras", "energy_targets"), [{"mode": 10, "group": "Longerons", "percent": -62.0}]),
        "extras.energy_targets[0].percent",
    ),
    "LOS ratio target of an unknown output": (
        _set(("extras", "los_ratio_targets"), [{"output": "oss3y", "reference": "oss1x", "ratio": 0.4}]),
        "extras.los_ratio_targets[0].output",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_rejected_naming_the_key(case):
    change, key = BAD_INPUTS[case]
    raw = valid_model()
    change(raw)
    with pytest.raises(ModelFileError) as info:
        model_from_dict(raw, file=FILE)
    message = str(info.value)
    assert message.startswith(f"{FILE}: ") and message.count(FILE) == 1, message
    assert key in message, message
    assert info.value.file == FILE


@pytest.mark.parametrize(
    "case, word",
    [
        ("unknown length unit", "furlong"),
        ("undeclared parameter", "$m_nope"),
        ("member to unknown node", "nowhere"),
        ("unknown member class", "beam"),
        ("unknown top-level key", "unknown key"),
    ],
)
def test_message_names_the_offending_value(case, word):
    change, _ = BAD_INPUTS[case]
    raw = valid_model()
    change(raw)
    with pytest.raises(ModelFileError) as info:
        model_from_dict(raw, file=FILE)
    assert word in str(info.value)


def test_stations_are_numbered_and_the_mount_angle_follows_the_direction():
    raw = valid_model()
    raw["accelerometer"] = [{"index": 2, "node": "t.2.1", "direction": [0.0, 0.6, 0.8]},
                            {"index": 1, "node": "t.2.0", "direction": [0.0, 1.0, 0.0], "mount_angle_deg": 0.0}]
    d = model_from_dict(raw, file=FILE)
    assert [a.index for a in d.accelerometers] == [1, 2]  # index order, whatever the file order
    assert d.accelerometers[1].mount_angle_deg == pytest.approx(np.degrees(np.arcsin(0.8)), abs=1e-9)


def test_model_without_nodes_is_rejected():
    raw = {"model": {"name": "empty"}}
    with pytest.raises(ModelFileError, match="no nodes"):
        model_from_dict(raw, file=FILE)


# ------------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------------
def test_invalid_toml_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[model\nname = "x"\n', encoding="utf-8")
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    assert str(path) in str(info.value)
    assert "invalid TOML" in str(info.value)


def test_missing_file(tmp_path):
    path = tmp_path / "missing.toml"
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    assert str(path) in str(info.value)


def test_unknown_model_name():
    with pytest.raises(ModelFileError) as info:
        load_model("no_such_model_anywhere")
    assert "no_such_model_anywhere" in str(info.value)
    assert "cem_phase2" in str(info.value)  # the message lists the shipped models


def test_file_error_names_the_file_and_key(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(
        '[model]\nname = "x"\ngravty = 0.0\n[[node]]\nname = "a"\nxyz = [0, 0, 0]\nmass = 1.0\n',
        encoding="utf-8",
    )
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    assert str(info.value).startswith(f"{path}: model.gravty: unknown key")


def test_toml_file_and_dict_load_the_same(tmp_path):
    from conftest import FREE_TRUSS_TOML, free_truss_dict

    path = tmp_path / "free.toml"
    path.write_text(FREE_TRUSS_TOML, encoding="utf-8")
    a, b = load_model(path), model_from_dict(free_truss_dict(), file=str(path))
    assert a.node_names == b.node_names and a.members == b.members
    np.testing.assert_array_equal(a.node_xyz, b.node_xyz)


# ------------------------------------------------------------------------------------------------
# Ill-posed structures
# ------------------------------------------------------------------------------------------------
def _bay_with_arm(gravity):
    """A clamped bay with one extra node on a single horizontal strut (a mechanism)."""
    # ground springs 1e4 x the struts: clamped, and inside the static solver's round-off range
    raw = single_bay_dict({kind: 1e6 for kind in BAY_CLASSES}, gravity=gravity, ground_stiffness=1e10)
    raw["node"] = [{"name": "tip", "xyz": [1.5, 0.5, 0.5], "mass": 1.0}]
    raw["member_class"]["arm"] = {"stiffness": 1e6, "mass": 0.01}
    raw["member"] = [{"id": 900, "group": "Arm", "class": "arm", "nodes": ["bay.1.2", "tip"]}]
    return raw


@pytest.mark.parametrize("gravity", [STANDARD_GRAVITY, 0.0])
def test_supported_mechanism_is_a_structure_error(gravity):
    raw = _bay_with_arm(gravity)
    with pytest.raises(StructureError):
        solve_modes(build(raw, "mechanism"), fmax=1e4)
    # without the arm the same model is fine
    del raw["node"], raw["member"]
    modes = solve_modes(build(raw, "bay"), fmax=1e4)
    assert modes.freq_hz[0] > 1.0


def test_gravity_without_support_is_a_structure_error():
    raw = single_bay_dict({kind: 1e6 for kind in BAY_CLASSES}, gravity=STANDARD_GRAVITY)
    del raw["ground_spring"]
    with pytest.raises(StructureError, match="no cables or ground springs"):
        build(raw, "unsupported")


def test_massless_node_is_a_structure_error():
    raw = single_bay_dict({kind: 1e6 for kind in BAY_CLASSES})
    raw["node"] = [{"name": "ghost", "xyz": [3.0, 3.0, 3.0]}]
    with pytest.raises(StructureError, match="ghost"):
        build(raw, "ghost")


# ------------------------------------------------------------------------------------------------
# CEM element numbering (a few ids of Table F.1; the full numbering is tested elsewhere)
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cem_members():
    return {m.id: m for m in load_model().members}


@pytest.mark.parametrize(
    "member_id, group, bay",
    [
        (45, "Main Truss,20 Bays,Longerons", 12),
        (678, "Main Truss,42 Bays,Top,Bottom Diagonals", 38),
        (716, "Main Truss,20 Bays,Side Diagonals", 15),
        (806, "Main Truss,42 Bays,Side Diagonals", 40),
        (812, "Laser Tower Truss Longerons", 1),
        (955, "Reflector Truss Longerons", 1),
    ],
)
def test_cem_member_numbering(cem_members, member_id, group, bay):
    member = cem_members[member_id]
    assert (member.group, member.bay) == (group, bay)


def test_cem_member_kinds_match_groups():
    d = load_model()  # (unique ids: the loader rejects duplicates, BAD_INPUTS above)
    for m in d.members:
        if m.kind == "longeron":
            assert "Longerons" in m.group
        if m.kind == "cable":
            assert "Cables" in m.group
    # longerons of the main truss: 4 per bay, 62 bays
    assert sum(m.kind == "longeron" and m.group.startswith("Main Truss") for m in d.members) == 4 * 62
