"""The plant's matrices written for other tools: NumPy ``.npz`` or MATLAB ``.mat`` (``cemsim plant --save``).

The file holds the continuous plant ``A B C D`` (thruster commands in V -> outputs) and its zero-order-hold
discretization ``Ad Bd Cd Dd`` at the sample period ``Ts`` (s), the signal names (``inputs``, ``outputs``,
``states``) and the unit of every input and output (``input_units``, ``output_units``), the modes kept
(``mode_numbers``, ``freq_hz``, ``damping_ratio``) and a text ``description``. In MATLAB::

    p = load('cem.mat'); G = ss(p.A, p.B, p.C, p.D, 'InputName', p.inputs, 'OutputName', p.outputs);

By default the outputs are in the units of the report and of cemsim's controllers (accelerations in/s^2,
velocities in/s, LOS arc-sec), as :meth:`cemsim.plant.ModalPlant.to_statespace` exports them, so a controller
saved by ``cemsim design --save`` connects to this plant by name; ``units="si"`` writes m/s^2, m/s, rad under the
``_si`` names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cemsim.errors import CemsimError

__all__ = ["PLANT_FORMATS", "plant_arrays", "save_plant"]

#: File suffixes :func:`save_plant` writes.
PLANT_FORMATS = (".npz", ".mat")


def plant_arrays(plant, units="report"):
    """The arrays :func:`save_plant` writes (a dict of numpy arrays; text as str arrays)."""
    cont = plant.to_statespace("s", units=units)
    disc = plant.to_statespace("z", units=units)
    unit_of = plant.signal_units(units)
    outputs = list(cont.output_labels)
    description = (f"cemsim plant {plant.source}: {cont.nstates} states, continuous (A, B, C, D) and zero-order "
                   f"hold at Ts = {plant.sample_period:.6g} s (Ad, Bd, Cd, Dd); inputs thruster commands (V); "
                   f"outputs in {units} units (output_units); x' = A x + B u, y = C x + D u")
    return dict(
        A=np.asarray(cont.A, float), B=np.asarray(cont.B, float), C=np.asarray(cont.C, float),
        D=np.asarray(cont.D, float), Ad=np.asarray(disc.A, float), Bd=np.asarray(disc.B, float),
        Cd=np.asarray(disc.C, float), Dd=np.asarray(disc.D, float), Ts=np.array(float(plant.sample_period)),
        inputs=np.array(list(cont.input_labels)), outputs=np.array(outputs),
        states=np.array(list(cont.state_labels)),
        input_units=np.array([unit_of[n] for n in plant.inputs]),
        output_units=np.array([unit_of[n] for n in plant.outputs]),
        units=np.array(units), mode_numbers=np.asarray(plant.mode_numbers, int),
        freq_hz=np.asarray(plant.freq_hz, float), damping_ratio=np.asarray(plant.zeta, float),
        sample_rate_hz=np.array(float(plant.sample_rate_hz)), source=np.array(plant.source),
        description=np.array(description),
    )


def save_plant(plant, path, units="report"):
    """Write ``plant``'s matrices, signal names and units to ``path`` (``.npz`` or ``.mat``).

    Parameters
    ----------
    plant : cemsim.plant.ModalPlant
    path : str or Path
        ``.npz`` (numpy) or ``.mat`` (MATLAB 5, scipy.io.savemat: text lists become cell arrays).
    units : {"report", "si"}
        Output units (see :meth:`~cemsim.plant.ModalPlant.to_statespace`).

    Returns
    -------
    Path

    Raises
    ------
    CemsimError
        For another suffix or a file that cannot be written.
    """
    path = Path(path)
    if path.suffix not in PLANT_FORMATS:
        given = path.suffix or "a path without a suffix"
        raise CemsimError(f"{path}: the plant is written as {' or '.join(PLANT_FORMATS)}, not {given}")
    data = plant_arrays(plant, units)
    from cemsim.io.atomic import atomic_open

    try:
        with atomic_open(path, "wb") as fh:  # np.savez / savemat would append a suffix to a path without it
            if path.suffix == ".npz":
                np.savez(fh, **data)
            else:
                import scipy.io

                cells = {k: (np.array(list(v), dtype=object) if v.dtype.kind == "U" and v.ndim == 1 else v)
                         for k, v in data.items()}
                scipy.io.savemat(fh, {k: (str(v) if v.dtype.kind == "U" and v.ndim == 0 else v)
                                      for k, v in cells.items()}, do_compression=True, oned_as="column")
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None
    return path
