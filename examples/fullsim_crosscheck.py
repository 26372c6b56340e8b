"""Time-domain cross-check of the full exudyn model against the reduced modal model (cemsim.fullsim).

Band-limited random thruster forces (1 N RMS per thruster, 0-10 Hz) drive both models at 350 Hz, open
loop and with the report's LVF 1.1 (flown first-order pseudo-integrator, Table 3.4 gains) closed around
the eight accelerometers with a one-sample computational delay. Printed: the relative RMS error of the
difference below 10 Hz per output and the full model's real-time factor; with ``--measure`` also the
convergence with the integrator step and with the modes kept.

Run as ``python examples/fullsim_crosscheck.py`` for a quick look (0.5 s of simulated time), or with
``--measure`` for the tables quoted in cemsim/fullsim.py (10 s runs; ~5 min on 2 cores). The errors are
broadband (integrator, modal truncation) while the resonant response builds up over the record, so a short
window shows them larger: the acceptance of tests/test_fullsim.py (LOS 2 %, accelerometers 15 %) is for 4 s.
"""

import argparse
import time

import numpy as np

from cemsim import fullsim as fs
from cemsim.control.lvf import load_lvf_spec, lvf_controller
from cemsim.structure import build_structure


def summary(errors):
    acc = [v for k, v in errors.items() if k.startswith("accel")]
    los = [v for k, v in errors.items() if k.startswith("oss")]
    return f"accelerometers max {100 * max(acc):5.2f} % (median {100 * np.median(acc):5.2f} %), " \
           f"LOS max {100 * max(los):5.2f} %"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--measure", action="store_true", help="10 s runs and convergence tables")
    args = parser.parse_args(argv)
    structure = build_structure()
    duration = 10.0 if args.measure else 0.5
    n = int(round(duration * fs.SAMPLE_RATE_HZ))
    forces = fs.band_limited_forces(n, band_hz=10.0, rms_n=1.0, seed=1)
    lvf = fs.si_controller(lvf_controller(load_lvf_spec("lvf-1.1").flown()))
    model = fs.FullModel(structure, fs.DEFAULT_STIFFNESS_DAMPING)
    print(f"{duration:g} s, h = 1/{int(fs.SAMPLE_RATE_HZ * fs.DEFAULT_STEPS_PER_SAMPLE)} s, "
          f"beta = {fs.DEFAULT_STIFFNESS_DAMPING:g} s")
    for label, controller in (("open loop", None), ("closed loop (LVF 1.1 flown)", lvf)):
        t0 = time.perf_counter()
        modal = fs.simulate_modal(structure, forces, controller=controller)
        t_modal = time.perf_counter() - t0
        full = fs.simulate_full(structure, forces, controller=controller, full_model=model)
        errors = fs.compare(full, modal)
        print(f"{label}: {summary(errors)}")
        print("   " + " ".join(f"{k} {100 * v:.2f}%" for k, v in errors.items()))
        print(f"   full model: real-time factor {full.info['real_time_factor']:.2f} "
              f"({full.info['wall_time_s']:.1f} s wall for {duration:g} s); modal model {t_modal:.2f} s wall")
    if not args.measure:
        print(f"({duration:g} s is a quick look: the relative errors fall as the record grows; tests/test_fullsim.py "
              "holds 4 s to LOS 2 %, accelerometers 15 %; --measure runs 10 s and the convergence tables)")
        return
    # convergence with the integrator step: 1 s, every step against the finest and against the modal model
    n1 = int(fs.SAMPLE_RATE_HZ)
    modal = fs.simulate_modal(structure, forces[:n1])
    runs = {sps: fs.simulate_full(structure, forces[:n1], steps_per_sample=sps, full_model=model)
            for sps in (1, 2, 4, 8, 16, 32)}
    print("integrator step convergence (1 s open loop): h, max accel / LOS error vs h = 1/11200 s, vs modal")
    for sps, run in runs.items():
        ref = fs.compare(runs[32], run)
        print(f"   h = 1/{int(350 * sps):5d} s  vs finest: {summary(ref)};  vs modal: {summary(fs.compare(run, modal))}"
              f";  real-time factor {run.info['real_time_factor']:.2f}")
    print("modes kept (1 s open loop, h = 1/11200 s full model as reference)")
    for fmax in (10.0, 15.0, 30.0, 60.0, 120.0):
        m = fs.simulate_modal(structure, forces[:n1], fmax_hz=fmax)
        print(f"   modes below {fmax:5.0f} Hz ({m.info['n_modes']:3d}): {summary(fs.compare(runs[32], m))}")


if __name__ == "__main__":
    main()
