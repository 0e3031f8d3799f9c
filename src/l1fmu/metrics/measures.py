"""Performance metrics of sampled signals (docs/paper-notes.md).

Every function takes plain arrays: a time grid ``t`` in seconds (1-D, non-decreasing, not
necessarily uniform) and a signal sampled on it, with time along the first axis. The integral
and peak metrics also accept a 2-D signal of shape ``(len(t), m)`` and then return one value per
column (per axis); the step metrics need a 1-D signal.

``compute`` dispatches on a metric name from ``METRICS`` so scenario files can list metrics as
strings; ``problems`` checks such a request before any data exist (scenario validation).
"""

from __future__ import annotations

import numpy as np

OPTIONS = {
    "iae": (), "ietr": (), "ietr_signed": (), "rmse": (),
    "overshoot": ("step_time", "y0"),
    "settling_time": ("band", "step_size", "step_time"),
    "peak_abs": (), "energy": (),
    "barrier_usage": ("bound",),
}
"""Options each metric uses in ``compute``."""

METRICS = tuple(OPTIONS)
"""The metric names ``compute`` knows."""


def iae(t, e):
    """Integral of the absolute error, ``∫|e| dt``, exact for piecewise-linear ``e``.

    ``e`` is taken as linear between samples and ``|e|`` is integrated exactly, including the
    zero crossings inside an interval. It therefore equals ``ietr`` except on intervals where
    ``e`` changes sign, where the trapezoid of ``|e|`` overestimates.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    e : array_like, shape (n,) or (n, m)
        Error samples, in the signal's unit.

    Returns
    -------
    float or ndarray of shape (m,)
        IAE, signal unit × s.
    """
    t, e = _grid(t, e)
    a0, a1 = e[:-1], e[1:]
    same_sign = a0 * a1 >= 0.0
    total = np.abs(a0) + np.abs(a1)
    crossing = (a0 ** 2 + a1 ** 2) / np.where(same_sign, 1.0, total)
    return _scalar(np.sum(_dt(t, e) * 0.5 * np.where(same_sign, total, crossing), axis=0))


def ietr(t, e, signed=False):
    """Integral of the error by the trapezoidal rule on the sample grid (the paper's IETR/TR).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    e : array_like, shape (n,) or (n, m)
        Error samples, in the signal's unit.
    signed : bool, optional
        False (default): trapezoid of ``|e|``; True: trapezoid of ``e`` itself, so that errors of
        opposite sign cancel.

    Returns
    -------
    float or ndarray of shape (m,)
        IETR, signal unit × s.
    """
    t, e = _grid(t, e)
    return _scalar(_trapezoid(t, e if signed else np.abs(e)))


def rmse(e):
    """Root-mean-square of error samples, ``sqrt(mean(e²))``, meant for uniform sampling.

    Parameters
    ----------
    e : array_like, shape (n,) or (n, m)
        Error samples, in the signal's unit.

    Returns
    -------
    float or ndarray of shape (m,)
        RMSE, signal unit.
    """
    e = _samples(e)
    return _scalar(np.sqrt(np.mean(e ** 2, axis=0)))


def overshoot_percent(t, y, y0, y_final_ref, step_time=None):
    """Overshoot of a step response beyond its target, in percent of the step size.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    y : array_like, shape (n,)
        Response samples.
    y0 : float
        Value before the step, signal unit.
    y_final_ref : float
        Target of the step, signal unit.
    step_time : float, optional
        Time of the step, s; samples before it are ignored. Default: ``t[0]``.

    Returns
    -------
    float
        ``100 · max(0, max over t ≥ step_time of s·(y − y_final_ref)) / |y_final_ref − y0|`` with
        ``s`` the sign of the step: 0 when the response never goes beyond the target.

    Raises
    ------
    ValueError
        If the step size is zero or ``step_time`` is after the last sample.
    """
    t, y = _grid(t, y, one_d=True)
    size = float(y_final_ref) - float(y0)
    if size == 0.0:
        raise ValueError("overshoot needs a non-zero step: y0 equals the target")
    ys = y[t >= _step_time(t, step_time)]
    beyond = np.max(np.sign(size) * (ys - float(y_final_ref)))
    return 100.0 * max(0.0, float(beyond)) / abs(size)


def settling_time(t, y, target, band=0.02, step_size=None, step_time=None):
    """Time from the step after which ``|y − target| ≤ band·|step size|`` holds to the end.

    The last crossing into the band is located by linear interpolation between samples. A
    settling time close to the end of the record only means the band held over what remains.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    y : array_like, shape (n,)
        Response samples.
    target : float
        Final value of the step, signal unit.
    band : float, optional
        Half-width of the band as a fraction of the step size (default 0.02, the 2 % band).
    step_size : float, optional
        Step size, signal unit. Default: ``target − y(step_time)`` (``y`` interpolated).
    step_time : float, optional
        Time of the step, s; samples before it are ignored. Default: ``t[0]``.

    Returns
    -------
    float or None
        Settling time, s, measured from ``step_time``; ``None`` means "not settled": the last
        sample is outside the band (e.g. a persistent ripple larger than the band).

    Raises
    ------
    ValueError
        If ``band`` is not positive, the step size is zero, or ``step_time`` is after the last
        sample.
    """
    t, y = _grid(t, y, one_d=True)
    if not band > 0.0:
        raise ValueError(f"band must be positive, got {band!r}")
    t0 = _step_time(t, step_time)
    size = float(target) - float(np.interp(t0, t, y)) if step_size is None else float(step_size)
    if size == 0.0:
        raise ValueError("settling time needs a non-zero step size: give step_size")
    tol = band * abs(size)
    mask = t >= t0
    ts, dev = t[mask], y[mask] - float(target)
    outside = np.flatnonzero(np.abs(dev) > tol)
    if outside.size == 0:
        return float(ts[0] - t0)
    j = outside[-1]
    if j == ts.size - 1:
        return None
    edge = np.copysign(tol, dev[j])
    fraction = (dev[j] - edge) / (dev[j] - dev[j + 1])
    return float(ts[j] + fraction * (ts[j + 1] - ts[j]) - t0)


def peak_abs(u):
    """Largest absolute value, ``max|u|``.

    Parameters
    ----------
    u : array_like, shape (n,) or (n, m)
        Samples, e.g. a control torque in N m.

    Returns
    -------
    float or ndarray of shape (m,)
        Peak, signal unit.
    """
    return _scalar(np.max(np.abs(_samples(u)), axis=0))


def control_energy(t, u):
    """Control energy ``∫u² dt`` by the trapezoidal rule.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    u : array_like, shape (n,) or (n, m)
        Control samples, e.g. N m.

    Returns
    -------
    float or ndarray of shape (m,)
        Energy, signal unit² × s (N² m² s for a torque).
    """
    t, u = _grid(t, u)
    return _scalar(_trapezoid(t, u ** 2))


def barrier_usage(e, bound):
    """Fraction of a barrier bound used by an error, ``max|e| / Δ``.

    Parameters
    ----------
    e : array_like, shape (n,) or (n, m)
        Error samples, in the bound's unit.
    bound : float or array_like of shape (m,)
        Barrier bound Δ (> 0), per column for a 2-D error.

    Returns
    -------
    float or ndarray of shape (m,)
        Usage, dimensionless: below 1 while the constraint holds.

    Raises
    ------
    ValueError
        If a bound is not positive.
    """
    bound = np.asarray(bound, dtype=float)
    if np.any(~(bound > 0.0)):
        raise ValueError(f"barrier bound must be positive, got {bound.tolist()}")
    return _scalar(np.max(np.abs(_samples(e)), axis=0) / bound)


_STEP_METRICS = ("overshoot", "settling_time")


def problems(name, has_reference, options):
    """What prevents ``compute(name, ...)`` from running, without needing the data.

    Parameters
    ----------
    name : str
        Metric name.
    has_reference : bool
        Whether a reference will be given.
    options : iterable of str
        Option names that will be given.

    Returns
    -------
    list of str
        One message per problem; empty when the call is well-formed.
    """
    if name not in OPTIONS:
        return [f"unknown metric '{name}' (known: {', '.join(METRICS)})"]
    known = sorted({o for accepted in OPTIONS.values() for o in accepted})
    found = [f"unknown metric option '{o}' (known: {', '.join(known)})"
             for o in options if o not in known]
    if name in _STEP_METRICS and not has_reference:
        found.append(f"metric '{name}' needs a reference (the step target)")
    if name == "barrier_usage" and "bound" not in options:
        found.append("metric 'barrier_usage' needs the option bound (the barrier Δ)")
    return found


def compute(name, t, signal, reference=None, **options):
    """Evaluate the metric ``name`` (one of ``METRICS``) on a sampled signal.

    Parameters
    ----------
    name : str
        Metric name.
    t : array_like, shape (n,)
        Sample times, s.
    signal : array_like, shape (n,) or (n, m)
        A response ``y`` (with a reference), an error, or a control (without one).
    reference : float or array_like, optional
        Step metrics (``overshoot``, ``settling_time``): required, the target (an array gives
        its last value) and ``signal`` is the response. Every other metric is evaluated on
        ``e = signal − reference``, or on ``signal`` itself without a reference (so ``energy``
        of a tracking error is its integral squared error, and of a control its energy).
    **options
        ``overshoot``: ``step_time`` (s, default ``t[0]``), ``y0`` (default ``signal`` at
        ``step_time``). ``settling_time``: ``band``, ``step_size``, ``step_time`` as in
        ``settling_time``. ``barrier_usage``: ``bound`` (required). Options known to another
        metric are ignored, so that one option set can serve a list of metrics.

    Returns
    -------
    float, ndarray or None
        The metric value (``None`` for a settling time that was not reached).

    Raises
    ------
    ValueError
        With every message of ``problems``: an unknown metric (the message lists the known
        ones) or option, a missing reference or bound; or for ill-shaped data.
    """
    found = problems(name, reference is not None, options)
    if found:
        raise ValueError("; ".join(found))
    used = {k: v for k, v in options.items() if k in OPTIONS[name]}
    t, signal = _grid(t, signal, one_d=name in _STEP_METRICS)
    if name in _STEP_METRICS:
        target = float(np.ravel(np.asarray(reference, dtype=float))[-1])
        if name == "settling_time":
            return settling_time(t, signal, target, **used)
        t_step = _step_time(t, used.get("step_time"))
        y0 = used["y0"] if "y0" in used else float(np.interp(t_step, t, signal))
        return overshoot_percent(t, signal, y0, target, step_time=t_step)
    e = signal if reference is None else signal - np.asarray(reference, dtype=float)
    if name == "barrier_usage":
        return barrier_usage(e, used["bound"])
    if name == "rmse":
        return rmse(e)
    if name == "peak_abs":
        return peak_abs(e)
    if name == "energy":
        return control_energy(t, e)
    if name == "iae":
        return iae(t, e)
    return ietr(t, e, signed=name == "ietr_signed")


def _samples(x):
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2) or x.shape[0] == 0:
        raise ValueError(f"expected a non-empty 1-D or 2-D sample array, got shape {x.shape}")
    return x


def _grid(t, x, one_d=False):
    t = np.asarray(t, dtype=float)
    x = _samples(x)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    if x.shape[0] != t.size:
        raise ValueError(f"signal has {x.shape[0]} samples but t has {t.size}")
    if np.any(np.diff(t) < 0.0):
        raise ValueError("t must be non-decreasing")
    if one_d and x.ndim != 1:
        raise ValueError(f"step metrics need a 1-D signal, got shape {x.shape}")
    return t, x


def _step_time(t, step_time):
    t0 = float(t[0]) if step_time is None else float(step_time)
    if t0 > t[-1]:
        raise ValueError(f"step_time {t0:g} s is after the last sample ({t[-1]:g} s)")
    return t0


def _dt(t, x):
    return np.diff(t).reshape((-1,) + (1,) * (x.ndim - 1))


def _trapezoid(t, a):
    return np.sum(_dt(t, a) * 0.5 * (a[1:] + a[:-1]), axis=0)


def _scalar(value):
    return float(value) if np.ndim(value) == 0 else value
