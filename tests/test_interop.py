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
