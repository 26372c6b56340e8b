"""Working with other tools: python-control objects in consistent units, the plant's matrices for MATLAB/numpy."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import IN, run_cli

ARCSEC = np.pi / 180 / 3600


@pytest.fixture(scope="module")
def evaluation_plant(cem_modes):
    from cemsim.control.evaluate import evaluation_plant

    return evaluation_plant(cem_modes)


# --- units-safe python-control objects ---------------------------------------------------------------
def test_interconnect_by_name_closes_the_evaluations_loop(evaluation_plant, a14_controller, a14_evaluation):
    """The plant and A1.4 connected by signal name in python-control give the loop the evaluation closes: the
    closed-loop damping of Table 3.7's modes (report mode 8: 5.2 %, where SI accelerations gave 0.33 %)."""
    control = pytest.importorskip("control")
    from cemsim.control.evaluate import loop_modal_damping

    G = evaluation_plant.to_statespace()
    K = a14_controller.statespace
    meas, thr = list(K.input_labels), list(K.output_labels)
    K = control.ss(K.A, K.B, K.C, K.D, inputs=meas, outputs=thr, name="K")
    # u = -K y (the convention of cemsim's controllers), every connection by name
    connections = [[f"cem_s.{t}", f"-K.{t}"] for t in thr] + [[f"K.{m}", f"cem_s.{m}"] for m in meas]
    loop = control.interconnect([G, K], connections=connections, inplist=[f"cem_s.{t}" for t in thr],
                                outlist=["cem_s.oss1_x", "cem_s.oss1_y"], check_unused=False)
    states = [s.removeprefix("cem_s_") for s in loop.state_labels]
    clm = loop_modal_damping(np.asarray(loop.A), evaluation_plant, states)
    pos = {int(m): k for k, m in enumerate(evaluation_plant.mode_numbers)}
    by_report = {int(o["report_mode"]): pos[int(o["mode"])] for o in evaluation_plant.overrides
                 if o.get("report_mode") is not None}
    assert len(by_report) >= 9  # the evaluation plant is identified (Table 2.1)
    for mode, pct in a14_evaluation.closed_loop_damping_pct.items():
        assert 100 * clm.zeta_closed[by_report[int(mode)]] == pytest.approx(pct, rel=1e-8), mode
    # the A1.4 loop damps the first bending mode (report 5.0 %), the open loop has 0.22 %
    assert a14_evaluation.closed_loop_damping_pct["8"] > 3.0
    # the same loop by python-control's feedback on the by-name selection
    fb = control.feedback(G[meas, thr], a14_controller.statespace)
    assert np.sort_complex(fb.poles()) == pytest.approx(np.sort_complex(loop.poles()), rel=1e-9, abs=1e-9)


def test_si_export_cannot_be_connected_to_a_controller_by_name(evaluation_plant, a14_controller):
    control = pytest.importorskip("control")
    G = evaluation_plant.to_statespace(units="si")
    assert "accel_3_si" in G.output_labels and "oss1_x_si" in G.output_labels and "xi_7" not in G.output_labels
    assert list(G.input_labels) == [f"thruster_{j}" for j in range(1, 9)]
    K = a14_controller.statespace
    with pytest.raises(ValueError, match="accel_1"):
        control.feedback(G[list(K.input_labels), list(K.output_labels)], K)
    Kn = control.ss(K.A, K.B, K.C, K.D, inputs=list(K.input_labels), outputs=list(K.output_labels), name="K")
    with pytest.raises(ValueError, match="accel_1"):
        control.interconnect([G, Kn], connections=[["K.accel_1", "cem_s.accel_1"]], inplist=["cem_s.thruster_1"],
                             outlist=["cem_s.oss1_x_si"])


def test_report_and_si_exports_agree_with_the_modal_response(evaluation_plant):
    control = pytest.importorskip("control")
    plant = evaluation_plant.with_modes(evaluation_plant.mode_numbers[:12])
    f = np.array([0.7, 1.775, 4.1])
    modal = plant.frequency_response(f).response  # SI per volt
    report = control.frequency_response(plant.to_statespace(), 2 * np.pi * f).frdata
    si = control.frequency_response(plant.to_statespace(units="si"), 2 * np.pi * f).frdata
    scale = np.array([1 / IN if o.startswith("accel") else 1 / ARCSEC if o.startswith("oss") else 1.0
                      for o in plant.outputs])
    peak = np.abs(modal).max(axis=2, keepdims=True)
    np.testing.assert_array_less(np.abs(si - modal), 1e-7 * (np.abs(modal) + peak))
    np.testing.assert_array_less(np.abs(report - scale[:, None, None] * modal),
                                 1e-7 * scale[:, None, None] * (np.abs(modal) + peak))
    units = plant.signal_units()
    assert units["accel_1"] == "in/s^2" and units["oss4_y"] == "arcsec" and units["thruster_8"] == "V"
    assert plant.signal_units("si")["accel_1"] == "m/s^2"


# --- cemsim plant --save -------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_plant_save_writes_matrices_names_and_units(tmp_path, capsys, suffix):
    control = pytest.importorskip("control")
    out = tmp_path / f"cem{suffix}"
    code, stdout, err = run_cli(["plant", "--ids", "--save", str(out)], capsys)
    assert code == 0, err
    if suffix == ".npz":
        data = dict(np.load(out))
        text = {k: [str(x) for x in np.atleast_1d(data[k])] for k in ("inputs", "outputs", "output_units")}
    else:
        import scipy.io

        data = scipy.io.loadmat(out)
        text = {k: [str(np.ravel(x)[0]) for x in np.ravel(data[k])] for k in ("inputs", "outputs", "output_units")}
    A, B, C, D = (np.asarray(data[k], float) for k in "ABCD")
    assert text["inputs"] == [f"thruster_{j}" for j in range(1, 9)]
    assert text["outputs"][:8] == [f"accel_{j}" for j in range(1, 9)] and text["outputs"][8] == "oss1_x"
    assert text["output_units"][0] == "in/s^2" and text["output_units"][8] == "arcsec"
    assert float(np.ravel(data["Ts"])[0]) == pytest.approx(1 / 350)
    # the continuous matrices are the plant's own in report units: the same FRF as the modal sum
    from cemsim.modal import solve_modes
    from cemsim.plant import plant_from_modes
    from cemsim.structure import build_structure

    plant = plant_from_modes(solve_modes(build_structure()), identified=True)
    f = np.array([1.775, 2.432])
    want = plant.frequency_response(f).in_report_units().response
    got = control.frequency_response(control.ss(A, B, C, D), 2 * np.pi * f).frdata
    peak = np.abs(want).max(axis=2, keepdims=True)
    np.testing.assert_array_less(np.abs(got - want), 1e-7 * (np.abs(want) + peak))
    Ad = np.asarray(data["Ad"], float)
    assert np.max(np.abs(np.linalg.eigvals(Ad))) < 1.0  # the ZOH plant is stable (damped modes)


def test_plant_save_refuses_other_suffixes(tmp_path, capsys):
    code, _, err = run_cli(["plant", "--save", str(tmp_path / "cem.txt")], capsys)
    assert code == 2 and "--save" in err and len(err.strip().splitlines()) == 1


# --- NASTRAN bulk data -------------------------------------------------------------------------------------------
def test_bdf_round_trip_gives_the_same_modes(tmp_path, cem_structure, cem_modes):
    """cem_phase2 -> BDF (pyNastran cards) -> cemsim: the same model, the same modes."""
    pytest.importorskip("pyNastran")
    from cemsim.modal import mac, solve_modes
    from cemsim.structure import build_structure, load_model
    from cemsim.structure.nastran import write_bdf

    deck = tmp_path / "cem.bdf"
    info = write_bdf(load_model(), deck)
    assert info["cards"]["CROD"] == len(cem_structure.definition.members)
    assert info["cards"]["RBE2"] == len(cem_structure.definition.payloads)
    definition = load_model(str(deck))  # --model FILE.bdf goes this way
    original = cem_structure.definition
    assert definition.node_names == original.node_names
    np.testing.assert_allclose(definition.node_xyz, original.node_xyz, rtol=0, atol=1e-12)
    np.testing.assert_allclose(definition.node_mass, original.node_mass, rtol=1e-12)
    assert [m.stiffness for m in definition.members] == pytest.approx([m.stiffness for m in original.members],
                                                                         rel=1e-12)
    assert [st.node for st in definition.accelerometers] == [st.node for st in original.accelerometers]
    structure = build_structure(definition)
    modes = solve_modes(structure)
    assert len(modes.freq_hz) == len(cem_modes.freq_hz)
    np.testing.assert_allclose(modes.freq_hz, cem_modes.freq_hz, rtol=1e-8)
    assert np.min(np.diag(mac(modes.phi, cem_modes.phi, cem_structure.M))) > 1 - 1e-8


def test_bdf_card_outside_the_subset_is_refused_by_name_and_number(tmp_path, capsys):
    pytest.importorskip("pyNastran")
    deck = tmp_path / "user.bdf"
    deck.write_text("$cemsim units {\"length\": \"m\", \"force\": \"N\"}\n"
                    "GRID    1               0.      0.      0.\n"
                    "GRID    2               1.      0.      0.\n"
                    "CBAR    17      1       1       2       0.      1.      0.\n"
                    "PBAR    1       1       1.-4\n"
                    "MAT1    1       7.+10           .3\n")
    code, out, err = run_cli(["modes", "--model", str(deck)], capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert "user.bdf" in err and "CBAR 17" in err and "line 4" in err
    deck.write_text("$cemsim units {\"length\": \"m\", \"force\": \"N\"}\nGRID    1               abc     0.      0.\n")
    code, out, err = run_cli(["modes", "--model", str(deck)], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "GRID" in err


def test_bdf_user_deck_tip_mass_on_a_rod(tmp_path):
    """A user's deck (no $cemsim records beyond the units): a rod fixed at one end (SPC1) with a tip mass:
    the axial mode is sqrt(k / (m + m_rod / 2)) / 2 pi, k = E A / L, within the penalty constraint's 1e-4."""
    pytest.importorskip("pyNastran")
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure, load_model

    E, A, L, m, nsm = 7.0e10, 1.0e-4, 2.0, 10.0, 0.05  # Pa, m^2, m, kg, kg/m
    deck = tmp_path / "rod.dat"
    deck.write_text("SOL 103\nCEND\nBEGIN BULK\n$cemsim units {\"length\": \"m\", \"force\": \"N\"}\n"
                    "GRID,1,,0.,0.,0.,,456\nGRID,2,,2.,0.,0.,,456\n"
                    f"CROD,5,7,1,2\nPROD,7,3,{A},,,{nsm}\nMAT1,3,{E},,0.3\nCONM2,9,2,,{m}\n"
                    "SPC1,1,123,1\nSPC1,1,23,2\nENDDATA\n")
    definition = load_model(str(deck))
    assert definition.members[0].stiffness == pytest.approx(E * A / L, rel=1e-12)
    structure = build_structure(definition)
    modes = solve_modes(structure, fmax=1e6)
    expected = np.sqrt(E * A / L / (m + nsm * L / 2)) / (2 * np.pi)
    axial = modes.freq_hz[np.argmax(np.abs(modes.phi[structure.node_dofs(1)[0]]))]
    assert axial == pytest.approx(expected, rel=1e-4)


# --- universal files ---------------------------------------------------------------------------------------------
def test_export_uff_is_read_back_by_pyuff(tmp_path, capsys, cem_structure, cem_modes):
    pyuff = pytest.importorskip("pyuff")
    out = tmp_path / "cem.uff"
    code, stdout, err = run_cli(["export", "uff", "--out", str(out), "--modes", "7,8,9"], capsys)
    assert code == 0, err
    sets = pyuff.UFF(str(out)).read_sets()
    types = [s["type"] for s in sets]
    assert types[:2] == [164, 2411] and types.count(55) == 3 and 82 in types
    nodes = sets[1]
    n = len(cem_structure.definition.node_names)
    np.testing.assert_allclose(np.column_stack([nodes["x"], nodes["y"], nodes["z"]])[:n], cem_structure.xyz,
                               rtol=0, atol=1e-12)
    for s, number in zip([s for s in sets if s["type"] == 55], (7, 8, 9)):
        assert s["mode_n"] == number
        assert s["freq"] == pytest.approx(cem_modes.freq_hz[number - 1], rel=1e-5)  # E13.5 in the file
        phi = cem_modes.phi[:, number - 1]
        got = np.column_stack([s["r1"], s["r2"], s["r3"]])[:n].ravel()
        np.testing.assert_allclose(got, phi[:3 * n], rtol=1e-5, atol=1e-5 * np.abs(phi).max())


def test_test_records_in_uff_carry_units_and_stations(tmp_path, cem_structure):
    pyuff = pytest.importorskip("pyuff")
    from cemsim.exchange.uff import plant_channel, write_test_uff

    channels = [plant_channel(cem_structure, n) for n in ("accel_3", "thruster_3", "oss1_x")]
    assert [c.unit for c in channels] == ["m/s^2", "V", "rad"]
    assert channels[0].direction == 2 and channels[2].direction == 4  # accelerometer 3 lateral; OSS #1 x rotation
    t = np.arange(64) / 350.0
    rng = np.random.default_rng(3)
    records = rng.standard_normal((64, 3))
    f = np.linspace(0.0, 10.0, 21)
    frf = (1.0 + 2.0j) * rng.standard_normal((21, 1, 1))
    path = write_test_uff(tmp_path / "test.uff", cem_structure, t=t, records=records, channels=channels, f_hz=f,
                          frf=frf, outputs=channels[:1], inputs=channels[1:2])
    functions = [s for s in pyuff.UFF(str(path)).read_sets() if s["type"] == 58]
    assert [s["func_type"] for s in functions] == [1, 1, 1, 4]
    assert [s["ordinate_axis_units_lab"].strip() for s in functions] == ["m/s^2", "V", "rad", "(m/s^2)/V"]
    for k in range(3):
        np.testing.assert_allclose(functions[k]["data"], records[:, k], rtol=1e-10)  # ASCII E20.12
    np.testing.assert_allclose(functions[3]["data"], frf[:, 0, 0], rtol=1e-10)
    np.testing.assert_allclose(functions[3]["x"], f, rtol=1e-12)
    assert functions[3]["rsp_node"] == channels[0].node and functions[3]["ref_node"] == channels[1].node


def test_simulate_random_writes_its_records_to_uff(tmp_path, capsys):
    import json

    pyuff = pytest.importorskip("pyuff")
    out = tmp_path / "random.uff"
    code, stdout, err = run_cli(["simulate", "h2-a1.4", "--duration", "4", "--uff", str(out), "--json"], capsys)
    assert code == 0, err
    result = json.loads(stdout)
    functions = {s["id1"].strip(): s for s in pyuff.UFF(str(out)).read_sets() if s["type"] == 58}
    los = functions["oss1_x"]
    assert los["ordinate_axis_units_lab"].strip() == "rad" and los["abscissa_inc"] == pytest.approx(1 / 350)
    assert np.sqrt(np.mean(los["data"] ** 2)) == pytest.approx(result["rms_arcsec"]["oss1x"] * ARCSEC, rel=1e-9)
    assert np.sqrt(np.mean(functions["u_thruster_1"]["data"] ** 2)) == pytest.approx(result["rms_volts"][0], rel=1e-9)
    assert functions["accel_3"]["ordinate_axis_units_lab"].strip() == "m/s^2"
    assert functions["u_thruster_1"]["ordinate_axis_units_lab"].strip() == "V"
    assert functions["u_thruster_1"]["rsp_node"] == 1 and functions["u_thruster_1"]["rsp_dir"] == 3


# --- pictures ----------------------------------------------------------------------------------------------------
def test_continuous_phase_is_the_wrapped_phase_without_spurious_turns(evaluation_plant):
    """The FRF plots' phase: equal to the response's phase modulo 360 deg, continuous, and no 360-deg turns where
    np.unwrap adds them (oss1_y/thruster_3 on a 2500-point grid: -3110 deg at 30 Hz)."""
    from cemsim.viz.plots import _continuous_phase_deg

    f = np.geomspace(0.05, 30.0, 2500)
    h = evaluation_plant.frequency_response(f, ["thruster_3"], ["oss1_y"]).response[0, 0]
    phase = _continuous_phase_deg(evaluation_plant, "oss1_y", "thruster_3", f, h)
    assert np.max(np.abs(np.angle(np.exp(1j * np.radians(phase)) / np.exp(1j * np.angle(h))))) < np.radians(1e-3)
    assert abs(phase[0]) <= 180.0
    # the lag at 30 Hz is bounded by the poles above the zeros: relative degree 3 (thruster lag, Bessel filter...)
    # plus the Pade delay's phase, far from the naive unwrap's -3110 deg
    assert phase.min() > -540.0
    naive = np.degrees(np.unwrap(np.angle(h)))
    assert naive.min() < phase.min() - 360.0  # the route it replaces does add turns here


def test_model_mac_of_a_model_with_itself_and_a_copy_of_its_file(tmp_path, free_truss, free_truss_modes):
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure
    from cemsim.structure.nastran import write_bdf
    from cemsim.viz.plots import model_mac

    phi = free_truss_modes.phi[:, 6:16]
    m = model_mac(free_truss, phi, free_truss, phi)
    np.testing.assert_allclose(np.diag(m), 1.0, rtol=0, atol=1e-12)
    assert np.all(m <= 1 + 1e-12)
    # a second model of the same truss (written by cemsim as a NASTRAN deck): the same modes, node for node
    write_bdf(free_truss.definition, tmp_path / "free.bdf")
    other = build_structure(str(tmp_path / "free.bdf"))
    m2 = model_mac(free_truss, phi, other, solve_modes(other, fmax=120.0).phi[:, 6:16])
    assert np.min(np.max(m2, axis=1)) > 1 - 1e-8


def test_plot_mac_cli_automac_at_the_stations(tmp_path, capsys):
    out = tmp_path / "mac.png"
    code, stdout, err = run_cli(["plot", "mac", "--versus", "self", "--dofs", "stations", "--fmax", "3",
                                 "--out", str(out)], capsys)
    assert code == 0, err
    assert out.stat().st_size > 10_000 and "AutoMAC" in stdout and "largest off-diagonal" in stdout
    code, _, err = run_cli(["plot", "model", "--versus", "self", "--out", str(out)], capsys)
    assert code == 2 and "--versus" in err
