"""The fitted fields of an identification: which scene fields may be fitted (``FITTABLE``), their bounds and the
scaled unknown of the least squares (``FitField``), parsed from the ``--fit`` text (``parse_fields``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from model.motor import resistive_coefficients
from model.errors import InputError, SceneError
from model.scene import Scene

FITTABLE = ("arm.EI", "root.K_e", "hub.extra_inertia", "payload.mass", "payload.inertia", "motor.R_a",
            "motor.K_m", "motor.K_b", "motor.B", "model.damping")
"""Dotted scene fields ``identify`` can fit (the physics parameters)."""
BOUND_FACTOR = 10.0         # default bounds of a nonzero field: initial / 10 .. initial * 10


@dataclass(frozen=True)
class FitField:
    """One fitted field: dotted name, initial value (the scene's), bounds lo..hi and a scale.

    The unknown of the least squares is z = log(value / scale) where the bounds are positive (EI, K_e, motor
    constants: the valleys of a frequency, f ~ sqrt(EI) g(K_e), are straighter in logarithms), else
    z = value / scale (fields that may be 0).
    """

    name: str
    initial: float
    lo: float
    hi: float
    scale: float

    @property
    def log(self) -> bool:
        return self.lo > 0

    def z(self, value):
        return np.log(value / self.scale) if self.log else value / self.scale

    def value(self, z):
        return self.scale * np.exp(z) if self.log else self.scale * z

    def dvalue_dz(self, z):
        return self.value(z) if self.log else self.scale


def parse_fields(text: str, scene: Scene) -> tuple[FitField, ...]:
    """``"arm.EI,root.K_e=0.05:0.5"`` -> FitFields; "EI" is short for arm.EI. Raises SceneError naming the field
    (unknown, not fittable, clamped root, bounds that exclude the scene's value) or InputError (syntax)."""
    out = []
    for part in [p.strip() for p in text.split(",") if p.strip()]:
        name, sep, bounds = part.partition("=")
        name = {"EI": "arm.EI"}.get(name.strip(), name.strip())
        lo = hi = None
        if sep:
            a, colon, b = bounds.partition(":")
            try:
                lo, hi = float(a), float(b)
            except ValueError:
                raise InputError(f"{name} = {bounds}: bounds must be LO:HI numbers") from None
            if not colon or not lo < hi:
                raise InputError(f"{name} = {bounds}: bounds must be LO:HI with LO < HI")
        out.append(fit_field(scene, name, lo, hi))
    if not out:
        raise InputError(f"--fit = {text!r}: name at least one field ({', '.join(FITTABLE)})")
    names = [f.name for f in out]
    if len(set(names)) < len(names):
        raise InputError(f"--fit = {text}: a field is named twice")
    return tuple(out)


def fit_field(scene: Scene, name: str, lo: float | None = None, hi: float | None = None) -> FitField:
    """The FitField of a dotted field of ``scene`` with bounds (default: see ``_default_bounds``)."""
    table, _, key = name.partition(".")
    value = getattr(getattr(scene, table, None), key, None) if key else None
    if value is None or isinstance(value, (bool, str)):
        scene.replace(name, value)          # raises "unknown scene field" for a name that is not a field
    if name not in FITTABLE:
        raise SceneError(name, value, f"cannot be fitted (fittable: {', '.join(FITTABLE)})")
    if not math.isfinite(value):
        raise SceneError(name, value, "a clamped root cannot be fitted: give a finite initial K_e in the scene")
    if scene.drive.kind == "torque" and name.startswith("motor.") and name != "motor.B":
        raise SceneError(name, value, "a torque-driven model has no motor circuit: this field has no effect")
    scale = abs(value) if value != 0 else _zero_scale(scene, name)
    d_lo, d_hi = _default_bounds(value, scale)
    lo, hi = (d_lo if lo is None else lo), (d_hi if hi is None else hi)
    if not lo <= value <= hi:
        raise SceneError(name, value, f"the scene's value is outside the bounds {lo:g}:{hi:g}")
    return FitField(name, float(value), float(lo), float(hi), float(scale))


def _zero_scale(scene: Scene, name: str) -> float:
    """A natural size of a field whose initial value is 0 (its FD step and 'relative' std refer to it)."""
    m_A, l = scene.arm.mass, scene.arm.length
    mot = scene.motor
    return {"payload.mass": m_A, "payload.inertia": m_A * l**2, "hub.extra_inertia": scene.inertia_total,
            "motor.B": max(resistive_coefficients(mot.R_a, mot.torque_constant, mot.emf_constant)[1], 1e-6),
            "model.damping": 0.01}[name]


def _default_bounds(value: float, scale: float) -> tuple[float, float]:
    if value > 0:
        return value / BOUND_FACTOR, value * BOUND_FACTOR
    return 0.0, BOUND_FACTOR * scale
