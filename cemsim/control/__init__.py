"""Control design for the CEM: frequency-shaped H2/LQG synthesis (report §3.3) and its weights.

>>> from cemsim.control import REPORT_FILTERS
>>> sorted(REPORT_FILTERS)
['f1', 'f2a', 'f2b', 'f_los']
"""

from cemsim.control.h2 import (
    CONTROLLER_DIR,
    Controller,
    H2Spec,
    SynthesisError,
    SynthesisModel,
    check_synthesis_conditions,
    closed_loop,
    design_h2,
    discretize,
    h2_cost,
    h2_synthesis,
    load_h2_spec,
    lqg_synthesis,
    synthesis_model,
)
from cemsim.control.weights import (
    REPORT_FILTER_SPECS,
    REPORT_FILTERS,
    FilterSpec,
    WeightError,
    check_weight,
    diagonal_weight,
    first_order_rolloff,
    second_order_rolloff,
    weight_channel,
)
from cemsim.errors import CemsimError

__all__ = [
    "CONTROLLER_DIR", "Controller", "FilterSpec", "H2Spec", "REPORT_FILTERS", "REPORT_FILTER_SPECS", "SynthesisError",
    "SynthesisModel", "WeightError", "check_synthesis_conditions", "check_weight", "closed_loop", "design_h2",
    "diagonal_weight", "discretize", "first_order_rolloff", "h2_cost", "h2_synthesis", "load_h2_spec",
    "lqg_synthesis", "second_order_rolloff", "synthesis_model", "weight_channel", "build_controller",
    "controller_kind", "load_spec",
]


def controller_kind(name_or_path):
    """The ``[controller] kind`` of a controller file ("h2", "lvf", ...)."""
    from cemsim.control.specfile import read_controller
    from cemsim.errors import ModelFileError

    path, raw = read_controller(name_or_path)
    # like the H2 loader, a file without a kind is an H2 specification (whose loader then checks every key)
    kind = raw.get("controller", {}).get("kind", "h2") if isinstance(raw.get("controller"), dict) else "h2"
    if kind not in ("h2", "lvf"):
        raise ModelFileError(path, "controller.kind", f"must be 'h2' or 'lvf', not {kind!r}")
    return kind


def load_spec(name_or_path):
    """The checked specification of a controller file (:class:`H2Spec` or :class:`~cemsim.control.lvf.LvfSpec`):
    every key and value of the file is checked, without building anything (a bad file fails before the model)."""
    if controller_kind(name_or_path) == "lvf":
        from cemsim.control.lvf import load_lvf_spec

        return load_lvf_spec(name_or_path)
    return load_h2_spec(name_or_path)


def build_controller(name_or_path, modes, tuned=False):
    """Load a controller file and build the controller: H2 synthesis on ``modes`` or the LVF law.

    ``tuned``: an H2 specification's ``[tuned]`` weight factors (:meth:`H2Spec.tuned`) instead of the report's
    weights as printed.
    """
    if controller_kind(name_or_path) == "lvf":
        if tuned:
            raise CemsimError(f"{name_or_path}: tuned weights belong to H2 specifications; an LVF's gains are "
                              "redesigned with --optimize-gains")
        from cemsim.control.lvf import load_lvf_spec, lvf_controller

        return lvf_controller(load_lvf_spec(name_or_path))
    spec = load_h2_spec(name_or_path)
    return design_h2(spec.tuned() if tuned else spec, modes)
