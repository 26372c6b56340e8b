"""Modal-form frequency response of the CEM plant against python-control's ``frequency_response``.

Target (issue 5): the 8 x 14 response (8 thruster commands -> 8 accelerometers + 6 OSS LOS) at 2,000
frequencies for 65 modes in under 50 ms, including the thruster, Bessel filter and Padé delay blocks. The
plant keeps every mode below 30 Hz, at least the issue's 65 (74 with the current cem_phase2: a larger
problem than the target's). Baseline, measured in the same run: python-control 0.10's
``frequency_response`` of ``plant.to_statespace()`` (the same system; slycot ``tb05ad``).
Accuracy: the modal response must equal a dense complex solve of the same state-space matrices at every
frequency to 1e-10 of each channel's peak (measured 2e-12). python-control's ``tb05ad`` route is looser: on
this 188-state plant with 0.1 % damped modes it is off by ~1e-7 of the peak where a 30-digit mpmath solve and
the dense solve agree with the modal sum to 1e-15 (27.65 Hz, accel_1 / thruster_6); so it is held to a sanity
bound of 1e-6 only (the same system), and its deviation is reported (see tests/test_plant.py).

Run: python benchmarks/bench_frf.py [--json] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

import numpy as np
from _timing import best_of

TARGET_S = 0.050


def run(repeats=3):
    import control

    from cemsim.modal import solve_modes
    from cemsim.plant import plant_from_modes
    from cemsim.structure import build_structure

    structure = build_structure()
    plant = plant_from_modes(solve_modes(structure), identified=True)
    f = np.logspace(-2, np.log10(100.0), 2000)
    plant.frequency_response(f[:10])  # warm-up (imports, BLAS threads)
    t_modal, modal = best_of(lambda: plant.frequency_response(f), max(repeats, 5))
    sys_ss = plant.to_statespace(units="si")  # the modal FRF is in SI
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_pc, pc = best_of(lambda: control.frequency_response(sys_ss, 2 * np.pi * f).frdata, 1)
    peak = np.abs(modal.response).max(axis=2, keepdims=True)
    scale = np.abs(modal.response) + peak
    A, B, C, D = (np.asarray(m) for m in (sys_ss.A, sys_ss.B, sys_ss.C, sys_ss.D))
    eye = np.eye(A.shape[0])
    dense = np.stack([C @ np.linalg.solve(2j * np.pi * fk * eye - A, B) + D for fk in f], axis=2)
    error = float(np.max(np.abs(dense - modal.response) / scale))
    error_pc = float(np.max(np.abs(pc - modal.response) / scale))
    shape = list(modal.response.shape)
    passed = bool(t_modal < TARGET_S and shape == [14, 8, 2000] and plant.n_modes >= 65 and error < 1e-10
                  and error_pc < 1e-6)
    return {
        "benchmark": "frf",
        "passed": passed,
        "summary": (f"8x14 FRF, 2000 freqs, {plant.n_modes} modes, {plant.n_states()} states: modal "
                    f"{1e3 * t_modal:.1f} ms (target < {1e3 * TARGET_S:.0f}), python-control "
                    f"{1e3 * t_pc:.0f} ms, ratio {t_pc / t_modal:.0f}x, max diff {error:.1e} of peak against a "
                    f"dense solve (python-control {error_pc:.1e})"),
        "modal_s": t_modal,
        "python_control_s": t_pc,
        "ratio_python_control_over_modal": t_pc / t_modal,
        "target_s": TARGET_S,
        "n_modes": plant.n_modes,
        "n_states": plant.n_states(),
        "shape": shape,
        "max_relative_difference": error,
        "max_relative_difference_python_control": error_pc,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    result = run(args.repeats)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(result["summary"])
        for key in ("modal_s", "python_control_s", "ratio_python_control_over_modal", "n_modes", "n_states",
                    "max_relative_difference", "max_relative_difference_python_control"):
            print(f"  {key:<34} {result[key]:.4g}")
        print("PASS" if result["passed"] else "FAIL")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
