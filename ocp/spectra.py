"""Spectra and frequencies of sampled signals (the residual metrics of spec §10.3 and their figures).

Spectra are amplitude spectra of a Hann-windowed, detrended, zero-padded window (a sinusoid of amplitude A gives a
peak of about A); the dominant frequency is the largest peak above the lowest resolvable frequency, refined by
parabolic interpolation of log |Y| over the peak's three bins. The FFT resolution of a window of length T_w is
1/T_w.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal
from scipy.ndimage import maximum_filter1d

NEGLIGIBLE = 1e-6
"""A residual whose peak-to-peak is below this fraction of the signal's peak over the run has no frequency."""
_PAD = 8             # zero padding factor of the spectra


def spectrum(t, y, window: str = "hann", detrend: str = "linear", pad: int = _PAD) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of y(t) over the span of ``t``.

    t [s] (n,), increasing (resampled to a uniform grid of the median step if it is not uniform); y (n,) in
    any unit. The mean (``detrend="constant"``) or the least-squares line (``"linear"``) is removed, the
    ``window`` (a scipy.signal window name) applied, and the FFT zero-padded ``pad`` times. Returns
    (f [Hz], |Y| [unit of y]) of shape (m,), scaled so that a sinusoid of amplitude A peaks at ~A.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    dt = float(np.median(np.diff(t)))
    n = int(round((t[-1] - t[0]) / dt)) + 1
    tu = t[0] + dt * np.arange(n)
    yu = np.interp(tu, t, y)
    yu = scipy.signal.detrend(yu, type=detrend)
    w = scipy.signal.get_window(window, n, fftbins=False)
    nfft = int(2 ** math.ceil(math.log2(n * pad)))
    Y = np.fft.rfft(yu * w, nfft)
    return np.fft.rfftfreq(nfft, dt), 2.0 * np.abs(Y) / np.sum(w)


def peak_frequency(f: np.ndarray, amplitude: np.ndarray, f_min: float = 0.0) -> float | None:
    """Frequency [Hz] of the largest spectral peak above ``f_min`` [Hz], parabolically interpolated (log |Y|)
    over three bins; None if the spectrum is zero there."""
    above = np.flatnonzero(f > f_min)
    if above.size < 3 or not np.any(amplitude[above] > 0):
        return None
    k = above[int(np.argmax(amplitude[above]))]
    if k in (above[0], above[-1]):
        return float(f[k])
    a, b, c = np.log(np.maximum(amplitude[k - 1:k + 2], np.finfo(float).tiny))
    denom = a - 2 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
    return float(f[k] + shift * (f[1] - f[0]))


def dominant_frequency(t, y, scale: float | None = None) -> float | None:
    """Dominant frequency [Hz] of y over the span of t (linear trend removed, Hann window, interpolated peak).

    Frequencies below one FFT bin 1/T_w are not resolvable and are skipped. Returns None when the detrended
    signal's peak-to-peak is below 1e-6 of ``scale`` (default: max |y| over the window): no residual.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    rest = scipy.signal.detrend(y, type="linear")
    scale = float(np.max(np.abs(y))) if scale is None else scale
    if not np.ptp(rest) > NEGLIGIBLE * scale:
        return None
    f, amp = spectrum(t, y)
    return peak_frequency(f, amp, f_min=1.0 / (t[-1] - t[0]))


def zero_crossing_frequency(t, y) -> float | None:
    """Frequency [Hz] from the zero crossings t_1 < ... < t_n of y - mean: (n - 1) / (2 (t_n - t_1)) (spec §10.3).

    Crossing times are linearly interpolated; None with fewer than 2 crossings.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float) - np.mean(y)
    k = np.flatnonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)
    if k.size < 2:
        return None
    tc = t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])
    return float((tc.size - 1) / (2.0 * (tc[-1] - tc[0])))


def residual_envelope(t: np.ndarray, y: np.ndarray, frequency_hz: float | None) -> np.ndarray:
    """The largest |y| within one period of ``frequency_hz`` centred on each sample (shape of ``y``; |y| itself
    without a frequency or for fewer than 3 samples a period): the amplitude of a residual oscillation, drawn
    without its zero crossings."""
    a = np.abs(np.asarray(y, dtype=float))
    if not frequency_hz or len(t) < 2:
        return a
    size = int(round(1.0 / (frequency_hz * float(np.median(np.diff(t))))))
    return maximum_filter1d(a, size=size, mode="nearest") if size >= 3 else a
