"""Modal-form frequency response of the CEM plant against python-control's ``frequency_response``.

Target (issue 5): the 8 x 14 response (8 thruster commands -> 8 accelerometers + 6 OSS LOS) at 2,000
frequencies for 65 modes in under 50 ms, including the thruster, Bessel filter and Padé delay blocks. The
plant keeps every mode below 30 Hz, at least the issue's 65 (74 with the current cem_phase2: a larger
problem than the target's). Baseline, measured in the same run: python-control 0.10's
``frequency_response`` of ``plant.to_statespace()`` (the same system; slycot ``tb05ad``).
The two must agree to 1e-7 of each channel's peak (python-control is the looser of the two routes;
see tests/test_plant.py).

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
    sys_ss = plant.to_statespace()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_pc, pc = best_of(lambda: control.frequency_response(sys_ss, 2 * np.pi * f).frdata, 1)
    peak = np.abs(modal.response).max(axis=2, keepdims=True)
    error = float(np.max(np.abs(pc - modal.response) / (np.abs(modal.response) + peak)))
    shape = list(modal.response.shape)
    passed = bool(t_modal < TARGET_S and shape == [14, 8, 2000] and plant.n_modes >= 65 and error < 1e-7)
    return {
        "benchmark": "frf",
        "passed": passed,
        "summary": (f"8x14 FRF, 2000 freqs, {plant.n_modes} modes, {plant.n_states()} states: modal "
                    f"{1e3 * t_modal:.1f} ms (target < {1e3 * TARGET_S:.0f}), python-control "
                    f"{1e3 * t_pc:.0f} ms, ratio {t_pc / t_modal:.0f}x, max diff {error:.1e} of peak"),
        "modal_s": t_modal,
        "python_control_s": t_pc,
        "ratio_python_control_over_modal": t_pc / t_modal,
        "target_s": TARGET_S,
        "n_modes": plant.n_modes,
        "n_states": plant.n_states(),
        "shape": shape,
        "max_relative_difference": error,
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
                    "max_relative_difference"):
            print(f"  {key:<34} {result[key]:.4g}")
        print("PASS" if result["passed"] else "FAIL")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
