"""Hard cases (issue 6): each completes with a meaningful, checked result or a clear, documented error.

Every case designs a rest-to-rest slew (rigid inverse dynamics of a cycloidal profile, ``ocp.inverse``), simulates
it on the flexible model (``model.simulate``) and checks, where it applies:

* the solver status (``Trajectory.success``, its message, the step count) and that no state or output is NaN;
* the power balance of the arm: E(t) - E(0) = integral of (T_m theta_dot - B theta_dot^2) dt (every drive; E is
  the model's ``energy`` output, T_m its ``torque``), and for a motor with k_t = k_e also the electrical one,
  integral of V i dt = integral of (R_a i^2 + B theta_dot^2) dt + 1/2 L_a i^2 + E;
* the final rest angle identity of spec §9 (voltage drives: theta_rest = theta_T exactly for the inverse-dynamics
  voltage, whatever the flexibility), or H = 0 after the slew for a torque drive with B = 0 (§9 property 3);
* the model's validity, as ``simulate`` reports it (``Trajectory.validity``, ``model.validity.VALIDITY_LIMITS``):
  "within <level> validity ..." or "outside <level> validity ...; <what to do>". NL4's quartic series of the
  shortening and curvature (and LIN's neglect of the shortening) is off by more than ~1 % once v_s^2 > 0.1
  (|v_s| > 0.32); NLX is exact in the slope but its curvature v_ss^2/(1 - v_s^2) diverges as the slope turns
  vertical, so the assumed-modes expansion of v(s) stops being meaningful well before v_s^2 = 1: v_s^2 > 0.9
  (slope > 72 deg, curvature amplified 10x) is outside its validity. The 1/(1 - v_s^2) barrier keeps the slope
  below 90 deg, so only this limit can flag it (``test_simulate_flags_nlx_slopes_near_90_degrees``).

``run_case(name)`` returns a :class:`HardCaseResult` (used by ``scripts/bench_hard_cases.py`` for the table in
BENCHMARKS.md). The integrator of each case (``CASES[name].method``) is the faster of CVODES-BDF and CVODES-Adams
measured by that script: BDF for L_a = 1e-7 (a stiff 8e-8 s electrical pole; Adams takes 5x the steps) and the
JSV 3 m arm (a tie), Adams elsewhere -- K_e = 1e8 included: the root spring lives inside the mode shapes, so it adds
no fast dynamics (its steps equal the clamped root's). ``eight_modes`` is marked slow (~25 s).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pytest

from model.dynamics import build_model
from model.scene import Scene, load_scene
from model.simulate import Trajectory, simulate
from model.validity import VALIDITY_LIMITS
from ocp.inverse import rigid_design, shortest_feasible_time
from ocp.profiles import make_profile
from ocp.verify import Verification, verify

THETA_45 = math.pi / 4


# ----------------------------------------------------------------------------- checks

@dataclass
class Check:
    """One quantitative check: ``value`` must not exceed ``limit`` (both in the check's unit)."""

    name: str
    value: float
    limit: float

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.value) and self.value <= self.limit)

    def __str__(self) -> str:
        return f"{self.name} {self.value:.2g} <= {self.limit:.2g}" + ("" if self.ok else " FAILED")


@dataclass
class HardCaseResult:
    """What one hard case produced: solver status, the checks, the validity statement and the run time."""

    name: str
    method: str
    success: bool
    message: str
    nsteps: int
    wall_time_s: float
    level: str
    checks: list[Check] = field(default_factory=list)
    validity: str = ""
    summary: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def failed_checks(self) -> list[str]:
        return [str(c) for c in self.checks if not c.ok]


def _finite(traj: Trajectory) -> bool:
    return bool(np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.y)))


def _integral(t, f) -> np.ndarray:
    """Cumulative trapezoid of f(t) from t[0], shape of t."""
    return np.r_[0.0, np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))]


def power_balance(traj: Trajectory, scene: Scene) -> float:
    """max |E(t) - E(0) - integral (T_m theta_dot - B theta_dot^2)| over the run, relative to max |E| [-]."""
    t, thd = traj.t, traj["theta_dot"]
    E = traj["energy"]
    work = _integral(t, traj["torque"] * thd - scene.motor.B * thd**2)
    return float(np.max(np.abs(E - E[0] - work)) / max(np.max(np.abs(E)), 1e-300))


def electrical_balance(traj: Trajectory, scene: Scene) -> float | None:
    """max |integral V i - (integral R i^2 + B theta_dot^2) - 1/2 L i^2 - E| relative to integral |V i| [-];
    None unless the motor converts without loss (k_t = k_e) and the current is a state (inductance)."""
    m = scene.motor
    if scene.drive.kind != "voltage" or not math.isclose(m.torque_constant, m.emf_constant, rel_tol=1e-12):
        return None
    t, i, V, thd = traj.t, traj["current"], traj["voltage"], traj["theta_dot"]
    L = m.L_a if scene.model.inductance else 0.0
    supplied = _integral(t, V * i)
    stored = traj["energy"] - traj["energy"][0] + 0.5 * L * (i**2 - i[0] ** 2)
    lost = _integral(t, m.R_a * i**2 + m.B * thd**2)
    return float(np.max(np.abs(supplied - lost - stored)) / max(float(_integral(t, np.abs(V * i))[-1]), 1e-300))


def evaluate(name: str, scene: Scene, ver: Verification, wall: float, method: str, theta_T: float,
             rest_tol: float = 1e-6, energy_tol: float = 1e-5) -> HardCaseResult:
    """The standard checks of a verified slew (see the module docstring)."""
    traj = ver.trajectory
    res = HardCaseResult(name, method, traj.success, traj.message, int(traj.stats.get("nsteps", 0)), wall,
                         scene.model.level, validity=traj.validity.message)
    res.extra["max_slope_sq"] = traj.validity.max_slope_sq
    res.checks.append(Check("non-finite values (0 = none)", 0.0 if _finite(traj) else 1.0, 0.0))
    res.checks.append(Check("power balance (rel. to max E)", power_balance(traj, scene), energy_tol))
    el = electrical_balance(traj, scene)
    if el is not None:
        res.checks.append(Check("electrical power balance (rel.)", el, energy_tol))
    m = ver.metrics
    if m.theta_rest is not None:
        res.checks.append(Check("|theta_rest - theta_T| [rad]", abs(m.theta_rest - theta_T), rest_tol))
        res.checks.append(Check("theta_rest spread over [T, t_end] [rad]", m.theta_rest_spread, rest_tol))
    elif scene.drive.kind == "torque" and scene.motor.B == 0:
        after = traj.t >= ver.T
        H = traj["angular_momentum"]
        res.checks.append(Check("max |H| after T / max |H|", float(np.max(np.abs(H[after])) / np.max(np.abs(H))),
                                1e-5))
    res.extra.update(peak_tip_deflection=m.peak_tip_deflection, residual_amplitude=m.residual_amplitude,
                     final_angle_error=m.final_angle_error, residual_frequency_hz=m.residual_frequency_hz)
    res.summary = (f"peak tip {m.peak_tip_deflection:.3g} m, residual {m.residual_amplitude:.3g} m"
                   + (f" at {m.residual_frequency_hz:.3g} Hz" if m.residual_frequency_hz else "")
                   + (f", theta_rest - theta_T = {m.theta_rest - theta_T:.1e} rad" if m.theta_rest is not None else ""))
    return res


def slew(name: str, scene: Scene, theta_T: float, T: float, method: str, t_end: float | None = None,
         stop_when_diverged: bool = True, **kw) -> tuple[HardCaseResult, Verification]:
    """Design the cycloidal slew, verify it over [0, t_end] (default 2T), evaluate the standard checks."""
    design = rigid_design(scene, make_profile("cycloidal", theta_T, T))
    start = time.perf_counter()
    ver = verify(scene, design.signal, T, theta_T, t_end=t_end, method=method, stop_when_diverged=stop_when_diverged)
    wall = time.perf_counter() - start
    return evaluate(name, scene, ver, wall, method, theta_T, **kw), ver


# ----------------------------------------------------------------------------- the cases

EM = "em-cantilever"


def case_near_hinged_root(method="adams") -> HardCaseResult:
    """K_e = 1e-3 (a near hinge: P_1 = 0.234, first hub-locked period 15 s). A 45 deg slew in 20 s keeps the
    slopes small (the checked result). The default 45 deg in 4 s leaves the arm behind, swinging about its
    root: the result says so -- NL4 reports slopes far beyond its validity (|v_s| > 1, a tip deflection larger
    than the arm: impossible; by default ``simulate`` stops there, here it integrates on to show it), NLX slopes
    near 90 deg."""
    scene = load_scene("em-Ke0.2").replace("root.K_e", 1e-3)
    res, ver = slew("near-hinged root K_e = 1e-3", scene, THETA_45, 20.0, method)
    res.extra["P1"] = float(build_model(scene).modes.P[0])
    fast4, _ = slew("near hinge, 45 deg in 4 s (NL4)", scene, THETA_45, 4.0, method, stop_when_diverged=False)
    fastx, _ = slew("near hinge, 45 deg in 4 s (NLX)", scene.with_model(shortening="exact"), THETA_45, 4.0, method)
    res.extra.update(fast_nl4_validity=fast4.validity, fast_nl4_peak_tip=fast4.extra["peak_tip_deflection"],
                     fast_nlx_validity=fastx.validity, fast_nlx_success=fastx.success,
                     fast_nlx_failed_checks=fastx.failed_checks())
    res.summary += (f"; 45 deg in 4 s: NL4 peak tip {fast4.extra['peak_tip_deflection']:.3g} m, {fast4.validity}; "
                    f"NLX: {fastx.validity}")
    return res


def case_stiff_root(method="adams") -> HardCaseResult:
    """K_e = 1e8: the modes are the clamped ones to 1e-8, so the integration must cost what the clamped root costs
    (the spring adds no fast dynamics to the assumed-modes model): steps <= 1.5 x clamped + 100."""
    stiff = load_scene("em-Ke0.2").replace("root.K_e", 1e8)
    res, ver = slew("very stiff root K_e = 1e8", stiff, THETA_45, 4.0, method)
    clamped, _ = slew("clamped reference", stiff.replace("root.K_e", "inf"), THETA_45, 4.0, method)
    res.checks.append(Check("steps / (1.5 clamped steps + 100)", res.nsteps / (1.5 * clamped.nsteps + 100), 1.0))
    res.checks.append(Check("wall time [s]", res.wall_time_s, 20.0))
    res.extra["clamped_nsteps"] = clamped.nsteps
    res.summary += f"; {res.nsteps} steps vs {clamped.nsteps} clamped"
    return res


def case_jsv_3m_large_deflection(method="cvodes") -> HardCaseResult:
    """The JSV 3 m arm (torque drive, B = 0) slewed through pi/2 in 1 s: slopes up to ~40 deg. NLX (exact
    shortening) stays within its validity; NL4 on the same torque reports large slopes, and its tip deflection
    departs from NLX's (the quartic series is not enough there)."""
    base = load_scene("jsv-3m")
    # power balance to 5e-5: the trapezoid rule on the 1 ms grid of a 1.7 m, 3 Hz response (observed 7e-6)
    res, ver = slew("JSV 3 m arm, pi/2 in 1 s (NLX)", base.with_model(shortening="exact"), math.pi / 2, 1.0, method,
                    t_end=3.0, energy_tol=5e-5)
    nl4, ver4 = slew("JSV 3 m arm, pi/2 in 1 s (NL4)", base, math.pi / 2, 1.0, method, t_end=3.0, energy_tol=5e-5)
    tip_x, tip_4 = ver.trajectory["tip_deflection"], ver4.trajectory["tip_deflection"]
    res.extra.update(nl4_validity=nl4.validity, nl4_max_slope_sq=nl4.extra["max_slope_sq"],
                     nl4_minus_nlx_tip=float(np.max(np.abs(tip_4 - tip_x))),
                     nl4_success=nl4.success, nl4_checks_ok=nl4.ok)
    res.summary += (f"; NL4: {nl4.validity}; max |tip NL4 - tip NLX| = {res.extra['nl4_minus_nlx_tip']:.3g} m")
    return res


def case_inductance(L_a: float, method: str) -> HardCaseResult:
    scene = load_scene(EM).replace("motor.L_a", L_a)
    res, _ = slew(f"L_a = {L_a:g} H", scene, THETA_45, 4.0, method)
    res.extra["tau_e_s"] = L_a / scene.motor.R_a
    return res


def case_tiny_inductance(method="cvodes") -> HardCaseResult:
    """L_a = 1e-7 H: electrical time constant 8e-8 s, 5e7 times shorter than the slew (stiff: BDF)."""
    res = case_inductance(1e-7, method)
    res.checks.append(Check("wall time [s]", res.wall_time_s, 20.0))
    return res


def case_large_inductance(method="adams") -> HardCaseResult:
    """L_a = 0.1 H: electrical time constant 0.08 s, comparable to the arm's period (the design keeps L di/dt)."""
    return case_inductance(0.1, method)


def case_eight_modes(method="adams") -> HardCaseResult:
    """8 assumed modes (the most offered), NL4: the tip response agrees with 6 modes to < 1 % of its peak."""
    scene = load_scene(EM).with_model(modes=8)
    res, ver = slew("8 modes (NL4)", scene, THETA_45, 4.0, method)
    _, ver6 = slew("6 modes", scene.with_model(modes=6), THETA_45, 4.0, method)
    tip8, tip6 = ver.trajectory["tip_deflection"], ver6.trajectory["tip_deflection"]
    diff = float(np.max(np.abs(tip8 - tip6)) / np.max(np.abs(tip8)))
    res.checks.append(Check("max |tip 8 - tip 6 modes| / peak", diff, 1e-2))
    res.summary += f"; 8 vs 6 modes: {diff:.2g} of the peak"
    return res


def case_heavy_payload(method="adams") -> HardCaseResult:
    """Tip mass 10 arm masses (13.5 kg) and rotary inertia 1 m_A l^2 (1.35 kg m^2), 45 deg in 8 s: the first
    hub-locked mode drops to P_1 ~ 0.78; NL4."""
    base = load_scene(EM)
    m_A = base.arm.mass
    scene = base.replace("payload.mass", 10 * m_A).replace("payload.inertia", 1.0 * m_A * base.arm.length**2)
    res, _ = slew("heavy payload (mass ratio 10, J_M = m_A l^2)", scene, THETA_45, 8.0, method)
    return res


def case_attachment_90(method="adams") -> HardCaseResult:
    """Attachment angle eta = 90 deg: the arm leaves the hub rim tangentially (hub radius 0.05 m)."""
    scene = load_scene(EM).replace("root.attachment_deg", 90.0)
    res, _ = slew("attachment angle 90 deg", scene, THETA_45, 4.0, method)
    return res


def case_long_horizon(method="adams") -> HardCaseResult:
    """A 60 s horizon (45 deg in 4 s, then 56 s of free residual vibration, damped only through the hub):
    theta_rest stays at theta_T over the whole window, the total energy (arm + magnetic) never increases
    after the slew (V = 0: R i^2 and B theta_dot^2 only dissipate), and the step count stays bounded."""
    scene = load_scene(EM)
    res, ver = slew("60 s horizon", scene, THETA_45, 4.0, method, t_end=60.0)
    traj = ver.trajectory
    after = traj.t >= 4.0
    total = traj["energy"] + 0.5 * scene.motor.L_a * traj["current"] ** 2
    rise = float(np.max(np.diff(total[after])) / np.max(total))
    res.checks.append(Check("max energy increase after T (rel.)", max(rise, 0.0), 1e-9))
    tip = np.abs(traj["tip_deflection"])
    early, late = np.max(tip[(traj.t >= 4) & (traj.t < 10)]), np.max(tip[traj.t >= 54])
    res.extra.update(residual_4_10s=float(early), residual_54_60s=float(late))
    res.summary += f"; residual tip {early:.3g} m (4-10 s) -> {late:.3g} m (54-60 s)"
    res.checks.append(Check("steps per simulated second", res.nsteps / 60.0, 2500.0))
    return res


def case_just_feasible(method="adams") -> HardCaseResult:
    """A slew whose limits are just feasible: the shortest feasible T of a cycloidal 90 deg slew on em-Ke0.2
    within 24 V / 10 A, designed at that T: the binding peak equals its limit (1e-9 relative), the other is
    within its limit, and the flexible verification passes the standard checks."""
    scene = load_scene("em-Ke0.2")
    vmax, imax = scene.limits.vmax, scene.limits.imax
    theta_T = math.pi / 2
    T = shortest_feasible_time(scene, "cycloidal", theta_T, vmax=vmax, imax=imax)
    design = rigid_design(scene, make_profile("cycloidal", theta_T, T))
    ratios = {"voltage": design.peak_voltage / vmax, "current": design.peak_current / imax}
    binding = max(ratios, key=ratios.get)
    start = time.perf_counter()
    ver = verify(scene, design.signal, T, theta_T, method=method)
    wall = time.perf_counter() - start
    res = evaluate("just-feasible slew (90 deg, 24 V / 10 A)", scene, ver, wall, method, theta_T)
    res.checks.append(Check(f"|peak {binding} / limit - 1| (binding)", abs(ratios[binding] - 1.0), 1e-9))
    res.checks.append(Check("other peak / limit", min(ratios.values()), 1.0))
    res.extra.update(T_min=T, peak_voltage=design.peak_voltage, peak_current=design.peak_current, binding=binding)
    res.summary = (f"T_min = {T:.6g} s, peak {design.peak_voltage:.6g} V / {design.peak_current:.6g} A "
                   f"({binding} binding); " + res.summary)
    return res


@dataclass(frozen=True)
class HardCase:
    run: Callable[..., HardCaseResult]
    method: str
    slow: bool = False


CASES = {
    "near_hinged_root": HardCase(case_near_hinged_root, "adams"),
    "stiff_root": HardCase(case_stiff_root, "adams"),
    "jsv_3m_large_deflection": HardCase(case_jsv_3m_large_deflection, "cvodes"),
    "tiny_inductance": HardCase(case_tiny_inductance, "cvodes"),
    "large_inductance": HardCase(case_large_inductance, "adams"),
    "eight_modes": HardCase(case_eight_modes, "adams", slow=True),
    "heavy_payload": HardCase(case_heavy_payload, "adams"),
    "attachment_90": HardCase(case_attachment_90, "adams"),
    "long_horizon": HardCase(case_long_horizon, "adams"),
    "just_feasible": HardCase(case_just_feasible, "adams"),
}


def run_case(name: str, method: str | None = None) -> HardCaseResult:
    case = CASES[name]
    return case.run(method=method or case.method)


# ----------------------------------------------------------------------------- tests

def _assert_meaningful(res: HardCaseResult):
    assert res.success, f"{res.name}: solver status {res.message!r}"
    assert res.ok, f"{res.name}: {res.failed_checks()}"
    assert res.nsteps > 0 and res.message == "ok"


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if c.slow else n for n, c in CASES.items()])
def test_hard_case(name):
    res = run_case(name)
    _assert_meaningful(res)
    if name == "jsv_3m_large_deflection":
        # NLX: large but valid slopes, and simulate() reports success only because max v_s^2 < 1
        assert 0.3 < res.extra["max_slope_sq"] < 1.0 and res.validity.startswith("within NLX validity")
        # NL4 on the same input: the result says the slopes are too large for the quartic series
        assert res.extra["nl4_max_slope_sq"] > VALIDITY_LIMITS["NL4"]
        assert res.extra["nl4_validity"].startswith("outside NL4 validity")
        assert res.extra["nl4_minus_nlx_tip"] > 0.01
    elif name == "near_hinged_root":
        assert res.extra["P1"] == pytest.approx((3e-3) ** 0.25, rel=0.05)   # P_1^4 ~ 3 K_e for a soft root
        assert res.validity.startswith("within"), res.validity
        assert res.extra["fast_nl4_validity"].startswith("outside NL4 validity")   # the fast slew is flagged
        assert res.extra["fast_nl4_peak_tip"] > 1.0                            # (> l: impossible)
        assert res.extra["fast_nlx_validity"].startswith("outside NLX validity")
    else:
        assert res.validity.startswith("within"), res.validity


def test_simulate_flags_nlx_slopes_near_90_degrees():
    """The 3 m arm (NLX, 1 mode) under a prescribed hub angle of 3 rad in 0.5 s: the slope reaches 89 deg
    (v_s^2 = 0.9997). The integration succeeds; simulate() says the result is outside NLX's validity."""
    scene = load_scene("jsv-3m").replace("drive.kind", "angle").with_model(shortening="exact", modes=1)
    design = rigid_design(scene, make_profile("cycloidal", 3.0, 0.5))
    traj = verify(scene, design.signal, 0.5, 3.0, t_end=1.0, method="cvodes").trajectory
    assert traj.success and traj.message == "ok"
    assert traj.validity.max_slope_sq > 0.999 and traj.validity.limit_slope_sq == VALIDITY_LIMITS["NLX"]
    assert not traj.valid and 0 < traj.validity.t_exceeded <= traj.validity.t_max <= 1.0
    assert len(traj.warnings) == 1 and traj.warnings[0].startswith("outside NLX validity")
    assert "90 deg" in traj.warnings[0] and traj.to_dict()["valid"] is False


@pytest.mark.slow
def test_heavy_payload_far_outside_validity_stops_early():
    """A tip mass of 1000 arm masses slewed 45 deg in 4 s: NL4's slopes pass its validity after 0.13 s and the
    stiffening arm makes the integrator crawl (206 s to its failure at default settings). With
    ``stop_when_invalid`` the run ends at the first check past the limit (t = 0.16 s), flagged and explained."""
    base = load_scene(EM)
    scene = base.replace("payload.mass", 1000 * base.arm.mass)
    design = rigid_design(scene, make_profile("cycloidal", THETA_45, 4.0))
    start = time.perf_counter()
    traj = simulate(scene, design.signal, 8.0, method="adams", stop_when_invalid=True)
    assert time.perf_counter() - start < 60.0
    assert not traj.success and traj.message.startswith("stopped at t = 0.16 s: outside NL4 validity")
    assert not traj.valid and traj.validity.t_exceeded == pytest.approx(0.132, abs=0.01)
    assert 'use shortening = "exact"' in traj.warnings[0]
