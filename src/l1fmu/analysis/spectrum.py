"""Ringing of a control signal, measured from its spectrum.

``ringing(t, u)`` removes the slow part of ``u`` (a zero-phase Butterworth high-pass), takes
the amplitude spectrum of what is left over a time window (rectangular window, so that a
transient at the window's start keeps its weight; zero-padded FFT) and returns the frequency
of its largest peak (refined by a parabola through the three bins around it), with the peak
amplitude of the high-passed signal in that window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: High-pass corner (Hz) below which a control signal is "slow" (tracking, not ringing).
CUTOFF_HZ = 2.0


@dataclass(frozen=True)
class Ringing:
    """Ringing of one signal in a window.

    Attributes
    ----------
    frequency : float
        Frequency of the largest spectral peak of the high-passed signal, Hz (NaN if the signal
        is constant).
    amplitude : float
        Largest |high-passed signal| in the window, in the signal's unit.
    """

    frequency: float
    amplitude: float


def peak_frequency(t, x, f_min: float = 0.0, f_max: float | None = None, pad: int = 16) -> float:
    """Frequency (Hz) of the largest peak (a local maximum, not a band edge) of the amplitude
    spectrum of ``x`` in ``[f_min, f_max]``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform sample times, s.
    x : array_like, shape (n,)
        Samples (the mean is removed).
    f_min, f_max : float
        Search band, Hz (``f_max`` default: Nyquist).
    pad : int
        Zero-padding factor of the FFT.

    Returns
    -------
    float
        Hz; NaN when ``x`` is constant or the spectrum has no peak inside the band that rises
        above its value at ``f_min`` (a falling background and its side lobes do not ring).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(x) < 8 or not np.ptp(x) > 0.0:
        return float("nan")
    h = (t[-1] - t[0]) / (len(t) - 1)
    n = pad * len(x)
    spec = np.abs(np.fft.rfft(x - x.mean(), n))
    freq = np.fft.rfftfreq(n, h)
    band = (freq >= f_min) & (freq <= (f_max if f_max is not None else freq[-1]))
    peak = np.zeros(len(spec), bool)
    peak[1:-1] = (spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:])
    inside = np.flatnonzero(band)
    if not len(inside):
        return float("nan")
    candidates = np.flatnonzero(band & peak & (spec > spec[inside[0]]))
    if not len(candidates):
        return float("nan")
    k = int(candidates[np.argmax(spec[candidates])])
    a, b, c = np.log(spec[k - 1:k + 2] + 1e-300)
    denom = a - 2.0 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
    return float(freq[k] + shift * (freq[1] - freq[0]))


def highpass(t, u, cutoff: float = CUTOFF_HZ) -> np.ndarray:
    """``u`` through a 4th-order zero-phase Butterworth high-pass at ``cutoff`` Hz (the mean
    removed when the grid is too short or too coarse for the filter)."""
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    h = (t[-1] - t[0]) / (len(t) - 1)
    if len(t) <= 30 or cutoff >= 0.45 / h:
        return u - u.mean()
    return sosfiltfilt(butter(4, cutoff, "highpass", fs=1.0 / h, output="sos"), u)


def ringing(t, u, window: tuple[float, float] | None = None, cutoff: float = CUTOFF_HZ,
            f_min: float | None = None) -> Ringing:
    """Dominant ringing frequency and amplitude of a control signal.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform sample times, s.
    u : array_like, shape (n,)
        Control signal.
    window : (float, float), optional
        Time window, s (default: the whole signal). The high-pass runs on the whole signal.
    cutoff : float
        High-pass corner, Hz.
    f_min : float, optional
        Lowest frequency searched, Hz (default ``1.5 cutoff``: the high-pass's own response to
        a step rings near its corner).

    Returns
    -------
    Ringing
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    hp = highpass(t, u, cutoff)
    m = np.ones(len(t), bool) if window is None else (t >= window[0]) & (t <= window[1])
    if m.sum() < 8:
        return Ringing(float("nan"), 0.0)
    scale = max(1.0, float(np.max(np.abs(u))))
    if np.ptp(hp[m]) <= 1e-9 * scale:
        return Ringing(float("nan"), float(np.max(np.abs(hp[m]))))
    f = peak_frequency(t[m], hp[m], 1.5 * cutoff if f_min is None else f_min)
    return Ringing(f, float(np.max(np.abs(hp[m]))))
