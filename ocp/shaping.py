"""Input shapers (ZV, ZVD, EI) for one vibration mode of frequency ``f`` (Hz) and damping ratio ``zeta``.

A shaper is a train of impulses ``A_k`` at times ``t_k`` (``sum A_k = 1``, ``t_0 = 0``); a command convolved
with it excites the design mode with (nearly) no residual vibration. Conventions, with the damped period
``T_d = 1 / (f sqrt(1 - zeta^2))`` and ``K = exp(-zeta pi / sqrt(1 - zeta^2))``:

* ZV:  ``A = [1, K] / (1 + K)`` at ``[0, T_d/2]``.
* ZVD: ``A = [1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d/2, T_d]``.
* EI (extra-insensitive, residual ``V_tol`` at the design frequency and zero at two frequencies around it):
  undamped closed form ``A = [(1+V)/4, (1-V)/2, (1+V)/4]`` at ``[0, T_d/2, T_d]``; for ``zeta > 0`` the
  curve fits of Singhose et al. (valid for ``0 <= zeta <= 0.3``, ``V_tol <= 0.2``).

The residual vibration ratio is the classical "percentage vibration / 100" (Singer & Seering 1990)
``V = exp(-zeta w t_N) |sum_k A_k exp(zeta w t_k) exp(i w_d t_k)|``, ``w = 2 pi f_actual``,
``w_d = w sqrt(1 - zeta^2)``, ``t_N`` the last impulse time: the vibration left by the shaped command
relative to that of a single unit impulse. For ``zeta = 0`` it is ``|sum_k A_k exp(i w t_k)|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.errors import InputError


def _bad(field: str, value, reason: str) -> InputError:
    return InputError(f"{field} = {value!r}: {reason}")


@dataclass(frozen=True, eq=False)
class Shaper:
    """Impulse train: ``amplitudes`` (-, shape (n,), sum 1) at ``times`` (s, shape (n,), 0 first, ascending)."""

    name: str
    amplitudes: np.ndarray
    times: np.ndarray

    def __post_init__(self):
        a = np.array(self.amplitudes, dtype=float)
        t = np.array(self.times, dtype=float)
        if a.ndim != 1 or a.shape != t.shape or a.size == 0:
            raise _bad("amplitudes", self.amplitudes, "must be 1-D and as long as times")
        if not (np.all(np.isfinite(a)) and abs(a.sum() - 1.0) < 1e-12):
            raise _bad("amplitudes", self.amplitudes, "must be finite and sum to 1")
        if not (np.all(np.isfinite(t)) and t[0] == 0.0 and np.all(np.diff(t) > 0.0)):
            raise _bad("times", self.times, "must be finite, start at 0 s and increase")
        a.flags.writeable = t.flags.writeable = False
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "times", t)

    @property
    def duration(self) -> float:
        """Time of the last impulse (s): how much the shaper lengthens a command."""
        return float(self.times[-1])

    def residual(self, f_actual_hz: float, zeta: float = 0.0) -> float:
        """Residual vibration ratio (-) left in a mode of frequency ``f_actual_hz`` (Hz) and damping ``zeta``."""
        w = 2.0 * np.pi * f_actual_hz
        decay = np.exp(zeta * w * (self.times - self.duration))
        phase = np.exp(1j * w * math.sqrt(1.0 - zeta**2) * self.times)
        return float(abs(np.sum(self.amplitudes * decay * phase)))


def _damped(f_hz: float, zeta: float) -> tuple[float, float]:
    """Validated damped period T_d (s) and ratio K (-) of successive half-period peaks."""
    if not (math.isfinite(f_hz) and f_hz > 0.0):
        raise _bad("f_hz", f_hz, "must be a finite frequency > 0 Hz")
    if not (math.isfinite(zeta) and 0.0 <= zeta < 1.0):
        raise _bad("zeta", zeta, "must satisfy 0 <= zeta < 1")
    root = math.sqrt(1.0 - zeta**2)
    return 1.0 / (f_hz * root), math.exp(-zeta * math.pi / root)


def zv(f_hz: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper: 2 impulses, duration T_d/2."""
    T_d, K = _damped(f_hz, zeta)
    return Shaper("ZV", np.array([1.0, K]) / (1.0 + K), np.array([0.0, T_d / 2]))


def zvd(f_hz: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-and-derivative shaper: 3 impulses, duration T_d."""
    T_d, K = _damped(f_hz, zeta)
    return Shaper("ZVD", np.array([1.0, 2.0 * K, K**2]) / (1.0 + K) ** 2, np.array([0.0, T_d / 2, T_d]))


def ei(f_hz: float, zeta: float = 0.0, V_tol: float = 0.05) -> Shaper:
    """Extra-insensitive shaper with residual ``V_tol`` (-) at the design frequency: 3 impulses, duration T_d."""
    T_d, _ = _damped(f_hz, zeta)
    if not (math.isfinite(V_tol) and 0.0 < V_tol < 1.0):
        raise _bad("V_tol", V_tol, "must satisfy 0 < V_tol < 1")
    if zeta == 0.0:
        a1 = a3 = (1.0 + V_tol) / 4.0
        t2 = 0.5
    else:
        if zeta > 0.3 or V_tol > 0.2:
            raise _bad("zeta" if zeta > 0.3 else "V_tol", zeta if zeta > 0.3 else V_tol,
                       "outside the EI curve-fit range (zeta <= 0.3, V_tol <= 0.2)")
        V, z = V_tol, zeta
        a1 = 0.24968 + 0.24961 * V + (0.80008 + 1.23328 * V) * z + (0.49599 + 3.17316 * V) * z**2
        a3 = 0.25149 + 0.21474 * V + (-0.83249 + 1.41498 * V) * z + (0.85181 - 4.90094 * V) * z**2
        t2 = (0.49990 + (0.46159 + 8.57843 * V) * V * z + (4.26169 - 108.644 * V) * V * z**2
              + (1.75601 + 336.989 * V) * V * z**3)
    return Shaper("EI", np.array([a1, 1.0 - a1 - a3, a3]), np.array([0.0, t2 * T_d, T_d]))


def shape_signal(t: np.ndarray, y: np.ndarray, shaper: Shaper) -> tuple[np.ndarray, np.ndarray]:
    """Convolve a sampled signal with the shaper: ``y_s(t) = sum_k A_k y(t - t_k)``.

    ``t`` (s, shape (n,), strictly increasing, uniform or not) and ``y`` (any unit, shape (n,)) define
    ``y`` by linear interpolation, zero before ``t[0]`` (the drive is off before it starts) and held at
    ``y[-1]`` after ``t[-1]``. Returns ``(t_s, y_s)``, shape (m,): the grid is the union of ``t + t_k`` for
    all k (points closer than 1e-12 of the span merged), ending at ``t[-1] + duration``; ``y_s`` is exact at
    every grid point and linear between them. A nonzero ``y[0]`` makes each shifted copy jump at
    ``t[0] + t_k``; on this grid that jump becomes a ramp over one interval (prepend a zero sample at
    ``t[0]`` to keep it sharp in the input too).
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if t.ndim != 1 or t.size < 2 or not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0.0)):
        raise _bad("t", t, "must be 1-D, finite, strictly increasing, with at least 2 samples")
    if y.shape != t.shape or not np.all(np.isfinite(y)):
        raise _bad("y", y, "must be finite and shaped like t")
    grid = np.unique(np.concatenate([t + tk for tk in shaper.times]))
    grid = grid[np.diff(grid, prepend=-np.inf) > 1e-12 * (grid[-1] - grid[0])]
    values = sum(A * np.interp(grid - tk, t, y, left=0.0, right=y[-1])
                 for A, tk in zip(shaper.amplitudes, shaper.times))
    return grid, values


@dataclass(frozen=True, eq=False)
class ShapedProfile:
    """Profile-like: ``base`` (duration ``T - shaper.duration``) convolved with ``shaper``; total time ``T`` (s)."""

    base: object
    shaper: Shaper

    @property
    def T(self) -> float:
        """Total slew time (s)."""
        return self.base.T + self.shaper.duration

    @property
    def theta_T(self) -> float:
        """Final angle (rad); unchanged by shaping since the amplitudes sum to 1."""
        return self.base.theta_T

    @property
    def kind(self) -> str:
        """e.g. ``"cycloidal+ZV"``."""
        return f"{self.base.kind}+{self.shaper.name}"

    @property
    def breakpoints(self) -> np.ndarray:
        """The base profile's breakpoints shifted by every impulse time (s), sorted, shape (k,)."""
        return np.unique(np.add.outer(self.shaper.times, self.base.breakpoints).ravel())

    def evaluate(self, t) -> np.ndarray:
        """``sum_k A_k base(t - t_k)`` for theta and its 3 derivatives; shape ``(4, *t.shape)`` as ``Profile``."""
        t = np.asarray(t, dtype=float)
        return sum(A * self.base.evaluate(t - tk) for A, tk in zip(self.shaper.amplitudes, self.shaper.times))

    def with_time(self, T: float) -> ShapedProfile:
        """Same base kind and shaper with total slew time ``T`` (s)."""
        return shaped_profile(self.base.with_time(T), self.shaper)


def shaped_profile(profile, shaper: Shaper) -> ShapedProfile:
    """Shape a rest-to-rest ``profile`` (``Profile``-like) keeping its total slew time ``profile.T``.

    The base profile is stretched to ``profile.T - shaper.duration`` and convolved with the impulses, so the
    result still starts at rest at 0, reaches ``theta_T`` at rest at ``profile.T`` and has the base's end
    conventions. Raises ``InputError`` (a ValueError) naming ``T`` when the shaper is not shorter than it.
    """
    if shaper.duration >= profile.T:
        raise _bad("T", profile.T, f"slew time must exceed the {shaper.name} shaper duration {shaper.duration:.6g} s")
    return ShapedProfile(profile.with_time(profile.T - shaper.duration), shaper)
