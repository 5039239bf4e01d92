"""Input shapers (ZV, MZV, ZVD, EI, two- and three-hump EI) for one vibration mode of natural frequency ``f`` (Hz)
and damping ratio ``zeta``, their residual vibration and their insensitivity band.

A shaper is a train of impulses ``A_k`` at times ``t_k`` (``sum A_k = 1``, ``t_0 = 0``); a command convolved
with it excites the design mode with (nearly) no residual vibration. Conventions, with the damped period
``T_d = 1 / (f sqrt(1 - zeta^2))`` and ``K = exp(-zeta pi / sqrt(1 - zeta^2))``:

* ZV:  ``A = [1, K] / (1 + K)`` at ``[0, T_d/2]``.
* MZV: ``A = [1 - 1/sqrt2, (sqrt2 - 1) K^(3/4), (1 - 1/sqrt2) K^(3/2)] / sum`` at ``[0, 3 T_d/8, 3 T_d/4]``
  (zero residual at the design frequency with the spacing fixed at 3 T_d/8; Klipper's "mzv").
* ZVD: ``A = [1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d/2, T_d]``.
* EI family (Singhose et al.), residual ``V_tol`` on humps and zero between them, for a tolerance ``V_tol``:

  - EI: 3 impulses; a hump of height ``V_tol`` at the design frequency, zeros at two frequencies around it.
    Undamped: ``A = [(1+V)/4, (1-V)/2, (1+V)/4]`` at ``[0, T/2, T]``. Damped, the last impulse comes a little
    before ``T_d`` (0.977 T_d at zeta = 0.3). Singhose's curve fits are of another formulation, which pins it
    at ``T_d`` and drops the zero slope; solved exactly, its hump drifts below the design frequency and above
    ``V_tol`` (0.0502 at 0.989 f for zeta = 0.2), which splits a band measured at ``V_tol``.
  - EI2 (two-hump): 4 impulses; zero at the design frequency, humps of height ``V_tol`` below and above it,
    zeros beyond the humps. Undamped: ``A = [a, 1/2 - a, 1/2 - a, a]`` at ``[0, T/2, T, 3T/2]``,
    ``a = (3X^2 + 2X + 3V^2) / (16 X)``, ``X = (V^2 (sqrt(1 - V^2) + 1))^(1/3)``.
  - EI3 (three-hump): 5 impulses; humps of height ``V_tol`` at the design frequency and around it, four
    zeros. Undamped: ``A = [a, (1-V)/4, (1+V)/2 - 2a, (1-V)/4, a]`` at ``[0, T/2, T, 3T/2, 2T]``,
    ``a = (1 + 3V + 2 sqrt(2 V (V + 1))) / 16``.

  For ``zeta > 0`` these defining equations are solved numerically (``scipy.optimize.root``, continued in zeta
  from the undamped closed form) to round-off, instead of the literature's curve fits (whose amplitudes they
  match to ~1e-3). A "hump" is a local maximum of the residual: value ``V_tol`` and zero derivative in
  frequency at an unknown frequency; a "zero" is a vanishing residual at an unknown frequency. Every impulse
  time but the first is free. Tested ranges: zeta <= 0.3 (EI, EI2), <= 0.25 (EI3); beyond, or for a larger
  ``V_tol``, the positive solution can cease to exist (EI2 with V_tol = 0.1 near zeta = 0.29): InputError.

The residual vibration ratio is the classical "percentage vibration / 100" (Singer & Seering 1990)
``V = exp(-zeta w t_N) |sum_k A_k exp(zeta w t_k) exp(i w_d t_k)|``, ``w = 2 pi f_actual``,
``w_d = w sqrt(1 - zeta^2)``, ``t_N`` the last impulse time: the vibration left by the shaped command
relative to that of a single unit impulse. For ``zeta = 0`` it is ``|sum_k A_k exp(i w t_k)|``. The
insensitivity of a shaper is the width, in ``f_actual / f_design`` at the design damping, of the band around
the design frequency over which ``V`` stays below a tolerance (5 %: ZV 0.064, MZV 0.103, ZVD 0.287, EI 0.399,
EI2 0.725, EI3 0.964 undamped).
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from model.errors import InputError


def _bad(field: str, value, reason: str) -> InputError:
    return InputError(f"{field} = {value!r}: {reason}")


@dataclass(frozen=True, eq=False)
class Shaper:
    """Impulse train: ``amplitudes`` (-, shape (n,), sum 1) at ``times`` (s, shape (n,), 0 first, ascending).

    ``frequency_hz`` (Hz, natural) and ``zeta`` (-) are the mode it was designed for (None: built by hand).
    """

    name: str
    amplitudes: np.ndarray
    times: np.ndarray
    frequency_hz: float | None = None
    zeta: float | None = None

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
        return float(_residuals(self.amplitudes, self.times, np.array([f_actual_hz]), zeta)[0])


def _residuals(amplitudes: np.ndarray, times: np.ndarray, f_hz: np.ndarray, zeta: float) -> np.ndarray:
    """Residual vibration ratio (-) of impulses ``amplitudes`` at ``times`` (s) for every frequency of ``f_hz`` (Hz)."""
    w = 2.0 * np.pi * f_hz[:, None]
    decay = np.exp(zeta * w * (times - times[-1]))
    phase = np.exp(1j * w * math.sqrt(1.0 - zeta**2) * times)
    return np.abs(np.sum(amplitudes * decay * phase, axis=1))


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _damped(f_hz: float, zeta: float) -> tuple[float, float]:
    """Validated damped period T_d (s) and ratio K (-) of successive half-period peaks."""
    if not (_real(f_hz) and f_hz > 0.0):
        raise _bad("f_hz", f_hz, "must be a finite frequency > 0 Hz")
    if not (_real(zeta) and 0.0 <= zeta < 1.0):
        raise _bad("zeta", zeta, "must satisfy 0 <= zeta < 1")
    root = math.sqrt(1.0 - zeta**2)
    return 1.0 / (f_hz * root), math.exp(-zeta * math.pi / root)


def zv(f_hz: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper: 2 impulses, duration T_d/2."""
    T_d, K = _damped(f_hz, zeta)
    return Shaper("ZV", np.array([1.0, K]) / (1.0 + K), np.array([0.0, T_d / 2]), f_hz, zeta)


def mzv(f_hz: float, zeta: float = 0.0) -> Shaper:
    """Modified zero-vibration shaper: 3 impulses spaced 3 T_d/8, duration 3 T_d/4.

    With the spacing fixed, zero residual at the design frequency (2 real equations) and unit sum are linear in
    the amplitudes; their solution is the undamped one times ``K^(3k/4)``, exact for every zeta.
    """
    T_d, K = _damped(f_hz, zeta)
    a = np.array([1.0 - math.sqrt(0.5), math.sqrt(2.0) - 1.0, 1.0 - math.sqrt(0.5)]) * K ** (0.75 * np.arange(3))
    return Shaper("MZV", a / a.sum(), np.array([0.0, 3 * T_d / 8, 3 * T_d / 4]), f_hz, zeta)


def zvd(f_hz: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-and-derivative shaper: 3 impulses, duration T_d."""
    T_d, K = _damped(f_hz, zeta)
    return Shaper("ZVD", np.array([1.0, 2.0 * K, K**2]) / (1.0 + K) ** 2, np.array([0.0, T_d / 2, T_d]), f_hz, zeta)


@dataclass(frozen=True)
class _Family:
    """Defining equations of an EI-family shaper (see the module docstring), in design units.

    Times are in undamped design periods (t f), frequencies are ratios r = f_actual / f. ``design`` is the
    condition at r = 1: "zero" (V = 0) or "hump" (V = V_tol, dV/dr = 0); ``humps`` and
    ``zeros`` count the further humps and zeros at unknown r; every impulse time but t_0 = 0 is free.
    ``zeta_max`` is the largest damping ratio the solution is tested for.
    """

    name: str
    closed_form: object        # V_tol -> undamped amplitudes at times 0, 1/2, 1, ...
    design: str
    humps: int
    zeros: int
    zeta_max: float


def _ei_closed_form(V):
    return np.array([(1 + V) / 4, (1 - V) / 2, (1 + V) / 4])


def _ei2_closed_form(V):
    X = (V**2 * (math.sqrt(1 - V**2) + 1)) ** (1 / 3)
    a = (3 * X**2 + 2 * X + 3 * V**2) / (16 * X)
    return np.array([a, 0.5 - a, 0.5 - a, a])


def _ei3_closed_form(V):
    a = (1 + 3 * V + 2 * math.sqrt(2 * V * (V + 1))) / 16
    return np.array([a, (1 - V) / 4, (1 + V) / 2 - 2 * a, (1 - V) / 4, a])


_EI = _Family("EI", _ei_closed_form, "hump", 0, 2, 0.3)
_EI2 = _Family("EI2", _ei2_closed_form, "zero", 2, 2, 0.3)
_EI3 = _Family("EI3", _ei3_closed_form, "hump", 2, 4, 0.25)
ZETA_STEP = 0.05       # continuation step in zeta, with a secant predictor (0.1 fails for EI2, EI3 near 0.25)
ZETA_STEP_MIN = 1e-4   # smallest step tried before the branch is declared ended


def _sums(A, t, r, zeta):
    """S(r) = sum A_k exp(s r t_k) and dS/dr, s = 2 pi (zeta + i sqrt(1 - zeta^2)); V = |S| exp(-2 pi zeta r t_N)."""
    s = 2 * math.pi * complex(zeta, math.sqrt(1 - zeta**2))
    e = A * np.exp(s * r * t)
    return e.sum(), (e * s * t).sum()


def _family_equations(x, family: _Family, n: int, zeta: float, V_tol: float) -> np.ndarray:
    """The family's equations at unknowns x = [A_0..A_{n-2}, free times, hump ratios, zero ratios]."""
    A = np.append(x[:n - 1], 1.0 - x[:n - 1].sum())
    t = np.append(0.0, x[n - 1:2 * n - 2])
    humps, zeros = x[2 * n - 2:2 * n - 2 + family.humps], x[2 * n - 2 + family.humps:]
    decay = -2 * math.pi * zeta * t[-1]

    def value(r):
        return abs(_sums(A, t, r, zeta)[0]) * math.exp(decay * r) - V_tol

    def slope(r):                      # d(V^2)/dr / (2 exp(2 decay r))
        S, dS = _sums(A, t, r, zeta)
        return (S.conjugate() * dS).real + decay * abs(S) ** 2

    out = []
    if family.design == "zero":
        S = _sums(A, t, 1.0, zeta)[0]
        out += [S.real, S.imag]
    else:
        out += [value(1.0), slope(1.0)]
    for r in humps:
        out += [value(r), slope(r)]
    for r in zeros:
        S = _sums(A, t, r, zeta)[0]
        out += [S.real, S.imag]
    return np.array(out)


def _undamped_extrema(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frequency ratios of the local maxima and minima (0.2 < r < 1.8, r != 1) of an undamped half-period train."""
    r = np.linspace(0.2, 1.8, 16001)
    V = _residuals(A, 0.5 * np.arange(A.size), r, 0.0)
    inner = np.arange(1, r.size - 1)
    far = np.abs(r[inner] - 1.0) > 1e-3
    maxima = inner[far & (V[inner] > V[inner - 1]) & (V[inner] >= V[inner + 1])]
    minima = inner[far & (V[inner] < V[inner - 1]) & (V[inner] <= V[inner + 1])]
    return r[maxima], r[minima]


@functools.lru_cache(maxsize=256)
def _solve_family(family: _Family, zeta: float, V_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes (-) and times (undamped design periods) of the family's shaper for ``zeta > 0``.

    Continuation in zeta from the undamped closed form with a secant predictor; a step that does not converge
    is halved, down to ZETA_STEP_MIN, below which the branch of positive solutions is taken to end.
    """
    A0 = family.closed_form(V_tol)
    n = A0.size
    maxima, minima = _undamped_extrema(A0)
    x, z_x = np.concatenate([A0[:-1], 0.5 * np.arange(1, n), maxima, minima]), 0.0
    slope, step, miss = np.zeros_like(x), ZETA_STEP, math.inf
    with np.errstate(over="ignore", invalid="ignore"):    # trial points far off the branch overflow exp
        while z_x < zeta and step >= ZETA_STEP_MIN:
            z = min(zeta, z_x + step)
            sol = scipy.optimize.root(_family_equations, x + slope * (z - z_x), args=(family, n, z, V_tol),
                                      method="hybr", options={"xtol": 1e-14})
            miss = np.max(np.abs(_family_equations(sol.x, family, n, z, V_tol)))
            if miss < 1e-12:
                slope, x, z_x = (sol.x - x) / (z - z_x), sol.x, z
            else:
                step /= 2
    A = np.append(x[:n - 1], 1.0 - x[:n - 1].sum())
    t = np.append(0.0, x[n - 1:2 * n - 2])
    if not (z_x == zeta and np.all(A > 0.0) and np.all(np.diff(t) > 0.0)):
        raise _bad("zeta", zeta, f"no positive {family.name} shaper with V_tol = {V_tol} found "
                                 f"beyond zeta = {z_x:.4g} (equations met to {miss:.1e})")
    return A, t


def _ei_family(family: _Family, f_hz: float, zeta: float, V_tol: float) -> Shaper:
    _damped(f_hz, zeta)
    if not (_real(V_tol) and 0.0 < V_tol < 1.0):
        raise _bad("V_tol", V_tol, "must satisfy 0 < V_tol < 1")
    if zeta > family.zeta_max:
        raise _bad("zeta", zeta, f"the {family.name} shaper is solved and tested for zeta <= {family.zeta_max}")
    if zeta == 0.0:
        A = family.closed_form(V_tol)
        t = 0.5 * np.arange(A.size)
    else:
        A, t = _solve_family(family, float(zeta), float(V_tol))
    return Shaper(family.name, A, t / f_hz, f_hz, zeta)


def ei(f_hz: float, zeta: float = 0.0, V_tol: float = 0.05) -> Shaper:
    """Extra-insensitive shaper, residual hump ``V_tol`` (-) at the design frequency: 3 impulses, duration T
    undamped (a little less than T_d when damped)."""
    return _ei_family(_EI, f_hz, zeta, V_tol)


def ei2(f_hz: float, zeta: float = 0.0, V_tol: float = 0.05) -> Shaper:
    """Two-hump extra-insensitive shaper (humps of height ``V_tol``, zero at the design frequency): 4 impulses,
    duration 3T/2 undamped."""
    return _ei_family(_EI2, f_hz, zeta, V_tol)


def ei3(f_hz: float, zeta: float = 0.0, V_tol: float = 0.05) -> Shaper:
    """Three-hump extra-insensitive shaper (humps of height ``V_tol``, one at the design frequency): 5 impulses,
    duration 2T undamped."""
    return _ei_family(_EI3, f_hz, zeta, V_tol)


SHAPERS = {"zv": zv, "mzv": mzv, "zvd": zvd, "ei": ei, "ei2": ei2, "ei3": ei3}
"""Shaper factories by name; each takes (f_hz, zeta) and the EI family also ``V_tol``."""


def make_shaper(name: str, f_hz: float, zeta: float = 0.0, **options) -> Shaper:
    """The shaper ``name`` (one of ``SHAPERS``) for a mode of natural frequency ``f_hz`` (Hz) and damping ``zeta``.

    ``options``: ``V_tol`` (-) for the EI family. Raises ``InputError`` naming the field (name, f_hz, zeta, the
    option) for an unknown name, a bad value or an option the shaper does not take.
    """
    if not isinstance(name, str) or name not in SHAPERS:
        raise _bad("name", name, f"unknown shaper (one of {', '.join(SHAPERS)})")
    allowed = ("V_tol",) if name.startswith("ei") else ()
    for key, value in options.items():
        if key not in allowed:
            raise _bad(key, value, f"not an option of the {name} shaper (options: {', '.join(allowed) or 'none'})")
    return SHAPERS[name](f_hz, zeta, **options)


@dataclass(frozen=True)
class Insensitivity:
    """Band ``low .. high`` of f_actual / f_design (-) around 1 where the residual is <= ``tolerance`` (-).

    ``high`` is ``inf`` when the residual provably stays below the tolerance at every higher frequency.
    """

    low: float
    high: float
    tolerance: float

    @property
    def width(self) -> float:
        """Normalised band width (-), e.g. 0.287 for the undamped ZVD at 5 %."""
        return self.high - self.low


BAND_LIMIT = 1e3   # f_actual / f_design beyond which an upper edge is no longer searched for


def insensitivity(shaper: Shaper, tolerance: float = 0.05) -> Insensitivity:
    """The band of frequency ratios around the design where the residual stays <= ``tolerance``, damping held.

    The residual is evaluated at the shaper's design damping ``zeta`` for f_actual = r f_design, walking out
    from r = 1 on a grid of 64 points per period of the fastest term of V(r) (so no excursion hides between
    points), each edge then found by root bracketing to 1e-13. The lower edge exists since V(0) = 1. Above the
    design, a damped mode's residual tends to the last amplitude A_N: the walk stops at ``high = inf`` once the
    bound ``A_N + sum_k A_k exp(-2 pi zeta r (t_N - t_k) f)`` (triangle inequality, decreasing in r) is below
    the tolerance. A band that does not contain r = 1 is empty (width 0). Humps designed to touch the tolerance
    (EI family) count as inside: a grid point is outside above ``tolerance (1 + 1e-9)``, far above their
    round-off (1e-15) and far below any physical meaning; the edges are where V = tolerance.
    """
    if shaper.frequency_hz is None:
        raise _bad("frequency_hz", None, f"the {shaper.name} shaper has no design frequency")
    if not (_real(tolerance) and 0.0 < tolerance < 1.0):
        raise _bad("tolerance", tolerance, "must satisfy 0 < tolerance < 1")
    A, t, zeta = shaper.amplitudes, shaper.times * shaper.frequency_hz, shaper.zeta or 0.0
    level = tolerance * (1.0 + 1e-9)

    def excess(r):
        return _residuals(A, t, np.atleast_1d(r), zeta) - tolerance

    def edge(r):                       # first exit on the walk r (r[0] inside) where V = tolerance, or None
        out = np.flatnonzero(excess(r) > level - tolerance)
        if out.size == 0:
            return None
        inside = r[out[0] - 1]         # V <= level there; above the tolerance only on a hump touching it
        return inside if excess(inside)[0] >= 0.0 else scipy.optimize.brentq(
            lambda x: excess(x)[0], inside, r[out[0]], xtol=1e-13)

    if excess(1.0)[0] > level - tolerance:
        return Insensitivity(1.0, 1.0, tolerance)
    n = math.ceil(64 * max(t[-1], 0.5))         # points per unit of r
    low = edge(np.linspace(1.0, 0.0, n + 1))
    r0 = 1.0
    while r0 < BAND_LIMIT:
        high = edge(np.linspace(r0, r0 + 1.0, n + 1))
        if high is not None:
            return Insensitivity(low, high, tolerance)
        r0 += 1.0
        if A[-1] + np.sum(A[:-1] * np.exp(-2 * math.pi * zeta * r0 * (t[-1] - t[:-1]))) <= level:
            return Insensitivity(low, math.inf, tolerance)
    raise _bad("tolerance", tolerance, f"no upper band edge below f_actual / f_design = {BAND_LIMIT:g}")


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
