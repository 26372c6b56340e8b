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

import math
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np

from cemsim.control.specfile import SAMPLE_RATE_RANGE_HZ
from cemsim.errors import ModelFileError
from cemsim.io.atomic import atomic_open
from cemsim.io.files import check_regular

__all__ = ["FORMAT_VERSION", "MAX_ENTRY", "controller_from", "load_controller", "save_controller"]

FORMAT_VERSION = 1
_CONVENTION = "u = -(C x + D y) (negative feedback)"
#: Limits of a saved controller file: its size, the members of the archive and their (uncompressed) sizes, the
#: magnitude of a matrix entry (the shipped designs' largest is 1.2e3) and the number of states.
MAX_FILE_BYTES = 256 * 1024 * 1024
MAX_MEMBERS = 64
MAX_MEMBER_BYTES = 64 * 1024 * 1024
MAX_ENTRY = 1e12
MAX_STATES = 5000
#: What reading a damaged archive member raises: a bad CRC (BadZipFile), a truncated or object member
#: (ValueError, EOFError), a corrupt deflate stream (zlib.error), an I/O error, a .npy header numpy cannot parse
#: (SyntaxError, tokenize.TokenError), an array too large for memory.
_MEMBER_ERRORS = (zipfile.BadZipFile, ValueError, EOFError, zlib.error, OSError, NotImplementedError,
                  RuntimeError, SyntaxError, tokenize.TokenError, MemoryError)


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
    with atomic_open(path, "wb") as fh:  # np.savez would append ".npz" to a path without it
        np.savez(fh, **data)


def _array(npz, path, key, ndim=None):
    if key not in npz.files:
        raise ModelFileError(path, key, "missing (not a controller saved by `cemsim design --save`?)")
    try:  # the members of an .npz are read (and their CRC checked) only here
        value = npz[key]
    except _MEMBER_ERRORS as exc:
        raise ModelFileError(path, key, f"unreadable archive member ({' '.join(str(exc).split())})") from None
    if not isinstance(value, np.ndarray):  # numpy returns the raw bytes of a member that is not a .npy array
        raise ModelFileError(path, key, "archive member is not a numpy array (.npy)")
    if ndim is not None:
        if value.dtype.kind not in "fiu" or value.ndim != ndim:
            raise ModelFileError(path, key, f"must be a {ndim}-D numeric array, got {value.dtype} of shape "
                                            f"{value.shape}")
        value = value.astype(float)
        if not np.all(np.isfinite(value)):
            raise ModelFileError(path, key, "holds non-finite values")
        if value.size and np.abs(value).max() > MAX_ENTRY:
            raise ModelFileError(path, key, f"holds entries beyond the sane magnitude {MAX_ENTRY:g} (largest "
                                            f"{np.abs(value).max():.3g})")
    return value


def _text(npz, path, key):
    value = _array(npz, path, key)
    if value.ndim != 0 or value.dtype.kind not in "US":
        raise ModelFileError(path, key, "must be a text value")
    return str(value)


def _names(npz, path, key):
    """A 1-D array of distinct signal names."""
    value = _array(npz, path, key)
    if value.ndim != 1 or value.dtype.kind not in "US" or not value.size:
        raise ModelFileError(path, key, f"must be a 1-D array of signal names, got {value.dtype} of shape "
                                        f"{value.shape}")
    names = [str(s) for s in value]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ModelFileError(path, key, f"names {', '.join(repeated)} more than once")
    return names


def _check_archive(path):
    """Refuse an archive that is not a plain set of .npy members of bounded size (before numpy reads it)."""
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ModelFileError(path, None, f"not a readable .npz file ({exc})") from None
    names = [i.filename for i in infos]
    if len(infos) > MAX_MEMBERS:
        raise ModelFileError(path, None, f"holds {len(infos)} archive members, more than a saved controller's "
                                         f"{MAX_MEMBERS}")
    if len(set(names)) != len(names):
        raise ModelFileError(path, None, "holds an archive member twice")
    for info in infos:
        key = info.filename.removesuffix(".npy")
        if info.file_size > MAX_MEMBER_BYTES:
            raise ModelFileError(path, key, f"archive member of {info.file_size / 2 ** 20:.0f} MiB, more than "
                                            f"{MAX_MEMBER_BYTES / 2 ** 20:.0f} MiB")
        if info.filename.endswith(".npy"):
            _check_npy_header(path, key, info)


def _check_npy_header(path, key, info):
    """The .npy header of an archive member, parsed before numpy reads the member: numpy allocates the array its
    header declares (a few bytes can ask for terabytes) and its header parser raises whatever a damaged header
    provokes. Any failure here is a malformed member."""
    from numpy.lib import format as npy

    try:
        with zipfile.ZipFile(path) as zf, zf.open(info) as fh:
            version = npy.read_magic(fh)
            shape, _, dtype = (npy.read_array_header_1_0(fh) if version == (1, 0) else
                               npy.read_array_header_2_0(fh))
    except Exception as exc:  # a damaged header: ValueError, SyntaxError, TokenError, BadZipFile, zlib.error ...
        raise ModelFileError(path, key, f"unreadable archive member ({type(exc).__name__}: "
                                        f"{' '.join(str(exc).split())[:120]})") from None
    if dtype.hasobject:
        raise ModelFileError(path, key, "archive member holds Python objects (a pickle), not numbers or text")
    if math.prod(shape) * dtype.itemsize > info.file_size:
        raise ModelFileError(path, key, f"archive member declares a {shape} array of {dtype}, more than its "
                                        f"{info.file_size} bytes hold")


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
    check_regular(path, MAX_FILE_BYTES, "saved controller")  # missing, a folder, a FIFO, a device, too large
    if not zipfile.is_zipfile(path):  # numpy would read any other file as a pickle and advise allow_pickle
        raise ModelFileError(path, None, "not a readable .npz file (not a zip archive of arrays, as "
                                         "`cemsim design --save` writes)")
    _check_archive(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except _MEMBER_ERRORS as exc:
        raise ModelFileError(path, None, f"not a readable .npz file ({exc})") from None
    with npz:
        version = _array(npz, path, "cemsim_controller", 0)
        if version != FORMAT_VERSION:
            raise ModelFileError(path, "cemsim_controller", f"format {float(version):g} is not {FORMAT_VERSION}")
        mats = {k: _array(npz, path, k, 2) for k in ("A", "B", "C", "D", "Ac", "Bc", "Cc", "Dc")}
        dt = float(_array(npz, path, "dt", 0))
        inputs = _names(npz, path, "inputs")
        outputs = _names(npz, path, "outputs")
        name, plant, layout = (_text(npz, path, k) for k in ("name", "plant", "layout"))
        method = _text(npz, path, "method")
        role = _text(npz, path, "role") if "role" in npz.files else "control"  # optional: files before it
    if not 1.0 / SAMPLE_RATE_RANGE_HZ[1] <= dt <= 1.0 / SAMPLE_RATE_RANGE_HZ[0]:
        raise ModelFileError(path, "dt", f"the sample period must lie in {1.0 / SAMPLE_RATE_RANGE_HZ[1]:g}-"
                                         f"{1.0 / SAMPLE_RATE_RANGE_HZ[0]:g} s, got {dt:g}")
    for keys in (("A", "B", "C", "D"), ("Ac", "Bc", "Cc", "Dc")):
        A, B, C, D = (mats[k] for k in keys)
        n = A.shape[0]
        if n > MAX_STATES:
            raise ModelFileError(path, keys[0], f"{n} states, more than {MAX_STATES}")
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
    try:
        cont = control.ss(mats["Ac"], mats["Bc"], mats["Cc"], mats["Dc"], 0, inputs=inputs, outputs=outputs,
                          name=sysname)
        disc = control.ss(mats["A"], mats["B"], mats["C"], mats["D"], dt, inputs=inputs, outputs=outputs,
                          name=f"{sysname}_d")
    except (ValueError, TypeError) as exc:  # python-control's own checks (names, dimensions)
        raise ModelFileError(path, "name", f"python-control refuses the system: {' '.join(str(exc).split())}") from None
    return Controller(name=name, statespace=cont, discrete=disc, sample_rate_hz=1.0 / dt, method=method,
                      plant=plant, layout=layout or None, role=role)


def controller_from(name_or_path, modes=None):
    """A saved controller (a path ending in ``.npz``) or one designed from a specification on ``modes``.

    With ``modes=None`` a saved file is loaded and a specification is only checked (its file is read and its kind
    known; None is returned), so that bad input fails before a structure is built.
    """
    from cemsim.control import build_controller, load_spec

    if str(name_or_path).lower().endswith(".npz"):
        return load_controller(name_or_path)
    if modes is None:
        load_spec(name_or_path)  # every key checked
        return None
    return build_controller(name_or_path, modes)
