"""Scenes: the physical system, its drive and the model fidelity, as a frozen dataclass tree and a TOML file.

A scene file has these tables (SI units, angles in degrees only where the key says ``_deg``)::

    [arm]     length [m], rho [kg/m], EI [N m^2]                      (all required)
    [hub]     radius [m], mass [kg], extra_inertia [kg m^2]           (uniform disk + extra rotor inertia; default 0)
    [root]    K_e ("inf" or a number > 0: K_e = K_t l / EI), attachment_deg [deg]     (defaults "inf", 0)
    [payload] mass [kg], inertia [kg m^2]                              (tip point mass and rotary inertia; default 0)
    [motor]   R_a [ohm], L_a [H], K_m [N m/A], K_b [V s/rad], B [N m s/rad], gear_ratio (1), efficiency (1)
              (required for a voltage drive; for angle/torque drives only B is used, default 0)
    [drive]   kind = "angle" | "torque" | "voltage"
    [model]   modes (1..8), shortening = "none" | "quartic" | "exact", coupling (true), inductance (true),
              rigid (false: true keeps only the hub angle), linearized (false: true with shortening = "none"
              is the constant-mass LIN0 model), damping (0: modal damping ratio of every mode),
              fidelity = "fixed" (default) | "auto", tolerance (only with "auto"; default 0.01)
    [limits]  vmax [V], imax [A]                                        (optional drive limits)

``fidelity = "auto"`` leaves modes, the level (shortening, linearized) and inductance to
``model.fidelity.resolve_fidelity``, which picks the cheapest ones whose estimated relative tip-deflection error
for a given input is within ``tolerance`` (1e-4 .. 0.5); an auto scene must be resolved for its input before it
is simulated (``simulate`` refuses it), it cannot set rigid or linearized itself, and its written modes,
shortening and inductance are placeholders.

Every key not listed is an error. ``load_scene`` accepts a preset name (see ``preset_names``) or a path.

Physical ranges (SI units; a value outside its range is a SceneError naming the field). Every number is finite
(``root.K_e`` may be "inf") with ``|x| <= 1e15``; a number that must be > 0 must also be ``>= 1e-12`` (smaller
ones under- or overflow the model's products: the arm mass matrix, ``1/L_a``, the design current ``T/k_t``), and
``motor.L_a`` is 0 or ``>= 1e-12`` H. Tighter ranges, each where the model stops giving meaningful results:

    arm.length       1e-3 .. 1e3 m         (a 1e12 m arm fails to integrate; a 1e-300 m one divides by zero)
    hub.radius       0 .. 1e3 m            (1e15 m fails to integrate)
    root.K_e         1e-6 .. 1e15 or "inf" (below 1e-6 the root is a hinge, K_t < 1e-6 EI/l; the near-rigid first
                                            mode of such a root, P_1 = (3 K_e)^(1/4), is even lost below K_e ~ 1e-24
                                            by the mode search, which starts at P = 1e-6)
    payload.mass     0 .. 1e3 arm masses   (heavier tips make the shortening models too stiff to integrate:
    payload.inertia  0 .. 1e3 m_A l^2       7400 arm masses crawl at ~1e-7 s steps from the first milliseconds)
    motor.K_m, K_b   1e-12 .. 1e3          (K_b = 1e12 V s/rad crawls and fails: the back-emf swamps the circuit;
                                            K_m shares the range, the two are one constant in SI for a DC motor)
    root.attachment_deg -180 .. 180,  motor.efficiency (0, 1],  model.damping [0, 1),  model.modes 1..8
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from . import motor
from .errors import SceneError

DRIVE_KINDS = ("angle", "torque", "voltage")
SHORTENING_KINDS = ("none", "quartic", "exact")
FIDELITY_KINDS = ("fixed", "auto")
DEFAULT_TOLERANCE = 0.01          # relative tip-deflection error of fidelity = "auto" without a tolerance
TOLERANCE_RANGE = (1e-4, 0.5)     # below 1e-4 the 8-mode reference itself is not converged (BENCHMARKS.md)
MAX_MODES = 8


@dataclass(frozen=True)
class Arm:
    """Uniform Euler–Bernoulli arm: length [m], mass per length rho [kg/m], flexural rigidity EI [N m^2]."""

    length: float
    rho: float
    EI: float

    @property
    def mass(self) -> float:
        """Arm mass m_A = rho * length [kg]."""
        return self.rho * self.length


@dataclass(frozen=True)
class Hub:
    """Rigid hub: a uniform disk of radius [m] and mass [kg], plus extra rotor inertia [kg m^2] about the axis."""

    radius: float = 0.0
    mass: float = 0.0
    extra_inertia: float = 0.0

    @property
    def inertia(self) -> float:
        """I_H = m_H R_H^2 / 2 + extra inertia [kg m^2]."""
        return 0.5 * self.mass * self.radius**2 + self.extra_inertia


@dataclass(frozen=True)
class Root:
    """Root torsional spring K_e = K_t l / EI (math.inf: clamped) and attachment angle [deg]."""

    K_e: float = math.inf
    attachment_deg: float = 0.0

    @property
    def clamped(self) -> bool:
        return math.isinf(self.K_e)

    @property
    def eta(self) -> float:
        """Attachment angle [rad]."""
        return math.radians(self.attachment_deg)


@dataclass(frozen=True)
class Payload:
    """Tip payload: point mass [kg] and rotary inertia about its own centre [kg m^2]."""

    mass: float = 0.0
    inertia: float = 0.0


@dataclass(frozen=True)
class Motor:
    """Armature-controlled DC motor (spec §8) with an optional gear.

    Hub torque = gear_ratio * efficiency * K_m * i [N m]; back-emf = gear_ratio * K_b * theta_dot [V];
    B is the viscous friction at the hub [N m s/rad].
    """

    R_a: float = 1.0
    L_a: float = 0.0
    K_m: float = 1.0
    K_b: float = 1.0
    B: float = 0.0
    gear_ratio: float = 1.0
    efficiency: float = 1.0

    @property
    def torque_constant(self) -> float:
        """Hub torque per ampere, n * efficiency * K_m [N m/A]."""
        return motor.torque_constant(self.K_m, self.gear_ratio, self.efficiency)

    @property
    def emf_constant(self) -> float:
        """Back-emf per hub rad/s, n * K_b [V s/rad]."""
        return motor.emf_constant(self.K_b, self.gear_ratio)


@dataclass(frozen=True)
class Drive:
    """What is prescribed: the hub angle ("angle"), the hub torque ("torque") or the motor voltage ("voltage")."""

    kind: str = "voltage"


@dataclass(frozen=True)
class Fidelity:
    """Model fidelity (spec §4): number of assumed modes, shortening level, coupling, motor inductance.

    ``fidelity = "auto"`` marks modes, shortening (with linearized) and inductance as to be chosen for the input
    within ``tolerance`` (relative tip-deflection error; None: DEFAULT_TOLERANCE) by ``model.fidelity``.
    """

    modes: int = 3
    shortening: str = "quartic"
    coupling: bool = True
    inductance: bool = True
    rigid: bool = False
    linearized: bool = False
    damping: float = 0.0
    fidelity: str = "fixed"
    tolerance: float | None = None

    @property
    def auto(self) -> bool:
        """True when modes, the level and inductance are still to be chosen (fidelity = "auto")."""
        return self.fidelity == "auto"

    @property
    def level(self) -> str:
        """The spec's name of the arm model: RIGID, LIN0, LIN, NL4 or NLX."""
        if self.rigid:
            return "RIGID"
        if self.shortening == "none":
            return "LIN0" if self.linearized else "LIN"
        return "NL4" if self.shortening == "quartic" else "NLX"


@dataclass(frozen=True)
class Limits:
    """Optional drive limits: |V| <= vmax [V], |i| <= imax [A] (None: unlimited)."""

    vmax: float | None = None
    imax: float | None = None


@dataclass(frozen=True)
class Scene:
    """One physical system with its drive and model fidelity. Immutable and hashable (a cache key)."""

    arm: Arm
    hub: Hub = field(default_factory=Hub)
    root: Root = field(default_factory=Root)
    payload: Payload = field(default_factory=Payload)
    motor: Motor = field(default_factory=Motor)
    drive: Drive = field(default_factory=Drive)
    model: Fidelity = field(default_factory=Fidelity)
    limits: Limits = field(default_factory=Limits)
    name: str = "scene"

    def __post_init__(self):
        validate(self)

    @property
    def inertia_total(self) -> float:
        """Rigid inertia about the hub axis, J_tot of spec §9 [kg m^2] (hub, rotor, straight arm at eta, payload)."""
        a, h, m = self.arm, self.hub, self.payload
        l, R, c = a.length, h.radius, math.cos(self.root.eta)
        return (h.inertia + a.rho * (l**3 / 3 + R * l**2 * c + R**2 * l)
                + m.mass * (l**2 + 2 * R * l * c + R**2) + m.inertia)

    def value(self, dotted: str) -> Any:
        """One field's value by its dotted name ("arm.EI", "root.K_e", ...); SceneError for a name that is not a
        field."""
        table, _, key = dotted.partition(".")
        if table not in TABLES or key not in {f.name for f in fields(TABLES[table])}:
            raise SceneError(dotted, None, "unknown scene field")
        return getattr(getattr(self, table), key)

    def replace(self, dotted: str, value: Any) -> "Scene":
        """A copy with one field changed by its dotted name ("arm.EI", "root.K_e", ...), validated."""
        table, _, key = dotted.partition(".")
        if table not in TABLES or key not in {f.name for f in fields(TABLES[table])}:
            raise SceneError(dotted, value, "unknown scene field")
        parsed = _parse_value(f"{table}.{key}", TABLES[table], key, value)
        return replace(self, **{table: replace(getattr(self, table), **{key: parsed})})

    def with_model(self, **changes) -> "Scene":
        """A copy with fidelity settings changed, e.g. ``scene.with_model(modes=6, shortening="exact")``."""
        return replace(self, model=replace(self.model, **changes))


TABLES: dict[str, type] = {"arm": Arm, "hub": Hub, "root": Root, "payload": Payload, "motor": Motor,
                           "drive": Drive, "model": Fidelity, "limits": Limits}
REQUIRED_TABLES = ("arm", "drive")
REQUIRED_KEYS = {"arm": ("length", "rho", "EI"), "drive": ("kind",),
                 "motor_voltage": ("R_a", "L_a", "K_m", "K_b")}


MAX_MAGNITUDE = 1e15      # |x| of any number (except K_e = inf)
MIN_POSITIVE = 1e-12      # smallest value of a number that must be > 0 (and of a nonzero L_a)
RANGES = {                # (lo, hi) of fields with a tighter physical range; see the module docstring
    "arm.length": (1e-3, 1e3), "hub.radius": (0.0, 1e3), "root.K_e": (1e-6, math.inf),
    "motor.K_m": (MIN_POSITIVE, 1e3), "motor.K_b": (MIN_POSITIVE, 1e3)}
MAX_PAYLOAD_RATIO = 1e3   # payload.mass / m_A and payload.inertia / (m_A l^2)


def _check_number(name: str, value: Any, *, positive=False, nonnegative=False, allow_inf=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(name, value, "must be a number")
    try:
        value = float(value)
    except OverflowError:     # an integer with hundreds of digits
        text = str(value)
        raise SceneError(name, f"{text[:8]}...({len(text)} digits)",
                         f"is out of any physical range (|value| > {MAX_MAGNITUDE:g})") from None
    if math.isnan(value) or (math.isinf(value) and not (allow_inf and value > 0)):
        raise SceneError(name, value, "must be finite")
    if positive and not value > 0:
        raise SceneError(name, value, "must be > 0")
    if nonnegative and value < 0:
        raise SceneError(name, value, "must be >= 0")
    if abs(value) > MAX_MAGNITUDE and not math.isinf(value):
        raise SceneError(name, value, f"is out of any physical range (|value| > {MAX_MAGNITUDE:g})")
    if positive and value < MIN_POSITIVE:
        raise SceneError(name, value, f"is below any physical range (must be >= {MIN_POSITIVE:g})")
    if name in RANGES:
        lo, hi = RANGES[name]
        if not lo <= value <= hi:
            raise SceneError(name, value, f"is outside the supported physical range [{lo:g}, {hi:g}]"
                             + (" (a softer root is a hinge: K_t < 1e-6 EI/l)" if name == "root.K_e" else ""))
    return value


def validate(scene: Scene) -> None:
    """Raise SceneError naming the first invalid field of a scene."""
    a, h, r, m, mo, fi, li = (scene.arm, scene.hub, scene.root, scene.payload, scene.motor, scene.model,
                              scene.limits)
    for name in ("length", "rho", "EI"):
        _check_number(f"arm.{name}", getattr(a, name), positive=True)
    for name in ("radius", "mass", "extra_inertia"):
        _check_number(f"hub.{name}", getattr(h, name), nonnegative=True)
    _check_number("root.K_e", r.K_e, positive=True, allow_inf=True)
    eta = _check_number("root.attachment_deg", r.attachment_deg)
    if abs(eta) > 180:
        raise SceneError("root.attachment_deg", eta, "must lie in [-180, 180]")
    for name in ("mass", "inertia"):
        _check_number(f"payload.{name}", getattr(m, name), nonnegative=True)
    for name, ratio, unit in (("mass", m.mass / a.mass, "arm masses"),
                              ("inertia", m.inertia / (a.mass * a.length**2), "m_A l^2")):
        if ratio > MAX_PAYLOAD_RATIO:
            raise SceneError(f"payload.{name}", getattr(m, name), f"is {ratio:.3g} {unit}: outside the supported "
                             f"physical range (at most {MAX_PAYLOAD_RATIO:g} {unit})")
    _check_number("motor.R_a", mo.R_a, positive=True)
    for name in ("L_a", "B"):
        _check_number(f"motor.{name}", getattr(mo, name), nonnegative=True)
    if 0 < mo.L_a < MIN_POSITIVE:
        raise SceneError("motor.L_a", mo.L_a, f"is below any physical range (must be 0 or >= {MIN_POSITIVE:g})")
    for name in ("K_m", "K_b", "gear_ratio"):
        _check_number(f"motor.{name}", getattr(mo, name), positive=True)
    eff = _check_number("motor.efficiency", mo.efficiency, positive=True)
    if eff > 1:
        raise SceneError("motor.efficiency", eff, "must lie in (0, 1]")
    if scene.drive.kind not in DRIVE_KINDS:
        raise SceneError("drive.kind", scene.drive.kind, f"must be one of {', '.join(DRIVE_KINDS)}")
    if isinstance(fi.modes, bool) or not isinstance(fi.modes, int) or not 1 <= fi.modes <= MAX_MODES:
        raise SceneError("model.modes", fi.modes, f"must be an integer in 1..{MAX_MODES}")
    if fi.shortening not in SHORTENING_KINDS:
        raise SceneError("model.shortening", fi.shortening, f"must be one of {', '.join(SHORTENING_KINDS)}")
    for name in ("coupling", "inductance", "rigid", "linearized"):
        if not isinstance(getattr(fi, name), bool):
            raise SceneError(f"model.{name}", getattr(fi, name), "must be true or false")
    if fi.linearized and fi.shortening != "none":
        raise SceneError("model.linearized", True, 'the linearised LIN0 model needs shortening = "none"')
    damping = _check_number("model.damping", fi.damping, nonnegative=True)
    if damping >= 1:
        raise SceneError("model.damping", damping, "modal damping ratio must be < 1")
    if fi.rigid and scene.drive.kind == "angle":
        raise SceneError("model.rigid", True, "a rigid arm under a prescribed hub angle has no dynamics")
    _validate_auto(fi)
    if scene.drive.kind == "voltage" and fi.inductance and mo.L_a == 0 and not fi.auto:
        raise SceneError("motor.L_a", 0.0, "is 0: set model.inductance = false for an algebraic current")
    for name in ("vmax", "imax"):
        if getattr(li, name) is not None:
            _check_number(f"limits.{name}", getattr(li, name), positive=True)


def _validate_auto(fi: Fidelity) -> None:
    """The fidelity keys: "fixed" or "auto"; a tolerance only with "auto", within TOLERANCE_RANGE."""
    if fi.fidelity not in FIDELITY_KINDS:
        raise SceneError("model.fidelity", fi.fidelity, f"must be one of {', '.join(FIDELITY_KINDS)}")
    if fi.tolerance is not None:
        if not fi.auto:
            raise SceneError("model.tolerance", fi.tolerance, 'is only used with fidelity = "auto"')
        tol = _check_number("model.tolerance", fi.tolerance, positive=True)
        lo, hi = TOLERANCE_RANGE
        if not lo <= tol <= hi:
            raise SceneError("model.tolerance", tol, f"relative tip-deflection error must lie in [{lo:g}, {hi:g}]")
    if fi.auto and (fi.rigid or fi.linearized):
        raise SceneError("model.fidelity", "auto", "chooses a flexible model: it cannot be combined with "
                         + ("rigid" if fi.rigid else "linearized") + " = true")


def _parse_value(name: str, cls: type, key: str, value: Any) -> Any:
    """Convert a TOML value to the field's type (K_e accepts "inf"); type errors name the field."""
    if cls is Root and key == "K_e" and isinstance(value, str):
        if value.strip().lower() in ("inf", "infinity", "+inf"):
            return math.inf
        raise SceneError(name, value, 'must be a number > 0 or "inf"')
    default = {f.name: f for f in fields(cls)}[key].default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SceneError(name, value, "must be true or false")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise SceneError(name, value, "must be a string")
        return value
    if key == "modes":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(name, value, f"must be an integer in 1..{MAX_MODES}")
        return value
    if isinstance(value, str):
        raise SceneError(name, value, "must be a number")
    return value


def scene_from_dict(data: dict, name: str = "scene") -> Scene:
    """Build and validate a Scene from the nested dict of a scene file; errors name the field."""
    if not isinstance(data, dict):
        raise SceneError("<scene>", type(data).__name__, "must be a table of tables")
    for table in data:
        if table not in TABLES:
            raise SceneError(table, data[table], f"unknown table (known: {', '.join(TABLES)})")
    for table in REQUIRED_TABLES:
        if table not in data:
            raise SceneError(table, None, "missing table")
    parts = {}
    for table, cls in TABLES.items():
        raw = data.get(table, {})
        if not isinstance(raw, dict):
            raise SceneError(table, raw, "must be a table")
        known = {f.name for f in fields(cls)}
        for key in raw:
            if key not in known:
                raise SceneError(f"{table}.{key}", raw[key], f"unknown key (known: {', '.join(sorted(known))})")
        for key in REQUIRED_KEYS.get(table, ()):
            if key not in raw:
                raise SceneError(f"{table}.{key}", None, "missing key")
        parts[table] = cls(**{k: _parse_value(f"{table}.{k}", cls, k, v) for k, v in raw.items()})
    if parts["drive"].kind == "voltage":
        for key in REQUIRED_KEYS["motor_voltage"]:
            if key not in data.get("motor", {}):
                raise SceneError(f"motor.{key}", None, "missing key (required for a voltage drive)")
    try:
        return Scene(**parts, name=name)
    except TypeError as exc:  # a wrong type that slipped through (e.g. a list): name it plainly
        raise SceneError("<scene>", None, str(exc)) from None


def scene_to_dict(scene: Scene) -> dict:
    """The nested dict of a scene file (inverse of scene_from_dict; K_e = inf written as "inf", None omitted)."""
    out = {}
    for table in TABLES:
        values = dataclasses.asdict(getattr(scene, table))
        if table == "root" and math.isinf(values["K_e"]):
            values["K_e"] = "inf"
        if table == "model" and values["fidelity"] == "fixed":
            del values["fidelity"]                  # the default, left out (files and study fingerprints)
        out[table] = {k: v for k, v in values.items() if v is not None}
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(value)


def scene_to_toml(scene: Scene) -> str:
    """The scene as TOML text that ``load_scene`` reads back to an equal Scene."""
    lines = [f"# flexarm scene: {scene.name}"]
    for table, values in scene_to_dict(scene).items():
        if values:
            lines.append(f"\n[{table}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def preset_names() -> list[str]:
    """Names of the built-in presets (the TOML files in model/presets), sorted."""
    return sorted(p.name[:-5] for p in resources.files("model.presets").iterdir() if p.name.endswith(".toml"))


DEFAULT_SCENE = "em-cantilever"


def load_scene(name_or_path: str | Path = DEFAULT_SCENE) -> Scene:
    """Load a preset by name, or a scene file by path. Raises SceneError (file problems included)."""
    text_name = str(name_or_path)
    if text_name in preset_names():
        text = resources.files("model.presets").joinpath(f"{text_name}.toml").read_text()
        scene_name = text_name
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise SceneError("scene", text_name,
                             f"is neither a preset ({', '.join(preset_names())}) nor a readable file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise SceneError("scene", text_name, f"is not a UTF-8 text file ({exc.reason} at byte {exc.start})") \
                from None
        except OSError as exc:
            raise SceneError("scene", text_name, f"cannot be read ({exc.strerror})") from None
        scene_name = path.stem
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("scene", text_name, f"is not valid TOML ({exc})") from None
    return scene_from_dict(data, name=scene_name)
