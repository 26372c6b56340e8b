"""The CEM Phase 2 model: element numbering of the report and calibration acceptance (issue 3).

The id ranges below are copied from the report (Tables 4.6, F.1 and 4.9); the frequencies from
Table 2.1 (FEM column, model P2032993) and the group shares from Table 4.7.
"""

import numpy as np
import pytest

from cemsim.modal import solve_modes
from cemsim.reference import match_modes, reference_modes
from cemsim.structure import build_structure, load_model

# Table 4.6: (group, first id, last id) of the groups cemsim models as members
TABLE_4_6 = [
    ("Main Truss,20 Bays,Longerons", 1, 80),
    ("Main Truss,42 Bays,Longerons", 81, 248),
    ("Main Truss,20 Bays,Battens", 249, 332),
    ("Main Truss,42 Bays,Battens", 333, 500),
    ("Main Truss,20 Bays,Batten Diagonals", 501, 521),
    ("Main Truss,42 Bays,Batten Diagonals", 522, 563),
    ("Main Truss,20 Bays,Top,Bottom Diagonals", 564, 603),
    ("Main Truss,42 Bays,Top,Bottom Diagonals", 604, 687),
    ("Main Truss,20 Bays,Side Diagonals", 690, 727),
    ("Main Truss,42 Bays,Side Diagonals", 728, 811),
    ("Laser Tower Truss Longerons", 812, 855),
    ("Laser Tower Truss Battens", 856, 899),
    ("Laser Tower Truss Batten Diagonals", 900, 909),
    ("Laser Tower Truss Front,Back Diagonals", 911, 932),
    ("Laser Tower Truss Side Diagonals", 933, 954),
    ("Reflector Truss Longerons", 955, 970),
    ("Reflector Truss Battens", 971, 986),
    ("Reflector Truss Batten Diagonals", 987, 990),
    ("Reflector Truss Side Diagonals", 991, 996),
    ("Reflector Truss Front,Back Diagonals", 999, 1004),
    ("Front Suspension Truss Longerons +Y", 1007, 1036),
    ("Front Suspension Truss Longerons -Y", 1037, 1066),
    ("Front Suspension Truss Battens +Y", 1072, 1106),
    ("Front Suspension Truss Battens -Y", 1112, 1146),
    ("Front Suspension Truss Batten Diagonals +Y", 1167, 1176),
    ("Front Suspension Truss Batten Diagonals -Y", 1177, 1186),
    ("Front Suspension Truss Front,Back Diagonals +Y", 1187, 1201),
    ("Front Suspension Truss Front,Back Diagonals -Y", 1207, 1221),
    ("Front Suspension Truss Top,Bottom Diagonals +Y", 1227, 1246),
    ("Front Suspension Truss Top,Bottom Diagonals -Y", 1247, 1266),
    ("Back Suspension Truss Longerons +Y", 1267, 1296),
    ("Back Suspension Truss Longerons -Y", 1307, 1336),
    ("Back Suspension Truss Battens +Y", 1347, 1381),
    ("Back Suspension Truss Battens -Y", 1387, 1421),
    ("Back Suspension Truss Batten Diagonals +Y", 1427, 1436),
    ("Back Suspension Truss Batten Diagonals -Y", 1437, 1446),
    ("Back Suspension Truss Front,Back Diagonals +Y", 1447, 1461),
    ("Back Suspension Truss Front,Back Diagonals -Y", 1467, 1481),
    ("Back Suspension Truss Top,Bottom Diagonals +Y", 1487, 1506),
    ("Back Suspension Truss Top,Bottom Diagonals -Y", 1507, 1526),
    ("Front Suspension Cables", 1551, 1557),
    ("Front Suspension Cables", 1561, 1567),
    ("Back Suspension Cables", 1571, 1577),
    ("Back Suspension Cables", 1581, 1587),
]

# Table F.1: per-bay ranges, given in the table as (set, first, last); the rule of each block
F1_BLOCKS = [
    # (group, bays, first id of bay 1, ids per bay)
    ("Main Truss,20 Bays,Longerons", range(1, 21), 1, 4),
    ("Main Truss,42 Bays,Longerons", range(1, 43), 81, 4),
    ("Main Truss,42 Bays,Top,Bottom Diagonals", range(1, 43), 604, 2),
    ("Main Truss,20 Bays,Side Diagonals", range(2, 21), 690 - 2, 2),  # F.1: bay 2 = 690-691
    ("Main Truss,42 Bays,Side Diagonals", range(1, 43), 728, 2),
    ("Laser Tower Truss Longerons", range(1, 12), 812, 4),
    ("Reflector Truss Longerons", range(1, 5), 955, 4),
]

# Table 4.9: damper locations (first, last, group, bay)
TABLE_4_9 = [
    (45, 48, "Main Truss,20 Bays,Longerons", 12),
    (49, 52, "Main Truss,20 Bays,Longerons", 13),
    (53, 56, "Main Truss,20 Bays,Longerons", 14),
    (57, 60, "Main Truss,20 Bays,Longerons", 15),
    (61, 64, "Main Truss,20 Bays,Longerons", 16),
    (65, 68, "Main Truss,20 Bays,Longerons", 17),
    (69, 72, "Main Truss,20 Bays,Longerons", 18),
    (73, 76, "Main Truss,20 Bays,Longerons", 19),
    (678, 679, "Main Truss,42 Bays,Top,Bottom Diagonals", 38),
    (680, 681, "Main Truss,42 Bays,Top,Bottom Diagonals", 39),
    (682, 683, "Main Truss,42 Bays,Top,Bottom Diagonals", 40),
    (716, 717, "Main Truss,20 Bays,Side Diagonals", 15),
    (718, 719, "Main Truss,20 Bays,Side Diagonals", 16),
    (806, 807, "Main Truss,42 Bays,Side Diagonals", 40),
    (808, 809, "Main Truss,42 Bays,Side Diagonals", 41),
    (810, 811, "Main Truss,42 Bays,Side Diagonals", 42),
    (812, 815, "Laser Tower Truss Longerons", 1),
    (816, 819, "Laser Tower Truss Longerons", 2),
    (955, 958, "Reflector Truss Longerons", 1),
]

# Table 4.7 (percent elastic strain energy), the groups the issue names for modes 10, 11, 20
LARGEST_GROUP = {
    10: "Main Truss,42 Bays,Longerons",
    11: "Main Truss,42 Bays,Longerons",
    20: "Laser Tower Truss Longerons",
}


@pytest.fixture(scope="module")
def definition():
    return load_model()


@pytest.fixture(scope="module")
def members(definition):
    return {m.id: m for m in definition.members}


@pytest.fixture(scope="module")
def cem():
    definition = load_model()
    structure = build_structure(definition)
    modes = solve_modes(structure)
    matches = {m.index: m for m in match_modes(modes.table(), reference_modes(definition))}
    return structure, modes, matches


@pytest.mark.parametrize("group, first, last", TABLE_4_6, ids=[f"{g} {a}-{b}" for g, a, b in TABLE_4_6])
def test_table_4_6_group_ranges(members, group, first, last):
    for i in range(first, last + 1):
        assert i in members, f"element {i} of {group} missing"
        assert members[i].group == group, f"element {i}: {members[i].group!r} is not {group!r}"


def test_every_table_4_6_group_has_exactly_its_ids(members):
    for group in {g for g, _, _ in TABLE_4_6}:
        want = set()
        for g, a, b in TABLE_4_6:
            if g == group:
                want |= set(range(a, b + 1))
        have = {i for i, m in members.items() if m.group == group}
        extra = have - want
        # the one deliberate extension: bay 1's side diagonals of the 20-bay section take the free ids 688-689
        assert extra <= {688, 689}, f"{group}: ids not in Table 4.6: {sorted(extra)}"
        assert want <= have


@pytest.mark.parametrize("group, bays, first, per_bay", F1_BLOCKS, ids=[b[0] for b in F1_BLOCKS])
def test_table_f1_bay_numbering(members, group, bays, first, per_bay):
    for bay in bays:
        for i in range(first + per_bay * (bay - 1), first + per_bay * bay):
            assert members[i].group == group
            assert members[i].bay == bay, f"element {i}: bay {members[i].bay}, Table F.1 says {bay}"


@pytest.mark.parametrize("first, last, group, bay", TABLE_4_9, ids=[f"{a}-{b}" for a, b, _, _ in TABLE_4_9])
def test_table_4_9_damper_locations_name_the_right_struts(members, first, last, group, bay):
    for i in range(first, last + 1):
        m = members[i]
        assert (m.group, m.bay) == (group, bay)
        assert m.kind != "cable"


def test_laser_tower_longerons_have_the_report_stiffness(members):
    # §4.3.4: nominal laser tower longerons 175000 lb/in
    k = [members[i].stiffness for i in range(812, 856)]
    np.testing.assert_allclose(k, 175000.0 * 4.4482216152605 / 0.0254, rtol=1e-12)


def test_the_tuned_parameters_are_the_calibrated_ones(definition):
    # (the loader already requires a report/assumed/tuned/derived source and a value within the bounds)
    # a parameter with bounds is tuned by `cemsim calibrate --write`, which says so; no other is called tuned
    for p in definition.parameters.values():
        assert (p.bounds is not None) == p.source.startswith("tuned by cemsim calibrate"), (p.name, p.source)


# ---- calibration acceptance (Table 2.1, FEM column) -------------------------------------------
def _issue_tolerance_pct(index):
    """Issue 3's acceptance on Table 2.1's FEM column (written here: the model file's own tolerance_pct, which
    the calibration uses, must not loosen it): 15 % rigid body, 5 % modes 7-11, 10 % modes 20-23."""
    return 15.0 if index <= 6 else 5.0 if index <= 11 else 10.0


@pytest.mark.parametrize("index", range(1, 12))
def test_modes_1_to_11_in_order_within_tolerance(cem, index):
    _, _, matches = cem
    m = matches[index]
    assert m.by_name, f"report mode {index} ({m.description}) has no computed mode of that name"
    assert m.matched_index == index, f"{m.description} is mode {m.matched_index}, not {index}"
    assert m.tolerance_pct <= _issue_tolerance_pct(index)
    assert abs(m.error_pct) <= _issue_tolerance_pct(index), f"{m.description}: {m.error_pct:+.1f} %"


@pytest.mark.parametrize("index", [20, 21, 22, 23])
def test_modes_20_to_23_present_within_tolerance(cem, index):
    _, _, matches = cem
    m = matches[index]
    assert m.by_name, f"report mode {index} ({m.description}) has no computed mode of that name"
    assert m.tolerance_pct <= _issue_tolerance_pct(index)
    assert abs(m.error_pct) <= _issue_tolerance_pct(index), f"{m.description}: {m.error_pct:+.1f} %"


def test_number_of_modes_below_30_hz(cem):
    _, modes, _ = cem
    assert 50 <= len(modes) <= 80  # the report's model: 65


@pytest.mark.parametrize("report_mode", [10, 11, 20])
def test_largest_strain_energy_group_as_table_4_7(cem, report_mode):
    _, modes, matches = cem
    r = matches[report_mode].matched_index - 1
    shares = modes.element_energy().shares("group")
    largest = max(shares, key=lambda g: shares[g][r])
    assert largest == LARGEST_GROUP[report_mode]


def test_mode_20_side_diagonals_of_the_20_bay_section(cem):
    _, modes, matches = cem
    r = matches[20].matched_index - 1
    share = modes.element_energy().shares("group")["Main Truss,20 Bays,Side Diagonals"][r]
    assert share >= 15.0  # Table G.1: 24.6 % in the bay-16 pair alone
