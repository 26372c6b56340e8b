"""Saved controllers: a designed controller written to a ``.npz`` file and read back for the time-domain tests.

``cemsim design NAME --save PATH`` writes one; ``cemsim simulate PATH`` (and :mod:`cemsim.timedomain`) read it.
The file holds the discrete controller that the 350 Hz real-time computer runs (``A B C D dt``, u = -(C x + D y)),
its continuous form (``Ac Bc Cc Dc``), the signal names (inputs ``accel_1..8`` in in/s^2 or ``vel_*`` in in/s,
outputs ``thruster_1..8`` in V), the plant it was designed for (``undamped`` or ``damped`` with a damper
``layout``), its role (``control`` or ``lac``, an LVF inner loop; optional, files without it are
``control``) and a format version. Reading checks every key, shape and value and names the file and key of
whatever is wrong (:class:`~cemsim.errors.ModelFileError`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from cemsim.errors import CemsimError, ModelFileError

__all__ = ["FORMAT_VERSION", "controller_from", "load_controller", "save_controller"]

FORMAT_VERSION = 1
_CONVENTION = "u = -(C x + D y) (negative feedback)"


def save_controller(controller, path):
    """Write ``controller`` (:class:`cemsim.control.Controller`) to ``path`` (``.npz``).

    Raises
    ------
    CemsimError
        If the file cannot be written.
    """
    d, c = controller.discrete, controller.statespace
    data = dict(
        cemsim_controller=np.array(FORMAT_VERSION),
        A=np.asarray(d.A, float), B=np.asarray(d.B, float), C=np.asarray(d.C, float), D=np.asarray(d.D, float),
        dt=np.array(float(d.dt)),
        Ac=np.asarray(c.A, float), Bc=np.asarray(c.B, float), Cc=np.asarray(c.C, float), Dc=np.asarray(c.D, float),
        inputs=np.array(list(d.input_labels)), outputs=np.array(list(d.output_labels)),
        name=np.array(controller.name), plant=np.array(getattr(controller, "plant", "undamped")),
        layout=np.array(getattr(controller, "layout", None) or ""), method=np.array(controller.method),
        role=np.array(getattr(controller, "role", "control")),
        convention=np.array(_CONVENTION), input_units=np.array("in/s^2 (accel_*), in/s (vel_*)"),
        output_units=np.array("V"),
    )
    try:
        with open(path, "wb") as fh:  # np.savez would append ".npz" to a path without it
            np.savez(fh, **data)
    except OSError as exc:
        raise CemsimError(f"cannot write {path}: {exc}") from None


def _array(npz, path, key, ndim=None):
    if key not in npz.files:
        raise ModelFileError(path, key, "missing (not a controller saved by `cemsim design --save`?)")
    value = npz[key]
    if ndim is not None:
        if value.dtype.kind not in "fiu" or value.ndim != ndim:
            raise ModelFileError(path, key, f"must be a {ndim}-D numeric array, got {value.dtype} of shape "
                                            f"{value.shape}")
        value = value.astype(float)
        if not np.all(np.isfinite(value)):
            raise ModelFileError(path, key, "holds non-finite values")
    return value


def _text(npz, path, key):
    value = _array(npz, path, key)
    if value.ndim != 0 or value.dtype.kind not in "US":
        raise ModelFileError(path, key, "must be a text value")
    return str(value)


def load_controller(path):
    """Read a controller saved by :func:`save_controller`.

    Returns
    -------
    cemsim.control.Controller
        ``statespace`` (continuous) and ``discrete`` (dt = 1/sample rate) with the saved signal names; ``plant`` and
        ``layout`` as designed.

    Raises
    ------
    ModelFileError
        Unreadable file, missing key, wrong shape, non-finite values, inconsistent dimensions or signal names.
    """
    import control

    from cemsim.control.h2 import Controller

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, None, "no such file")
    if not zipfile.is_zipfile(path):  # numpy would read any other file as a pickle and advise allow_pickle
        raise ModelFileError(path, None, "not a readable .npz file (not a zip archive of arrays, as "
                                         "`cemsim design --save` writes)")
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(path, None, f"not a readable .npz file ({exc})") from None
    with npz:
        version = _array(npz, path, "cemsim_controller", 0)
        if int(version) != FORMAT_VERSION:
            raise ModelFileError(path, "cemsim_controller", f"format {int(version)} is not {FORMAT_VERSION}")
        mats = {k: _array(npz, path, k, 2) for k in ("A", "B", "C", "D", "Ac", "Bc", "Cc", "Dc")}
        dt = float(_array(npz, path, "dt", 0))
        inputs = [str(s) for s in _array(npz, path, "inputs")]
        outputs = [str(s) for s in _array(npz, path, "outputs")]
        name, plant, layout = (_text(npz, path, k) for k in ("name", "plant", "layout"))
        method = _text(npz, path, "method")
        role = _text(npz, path, "role") if "role" in npz.files else "control"  # optional: files before it
    if not (dt > 0):
        raise ModelFileError(path, "dt", f"sample period must be positive, got {dt}")
    for keys in (("A", "B", "C", "D"), ("Ac", "Bc", "Cc", "Dc")):
        A, B, C, D = (mats[k] for k in keys)
        n = A.shape[0]
        if A.shape != (n, n) or B.shape != (n, len(inputs)) or C.shape != (len(outputs), n) or \
                D.shape != (len(outputs), len(inputs)):
            raise ModelFileError(path, "/".join(keys), f"inconsistent shapes {A.shape}, {B.shape}, {C.shape}, "
                                                      f"{D.shape} for {len(inputs)} inputs and {len(outputs)} outputs")
    if not inputs or not all(s.startswith(("accel_", "vel_")) for s in inputs):
        raise ModelFileError(path, "inputs", f"must be accel_* or vel_* signals, got {inputs}")
    if not outputs or not all(s.startswith("thruster_") for s in outputs):
        raise ModelFileError(path, "outputs", f"must be thruster_* signals, got {outputs}")
    if plant not in ("undamped", "damped"):
        raise ModelFileError(path, "plant", f"must be 'undamped' or 'damped', not {plant!r}")
    if plant == "damped" and not layout:
        raise ModelFileError(path, "layout", "a controller for the damped plant names its damper layout")
    if role not in ("control", "lac"):
        raise ModelFileError(path, "role", f"must be 'control' or 'lac', not {role!r}")
    sysname = name.replace(".", "_")  # python-control refuses '.' in system names
    cont = control.ss(mats["Ac"], mats["Bc"], mats["Cc"], mats["Dc"], 0, inputs=inputs, outputs=outputs,
                      name=sysname)
    disc = control.ss(mats["A"], mats["B"], mats["C"], mats["D"], dt, inputs=inputs, outputs=outputs,
                      name=f"{sysname}_d")
    return Controller(name=name, statespace=cont, discrete=disc, sample_rate_hz=1.0 / dt, method=method,
                      plant=plant, layout=layout or None, role=role)


def controller_from(name_or_path, modes=None):
    """A saved controller (a path ending in ``.npz``) or one designed from a specification on ``modes``.

    With ``modes=None`` a saved file is loaded and a specification is only checked (its file is read and its kind
    known; None is returned), so that bad input fails before a structure is built.
    """
    from cemsim.control import build_controller, controller_kind

    if str(name_or_path).lower().endswith(".npz"):
        return load_controller(name_or_path)
    if modes is None:
        controller_kind(name_or_path)
        return None
    return build_controller(name_or_path, modes)
