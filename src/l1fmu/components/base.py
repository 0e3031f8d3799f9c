"""The component description every block of l1fmu is written against.

A component declares its variables (parameters, inputs, outputs) with units, start values and
FMI-style structured names, keeps all of its numeric state in two arrays, and advances with
``step(t, h)``: inputs are held constant over the step (zero-order hold, as FMI co-simulation
does) and the component integrates internally, usually with fixed RK4 sub-steps.

The same description is used unchanged by the in-process backend of the master and by the
pythonfmu adapter that turns a component into an FMU.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Literal, TypeGuard, cast
from collections.abc import Callable

import numpy as np

from ..errors import ParameterError
from .kernel import Kernel, KernelFailure

if TYPE_CHECKING:
    from numba.core.ccallback import CFunc

Causality = Literal["parameter", "input", "output"]
Variability = Literal["fixed", "tunable", "continuous", "discrete"]
VarType = Literal["Real", "Integer", "Boolean", "String"]
Option = bool | int | str
"""Value of an Integer, Boolean or String parameter."""


@dataclass(frozen=True)
class Variable:
    """A named variable of a component: a scalar, a vector or a matrix of scalars.

    Parameters
    ----------
    name : str
        Base name, e.g. ``"tau"``. Elements are named ``tau[1]`` ... ``tau[n]`` (FMI structured
        naming, 1-based) or ``m[i,j]`` for a matrix (row-major).
    causality : {"parameter", "input", "output"}
    unit : str or tuple of str
        SI unit symbol (``"N"``, ``"m/s"``, ``"rad"``), empty for dimensionless; a tuple gives
        one unit per element (``eta``: m, m, m, rad, rad, rad).
    start : float, int, bool, str or sequence
        Start value; a scalar start is broadcast to every element.
    shape : tuple of int
        ``()`` for a scalar, ``(n,)`` for a vector, ``(n, m)`` for a matrix.
    type : {"Real", "Integer", "Boolean", "String"}
        Only Real variables may be vectors or matrices.
    description : str
        One line for the FMU's modelDescription and the documentation.
    variability : {"fixed", "tunable", "continuous", "discrete"}, optional
        Default ``continuous``, which a parameter cannot be (FMI 2.0): a parameter is ``fixed``
        unless declared ``tunable``. Tunable parameters may change between steps (timed events);
        fixed ones only before initialisation.
    choices : tuple of str
        Allowed values of a String parameter.
    min, max : float, optional
        Bounds of a Real or Integer value, checked when set.
    optional : bool
        For inputs: may stay unconnected (it then keeps its start value). Required inputs
        left unconnected are a scenario error.
    """

    name: str
    causality: Causality
    unit: str | tuple[str, ...] = ""
    start: object = 0.0
    shape: tuple[int, ...] = ()
    type: VarType = "Real"
    description: str = ""
    variability: Variability = "continuous"
    choices: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None
    optional: bool = False

    def __post_init__(self) -> None:
        if self.causality == "parameter" and self.variability == "continuous":
            object.__setattr__(self, "variability", "fixed")
        if self.type != "Real" and self.shape:
            raise TypeError(f"{self.name}: only Real variables may be arrays")

    @property
    def size(self) -> int:
        """Number of scalar elements."""
        return int(np.prod(self.shape)) if self.shape else 1

    def out_of_bounds(self, name: str, value: float) -> str | None:
        """Why ``value`` of element ``name`` lies outside ``[min, max]``, or None."""
        if self.min is not None and value < self.min:
            return f"'{name}' = {value:g} is below its minimum {self.min:g}"
        if self.max is not None and value > self.max:
            return f"'{name}' = {value:g} is above its maximum {self.max:g}"
        return None

    def element_names(self) -> list[str]:
        """Structured names of the scalar elements, row-major."""
        if not self.shape:
            return [self.name]
        if len(self.shape) == 1:
            return [f"{self.name}[{i + 1}]" for i in range(self.shape[0])]
        rows, cols = self.shape
        return [f"{self.name}[{i + 1},{j + 1}]" for i in range(rows) for j in range(cols)]

    def element_unit(self, index: int) -> str:
        """Unit of element ``index`` (row-major)."""
        return self.unit if isinstance(self.unit, str) else self.unit[index]

    def start_values(self) -> list:
        """Start value of every element."""
        if self.type != "Real":
            return [self.start]
        arr = np.broadcast_to(np.asarray(self.start, dtype=float), self.shape or (1,))
        return [float(v) for v in np.ravel(arr)]


@dataclass(frozen=True)
class ScalarVariable:
    """One scalar element as FMI sees it.

    Attributes
    ----------
    name : str
        Structured name (``tau[2]``).
    variable : Variable
        The declaration it belongs to.
    index : int
        Element index within the declaration (row-major).
    value_reference : int
        FMI value reference: the element's position in declaration order, unique across types.
    offset : int
        Position in the component's ``values`` array (Real only, else -1).
    """

    name: str
    variable: Variable
    index: int
    value_reference: int
    offset: int

    @property
    def unit(self) -> str:
        """Unit of this element."""
        return self.variable.element_unit(self.index)


@dataclass(frozen=True)
class Inconsistency:
    """A problem of a combination of parameter values, found by ``check_parameters``.

    Attributes
    ----------
    parameters : tuple of str
        Base names of the parameters the problem depends on.
    message : str
        What is wrong, naming those parameters and their values.
    """

    parameters: tuple[str, ...]
    message: str


@dataclass
class _Layout:
    """Name lookup tables built once per component class."""

    variables: dict[str, Variable]
    slices: dict[str, slice]
    scalars: list[ScalarVariable]
    by_name: dict[str, ScalarVariable]
    n_real: int
    input_offsets: np.ndarray | slice
    offset_by_vr: np.ndarray
    param_scalars: np.ndarray
    param_offsets: np.ndarray
    param_min: np.ndarray
    param_max: np.ndarray

    def span(self, names: tuple[str, ...], size: int) -> slice:
        """The slice of ``values`` that holds the Real variables ``names``, declared in that
        order one after another, ``size`` values in all.

        A kernel reads or writes such a block as one view in its own order; this is where the
        Python side takes the block's offset from, so a declaration that does not match the
        kernel is refused instead of scrambling its inputs or outputs.

        Raises
        ------
        TypeError
            Listing every name out of place (or not a Real variable) and a wrong total size.
        """
        problems = [f"'{name}' is not a Real variable" for name in names
                    if name not in self.slices]
        if not problems:
            at = self.slices[names[0]].start
            for name in names:
                if self.slices[name].start != at:
                    problems.append(f"'{name}' does not follow directly")
                at = self.slices[name].stop
            if at - self.slices[names[0]].start != size:
                problems.append(f"they hold {at - self.slices[names[0]].start} values, the "
                                f"kernel expects {size}")
        if problems:
            raise TypeError(f"the kernel's block ({', '.join(names)}) must be declared in this "
                            f"order, one after another: {'; '.join(problems)}")
        return slice(self.slices[names[0]].start, at)


class Component:
    """Base class of every l1fmu block.

    Subclasses set ``type_name``, ``summary`` and ``VARIABLES`` (and implement what the last
    paragraph lists); ``initial_feedthrough`` says whether outputs at the start time depend on the
    inputs (a controller's first command does; a plant's initial state does not). Outputs never
    depend directly on inputs between steps: they are states or values held from the last step.
    All Real variables live in one float64 array ``values`` (views by name through
    ``v(name)``), Integer/Boolean/String parameters in ``options``, and all internal numeric state
    (integrator states, estimates, filters, flags) in ``x``. That is the whole state: copying
    ``values``, ``options``, ``x`` and the time is an exact snapshot. Everything else (the
    kernel's ``p``, caches) is derived from it by ``_prepare``, at initialisation and after a
    state is restored.

    The FMU's native data plane holds raw pointers into these buffers: ``values`` is never
    re-bound, and ``x`` and ``p`` only by initialisation and ``set_state`` (after which the FMU
    adapter registers them again); everything else writes into them in place.

    Subclasses implement ``_prepare`` (returns ``p``) and ``_initialize`` (sets ``x`` and the
    outputs at ``t0``), and set ``kernel`` (the compiled step, ``kernel(t, h, values, x, p) ->
    status``) and ``native_kernel`` (the same as a C callback). Every check that depends on
    parameters only goes into ``check_parameters``, which runs when parameters are set together
    (construction) and again at initialisation, before ``_prepare``; ``_prepare`` and
    ``_initialize`` may rely on it.

    Parameters
    ----------
    **parameters
        Parameter values by base name (``eta0=[...]``) or element name (``"eta0[3]"``).
        Unknown names, invalid values and inconsistent combinations raise one
        ``ParameterError`` listing them all.
    """

    type_name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    VARIABLES: ClassVar[tuple[Variable, ...]] = ()
    default_step: ClassVar[float] = 1e-3
    initial_feedthrough: ClassVar[bool] = False
    violation_outputs: ClassVar[tuple[str, ...]] = ()
    """Outputs that record violated bounds (count first), recorded at every point of a run;
    a component that has them names its bounds (``bound_name``, ``bound_text``)."""
    kernel: ClassVar[Kernel]
    native_kernel: ClassVar[CFunc | None] = None
    _layouts: ClassVar[dict[type, _Layout]] = {}

    def __init__(self, **parameters: object) -> None:
        self._layout = self._get_layout()
        self.values = np.zeros(self._layout.n_real)
        self.options: dict[str, Option] = {}
        self.x = np.zeros(0)
        self.p = np.zeros(0)
        self.clock = np.zeros(1)
        self.initialized = False
        self._in_init = False
        self._dirty = False
        self._set_starts()
        self._construction_parameters = dict(parameters)
        self.log: Callable[[str], None] | None = None
        """Receives what the component reports without failing a call (a controller's first
        violation of a bound): the FMU logs it with status Error, ``DirectSlave`` keeps it."""
        self.set_parameters(parameters)

    @classmethod
    def _get_layout(cls) -> _Layout:
        layout = Component._layouts.get(cls)
        if layout is None:
            layout = _build_layout(cls.VARIABLES)
            Component._layouts[cls] = layout
        return layout

    @classmethod
    def bound_name(cls, k: int) -> str:
        """The name of guarded bound ``k`` (0-based), for a component with
        ``violation_outputs``."""
        raise NotImplementedError(f"{cls.__name__} guards no bounds")

    @classmethod
    def bound_text(cls, k: int, error: float, limit: float) -> str:
        """Bound ``k`` broken: ``|e| = error >= limit`` in words, for a component with
        ``violation_outputs``."""
        raise NotImplementedError(f"{cls.__name__} guards no bounds")

    @property
    def time(self) -> float:
        """Current time (s), kept in ``clock[0]`` where the native data plane advances it."""
        return float(self.clock[0])

    @time.setter
    def time(self, value: float) -> None:
        self.clock[0] = value

    # ---- description -------------------------------------------------------------------
    @classmethod
    def variables(cls) -> tuple[Variable, ...]:
        """Declared variables, in declaration order."""
        return cls.VARIABLES

    @classmethod
    def scalar_variables(cls) -> list[ScalarVariable]:
        """Every scalar element with its value reference, as an FMU exposes them."""
        return cls._get_layout().scalars

    @classmethod
    def variable(cls, name: str) -> Variable:
        """Declaration of a base name; raises ``KeyError`` with suggestions."""
        layout = cls._get_layout()
        try:
            return layout.variables[name]
        except KeyError:
            raise KeyError(_unknown(name, layout.variables)) from None

    @classmethod
    def resolve(cls, name: str) -> list[ScalarVariable]:
        """Scalar elements named by a base name (all elements) or one element name."""
        layout = cls._get_layout()
        if name in layout.by_name and name not in layout.variables:
            return [layout.by_name[name]]
        if name in layout.variables:
            var = layout.variables[name]
            return [layout.by_name[n] for n in var.element_names()]
        raise KeyError(_unknown(name, {**layout.variables, **layout.by_name}))

    def v(self, name: str) -> np.ndarray:
        """Writable view of a Real variable, shaped as declared (scalars as shape (1,))."""
        var = self._layout.variables[name]
        return self.values[self._layout.slices[name]].reshape(var.shape or (1,))

    # ---- parameters ----------------------------------------------------------------------
    def set_parameters(self, parameters: dict[str, object]) -> None:
        """Set several parameters, then check their combination (``parameter_problems``).

        Raises
        ------
        ParameterError
            Listing every problem, as ``"type: problem; problem"``.
        """
        problems = self.parameter_problems(parameters)
        if problems:
            raise ParameterError(f"{self.type_name}: " + "; ".join(m for _, m in problems))

    def parameter_problems(self, parameters: dict[str, object]) -> list[tuple[str, str]]:
        """Set ``parameters`` and list every problem: unknown names and refused values, then
        what ``check_parameters`` finds in the values as set.

        Returns
        -------
        list of (str, str)
            ``(name, message)``. ``name`` is the given name of a refused parameter; for an
            inconsistency, the given name of the first parameter it involves (else the base
            name of its first). An inconsistency that involves a refused parameter is left
            out: it was checked with the old value.
        """
        problems: list[tuple[str, str]] = []
        given: dict[str, str] = {}
        refused: set[str] = set()
        for name, value in parameters.items():
            base = name.split("[", 1)[0]
            given.setdefault(base, name)
            try:
                self.set_parameter(name, value)
            except ParameterError as exc:
                problems.append((name, str(exc)))
                refused.add(base)
        for p in self.check_parameters():
            if refused.isdisjoint(p.parameters):
                place = next((given[b] for b in p.parameters if b in given), p.parameters[0])
                problems.append((place, p.message))
        return problems

    def check_parameters(self) -> list[Inconsistency]:
        """Every problem of the parameter values as they stand; empty when they are usable.

        The base class checks that each Real parameter is finite and within its bounds (values
        set through ``set_parameter`` always are; values written into ``values`` directly, as
        an FMU's fmi2SetReal does, are checked here). Subclasses add the checks that involve
        several parameters or derived design data and extend the list of ``super()``.
        """
        layout = self._layout
        vals = self.values[layout.param_offsets]
        bad = ~(np.isfinite(vals) & (vals >= layout.param_min) & (vals <= layout.param_max))
        problems = []
        for k in np.flatnonzero(bad):
            s = layout.scalars[layout.param_scalars[k]]
            problem = _bound_problem(s.name, s.variable, float(vals[k]))
            assert problem is not None, "param_min/param_max are the variables' own bounds"
            problems.append(Inconsistency((s.variable.name,), problem))
        return problems

    def require_valid_parameters(self) -> None:
        """Raise ``ParameterError`` listing every problem of ``check_parameters``, if any."""
        problems = self.check_parameters()
        if problems:
            raise ParameterError(f"{self.type_name}: " + "; ".join(p.message for p in problems))

    def set_parameter(self, name: str, value: object) -> None:
        """Set a parameter by base or element name, checking type, size and bounds."""
        try:
            elements = self.resolve(name)
        except KeyError as exc:
            raise ParameterError(exc.args[0]) from None
        var = elements[0].variable
        if var.causality != "parameter":
            raise ParameterError(f"'{name}' is an {var.causality}, not a parameter")
        if self.initialized and var.variability == "fixed":
            raise ParameterError(f"'{name}' is a fixed parameter and cannot change after "
                                 "initialisation")
        if var.type == "Real":
            arr = _reals(value)
            if arr is None:
                raise ParameterError(f"'{name}' expects a number or a list of {len(elements)} "
                                     f"numbers, got {value!r}")
            table = len(var.shape) == 2 and len(elements) == var.size
            if arr.ndim == 2 and not (table and arr.shape == var.shape):
                expected = (f"{var.shape[0]} rows of {var.shape[1]} values" if table
                            else f"{len(elements)} value(s)")
                raise ParameterError(f"'{name}' expects {expected}, got {arr.shape[0]} rows of "
                                     f"{arr.shape[1]}")
            arr = arr.ravel()
            if arr.size == 1 and len(elements) > 1:
                arr = np.full(len(elements), arr[0])
            if arr.size != len(elements):
                raise ParameterError(f"'{name}' expects {len(elements)} value(s), got {arr.size}")
            for element, v in zip(elements, arr):
                problem = _bound_problem(element.name if len(elements) > 1 else name, var, v)
                if problem is not None:
                    raise ParameterError(problem)
            self.values[[e.offset for e in elements]] = arr
        else:
            self.options[var.name] = _coerce_option(name, var, value)

    def reset(self) -> None:
        """Return to the state right after construction (start values and given parameters)."""
        self.initialized = self._in_init = self._dirty = False
        self._set_starts()
        self.x = np.zeros(0)
        self.set_parameters(self._construction_parameters)

    def _set_starts(self) -> None:
        for var in self.VARIABLES:
            if var.type == "Real":
                self.values[self._layout.slices[var.name]] = var.start_values()
            else:
                self.options[var.name] = cast(Option, var.start)  # declared as an option value

    # ---- life cycle -------------------------------------------------------------------------
    def initialize(self, t0: float) -> None:
        """Compute the internal state and the outputs at ``t0`` from parameters and inputs.

        Starts again from the parameters on every call, so it may be repeated while the
        master propagates outputs to inputs.

        Raises
        ------
        ParameterError
            If ``check_parameters`` finds a problem (e.g. a value set through FMI).
        """
        self.time = float(t0)
        self.require_valid_parameters()
        self.p = self._prepare()
        self._initialize(self.time)

    def enter_initialization(self, t0: float) -> None:
        """Enter initialisation mode at ``t0`` (s): outputs follow inputs until it is left."""
        self.time = float(t0)
        self._in_init = True
        self._dirty = True

    def exit_initialization(self) -> None:
        """Leave initialisation mode; fixed parameters are frozen from now on."""
        self.initialize(self.time)
        self._in_init = self._dirty = False
        self.initialized = True

    def real_offsets(self, vrs: np.ndarray) -> np.ndarray:
        """Positions in ``values`` of Real value references."""
        return self._layout.offset_by_vr[vrs]

    def set_values(self, offsets: np.ndarray, values: np.ndarray) -> None:
        """Set Real values by position in ``values`` (one vectorised assignment)."""
        self.values[offsets] = values
        if self._in_init:
            self._dirty = True

    def get_values(self, offsets: np.ndarray) -> np.ndarray:
        """Real values by position; during initialisation the outputs are brought up to date
        first."""
        if self._dirty:
            self.initialize(self.time)
            self._dirty = False
        return self.values[offsets]

    def check_step(self, h: float) -> None:
        """Raise ``ValueError`` if a step of ``h`` s cannot start: h not positive and finite,
        or an input not finite. Nothing changes."""
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"communication step h = {h!r} must be positive and finite")
        inputs = self.values[self._layout.input_offsets]
        if not np.isfinite(inputs).all():
            bad = [s.name for s in self._layout.scalars
                   if s.variable.causality == "input" and s.offset >= 0
                   and not math.isfinite(self.values[s.offset])]
            raise ValueError(f"input {', '.join(bad)} is not finite")

    def step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` (s) with inputs held constant.

        Raises
        ------
        ValueError
            If ``check_step`` refuses the step (nothing changes then).
        """
        self.check_step(h)
        self.advance(t, h)

    def advance(self, t: float, h: float) -> None:
        """``step`` without ``check_step``, for callers that have checked already.

        Raises
        ------
        KernelFailure
            If the kernel reports a failure (the state is then undefined).
        """
        t, h = float(t), float(h)
        self._before_step(h)
        status = self.kernel(t, h, self.values, self.x, self.p)
        if status:
            self.raise_failure(status, t)
        self.time = t + h

    def _before_step(self, h: float) -> None:
        """Bring ``p`` up to date for a step of ``h`` s (for kernels that depend on h)."""

    def raise_failure(self, status: int, t: float) -> None:
        """Raise the error of the kernel's failure ``status`` (> 0) on the step from ``t`` (s),
        from the state the failed kernel left (wherever the kernel ran).

        Raises
        ------
        KernelFailure or L1fmuError
            Always (a component may raise a more telling ``L1fmuError``).
        """
        raise KernelFailure(status, t)

    def get_state(self) -> tuple:
        """Exact snapshot: values (parameters included), options, internal state, time."""
        return (self.values.copy(), dict(self.options), self.x.copy(), self.time, self.initialized)

    def set_state(self, state: tuple) -> None:
        """Restore a snapshot taken by ``get_state``, into this or a fresh instance of the
        same type; derived data is prepared again from the restored parameters."""
        values, options, x, time, initialized = state
        self.values[:] = values
        self.options = dict(options)
        self.x = np.array(x, dtype=float)
        self.time = float(time)
        self.initialized = bool(initialized)
        if self.initialized:
            self._in_init = self._dirty = False
            self.p = self._prepare()

    def offset(self, name: str) -> int:
        """Position of the first element of a Real variable in ``values``."""
        return self._layout.slices[name].start

    # ---- to implement ---------------------------------------------------------------------
    def _prepare(self) -> np.ndarray:
        raise NotImplementedError

    def _initialize(self, t0: float) -> None:
        raise NotImplementedError


RK4_STEP = Variable("rk4_step", "parameter", "s", 1e-3,
                    description="Largest internal RK4 sub-step; a communication step is split into "
                                "ceil(h / rk4_step) equal sub-steps", min=1e-7)


def _build_layout(variables: tuple[Variable, ...]) -> _Layout:
    by_var: dict[str, Variable] = {}
    slices: dict[str, slice] = {}
    scalars: list[ScalarVariable] = []
    offset = 0
    for var in variables:
        if var.name in by_var:
            raise TypeError(f"variable '{var.name}' declared twice")
        by_var[var.name] = var
        if var.type == "Real":
            slices[var.name] = slice(offset, offset + var.size)
        for i, element in enumerate(var.element_names()):
            scalars.append(ScalarVariable(element, var, i, len(scalars),
                                          offset + i if var.type == "Real" else -1))
        if var.type == "Real":
            offset += var.size
    by_name = {s.name: s for s in scalars}
    positions = np.array(
        [s.offset for s in scalars if s.variable.causality == "input" and s.offset >= 0],
        dtype=np.intp)
    n_in = len(positions)
    inputs: np.ndarray | slice = positions
    if not n_in:
        inputs = slice(0, 0)
    elif np.array_equal(positions, np.arange(positions[0], positions[0] + n_in)):
        inputs = slice(int(positions[0]), int(positions[0]) + n_in)
    offsets = np.array([s.offset for s in scalars], dtype=np.intp)
    params = [s for s in scalars if s.variable.causality == "parameter" and s.offset >= 0]
    return _Layout(by_var, slices, scalars, by_name, offset, inputs, offsets,
                   np.array([s.value_reference for s in params], dtype=np.intp),
                   np.array([s.offset for s in params], dtype=np.intp),
                   np.array([-math.inf if s.variable.min is None else s.variable.min
                             for s in params]),
                   np.array([math.inf if s.variable.max is None else s.variable.max
                             for s in params]))


def _unknown(name: str, known: dict) -> str:
    close = difflib.get_close_matches(name, list(known), n=3)
    hint = f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""
    return f"unknown variable '{name}'{hint}"


def _reals(value: object) -> np.ndarray | None:
    """``value`` as a float array of at most two dimensions if it is a number or a (nested)
    list of numbers (no bools, no strings), else None."""
    if _has_non_number(value):
        return None
    try:
        arr = np.asarray(value)
    except ValueError:  # ragged nesting
        return None
    if arr.dtype.kind not in "iuf" or arr.ndim > 2:
        return None
    return arr.astype(float)


def _has_non_number(value: object) -> bool:
    if isinstance(value, (list, tuple)):
        return any(_has_non_number(v) for v in value)
    return isinstance(value, (bool, np.bool_, str))


def _bound_problem(name: str, var: Variable, value: float) -> str | None:
    """Why ``value`` of element ``name`` is not finite or outside its bounds, or None."""
    if not math.isfinite(value):
        return f"'{name}' must be finite, got {value}"
    return var.out_of_bounds(name, value)


def _is_integer(value: object) -> TypeGuard[int | np.integer]:
    """Whether ``value`` is a Python or NumPy integer (bools are not)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _coerce_option(name: str, var: Variable, value: object) -> Option:
    if var.type == "String":
        if not isinstance(value, str):
            raise ParameterError(f"'{name}' expects a string, got {value!r}")
        if var.choices and value not in var.choices:
            raise ParameterError(f"'{name}' = {value!r} is not one of {', '.join(var.choices)}")
        return value
    if var.type == "Boolean":
        if not (isinstance(value, (bool, np.bool_)) or (_is_integer(value) and value in (0, 1))):
            raise ParameterError(f"'{name}' expects true or false, got {value!r}")
        return bool(value)
    if not _is_integer(value):
        raise ParameterError(f"'{name}' expects an integer, got {value!r}")
    problem = _bound_problem(name, var, float(value))
    if problem is not None:
        raise ParameterError(problem)
    return int(value)
