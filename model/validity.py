"""Whether a simulation result is meaningful for its model level, judged by the arm's slope v_s [-].

A successful integration is not a meaningful result when the arm's slope v_s leaves the range its
model level describes (spec §4): LIN and LIN0 drop the shortening and NL4 truncates it (and the curvature) to a
quartic series, which is off by more than ~1 % once v_s^2 > 0.1 (|v_s| > 0.32, 18 deg); NLX is exact in the
slope, but its curvature v_ss^2/(1 - v_s^2) is amplified more than 10x once v_s^2 > 0.9 (72 deg), where the
assumed-modes result is an artefact (its 1/(1 - v_s^2) barrier keeps v_s^2 from ever reaching 1). Every
Trajectory carries a :class:`Validity` (the level's limit, the largest v_s^2 reached and when, a message saying
what to do); ``valid`` is False and ``warnings`` says why when the limit was exceeded. ``success`` stays about
the integration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VALIDITY_LIMITS = {"LIN0": 0.1, "LIN": 0.1, "NL4": 0.1, "NLX": 0.9}
"""Largest max over the arm of v_s^2 [-] at which each flexible level's result is meaningful (module docstring)."""
_LINEAR_ADVICE = 'the linear model ignores the shortening, off by > ~1 % there: use shortening = "exact" (NLX)'
VALIDITY_ADVICE = {
    "LIN0": _LINEAR_ADVICE,
    "LIN": _LINEAR_ADVICE,
    "NL4": 'NL4\'s quartic series of the shortening and curvature is off by > ~1 % there: use shortening = "exact"'
           ' (NLX)',
    "NLX": "slopes near 90 deg: the curvature 1/(1 - v_s^2) is amplified > 10x and the result is an artefact of "
           "the mode expansion (no level of this model is valid there): slow the input down (a longer slew or a "
           "smaller angle) or stiffen the arm or its root",
}


@dataclass(frozen=True)
class Validity:
    """Whether a run stayed where its model level is meaningful, judged by the arm's slope v_s [-].

    level: RIGID, LIN0, LIN, NL4 or NLX; limit_slope_sq: the level's limit on v_s^2 (``VALIDITY_LIMITS``; None
    for RIGID, which has no slope); max_slope_sq: the largest v_s^2 over the arm's quadrature nodes and the
    output times; t_max [s]: when it was reached; t_exceeded [s]: the first output time past the limit (None if
    never). ``valid`` is True when the limit was never exceeded; ``message`` says so in one line, with what to
    do when it was.
    """

    level: str
    limit_slope_sq: float | None
    max_slope_sq: float
    t_max: float | None
    t_exceeded: float | None

    @classmethod
    def of(cls, level: str, t: np.ndarray, slope_sq: np.ndarray | None) -> "Validity":
        """The validity of a run at ``level`` from v_s^2 (max over the arm, shape (n,)) at the times t [s] (n,);
        ``slope_sq`` None (a rigid model) or empty gives a valid run with no slope."""
        limit = VALIDITY_LIMITS.get(level)
        if slope_sq is None or slope_sq.size == 0 or limit is None:
            return cls(level, limit, 0.0, None, None)
        k = int(np.nanargmax(slope_sq)) if np.any(np.isfinite(slope_sq)) else 0
        over = np.flatnonzero(~(slope_sq <= limit))          # NaN counts as outside
        return cls(level, limit, float(slope_sq[k]), float(t[k]), float(t[over[0]]) if over.size else None)

    @classmethod
    def of_outputs(cls, level: str, t: np.ndarray, y: np.ndarray, output_names: tuple[str, ...]) -> "Validity":
        """The validity of a run at ``level`` from its outputs y (n, ny), named ``output_names``, at the times t [s]
        (n,): their max_slope_sq column (a model without one, a rigid arm, has no slope)."""
        slope_sq = y[:, output_names.index("max_slope_sq")] if "max_slope_sq" in output_names else None
        return cls.of(level, t, slope_sq)

    @property
    def valid(self) -> bool:
        return self.t_exceeded is None

    @property
    def message(self) -> str:
        if self.limit_slope_sq is None:
            return f"{self.level}: no slope to check"
        s = math.sqrt(self.max_slope_sq) if self.max_slope_sq >= 0 else math.nan
        slope = (f"max |v_s| = {s:.3g} ({math.degrees(math.asin(min(s, 1.0))):.3g} deg, v_s^2 = "
                 f"{self.max_slope_sq:.3g}) at t = {self.t_max:.4g} s")
        if self.valid:
            return f"within {self.level} validity: {slope} (limit v_s^2 <= {self.limit_slope_sq:g})"
        return (f"outside {self.level} validity: {slope}, past the limit v_s^2 <= {self.limit_slope_sq:g} from "
                f"t = {self.t_exceeded:.4g} s; {VALIDITY_ADVICE[self.level]}")

    def to_dict(self) -> dict:
        return {"valid": self.valid, "level": self.level, "limit_slope_sq": self.limit_slope_sq,
                "max_slope_sq": self.max_slope_sq, "t_max": self.t_max, "t_exceeded": self.t_exceeded,
                "message": self.message}
