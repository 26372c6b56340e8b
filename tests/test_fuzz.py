"""Property-based tests of every input format (issue 19): malformed files give a cemsim error or a valid result,
never another exception, a hang or a NaN.

Each format starts from a valid file (the shipped ones, or conftest's small models) and is mutated by hypothesis:
a value anywhere in the parsed file replaced by another TOML value (numbers at the edges of the float range, NaN,
infinities, text, arrays, tables, deep nesting), a key deleted or added, an array emptied or repeated; or the
file's bytes edited or cut. The loader's answer must be a :class:`~cemsim.errors.CemsimError` or a result whose
numbers are finite (for small models: built by exudyn and solved for their modes too).

Budget: 1,570 examples in all, 21 s of CPU (48 s wall on 2 cores shared at a load of 7) for the whole module with
the default profile ``cemsim`` (derandomized, so that CI runs the same examples every time). ``CEMSIM_FUZZ=N``
selects the ``fuzz`` profile (random examples, N times as many) for a longer search.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import signal
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomllib
from conftest import free_truss_dict, hung_mass_dict
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tomlwriter import dumps

from cemsim.errors import CemsimError

REPO = Path(__file__).resolve().parents[1]
HANG_S = 10.0  # an example that takes longer than this is a hang

settings.register_profile("cemsim", derandomize=True, deadline=None, print_blob=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                 HealthCheck.function_scoped_fixture])
settings.register_profile("fuzz", parent=settings.get_profile("cemsim"), derandomize=False)
PROFILE = "fuzz" if os.environ.get("CEMSIM_FUZZ") else "cemsim"
SCALE = max(int(os.environ.get("CEMSIM_FUZZ") or 1), 1)


def examples(n):
    """The settings of a test with ``n`` examples (times N under CEMSIM_FUZZ=N)."""
    return settings(settings.get_profile(PROFILE), max_examples=n * SCALE)


@contextlib.contextmanager
def no_hang(seconds=HANG_S):
    """Fail an example that runs longer than ``seconds`` (a hang would otherwise block the suite)."""
    def alarm(signum, frame):
        raise TimeoutError(f"the loader ran for more than {seconds:g} s: a hang")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# ------------------------------------------------------------------------------------------------------------
# Strategies: TOML values and mutations of a parsed file
# ------------------------------------------------------------------------------------------------------------
EDGE_NUMBERS = [0, -1, 1, 2, 7, 1.7, -0.5, 1e-300, 5e-324, 1e15, 1e16, 1e300, 1e308, -1e308, 2 ** 63 - 1, -(2 ** 63),
                math.inf, -math.inf, math.nan]
numbers = st.one_of(st.sampled_from(EDGE_NUMBERS), st.integers(-(2 ** 63), 2 ** 63 - 1),
                    st.floats(allow_nan=True, allow_infinity=True))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=12),
                    st.sampled_from(["", "false", "$node_mass", "report", "kip/in", "accel_1", "f1", "h2", "lvf"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)


def _paths(value, prefix=()):
    """Every location in a parsed TOML value (tuples of keys and indices)."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, (*prefix, i))


def _nested(depth):
    v = 1
    for _ in range(depth):
        v = [v]
    return v


@st.composite
def mutated(draw, base, paths):
    """A copy of ``base`` with one to three mutations."""
    raw = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "nest", "repeat", "empty"]))
        parent, key = None, None
        node = raw
        try:
            for k in path:
                parent, key, node = node, k, node[k]
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed the way
            continue
        if op == "replace" and parent is not None:
            parent[key] = draw(values)
        elif op == "delete" and parent is not None:
            del parent[key]
        elif op == "add" and isinstance(node, dict):
            node[draw(st.text(min_size=1, max_size=6))] = draw(values)
        elif op == "nest" and parent is not None:
            parent[key] = _nested(draw(st.integers(10, 40)))
        elif op == "repeat" and isinstance(node, list) and node:
            node.append(copy.deepcopy(node[draw(st.integers(0, len(node) - 1))]))
        elif op == "empty" and isinstance(node, (list, dict)):
            node.clear()
    return raw


@st.composite
def edited_bytes(draw, data):
    """``data`` cut short, or with a few bytes replaced, inserted or deleted."""
    data = bytearray(data)
    if draw(st.booleans()):
        return bytes(data[:draw(st.integers(0, len(data)))])
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        op = draw(st.sampled_from(["replace", "insert", "delete"]))
        b = draw(st.integers(0, 255))
        if op == "replace" and data:
            data[i] = b
        elif op == "insert":
            data.insert(i, b)
        elif data:
            del data[i]
    return bytes(data)


def _finite(*arrays):
    for a in arrays:
        a = np.asarray(a)
        a = a if a.dtype.kind in "fciub" else a.astype(float)  # complex moduli stay complex
        assert np.all(np.isfinite(a)), a


def _write(tmp_path_factory, name, text_or_bytes):
    path = tmp_path_factory.mktemp("fuzz") / name
    if isinstance(text_or_bytes, str):
        path.write_text(text_or_bytes, encoding="utf-8")
    else:
        path.write_bytes(text_or_bytes)
    return path


def _check(load, validate, path):
    """The property: a CemsimError, or a result that ``validate`` accepts; within HANG_S."""
    with no_hang():
        try:
            result = load(path)
        except CemsimError:
            return
        validate(result)


# ------------------------------------------------------------------------------------------------------------
# Model files
# ------------------------------------------------------------------------------------------------------------
def _validate_definition(d):
    _finite(d.node_xyz, d.node_mass, d.gravity, [m.stiffness for m in d.members], [m.mass for m in d.members])
    assert np.all(np.asarray([m.stiffness for m in d.members]) > 0) and np.all(d.node_mass >= 0)
    for p in d.payloads:
        _finite(p.mass, p.inertia, p.cg, p.attach_stiffness)
    for s in d.ground_springs:
        _finite(s.stiffness)


def _validate_built(d):
    """Load, build (exudyn) and solve: finite matrices and frequencies, or a cemsim error."""
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    _validate_definition(d)
    try:
        structure = build_structure(d, cross_check=False)
        modes = solve_modes(structure, fmax=50.0)
    except CemsimError:
        return
    _finite(structure.K.data, structure.M.data, structure.xyz, modes.freq_hz, modes.phi)


SMALL_MODELS = {"hung_mass": hung_mass_dict(elements=3), "free_truss": dict(free_truss_dict())}
SMALL_MODELS["free_truss"]["truss"][0]["bays"] = 3
SMALL_PATHS = {k: list(_paths(v)) for k, v in SMALL_MODELS.items()}


@pytest.mark.parametrize("name", sorted(SMALL_MODELS))
@examples(100)
@given(data=st.data())
def test_mutated_small_models_load_build_and_solve_or_give_a_cemsim_error(name, data, tmp_path_factory):
    from cemsim.structure import load_model

    raw = data.draw(mutated(SMALL_MODELS[name], SMALL_PATHS[name]))
    path = _write(tmp_path_factory, "model.toml", dumps(raw))
    _check(load_model, _validate_built, path)


CEM = tomllib.loads((REPO / "models" / "cem_phase2.toml").read_text())
CEM_PATHS = list(_paths(CEM))


@examples(60)
@given(data=st.data())
def test_mutated_cem_model_files_load_or_give_a_cemsim_error(data, tmp_path_factory):
    from cemsim.structure import load_model

    raw = data.draw(mutated(CEM, CEM_PATHS))
    _check(load_model, _validate_definition, _write(tmp_path_factory, "cem.toml", dumps(raw)))


@examples(60)
@given(data=st.data())
def test_model_files_with_edited_bytes_load_or_give_a_cemsim_error(data, tmp_path_factory):
    from cemsim.structure import load_model

    text = (REPO / "models" / "cem_phase2.toml").read_bytes()
    _check(load_model, _validate_definition, _write(tmp_path_factory, "cem.toml", data.draw(edited_bytes(text))))


# ------------------------------------------------------------------------------------------------------------
# Damper data files and layouts
# ------------------------------------------------------------------------------------------------------------
def _validate_bands(table):
    for b in table.bands:
        _finite(b.ref_hz, b.lo_hz, b.hi_hz)
        for props in b.properties.values():
            for k, eta in props.values():
                _finite(k, eta)
                assert k > 0 and 0 <= eta < 2
    assert table.bands[0].lo_hz == 0.0


def _validate_vem(law):
    _finite(law.g0, law.g_inf, law.tau, law.alpha, law.shift_slope)
    f = np.asarray(law.frequency_range_hz)
    t = np.asarray(law.temperature_range_F)
    try:  # the law over its validity range: finite or a cemsim error, never NaN
        _finite(law(np.geomspace(*f, 5), t[0]), law(np.geomspace(*f, 5), t[1]))
    except CemsimError:
        pass


def _validate_types(types):
    from cemsim.damping.design import damper_properties
    from cemsim.damping.vem import load_vem

    law = load_vem()
    for t in types:
        _finite(*(getattr(t, f) for f in ("node_length", "constant_length", "vem_length", "vem_thickness",
                                          "hub_od", "inner_bore", "sleeve_od", "inner_tube_area")))
        try:
            _finite(*damper_properties(t, law, 10.0, 75.0))
        except CemsimError:
            pass


def _validate_layout(layout):
    assert all(isinstance(i, int) and i >= 1 and isinstance(t, str) for i, t in layout.members)


def _damper_formats():
    from cemsim.damping.data import load_bands, load_layout
    from cemsim.damping.design import load_damper_types
    from cemsim.damping.vem import load_vem

    return {"bands": (REPO / "dampers" / "bands_phase2.toml", load_bands, _validate_bands),
            "vem": (REPO / "dampers" / "dyad606.toml", load_vem, _validate_vem),
            "types": (REPO / "dampers" / "types.toml", load_damper_types, _validate_types),
            "layout": (REPO / "dampers" / "layouts" / "phase2_60.toml", load_layout, _validate_layout)}


DAMPER_FORMATS = ("bands", "vem", "types", "layout")
DAMPER_RAW = {k: tomllib.loads(p.read_text()) for k, (p, _, _) in _damper_formats().items()}
DAMPER_PATHS = {k: list(_paths(v)) for k, v in DAMPER_RAW.items()}


@pytest.mark.parametrize("kind", DAMPER_FORMATS)
@examples(100)
@given(data=st.data())
def test_mutated_damper_data_files_load_or_give_a_cemsim_error(kind, data, tmp_path_factory):
    _, load, validate = _damper_formats()[kind]
    raw = data.draw(mutated(DAMPER_RAW[kind], DAMPER_PATHS[kind]))
    _check(load, validate, _write(tmp_path_factory, f"{kind}.toml", dumps(raw)))


@pytest.mark.parametrize("kind", DAMPER_FORMATS)
@examples(40)
@given(data=st.data())
def test_damper_data_files_with_edited_bytes_load_or_give_a_cemsim_error(kind, data, tmp_path_factory):
    source, load, validate = _damper_formats()[kind]
    _check(load, validate, _write(tmp_path_factory, f"{kind}.toml", data.draw(edited_bytes(source.read_bytes()))))


# ------------------------------------------------------------------------------------------------------------
# Controller specifications
# ------------------------------------------------------------------------------------------------------------
def _validate_h2(spec):
    _finite(spec.sample_rate_hz, [g for w in spec.weights.values() for g, _ in (w if isinstance(w, list) else [w])])
    assert isinstance(spec.identified, bool) and all(isinstance(k, int) and k >= 1 for k in spec.keep_modes)
    for tf in spec.filter_tfs().values():
        _finite(tf.num[0][0], tf.den[0][0])


def _validate_lvf(spec):
    from cemsim.control.lvf import lvf_controller

    _finite(spec.gains, spec.break_hz, spec.zeta, spec.sample_rate_hz)
    try:
        c = lvf_controller(spec)
    except CemsimError:
        return
    _finite(c.discrete.A, c.discrete.B, c.discrete.C, c.discrete.D)


def _spec_formats():
    from cemsim.control.h2 import load_h2_spec
    from cemsim.control.lvf import load_lvf_spec

    folder = REPO / "models" / "controllers"
    return {"h2": (folder / "h2_a1_4.toml", load_h2_spec, _validate_h2),
            "haclac": (folder / "haclac_1_2.toml", load_h2_spec, _validate_h2),
            "lvf": (folder / "lvf_1_1.toml", load_lvf_spec, _validate_lvf)}


SPEC_FORMATS = ("h2", "haclac", "lvf")
SPEC_RAW = {k: tomllib.loads(p.read_text()) for k, (p, _, _) in _spec_formats().items()}
SPEC_PATHS = {k: list(_paths(v)) for k, v in SPEC_RAW.items()}


@pytest.mark.parametrize("kind", SPEC_FORMATS)
@examples(100)
@given(data=st.data())
def test_mutated_controller_specs_load_or_give_a_cemsim_error(kind, data, tmp_path_factory):
    _, load, validate = _spec_formats()[kind]
    raw = data.draw(mutated(SPEC_RAW[kind], SPEC_PATHS[kind]))
    _check(load, validate, _write(tmp_path_factory, f"{kind}.toml", dumps(raw)))


@pytest.mark.parametrize("kind", SPEC_FORMATS)
@examples(40)
@given(data=st.data())
def test_controller_specs_with_edited_bytes_load_or_give_a_cemsim_error(kind, data, tmp_path_factory):
    source, load, validate = _spec_formats()[kind]
    _check(load, validate, _write(tmp_path_factory, f"{kind}.toml", data.draw(edited_bytes(source.read_bytes()))))


# ------------------------------------------------------------------------------------------------------------
# Saved controllers (.npz)
# ------------------------------------------------------------------------------------------------------------
def _saved_arrays(tmp_path_factory):
    from cemsim.control.lvf import load_lvf_spec, lvf_controller
    from cemsim.control.saved import save_controller

    path = tmp_path_factory.mktemp("saved") / "lvf.npz"
    save_controller(lvf_controller(load_lvf_spec("lvf-1.1")), path)
    return path


class _Saved(tuple):
    def __repr__(self):  # short, in hypothesis' falsifying examples
        return f"<saved controller {self[0].name}>"


@pytest.fixture(scope="module")
def saved_npz(tmp_path_factory):
    path = _saved_arrays(tmp_path_factory)
    return _Saved((path, dict(np.load(path)), path.read_bytes()))


arrays = st.one_of(
    st.builds(np.array, numbers),
    st.builds(lambda v, shape: np.full(shape, v), numbers, st.lists(st.integers(0, 4), max_size=3).map(tuple)),
    st.builds(lambda s, n: np.array([s] * n), st.sampled_from(["accel_1", "thruster_1", "vel_1", "", "x"]),
              st.integers(0, 9)),
    st.builds(np.array, st.text(max_size=8)),
    st.sampled_from([np.array([], float), np.zeros((0, 8)), np.eye(3, dtype=complex), np.array([True]),
                     np.array([[1, None]], dtype=object), np.zeros((16, 16)), np.full((16, 8), 1e308)]),
)


def _validate_controller(c):
    for sys_ in (c.discrete, c.statespace):
        _finite(sys_.A, sys_.B, sys_.C, sys_.D)
    assert c.sample_rate_hz > 0 and len(set(c.discrete.input_labels)) == c.discrete.ninputs


@examples(150)
@given(data=st.data())
def test_mutated_saved_controllers_load_or_give_a_cemsim_error(data, saved_npz, tmp_path_factory):
    from cemsim.control.saved import load_controller

    _, base, _ = saved_npz
    members = dict(base)
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from(sorted(members) + ["extra"]))
        if data.draw(st.booleans()) and key in members:
            del members[key]
        else:
            members[key] = data.draw(arrays)
    buf = io.BytesIO()
    np.savez(buf, **members)  # object members are pickled: the loader must refuse them
    _check(load_controller, _validate_controller, _write(tmp_path_factory, "c.npz", buf.getvalue()))


@examples(120)
@given(data=st.data())
def test_saved_controllers_with_edited_bytes_load_or_give_a_cemsim_error(data, saved_npz, tmp_path_factory):
    from cemsim.control.saved import load_controller

    _, _, raw = saved_npz
    if data.draw(st.booleans()):  # a member's data edited (CRC, truncation, header of the .npy)
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            members = {n: zf.read(n) for n in zf.namelist()}
        name = data.draw(st.sampled_from(sorted(members)))
        members[name] = data.draw(edited_bytes(members[name]))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=data.draw(st.sampled_from([zipfile.ZIP_STORED,
                                                                              zipfile.ZIP_DEFLATED]))) as zf:
            for n, b in members.items():
                zf.writestr(n, b)
        blob = buf.getvalue()
    else:  # the archive's bytes edited (headers, central directory, CRCs)
        blob = data.draw(edited_bytes(raw))
    _check(load_controller, _validate_controller, _write(tmp_path_factory, "c.npz", blob))
