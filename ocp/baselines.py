"""The baseline designs a practitioner would try first: the rigid cycloid and the cycloid through the input
shapers of BASELINES (``ocp.shaping``), tuned to the mode the arm rings with, same total time; their drive signals
by rigid-body inverse dynamics (``ocp.inverse``). Used by ``flexarm slew``'s comparison and by studies."""

from __future__ import annotations

from dataclasses import dataclass

from model.analysis import drive_modes
from model.dynamics import build_model
from model.errors import InputError
from model.scene import Scene
from model.simulate import DriveSignal
from ocp.inverse import peak_values, resolve_limits, rigid_design
from ocp.profiles import Profile, make_profile
from ocp.shaping import make_shaper, shaped_profile

BASELINES = ("rigid", "zv", "zvd", "ei", "mzv", "ei2")
"""The baseline designs: the rigid cycloid and the cycloid through the named input shapers (``ocp.shaping``)."""


@dataclass(eq=False)
class Baseline:
    """A rigid (possibly shaped) design: name, profile, drive signal, the rigid model's peaks [V, A, N m] (what
    the design asks for; the limit verdict is on its re-simulation, ``ocp.verify.Verification.limit_verdict``)
    and, for a shaped design, its tuning {"shaper_frequency_hz": f [Hz], "shaper_damping": zeta [-]}."""

    name: str
    profile: object
    signal: DriveSignal
    peak_voltage: float | None
    peak_current: float | None
    peak_torque: float
    tuning: dict


def shaper_tuning(scene: Scene) -> tuple[float, float]:
    """(f [Hz], zeta [-]): the undamped natural frequency and damping ratio of the mode the arm rings with after
    a slew: the first oscillatory mode of the drive-connected linearisation at rest (``model.analysis
    .drive_modes``: a voltage drive's motor short-circuited through R_a damps and lowers the free-hub mode), the
    tuning a practitioner measures on the arm."""
    modes = drive_modes(build_model(scene))
    zeta = float(modes.damping_ratio[0])
    # an undamped mode's eigenvalues give zeta ~ +-1e-16 (jsv-*: -1.4e-16), which make_shaper refused, and the
    # shaped baselines silently went missing
    return float(modes.natural_frequency_hz[0]), 0.0 if abs(zeta) < 1e-12 else zeta


def baseline_profile(scene: Scene, name: str, theta_T: float, T: float,
                     ei_vtol: float = 0.05) -> tuple[Profile, dict]:
    """(profile, tuning) of the baseline ``name`` of BASELINES: the cycloid of theta_T [rad] in T [s], through the
    named shaper tuned by ``shaper_tuning`` (tuning {"shaper_frequency_hz", "shaper_damping"}; {} for "rigid").
    ``ei_vtol`` [-] is the EI shapers' residual tolerance. InputError when the shaper cannot be made: a rigid
    scene, a shaper longer than T, a damping beyond its formulas."""
    if name not in BASELINES:
        raise InputError(f"baseline {name!r}: must be one of {BASELINES}")
    base = make_profile("cycloidal", theta_T, T)
    if name == "rigid":
        return base, {}
    if scene.model.rigid:
        raise InputError(f"{name}: a rigid scene has no vibration mode to shape for")
    f, zeta = shaper_tuning(scene)
    options = {"V_tol": ei_vtol} if name.startswith("ei") else {}
    return (shaped_profile(base, make_shaper(name, f, zeta, **options)),
            {"shaper_frequency_hz": f, "shaper_damping": zeta})


def baselines(scene: Scene, theta_T: float, T: float, vmax=None, imax=None, ei_vtol: float = 0.05,
              dt: float = 1e-3) -> dict[str, Baseline]:
    """Rigid cycloidal and the shaped cycloids of BASELINES (tuned by ``shaper_tuning``), all with total time T
    [s]; a shaper longer than T, or one whose formulas do not reach the mode's damping (EI, EI2 up to zeta = 0.3),
    gives no baseline. Designs are kept whatever their peaks (the verdict judges)."""
    resolve_limits(scene, vmax, imax)
    result = {}
    for name in BASELINES if not scene.model.rigid else BASELINES[:1]:
        try:
            prof, tuning = baseline_profile(scene, name, theta_T, T, ei_vtol)
        except InputError:
            continue   # longer than the slew, or outside the shaper's damping range: no such baseline
        peaks = peak_values(scene, prof)
        result[name] = Baseline(name, prof, rigid_design(scene, prof, dt).signal, peaks.get("voltage"),
                                peaks.get("current"), peaks["torque"], tuning)
    return result
