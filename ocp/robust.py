"""The ``--robust`` band of a robust slew: which scene fields a user may vary, and over which absolute range.

Syntax (``flexarm slew --robust``): comma-separated ``FIELD=REL`` or ``FIELD=LO:HI`` items, e.g.
``EI=0.64:1.44,payload.mass=0.1``.

* ``FIELD=REL``: the symmetric relative band nominal x (1 - REL) .. nominal x (1 + REL), 0 < REL < 1.
* ``FIELD=LO:HI``: the factor range nominal x LO .. nominal x HI, 0 < LO < HI (``EI=0.64:1.44`` is the first
  frequency +-20 %: f1 grows as sqrt(EI)).
* A field whose nominal value is 0 (``payload.mass`` on a scene without payload) takes the numbers as ABSOLUTE
  values in SI units: ``REL`` -> 0 .. REL (REL > 0), ``LO:HI`` -> LO .. HI (0 <= LO < HI).

FIELD is a dotted scene field among ``PHYSICAL_FIELDS`` (the fields that enter the dynamics) or an alias of
``ALIASES`` (a key that names one of them unambiguously: ``EI`` -> ``arm.EI``, ``K_e`` -> ``root.K_e``, ...).
A field is refused where it does not change the scene's physics: the motor fields on a torque drive (the
model takes the hub torque itself; only ``motor.B`` acts), ``motor.L_a`` without ``model.inductance``,
``arm.EI`` and ``root.K_e`` on a rigid model, ``hub.mass`` on a hub of radius 0 (the hub inertia is
m R^2 / 2 + extra_inertia), and ``root.K_e`` on a clamped root (K_e = inf: every sample would be the same arm).
Each end of a band must itself be a valid scene (``Scene.replace``, which names the field and its range).
"""

from __future__ import annotations

import math

from model.errors import InputError, SceneError
from model.scene import Scene

PHYSICAL_FIELDS = ("arm.EI", "arm.rho", "payload.mass", "payload.inertia", "root.K_e", "hub.extra_inertia",
                   "hub.mass", "motor.R_a", "motor.K_m", "motor.K_b", "motor.B", "motor.L_a")
ALIASES = {"EI": "arm.EI", "rho": "arm.rho", "K_e": "root.K_e", "R_a": "motor.R_a", "K_m": "motor.K_m",
           "K_b": "motor.K_b", "B": "motor.B", "L_a": "motor.L_a"}
VOLTAGE_ONLY = ("motor.R_a", "motor.K_m", "motor.K_b", "motor.L_a")


def _no_effect(scene: Scene, field: str) -> str | None:
    """Why ``field`` does not change the physics of ``scene`` (None: it does)."""
    kind = scene.drive.kind
    if field in VOLTAGE_ONLY and kind != "voltage":
        return f"{field} has no effect on a {kind} drive (the model takes the hub {kind} itself)"
    if field == "motor.B" and kind == "angle":
        return "motor.B has no effect under a prescribed hub angle"
    if field == "motor.L_a" and not (scene.model.inductance or scene.model.auto):
        return "motor.L_a has no effect with model.inductance = false (the current is algebraic)"
    if field in ("arm.EI", "root.K_e") and scene.model.rigid:
        return f"{field} has no effect on a rigid model (model.rigid = true)"
    if field == "hub.mass" and scene.hub.radius == 0:
        return "hub.mass has no effect on a hub of radius 0 (its inertia is m R^2 / 2 + extra_inertia)"
    if field == "root.K_e" and scene.root.clamped:
        return "a clamped root has no stiffness to vary: set root.K_e first"
    return None


def _number(text: str, part: str, field: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{field}: {text.strip()!r} in {part.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{field}: {text.strip()!r} in {part.strip()!r} must be finite")
    return value


def relative_band(nominal: float, rel: float) -> tuple[float, float]:
    """(lo, hi) of a relative band: nominal x (1 -+ rel), or 0..rel (absolute, SI units) where the nominal is 0.
    The callers check rel (``parse_robust``: 0 < rel < 1; ``ocp.slew_setup.robust_band``: rel > 0)."""
    return (0.0, float(rel)) if nominal == 0 else (nominal * (1 - rel), nominal * (1 + rel))


def _band(scene: Scene, field: str, spec: str, part: str) -> tuple[float, float]:
    """Absolute (lo, hi) of one item; raises ValueError with the reason."""
    nominal = float(scene.value(field))
    if ":" in spec:
        lo_text, _, hi_text = spec.partition(":")
        lo, hi = _number(lo_text, part, field), _number(hi_text, part, field)
        if nominal == 0:
            if not 0 <= lo < hi:
                raise ValueError(f"{field} is 0 at nominal, so LO:HI is an absolute range [SI units]: "
                                 f"need 0 <= LO < HI, got {lo:g}:{hi:g}")
            return lo, hi
        if not 0 < lo < hi:
            raise ValueError(f"{field}: the factor range LO:HI needs 0 < LO < HI, got {lo:g}:{hi:g}")
        return nominal * lo, nominal * hi
    rel = _number(spec, part, field)
    if nominal == 0 and not rel > 0:
        raise ValueError(f"{field} is 0 at nominal, so {rel:g} is an absolute upper end [SI units]: need > 0")
    if nominal != 0 and not 0 < rel < 1:
        raise ValueError(f"{field}: the relative band REL needs 0 < REL < 1, got {rel:g}")
    return relative_band(nominal, rel)


def parse_robust(text: str, scene: Scene) -> dict[str, tuple[float, float]]:
    """``--robust`` text -> {dotted field: (lo, hi)} absolute ranges in SI units, in the order given.

    Raises InputError ``--robust = <text>: <reason naming the field>`` (module docstring for the rules).
    """
    out: dict[str, tuple[float, float]] = {}
    try:
        if not text.strip():
            raise ValueError("empty: expected FIELD=REL or FIELD=LO:HI items separated by commas")
        for part in text.split(","):
            name, sep, spec = part.partition("=")
            name = name.strip()
            if not sep or not name or not spec.strip():
                raise ValueError(f"{part.strip()!r} is not FIELD=REL or FIELD=LO:HI")
            field = ALIASES.get(name, name)
            if field not in PHYSICAL_FIELDS:
                raise ValueError(f"{name} is not a scene field a robust slew can vary (fields: "
                                 f"{', '.join(PHYSICAL_FIELDS)}; aliases: {', '.join(ALIASES)})")
            if field in out:
                raise ValueError(f"{field} is given twice")
            reason = _no_effect(scene, field)
            if reason:
                raise ValueError(reason)
            out[field] = lo, hi = _band(scene, field, spec, part)
            for value in (lo, hi):
                scene.replace(field, value)
    except (ValueError, SceneError) as exc:   # SceneError is a ValueError; its text names the field and range
        shown = text if text.strip() and text.isprintable() else repr(text)
        raise InputError(f"--robust = {shown}: {exc}") from None
    return out
