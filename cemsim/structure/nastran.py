"""NASTRAN bulk data: a cemsim model written as a BDF deck, and a BDF deck read as a cemsim model (pyNastran).

The deck is written in the model file's units (``cem_phase2``: in, lbf, masses in lb with ``PARAM WTMASS`` =
lb / (lbf s^2/in), so that NASTRAN sees consistent mass), every number in NASTRAN's 16-character large field.
:func:`read_bdf` reads the same subset back into a :class:`~cemsim.structure.ModelDefinition`, so every command
runs on a deck (``--model FILE.bdf``); a cemsim deck read back gives the same modes (to ~1e-12 here).

Cards (written and read)
------------------------
``GRID``
    Truss nodes (basic system, ``PS=456``: cemsim's node balls have translations only), one grid at each rigid
    payload's centre of mass and, per payload attachment, an attachment point coincident with the truss node.
``CROD`` + ``PROD`` + ``MAT1``
    Axial members. cemsim's node-to-node stiffness k (end fittings included) is ``E A / L`` with the nominal
    length L and the member class's ``MAT1`` (a nominal modulus: 10.0e6 psi for struts, 29.0e6 psi for cable);
    ``A = k L / E`` is an equivalent area. The member's mass is ``NSM L`` (``RHO = 0``), lumped half to each
    end as NASTRAN's lumped mass matrix (the default, ``COUPMASS`` < 0) lumps it, as cemsim does. Read: also
    ``CONROD``, and ``MAT1 RHO`` (mass ``(RHO A + NSM) L``).
``CONM2``
    Lumped node masses (no inertia); each payload's mass and inertia at its centre-of-mass grid (NASTRAN's sign
    convention: ``I21 = -Ixy``; an offset ``X`` moves the centre of mass, read only).
``RBE2`` + ``CELAS2``
    Rigid payloads. cemsim attaches a rigid body to truss nodes by stiff penalty springs (a spring per global
    axis from the node to a point of the body). Written exactly: the body is the ``RBE2`` (CM 123456) from the
    centre-of-mass grid to the attachment points, each attachment point tied to its truss node by three
    ``CELAS2`` (components 1, 2, 3, k = the payload's ``attach_stiffness``). With ``rigid="rbe2"`` the ``RBE2``
    holds the truss nodes directly (NASTRAN's rigid element; no attachment flexibility: the gimbal posts' 40 kip/in
    is lost, so the modes differ). Read: an ``RBE2`` dependent grid that only ``CELAS`` springs tie to one truss
    node is an attachment point of that spring stiffness; a truss node that is itself dependent gets the penalty
    stiffness :data:`PENALTY_FACTOR` x the stiffest member.
``CELAS2`` (ground)
    Ground springs and the suspension devices (a grounded spring per component). Read: also ``CELAS1`` + ``PELAS``
    (``GE`` is ignored: cemsim's damping is modal or by its damper models).
``GRAV`` + ``LOAD``
    Gravity (along -z; cemsim solves the static equilibrium under it with exudyn before every analysis).
``SPC``/``SPC1``, ``GRID PS`` (read)
    Components 4-6 of truss grids are what cemsim's nodes lack anyway; components 1-3 become ground springs of
    :data:`PENALTY_FACTOR` x the stiffest member (cemsim has no constraint equations).
``PARAM WTMASS`` (also ``COUPMASS`` < 1, ``AUTOSPC``, ``GRDPNT``, ``POST``), ``EIGRL`` (read and ignored)

Any other card is refused by name and number (``CBAR 17``), as is a card outside this subset's use (a ``GRID``
in another coordinate system, ``CELAS`` between two truss grids, rotary inertia on a truss node...).

What bulk data does not hold, and how cemsim carries it
-------------------------------------------------------
Lines ``$cemsim KIND JSON`` (comments for NASTRAN; long records continue on ``$cemsim+`` lines) carry: the model's
name, description, units and ``[extras]`` (the report's reference modes and calibration targets); every grid's
node name and component; every member's group, bay, type, class, component and prestress; the payloads' names
and groups; the suspension cables (their elements carry the static tension cemsim finds under gravity; their
devices hold the nominal position, §2.1.2: the device springs are soft, and cemsim finds the load each carries
first, exudyn_system.py); and the thruster and accelerometer stations (``$cemsim thruster {"index": 1, "grid":
1, "direction": [0, 0, 1]}``: a user's deck gains stations by such lines). Lost: the declared parameters and
their provenance (calibrate and sensitivity need the TOML model file), and the member classes' sections.

The deck runs in NASTRAN SOL 103 (``EIGRL`` 0-30 Hz) without the cable preload; NASTRAN gets cemsim's pendulum and
cable modes only with the preload of a static gravity subcase with the devices held (``STATSUB(PRELOAD)``).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from cemsim.errors import CemsimError, ModelFileError
from cemsim.io.atomic import write_text
from cemsim.units import STANDARD_GRAVITY, UnitSystem, factor

__all__ = ["BDF_SUFFIXES", "PENALTY_FACTOR", "SUPPORTED_CARDS", "read_bdf", "write_bdf"]

#: File suffixes read as NASTRAN bulk data.
BDF_SUFFIXES = (".bdf", ".dat", ".nas", ".blk", ".bulk")

#: Cards :func:`read_bdf` reads (any other is refused by name and number).
SUPPORTED_CARDS = ("GRID", "CROD", "CONROD", "PROD", "MAT1", "CONM2", "RBE2", "CELAS1", "CELAS2", "PELAS", "GRAV",
                   "LOAD", "SPC", "SPC1", "SPCADD", "PARAM", "EIGRL", "ENDDATA")

#: PARAMs that :func:`read_bdf` accepts (WTMASS is used, the others do not change the structure cemsim builds).
_PARAMS = ("WTMASS", "COUPMASS", "AUTOSPC", "GRDPNT", "POST")

#: Penalty stiffness of a rigid link or constraint read from a deck: this factor times the model's stiffest member
#: (cemsim has no constraint equations; the modal error is of order 1 / factor).
PENALTY_FACTOR = 1.0e4

#: Nominal moduli (psi) of the equivalent rod sections written: aluminium struts, steel cable.
_MODULUS_PSI = {"cable": 29.0e6, "strut": 10.0e6}

# id ranges of the cards cemsim writes (NASTRAN ids have at most 8 digits)
_PAYLOAD_GRID, _ATTACH_GRID = 10_000_000, 20_000_000
_GROUND_SPRING, _DEVICE_SPRING, _ATTACH_SPRING = 30_000_000, 40_000_000, 50_000_000
_NODE_MASS, _PAYLOAD_MASS, _PAYLOAD_RBE2 = 60_000_000, 70_000_000, 80_000_000
_GRAV_SID, _LOAD_SID, _EIGRL_SID = 1, 2, 10


# ----------------------------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------------------------
def _record(kind, payload, ident=None):
    """``$cemsim`` comment lines of one record (JSON, continued on ``$cemsim+`` lines of at most 80 characters)."""
    text = json.dumps(payload, separators=(",", ":"), sort_keys=False)
    head = f"$cemsim {kind}" + ("" if ident is None else f" {ident}") + " "
    lines, width = [], 80
    first = width - len(head)
    lines.append(head + text[:first])
    rest = text[first:]
    while rest:
        lines.append("$cemsim+ " + rest[:width - 9])
        rest = rest[width - 9:]
    return "\n".join(lines) + "\n"


def _card(fields):
    from pyNastran.bdf.field_writer_16 import print_card_16

    return print_card_16(fields)


def write_bdf(model, path, *, rigid="springs"):
    """Write a model as NASTRAN bulk data (see the module docstring for the cards).

    Parameters
    ----------
    model : ModelDefinition, StructuralModel, str or path
        The model (a shipped model's name or a model file).
    path : str or Path
        The deck to write (``.bdf``, ``.dat``, ``.nas``, ``.blk`` or ``.bulk``).
    rigid : {"springs", "rbe2"}
        Payload attachments: cemsim's penalty springs exactly (``RBE2`` to attachment points + ``CELAS2``), or an
        ``RBE2`` on the truss nodes (NASTRAN's rigid link; the attachment flexibility is lost).

    Returns
    -------
    dict
        ``{"path", "cards": {name: count}, "rigid"}``.
    """
    from cemsim.structure.schema import ModelDefinition, load_model

    if rigid not in ("springs", "rbe2"):
        raise CemsimError(f"rigid must be 'springs' or 'rbe2', not {rigid!r}")
    definition = getattr(model, "definition", model)
    if not isinstance(definition, ModelDefinition):
        definition = load_model(model)
    units = definition.units
    L, F = units.scale("length"), units.scale("force")
    mass_unit = units.mass
    M = factor(mass_unit)
    wtmass = M / (F / L)  # consistent mass (force s^2 / length) per mass unit of the file
    K = F / L
    grid_of = {name: i + 1 for i, name in enumerate(definition.node_names)}
    out, count = [], {}

    def card(fields, comment=""):
        count[fields[0]] = count.get(fields[0], 0) + 1
        out.append(comment + _card(fields))

    header = [
        f"$ cemsim model {definition.name}: {definition.description}",
        f"$ written by cemsim from {definition.source_path}; units: length {units.length}, force {units.force}, "
        f"mass {mass_unit} (PARAM WTMASS = {mass_unit} in {units.force} s^2/{units.length})",
        "$ SOL 103 below computes the modes without the cable preload cemsim solves for (see cemsim.structure."
        "nastran)",
        "SOL 103", "CEND", f"TITLE = cemsim {definition.name}", "ECHO = NONE", f"METHOD = {_EIGRL_SID}",
        "DISPLACEMENT(PLOT) = ALL", "BEGIN BULK",
    ]
    out.append("\n".join(header) + "\n")
    model_record = {"name": definition.name, "description": definition.description,
                    "units": {"length": units.length, "force": units.force, "mass": mass_unit},
                    "aliases": dict(definition.aliases),
                    "extras": {k: v for k, v in definition.extras.items() if k != "raw"}}
    out.append(_record("model", model_record))
    card(["PARAM", "WTMASS", wtmass])
    card(["EIGRL", _EIGRL_SID, 0.0, 30.0])
    if definition.gravity > 0:
        card(["GRAV", _GRAV_SID, None, definition.gravity / L, 0.0, 0.0, -1.0])
        card(["LOAD", _LOAD_SID, 1.0, 1.0, _GRAV_SID], "$ gravity (static subcase: LOAD = 2)\n")

    # grids
    for i, name in enumerate(definition.node_names):
        x, y, z = (float(v) / L for v in definition.node_xyz[i])
        card(["GRID", i + 1, None, x, y, z, None, "456"],
             _record("grid", {"name": name, "component": definition.node_component[i]}, i + 1))
    payload_grids = {}
    for p, payload in enumerate(definition.payloads):
        gid = _PAYLOAD_GRID + p + 1
        payload_grids[payload.name] = gid
        card(["GRID", gid] + [None] + [float(v) / L for v in payload.cg],
             f"$ centre of mass of payload {payload.name}\n")
    attach_points = []  # (payload index, node name, attachment grid)
    if rigid == "springs":
        k = 0
        for p, payload in enumerate(definition.payloads):
            for node in payload.attach:
                k += 1
                gid = _ATTACH_GRID + k
                attach_points.append((p, node, gid))
                xyz = definition.node_xyz[definition.node_index(node)]
                card(["GRID", gid, None] + [float(v) / L for v in xyz],
                     f"$ attachment point of {payload.name} at {node}\n")

    # materials and rod properties, one PROD per (class, equivalent area, NSM)
    mats, props = {}, {}
    for m in definition.members:
        kind = "cable" if m.kind == "cable" else "strut"
        if m.member_class not in mats:
            mid = len(mats) + 1
            mats[m.member_class] = (mid, _MODULUS_PSI[kind] * factor("lbf/in^2") / (F / L ** 2))
            card(["MAT1", mid, mats[m.member_class][1], None, 0.3],
                 f"$ member class {m.member_class}: nominal modulus ({kind}); areas are k L / E\n")
    for m in definition.members:
        i, j = (definition.node_index(n) for n in m.nodes)
        length = float(np.linalg.norm(definition.node_xyz[j] - definition.node_xyz[i]))
        mid, E = mats[m.member_class]
        area = (m.stiffness / K) * (length / L) / E
        nsm = (m.mass / M) / (length / L)
        key = (m.member_class, area, nsm)
        if key not in props:
            props[key] = len(props) + 1
            card(["PROD", props[key], mid, area, None, None, nsm])
    for m in definition.members:
        i, j = (grid_of[n] for n in m.nodes)
        length = float(np.linalg.norm(definition.node_xyz[j - 1] - definition.node_xyz[i - 1]))
        area = (m.stiffness / K) * (length / L) / mats[m.member_class][1]
        pid = props[(m.member_class, area, (m.mass / M) / (length / L))]
        card(["CROD", m.id, pid, i, j], _record("member", {
            "group": m.group, "bay": m.bay, "type": m.kind, "class": m.member_class, "component": m.component,
            "prestress": m.prestress}, m.id))

    # masses
    for i, mass in enumerate(definition.node_mass):
        if mass > 0:
            card(["CONM2", _NODE_MASS + i + 1, i + 1, None, float(mass) / M])
    for p, payload in enumerate(definition.payloads):
        J = payload.inertia / (M * L ** 2)
        card(["CONM2", _PAYLOAD_MASS + p + 1, payload_grids[payload.name], None, payload.mass / M, None, None, None,
              None, J[0, 0], -J[1, 0], J[1, 1], -J[2, 0], -J[2, 1], J[2, 2]],
             _record("payload", {"name": payload.name, "group": payload.group}, _PAYLOAD_RBE2 + p + 1))
    # rigid payloads and their attachments
    for p, payload in enumerate(definition.payloads):
        if rigid == "springs":
            dependents = [gid for q, _, gid in attach_points if q == p]
        else:
            dependents = [grid_of[n] for n in payload.attach]
        card(["RBE2", _PAYLOAD_RBE2 + p + 1, payload_grids[payload.name], "123456"] + dependents)
    for k, (p, node, gid) in enumerate(attach_points, start=1):
        for c in (1, 2, 3):
            card(["CELAS2", _ATTACH_SPRING + 10 * k + c, definition.payloads[p].attach_stiffness / K, grid_of[node], c,
                  gid, c])
    # ground springs and suspension devices
    for k, s in enumerate(definition.ground_springs, start=1):
        for c in (1, 2, 3):
            if s.stiffness[c - 1] > 0:
                card(["CELAS2", _GROUND_SPRING + 10 * k + c, float(s.stiffness[c - 1]) / K, grid_of[s.node], c, 0],
                     _record("ground_spring", {"id": s.id, "group": s.group}, _GROUND_SPRING + 10 * k + c))
    for k, c in enumerate(definition.cables, start=1):
        top = grid_of[f"{c.name}.{c.elements}"]
        springs = []
        for comp, value in ((1, c.device_lateral_stiffness), (2, c.device_lateral_stiffness), (3, c.device_stiffness)):
            springs.append(_DEVICE_SPRING + 10 * k + comp)
            card(["CELAS2", springs[-1], value / K, top, comp, 0])
        out.append(_record("cable", {
            "name": c.name, "group": c.group, "first_id": c.first_id, "node": grid_of[c.node],
            "elements": [c.first_id + e for e in range(c.elements)], "mass": c.mass / M,
            "device": {"id": c.device_id, "group": c.device_group, "springs": springs, "mass": c.device_mass / M}}))
    for kind, stations in (("thruster", definition.thrusters), ("accelerometer", definition.accelerometers)):
        for st in stations:
            rec = {"index": st.index, "grid": grid_of[st.node], "direction": [float(v) for v in st.direction],
                   "mount_angle_deg": float(st.mount_angle_deg), "name": st.name}
            if st.nodes:  # a station at the centroid of several nodes (a plate centre)
                rec["grids"] = [grid_of[n] for n in st.nodes]
            out.append(_record(kind, rec))
    out.append("ENDDATA\n")
    path = Path(path)
    if path.suffix.lower() not in BDF_SUFFIXES:
        raise CemsimError(f"{path}: a NASTRAN deck is written as {', '.join(BDF_SUFFIXES)}, not "
                          f"{path.suffix or 'a path without a suffix'}")
    try:
        write_text(path, "".join(out), encoding="ascii")  # atomic: an earlier deck survives a failed write
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    return {"path": str(path), "cards": dict(sorted(count.items())), "rigid": rigid}


# ----------------------------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------------------------
def _records(text, file):
    """The ``$cemsim`` records of a deck: list of (kind, ident or None, payload)."""
    out, current = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith("$cemsim+ "):
            if current is None:
                raise ModelFileError(file, f"line {number}", "a $cemsim+ continuation without a $cemsim record")
            current[3] += line[9:]
            continue
        if line.startswith("$cemsim "):
            parts = line[8:].split(" ", 2)
            if len(parts) == 3 and parts[1].isdigit():
                kind, ident, body = parts[0], int(parts[1]), parts[2]
            else:
                kind, ident, body = parts[0], None, line[8 + len(parts[0]) + 1:]
            current = [kind, ident, number, body]
            out.append(current)
    records = []
    for kind, ident, number, body in out:
        try:
            records.append((kind, ident, json.loads(body)))
        except json.JSONDecodeError as exc:
            raise ModelFileError(file, f"line {number}", f"$cemsim {kind} record is not JSON ({exc.msg})") from None
    return records


def _line_of(text, name, ident):
    """Line number of the card ``name`` with id ``ident`` (free or fixed field), or None."""
    pattern = re.compile(rf"^\s*{re.escape(name)}\*?\s*(,\s*|\s+){ident}(\s|,|$)", re.IGNORECASE)
    fixed8 = re.compile(rf"^{re.escape(name)}\*?\s*$", re.IGNORECASE)
    for number, line in enumerate(text.splitlines(), start=1):
        if pattern.match(line):
            return number
        head, rest = line[:8], line[8:16] if not line[:8].strip().endswith("*") else line[8:24]
        if fixed8.match(head) and rest.strip() == str(ident):
            return number
    return None


def _fail(file, text, card, ident, reason):
    where = _line_of(text, card, ident)
    key = f"{card} {ident}" + ("" if where is None else f" (line {where})")
    raise ModelFileError(file, key, reason)


def _read_deck(path, text):
    from cpylog import SimpleLogger
    from pyNastran.bdf.bdf import BDF

    deck = BDF(debug=None, log=SimpleLogger(level="critical"))
    punch = re.search(r"^\s*BEGIN\s+BULK", text, re.IGNORECASE | re.MULTILINE) is None
    import contextlib
    import io

    try:
        with contextlib.redirect_stdout(io.StringIO()):  # pyNastran prints "problem adding ..." on a bad card
            deck.read_bdf(str(path), xref=False, punch=punch, read_includes=False)
    except Exception as exc:  # pyNastran raises many kinds (SyntaxError, RuntimeError, KeyError, ...) on bad decks
        reason = " ".join(str(exc).split())[:300]
        raise ModelFileError(path, None, f"not readable as NASTRAN bulk data (pyNastran: {type(exc).__name__}: "
                                         f"{reason})") from None
    return deck


def _card_ids(deck, name):
    """Ids of the cards of one type (first one for the error message)."""
    for store in (deck.nodes, deck.elements, deck.properties, deck.materials, deck.masses, deck.rigid_elements,
                  deck.methods):
        ids = [k for k, v in store.items() if getattr(v, "type", None) == name]
        if ids:
            return sorted(ids)
    for store in (deck.loads, deck.spcs, deck.spcadds):
        if store:
            for sid, cards in store.items():
                if any(getattr(c, "type", None) == name for c in cards):
                    return [sid]
    return []


def _units(file, text, deck, records, gravity_vector):
    """(SI factors length, force, mass-of-entries; UnitSystem for display) of a deck."""
    model = next((p for kind, _, p in records if kind == "model"), {})
    declared = model.get("units")
    wtmass = float(deck.params["WTMASS"].values[0]) if "WTMASS" in deck.params else 1.0
    if not wtmass > 0:
        raise ModelFileError(file, "PARAM WTMASS", f"must be positive, not {wtmass:g}")
    if declared is None:
        g = float(np.linalg.norm(gravity_vector)) if gravity_vector is not None else 0.0
        choices = {"m": ("m", "N", "kg"), "in": ("in", "lbf", "slinch"), "mm": ("mm", "N", None),
                   "ft": ("ft", "lbf", "slug")}
        for length, system in choices.items():
            if g > 0 and abs(g / (STANDARD_GRAVITY / factor(length)) - 1) < 5e-3:
                declared = {"length": system[0], "force": system[1], "mass": system[2]}
                break
        else:
            raise ModelFileError(file, None, "no units: NASTRAN decks carry none; add a line '$cemsim units "
                                             "{\"length\": \"in\", \"force\": \"lbf\"}' (masses are then in "
                                             "lbf s^2/in, times PARAM WTMASS), or a GRAV card in m, mm, in or ft")
    try:
        L, F = factor(declared["length"]), factor(declared["force"])
    except (KeyError, ValueError, TypeError) as exc:
        raise ModelFileError(file, "$cemsim units", f"needs a known length and force unit ({exc})") from None
    mass_si = wtmass * F / L  # SI mass of one mass entry
    label = declared.get("mass")
    if label:
        try:
            expected = factor(label)
        except ValueError:
            raise ModelFileError(file, "$cemsim model.units.mass", f"unknown unit {label!r}") from None
        if abs(mass_si / expected - 1) > 1e-9:
            raise ModelFileError(file, "PARAM WTMASS", f"{wtmass:.12g} does not turn the masses in {label} into "
                                                       f"{declared['force']} s^2/{declared['length']} (expected "
                                                       f"{expected / (F / L):.12g})")
    try:
        display = UnitSystem(declared["length"], declared["force"], label or "kg")
    except ValueError:
        display = UnitSystem()
    return L, F, mass_si, display


def read_bdf(path):
    """Read NASTRAN bulk data as a :class:`~cemsim.structure.ModelDefinition` (SI; see the module docstring).

    Raises
    ------
    ModelFileError
        For an unreadable deck, a card outside the subset (named with its number and line) or a use of a card
        cemsim cannot express; one line, naming the file and the card.
    """
    from cemsim.structure.schema import (
        CableDef,
        GroundSpringDef,
        MemberDef,
        ModelDefinition,
        PayloadDef,
        StationDef,
    )

    path = Path(path)
    file = str(path)
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise ModelFileError(file, None, f"cannot read: {exc.strerror or exc}") from None
    records = _records(text, file)
    deck = _read_deck(path, text)
    if deck.reject_lines:
        first = deck.reject_lines[0][1] if isinstance(deck.reject_lines[0], (list, tuple)) else deck.reject_lines[0]
        first = first if isinstance(first, str) else " ".join(map(str, first))
        fields = re.split(r"[,\s]+", first.strip())
        name = fields[0].rstrip("*").upper()
        ident = fields[1] if len(fields) > 1 else "?"
        _fail(file, text, name, ident, f"card {name} is not in cemsim's NASTRAN subset ({', '.join(SUPPORTED_CARDS)})")
    for name in deck.card_count:
        if name not in SUPPORTED_CARDS:
            ids = _card_ids(deck, name)
            _fail(file, text, name, ids[0] if ids else "?", f"card {name} is not in cemsim's NASTRAN subset "
                                                            f"({', '.join(SUPPORTED_CARDS)})")
    for key in deck.params:
        if key not in _PARAMS:
            _fail(file, text, "PARAM", key, f"PARAM {key} is not one cemsim reads ({', '.join(_PARAMS)})")
    if "COUPMASS" in deck.params and int(deck.params["COUPMASS"].values[0]) > 0:
        _fail(file, text, "PARAM", "COUPMASS", "coupled (consistent) mass: cemsim lumps the member masses")

    by_kind = {}
    for kind, ident, payload in records:
        by_kind.setdefault(kind, {})[ident] = payload
    model_rec = by_kind.get("model", {}).get(None, {})
    if "units" in by_kind:
        model_rec = {**model_rec, "units": by_kind["units"][None]}
        records = [r for r in records if r[0] != "model"] + [("model", None, model_rec)]

    # gravity
    gravs = [c for cards in deck.loads.values() for c in cards if c.type == "GRAV"]
    gravity_vector = None
    if len(gravs) > 1:
        _fail(file, text, "GRAV", gravs[1].sid, "more than one GRAV card: cemsim has one gravity field")
    if gravs:
        grav = gravs[0]
        if grav.cid not in (0, None):
            _fail(file, text, "GRAV", grav.sid, "CID must be 0 (the basic system)")
        scale = 1.0
        for cards in deck.loads.values():
            for c in cards:
                if c.type == "LOAD" and grav.sid in c.load_ids:
                    scale = c.scale * c.scale_factors[c.load_ids.index(grav.sid)]
        gravity_vector = scale * grav.scale * np.asarray(grav.N, float)
        norm = float(np.linalg.norm(gravity_vector))
        if norm > 0 and np.linalg.norm(gravity_vector / norm - [0.0, 0.0, -1.0]) > 1e-9:
            _fail(file, text, "GRAV", grav.sid, f"acceleration along {list(np.round(grav.N, 6))}: cemsim's gravity "
                                                "acts along -z (z up)")
    L, F, Msi, display = _units(file, text, deck, records, gravity_vector)
    K = F / L
    gravity = 0.0 if gravity_vector is None else float(np.linalg.norm(gravity_vector)) * L

    # grids
    for gid, grid in deck.nodes.items():
        if grid.cp not in (0, None) or grid.cd not in (0, None):
            _fail(file, text, "GRID", gid, "CP and CD must be 0: cemsim reads grids in the basic system")
    grid_rec = by_kind.get("grid", {})
    rbe2s = {eid: r for eid, r in deck.rigid_elements.items() if r.type == "RBE2"}
    for eid, r in deck.rigid_elements.items():
        if r.type != "RBE2":
            _fail(file, text, r.type, eid, f"card {r.type} is not in cemsim's NASTRAN subset")
    payload_grids = {r.gn: eid for eid, r in rbe2s.items()}
    dependent_of = {}
    for eid, r in rbe2s.items():
        if not set("123") <= set(str(r.cm)):
            _fail(file, text, "RBE2", eid, f"CM {r.cm}: a rigid payload ties the translations 1, 2, 3 at least")
        if r.gn in dependent_of or any(g in payload_grids for g in r.Gmi):
            _fail(file, text, "RBE2", eid, "chained RBE2: cemsim's rigid payloads hang on truss nodes")
        for g in r.Gmi:
            if g in dependent_of:
                _fail(file, text, "RBE2", eid, f"grid {g} is dependent in RBE2 {dependent_of[g]} as well")
            dependent_of[g] = eid

    # springs: (eid, k, g1, c1, g2, c2)
    springs = []
    for eid, e in deck.elements.items():
        if e.type == "CELAS2":
            springs.append((eid, float(e.k), *_celas_ends(e)))
        elif e.type == "CELAS1":
            prop = deck.properties.get(e.pid)
            if prop is None or prop.type != "PELAS":
                _fail(file, text, "CELAS1", eid, f"PID {e.pid} is not a PELAS card")
            springs.append((eid, float(prop.k), *_celas_ends(e)))
    rods = {eid: e for eid, e in deck.elements.items() if e.type in ("CROD", "CONROD")}
    grids_with_rods = {g for e in rods.values() for g in e.nodes}
    conm2 = {}
    for eid, m in deck.masses.items():
        if m.type != "CONM2":
            _fail(file, text, m.type, eid, f"card {m.type} is not in cemsim's NASTRAN subset")
        if m.cid not in (0, None):
            _fail(file, text, "CONM2", eid, "CID must be 0 (the basic system)")
        conm2.setdefault(m.nid, []).append((eid, m))

    # attachment points: dependent grids that only springs tie to one other grid
    attach_point = {}
    spring_used = set()
    for g, eid in dependent_of.items():
        if g in grids_with_rods or g in conm2:
            continue
        own = [s for s in springs if g in (s[2], s[4])]
        others = {s[4] if s[2] == g else s[2] for s in own}
        if not own:
            continue
        if len(others) != 1 or 0 in others or None in others:
            _fail(file, text, "RBE2", eid, f"dependent grid {g} is tied by springs to {sorted(map(str, others))}: an "
                                           "attachment point is tied to one truss grid")
        comps = sorted((s[3], s[5]) for s in own)
        ks = {s[1] for s in own}
        if comps != [(1, 1), (2, 2), (3, 3)] or len(ks) != 1:
            _fail(file, text, "CELAS2", own[0][0], f"the springs at attachment point {g} must be one per component "
                                                   "1, 2, 3 to the same component, of one stiffness")
        attach_point[g] = (others.pop(), ks.pop() * K)
        spring_used.update(s[0] for s in own)

    truss_grids = [g for g in sorted(deck.nodes) if g not in payload_grids and g not in attach_point]
    names = {}
    for g in truss_grids:
        names[g] = str(grid_rec.get(g, {}).get("name", f"grid_{g}"))
    if len(set(names.values())) != len(names):
        raise ModelFileError(file, "$cemsim grid", "two grids share a node name")
    node_index = {g: k for k, g in enumerate(truss_grids)}
    xyz = np.array([np.asarray(deck.nodes[g].xyz, float) * L for g in truss_grids]).reshape(-1, 3)
    component = [str(grid_rec.get(g, {}).get("component", "structure")) for g in truss_grids]
    node_mass = np.zeros(len(truss_grids))
    for g, entries in conm2.items():
        if g in payload_grids:
            continue
        if g not in node_index:
            _fail(file, text, "CONM2", entries[0][0], f"grid {g} is not a truss grid")
        for eid, m in entries:
            inertia = np.asarray(m.I, float)
            if np.any(inertia != 0) or np.any(np.asarray(m.X, float) != 0):
                _fail(file, text, "CONM2", eid, f"rotary inertia or an offset on grid {g}: cemsim's truss nodes are "
                                                "point masses (make it a payload: a CONM2 on the independent grid "
                                                "of an RBE2)")
            node_mass[node_index[g]] += float(m.mass) * Msi

    # members
    member_rec = by_kind.get("member", {})
    members = []
    for eid, e in rods.items():
        g1, g2 = e.nodes
        for g in (g1, g2):
            if g not in node_index:
                _fail(file, text, e.type, eid, f"grid {g} is not a truss grid (a payload or attachment grid)")
        if e.type == "CROD":
            prop = deck.properties.get(e.pid)
            if prop is None or prop.type != "PROD":
                _fail(file, text, "CROD", eid, f"PID {e.pid} is not a PROD card")
            mid, area, nsm = prop.mid, float(prop.A), float(prop.nsm)
        else:
            mid, area, nsm = e.mid, float(e.A), float(e.nsm)
        mat = deck.materials.get(mid)
        if mat is None or mat.type != "MAT1":
            _fail(file, text, e.type, eid, f"MID {mid} is not a MAT1 card")
        length = float(np.linalg.norm(xyz[node_index[g2]] - xyz[node_index[g1]])) / L
        if not length > 0 or not area > 0 or not float(mat.e) > 0:
            _fail(file, text, e.type, eid, "needs a positive length, area and modulus")
        rec = member_rec.get(eid, {})
        bay = rec.get("bay")
        members.append(MemberDef(
            id=int(eid), group=str(rec.get("group", f"{e.type} {e.type == 'CROD' and 'PROD ' + str(e.pid) or mid}")),
            bay=None if bay is None else int(bay), kind=str(rec.get("type", "strut")),
            member_class=str(rec.get("class", f"PROD {e.pid}" if e.type == "CROD" else f"MAT1 {mid}")),
            nodes=(names[g1], names[g2]), stiffness=float(mat.e) * area / length * K,
            mass=(float(mat.rho or 0.0) * area + nsm) * length * Msi,
            component=str(rec.get("component", component[node_index[g1]])),
            prestress=str(rec.get("prestress", "none"))))
    if not members and not truss_grids:
        raise ModelFileError(file, None, "no grids")
    stiffest = max([m.stiffness for m in members] + [0.0])
    penalty = PENALTY_FACTOR * stiffest if stiffest > 0 else None

    # payloads
    payload_rec = by_kind.get("payload", {})
    payloads = []
    for eid in sorted(rbe2s):
        r = rbe2s[eid]
        entries = conm2.get(r.gn, [])
        if len(entries) != 1:
            _fail(file, text, "RBE2", eid, f"independent grid {r.gn} needs one CONM2 (the rigid payload's mass), "
                                           f"has {len(entries)}")
        meid, m = entries[0]
        I11, I21, I22, I31, I32, I33 = (float(v) for v in m.I)
        inertia = np.array([[I11, -I21, -I31], [-I21, I22, -I32], [-I31, -I32, I33]]) * Msi * L ** 2
        if np.any(np.linalg.eigvalsh(inertia) <= 0):
            _fail(file, text, "CONM2", meid, "the payload's inertia must be positive definite")
        cg = (np.asarray(deck.nodes[r.gn].xyz, float) + np.asarray(m.X, float)) * L
        attach, stiffness = [], set()
        for g in r.Gmi:
            if g in attach_point:
                node, k = attach_point[g]
                attach.append(names[node])
                stiffness.add(k)
            elif g in node_index:
                if penalty is None:
                    _fail(file, text, "RBE2", eid, "a rigid link needs members to scale its penalty stiffness")
                attach.append(names[g])
                stiffness.add(penalty)
            else:
                _fail(file, text, "RBE2", eid, f"dependent grid {g} is not a truss grid")
        if len(stiffness) != 1:
            _fail(file, text, "RBE2", eid, "all attachments of one payload need one stiffness (cemsim's "
                                           "attach_stiffness)")
        rec = payload_rec.get(eid, {})
        name = str(rec.get("name", f"rbe2_{eid}"))
        payloads.append(PayloadDef(name, str(rec.get("group", name)), float(m.mass) * Msi, inertia, cg, tuple(attach),
                                   stiffness.pop()))

    # cables and their devices
    cables, device_springs = [], set()
    member_by_id = {m.id: m for m in members}
    for kind, _, rec in records:
        if kind != "cable":
            continue
        try:
            elements = [member_by_id[int(e)] for e in rec["elements"]]
            dev = rec["device"]
            dev_springs = {s[0]: s for s in springs if s[0] in set(dev["springs"])}
            bottom = names[int(rec["node"])]
            k_elem = np.array([m.stiffness for m in elements])
            n = len(elements)
            top_name = f"{rec['name']}.{n}"
            comps = {s[3]: s[1] * K for s in dev_springs.values()}
            cables.append(CableDef(
                name=str(rec["name"]), group=str(rec["group"]), first_id=int(rec["first_id"]), node=bottom,
                length=float(np.linalg.norm(xyz[truss_grids.index(_grid_named(names, top_name))]
                                            - xyz[truss_grids.index(_grid_named(names, bottom))])),
                elements=n, stiffness=(float(k_elem.mean()) / n if np.ptp(k_elem) <= 1e-9 * k_elem.max()
                                       else math.nan),
                mass=float(rec["mass"]) * Msi, device_id=int(dev["id"]), device_group=str(dev["group"]),
                device_stiffness=comps[3], device_lateral_stiffness=comps[1], device_mass=float(dev["mass"]) * Msi))
            device_springs.update(dev_springs)
        except (KeyError, TypeError, ValueError) as exc:
            label = rec.get("name", "?") if isinstance(rec, dict) else rec
            raise ModelFileError(file, "$cemsim cable", f"record {label} does not match the deck "
                                                        f"({type(exc).__name__}: {exc})") from None
        if not math.isfinite(cables[-1].stiffness):
            raise ModelFileError(file, "$cemsim cable", f"the elements of {rec['name']} differ in stiffness")

    # ground springs, SPCs and GRID PS
    ground = {}
    ground_rec = by_kind.get("ground_spring", {})
    ground_ids = {}
    for eid, k, g1, c1, g2, c2 in springs:
        if eid in spring_used or eid in device_springs:
            continue
        if g2 not in (0, None) and g1 not in (0, None):
            _fail(file, text, "CELAS2", eid, f"a spring between grids {g1} and {g2}: cemsim's node-to-node springs are "
                                             "axial members (CROD) or payload attachments (RBE2 + CELAS2)")
        g, c = (g1, c1) if g1 not in (0, None) else (g2, c2)
        if g not in node_index:
            _fail(file, text, "CELAS2", eid, f"grid {g} is not a truss grid")
        if c not in (1, 2, 3):
            _fail(file, text, "CELAS2", eid, f"component {c}: cemsim's nodes have translations 1, 2, 3 only")
        ground.setdefault(g, np.zeros(3))[c - 1] += k * K
        rec = ground_rec.get(eid, {})
        ground_ids.setdefault(g, (int(rec.get("id", eid)), str(rec.get("group", "Ground Springs"))))
    constrained = {}
    for g in truss_grids:
        ps = str(deck.nodes[g].ps or "")
        constrained.setdefault(g, set()).update(int(c) for c in ps if c in "123")
    for sid, cards in deck.spcs.items():
        for c in cards:
            pairs = []
            if c.type == "SPC1":
                pairs = [(g, str(c.components)) for g in c.nodes]
            elif c.type == "SPC":
                if any(float(v or 0.0) != 0.0 for v in c.enforced):
                    _fail(file, text, "SPC", sid, "enforced displacements: cemsim constrains to zero only")
                pairs = list(zip(c.nodes, map(str, c.components)))
            for g, comps in pairs:
                if g in payload_grids or g in attach_point:
                    _fail(file, text, c.type, sid, f"grid {g} belongs to a payload: cemsim constrains truss grids")
                if g not in node_index:
                    _fail(file, text, c.type, sid, f"no grid {g}")
                constrained.setdefault(g, set()).update(int(x) for x in comps if x in "123")
    next_id = 1 + max([m.id for m in members] + [0])
    for g, comps in constrained.items():
        if not comps:
            continue
        if penalty is None:
            raise ModelFileError(file, f"SPC on grid {g}", "a constraint needs members to scale its penalty stiffness")
        vec = ground.setdefault(g, np.zeros(3))
        for c in comps:
            vec[c - 1] += penalty
        ground_ids.setdefault(g, (next_id, "Constraints (SPC, penalty)"))
        next_id += 1
    ground_springs = tuple(GroundSpringDef(ground_ids[g][0], ground_ids[g][1], names[g], ground[g])
                           for g in sorted(ground))

    stations = {}
    for kind in ("thruster", "accelerometer"):
        out = []
        for _, _, rec in (r for r in records if r[0] == kind):
            try:
                direction = np.asarray(rec["direction"], float)
                direction = direction / np.linalg.norm(direction)
                elevation = float(np.degrees(np.arcsin(np.clip(direction[2], -1.0, 1.0))))
                out.append(StationDef(int(rec["index"]), names[int(rec["grid"])], direction,
                                      float(rec.get("mount_angle_deg", elevation)), str(rec.get("name", "")),
                                      tuple(names[int(g)] for g in rec.get("grids", ()))))
            except (KeyError, TypeError, ValueError) as exc:
                raise ModelFileError(file, f"$cemsim {kind}",
                                     f"bad record {rec} ({type(exc).__name__}: {exc})") from None
        stations[kind] = tuple(sorted(out, key=lambda st: st.index))
    extras = dict(model_rec.get("extras", {}))
    extras["raw"] = {}
    name = str(model_rec.get("name", path.stem))
    definition = ModelDefinition(
        name=name, description=str(model_rec.get("description", f"NASTRAN deck {path.name}")), source_path=file,
        units=display, gravity=gravity, node_names=tuple(names[g] for g in truss_grids), node_xyz=xyz,
        node_mass=node_mass, node_component=tuple(component), members=tuple(members), payloads=tuple(payloads),
        cables=tuple(cables), ground_springs=ground_springs, thrusters=stations["thruster"],
        accelerometers=stations["accelerometer"], aliases=dict(model_rec.get("aliases", {})), extras=extras)
    from cemsim.structure.extras import check_extras
    from cemsim.structure.schema import _Context

    check_extras(_Context(file), {k: v for k, v in extras.items() if k != "raw"}, {m.group for m in members},
                 {p.name: p.attach for p in payloads})
    return definition


def _grid_named(names, name):
    for g, n in names.items():
        if n == name:
            return g
    raise KeyError(f"no grid named {name!r}")


def _celas_ends(e):
    """(g1, c1, g2, c2) of a CELAS1/CELAS2 (0 for a grounded end)."""
    nodes = list(e.nodes) + [None, None]
    comps = [int(e.c1 or 0), int(e.c2 or 0)]
    g1, g2 = nodes[0] or 0, nodes[1] or 0
    return int(g1), comps[0], int(g2), comps[1]
