"""Time-domain tests of the CEM on the reduced modal model: the 350 Hz digital loop (:mod:`.loop`), the report's
random, dwell, free-decay, closed-loop FRF/ERA and CPOT tests (:mod:`.experiments`) and ERA identification
(:mod:`.era`).

Controllers come from a design (:func:`cemsim.control.build_controller`) or from a saved file
(:func:`cemsim.control.saved.load_controller`, written by ``cemsim design NAME --save PATH``).
"""

from cemsim.timedomain.era import EraModes, era, era_modes, frf_markov, h1_frf
from cemsim.timedomain.experiments import (
    CpotResult,
    DecayResult,
    DwellResult,
    FrfResult,
    RandomResult,
    cpot_test,
    decay_test,
    dwell_test,
    frf_test,
    random_test,
)
from cemsim.timedomain.loop import DigitalLoop, digital_loop

__all__ = ["CpotResult", "DecayResult", "DigitalLoop", "DwellResult", "EraModes", "FrfResult", "RandomResult",
           "cpot_test", "decay_test", "digital_loop", "dwell_test", "era", "era_modes", "frf_markov", "frf_test",
           "h1_frf", "random_test"]
