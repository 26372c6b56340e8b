"""Issue 19: no traceback on any input, outputs that survive interruption, loopback-only servers, checked
eigenpairs.

Every reproducer of the issue is a case here: bad input gives exit status 2 and one stderr line naming the file and
key (or the option) well within 30 s; valid input that used to crash runs. The property-based tests of the file
formats are in tests/test_fuzz.py.
"""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import tomllib
from conftest import free_truss_dict, hung_mass_dict, run_cli
from tomlwriter import dumps

from cemsim.errors import CemsimError, Interrupted, ModelFileError, StructureError

REPO = Path(__file__).resolve().parents[1]
MODELS, DAMPERS = REPO / "models", REPO / "dampers"
LIMIT_S = 30.0  # every bad input is refused within this


def _variant(tmp_path, name, source, old, new, count=1):
    """A copy of a shipped file with ``old`` replaced by ``new`` (which must occur ``count`` times)."""
    text = Path(source).read_text()
    assert text.count(old) == count, (source, old)
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def _refused(argv, capsys, *words):
    """Run the CLI: exit 2 and one stderr line holding every word, within LIMIT_S."""
    start = time.perf_counter()
    code, out, err = run_cli([str(a) for a in argv], capsys)
    elapsed = time.perf_counter() - start
    assert code == 2, (argv, err)
    assert err.startswith("cemsim: error:") and err.count("\n") == 1, err
    for w in words:
        assert str(w) in err, (w, err)
    assert elapsed < LIMIT_S
    return err


def _model_file(tmp_path, raw, name="model.toml"):
    path = tmp_path / name
    path.write_text(dumps(raw))
    return path


# ------------------------------------------------------------------------------------------------------------
# Input files: nesting, FIFOs and devices, sizes
# ------------------------------------------------------------------------------------------------------------
NESTED = "a = " + "[" * 2000 + "]" * 2000 + "\n"


@pytest.mark.parametrize("argv", [["modes", "--model", "{f}"], ["design", "{f}"], ["mse", "--layout", "{f}"],
                                  ["calibrate", "--model", "{f}"]])
def test_deeply_nested_toml_is_refused_by_every_command(argv, tmp_path, capsys):
    path = tmp_path / "nested.toml"
    path.write_text(NESTED)
    _refused([a.format(f=path) for a in argv], capsys, path, "nest")


def test_deeply_nested_damper_data_files_are_refused(tmp_path):
    from cemsim.damping.data import load_bands, load_layout
    from cemsim.damping.design import load_damper_types
    from cemsim.damping.vem import load_vem

    path = tmp_path / "nested.toml"
    path.write_text("x = " + "{a = " * 600 + "1" + "}" * 600 + "\n")
    for loader in (load_bands, load_layout, load_damper_types, load_vem):
        with pytest.raises(ModelFileError, match="nest"):
            loader(path)
    path.write_text("x = " + "[" * 17 + "]" * 17 + "\n")  # below the parser's recursion, above the limit
    with pytest.raises(ModelFileError, match="nest more than 16"):
        load_bands(path)


@pytest.mark.parametrize("kind", ["fifo", "device"])
@pytest.mark.parametrize("argv, suffix", [(["modes", "--model"], ".toml"), (["design"], ".toml"),
                                          (["mse", "--layout"], ".toml"), (["simulate"], ".npz")])
def test_a_fifo_or_a_link_to_a_device_is_refused_without_reading(kind, argv, suffix, tmp_path, capsys):
    path = tmp_path / f"input{suffix}"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/zero")
    _refused([*argv, path], capsys, path, "named pipe" if kind == "fifo" else "character device")


def test_an_oversized_data_file_is_refused(tmp_path):
    from cemsim.io.files import MAX_TOML_BYTES, read_toml

    path = tmp_path / "big.toml"
    with open(path, "wb") as fh:
        fh.truncate(MAX_TOML_BYTES + 1)  # sparse: no disk used
    with pytest.raises(ModelFileError, match="MiB"):
        read_toml(path)


# ------------------------------------------------------------------------------------------------------------
# Model files
# ------------------------------------------------------------------------------------------------------------
def test_a_cable_too_soft_for_its_load_names_the_file_and_cable(tmp_path, capsys):
    from cemsim.structure import build_structure, model_from_dict

    raw = hung_mass_dict(cable_stiffness=1.0)  # 9.8 N on 1 N/m stretches a 1-m cable by 9.8 m
    with pytest.raises(StructureError, match="cable 'cable'.*too soft"):
        build_structure(model_from_dict(copy.deepcopy(raw), file="<soft>"))
    _refused(["modes", "--model", _model_file(tmp_path, raw)], capsys, "model.toml", "cable 'cable'", "too soft")
    # still carrying it (stretched by 0.82 of its length): a valid model that builds
    build_structure(model_from_dict(hung_mass_dict(cable_stiffness=12.0)))


@pytest.mark.parametrize("change, words", [
    (lambda r: r["cable"][0].__setitem__("elements", 10 ** 9), ["cable[0].elements", "<= 1000"]),
    (lambda r: r["cable"][0].__setitem__("length", 1e308), ["cable[0].length", "sane magnitude"]),
    (lambda r: r["node"][0].__setitem__("mass", 1e300), ["node[0].mass", "sane magnitude"]),
])
def test_cable_models_beyond_the_limits_fail_fast(change, words, tmp_path, capsys):
    raw = hung_mass_dict()
    change(raw)
    _refused(["modes", "--model", _model_file(tmp_path, raw)], capsys, "model.toml", *words)


def test_a_truss_of_a_million_bays_is_refused_when_it_reaches_the_node_limit(tmp_path, capsys):
    raw = free_truss_dict()
    raw["truss"][0]["bays"] = 10 ** 6
    _refused(["modes", "--model", _model_file(tmp_path, raw)], capsys, "truss[0]", "20000 nodes")
    raw["truss"][0]["bays"] = 10
    raw["truss"][0]["cells"] = [10 ** 6, 10 ** 6]
    _refused(["elements", "--model", _model_file(tmp_path, raw)], capsys, "truss[0].cells")


def test_a_node_repeated_in_a_payload_attachment_is_refused():
    from cemsim.structure import load_model, model_from_dict

    raw = load_model().extras["raw"]
    raw = copy.deepcopy(raw)
    attach = raw["payload"][0]["attach"]
    raw["payload"][0]["attach"] = [*attach, attach[0]]
    with pytest.raises(ModelFileError, match=r"payload\[0\].attach: node .* listed twice"):
        model_from_dict(raw, "<twice>")


# ------------------------------------------------------------------------------------------------------------
# Damper data files (read through the Python API) and layouts
# ------------------------------------------------------------------------------------------------------------
BANDS = DAMPERS / "bands_phase2.toml"


@pytest.mark.parametrize("old, new, words", [
    ('units = { stiffness = "kip/in" }', 'units = "kip/in"', ["bands.units", "must be a table"]),
    ('units = { stiffness = "kip/in" }', 'units = { stiffness = ["kip/in"] }', ["bands.units.stiffness", "text"]),
    ("number = 1\n", 'number = "one"\n', ["band[0].number", "integer"]),
    ("number = 1\n", "number = 1.7\n", ["band[0].number", "integer, not 1.7"]),
    ("[176.6, 0.196]", "[inf, 0.196]", ["band[0].predicted.phase1_longeron[0]", "finite"]),
    ("[176.6, 0.196]", "[1e308, 0.196]", ["band[0].predicted.phase1_longeron[0]", "sane magnitude"]),
    ("[176.6, 0.196]", "[176.6, nan]", ["band[0].predicted.phase1_longeron[1]", "finite"]),
    (", phase2_diagonal = [77.4, 0.435] }", " }", ["band[0].predicted", "phase2_diagonal", "same types"]),
    ('source = "report Table 4.10 / Table 4.12"', "source = [1]", ["bands.source", "text"]),
])
def test_malformed_band_tables_name_the_key(old, new, words, tmp_path):
    from cemsim.damping.data import load_bands

    path = _variant(tmp_path, "bands.toml", BANDS, old, new)
    with pytest.raises(ModelFileError) as info:
        load_bands(path)
    for w in [str(path), *words]:
        assert w in str(info.value)


@pytest.mark.parametrize("old, new, words", [
    ("tube_od = { value = 1.000,", "tube_od = { value = 1e308,", ["end_assembly.tube_od.value", "sane magnitude"]),
    ('units = { length = "in", force = "lbf" }', 'units = { length = ["in"], force = "lbf" }',
     ["types.units.length", "text"]),
    ('units = { length = "in", force = "lbf" }', 'units = "in"', ["types.units", "must be a table"]),
    ("nominal_stiffness = { value = 175000.0,", "nominal_stiffness = { value = inf,",
     ["end_assembly.nominal_stiffness.value", "must be a number"]),
])
def test_malformed_damper_types_name_the_key(old, new, words, tmp_path):
    from cemsim.damping.design import load_damper_types

    path = _variant(tmp_path, "types.toml", DAMPERS / "types.toml", old, new)
    with pytest.raises(ModelFileError) as info:
        load_damper_types(path)
    for w in [str(path), *words]:
        assert w in str(info.value)


def test_a_damper_type_missing_from_the_damper_types_is_named(tmp_path):
    from cemsim.damping.design import load_damper_types
    from cemsim.damping.mse import DesignProperties

    path = _variant(tmp_path, "types.toml", DAMPERS / "types.toml", "[type.phase2_diagonal]", "[type.other]")
    props = DesignProperties(70.0, types=load_damper_types(path))
    with pytest.raises(CemsimError, match=r"types.toml: no damper type 'phase2_diagonal'") as info:
        props.at_frequency("phase2_diagonal", 10.0)  # the phase2_60 layout's diagonal dampers
    assert isinstance(info.value, KeyError)


@pytest.mark.parametrize("old, new, key", [
    ("tau = { value = 0.00485436", "tau = { value = 1e300", "fractional_derivative.tau.value"),
    ("Ginf = { value = 7094.21", "Ginf = { value = 1e307", "fractional_derivative.Ginf.value"),
    ("C_per_F = { value = 0.0760816", "C_per_F = { value = 1e10", "temperature_shift.C_per_F.value"),
])
def test_vem_parameters_that_would_give_nan_moduli_are_refused(old, new, key, tmp_path):
    from cemsim.damping.vem import load_vem

    path = _variant(tmp_path, "vem.toml", DAMPERS / "dyad606.toml", old, new)
    with pytest.raises(ModelFileError, match=key):
        load_vem(path)


def test_the_vem_law_never_returns_a_non_finite_modulus():
    from cemsim.damping.vem import FractionalDerivativeLaw

    law = FractionalDerivativeLaw(1e6, 1e308, 1e300, 1.0, 70.0, 0.1, path="x.toml")  # Ginf (i w tau) overflows
    with pytest.raises(CemsimError, match="x.toml.*non-finite modulus"):
        law(10.0, 75.0)


@pytest.mark.parametrize("old, new, words", [
    ("ids = [45, 56]", "ids = [45, 9223372036854775807]", ["group[0].ids", "100000 members"]),
    ('name = "phase2_60"', 'name = ["a", "b"]', ["layout.name", "text"]),
    ('name = "phase2_60"', "name = { a = 1 }", ["layout.name", "text"]),
    ('type = "phase1_longeron"', "type = 3", ["group[0].type", "text"]),
])
def test_malformed_layouts_fail_fast_naming_the_key(old, new, words, tmp_path, capsys):
    path = _variant(tmp_path, "layout.toml", DAMPERS / "layouts" / "phase2_60.toml", old, new)
    _refused(["mse", "--layout", path], capsys, path, *words)


def test_whatif_refuses_a_loss_factor_scale_beyond_physics(capsys):
    _refused(["whatif", "loss", "--values", "1e308"], capsys, "--values", "loss-factor scale")


# ------------------------------------------------------------------------------------------------------------
# Controller specifications
# ------------------------------------------------------------------------------------------------------------
H2, LVF = MODELS / "controllers" / "h2_a1_4.toml", MODELS / "controllers" / "lvf_1_1.toml"


@pytest.mark.parametrize("source, old, new, words", [
    (H2, "z_xi = [60, 60, 60,", "z_xi = [1e308, 60, 60,", ["weights.z_xi[0]", "1e+08"]),
    (H2, 'z_los = 350.0', 'z_los = "1e308"', ["weights.z_los", "1e+08"]),
    (H2, "sample_rate_hz = 350.0", "sample_rate_hz = 5e-324", ["design_model.sample_rate_hz", "1-100000 Hz"]),
    (H2, "pole_zeta = 0.6", "pole_zeta = 1e308", ["filters.f2a.pole_zeta"]),
    (H2, "identified = true", 'identified = "false"', ["design_model.identified", "true or false"]),
    (H2, 'name = "h2-a1.4"', "name = [1, 2]", ["controller.name", "text"]),
    (H2, "max_states = 60", "max_states = true", ["controller.max_states", "integer"]),
    (H2, "keep_modes = [1, 2, 3, 4, 5, 6, 7, 8, 9]", "keep_modes = [true, 2]", ["design_model.keep_modes"]),
    (H2, "[filters.f1]           # eq. 3.31\nzero_hz = 3.0\npole_hz = 50.0\n", "", ["unknown filter 'f1'"]),
    (LVF, "zeta = 0.707", "zeta = 1e308", ["pseudo_integrator.zeta", "at most 100"]),
    (LVF, "sample_rate_hz = 350.0", "sample_rate_hz = 5e-324", ["implementation.sample_rate_hz"]),
    (LVF, "0.18661,", "1e308,", ["gains.values[0]"]),
    (LVF, 'source = "report Table 3.4"', "source = { a = 1 }", ["gains.source", "text"]),
])
def test_malformed_controller_specs_fail_before_the_model(source, old, new, words, tmp_path, capsys,
                                                          monkeypatch):
    import cemsim.structure

    monkeypatch.setattr(cemsim.structure, "build_structure",
                        lambda *a, **k: pytest.fail("the model was built before the input was checked"))
    path = _variant(tmp_path, source.name, source, old, new)
    _refused(["design", path], capsys, path, *words)


def test_errors_after_loading_a_specification_name_its_file(free_truss_modes):
    from cemsim.control import design_h2

    with pytest.raises(CemsimError) as info:
        design_h2("h2-a1.4", free_truss_modes)  # a model without thrusters
    assert "h2_a1_4.toml" in str(info.value) and "\n" not in str(info.value)


def test_library_errors_of_the_discretization_name_the_specification():
    import dataclasses

    from cemsim.control.lvf import load_lvf_spec, lvf_controller

    spec = load_lvf_spec("lvf-1.1")
    # past the loader's bound (zeta <= 100): the matrices overflow, or python-control's zero-order hold does
    with pytest.raises(CemsimError, match=r"lvf_1_1.toml: controller lvf_1_1: its state-space matrices hold non-fin"):
        lvf_controller(dataclasses.replace(spec, zeta=1e308))
    with pytest.raises(CemsimError, match=r"lvf_1_1.toml: controller lvf_1_1: discretization at 350 Hz \(zoh\)"):
        lvf_controller(dataclasses.replace(spec, zeta=1e150, discretization="zoh"))


# ------------------------------------------------------------------------------------------------------------
# Saved controllers (.npz)
# ------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved_lvf(tmp_path_factory):
    from cemsim.control.lvf import load_lvf_spec, lvf_controller
    from cemsim.control.saved import save_controller

    path = tmp_path_factory.mktemp("saved") / "lvf.npz"
    save_controller(lvf_controller(load_lvf_spec("lvf-1.1")), path)
    return path


def _members(path):
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _npz_variant(tmp_path, saved, name, change):
    arrays = dict(np.load(saved))
    change(arrays)
    path = tmp_path / name
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _zip_variant(tmp_path, saved, name, member, change):
    members = _members(saved)
    members[member] = change(members[member])
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    return path


def _object_member(_):
    import io

    buf = io.BytesIO()
    np.save(buf, np.array([[1.0, None]], dtype=object), allow_pickle=True)
    return buf.getvalue()


def _huge_header(_):  # a few bytes that ask numpy for 8 PB
    import io

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 9, 10 ** 6)})
    return buf.getvalue() + bytes(64)


def _bad_crc(saved, tmp_path):
    data = bytearray(saved.read_bytes())
    with zipfile.ZipFile(saved) as zf:
        info = zf.getinfo("A.npy")
    data[info.header_offset + 30 + len(info.filename) + len(info.extra) + 100] ^= 0xFF
    path = tmp_path / "crc.npz"
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("make, words", [
    (lambda t, s: _zip_variant(t, s, "object.npz", "A.npy", _object_member), ["A:", "Python objects"]),
    (lambda t, s: _bad_crc(s, t), ["A:", "CRC"]),
    (lambda t, s: _zip_variant(t, s, "cut_member.npz", "A.npy", lambda b: b[:len(b) // 2]), ["A:", "more than its"]),
    (lambda t, s: _zip_variant(t, s, "huge.npz", "A.npy", _huge_header), ["A:", "(1000000000, 1000000)"]),
    (lambda t, s: _zip_variant(t, s, "header.npz", "A.npy", lambda b: b.replace(b"'shape'", b"'shape'(", 1)),
     ["A:", "unreadable archive member"]),
    (lambda t, s: _zip_variant(t, s, "raw.npz", "A.npy", lambda b: b"not an array"), ["A:", "unreadable"]),
    (lambda t, s: t.joinpath("cut.npz").write_bytes(s.read_bytes()[:500]) and t / "cut.npz", ["not a readable"]),
    (lambda t, s: _npz_variant(t, s, "zero_d.npz", lambda a: a.__setitem__("inputs", np.array("accel_1"))),
     ["inputs", "1-D array"]),
    (lambda t, s: _npz_variant(t, s, "twice.npz", lambda a: a.__setitem__("inputs", np.array(["accel_1"] * 8))),
     ["inputs", "accel_1 more than once"]),
    (lambda t, s: _npz_variant(t, s, "big_d.npz", lambda a: a.__setitem__("D", np.full_like(a["D"], 1e308))),
     ["D:", "sane magnitude"]),
    (lambda t, s: _npz_variant(t, s, "dt.npz", lambda a: a.__setitem__("dt", np.array(5e-324))), ["dt:"]),
])
def test_damaged_saved_controllers_name_the_member(make, words, saved_lvf, tmp_path, capsys, monkeypatch):
    import cemsim.structure

    monkeypatch.setattr(cemsim.structure, "build_structure",
                        lambda *a, **k: pytest.fail("the model was built before the input was checked"))
    path = make(tmp_path, saved_lvf)
    _refused(["simulate", path], capsys, path, *words)


# ------------------------------------------------------------------------------------------------------------
# Valid input that crashed
# ------------------------------------------------------------------------------------------------------------
def test_simulate_a_loop_with_a_zero_gain_prints_its_table(capsys):
    code, out, err = run_cli(["simulate", "lvf-1.1", "--duration", "2"], capsys)
    assert code == 0, err
    row = next(line for line in out.splitlines() if line.startswith("u6 (V)"))
    assert row.split()[2:5] == ["0.0000", "0.0000", "-"]  # thruster 6 has gain 0: simulated, covariance, ratio


def test_a_closed_loop_frf_of_120_s_identifies_the_loop_modes(capsys):
    import json

    # 120 s at 350 Hz hold four 16384-sample Welch segments: the 8 x 8 cross-spectral matrix was singular; the
    # test now takes 4096-sample segments (19 averages). Tolerances: seeds 1-5 gave frequencies within 8 % and
    # damping ratios 0.40-1.51 of the model's (a short record); this runs seed 6.
    code, out, err = run_cli(["simulate", "h2-a1.4", "--test", "frf", "--duration", "120", "--seed", "6", "--json"],
                             capsys)
    assert code == 0, err
    result = json.loads(out)
    assert result["nperseg"] == 4096 and [m["report_mode"] for m in result["modes"]] == [7, 8, 9]
    for m in result["modes"]:
        assert m["era_hz"] == pytest.approx(m["model_hz"], rel=0.15)
        assert 0.3 < m["era_zeta_pct"] / m["model_zeta_pct"] < 2.0


def test_h1_estimate_with_too_few_segments_is_a_cemsim_error():
    from cemsim.timedomain.era import h1_frf

    rng = np.random.default_rng(1)
    u = rng.standard_normal((3000, 8))
    with pytest.raises(CemsimError, match="at least 8 Welch segments"):
        h1_frf(u, u[:, :2], 350.0, 1024)


# ------------------------------------------------------------------------------------------------------------
# The CLI's handling of warnings and signals
# ------------------------------------------------------------------------------------------------------------
def _fake_command(monkeypatch, body):
    import cemsim.cli

    monkeypatch.setitem(cemsim.cli._COMMANDS, "elements", lambda args: body())


def test_numpy_warnings_never_print_before_the_error_line(monkeypatch, capsys):
    def body():
        np.float64(1e308) * np.float64(10.0)  # RuntimeWarning: overflow
        raise CemsimError("bad input")

    _fake_command(monkeypatch, body)
    code, out, err = run_cli(["elements"], capsys)
    assert code == 2 and err == "cemsim: error: bad input\n"

    def ok():
        np.float64(1e308) * np.float64(10.0)
        print("table")
        return 0

    _fake_command(monkeypatch, ok)
    code, out, err = run_cli(["elements"], capsys)
    assert code == 0 and out == "table\n" and err.startswith("cemsim: warning: overflow") and err.count("\n") == 1


@pytest.mark.parametrize("exc, status, name", [(KeyboardInterrupt(), 130, "SIGINT"),
                                               (Interrupted(signal.SIGINT), 130, "SIGINT"),
                                               (Interrupted(signal.SIGTERM), 143, "SIGTERM")])
def test_an_interrupted_command_ends_with_one_line(exc, status, name, monkeypatch, capsys):
    def body():
        raise exc

    _fake_command(monkeypatch, body)
    code, out, err = run_cli(["elements"], capsys)
    assert code == status and err.count("\n") == 1 and name in err and "Traceback" not in err


def test_multi_line_library_messages_become_one_line(monkeypatch, capsys):
    from cemsim.control.h2 import SynthesisError

    def body():
        raise SynthesisError(["first\nsecond", "third"])

    _fake_command(monkeypatch, body)
    code, out, err = run_cli(["elements"], capsys)
    assert code == 2 and err == "cemsim: error: H2 synthesis not possible: first second; third\n"


def _env():
    return {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}


def _wait_for(predicate, proc, timeout=60.0):
    start = time.monotonic()
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - start < timeout
        time.sleep(0.05)


def test_exudyn_does_not_swallow_ctrl_c(tmp_path):
    # exudyn's solver stops and returns (or raises its own error) on Ctrl-C; the run must end as interrupted,
    # not with "internal: 27 of 700 samples were taken"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent("""
        import sys
        from cemsim import fullsim
        from cemsim.errors import CemsimError
        from cemsim.io.signals import raise_on_signals
        from cemsim.structure import build_structure
        structure = build_structure(cross_check=False)
        forces = fullsim.band_limited_forces(7000, band_hz=10.0, rms_n=1.0, seed=1)
        with raise_on_signals():
            print("solving", flush=True)
            try:
                fullsim.simulate_full(structure, forces)
            except KeyboardInterrupt as exc:
                print("interrupted", getattr(exc, "signal_name", "KeyboardInterrupt"), flush=True)
                sys.exit(getattr(exc, "exit_status", 130))
            except CemsimError as exc:
                print("error", exc, flush=True)
                sys.exit(2)
        print("finished", flush=True)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=_env(), text=True)
    assert proc.stdout.readline().strip() == "solving"
    time.sleep(1.5)  # into exudyn's time integration (7000 samples: about 4 min)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and out.strip() == "interrupted SIGINT", (out, err)


def test_an_interrupted_reproduction_leaves_the_earlier_report_and_pictures(tmp_path):
    out_dir = tmp_path / "reproduction"
    out_dir.mkdir()
    (out_dir / "report.md").write_text("earlier report")
    (out_dir / "model.png").write_bytes(b"earlier picture")
    proc = subprocess.Popen([sys.executable, "-m", "cemsim.cli", "reproduce", "--out", str(out_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), text=True)
    _wait_for(lambda: any(p.name.endswith(".partial") for p in out_dir.iterdir()), proc)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == ("cemsim: reproduce stopped by SIGTERM: files it was writing were not "
                                            "replaced")
    assert sorted(p.name for p in out_dir.iterdir()) == ["model.png", "report.md"]
    assert (out_dir / "report.md").read_text() == "earlier report"
    assert (out_dir / "model.png").read_bytes() == b"earlier picture"


# ------------------------------------------------------------------------------------------------------------
# Atomic outputs
# ------------------------------------------------------------------------------------------------------------
def test_atomic_writes_leave_the_earlier_file_on_failure(tmp_path):
    from cemsim.io.atomic import atomic_open, atomic_path, write_text

    path = tmp_path / "out.txt"
    write_text(path, "first")
    os.chmod(path, 0o640)
    for failure in (RuntimeError("cut"), Interrupted(signal.SIGTERM)):
        with pytest.raises(type(failure)):
            with atomic_open(path, "w") as fh:
                fh.write("half")
                raise failure
        with pytest.raises(type(failure)):
            with atomic_path(path) as tmp:
                tmp.write_text("half")
                raise failure
    assert path.read_text() == "first" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    write_text(path, "second")
    assert path.read_text() == "second" and os.stat(path).st_mode & 0o777 == 0o640  # the mode it replaced
    link = tmp_path / "link.txt"
    link.symlink_to(path)
    write_text(link, "third")  # through a link: the link stays, its target is replaced
    assert link.is_symlink() and path.read_text() == "third"
    with pytest.raises(CemsimError, match="cannot write"):
        write_text(tmp_path / "no-such-folder" / "x.txt", "x")


def test_a_staged_folder_moves_everything_in_or_nothing(tmp_path):
    from cemsim.io.atomic import staged_folder

    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("old report")
    (out / "dwell.png").write_text("old picture")
    (out / "notes.txt").write_text("the user's")
    with pytest.raises(Interrupted):
        with staged_folder(out, last=("report.md",), replaces=("report.md", "dwell.png", "model.png")) as stage:
            (stage / "model.png").write_text("new picture")
            raise Interrupted(signal.SIGINT)
    assert sorted(p.name for p in out.iterdir()) == ["dwell.png", "notes.txt", "report.md"]
    assert (out / "report.md").read_text() == "old report"
    with staged_folder(out, last=("report.md",), replaces=("report.md", "dwell.png", "model.png")) as stage:
        (stage / "model.png").write_text("new picture")
        (stage / "report.md").write_text("new report")
    # the stale dwell picture of the earlier run is gone; the user's file stays
    assert sorted(p.name for p in out.iterdir()) == ["model.png", "notes.txt", "report.md"]
    assert (out / "report.md").read_text() == "new report"


def test_pictures_and_scenes_are_written_atomically(tmp_path, monkeypatch, free_truss):
    import matplotlib.figure

    from cemsim.viz.plots import plot_model

    path = tmp_path / "model.png"
    path.write_bytes(b"earlier")

    def broken(self, fname, **kwargs):
        Path(fname).write_bytes(b"half a png")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(CemsimError, match="model.png"):
        plot_model(free_truss.definition, path)
    assert path.read_bytes() == b"earlier" and sorted(p.name for p in tmp_path.iterdir()) == ["model.png"]


def test_calibrate_write_replaces_the_model_file_atomically(tmp_path, monkeypatch):
    import cemsim.io.atomic
    from cemsim.calibrate import write_parameters

    model = tmp_path / "m.toml"
    model.write_text((MODELS / "cem_phase2.toml").read_text())
    before = model.read_text()
    name = next(iter(tomllib.loads(before)["parameters"]))

    def cut(tmp, path):
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(cemsim.io.atomic, "_commit", cut)
    with pytest.raises(Interrupted):
        write_parameters(model, {name: 1.0})
    assert model.read_text() == before and sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]


# ------------------------------------------------------------------------------------------------------------
# MCAP recordings
# ------------------------------------------------------------------------------------------------------------
def _history(n, seed=0):
    rng = np.random.default_rng(seed)
    return {"t": np.arange(n) / 350.0, "los": rng.standard_normal((n, 8)), "los_names": [f"los{i}" for i in range(8)],
            "u": rng.standard_normal((n, 8)), "d": rng.standard_normal((n, 8))}


def test_a_cut_recording_returns_its_complete_chunks(tmp_path):
    from cemsim.viz.recording import McapSink, read_mcap, record

    path = tmp_path / "run.mcap"
    sink = McapSink(path, chunk_size=64 * 1024)
    record(_history(3000), sink)
    sink.close()
    whole = read_mcap(path)
    assert whole.recovery["complete"] and whole.recovery["bytes_lost"] == 0
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    with pytest.warns(UserWarning, match="incomplete.*recovered"):
        part = read_mcap(cut)
    rec = part.recovery
    assert not rec["complete"] and 0 < rec["bytes_lost"] < 64 * 1024 + 4096  # at most the chunk being cut
    assert part.start_time_ns == whole.start_time_ns is not None  # the metadata record precedes the messages
    assert rec["messages"] == sum(len(ch["time_s"]) for ch in part.channels.values()) > 0
    for topic, ch in part.channels.items():  # every recovered message is the one written, a prefix in time
        n = len(ch["time_s"])
        np.testing.assert_array_equal(ch["time_s"], whole.channels[topic]["time_s"][:n])
        for name in ch:
            np.testing.assert_array_equal(ch[name], whole.channels[topic][name][:n])
    cut.write_bytes(data[:10])
    with pytest.raises(CemsimError, match="not a readable MCAP file"):
        read_mcap(cut)


def test_a_recording_killed_by_sigterm_leaves_the_earlier_one_intact(tmp_path):
    from cemsim.viz.recording import read_mcap, write_mcap

    path = tmp_path / "run.mcap"
    write_mcap(path, _history(350))
    earlier = path.read_bytes()
    script = tmp_path / "record.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        import numpy as np
        from cemsim.io.signals import raise_on_signals
        from cemsim.viz.recording import write_mcap
        n = 400_000
        rng = np.random.default_rng(0)
        history = {{"t": np.arange(n) / 350.0, "los": rng.standard_normal((n, 8)), "u": rng.standard_normal((n, 8)),
                   "d": rng.standard_normal((n, 8)), "los_names": [f"los{{i}}" for i in range(8)]}}
        with raise_on_signals():
            try:
                write_mcap({str(path)!r}, history)
            except KeyboardInterrupt as exc:
                sys.exit(exc.exit_status)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)

    def writing():  # the new recording's temporary file holds a chunk or more
        return any(p.name.endswith(".partial.mcap") and p.stat().st_size > 1 << 20 for p in tmp_path.iterdir())

    _wait_for(writing, proc)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=60)
    assert proc.returncode == 143
    assert path.read_bytes() == earlier and sorted(p.name for p in tmp_path.iterdir()) == ["record.py", "run.mcap"]
    assert read_mcap(path).recovery["complete"]


# ------------------------------------------------------------------------------------------------------------
# Servers on 127.0.0.1 only
# ------------------------------------------------------------------------------------------------------------
def _listening(pids):
    import psutil

    out = []
    for pid in pids:
        out += [(pid, c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections(kind="inet")
                if c.status == psutil.CONN_LISTEN]
    return out


def test_live_view_listens_on_loopback_only(free_truss):
    pytest.importorskip("meshcat")
    from cemsim.viz.scene import live_view

    vis = live_view(free_truss, open=False)
    proc = vis.window.server_proc
    try:
        sockets = _listening([proc.pid])
        assert len(sockets) >= 2  # zmq and the HTTP/websocket page
        assert {ip for _, ip, _ in sockets} == {"127.0.0.1"}, sockets
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_a_local_dask_cluster_listens_on_loopback_only():
    import argparse

    import psutil

    pytest.importorskip("distributed")
    from cemsim.cli import _dask_client

    with _dask_client(argparse.Namespace(workers=1, scheduler=None)) as client:
        assert client.submit(sum, [1, 2]).result() == 3
        me = psutil.Process()
        sockets = _listening([me.pid] + [p.pid for p in me.children(recursive=True)])
        assert len(sockets) >= 3  # scheduler, its HTTP server, worker and nanny
        assert {ip for _, ip, _ in sockets} == {"127.0.0.1"}, sockets


# ------------------------------------------------------------------------------------------------------------
# Eigenpairs
# ------------------------------------------------------------------------------------------------------------
def test_free_free_eigenpairs_are_checked_and_solved_again_at_a_better_shift():
    import scipy.linalg as sl
    from conftest import build

    from cemsim.modal import (
        RESIDUAL_TOLERANCE,
        _solve,
        eigen_residuals,
        eigsh_shift_invert,
        solve_modes,
    )

    raw = free_truss_dict()
    raw["member_class"]["strut"]["stiffness"] *= 1e3  # a stiff free-free truss (elastic modes 4-11 kHz)
    structure = build(raw, "stiff_free_truss")
    fmax = 3800.0
    # at the default shift (0.05 Hz) the shift-invert solution is far off: K - sigma M spans 12 decades
    w2, phi = _solve(structure, fmax, eigsh_shift_invert, 0.05, None, None)
    assert eigen_residuals(structure.K, structure.M, w2, phi).max() > 100 * RESIDUAL_TOLERANCE
    modes = solve_modes(structure, fmax=fmax)
    rho = eigen_residuals(structure.K, structure.M, modes.omega2, modes.phi)
    assert rho.max() <= RESIDUAL_TOLERANCE
    exact = sl.eigh(structure.K.toarray(), structure.M.toarray(), eigvals_only=True)[:len(modes)]
    np.testing.assert_allclose(modes.freq_hz[6:], np.sqrt(exact[6:]) / (2 * np.pi), rtol=1e-9)  # measured 1e-12
    assert np.all(modes.freq_hz[:6] < 1e-3 * modes.freq_hz[6])  # six rigid-body modes


def test_inaccurate_eigenpairs_raise(free_truss):
    from cemsim.modal import dense_eigh, solve_modes

    def sloppy(K, M, k, sigma):
        w2, phi = dense_eigh(K, M, k, sigma)
        return w2 * (1 + 1e-3), phi  # eigenvalues 0.1 % off

    with pytest.raises(StructureError, match="inaccurate eigenpairs"):
        solve_modes(free_truss, fmax=120.0, solver=sloppy)
