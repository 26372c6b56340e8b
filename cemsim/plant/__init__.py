"""The CEM plant: modal state-space model with thruster, sensor and delay blocks (report §2.2.2-2.2.6).

>>> from cemsim.plant import bessel_filter, pade_delay
>>> round(bessel_filter(100.0).dc_gain, 9), round(pade_delay(1 / 350).dc_gain, 9)
(1.0, 1.0)
"""

from cemsim.plant.blocks import (
    SAMPLE_RATE_HZ,
    THRUSTER_BREAK_RAD_S,
    THRUSTER_GAIN_LB_PER_V,
    TransferFunction,
    bessel_filter,
    pade_delay,
    printed_bessel_filter,
    thruster_gains_si,
    w_transform,
    zoh_discretize,
)
from cemsim.plant.build import (
    DEFAULT_DAMPING,
    TABLE_2_1_IDENTIFIED,
    TABLE_2_3_IDENTIFIED,
    build_plant,
    damped_modal_data,
    damped_plant,
    identified_damped_overrides,
    identified_overrides,
    inherent_damped_overrides,
    plant_from_modes,
    station_rotation,
)
from cemsim.plant.model import (
    SIGNAL_UNITS,
    ModalPlant,
    PlantResponse,
    SignalError,
    report_scale,
    report_unit,
    signal_unit,
)

__all__ = [
    "DEFAULT_DAMPING", "SAMPLE_RATE_HZ", "TABLE_2_1_IDENTIFIED", "TABLE_2_3_IDENTIFIED", "THRUSTER_BREAK_RAD_S",
    "THRUSTER_GAIN_LB_PER_V", "ModalPlant", "PlantResponse", "SignalError", "TransferFunction", "bessel_filter",
    "build_plant", "damped_modal_data", "damped_plant", "identified_damped_overrides", "identified_overrides",
    "inherent_damped_overrides", "pade_delay", "plant_from_modes", "printed_bessel_filter", "report_scale",
    "report_unit", "station_rotation", "SIGNAL_UNITS", "signal_unit",
    "thruster_gains_si", "w_transform", "zoh_discretize",
]
