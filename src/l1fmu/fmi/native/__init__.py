"""The native FMI layer (``layer.c``): building it, and the Python side of its data plane.

Every FMU that ``l1fmu export`` builds has ``layer.c`` compiled as its binary; pythonfmu's own
library is shipped beside it as ``WRAPPED_LIBRARY`` and runs the Python slave. The slave
registers a ``Plane`` (addresses of its buffers and of its compiled kernel) with the layer of its
own FMU, which then serves fmi2SetReal, fmi2GetReal and fmi2DoStep without Python.

The switch: with the environment variable ``L1FMU_DATA_PLANE=python`` in the process that runs
the FMU, slaves register no kernel and every call goes through Python (for comparisons; the
statuses are the same).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np

WRAPPED_LIBRARY = "l1fmu_pythonfmu.so"
"""File name of pythonfmu's library inside an FMU's ``binaries/linux64``."""

DATA_PLANE_VARIABLE = "L1FMU_DATA_PLANE"
"""Environment variable: ``python`` sends every FMI call through Python; unset or ``native``
(the default) lets the native layer serve the data plane."""

CTL_TIME, CTL_STOP_LIMIT, CTL_FAST, CTL_ERROR, CTL_KERNEL_STATUS, CTL_SIZE = range(6)
"""Slots of the control block shared with the layer (see ``layer.c``)."""

_SOURCE = Path(__file__).with_name("layer.c")
_P_DOUBLE = ctypes.POINTER(ctypes.c_double)
_P_INT64 = ctypes.POINTER(ctypes.c_int64)


class Plane(ctypes.Structure):
    """``l1fmu_plane`` of ``layer.c``: what a slave registers."""

    _fields_ = [
        ("ctl", _P_DOUBLE),
        ("values", _P_DOUBLE), ("n_values", ctypes.c_int64),
        ("x", _P_DOUBLE), ("n_x", ctypes.c_int64),
        ("p", _P_DOUBLE), ("n_p", ctypes.c_int64),
        ("get_offset", _P_INT64), ("set_offset", _P_INT64), ("n_vr", ctypes.c_int64),
        ("inputs", _P_INT64), ("n_inputs", ctypes.c_int64),
        ("outputs", _P_INT64), ("n_outputs", ctypes.c_int64),
        ("messages", ctypes.POINTER(ctypes.c_char_p)), ("n_messages", ctypes.c_int64),
        ("kernel", ctypes.c_void_p),
    ]


def native_data_plane() -> bool:
    """Whether slaves in this process register their kernels (the switch, see the module)."""
    return os.environ.get(DATA_PLANE_VARIABLE, "native").strip().lower() != "python"


@contextlib.contextmanager
def data_plane(plane: str):
    """Context manager: ``L1FMU_DATA_PLANE`` set to ``plane`` (``native`` or ``python``) for
    the FMU instances initialised inside it, restored after."""
    old = os.environ.get(DATA_PLANE_VARIABLE)
    os.environ[DATA_PLANE_VARIABLE] = plane
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(DATA_PLANE_VARIABLE, None)
        else:
            os.environ[DATA_PLANE_VARIABLE] = old


def _doubles(a: np.ndarray):
    return a.ctypes.data_as(_P_DOUBLE)


def _int64s(a: np.ndarray):
    return a.ctypes.data_as(_P_INT64)


class Registration:
    """The link between one slave and the layer of its FMU.

    Parameters
    ----------
    resources : str or None
        The FMU's resources folder as pythonfmu passes it; the layer is
        ``../binaries/linux64/<model_identifier>.so`` from there.
    model_identifier : str
    get_offset, set_offset : ndarray of int64
        Per value reference: the offset in ``values`` for fmi2GetReal (every Real variable)
        and for fmi2SetReal (the inputs the data plane may set), -1 elsewhere.
    inputs, outputs : ndarray of int64
        Offsets of the Real inputs and outputs.
    messages : dict
        Kernel status → text, logged by the layer when a kernel fails.

    Attributes
    ----------
    ctl : ndarray, shape (CTL_SIZE,)
        The control block; its address never changes.
    linked : bool
        Whether this slave runs under the layer (False in an FMU without it, e.g. a slave
        created directly in Python).
    """

    def __init__(self, resources: str | None, model_identifier: str, get_offset: np.ndarray,
                 set_offset: np.ndarray, inputs: np.ndarray, outputs: np.ndarray,
                 messages: dict[int, str]) -> None:
        self.ctl = np.zeros(CTL_SIZE)
        self.ctl[CTL_STOP_LIMIT] = np.inf
        self._tables = tuple(np.ascontiguousarray(a, dtype=np.int64)
                             for a in (get_offset, set_offset, inputs, outputs))
        size = max(messages) + 1 if messages else 1
        self._messages = (ctypes.c_char_p * size)(
            *[messages.get(k, "").encode() for k in range(size)])
        self._register = _find_register(resources, model_identifier)
        self._buffers: tuple = ()
        self.linked = self._register is not None
        self.register(None, None)

    def register(self, buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                 kernel: int | None) -> bool:
        """Tell the layer where the buffers ``(values, x, p)`` are and which kernel (the
        address of a C function of ``KERNEL_SIGNATURE``) steps them.

        Called during a forwarded FMI call (the layer ties it to the calling instance); with
        ``buffers`` or ``kernel`` None, or with the switch set to ``python``, every call goes to
        Python. Arrays must stay alive and in place until the next registration.

        Returns
        -------
        bool
            Whether the layer took the registration (False also when not ``linked``).
        """
        if not self.linked:
            return False
        get_offset, set_offset, inputs, outputs = self._tables
        plane = Plane(ctl=_doubles(self.ctl), get_offset=_int64s(get_offset),
                      set_offset=_int64s(set_offset), n_vr=len(get_offset),
                      inputs=_int64s(inputs), n_inputs=len(inputs),
                      outputs=_int64s(outputs), n_outputs=len(outputs),
                      messages=self._messages, n_messages=len(self._messages))
        if buffers is not None and kernel is not None and native_data_plane():
            values, x, p = buffers
            plane.values, plane.n_values = _doubles(values), len(values)
            plane.x, plane.n_x = _doubles(x), len(x)
            plane.p, plane.n_p = _doubles(p), len(p)
            plane.kernel = kernel
            self._buffers = buffers
        else:
            self._buffers = ()
        return self._register(ctypes.byref(plane)) == 0


def _find_register(resources: str | None, model_identifier: str):
    """``l1fmu_register`` of the layer already loaded from this FMU, or None.

    The layer is looked up by absolute path with RTLD_NOLOAD (several FMUs and extractions of
    the same FMU share a process, each with its own layer), and the handle is closed again at
    once: the host's own handle keeps the library loaded, and a handle kept here would change
    the order in which libraries unload at exit.
    """
    if not resources:
        return None
    path = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    try:
        lib = ctypes.CDLL(str(path), mode=os.RTLD_NOLOAD | os.RTLD_NOW)
    except OSError:
        return None
    try:
        address = ctypes.cast(lib.l1fmu_register, ctypes.c_void_p).value
    except AttributeError:
        address = None
    finally:
        _dlclose(lib._handle)
    if address is None:
        return None
    return ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p)(address)


def _dlclose(handle: int) -> None:
    import _ctypes

    _ctypes.dlclose(handle)


class BuildError(RuntimeError):
    """The layer could not be compiled here; the message says what is missing."""


def build_layer(target: Path, fmi_headers: Path) -> Path:
    """Compile ``layer.c`` for this interpreter's minor version into ``target``.

    The layer does not link libpython (``-z defs`` proves it calls nothing of it directly): it
    finds the interpreter at run time (see ``layer.c``). This interpreter is recorded in it as
    the one to try after ``L1FMU_PYTHON``.

    Parameters
    ----------
    target : path
        The shared library to write.
    fmi_headers : path
        Folder with ``fmi2Functions.h`` (fmpy ships them).

    Raises
    ------
    BuildError
        Without a Linux platform, Python's headers or a C compiler, or if compiling fails.
    """
    cc = shutil.which("cc") or shutil.which("gcc")
    include = sysconfig.get_paths()["include"]
    missing = []
    if not sys.platform.startswith("linux"):
        missing.append("a Linux platform")
    if not (Path(include) / "Python.h").is_file():
        missing.append(f"Python's headers ({include}/Python.h)")
    if cc is None:
        missing.append("a C compiler (cc or gcc)")
    if missing or cc is None:  # cc is None only with "a C compiler" missing
        raise BuildError(f"the FMUs' native layer needs {', '.join(missing)}")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Werror",
           "-fvisibility=hidden", "-Wl,-Bsymbolic", "-Wl,-z,defs", f"-I{include}",
           f"-I{fmi_headers}", f'-DL1FMU_PYTHON="{sys.executable}"',
           f'-DL1FMU_WRAPPED="{WRAPPED_LIBRARY}"', str(_SOURCE), "-o", str(target), "-ldl",
           "-lpthread", "-lm"]
    # the compiler's own temporary files go beside the target: a signal that ends the compiler
    # leaves them in the caller's folder, not in the system's temporary directory
    proc = subprocess.run(cmd, capture_output=True, text=True,
                          env={**os.environ, "TMPDIR": str(Path(target).parent)})
    if proc.returncode:
        raise BuildError(f"compiling the FMUs' native layer failed:\n{proc.stderr.strip()}")
    return target
