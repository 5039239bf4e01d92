"""Rest-to-rest hub-angle profiles from 0 to ``theta_T`` in time ``T`` (spec §9), with exact derivatives.

Every profile is ``theta(t) = theta_T * s(tau)`` with ``tau = t/T`` and a normalised shape ``s`` going from
``s(0) = 0`` to ``s(1) = 1``, so the k-th time derivative is ``theta_T / T**k * s^(k)(tau)``.

Kinds (``s`` on ``0 <= tau <= 1``):

* ``cycloidal`` (default of the spec): ``s = tau - sin(2 pi tau) / (2 pi)``; the jerk jumps at 0 and T.
* ``poly345``: ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``; the jerk jumps at 0 and T.
* ``poly4567``: ``s = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7``; jerk continuous and zero at the ends.
* ``trapezoidal``: trapezoidal velocity with acceleration fraction ``f_a``: constant acceleration
  ``+-theta_dot_max / (f_a T)`` on ``[0, f_a T)`` and ``((1 - f_a) T, T]``, cruise at
  ``theta_dot_max = theta_T / ((1 - f_a) T)`` in between. The acceleration jumps at 0, f_a T, (1 - f_a) T
  and T, and the jerk is zero almost everywhere (its true value is a sum of Dirac impulses that
  ``evaluate`` does not return). The ideal armature voltage ``L_a di/dt`` would therefore contain impulses
  when ``L_a > 0``: design it with ``L_a = 0`` (or a smooth profile) and say so.

Values at the ends: ``evaluate`` returns the one-sided *interior* limit at ``t = 0`` and ``t = T`` exactly
(the formula on the closed interval [0, T]); theta(T) = theta_T and theta_dot(0) = theta_dot(T) = 0 hold
exactly in floating point (the shapes are evaluated mirrored about T/2). For example the cycloidal jerk is ``4 pi^2 theta_T / T^3`` at both
ends and the trapezoidal acceleration is ``+a_max`` at 0 and ``-a_max`` at T. Before 0 everything is 0;
after T ``theta = theta_T`` and the derivatives are 0.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from model.errors import InputError

PROFILE_KINDS = ("cycloidal", "poly345", "poly4567", "trapezoidal")

# Peak |s'| and |s''| of the normalised shapes (trapezoidal depends on f_a and is computed in place).
# poly345: s'' = 60 tau (1 - tau)(1 - 2 tau), maximal at tau = 1/2 - 1/(2 sqrt 3): 10/sqrt(3).
# poly4567: s'' = 420 u^2 sqrt(1 - 4u), u = tau (1 - tau), maximal at u = 1/5: 420 / (25 sqrt 5).
_PEAK_S1 = {"cycloidal": 2.0, "poly345": 30.0 / 16.0, "poly4567": 140.0 / 64.0}
_PEAK_S2 = {"cycloidal": 2.0 * math.pi, "poly345": 10.0 / math.sqrt(3.0), "poly4567": 420.0 / (25.0 * math.sqrt(5.0))}

# Polynomial coefficients of s in ascending powers of tau.
_POLY = {
    "poly345": np.array([0, 0, 0, 10, -15, 6], dtype=float),
    "poly4567": np.array([0, 0, 0, 0, 35, -84, 70, -20], dtype=float),
}


def _bad(field: str, value, reason: str) -> InputError:
    return InputError(f"{field} = {value!r}: {reason}")


def _cycloidal(tau: np.ndarray) -> np.ndarray:
    w = 2.0 * np.pi * tau
    return np.stack([tau - np.sin(w) / (2.0 * np.pi), 1.0 - np.cos(w),
                     2.0 * np.pi * np.sin(w), 4.0 * np.pi**2 * np.cos(w)])


def _polynomial(coef: np.ndarray, tau: np.ndarray) -> np.ndarray:
    p = np.polynomial.Polynomial(coef)
    return np.stack([p(tau), p.deriv(1)(tau), p.deriv(2)(tau), p.deriv(3)(tau)])


def _trapezoidal(f_a: float, u: np.ndarray) -> np.ndarray:
    v = 1.0 / (1.0 - f_a)  # cruise s'
    a = v / f_a            # s'' while accelerating
    accel = u < f_a
    s = np.where(accel, 0.5 * a * u**2, 0.5 * v * f_a + v * (u - f_a))
    return np.stack([s, np.where(accel, a * u, v), np.where(accel, a, 0.0), np.zeros_like(u)])


@dataclass(frozen=True)
class Profile:
    """A rest-to-rest angle profile; see the module docstring for the formulas and end conventions.

    ``kind`` is one of ``PROFILE_KINDS``; ``theta_T`` (rad) any finite nonzero value; ``T`` (s) > 0;
    ``accel_fraction`` (-) is used by ``trapezoidal`` only and must satisfy ``0 < f_a <= 0.5``.
    """

    kind: str
    theta_T: float
    T: float
    accel_fraction: float = 0.25

    def __post_init__(self):
        if self.kind not in PROFILE_KINDS:
            raise _bad("kind", self.kind, f"must be one of {PROFILE_KINDS}")
        for field in ("theta_T", "T", "accel_fraction"):
            value = getattr(self, field)
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise _bad(field, value, "must be a real number") from None
            if not math.isfinite(number):
                raise _bad(field, value, "must be finite")
            object.__setattr__(self, field, number)
        if self.theta_T == 0.0:
            raise _bad("theta_T", self.theta_T, "must be nonzero (a rest-to-rest slew)")
        if self.T <= 0.0:
            raise _bad("T", self.T, "must be > 0 s")
        if not 0.0 < self.accel_fraction <= 0.5:
            raise _bad("accel_fraction", self.accel_fraction, "must satisfy 0 < accel_fraction <= 0.5")

    def evaluate(self, t) -> np.ndarray:
        """Angle and derivatives at times ``t`` (s, any shape).

        Returns an array of shape ``(4, *t.shape)``: theta (rad), theta_dot (rad/s), theta_ddot (rad/s^2),
        theta_dddot (rad/s^3). At t = 0 and t = T exactly: the interior one-sided limit.
        """
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self.T, 0.0, 1.0)
        s = self._shape(tau)
        scale = self.theta_T / self.T ** np.arange(4.0)
        out = scale.reshape((4,) + (1,) * t.ndim) * s
        outside = (t < 0.0) | (t > self.T)
        out[:, outside] = 0.0
        out[0, t > self.T] = self.theta_T
        return out

    def _shape(self, tau: np.ndarray) -> np.ndarray:
        """s, s', s'', s''' at tau in [0, 1], shape (4, *tau.shape).

        Every shape is point-symmetric, s(1 - u) = 1 - s(u); it is evaluated on the first half only and
        mirrored, which makes theta(T) = theta_T and the end derivatives exact and keeps the round-off
        near T relative to the small remaining distance (theta stays monotonic).
        """
        second = tau > 0.5
        u = np.where(second, 1.0 - tau, tau)
        if self.kind == "cycloidal":
            s = _cycloidal(u)
        elif self.kind == "trapezoidal":
            s = _trapezoidal(self.accel_fraction, u)
        else:
            s = _polynomial(_POLY[self.kind], u)
        s[0] = np.where(second, 1.0 - s[0], s[0])
        s[2] = np.where(second, -s[2], s[2])
        return s

    @property
    def peak_velocity(self) -> float:
        """Closed-form max |theta_dot| over the slew (rad/s)."""
        s1 = 1.0 / (1.0 - self.accel_fraction) if self.kind == "trapezoidal" else _PEAK_S1[self.kind]
        return abs(self.theta_T) / self.T * s1

    @property
    def peak_acceleration(self) -> float:
        """Closed-form max |theta_ddot| over the slew (rad/s^2)."""
        f_a = self.accel_fraction
        s2 = 1.0 / (f_a * (1.0 - f_a)) if self.kind == "trapezoidal" else _PEAK_S2[self.kind]
        return abs(self.theta_T) / self.T**2 * s2

    @property
    def breakpoints(self) -> np.ndarray:
        """Times (s) where one of theta_dot, theta_ddot, theta_dddot is discontinuous, shape (k,).

        Cycloidal and poly345: the jerk jumps at 0 and T; poly4567: none; trapezoidal: the acceleration
        jumps at 0, f_a T, (1 - f_a) T and T (a single middle point when f_a = 1/2). Integrators should
        stop at these times.
        """
        if self.kind == "poly4567":
            return np.empty(0)
        if self.kind == "trapezoidal":
            f_a = self.accel_fraction
            return np.unique(np.array([0.0, f_a, 1.0 - f_a, 1.0]) * self.T)
        return np.array([0.0, self.T])

    @property
    def jerk_jumps(self) -> bool:
        """True when theta_dddot is discontinuous (or impulsive, trapezoidal): V jumps if L_a > 0."""
        return self.kind != "poly4567"

    def with_time(self, T: float) -> Profile:
        """The same profile (kind, theta_T, accel_fraction) with duration ``T`` (s)."""
        return dataclasses.replace(self, T=T)


def make_profile(kind: str, theta_T: float, T: float, **kw) -> Profile:
    """Validated ``Profile``; ``kw`` may hold ``accel_fraction`` only. Raises ``InputError`` (a ValueError)
    whose message starts with the offending field name."""
    unknown = set(kw) - {"accel_fraction"}
    if unknown:
        name = sorted(unknown)[0]
        raise _bad(name, kw[name], "unknown profile option (only accel_fraction)")
    return Profile(kind, theta_T, T, **kw)
