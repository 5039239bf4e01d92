"""Rigid-body inverse dynamics (spec §9): the drive that makes the *rigid* arm follow an angle profile exactly.

For a profile theta_des(t) (``ocp.profiles.Profile`` or anything with the same ``T``, ``theta_T``, ``kind``,
``evaluate``, ``breakpoints`` and ``with_time``, e.g. ``ocp.shaping.ShapedProfile``)::

    J      = scene.inertia_total                             [kg m^2]  hub, rotor, arm at eta, payload
    T(t)   = J theta_ddot + B theta_dot                      [N m]
    i(t)   = T / k_t,   di/dt = (J theta_dddot + B theta_ddot) / k_t      k_t = motor.torque_constant
    V(t)   = R_a i + L_a di/dt + k_e theta_dot               [V]       k_e = motor.emf_constant

and everything is 0 after T (theta = theta_T). The ``L_a di/dt`` term is kept only when the scene's model has
``inductance = true``: the design is made for the model that will be simulated (with ``inductance = false`` the
current is algebraic, ``i = (V - k_e theta_dot)/R_a``, and the L_a term would be wrong for that model).

A torque-driven scene gets the torque, a voltage-driven one the voltage, an angle-driven one the columns
(theta, theta_dot, theta_ddot). Current and voltage are reported for voltage drives only (a torque or angle
drive has no motor circuit in the model).

Jumps. The cycloidal and 3-4-5 jerks jump at 0 and T, so with L_a > 0 the voltage jumps there (the current does
not). The sampled signal (``design_signal``) starts at t = 0 with the right-limit value (the jump at 0 happens
at t = 0, from the rest value 0 before the signal starts), ends with two samples at t = T (the left limit, then
the value 0 after the end), and carries the same left/right pair at every interior breakpoint of the profile,
so a linear hold keeps every jump sharp and the integrator restarts there. Profiles whose acceleration jumps
(trapezoidal, or a shaped trapezoid) would need voltage impulses when L_a > 0: they are refused for a voltage
drive with inductance (design them with ``model.inductance = false``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from model import motor
from model.errors import InfeasibleSlew, InputError
from model.scene import Scene
from model.simulate import DRIVE_COLUMNS, DriveSignal
from ocp.profiles import make_profile

_PEAK_GRID = 2001          # samples per smooth segment for the dense peak search (then refined)
_SCAN_POINTS = 48          # geometric scan of T when bracketing the shortest feasible time
_SIDE = 1e-12              # one-sided limits at a breakpoint b are evaluated at b -+ _SIDE * T: far above the
                           # round-off of b (a shaped profile evaluates its copies at b - t_k), far below dt


@dataclass(frozen=True, eq=False)
class RigidDesign:
    """The rigid inverse-dynamics design of one profile on one scene.

    ``signal`` is the scene's drive (see the module docstring for the sampling). ``t`` [s] (n,) are its sample
    times and ``theta`` [rad], ``theta_dot`` [rad/s], ``theta_ddot`` [rad/s^2], ``torque`` [N m], ``current``
    [A], ``voltage`` [V] (n,) the design at those samples (one-sided values at jumps; current and voltage are
    None unless the drive is a voltage). Peaks are max |.| over the closed slew with both sides of every jump,
    found on a dense grid and refined by a bounded scalar search (exact to ~1e-12 relative): ``peak_torque``
    [N m], ``peak_current`` [A], ``peak_voltage`` [V] (None unless voltage drive).
    """

    profile: object
    drive: str
    inertia_total: float
    signal: DriveSignal
    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    torque: np.ndarray
    current: np.ndarray | None
    voltage: np.ndarray | None
    peak_torque: float
    peak_current: float | None
    peak_voltage: float | None

    def to_dict(self) -> dict:
        """Scalars of the design (for summary.json)."""
        return {"profile": self.profile.kind, "theta_T": self.profile.theta_T, "time": self.profile.T,
                "drive": self.drive, "inertia_total": self.inertia_total, "peak_torque": self.peak_torque,
                "peak_current": self.peak_current, "peak_voltage": self.peak_voltage}


def rigid_signals(scene: Scene, profile, t) -> dict[str, np.ndarray]:
    """The rigid design at times ``t`` [s] (any shape, evaluated with the profile's end conventions).

    Returns theta, theta_dot, theta_ddot, theta_dddot, torque [N m], and for a voltage drive current [A],
    current_rate [A/s] and voltage [V]; every array has the shape of ``t``.
    """
    th, thd, thdd, thddd = profile.evaluate(t)
    J, m = scene.inertia_total, scene.motor
    out = {"theta": th, "theta_dot": thd, "theta_ddot": thdd, "theta_dddot": thddd,
           "torque": motor.rigid_torque(J, m.B, thd, thdd)}
    if scene.drive.kind == "voltage":
        k_t = m.torque_constant
        out["current"] = out["torque"] / k_t
        out["current_rate"] = motor.rigid_torque(J, m.B, thdd, thddd) / k_t
        L_a = m.L_a if scene.model.inductance else 0.0
        out["voltage"] = motor.voltage(out["current"], out["current_rate"], thd, m.R_a, L_a, m.emf_constant)
    return out


def _interior_breakpoints(profile) -> np.ndarray:
    b = np.asarray(profile.breakpoints, dtype=float)
    return np.unique(b[(b > 0.0) & (b < profile.T)])


def _sample_times(profile, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times [s] (a repeated time is a jump) and the times at which to evaluate each sample.

    A uniform grid of step <= dt over [0, T] plus a (left, right) pair at every interior breakpoint and the pair
    (T, after T) at the end; an interior pair is evaluated at b -+ _SIDE * T, the end pair at T and T (1 + _SIDE).
    """
    T = profile.T
    side = _SIDE * T
    grid = np.linspace(0.0, T, max(1, math.ceil(T / dt - 1e-9)) + 1)
    inner = _interior_breakpoints(profile)
    if inner.size:
        far = np.min(np.abs(grid[:, None] - inner[None, :]), axis=1) > 1e-9 * T
        grid = grid[far]
    t = np.concatenate([grid, inner, inner, [T]])
    ev = np.concatenate([grid, inner - side, inner + side, [T + side]])
    order = np.lexsort((ev, t))   # by time, the left limit first within a pair
    return t[order], ev[order]


def design_signal(scene: Scene, profile, dt: float = 1e-3) -> DriveSignal:
    """The scene's drive signal for ``profile``, sampled at step ``dt`` [s] or finer (linear hold).

    Columns by drive kind: ``voltage`` [V] | ``torque`` [N m] | ``theta, theta_dot, theta_ddot``. See the module
    docstring for the samples at 0, at T and at breakpoints. Raises InputError for a non-positive dt or for a
    profile whose acceleration jumps under a voltage drive with inductance.
    """
    return rigid_design(scene, profile, dt).signal


def check_designable(scene: Scene, profile) -> None:
    """InputError when rigid inverse dynamics cannot design ``profile`` on ``scene``: a voltage drive with
    inductance needs a profile whose acceleration does not jump (else V holds impulses, L_a di/dt)."""
    if scene.drive.kind != "voltage" or not scene.model.inductance or scene.motor.L_a == 0.0:
        return
    b = np.unique(np.r_[0.0, _interior_breakpoints(profile), profile.T])
    left = profile.evaluate(b - _SIDE * profile.T)[2]
    right = profile.evaluate(b + _SIDE * profile.T)[2]
    scale = np.max(np.abs(profile.evaluate(np.linspace(0.0, profile.T, 257))[2]))
    if np.any(np.abs(right - left) > 1e-6 * scale):
        raise InputError(f"profile {profile.kind}: its acceleration jumps, so with L_a > 0 the ideal voltage "
                         "contains impulses; use a smooth profile (cycloidal, poly345, poly4567) or design "
                         "for the model without inductance (model.inductance = false)")


def rigid_design(scene: Scene, profile, dt: float = 1e-3) -> RigidDesign:
    """Rigid inverse dynamics of ``profile`` on ``scene``, sampled at ``dt`` [s] or finer; see RigidDesign."""
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"dt = {dt!r}: must be a positive time step [s]")
    check_designable(scene, profile)
    t, ev = _sample_times(profile, dt)
    sig = rigid_signals(scene, profile, ev)
    names = DRIVE_COLUMNS[scene.drive.kind]
    signal = DriveSignal(t, np.column_stack([sig[n] for n in names]), hold="linear", names=names)
    peaks = peak_values(scene, profile)
    return RigidDesign(profile, scene.drive.kind, scene.inertia_total, signal, t, sig["theta"],
                       sig["theta_dot"], sig["theta_ddot"], sig["torque"], sig.get("current"),
                       sig.get("voltage"), peaks["torque"], peaks.get("current"), peaks.get("voltage"))


def peak_values(scene: Scene, profile) -> dict[str, float]:
    """Max |torque| [N m] (and |current| [A], |voltage| [V] for a voltage drive) over the slew, jumps included.

    Each smooth segment between breakpoints is searched on a dense grid with one-sided end values; the best
    interior grid point of each segment is refined by a bounded scalar search.
    """
    names = ("torque", "current", "voltage") if scene.drive.kind == "voltage" else ("torque",)
    edges = np.unique(np.r_[0.0, _interior_breakpoints(profile), profile.T])
    best = dict.fromkeys(names, 0.0)
    for a, b in zip(edges[:-1], edges[1:]):
        ts = np.linspace(a, b, _PEAK_GRID)
        side = _SIDE * profile.T
        ts[0], ts[-1] = a + side if a > 0 else a, b - side if b < profile.T else b
        values = rigid_signals(scene, profile, ts)
        for n in names:
            mag = np.abs(values[n])
            k = int(np.argmax(mag))
            peak = float(mag[k])
            if 0 < k < ts.size - 1:
                res = scipy.optimize.minimize_scalar(
                    lambda s, n=n: -abs(float(rigid_signals(scene, profile, s)[n])),
                    bounds=(ts[k - 1], ts[k + 1]), method="bounded", options={"xatol": 1e-13 * profile.T})
                peak = max(peak, -float(res.fun))
            best[n] = max(best[n], peak)
    return best


@dataclass(frozen=True)
class LimitCheck:
    """Outcome of a limit check: ``feasible``; ``ratio`` = max(peak/limit) over the given limits (-, 0 if none);
    ``violations``: one phrase per violated limit, e.g. "11.6 A > imax 10 A"."""

    feasible: bool
    ratio: float
    violations: tuple[str, ...]


def _distinct(value: float, limit: float) -> str:
    """value with 3 significant digits, or more until it reads differently from the limit."""
    for digits in range(3, 10):
        text = f"{value:.{digits}g}"
        if text != f"{limit:g}":
            return text
    return text


def _limit_ratios(peaks: dict, vmax: float | None, imax: float | None) -> list[tuple[float, str]]:
    out = []
    if vmax is not None and peaks.get("voltage") is None:     # a torque drive: vmax bounds the hub torque
        out.append((peaks["torque"] / vmax, f"{_distinct(peaks['torque'], vmax)} N m > vmax {vmax:g} N m"))
    elif vmax is not None:
        out.append((peaks["voltage"] / vmax, f"{_distinct(peaks['voltage'], vmax)} V > vmax {vmax:g} V"))
    if imax is not None:
        out.append((peaks["current"] / imax, f"{_distinct(peaks['current'], imax)} A > imax {imax:g} A"))
    return out


def _validate_limits(scene: Scene, vmax, imax) -> None:
    for name, value in (("vmax", vmax), ("imax", imax)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} = {value!r}: must be a positive limit")
    kind = scene.drive.kind
    if imax is not None and kind != "voltage":
        raise InputError(f"imax = {imax!r}: has no meaning for a {kind} drive (scene {scene.name}; only a voltage "
                         "drive has a motor circuit in its model)")
    if vmax is not None and kind == "angle":
        raise InputError(f"vmax = {vmax!r}: has no meaning for an angle drive (scene {scene.name}: the hub angle is "
                         "prescribed)")


def check_limits(scene: Scene, design: RigidDesign, vmax: float | None = None,
                 imax: float | None = None) -> LimitCheck:
    """Whether ``design`` keeps |V| <= vmax [V] and |i| <= imax [A] (None: no limit); on a torque drive vmax
    bounds the hub torque [N m] and imax is an error (no motor circuit), on an angle drive both are."""
    _validate_limits(scene, vmax, imax)
    peaks = {"torque": design.peak_torque, "voltage": design.peak_voltage, "current": design.peak_current}
    ratios = _limit_ratios(peaks, vmax, imax)
    return LimitCheck(all(r <= 1.0 for r, _ in ratios), max((r for r, _ in ratios), default=0.0),
                      tuple(text for r, text in ratios if r > 1.0))


def _as_profile(profile, theta_T):
    if isinstance(profile, str):
        if theta_T is None:
            raise InputError("shortest_feasible_time: a profile kind needs theta_T [rad]")
        return make_profile(profile, theta_T, 1.0)
    return profile


def shortest_feasible_time(scene: Scene, profile, theta_T: float | None = None, vmax: float | None = None,
                           imax: float | None = None) -> float:
    """The shortest slew time T [s] for which this profile's rigid design keeps |V| <= vmax and |i| <= imax.

    ``profile`` is a profile kind (then ``theta_T`` [rad] is required) or a Profile-like template whose kind,
    angle and options are kept (its own T is only a starting point). g(T) = max(peak/limit) - 1 is bracketed
    on a geometric scan from a surely infeasible T (peaks grow without bound as T shrinks) to a feasible one,
    and the first sign change is solved by brentq, so the binding limit is active at the result (to ~1e-12).
    The peak current decreases with T, but the peak voltage mixes the 1/T back-emf term with the 1/T^2 and
    1/T^3 ones; the scan takes the *shortest* crossing (islands of feasibility narrower than a scan step,
    ratio ``(T_hi/T_lo)**(1/48)``, are not resolved).
    """
    _validate_limits(scene, vmax, imax)
    if vmax is None and imax is None:
        raise InputError("shortest_feasible_time needs vmax or imax")
    template = _as_profile(profile, theta_T)
    floor = template.T - getattr(template, "base", template).T   # a shaped profile cannot be shorter

    def g(T: float) -> float:
        peaks = peak_values(scene, template.with_time(T))
        return max(r for r, _ in _limit_ratios(peaks, vmax, imax)) - 1.0

    span = max(template.T - floor, 1e-6)
    hi = floor + span
    while g(hi) > 0:
        hi = floor + (hi - floor) * 2.0
        if hi - floor > 1e9 * span:
            raise InputError("no feasible slew time found below 1e9 times the template's")
    lo = floor + (hi - floor) / 2.0
    while g(lo) <= 0:
        lo = floor + (lo - floor) / 2.0
        if lo - floor < 1e-12 * span:
            return float(lo)
    grid = floor + np.geomspace(lo - floor, hi - floor, _SCAN_POINTS + 1)
    values = [g(T) for T in grid]
    k = next(k for k, v in enumerate(values) if v <= 0)
    if values[k] == 0.0:
        return float(grid[k])
    return float(scipy.optimize.brentq(g, grid[k - 1], grid[k], xtol=1e-13 * grid[k]))


def round_up(x: float, digits: int = 4) -> float:
    """x rounded *up* to ``digits`` significant digits (so the printed time is feasible)."""
    scale = 10.0 ** (digits - 1 - math.floor(math.log10(abs(x))))
    return math.ceil(x * scale - 1e-9) / scale


def resolve_limits(scene: Scene, vmax: float | None, imax: float | None) -> tuple[float | None, float | None]:
    """(vmax, imax) of a request: the given limits, else the scene's own; InputError naming the limit when one is
    not a positive number, or when imax is given for a drive without a motor circuit (vmax bounds its torque)."""
    vmax = scene.limits.vmax if vmax is None else vmax
    imax = scene.limits.imax if imax is None else imax
    for name, value in (("vmax", vmax), ("imax", imax)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{name} = {value!r}: must be a positive limit")
    if scene.drive.kind != "voltage" and imax is not None:
        raise InputError(f"imax = {imax!r}: has no meaning for a {scene.drive.kind} drive (no motor circuit; "
                         "vmax bounds the torque [N m])")
    return vmax, imax


def enforce_limits(scene: Scene, design: RigidDesign, vmax: float | None = None,
                   imax: float | None = None) -> LimitCheck:
    """``check_limits``, raising InfeasibleSlew (with ``shortest_time`` [s]) when a limit is exceeded.

    The message names the violated limits and the shortest feasible time for this profile, rounded up to 4
    significant digits, e.g. "cycloidal slew of 45 deg in 2 s needs 11.6 A > imax 10 A; the shortest feasible
    time for this profile is 2.174 s".
    """
    check = check_limits(scene, design, vmax, imax)
    if check.feasible:
        return check
    p = design.profile
    T_min = shortest_feasible_time(scene, p, vmax=vmax, imax=imax)
    raise InfeasibleSlew(f"{p.kind} slew of {math.degrees(p.theta_T):.4g} deg in {p.T:g} s "
                         f"needs {' and '.join(check.violations)}; the shortest feasible time for this profile is "
                         f"{round_up(T_min):g} s", T_min)
