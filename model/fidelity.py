"""Automatic model fidelity: the cheapest model of a scene whose tip deflection meets a tolerance for one input.

``choose_fidelity(scene, signal, t_end, tolerance)`` picks the number of assumed modes, the level (LIN0, LIN,
NL4, NLX: the shortening none/quartic/exact, LIN0 also linearised) and whether to keep the motor inductance,
each against the reference of
spec §4's highest fidelity (8 modes, exact shortening, inductance). The estimates cost a fraction of one
simulation: they come from the linearised arm about rest (LIN0: constant mass and stiffness of 8 modes, the motor,
the drive), integrated exactly for an input linear between the samples of a uniform grid (steps of at most 1 ms)
in the eigenvectors of the system matrix, under the actual input:

* modes: the tip response of N modes against 8 (Galerkin truncation: the leading blocks of the 8-mode matrices),
  which covers both the input's content at each coupled frequency and the slow convergence of the coupled
  frequencies (spec §5.6); the smallest N within half the tolerance;
* inductance (voltage drives with L_a > 0): the tip response at that N with and without the electrical pole
  R_a/L_a; dropped when the difference is within a quarter of the tolerance;
* level, from the linear response (8 modes): dropping the shortening (LIN) misses the centrifugal stiffening
  Omega^2 G (spec §6.4's Southwell term; G_ij = m_A l^2 integral of F phi_i' phi_j', F the tension profile with
  the payload), estimated to first order as the linear response to the force -Omega(t)^2 G q(t) of the linear
  motion (with an attachment angle eta also the stiffening of the root's tangential acceleration R_H theta_ddot
  sin(eta) along the arm), and the geometric terms of relative size max v_s^2; LIN0 also drops LIN's
  centrifugal softening and the attachment angle's centrifugal force (the same estimate with their forces); the
  quartic series (NL4) is off by (max v_s^2)^2 and, with a spring root, by the root spring's share of the first
  mode's stiffness times max v_s(0)^2/3 (spec A5); the cheapest level within a quarter of the tolerance and
  within its validity (``VALIDITY_LIMITS``). On the presets these estimates are within a factor 2 of the
  simulated differences (BENCHMARKS.md, speed against error).

The estimated error is the sum of the three parts (relative to the peak |tip deflection| over [0, t_end]).
``check_fidelity`` re-simulates the choice and the next higher fidelity (one more mode, the next shortening
level, the inductance) and reports the actual difference. ``resolve_fidelity`` turns a scene with
``[model] fidelity = "auto"`` into a concrete one for its input (``simulate`` refuses unresolved scenes).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from . import motor
from .analysis import coupled_frequencies, hub_locked_frequencies
from .dynamics import build_model
from .errors import SceneError
from .modal import modal_damping
from .modes import quadrature_tables
from .scene import DEFAULT_TOLERANCE, MAX_MODES, SHORTENING_KINDS, TOLERANCE_RANGE, Scene
from .simulate import DriveSignal, simulate
from .validity import VALIDITY_LIMITS

SHARE = {"modes": 0.5, "inductance": 0.25, "level": 0.25}
"""Parts of the tolerance given to each choice (they add up to 1)."""
LEVELS = {"LIN0": {"shortening": "none", "linearized": True}, "LIN": {"shortening": "none", "linearized": False},
          "NL4": {"shortening": "quartic", "linearized": False}, "NLX": {"shortening": "exact", "linearized": False}}
"""The flexible levels auto chooses from, cheapest first, as [model] settings."""
_MAX_GRID = 20001          # samples of the uniform grid of the linear responses
_ENERGY_FRACTION = 0.99    # the input's bandwidth holds this fraction of its spectral energy


@dataclass(frozen=True)
class FidelityChoice:
    """The fidelity chosen for a scene and an input.

    scene: the concrete scene (``fidelity = "fixed"``); tolerance: the relative tip-deflection error asked for;
    estimated_error: the estimate of the chosen model's error against the reference (8 modes, exact shortening,
    inductance), relative to the peak |tip deflection|; errors: its parts {"modes", "inductance", "level"};
    mode_errors: the estimated error of N = 1..8 modes (the modes part); expected_max_slope_sq: max v_s^2 of the
    linear response [-]; input_bandwidth_hz: the frequency below which the input holds 99 % of its spectral
    energy; coupled_hz: the reference's coupled (free-hub) or hub-locked frequencies [Hz]; reasons: one line per
    choice.
    """

    scene: Scene
    tolerance: float
    estimated_error: float
    errors: dict
    mode_errors: dict
    expected_max_slope_sq: float
    input_bandwidth_hz: float
    coupled_hz: tuple[float, ...]
    reasons: tuple[str, ...]

    @property
    def summary(self) -> str:
        """One line: the choice and its estimated error."""
        fid = self.scene.model
        ind = "" if self.scene.drive.kind != "voltage" else (", inductance" if fid.inductance else
                                                              ", no inductance")
        return (f"fidelity auto (tolerance {self.tolerance:g}): {fid.level}, {fid.modes} modes{ind}; estimated "
                f"tip error {self.estimated_error:.2g} of the peak")

    def to_dict(self) -> dict:
        fid = self.scene.model
        return {"level": fid.level, "modes": fid.modes, "shortening": fid.shortening,
                "inductance": fid.inductance, "tolerance": self.tolerance, "estimated_error": self.estimated_error,
                "errors": dict(self.errors), "mode_errors": {str(k): v for k, v in self.mode_errors.items()},
                "expected_max_slope_sq": self.expected_max_slope_sq, "input_bandwidth_hz": self.input_bandwidth_hz,
                "coupled_hz": list(self.coupled_hz), "reasons": list(self.reasons), "summary": self.summary}


@dataclass(frozen=True)
class FidelityCheck:
    """The chosen scene re-simulated against the next higher fidelity (``next_higher``).

    tip_difference: max |tip - tip_higher| / max |tip_higher| over the run [-]; theta_difference: max |theta -
    theta_higher| [rad]; current_difference: max |i - i_higher| / max |i_higher| (None without a current);
    wall_time_s, wall_time_higher_s: the two simulations [s]; within_tolerance: tip_difference <= tolerance.
    """

    scene: Scene
    higher: Scene
    tolerance: float
    estimated_error: float
    tip_difference: float
    theta_difference: float
    current_difference: float | None
    wall_time_s: float
    wall_time_higher_s: float

    @property
    def within_tolerance(self) -> bool:
        return self.tip_difference <= self.tolerance

    def to_dict(self) -> dict:
        return {**{k: v for k, v in dataclasses.asdict(self).items() if k not in ("scene", "higher")},
                "higher": {"level": self.higher.model.level, "modes": self.higher.model.modes,
                           "inductance": self.higher.model.inductance},
                "within_tolerance": self.within_tolerance}


# ----------------------------------------------------------------------------- the linearised arm

@dataclass(frozen=True, eq=False)
class _LinearArm:
    """The reference arm linearised about rest: M0, K0 (9, 9) of [theta; q_1..q_8], hub-locked omega (8,)
    [rad/s], slopes phi_i' at the quadrature nodes (n_g, 8), phi_i(1) and phi_i'(0) (8,), the frequencies
    [rad/s] of the motion the input excites (coupled: free hub; else hub-locked), per Omega^2 the centrifugal
    (geometric) stiffness G and LIN's centrifugal softening S (8, 8) [kg m^2] and the attachment angle's force
    (8,) [kg m^2], per hub acceleration the geometric stiffness of the root's tangential acceleration along the
    arm, R_H sin(eta) theta_ddot (8, 8) [kg m^2], and the root spring's share of mode 1's stiffness [-]."""

    scene: Scene
    M0: np.ndarray
    K0: np.ndarray
    omega: np.ndarray
    dphi: np.ndarray
    phi_tip: np.ndarray
    dphi_root: np.ndarray
    coupled: np.ndarray
    free_hub: bool
    geometric: np.ndarray
    tangential: np.ndarray
    softening: np.ndarray
    eta_force: np.ndarray
    root_share: float


def _linear_arm(scene: Scene) -> _LinearArm:
    ref = scene.with_model(modes=MAX_MODES, shortening="none", linearized=False, inductance=False,
                           fidelity="fixed", tolerance=None)
    model = build_model(ref)
    M0, K0 = (np.array(a) for a in model.linearization(model.p))
    tab = quadrature_tables(model.modes)
    omega = hub_locked_frequencies(model)
    free_hub = scene.drive.kind != "angle" and scene.model.coupling
    coupled = coupled_frequencies(model) if free_hub else omega
    arm, modes = scene.arm, model.modes
    r, a2 = scene.hub.radius * math.cos(scene.root.eta) / arm.length, modes.a2
    tension = (1 - tab.zeta**2) / 2 + r * (1 - tab.zeta) + a2 * (1 + r)        # centrifugal tension / (m_A l Omega^2)
    geometric = arm.mass * arm.length**2 * (tab.dphi.T * (tab.w * tension)) @ tab.dphi
    axial = (1 - tab.zeta) + a2                   # tension of a unit axial acceleration / (m_A l)
    tangential = (scene.hub.radius * math.sin(scene.root.eta) * arm.mass * arm.length
                  * (tab.dphi.T * (tab.w * axial)) @ tab.dphi)
    softening = arm.mass * arm.length**2 * ((tab.phi.T * tab.w) @ tab.phi + a2 * np.outer(tab.phi_tip, tab.phi_tip))
    eta_force = (scene.hub.radius * math.sin(scene.root.eta) * arm.length * arm.mass
                 * (tab.w @ tab.phi + a2 * tab.phi_tip))
    root_share = 0.0 if scene.root.clamped else scene.root.K_e * tab.dphi_root[0] ** 2 / modes.P[0] ** 4
    return _LinearArm(scene, M0, K0, omega, tab.dphi, tab.phi_tip, tab.dphi_root, coupled,
                      free_hub, geometric, tangential, softening, eta_force, float(root_share))


def _state_space(lin: _LinearArm, n: int, inductance: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(A, B, B_q, nv) of the n-mode linear model: state z = [q (n), v (nv)(, i)] with v = [theta_dot, q_dot]
    (q_dot for an angle drive, whose input is theta_ddot); theta is cyclic (it enters no equation), left out.
    B (nz, 1) takes the drive input, B_q (nz, n) generalised forces on the q rows [J]. The mechanics are the leading
    blocks of the 8-mode M0, K0 (not the Jacobian of an n-mode ``model.ode``, which gives M^-1 K and needs a model
    built for each n); the motor and damping are ``model.motor``'s and ``model.modal``'s relations."""
    scene, mo = lin.scene, lin.scene.motor
    arm = scene.arm
    c = modal_damping(scene.model.damping, lin.omega[:n], arm.mass, arm.length)
    if scene.drive.kind == "angle":
        M, K, D = lin.M0[1:n + 1, 1:n + 1], lin.K0[1:n + 1, 1:n + 1], np.diag(c)
        G_u, G_i = -lin.M0[1:n + 1, :1], None
    else:
        M, K, D = lin.M0[:n + 1, :n + 1].copy(), lin.K0[:n + 1, 1:n + 1], np.diag(np.r_[mo.B, c])
        if not scene.model.coupling:                # PRESCRIBED-HUB: theta follows the rigid hub
            M[0, 1:] = 0.0
        e0 = np.eye(n + 1)[:, :1]
        k_t, k_e = mo.torque_constant, mo.emf_constant
        G_u, G_i = e0, None
        if scene.drive.kind == "voltage" and inductance:
            G_u, G_i = np.zeros_like(e0), k_t * e0
        elif scene.drive.kind == "voltage":
            gain, emf_damping = motor.resistive_coefficients(mo.R_a, k_t, k_e)
            D[0, 0] += emf_damping
            G_u = e0 * gain
    nv = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(nv)[nv - n:]], [-Minv @ K, -Minv @ D]])
    B = np.vstack([np.zeros((n, 1)), Minv @ G_u])
    B_q = np.vstack([np.zeros((n, n)), Minv[:, nv - n:]])
    if G_i is not None:
        # the circuit's coefficients per unit V, i and theta_dot, from its one (linear) relation: exact
        per_v, per_i, per_w = (motor.current_rate(*e, mo.R_a, mo.L_a, k_e) for e in np.eye(3))
        A = np.block([[A, np.vstack([np.zeros((n, 1)), Minv @ G_i])],
                      [np.zeros((1, n)), np.eye(1, nv) * per_w, np.eye(1) * per_i]])
        B = np.vstack([B, np.full((1, 1), per_v)])
        B_q = np.vstack([B_q, np.zeros((1, n))])
    return A, B, B_q, nv


def _phi(x: np.ndarray, k: int) -> np.ndarray:
    """phi_k(x) = (e^x - sum_{j<k} x^j/j!) / x^k for complex x (k = 1, 2), by its series where |x| is small."""
    small = np.abs(x) < 1e-3
    xs = np.where(small, 1.0, x)
    exact = (np.expm1(xs) - (xs if k == 2 else 0.0)) / xs**k
    series = sum(x**j / math.factorial(j + k) for j in range(5))
    return np.where(small, series, exact)


def _lti_response(A: np.ndarray, B: np.ndarray, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """States (k, nz) of z' = A z + B u from rest, u (k, nu) linear between the samples of the uniform grid
    t [s] (k,): exact per step, in the eigenvectors of A (each a first-order recursion, ``scipy.signal.lfilter``)."""
    lam, V = np.linalg.eig(A)
    w = np.reshape(u, (t.size, -1)) @ np.linalg.solve(V, B).T         # (k, nz): the input of each eigenmode
    h = t[1] - t[0]
    x = lam * h
    c0, c1 = h * (_phi(x, 1) - _phi(x, 2)), h * _phi(x, 2)     # z[j+1] = e^x z[j] + c0 w[j] + c1 w[j+1]
    Z = np.empty((t.size, lam.size), dtype=complex)
    for j in range(lam.size):
        Z[:, j] = scipy.signal.lfilter([c1[j], c0[j]], [1.0, -np.exp(x[j])], w[:, j], zi=[-c1[j] * w[0, j]])[0]
    return (Z @ V.T).real


def _response(lin: _LinearArm, n: int, inductance: bool, t: np.ndarray, u: np.ndarray) -> dict:
    """The n-mode linear response on the uniform grid t [s] (k,) to the drive input u (k,) (theta_ddot for an
    angle drive): tip deflection [m], hub rate theta_dot [rad/s] (angle drive: not computed, zeros), max over
    the arm of v_s^2 and the root slope squared v_s(0)^2 [-], each (k,)."""
    A, B, _, nv = _state_space(lin, n, inductance)
    z = _lti_response(A, B, t, u)
    q = z[:, :n]
    slopes = q @ lin.dphi[:, :n].T
    return {"q": q, "tip": lin.scene.arm.length * q @ lin.phi_tip[:n],
            "theta_dot": z[:, n] if nv > n else np.zeros(t.size),
            "slope_sq": np.max(slopes**2, axis=1), "root_slope_sq": (q @ lin.dphi_root[:n]) ** 2}


def _first_order(lin: _LinearArm, inductance: bool, ref: dict, t: np.ndarray, force: np.ndarray) -> float:
    """Relative tip change [-] that a generalised force on q, force (k, 8) [J] on the grid t [s] (k,), makes to
    the reference motion, to first order: the linear response (8 modes) to it."""
    A, _, B_q, _ = _state_space(lin, MAX_MODES, inductance)
    dq = _lti_response(A, B_q, t, force)[:, :MAX_MODES]
    return _relative(ref["tip"] + lin.scene.arm.length * dq @ lin.phi_tip, ref["tip"])


def _relative(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a - ref| / max |ref| (0 for a zero reference)."""
    peak = float(np.max(np.abs(ref)))
    return float(np.max(np.abs(a - ref)) / peak) if peak > 0 else 0.0


def _grid(t_end: float) -> np.ndarray:
    """Uniform grid over [0, t_end] with steps of at most 1 ms (at least 2001, at most _MAX_GRID samples)."""
    return np.linspace(0.0, t_end, int(min(max(2001, math.ceil(t_end / 1e-3) + 1), _MAX_GRID)))


def _bandwidth(t: np.ndarray, u: np.ndarray) -> float:
    """Frequency [Hz] below which the input u on the uniform grid t holds _ENERGY_FRACTION of its energy."""
    energy = np.abs(np.fft.rfft(u)) ** 2
    f = np.fft.rfftfreq(t.size, t[1] - t[0])
    total = np.cumsum(energy)
    return float(f[np.searchsorted(total, _ENERGY_FRACTION * total[-1])]) if total[-1] > 0 else 0.0


# ----------------------------------------------------------------------------- the choice

def _tolerance(scene: Scene, tolerance: float | None) -> float:
    tol = scene.model.tolerance if tolerance is None else tolerance
    tol = DEFAULT_TOLERANCE if tol is None else tol
    lo, hi = TOLERANCE_RANGE
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not lo <= tol <= hi:
        raise SceneError("model.tolerance", tol, f"relative tip-deflection error must be a number in "
                                                 f"[{lo:g}, {hi:g}]")
    return float(tol)


def _level_errors(lin: _LinearArm, inductance: bool, ref: dict, t: np.ndarray) -> tuple[dict, float]:
    """Estimated relative tip errors of LIN0, LIN, NL4 against NLX (module docstring) and the expected max v_s^2.

    LIN misses the geometric stiffening of the axial load (the force -(Omega^2 G - theta_ddot G_t) q: the
    centrifugal tension and, with an attachment angle, the root's tangential acceleration along the arm); LIN0
    also drops LIN's centrifugal softening +Omega^2 S q (S = the q block of the mass matrix without the payload's
    rotary inertia) and the attachment angle's centrifugal force -Omega^2 f_eta.
    """
    s2 = float(np.max(ref["slope_sq"]))
    om2, acc = (ref["theta_dot"] ** 2)[:, None], ref["theta_ddot"][:, None]
    q = ref["q"]
    quartic = s2**2 + lin.root_share * float(np.max(ref["root_slope_sq"])) / 3
    axial = -om2 * (q @ lin.geometric.T) + acc * (q @ lin.tangential.T)
    lin_err = _first_order(lin, inductance, ref, t, axial)
    lin0_err = _first_order(lin, inductance, ref, t, axial + om2 * (q @ lin.softening.T - lin.eta_force))
    return {"LIN0": lin0_err + s2 + quartic, "LIN": lin_err + s2 + quartic, "NL4": quartic, "NLX": 0.0}, s2


def choose_fidelity(scene: Scene, signal: DriveSignal, t_end: float, tolerance: float | None = None
                    ) -> FidelityChoice:
    """The cheapest modes/shortening/inductance for ``scene`` under ``signal`` over [0, t_end] [s] whose
    estimated relative tip-deflection error is within ``tolerance`` (default: the scene's ``model.tolerance``,
    else DEFAULT_TOLERANCE); see the module docstring. The scene's coupling and damping are kept."""
    if scene.model.rigid:
        raise SceneError("model.rigid", True, "automatic fidelity chooses among the flexible models")
    tol = _tolerance(scene, tolerance)
    lin = _linear_arm(scene)
    t = _grid(t_end)
    kind = scene.drive.kind
    u = signal(t)[:, 2 if kind == "angle" else 0]
    has_L = kind == "voltage" and scene.motor.L_a > 0
    ref = _response(lin, MAX_MODES, has_L, t, u)
    if kind == "angle":
        ref["theta_dot"] = signal(t)[:, 1]
    ref["theta_ddot"] = u if kind == "angle" else np.gradient(ref["theta_dot"], t)
    mode_errors = {n: _relative(_response(lin, n, has_L, t, u)["tip"], ref["tip"]) for n in range(1, MAX_MODES)}
    mode_errors[MAX_MODES] = 0.0
    n = min(k for k, e in mode_errors.items() if e <= SHARE["modes"] * tol)
    e_ind = _relative(_response(lin, n, False, t, u)["tip"], _response(lin, n, True, t, u)["tip"]) if has_L else 0.0
    inductance = has_L and e_ind > SHARE["inductance"] * tol
    level_errors, s2 = _level_errors(lin, has_L, ref, t)
    level = next((k for k, e in level_errors.items() if e <= SHARE["level"] * tol and s2 <= VALIDITY_LIMITS[k]),
                 "NLX")
    errors = {"modes": mode_errors[n], "inductance": 0.0 if inductance else e_ind, "level": level_errors[level]}
    chosen = scene.with_model(modes=n, fidelity="fixed", tolerance=None, **LEVELS[level],
                              inductance=inductance if kind == "voltage" else scene.model.inductance)
    f_band = _bandwidth(t, u)
    coupled_hz = tuple(float(w / (2 * math.pi)) for w in lin.coupled)
    reasons = [
        f"input: {kind}, {_ENERGY_FRACTION:.0%} of its spectral energy below {f_band:.3g} Hz; "
        f"{'coupled' if lin.free_hub else 'hub-locked'} modes at "
        + ", ".join(f"{f:.3g}" for f in coupled_hz) + " Hz",
        f"modes: {n} (estimated tip error {mode_errors[n]:.2g} of the peak against {MAX_MODES} modes"
        + (f"; {n - 1} modes: {mode_errors[n - 1]:.2g}" if n > 1 else "") + ")"]
    if has_L:
        tau = scene.motor.L_a / scene.motor.R_a
        reasons.append(f"inductance: {'kept' if inductance else 'dropped'}: electrical time constant L_a/R_a = "
                       f"{tau:.3g} s against the input's time scale 1/(2 pi f) = "
                       f"{1 / (2 * math.pi * max(f_band, 1e-300)):.3g} s; dropping it changes the tip by "
                       f"{e_ind:.2g} of its peak")
    reasons.append(f"level: {level} (shortening {LEVELS[level]['shortening']}): expected max |v_s| = "
                   f"{math.sqrt(s2):.3g} (linear estimate); estimated errors against NLX "
                   + ", ".join(f"{k} {v:.2g}" for k, v in level_errors.items()))
    if s2 > VALIDITY_LIMITS["NLX"]:
        reasons.append(f"warning: expected slopes near 90 deg (v_s^2 ~ {s2:.3g}): outside the validity of every "
                       "level; slow the input down or stiffen the arm")
    return FidelityChoice(chosen, tol, float(sum(errors.values())), errors, mode_errors, s2, f_band, coupled_hz,
                          tuple(reasons))


def resolve_fidelity(scene: Scene, signal: DriveSignal, t_end: float) -> tuple[Scene, FidelityChoice | None]:
    """A scene ready to simulate: an auto-fidelity scene's choice for ``signal`` over [0, t_end] [s] (with the
    choice), any other scene unchanged (with None)."""
    if not scene.model.auto:
        return scene, None
    choice = choose_fidelity(scene, signal, t_end)
    return choice.scene, choice


def next_higher(scene: Scene) -> Scene:
    """The next higher fidelity: one more mode (at most 8), the next shortening level, the inductance
    (voltage drive with L_a > 0)."""
    fid = scene.model
    shortening = SHORTENING_KINDS[min(SHORTENING_KINDS.index(fid.shortening) + 1, len(SHORTENING_KINDS) - 1)]
    inductance = fid.inductance or (scene.drive.kind == "voltage" and scene.motor.L_a > 0)
    return dataclasses.replace(scene.with_model(modes=min(fid.modes + 1, MAX_MODES), shortening=shortening,
                                                inductance=inductance, linearized=False),
                               name=f"{scene.name}-higher")


def check_fidelity(choice: FidelityChoice, signal: DriveSignal, t_end: float, **simulate_options) -> FidelityCheck:
    """Simulate the choice and ``next_higher`` of it under ``signal`` over [0, t_end] [s] (``simulate_options``
    go to ``simulate``; a failed integration raises SimulationFailed) and compare them."""
    runs = [simulate(s, signal, t_end, raise_on_failure=True, **simulate_options)
            for s in (choice.scene, next_higher(choice.scene))]
    low, high = runs
    current = None
    if "current" in low.state_names + low.output_names:
        current = _relative(low["current"], high["current"])
    return FidelityCheck(choice.scene, next_higher(choice.scene), choice.tolerance, choice.estimated_error,
                         _relative(low["tip_deflection"], high["tip_deflection"]),
                         float(np.max(np.abs(low["theta"] - high["theta"]))), current,
                         low.stats["wall_time_s"], high.stats["wall_time_s"])
